r"""Folding: merge the linear ops between neurons and weight layers into the weight layers.

``fold`` is a Graph -> Graph pass that runs before lowering. The hardware path maps a weight
layer (Conv2d, Linear) only where it reads spikes and feeds neurons; a sum or average pool
between a neuron and a weight layer, or between a weight layer and the neuron it feeds, is
linear, so it folds exactly into that weight layer. Each fold keeps the weight layer's name,
and the folds repeat until none applies:

- pool -> Conv2d: one conv on the pool's input (the pool first, the conv second below); the
  bias is unchanged.
- pool -> Flatten -> Linear: a Linear on the flattened pool input whose column of input pixel
  ``i`` is the sum, over the windows ``o`` that hold ``i``, of column ``o`` times the window's
  weight (1, ``1/(kH kW)``, or ``1/(pixels of the window inside the input)`` for an average
  pool with ``count_include_pad=False``).
- Conv2d -> pool, where the pool is the conv's only consumer (snnTorch's Conv2d -> AvgPool2d
  -> Leaky): one conv (the conv first, the pool second); the bias times the window's weight
  sum, ``kH kW`` for a sum pool and 1 for an average.
- Linear -> Linear (a NIR Scale the reader made a diagonal Linear): ``W2 W1``, ``W2 b1 + b2``.

Along one spatial axis, a window op with kernel k, stride s, padding p and dilation d (a
pool has d = 1) reads input ``o s - p + t d`` for output o and tap t < k. Two in a row, a
first (k1, s1, p1, d1) and then a second (k2, s2, p2, d2), read

    (o s2 - p2 + t2 d2) s1 - p1 + t1 d1 = o (s1 s2) - (s1 p2 + p1) + (s1 d2 t2 + d1 t1),

one window op with stride ``S = s1 s2``, padding ``P = s1 p2 + p1`` and taps at the offsets
``s1 d2 t2 + d1 t1``: dilation ``D`` = the gcd of the offsets, kernel
``K = (s1 d2 (k2 - 1) + d1 (k1 - 1)) / D + 1`` (a 3x3 conv after a 2x2 stride-2 pool: K = 6,
S = 2 times the conv's stride). Its weight at an offset is the sum of ``w2[t2] w1[t1]`` over
the tap pairs that land on it, and its output size is the pair's (nested floor division). It
is exact unless the second op's zero padding covers a position where the first op would read
real input. Where a pool's windows leave the input's last rows (columns) out, the folded conv
is cropped to the rows the pool reads (``Conv2d.crop``), which makes it exact; where an
overlapping pool reads under a padded conv's padding, the fold is refused, as is a padded pool after a conv with a bias
(the border windows would sum fewer biases) and a padded ``count_include_pad=False``
average next to a conv (its divisor varies by position, a conv's kernel does not).

Every tap of a folded conv is a synapse of the expansion, so its synapse count is the real
composition's taps where the offsets fill ``0, D, 2D, ..``; an irregular offset set (e.g. a
2x2 stride-2 pool before a conv of dilation 2: offsets 0, 1, 4, 5; a 2x2 stride-3 conv before
a pool: 0, 1, 3, 4) leaves zero taps inside the kernel, and a pixel that no pool window
covers gets zero Linear columns; both count as synapses.

A pool that reads spikes and feeds neurons (a spiking pool layer) stays. A MaxPool2d on the
output of a Conv2d or Linear takes the max over synaptic currents: not linear, and no spiking
chip computes it; that is an error that suggests pooling the spikes instead.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from snnmap.compilers.lower import LoweringError
from snnmap.ir import nodes as ir
from snnmap.ir.graph import Edge, Graph
from snnmap.ir.nodes import Shape

LINEAR_POOLS = (ir.SumPool2d, ir.AvgPool2d)


class FoldError(LoweringError):
    """A linear op that cannot fold exactly, or a max over synaptic currents."""


@dataclass(frozen=True)
class Window:
    """One axis of a window op: output ``o`` reads input ``o*stride - padding + t*dilation``, ``t < kernel``."""

    kernel: int
    stride: int
    padding: int
    dilation: int = 1

    def out(self, size: int) -> int:
        return (size + 2 * self.padding - self.dilation * (self.kernel - 1) - 1) // self.stride + 1

    def reads(self, size: int) -> np.ndarray:
        """``[out, kernel]`` input positions read (negative or >= ``size``: padding)."""
        return np.arange(self.out(size))[:, None] * self.stride - self.padding + np.arange(self.kernel)[None, :] * self.dilation


def compose(first: Window, second: Window) -> tuple[Window, np.ndarray]:
    """The window op equal to ``second`` after ``first``, and ``[k2, k1]``: the composite tap
    index of each tap pair, ``(s1 d2 t2 + d1 t1) / D``."""
    offsets = first.stride * second.dilation * np.arange(second.kernel)[:, None] + first.dilation * np.arange(first.kernel)[None, :]
    dilation = math.gcd(*offsets.ravel().tolist()) or 1
    composite = Window(int(offsets.max()) // dilation + 1, first.stride * second.stride, first.stride * second.padding + first.padding, dilation)
    return composite, offsets // dilation


def hides_input(first: Window, second: Window, size: int) -> bool:
    """Whether ``second`` reads ``first``'s output padding where ``first`` would read real input
    of length ``size`` (the only way the composite differs from the pair)."""
    mid = first.out(size)
    padded = second.reads(mid)
    padded = padded[(padded < 0) | (padded >= mid)]
    inputs = padded[:, None] * first.stride - first.padding + np.arange(first.kernel)[None, :] * first.dilation
    return bool(np.any((inputs >= 0) & (inputs < size)))


def _pool_windows(pool: ir.Node) -> tuple[Window, Window]:
    return tuple(Window(pool.kernel_size[a], pool.stride[a], pool.padding[a]) for a in range(2))


def _conv_windows(conv: ir.Conv2d) -> tuple[Window, Window]:
    return tuple(Window(conv.weight.shape[2 + a], conv.stride[a], conv.padding[a], conv.dilation[a]) for a in range(2))


def _pool_weight(pool: ir.Node) -> float:
    return 1.0 / math.prod(pool.kernel_size) if isinstance(pool, ir.AvgPool2d) else 1.0


def _describe(name: str, node: ir.Node) -> str:
    return f"{node.op} {name!r}"


def _check_divisor(pool_name: str, pool: ir.Node, conv_name: str) -> None:
    if isinstance(pool, ir.AvgPool2d) and not pool.count_include_pad and any(pool.padding):
        raise FoldError(f"AvgPool2d {pool_name!r} with count_include_pad=False and padding {list(pool.padding)} divides border windows by fewer "
                        f"pixels, which no conv kernel folded into Conv2d {conv_name!r} can; use count_include_pad=True or padding 0")


def _widened(conv: ir.Conv2d, pool: ir.Node, taps: tuple[np.ndarray, np.ndarray], kernel: tuple[int, int]) -> np.ndarray:
    """The composite kernel ``[C_out, C_in/groups, *kernel]``: every conv tap times the pool's
    weight, added at the composite tap of each (pool tap, conv tap) pair; ``taps[axis]`` is
    ``[pool taps, conv taps]``."""
    weight = np.asarray(conv.weight, np.float64) * _pool_weight(pool)
    out = np.zeros(weight.shape[:2] + kernel)
    for py in range(pool.kernel_size[0]):
        for px in range(pool.kernel_size[1]):
            out[:, :, taps[0][py][:, None], taps[1][px][None, :]] += weight
    return out.astype(conv.weight.dtype)


def read_extent(window: Window, size: int) -> int:
    """One past the last input position ``window`` reads on an input of length ``size``."""
    return min(size, (window.out(size) - 1) * window.stride - window.padding + (window.kernel - 1) * window.dilation + 1)


def conv_after_pool(pool_name: str, pool: ir.Node, conv_name: str, conv: ir.Conv2d, in_shape: Shape) -> ir.Conv2d:
    """The one conv equal to ``conv`` after ``pool`` on an input of ``in_shape``. Where the
    pool's windows leave the input's last rows (columns) out, the conv is cropped to what the
    pool reads, so its zero padding stays padding."""
    _check_divisor(pool_name, pool, conv_name)
    if conv.crop is not None:
        raise FoldError(f"{_describe(pool_name, pool)} cannot fold into Conv2d {conv_name!r}, which another pool already cropped; "
                        "merge the two pools into one")
    axes, crop = [], []
    for axis, (first, second) in enumerate(zip(_pool_windows(pool), _conv_windows(conv))):
        size = in_shape[1 + axis]
        if hides_input(first, second, size) and hides_input(first, second, read_extent(first, size)):
            raise FoldError(f"{_describe(pool_name, pool)} cannot fold into Conv2d {conv_name!r} exactly: the conv's zero padding would hide input "
                            f"{'rows' if axis == 0 else 'columns'} that the pool's overlapping windows read; "
                            "use a pool whose windows do not overlap or a conv without padding")
        crop.append(read_extent(first, size) if hides_input(first, second, size) else size)
        composite, taps = compose(first, second)
        axes.append((composite, taps.T))
    (wy, ty), (wx, tx) = axes
    return ir.Conv2d(_widened(conv, pool, (ty, tx), (wy.kernel, wx.kernel)), conv.bias, (wy.stride, wx.stride), (wy.padding, wx.padding),
                     (wy.dilation, wx.dilation), conv.groups, None if tuple(crop) == tuple(in_shape[1:]) else tuple(crop))


def conv_before_pool(conv_name: str, conv: ir.Conv2d, pool_name: str, pool: ir.Node, in_shape: Shape) -> ir.Conv2d:
    """The one conv equal to ``pool`` after ``conv`` on an input of ``in_shape``."""
    _check_divisor(pool_name, pool, conv_name)
    axes = []
    for axis, (first, second) in enumerate(zip(_conv_windows(conv), _pool_windows(pool))):
        size = in_shape[1 + axis]
        if hides_input(first, second, size):
            raise FoldError(f"{_describe(pool_name, pool)} pads the currents of Conv2d {conv_name!r}, where the folded conv would read real input; "
                            "use padding 0 on the pool")
        reads = second.reads(first.out(size))
        if conv.bias is not None and conv.bias.any() and np.any((reads < 0) | (reads >= first.out(size))):
            raise FoldError(f"{_describe(pool_name, pool)} pads the currents of Conv2d {conv_name!r}, so its border windows sum fewer biases than "
                            "a folded conv adds; use padding 0 on the pool")
        axes.append(compose(first, second))
    (wy, ty), (wx, tx) = axes
    bias = None if conv.bias is None else (conv.bias * (math.prod(pool.kernel_size) * _pool_weight(pool))).astype(conv.bias.dtype)
    return ir.Conv2d(_widened(conv, pool, (ty, tx), (wy.kernel, wx.kernel)), bias, (wy.stride, wx.stride), (wy.padding, wx.padding),
                     (wy.dilation, wx.dilation), conv.groups)


def linear_after_pool(pool: ir.Node, linear: ir.Linear, in_shape: Shape) -> ir.Linear:
    """The Linear on ``flatten(x)`` equal to ``linear`` on ``flatten(pool(x))`` for ``x`` of ``in_shape``."""
    channels, height, width = in_shape
    windows = _pool_windows(pool)
    reads = [w.reads(size) for w, size in zip(windows, (height, width))]
    inside = [(r >= 0) & (r < size) for r, size in zip(reads, (height, width))]
    if isinstance(pool, ir.AvgPool2d) and not pool.count_include_pad:
        divisor = np.outer(inside[0].sum(axis=1), inside[1].sum(axis=1))
    else:
        divisor = np.full((len(reads[0]), len(reads[1])), 1.0 / _pool_weight(pool))
    weight = np.asarray(linear.weight, np.float64).reshape(-1, channels, *divisor.shape) / divisor
    out = np.zeros((weight.shape[0], channels, height, width))
    for ty in range(windows[0].kernel):
        oy = np.flatnonzero(inside[0][:, ty])
        for tx in range(windows[1].kernel):
            ox = np.flatnonzero(inside[1][:, tx])
            out[:, :, reads[0][oy, ty][:, None], reads[1][ox, tx][None, :]] += weight[:, :, oy[:, None], ox[None, :]]
    return ir.Linear(out.reshape(out.shape[0], -1).astype(linear.weight.dtype), linear.bias)


def linear_after_linear(first: ir.Linear, second: ir.Linear) -> ir.Linear:
    """``second`` after ``first``: ``W2 W1`` and ``W2 b1 + b2``."""
    w2 = np.asarray(second.weight, np.float64)
    bias = None if second.bias is None else np.asarray(second.bias, np.float64)
    if first.bias is not None:
        bias = w2 @ first.bias + (0.0 if bias is None else bias)
    dtype = second.weight.dtype
    return ir.Linear((w2 @ first.weight).astype(dtype), None if bias is None else bias.astype(dtype))


class _View:
    """Lookups on one graph for the fold rules."""

    def __init__(self, graph: Graph):
        self.graph, self.shapes, self.nodes = graph, graph.shapes(), graph.nodes

    def into(self, name: str) -> list[Edge]:
        return [e for e in self.graph.edges if e.dst == name]

    def out_of(self, name: str) -> list[Edge]:
        return [e for e in self.graph.edges if e.src == name]

    def sole_source(self, name: str) -> str | None:
        """The one source of ``name`` when it has exactly one (undelayed) input edge."""
        edges = self.into(name)
        return edges[0].src if len(edges) == 1 and not edges[0].delay else None

    def is_(self, name: str, cls: type | tuple[type, ...]) -> bool:
        return isinstance(self.nodes[name], cls)

    def rebuilt(self, nodes: dict[str, ir.Node], edges: list[Edge], orphans: tuple[str, ...], metadata: dict | None = None) -> Graph:
        """A graph of ``nodes`` and ``edges`` without those of ``orphans`` that nothing reads any more."""
        dead = {n for n in orphans if not any(e.src == n for e in edges)}
        return Graph({k: v for k, v in nodes.items() if k not in dead}, [e for e in edges if e.dst not in dead],
                     self.graph.metadata if metadata is None else metadata)


def _fold_conv_into_pool(view: _View, pool: str) -> Graph | None:
    """Conv2d -> pool: each conv whose only consumer is the pool takes the pool's place."""
    convs = view.into(pool)
    if not convs or any(e.delay or not view.is_(e.src, ir.Conv2d) or len(view.out_of(e.src)) != 1 for e in convs):
        return None
    nodes, edges = dict(view.nodes), [e for e in view.graph.edges if pool not in (e.src, e.dst)]
    for conv in (e.src for e in convs):
        in_shape = view.shapes[view.graph.inputs_of(conv)[0][0]]
        nodes[conv] = conv_before_pool(conv, nodes[conv], pool, nodes[pool], in_shape)
        edges += [dataclasses.replace(e, src=conv) for e in view.out_of(pool)]
    return view.rebuilt(nodes, edges, (pool,))


def _fold_pool_into_consumer(view: _View, pool: str) -> Graph | None:
    """pool -> Conv2d and pool -> Flatten -> Linear: the weight layer reads the pool's input."""
    src = view.sole_source(pool)
    if src is None:
        return None
    in_shape, node = view.shapes[src], view.nodes[pool]
    for edge in view.out_of(pool):
        consumer = edge.dst
        if view.sole_source(consumer) != pool:
            continue
        nodes, edges = dict(view.nodes), list(view.graph.edges)
        if view.is_(consumer, ir.Conv2d):
            folded = [consumer]
            nodes[consumer] = conv_after_pool(pool, node, consumer, nodes[consumer], in_shape)
        elif view.is_(consumer, ir.Flatten) and (readers := view.out_of(consumer)) and all(
                view.is_(r.dst, ir.Linear) and view.sole_source(r.dst) == consumer for r in readers):
            folded = [r.dst for r in readers]
            for reader in readers:
                nodes[reader.dst] = linear_after_pool(node, nodes[reader.dst], in_shape)
        else:
            continue
        edges[edges.index(edge)] = dataclasses.replace(edge, src=src)
        return view.rebuilt(nodes, edges, (pool,), _record_pool(view, pool, folded))
    return None


def _record_pool(view: _View, pool: str, layers: list[str]) -> dict:
    """The graph metadata with, under "pooled_inputs", the pool each weight layer absorbed: the
    weight shape and the (pooled) input shape it had before (what a chip that pools spikes in
    hardware, as Speck does, stores) and the product of the pool kernels folded into it."""
    node = view.nodes[pool]
    records = dict(view.graph.metadata.get("pooled_inputs", {}))
    for layer in layers:
        before = records.get(layer) or {"weight_shape": list(np.shape(view.nodes[layer].weight)), "input_shape": list(view.shapes[pool]),
                                        "pool": [1, 1], "stride": [1, 1]}
        records[layer] = {**before, "pool": [a * b for a, b in zip(before["pool"], node.kernel_size)],
                          "stride": [a * b for a, b in zip(before["stride"], node.stride)]}
    return {**view.graph.metadata, "pooled_inputs": records}


def _fold_linear_into_linear(view: _View, name: str) -> Graph | None:
    """Linear -> Linear: the second reads the first's inputs."""
    first = view.sole_source(name)
    if first is None or not view.is_(first, ir.Linear):
        return None
    nodes = {**view.nodes, name: linear_after_linear(view.nodes[first], view.nodes[name])}
    edges = [e for e in view.graph.edges if e.dst != name] + [dataclasses.replace(e, dst=name) for e in view.into(first)]
    return view.rebuilt(nodes, edges, (first,))


RULES: tuple[tuple[type | tuple[type, ...], Callable[[_View, str], Graph | None]], ...] = (
    (LINEAR_POOLS, _fold_conv_into_pool),
    (LINEAR_POOLS, _fold_pool_into_consumer),
    (ir.Linear, _fold_linear_into_linear),
)


def _fold_once(graph: Graph) -> Graph | None:
    view = _View(graph)
    for name in graph.topological_order():
        for cls, rule in RULES:
            if view.is_(name, cls) and (folded := rule(view, name)) is not None:
                return folded
    return None


def _refuse_max_over_currents(graph: Graph) -> None:
    for name in graph.of_type(ir.MaxPool2d):
        for src in (s for port in graph.inputs_of(name) for s in port):
            if isinstance(graph.nodes[src], (ir.Conv2d, ir.Linear)):
                raise FoldError(f"MaxPool2d {name!r} takes the max over the synaptic currents of {_describe(src, graph.nodes[src])}, which is not linear "
                                f"and which no spiking chip computes; pool the spikes instead: {src} -> LIF -> MaxPool2d "
                                "(snnTorch: Conv2d -> Leaky -> MaxPool2d)")


def fold(graph: Graph) -> Graph:
    """``graph`` with every foldable sum/average pool and Linear -> Linear pair folded into its
    weight layer (see the module docstring); the same function of the inputs, in float.
    Raises :class:`FoldError` for a fold that would not be exact and for a max over currents."""
    while (folded := _fold_once(graph)) is not None:
        graph = folded
    _refuse_max_over_currents(graph)
    return graph
