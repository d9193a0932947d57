r"""IR -> NIR: write a Graph as a NIR 1.x graph; the inverse of :mod:`snnmap.frontends.nir`.

Shapes are per sample (no batch axis); every neuron parameter is broadcast to its
layer's full shape (float64, so that alpha and gain survive the round trip through tau
and r exactly); Conv2d input shapes and every node's input/output types are set.

==========  ================================================================================
snnmap IR   NIR
==========  ================================================================================
Linear      Affine (with bias) or Linear
Conv2d      Conv2d (no bias: a zero bias)
LIF         alpha < 1: LIF with tau = dt/(1-alpha) (euler) or -dt/ln(alpha) (exact),
            r = gain/(1-alpha), v_leak = 0; alpha = 1: IF with r = gain/dt. The gain mode
            is kept (see below).
MaxPool2d   SumPool2d then LIF(tau=dt, r=1, v_leak=0, v_threshold=0.5, v_reset=0) named
            ``NAME.max``: on spikes the window sum is an integer and fires iff >= 1.
Concat      split: each Linear/Conv2d it feeds becomes one part per port, ``LAYER.PORT``,
            holding that port's weight columns (the bias on part 0); the parts sum into the
            layer's consumers; snnmap merges them back.
==========  ================================================================================

The graph's metadata holds one JSON string, ``snnmap``: dt, the discretisation, the node
and edge order, the gain modes, the max pools and split Concats, and the Graph's own metadata, so
that reading the file back gives the same Graph. Nodes carry no metadata of their own and
v_reset is written only where it is not 0, so that nir 1.0.0-1.0.4 readers (whose Linear,
Conv2d and LIF lack those fields) load the files too. NIR has no subtractive reset and
snnmap's IR has none to export; ReLU and Tanh (the CNN twin) are refused.
"""

from __future__ import annotations

import dataclasses
import io
import json
from pathlib import Path
from typing import Any

import numpy as np

from snnmap.atomic import atomic_write
from snnmap.frontends.nir import DEFAULT_DT, MAXPOOL_THRESHOLD, Discretisation, NIRError, check_time, tau_of
from snnmap.ir import nodes as ir
from snnmap.ir.graph import Graph

NodeDict = dict[str, Any]


def _nir():
    try:
        import nir
    except ImportError:
        raise NIRError("exporting NIR needs the nir package: pip install 'snnmap[nir]'") from None
    return nir


def write_nir(graph: Graph, path: str | Path, *, dt: float = DEFAULT_DT, discretisation: Discretisation = "euler") -> dict[str, NodeDict]:
    """Export ``graph`` to an ``.nir`` file in nir.write's layout (written atomically); return the NIR nodes."""
    version = _nir().__version__
    import h5py

    nodes, edges, metadata = export_nodes(graph, dt=dt, discretisation=discretisation)

    def fill(group, values: dict) -> None:
        for key, value in values.items():
            if isinstance(value, dict):
                fill(group.create_group(key), value)
            elif isinstance(value, str):
                group.create_dataset(key, data=value, dtype=h5py.string_dtype())
            elif np.ndim(value) > 0:
                group.create_dataset(key, data=np.asarray(value), compression="gzip")
            else:
                group.create_dataset(key, data=value)

    buffer = io.BytesIO()
    with h5py.File(buffer, "w") as f:
        f.create_dataset("version", data=version, dtype=h5py.string_dtype())
        plain = {name: {k: v for k, v in node.items() if not k.startswith("_")} for name, node in nodes.items()}
        fill(f.create_group("node"), {"type": "NIRGraph", "nodes": plain, "metadata": metadata})
        f["node"].create_dataset("edges", data=np.array(edges, dtype=object).reshape(-1, 2), dtype=h5py.string_dtype())
    atomic_write(path, lambda handle: handle.write(buffer.getvalue()))
    return nodes


def to_nir(graph: Graph, *, dt: float = DEFAULT_DT, discretisation: Discretisation = "euler") -> Any:
    """Export ``graph`` to a ``nir.NIRGraph`` of the installed nir (which type-checks it from 1.0.5 on)."""
    nir = _nir()
    nodes, edges, metadata = export_nodes(graph, dt=dt, discretisation=discretisation)
    made = {}
    for name, node in nodes.items():
        cls = getattr(nir, node["type"])
        if node["type"] in ("Input", "Output"):
            kind = node["type"].lower()
            obj = cls(**{f"{kind}_type": {kind: node["shape"]}})
        else:
            fields = {f.name for f in dataclasses.fields(cls)} - {"input_type", "output_type", "metadata"}
            obj = cls(**{k: v for k, v in node.items() if k in fields or (k == "input_type" and node["type"] == "Flatten")})
        obj.input_type, obj.output_type = {"input": node["_in"]}, {"output": node["_out"]}
        made[name] = obj
    return nir.NIRGraph(nodes=made, edges=edges, metadata=metadata)


def export_nodes(graph: Graph, *, dt: float = DEFAULT_DT, discretisation: Discretisation = "euler"
                 ) -> tuple[dict[str, NodeDict], list[tuple[str, str]], dict[str, str]]:
    """The NIR nodes (as ``NIRNode.to_dict`` lays them out, plus their ``_in``/``_out`` shapes), edges and graph metadata."""
    check_time(dt, discretisation)
    shapes = graph.shapes()
    nodes: dict[str, NodeDict] = {}
    edges: list[tuple[str, str]] = []
    renamed: dict[str, str] = {}  # IR node -> the NIR node its consumers read
    concats: dict[str, dict] = {}  # Concat-fed layer -> its Concat, axis and parts
    gain_modes: dict[str, str] = {}

    def add(name: str, node: NodeDict, shape_in, shape_out) -> None:
        if name in nodes or "/" in name:
            raise NIRError(f"node {name!r} cannot be exported under that name ({'taken' if name in nodes else 'HDF5 forbids /'}); rename it")
        nodes[name] = {**node, "_in": np.array(shape_in), "_out": np.array(shape_out)}

    def source_of(name: str) -> str:
        ports = graph.inputs_of(name)
        if len(ports) != 1 or len(ports[0]) != 1:
            raise NIRError(f"node {name!r} ({graph.nodes[name].op}) must have exactly one input to export")
        return ports[0][0]

    for name, node in graph.nodes.items():
        shape = shapes[name]
        sources = [s for port in graph.inputs_of(name) for s in port]
        in_shape = shapes[sources[0]] if sources else shape
        match node:
            case ir.Input() | ir.Output():
                add(name, {"type": node.op, "shape": np.array(shape)}, shape, shape)
            case ir.Linear() | ir.Conv2d() if any(isinstance(graph.nodes[s], ir.Concat) for s in sources):
                concat = source_of(name)
                parts = _split(graph, shapes, concat, name, add)
                concats[name] = {"concat": concat, "axis": graph.nodes[concat].axis, "parts": parts}
            case ir.Linear():
                add(name, _linear(node.weight, node.bias), in_shape, shape)
            case ir.Conv2d() if node.crop is not None:
                raise NIRError(f"Conv2d {name!r} reads a crop of its input (a folded pool's), which NIR cannot say; export the graph before folding")
            case ir.Conv2d():
                add(name, _conv(node, node.weight, node.bias, in_shape), in_shape, shape)
            case ir.SumPool2d() | ir.AvgPool2d() | ir.MaxPool2d():
                if isinstance(node, ir.AvgPool2d) and not node.count_include_pad and any(node.padding):
                    raise NIRError(f"AvgPool2d {name!r} has count_include_pad=False with padding; NIR's AvgPool2d counts the padding")
                pool = {"type": "AvgPool2d" if isinstance(node, ir.AvgPool2d) else "SumPool2d",
                        **{f: np.array(getattr(node, f)) for f in ("kernel_size", "stride", "padding")}}
                add(name, pool, in_shape, shape)
                if isinstance(node, ir.MaxPool2d):
                    src = source_of(name)
                    if not isinstance(graph.nodes[src], (ir.LIF, ir.MaxPool2d, ir.Input)):
                        raise NIRError(f"MaxPool2d {name!r} reads {graph.nodes[src].op} {src!r}; NIR has no max pool, and the "
                                       "SumPool2d + LIF it exports as equals one only on spikes")
                    gate = {"type": "LIF", **{f: np.full(shape, v, np.float64) for f, v in
                                              (("tau", dt), ("r", 1.0), ("v_leak", 0.0), ("v_threshold", MAXPOOL_THRESHOLD))}}
                    add(f"{name}.max", gate, shape, shape)
                    edges.append((name, f"{name}.max"))
                    renamed[name] = f"{name}.max"
            case ir.Flatten():
                add(name, {"type": "Flatten", "input_type": np.array(in_shape), "start_dim": node.start_dim, "end_dim": node.end_dim},
                    in_shape, shape)
            case ir.LIF():
                add(name, _neuron(name, node, shape, dt, discretisation), shape, shape)
                gain_modes[name] = node.gain_mode
            case ir.LI():
                add(name, _readout(name, node, shape, dt, discretisation), shape, shape)
            case ir.Concat():
                bad = [c for c in {e.dst for e in graph.edges if e.src == name} if not isinstance(graph.nodes[c], (ir.Linear, ir.Conv2d))
                       or (isinstance(graph.nodes[c], ir.Conv2d) and graph.nodes[c].groups != 1)]
                if bad:
                    raise NIRError(f"Concat {name!r} feeds {graph.nodes[bad[0]].op} {bad[0]!r}; NIR has no concatenation, so snnmap exports "
                                   "a Concat only into Linear or ungrouped Conv2d layers (splitting their weights)")
            case _:
                raise NIRError(f"node {name!r} ({node.op}) is not spiking and has no NIR export; export the SNN, not its CNN twin")
    for edge in graph.edges:
        if isinstance(graph.nodes[edge.src], ir.Concat) or isinstance(graph.nodes[edge.dst], ir.Concat):
            continue
        src = renamed.get(edge.src, edge.src)
        edges += [(part, edge.dst) for part in concats[src]["parts"]] if src in concats else [(src, edge.dst)]
    for spec in concats.values():
        edges += [(renamed.get(p[0], p[0]), part) for p, part in zip(graph.inputs_of(spec["concat"]), spec["parts"])]
    delays = []
    for edge in (e for e in graph.edges if e.delay):
        src = renamed.get(edge.src, edge.src)
        delays += [[part, edge.dst] for part in concats[src]["parts"]] if src in concats else [[src, edge.dst]]
    record = {"dt": float(dt), "discretisation": discretisation, "nodes": list(graph.nodes), "delays": delays,
              "edges": [[e.src, e.dst, e.port] for e in graph.edges], "metadata": dict(graph.metadata),
              "gain_modes": gain_modes, "maxpools": list(renamed), "concats": concats}
    return nodes, edges, {"snnmap": json.dumps(record)}


def _linear(weight: np.ndarray, bias: np.ndarray | None) -> NodeDict:
    if bias is None:
        return {"type": "Linear", "weight": np.asarray(weight)}
    return {"type": "Affine", "weight": np.asarray(weight), "bias": np.asarray(bias)}


def _conv(node: ir.Conv2d, weight: np.ndarray, bias: np.ndarray | None, in_shape) -> NodeDict:
    return {"type": "Conv2d", "input_shape": np.array(in_shape[1:]), "weight": np.asarray(weight), "stride": np.array(node.stride),
            "padding": np.array(node.padding), "dilation": np.array(node.dilation), "groups": int(node.groups),
            "bias": np.zeros(weight.shape[0], weight.dtype) if bias is None else np.asarray(bias)}


def _split(graph: Graph, shapes, concat: str, layer: str, add) -> list[str]:
    """The per-port parts of ``layer`` (Linear or Conv2d) that reads Concat ``concat``."""
    node = graph.nodes[layer]
    axis = graph.nodes[concat].axis
    if (axis + len(shapes[concat]) if axis < 0 else axis) != 0:
        raise NIRError(f"Concat {concat!r} joins axis {axis}; snnmap exports only a Concat of features or channels (axis 0)")
    sources = [p[0] for p in graph.inputs_of(concat)]
    bounds = np.cumsum([0] + [shapes[s][0] for s in sources])
    parts = []
    for port, src in enumerate(sources):
        weight = node.weight[:, bounds[port]:bounds[port + 1]]
        bias = node.bias if port == 0 else None
        part = _linear(weight, bias) if isinstance(node, ir.Linear) else _conv(node, weight, bias, shapes[src])
        add(f"{layer}.{port}", part, shapes[src], shapes[layer])
        parts.append(f"{layer}.{port}")
    return parts


def _readout(name: str, node: ir.LI, shape, dt: float, discretisation: Discretisation) -> NodeDict:
    """An LI readout as NIR's LI, I or CubaLI: the LIF it would be, without threshold and reset."""
    one = np.ones((), np.float32)
    lif = _neuron(name, ir.LIF(node.alpha, node.gain, one, alpha_syn=node.alpha_syn), shape, dt, discretisation)
    kind = {"LIF": "LI", "IF": "I", "CubaLIF": "CubaLI"}[lif["type"]]
    return {**{k: v for k, v in lif.items() if k not in ("v_threshold", "v_reset")}, "type": kind}


def _neuron(name: str, node: ir.LIF, shape, dt: float, discretisation: Discretisation) -> NodeDict:
    if node.currents > 1:
        raise NIRError(f"LIF {name!r} has {node.currents} synaptic currents; NIR's CubaLIF has one, so this network has no NIR export "
                       "(save it with snnmap.ir.save_graph instead)")
    full = {k: np.broadcast_to(np.asarray(v, np.float64), shape).copy() for k, v in node.arrays().items()}
    alpha, gain, alpha_syn = full["alpha"], full["gain"], full["alpha_syn"]
    reset = {"v_reset": full["v_reset"]} if np.any(full["v_reset"] != 0) else {}
    if np.any((alpha < 0) | (alpha > 1)):
        raise NIRError(f"LIF {name!r} has alpha outside [0, 1]; NIR's LIF cannot express it")
    if np.any(alpha_syn != 0):
        if np.any(alpha >= 1) or np.any((alpha_syn < 0) | (alpha_syn >= 1)):
            raise NIRError(f"LIF {name!r}: a synaptic current needs alpha < 1 and alpha_syn in [0, 1) to be a NIR CubaLIF")
        return {"type": "CubaLIF", "tau_syn": tau_of(alpha_syn, dt, discretisation), "tau_mem": tau_of(alpha, dt, discretisation),
                "r": gain / ((1 - alpha) * (1 - alpha_syn)), "v_leak": np.zeros(shape), "v_threshold": full["v_threshold"],
                "w_in": np.ones(shape), **reset}
    if np.all(alpha == 1):
        return {"type": "IF", "r": gain / dt, "v_threshold": full["v_threshold"], **reset}
    if np.any(alpha == 1):
        raise NIRError(f"LIF {name!r} mixes alpha = 1 (NIR IF) and alpha < 1 (NIR LIF) neurons; NIR needs one type per layer")
    return {"type": "LIF", "tau": tau_of(alpha, dt, discretisation), "r": gain / (1 - alpha), "v_leak": np.zeros(shape),
            "v_threshold": full["v_threshold"], **reset}
