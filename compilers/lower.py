"""Lowering: float IR Graph -> SpikingGraph (populations fed by projections).

Every LIF becomes a population fed by the weight layers (Conv2d, Linear, SumPool2d,
AvgPool2d) that sum into it, and by a Linear or Conv2d on its own or a later layer's
spikes through a recurrent edge (a projection with delay 1); an LI becomes a ``readout`` population, a LIF
that never fires whose membrane is the output; a MaxPool2d on spikes becomes a population of OR neurons
(unit weights, threshold 1, alpha 0: on binary input, ``sum >= 1`` is the max); Flatten
and Concat become index maps inside the projections. What hardware cannot run is an
error naming the node.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Mapping

import numpy as np

from snnmap.compilers.qgraph import Encoding, InputPort, Population, Projection, SpikingGraph
from snnmap.errors import SnnmapError
from snnmap.ir import nodes as ir
from snnmap.ir.graph import Graph

WEIGHT_OPS = (ir.Conv2d, ir.Linear, ir.SumPool2d, ir.AvgPool2d)


class LoweringError(SnnmapError):
    """The graph has a construct the hardware path cannot map."""


def _full(array: np.ndarray, shape) -> np.ndarray:
    return np.broadcast_to(np.asarray(array, np.float64), shape).copy()


class _Lowering:
    def __init__(self, graph: Graph, encodings: Mapping[str, Encoding]):
        self.graph, self.shapes = graph, graph.shapes()
        self.sources: list[str] = []  # populations and inputs, in evaluation order
        self.inputs: dict[str, InputPort] = {}
        self.populations: dict[str, Population] = {}
        self.projections: list[Projection] = []
        self.origins: dict[str, tuple[np.ndarray, np.ndarray]] = {}
        self.recurrent: list[tuple[str, str]] = []  # (delayed source, LIF), lowered last
        self.encodings = encodings

    def run(self) -> SpikingGraph:
        outputs = {}
        for name in self.graph.topological_order():
            node = self.graph.nodes[name]
            match node:
                case ir.Input():
                    self._add_source(name)
                    self.inputs[name] = InputPort(name, self.shapes[name], self.encodings.get(name, "spikes"))
                case ir.LIF() | ir.LI():
                    self._lif(name, node)
                case ir.MaxPool2d():
                    self._maxpool(name, node)
                case ir.Output():
                    (src,) = self._single_source(name)
                    if src not in self.populations:
                        raise LoweringError(f"output {name!r} is fed by {self._describe(src)}; the network must end in a LIF layer")
                    outputs[name] = src
                case ir.ReLU() | ir.Tanh():
                    raise LoweringError(f"node {name!r} ({node.op}) is not spiking: compile the SNN; a CNN twin's MACs come from the SNN's report")
                case ir.Flatten() | ir.Concat() | ir.Conv2d() | ir.Linear() | ir.SumPool2d() | ir.AvgPool2d():
                    pass  # consumed by the LIF or pool that reads them
                case _:
                    raise LoweringError(f"node {name!r} ({node.op}) cannot be mapped to hardware")
        self._recurrent_edges()
        self._check_consumers()
        metadata = dict(self.graph.metadata)
        return SpikingGraph(self.inputs, self.populations, tuple(self.projections), outputs, metadata)

    def _add_source(self, name: str) -> None:
        shape = self.shapes[name]
        self.origins[name] = (np.full(shape, len(self.sources), np.int32), np.arange(int(np.prod(shape))).reshape(shape))
        self.sources.append(name)

    def _single_source(self, name: str) -> list[str]:
        ports = self.graph.inputs_of(name)
        if len(ports) != 1 or len(ports[0]) != 1:
            raise LoweringError(f"node {name!r} ({self.graph.nodes[name].op}) must have exactly one input")
        return ports[0]

    def _describe(self, name: str) -> str:
        return f"{self.graph.nodes[name].op} {name!r}"

    def _origin(self, name: str) -> tuple[np.ndarray, np.ndarray]:
        """(source id, flat neuron index) of every element of node ``name``'s output."""
        if name in self.origins:
            return self.origins[name]
        node = self.graph.nodes[name]
        match node:
            case ir.Flatten():
                (src,) = self._single_source(name)
                ids, flat = self._origin(src)
                origin = ids.reshape(self.shapes[name]), flat.reshape(self.shapes[name])
            case ir.Concat():
                parts = [self._origin(ports[0]) for ports in self.graph.inputs_of(name)]
                origin = tuple(np.concatenate([p[i] for p in parts], axis=node.axis) for i in range(2))
            case _:
                raise LoweringError(f"{self._describe(name)} feeds a weight layer but is not a spike source; "
                                    "weight layers must read LIF, MaxPool2d or Input outputs (through Flatten/Concat)")
        self.origins[name] = origin
        return origin

    def _lif(self, name: str, node: ir.LIF | ir.LI) -> None:
        """A LIF, or an LI readout (a population that never fires: threshold +inf)."""
        shape = self.shapes[name]
        readout = isinstance(node, ir.LI)
        kind = node.op
        if readout:
            node = ir.LIF(node.alpha, node.gain, np.full((), np.inf, np.float32), alpha_syn=node.alpha_syn)
        if not np.all(node.v_reset == 0):
            raise LoweringError(f"{kind} {name!r} resets to {node.v_reset}; hardware targets reset to 0")
        alphas = np.unique(node.alpha)
        per_current = [node.alpha_syn] if node.currents == 1 else list(node.alpha_syn)  # [C] holds one decay per current
        current_alphas = [np.unique(a) for a in per_current]
        if alphas.size != 1 or any(a.size != 1 for a in current_alphas):
            raise LoweringError(f"{kind} {name!r} has per-neuron {'alpha' if alphas.size != 1 else 'alpha_syn'}; targets take one decay per layer")
        current_alphas = [float(a[0]) for a in current_alphas]
        for a in current_alphas:
            if not 0 <= a <= 1:
                raise LoweringError(f"{kind} {name!r} has a current decay alpha_syn {a:g} outside [0, 1]")
        for field in ("gain", "v_threshold"):
            per_channel = _full(getattr(node, field), shape).reshape(shape[0], -1)
            if np.any(per_channel != per_channel[:, :1]):
                raise LoweringError(f"{kind} {name!r} has a {field} that varies within an output channel; targets take one per channel")
        if np.any(node.gain < 0) or np.any(node.v_threshold <= 0) or not np.all(np.isfinite(node.alpha)) or (np.isinf(node.v_threshold).any() and not readout):
            raise LoweringError(f"{kind} {name!r} needs gain >= 0, v_threshold > 0 and a finite alpha")
        bias = np.zeros(shape)
        for port, sources in self.graph.port_sources(name).items():
            for src in sources:
                op = self.graph.nodes[src]
                if not isinstance(op, WEIGHT_OPS):
                    raise LoweringError(f"{kind} {name!r} is fed by {self._describe(src)}; a LIF must follow Conv2d, Linear, SumPool2d or AvgPool2d")
                if self.shapes[src] != shape:
                    raise LoweringError(f"{kind} {name!r} has shape {shape} but its input {src!r} has {self.shapes[src]}")
                bias += self._current_bias(src, self._weight_op(src, op, name, port), port)
        self.populations[name] = Population(name, shape, "readout" if readout else "lif", float(alphas[0]), _full(node.gain, shape),
                                            _full(node.v_threshold, shape), bias, current_alphas[0], tuple(current_alphas[1:]))
        self._add_source(name)
        self.recurrent += [(src, name, port) for port, sources in self.graph.port_sources(name, delayed=True).items() for src in sources]

    def _current_bias(self, layer: str, bias: np.ndarray, current: int) -> np.ndarray:
        """A weight layer's bias, which a population takes on its first current only."""
        if current and np.any(bias):
            raise LoweringError(f"{self._describe(layer)} has a bias and feeds synaptic current {current}; a bias enters current 0 only, "
                                "so move it to a layer on port 0 (or drop it)")
        return bias

    def _recurrent_edges(self) -> None:
        """Delayed projections, once every population exists: a Linear or Conv2d on spikes of
        the same or a later population (feedback), closing a cycle."""
        order = {name: i for i, name in enumerate(self.populations)}
        for src, name, port in self.recurrent:
            op = self.graph.nodes[src]
            if not isinstance(op, (ir.Conv2d, ir.Linear)):
                raise LoweringError(f"recurrent edge {src} -> {name}: a delayed input must be a Linear or Conv2d on spikes, not {self._describe(src)}")
            first = len(self.projections)
            self.populations[name].bias[...] += self._current_bias(src, self._weight_op(src, op, name, port), port)
            added = self.projections[first:]
            early = [p.src for p in added if order.get(p.src, -1) < order[name]]
            if early:
                raise LoweringError(f"recurrent edge {src} -> {name}: it reads {early[0]!r}, which comes before {name!r}, so the delay "
                                    "closes no cycle; use delay 0 for a feed-forward edge")
            self.projections[first:] = [dataclasses.replace(p, delay=1) for p in added]

    def _maxpool(self, name: str, node: ir.MaxPool2d) -> None:
        (src,) = self._single_source(name)
        if src not in self.populations and self.inputs.get(src, InputPort("", (), "dense")).encoding != "spikes":
            raise LoweringError(f"MaxPool2d {name!r} reads {self._describe(src)}; max pooling maps to OR neurons only on spikes")
        shape = self.shapes[name]
        pool = ir.SumPool2d(node.kernel_size, node.stride, node.padding)
        self._weight_op_from(name, pool, src_name=src, dst=name, weight_scale=1.0)
        ones = np.ones(shape)
        self.populations[name] = Population(name, shape, "pool", 0.0, ones, ones, np.zeros(shape))
        self._add_source(name)

    def _weight_op(self, name: str, op: ir.Node, dst: str, current: int = 0) -> np.ndarray:
        """Add the projections of weight layer ``name`` into synaptic current ``current`` of ``dst``;
        return its bias broadcast to dst."""
        (src,) = self._single_source(name)
        shape = self.shapes[dst]
        first = len(self.projections)
        if isinstance(op, ir.AvgPool2d):
            if not op.count_include_pad and any(op.padding):
                raise LoweringError(f"AvgPool2d {name!r} with count_include_pad=False and padding divides unevenly at borders; use count_include_pad=True")
            self._weight_op_from(name, op, src, dst, 1.0 / float(np.prod(op.kernel_size)))
        elif isinstance(op, ir.SumPool2d):
            self._weight_op_from(name, op, src, dst, 1.0)
        else:
            self._weight_op_from(name, op, src, dst, None)
        if current:
            self.projections[first:] = [dataclasses.replace(p, current=current) for p in self.projections[first:]]
        if isinstance(op, (ir.AvgPool2d, ir.SumPool2d)) or op.bias is None:
            return np.zeros(shape)
        return _full(op.bias.reshape((-1,) + (1,) * (len(shape) - 1)), shape)

    def _weight_op_from(self, name: str, op: ir.Node, src_name: str, dst: str, weight_scale: float | None) -> None:
        ids, flat = self._origin(src_name)
        for array in op.arrays().values():
            if not np.all(np.isfinite(array)):
                raise LoweringError(f"{self._describe(name)} has non-finite weights (NaN or inf); fix the model's weights")
        dense = [self.sources[i] for i in np.unique(ids) if self.sources[i] in self.inputs and self.inputs[self.sources[i]].encoding == "dense"]
        if dense and not isinstance(op, ir.Linear):
            raise LoweringError(f"{self._describe(name)} reads the real-valued input {dense[0]!r}; dense inputs may only feed Linear layers (charged as MACs)")
        if isinstance(op, ir.Linear):
            sources = list(dict.fromkeys(ids.ravel().tolist()))
            for source in sources:
                columns = np.flatnonzero(ids == source)
                index = flat[columns]
                src = self.sources[source]
                identity = index.size == int(np.prod(self.shapes[src])) and np.array_equal(index, np.arange(index.size))
                label = name if len(sources) == 1 else f"{name}[{src}]"
                self.projections.append(Projection(label, name, src, dst, "linear", np.asarray(op.weight[:, columns], np.float64),
                                                   None if identity else index))
            return
        # conv2d / sumpool: each input channel must be a whole channel of one spatial source
        for source, channels, src_channels in self._channel_groups(name, ids, flat):
            src = self.sources[source]
            label = name if len(channels) == ids.shape[0] else f"{name}[{src}]"
            identity = np.array_equal(src_channels, np.arange(self.shapes[src][0])) if len(self.shapes[src]) == 3 else False
            index = None if identity else src_channels
            if isinstance(op, ir.Conv2d):
                if op.groups != 1 and index is not None:
                    raise LoweringError(f"grouped Conv2d {name!r} cannot read concatenated or selected channels")
                weight = op.weight if op.groups != 1 else op.weight[:, channels]
                projection = Projection(label, name, src, dst, "conv2d", np.asarray(weight, np.float64), index,
                                        op.stride, op.padding, op.dilation, op.groups, tuple(op.weight.shape[2:]), crop=op.crop)
            else:
                if len(channels) != ids.shape[0]:
                    raise LoweringError(f"pooling {name!r} cannot read concatenated channels")
                projection = Projection(label, name, src, dst, "sumpool", np.asarray(weight_scale, np.float64), index,
                                        op.stride, op.padding, kernel_size=op.kernel_size)
            self.projections.append(projection)

    def _channel_groups(self, name: str, ids: np.ndarray, flat: np.ndarray):
        if ids.ndim != 3:
            raise LoweringError(f"{self._describe(name)} needs a [C, H, W] input")
        _, height, width = ids.shape
        groups: dict[int, tuple[list[int], list[int]]] = {}
        for c in range(ids.shape[0]):
            source = int(ids[c, 0, 0])
            src_shape = self.shapes[self.sources[source]]
            start = int(flat[c, 0, 0])
            if (len(src_shape) != 3 or src_shape[1:] != (height, width) or np.any(ids[c] != source)
                    or start % (height * width) or not np.array_equal(flat[c].ravel(), np.arange(start, start + height * width))):
                raise LoweringError(f"{self._describe(name)} reads channel {c} that is not a whole channel of a [C, {height}, {width}] spike source")
            chans, src_chans = groups.setdefault(source, ([], []))
            chans.append(c)
            src_chans.append(start // (height * width))
        return [(source, np.array(c), np.array(s)) for source, (c, s) in groups.items()]

    def _check_consumers(self) -> None:
        consumers = {}
        for edge in self.graph.edges:
            consumers.setdefault(edge.src, []).append(edge.dst)
        for name, node in self.graph.nodes.items():
            if isinstance(node, WEIGHT_OPS):
                bad = [c for c in consumers.get(name, []) if not isinstance(self.graph.nodes[c], (ir.LIF, ir.LI))]
                if bad:
                    raise LoweringError(f"{self._describe(name)} feeds {self._describe(bad[0])}; a weight layer's output must go into a LIF or LI layer")


def lower(graph: Graph, encodings: Mapping[str, Encoding] | None = None) -> SpikingGraph:
    """Lower a validated float Graph; ``encodings`` marks inputs as "spikes" (default) or "dense"."""
    unknown = set(encodings or {}) - set(graph.input_names)
    if unknown:
        raise LoweringError(f"encodings name unknown inputs {sorted(unknown)}; the graph's inputs are {graph.input_names}")
    return _Lowering(graph, encodings or {}).run()
