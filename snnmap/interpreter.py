"""Float IR interpreter: runs a Graph over T timesteps, dense and batched.

It reads only the IR (no torch module) and evaluates each node with the torch
functional op of the same name, in the graph's dtype, so a faithful lowering
reproduces the source model's spikes bit for bit.
"""

from __future__ import annotations

from collections.abc import Iterable, Mapping
from dataclasses import dataclass

import numpy as np
import torch
import torch.nn.functional as F

from snnmap.errors import SnnmapError
from snnmap.ir import nodes as ir
from snnmap.ir.graph import Graph


@dataclass(frozen=True)
class FloatTrace:
    """Per-node values over time, each ``[T, B, *shape]``: the outputs and any recorded nodes."""

    outputs: dict[str, np.ndarray]
    recorded: dict[str, np.ndarray]


def _batch_axis(axis: int) -> int:
    return axis + 1 if axis >= 0 else axis


def _tensor(array: np.ndarray | None) -> torch.Tensor | None:
    return None if array is None else torch.from_numpy(np.ascontiguousarray(array))


class _Evaluator:
    """One timestep of every node; LIF membranes (and CUBA currents) persist between calls."""

    def __init__(self, graph: Graph):
        self.graph = graph
        self.order = graph.topological_order()
        self.inputs = {name: graph.port_sources(name) for name in self.order}
        self.delayed = {name: graph.port_sources(name, delayed=True) for name in self.order}
        self.previous: dict[str, torch.Tensor] = {}  # last step's values of recurrent sources
        self.params = {name: {k: _tensor(v) for k, v in node.arrays().items()} for name, node in graph.nodes.items()}
        self.membrane: dict[str, torch.Tensor] = {}
        self.current: dict[str, torch.Tensor] = {}

    def step(self, feeds: Mapping[str, torch.Tensor]) -> dict[str, torch.Tensor]:
        values: dict[str, torch.Tensor] = {}
        for name in self.order:
            node = self.graph.nodes[name]
            ports = {port: _sum(values[s] for s in sources) for port, sources in self.inputs[name].items()}
            like = next(iter(ports.values()), None)
            for port, sources in self.delayed[name].items():
                recurrent = [self.previous[s] if s in self.previous else self._at_rest(s, like) for s in sources]
                ports[port] = _sum([*([ports[port]] if port in ports else []), *recurrent])
            if getattr(node, "currents", 1) > 1:  # port k feeds current k; an unfed current gets no input
                args = [ports[k] if k in ports else torch.zeros_like(like) for k in range(node.currents)]
            else:
                args = [ports[k] for k in sorted(ports)]
            values[name] = feeds[name] if isinstance(node, ir.Input) else self._apply(name, node, args)
        self.previous = {s: values[s] for sources in self.delayed.values() for ss in sources.values() for s in ss}
        return values

    def _at_rest(self, name: str, like: torch.Tensor) -> torch.Tensor:
        """A recurrent source's value before the first step: its output on all-zero input
        (a weight layer's bias; the network starts from zero spikes)."""
        bias = self.params[name].get("bias")
        if bias is None:
            return torch.zeros_like(like)
        return torch.zeros_like(like) + bias.reshape((-1,) + (1,) * (like.ndim - 2))

    def _apply(self, name: str, node: ir.Node, args: list[torch.Tensor]) -> torch.Tensor:
        p = self.params[name]
        x = args[0]
        match node:
            case ir.Conv2d():
                x = x if node.crop is None else x[..., :node.crop[0], :node.crop[1]]
                return F.conv2d(x, p["weight"], p.get("bias"), node.stride, node.padding, node.dilation, node.groups)
            case ir.Linear():
                return F.linear(x, p["weight"], p.get("bias"))
            case ir.MaxPool2d():
                return F.max_pool2d(x, node.kernel_size, node.stride, node.padding)
            case ir.SumPool2d():
                return F.avg_pool2d(x, node.kernel_size, node.stride, node.padding, divisor_override=1)
            case ir.AvgPool2d():
                return F.avg_pool2d(x, node.kernel_size, node.stride, node.padding, count_include_pad=node.count_include_pad)
            case ir.Flatten():
                return x.flatten(_batch_axis(node.start_dim), _batch_axis(node.end_dim))
            case ir.Concat():
                return torch.cat(args, dim=_batch_axis(node.axis))
            case ir.LIF() if node.currents > 1:
                i = self.current.get(name)
                i = self.current[name] = torch.stack(args) if i is None else p["alpha_syn"].reshape(-1, *(1,) * x.ndim) * i + torch.stack(args)
                return self._fire(name, node, p, i.sum(dim=0))
            case ir.LIF() | ir.LI():
                if node.alpha_syn.any():
                    i = self.current.get(name)
                    x = self.current[name] = x if i is None else p["alpha_syn"] * i + x
                return self._fire(name, node, p, x)
            case ir.ReLU():
                return torch.relu(x)
            case ir.Tanh():
                return torch.tanh(x)
            case ir.Output():
                return x
        raise SnnmapError(f"the interpreter cannot run op {node.op}")

    def _fire(self, name: str, node: ir.LIF | ir.LI, p: dict, x: torch.Tensor) -> torch.Tensor:
        """The membrane update on input ``x``; a LIF's spikes and reset, an LI's membrane."""
        v = self.membrane.get(name)
        v = torch.zeros_like(x) if v is None else v
        v = p["alpha"] * v + p["gain"] * x
        if isinstance(node, ir.LI):
            self.membrane[name] = v
            return v
        spikes = (v >= p["v_threshold"]).to(x.dtype)
        self.membrane[name] = v * (1.0 - spikes) + p["v_reset"] * spikes
        return spikes


def _sum(tensors: Iterable[torch.Tensor]) -> torch.Tensor:
    tensors = iter(tensors)
    total = next(tensors)
    for t in tensors:
        total = total + t
    return total


def run_graph(graph: Graph, inputs: Mapping[str, np.ndarray | torch.Tensor], record: Iterable[str] | bool = False) -> FloatTrace:
    """Run ``graph`` from zero state over inputs ``{input name: [T, B, *shape]}``.

    ``record`` names nodes whose values to keep (``True``: all of them).
    """
    shapes = graph.shapes()
    feeds = {name: torch.as_tensor(value) for name, value in inputs.items()}
    if set(feeds) != set(graph.input_names):
        raise SnnmapError(f"inputs {sorted(feeds)} do not match the graph's inputs {graph.input_names}")
    lengths = {(t.shape[0], t.shape[1]) if t.ndim >= 2 else None for t in feeds.values()}
    for name, t in feeds.items():
        if tuple(t.shape[2:]) != shapes[name] or len(lengths) != 1:
            raise SnnmapError(f"input {name!r} has shape {list(t.shape)}; expected [T, B, {', '.join(map(str, shapes[name]))}] with T and B shared by all inputs")
    keep = list(graph.nodes) if record is True else list(record or [])
    wanted = set(graph.output_names) | set(keep)
    evaluator = _Evaluator(graph)
    steps: dict[str, list[torch.Tensor]] = {name: [] for name in wanted}
    with torch.no_grad():
        for t in range(lengths.pop()[0]):
            values = evaluator.step({name: feed[t] for name, feed in feeds.items()})
            for name in wanted:
                steps[name].append(values[name])
    stacked = {name: torch.stack(v).numpy() for name, v in steps.items()}
    return FloatTrace({k: stacked[k] for k in graph.output_names}, {k: stacked[k] for k in keep})
