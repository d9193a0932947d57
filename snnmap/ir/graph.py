"""The float IR graph: named nodes, port-addressed edges, shape inference, validation."""

from __future__ import annotations

import dataclasses
import graphlib
import math
from collections.abc import Mapping
from dataclasses import dataclass, field
from types import MappingProxyType
from typing import Any

import numpy as np

from snnmap.errors import SnnmapError
from snnmap.ir import nodes as n
from snnmap.ir.nodes import Node, Shape


class IRError(SnnmapError):
    """The graph is malformed: shape mismatch, dangling edge, unsupported op, ..."""


@dataclass(frozen=True)
class Edge:
    """Data flows from ``src`` into input ``port`` of ``dst`` (ports matter for Concat).

    ``delay`` 1 makes it a recurrent edge: ``dst`` at step k reads ``src``'s value of step
    k - 1 (at step 0, ``src`` on all-zero input: a weight layer's bias), so it may close a
    cycle; it must end in a LIF.
    """

    src: str
    dst: str
    port: int = 0
    delay: int = 0


@dataclass(frozen=True, eq=False)
class Graph:
    """Nodes in insertion order and the edges between them; ``metadata`` is JSON-like."""

    nodes: Mapping[str, Node]
    edges: tuple[Edge, ...]
    metadata: Mapping[str, Any] = field(default_factory=dict)

    def __post_init__(self) -> None:
        object.__setattr__(self, "nodes", MappingProxyType(dict(self.nodes)))
        object.__setattr__(self, "edges", tuple(self.edges))
        object.__setattr__(self, "metadata", MappingProxyType(dict(self.metadata)))

    def __eq__(self, other: object) -> bool:
        if not isinstance(other, Graph):
            return NotImplemented
        edges = lambda g: sorted(dataclasses.astuple(e) for e in g.edges)  # noqa: E731 (edge order carries no meaning)
        return (list(self.nodes) == list(other.nodes) and all(self.nodes[k] == other.nodes[k] for k in self.nodes)
                and edges(self) == edges(other) and dict(self.metadata) == dict(other.metadata))

    __hash__ = None  # type: ignore[assignment]

    def port_sources(self, name: str, delayed: bool = False) -> dict[int, list[str]]:
        """Sources feeding ``name`` by port number: the same-step ones, or with ``delayed`` the
        recurrent ones (previous-step values)."""
        ports: dict[int, list[str]] = {}
        for edge in self.edges:
            if edge.dst == name and bool(edge.delay) == delayed:
                ports.setdefault(edge.port, []).append(edge.src)
        return dict(sorted(ports.items()))

    def inputs_of(self, name: str) -> list[list[str]]:
        """Same-step sources feeding ``name``, grouped by port (port i at index i)."""
        return list(self.port_sources(name).values())

    def delayed_inputs_of(self, name: str) -> list[str]:
        """Sources whose previous-step values feed ``name`` (recurrent edges, any port)."""
        return [e.src for e in self.edges if e.dst == name and e.delay]

    def of_type(self, cls: type[Node]) -> list[str]:
        return [name for name, node in self.nodes.items() if isinstance(node, cls)]

    @property
    def input_names(self) -> list[str]:
        return self.of_type(n.Input)

    @property
    def output_names(self) -> list[str]:
        return self.of_type(n.Output)

    def topological_order(self) -> list[str]:
        """Node names so that every node follows its sources (insertion order breaks ties)."""
        try:
            return stable_topological_order(list(self.nodes), [(e.src, e.dst) for e in self.edges if not e.delay])
        except graphlib.CycleError as exc:
            cycle = " -> ".join(exc.args[1][::-1])
            raise IRError(f"cycle through {cycle} without a delay: mark the edge that closes it as recurrent (Edge(..., delay=1))") from None

    def shapes(self) -> dict[str, Shape]:
        """Validate the graph and return every node's per-sample output shape."""
        return infer_shapes(self)


def stable_topological_order(names: list[str], edges: list[tuple[str, str]]) -> list[str]:
    """``names`` ordered so that every edge's source comes before its target, ties kept in
    the given order; raises :class:`graphlib.CycleError` on a cycle."""
    sorter = graphlib.TopologicalSorter({name: [] for name in names})
    for src, dst in edges:
        sorter.add(dst, src)
    sorter.prepare()
    rank = {name: i for i, name in enumerate(names)}
    order: list[str] = []
    while sorter.is_active():
        ready = sorted(sorter.get_ready(), key=rank.__getitem__)
        order.extend(ready)
        sorter.done(*ready)
    return order


def infer_shapes(graph: Graph) -> dict[str, Shape]:
    """Check structure and shapes; raise :class:`IRError` naming the node and the problem."""
    _check_structure(graph)
    shapes: dict[str, Shape] = {}
    for name in graph.topological_order():
        node = graph.nodes[name]
        port_shapes = []
        for port, sources in enumerate(graph.inputs_of(name)):
            distinct = {shapes[s] for s in sources}
            if len(distinct) > 1:
                raise IRError(f"node {name!r} ({node.op}): inputs summed on port {port} have different shapes {sorted(distinct)}")
            port_shapes.append(distinct.pop())
        try:
            shapes[name] = _output_shape(node, port_shapes)
        except _ShapeError as exc:
            raise IRError(f"node {name!r} ({node.op}): {exc}") from None
    for edge in graph.edges:
        if edge.delay and shapes[edge.src] != shapes[edge.dst]:
            raise IRError(f"recurrent edge {edge.src} -> {edge.dst}: {edge.src!r} has shape {list(shapes[edge.src])}, "
                          f"{edge.dst!r} {list(shapes[edge.dst])}; a delayed input is summed into the neurons' input and must match")
    return {name: shapes[name] for name in graph.nodes}


def _check_structure(graph: Graph) -> None:
    for name, node in graph.nodes.items():
        if not isinstance(node, Node) or type(node) not in n.NODE_TYPES.values():
            raise IRError(f"node {name!r}: unsupported op {type(node).__name__}; supported: {', '.join(n.NODE_TYPES)}")
    for edge in graph.edges:
        for end in (edge.src, edge.dst):
            if end not in graph.nodes:
                raise IRError(f"dangling edge {edge.src} -> {edge.dst}: no node named {end!r}")
        if isinstance(graph.nodes[edge.src], n.Output):
            raise IRError(f"edge {edge.src} -> {edge.dst}: an Output node cannot feed other nodes")
        if isinstance(graph.nodes[edge.src], n.LI) and not isinstance(graph.nodes[edge.dst], n.Output):
            raise IRError(f"edge {edge.src} -> {edge.dst}: an LI readout's membrane is not a spike; it may only feed an Output")
        if edge.delay not in (0, 1) or (edge.delay and (not isinstance(graph.nodes[edge.dst], n.LIF) or edge.port >= graph.nodes[edge.dst].currents)):
            raise IRError(f"edge {edge.src} -> {edge.dst}: delay {edge.delay!r}; a delay is 0, or 1 on an edge into a LIF's port 0 "
                          "(or, for a LIF with several currents, the port of one of them)")
    if not graph.input_names or not graph.output_names:
        raise IRError("the graph needs at least one Input and one Output node")
    for name, node in graph.nodes.items():
        ports = sorted({e.port for e in graph.edges if e.dst == name})
        if node.ports == 0 and ports:
            raise IRError(f"node {name!r} (Input) cannot have incoming edges")
        if node.ports != 0 and not ports:
            raise IRError(f"node {name!r} ({node.op}) has no input edge")
        if node.ports != 0 and all(e.delay for e in graph.edges if e.dst == name):
            raise IRError(f"node {name!r} ({node.op}) has only recurrent inputs; it needs a same-step input as well")
        currents = getattr(node, "currents", 1)
        if currents > 1 and not set(ports) <= set(range(currents)):
            raise IRError(f"node {name!r} ({node.op}) has {currents} synaptic currents, fed on ports 0..{currents - 1}; got ports {ports}")
        if node.ports == 1 and currents == 1 and ports != [0]:
            raise IRError(f"node {name!r} ({node.op}) takes one input on port 0, got ports {ports}")
        if node.ports == -1:
            if ports != list(range(len(ports))):
                raise IRError(f"node {name!r} ({node.op}): input ports must be 0..{len(ports) - 1} without gaps, got {ports}")
            if any(sum(e.dst == name and e.port == p for e in graph.edges) != 1 for p in ports):
                raise IRError(f"node {name!r} ({node.op}) needs exactly one edge per port")


class _ShapeError(ValueError):
    pass


def _require(condition: bool, message: str) -> None:
    if not condition:
        raise _ShapeError(message)


def _window_out(size: int, kernel: int, stride: int, padding: int, dilation: int = 1) -> int:
    return (size + 2 * padding - dilation * (kernel - 1) - 1) // stride + 1


def _spatial(node, shape: Shape, kernel: tuple[int, int], dilation=(1, 1)) -> Shape:
    _require(len(shape) == 3, f"expects a [C, H, W] input, got {list(shape)}")
    _require(min(node.stride) > 0 and min(node.padding) >= 0, "stride must be positive and padding non-negative")
    out = tuple(_window_out(shape[i + 1], kernel[i], node.stride[i], node.padding[i], dilation[i]) for i in range(2))
    _require(min(out) > 0, f"kernel {list(kernel)} does not fit the input {list(shape[1:])} with padding {list(node.padding)}")
    return out


def _check_bias(bias: np.ndarray | None, size: int) -> None:
    _require(bias is None or bias.shape == (size,), f"bias has shape {None if bias is None else list(bias.shape)}, expected [{size}]")


def _output_shape(node: Node, inputs: list[Shape]) -> Shape:
    shape = inputs[0] if inputs else None
    match node:
        case n.Input():
            _require(len(node.shape) > 0 and min(node.shape) > 0, f"shape {list(node.shape)} must be non-empty and positive")
            return node.shape
        case n.Conv2d():
            w = node.weight
            _require(w.ndim == 4, f"weight must be [C_out, C_in/groups, kH, kW], got {list(w.shape)}")
            _require(node.groups > 0 and w.shape[0] % node.groups == 0, f"groups {node.groups} must divide C_out {w.shape[0]}")
            _require(len(shape) == 3 and shape[0] == w.shape[1] * node.groups,
                     f"input has {shape[0] if len(shape) == 3 else list(shape)} channels, weight expects {w.shape[1] * node.groups}")
            _require(min(node.dilation) > 0, "dilation must be positive")
            _check_bias(node.bias, w.shape[0])
            if node.crop is not None:
                _require(0 < min(node.crop) and all(c <= s for c, s in zip(node.crop, shape[1:])), f"crop {list(node.crop)} must lie within the input {list(shape[1:])}")
                shape = (shape[0], *node.crop)
            return (w.shape[0], *_spatial(node, shape, w.shape[2:], node.dilation))
        case n.Linear():
            w = node.weight
            _require(w.ndim == 2, f"weight must be [out, in], got {list(w.shape)}")
            _require(len(shape) == 1, f"expects a flat input, got shape {list(shape)}; add a Flatten before it")
            _require(shape[0] == w.shape[1], f"input has {shape[0]} features, weight expects {w.shape[1]}")
            _check_bias(node.bias, w.shape[0])
            return (w.shape[0],)
        case n.MaxPool2d() | n.SumPool2d() | n.AvgPool2d():
            _require(all(2 * p <= k for p, k in zip(node.padding, node.kernel_size)), "padding must be at most half the kernel")
            spatial = _spatial(node, shape, node.kernel_size)
            return (shape[0], *spatial)
        case n.Flatten():
            rank = len(shape)
            start, end = (d + rank if d < 0 else d for d in (node.start_dim, node.end_dim))
            _require(0 <= start <= end < rank, f"dims {node.start_dim}..{node.end_dim} are out of range for shape {list(shape)}")
            return (*shape[:start], math.prod(shape[start:end + 1]), *shape[end + 1:])
        case n.Concat():
            rank = len(shape)
            axis = node.axis + rank if node.axis < 0 else node.axis
            _require(0 <= axis < rank, f"axis {node.axis} is out of range for shape {list(shape)}")
            rest = {s[:axis] + s[axis + 1:] for s in inputs}
            _require(all(len(s) == rank for s in inputs) and len(rest) == 1, f"inputs {[list(s) for s in inputs]} differ off axis {node.axis}")
            return (*shape[:axis], sum(s[axis] for s in inputs), *shape[axis + 1:])
        case n.LIF() | n.LI():
            currents = getattr(node, "currents", 1)
            _require(currents >= 1, f"currents = {currents}; a LIF has at least one synaptic current")
            _require(len(set(inputs)) == 1, f"its ports have different shapes {sorted(set(inputs))}; every current takes the layer's shape")
            for name, value in node.arrays().items():
                if name == "alpha_syn" and currents > 1:
                    _require(value.shape == (currents,), f"alpha_syn has shape {list(value.shape)}; use one decay per current, shape [{currents}]")
                else:
                    _require(value.shape in ((), shape), f"{name} has shape {list(value.shape)}; use a scalar or the layer shape {list(shape)}")
            return shape
        case n.ReLU() | n.Tanh() | n.Output():
            return shape
    raise _ShapeError(f"unsupported op {node.op}")
