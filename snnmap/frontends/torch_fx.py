"""PyTorch -> IR: trace one timestep with torch.fx, keeping neurons as leaf modules.

The module's ``forward`` must take one timestep of per-sample inputs with a leading
batch axis; LIF layers (stateful) are not traced into. Supported: snnmap.nn.LIF,
torch Conv2d, Linear, MaxPool2d, AvgPool2d, Flatten, ReLU, Tanh, ``torch.cat``,
``torch.flatten``; Dropout and Identity pass through. Anything else is an error that
names it and lists what is supported.
"""

from __future__ import annotations

import operator
from collections.abc import Callable, Mapping

import numpy as np
import torch
import torch.nn.functional as F
from torch import fx, nn

from snnmap import nn as snn
from snnmap.errors import SnnmapError
from snnmap.ir import nodes as ir
from snnmap.ir.graph import Edge, Graph


class FrontendError(SnnmapError):
    """The model uses something the IR cannot represent."""


def _array(tensor: torch.Tensor | None) -> np.ndarray | None:
    return None if tensor is None else tensor.detach().cpu().numpy().copy()


def _torch_dim(dim: int, what: str) -> int:
    """A torch axis (batch first) as a per-sample IR axis."""
    if dim == 0:
        raise FrontendError(f"{what} acts on the batch axis (dim 0); only per-sample axes (dim >= 1) can map to hardware")
    return dim - 1 if dim > 0 else dim


def _conv2d(m: nn.Conv2d) -> ir.Node:
    if m.padding_mode != "zeros":
        raise FrontendError(f"Conv2d padding_mode={m.padding_mode!r} is not supported; use 'zeros'")
    padding = m.padding
    if isinstance(padding, str):
        total = [d * (k - 1) for d, k in zip(m.dilation, m.kernel_size)]
        if padding == "same" and any(t % 2 for t in total):
            raise FrontendError(f"Conv2d padding='same' with kernel {m.kernel_size} pads unevenly; use an odd kernel or explicit padding")
        padding = (0, 0) if padding == "valid" else tuple(t // 2 for t in total)
    return ir.Conv2d(_array(m.weight), _array(m.bias), m.stride, padding, m.dilation, m.groups)


def _pool_args(m) -> dict:
    if m.ceil_mode:
        raise FrontendError(f"{type(m).__name__}(ceil_mode=True) is not supported; use ceil_mode=False")
    return {"kernel_size": m.kernel_size, "stride": m.stride or m.kernel_size, "padding": m.padding}


def _maxpool2d(m: nn.MaxPool2d) -> ir.Node:
    if m.return_indices or np.any(np.asarray(m.dilation) != 1):
        raise FrontendError("MaxPool2d with dilation or return_indices is not supported")
    return ir.MaxPool2d(**_pool_args(m))


def _avgpool2d(m: nn.AvgPool2d) -> ir.Node:
    if m.divisor_override is not None:
        raise FrontendError("AvgPool2d(divisor_override=...) is not supported")
    return ir.AvgPool2d(**_pool_args(m), count_include_pad=m.count_include_pad)


def _flatten(start_dim: int, end_dim: int) -> ir.Node:
    return ir.Flatten(_torch_dim(start_dim, "flatten"), _torch_dim(end_dim, "flatten"))


def _lif(m: snn.LIF) -> ir.Node:
    return ir.LIF(alpha=_array(m.alpha), gain=_array(m.gain), v_threshold=_array(m.threshold),
                  v_reset=np.zeros((), _array(m.alpha).dtype), gain_mode=m.gain_mode)


MODULES: dict[type[nn.Module], Callable[[nn.Module], ir.Node | None]] = {
    snn.LIF: _lif,
    nn.Conv2d: _conv2d,
    nn.Linear: lambda m: ir.Linear(_array(m.weight), _array(m.bias)),
    nn.MaxPool2d: _maxpool2d,
    nn.AvgPool2d: _avgpool2d,
    nn.Flatten: lambda m: _flatten(m.start_dim, m.end_dim),
    nn.ReLU: lambda m: ir.ReLU(),
    nn.Tanh: lambda m: ir.Tanh(),
    nn.Identity: lambda m: None,
    nn.Dropout: lambda m: None,
}

FUNCTIONS: dict[Callable, str] = {
    torch.cat: "cat", torch.concat: "cat", torch.flatten: "flatten",
    torch.relu: "relu", F.relu: "relu", torch.tanh: "tanh", F.tanh: "tanh",
}
METHODS = ("flatten", "relu", "tanh")


class _Tracer(fx.Tracer):
    def is_leaf_module(self, m: nn.Module, qualname: str) -> bool:
        return isinstance(m, snn.LIF) or super().is_leaf_module(m, qualname)


def _supported() -> str:
    return ", ".join([t.__name__ for t in MODULES] + ["torch.cat", "torch.flatten", "relu", "tanh"])


def from_torch(model: nn.Module, input_shapes: Mapping[str, tuple[int, ...]] | None = None) -> Graph:
    """Lower one timestep of ``model`` to a validated IR Graph.

    ``input_shapes`` maps each ``forward`` argument to its per-sample shape; it defaults
    to ``model.input_shapes`` (the paper's models define it).
    """
    shapes = dict(input_shapes if input_shapes is not None else getattr(model, "input_shapes", {}))
    try:
        traced = _Tracer().trace(model)
    except Exception as exc:
        raise FrontendError(f"torch.fx cannot trace {type(model).__name__}.forward ({str(exc).splitlines()[0]}); "
                            "keep forward free of data-dependent Python control flow") from None
    nodes: dict[str, ir.Node] = {}
    edges: list[Edge] = []
    value: dict[fx.Node, str] = {}

    def add(fx_node: fx.Node, node: ir.Node | None, sources: list) -> None:
        if node is None:  # pass-through module
            value[fx_node] = value[sources[0]]
            return
        nodes[fx_node.name] = node
        value[fx_node] = fx_node.name
        for port, src in enumerate(sources):
            edges.append(Edge(value[src], fx_node.name, port))

    for fx_node in traced.nodes:
        op, target = fx_node.op, fx_node.target
        if op == "placeholder":
            if target not in shapes:
                raise FrontendError(f"no shape for input {target!r}: the module records no input shapes; set its input_shapes "
                                    f"attribute to {{'{target}': per-sample shape}} before saving it (or, in Python, pass that as "
                                    "input_shapes= to snnmap.compile)")
            nodes[target] = ir.Input(shapes[target])
            value[fx_node] = target
        elif op == "call_module":
            module = model.get_submodule(target)
            convert = MODULES.get(type(module))
            if convert is None:
                raise FrontendError(f"module {target!r} ({type(module).__name__}) is not supported; supported: {_supported()}")
            add(fx_node, convert(module), [_only_tensor_arg(fx_node)])
        elif op == "call_function" and FUNCTIONS.get(target) == "cat":
            tensors = fx_node.args[0]
            dim = fx_node.args[1] if len(fx_node.args) > 1 else fx_node.kwargs.get("dim", 0)
            add(fx_node, ir.Concat(axis=_torch_dim(dim, "torch.cat")), list(tensors))
        elif (op == "call_function" and target in FUNCTIONS) or (op == "call_method" and target in METHODS):
            kind = FUNCTIONS.get(target, target)
            args = fx_node.args[1:]
            if kind == "flatten":
                start = args[0] if args else fx_node.kwargs.get("start_dim", 0)
                end = args[1] if len(args) > 1 else fx_node.kwargs.get("end_dim", -1)
                node = _flatten(start, end)
            else:
                node = ir.ReLU() if kind == "relu" else ir.Tanh()
            add(fx_node, node, [fx_node.args[0]])
        elif op == "output":
            results = fx_node.args[0]
            results = list(results) if isinstance(results, (tuple, list)) else [results]
            for i, result in enumerate(results):
                name = "output" if len(results) == 1 else f"output_{i}"
                nodes[name] = ir.Output()
                edges.append(Edge(value[result], name))
        else:
            what = target if isinstance(target, str) else getattr(target, "__name__", repr(target))
            if target is operator.getitem:
                what = "indexing (getitem)"
            raise FrontendError(f"{op} {what!r} (at fx node {fx_node.name!r}) is not supported; supported: {_supported()}")
    metadata = {"frontend": "torch", "model": getattr(model, "kind", type(model).__name__)}
    for key in ("alpha", "gain", "input_encodings"):
        if getattr(model, key, None) is not None:
            metadata[key] = getattr(model, key)
    graph = Graph(nodes, edges, metadata)
    graph.shapes()
    return graph


def _only_tensor_arg(fx_node: fx.Node) -> fx.Node:
    if len(fx_node.args) != 1 or fx_node.kwargs or not isinstance(fx_node.args[0], fx.Node):
        raise FrontendError(f"module call {fx_node.target!r} must take exactly one tensor argument")
    return fx_node.args[0]
