r"""NIR -> IR: read a NIR 1.x graph (an ``.nir`` HDF5 file or a ``nir.NIRGraph``) into a validated Graph.

NIR neurons are continuous-time; snnmap's LIF is discrete, ``v = alpha*v + gain*x``
(see :mod:`snnmap.ir.nodes`). With the time step ``dt`` (default: the one snnmap recorded
when it wrote the file, else 1e-4 s as snnTorch and Lava assume) and a discretisation,
``euler`` (default) or ``exact``:

=============  =================================================================
NIR            snnmap IR
=============  =================================================================
Input, Output  Input, Output (a leading batch axis of 1 on an Input is dropped)
Affine/Linear  Linear with / without bias
Conv2d         Conv2d; int or pair stride/padding/dilation, 'same' (odd kernels), 'valid';
               an all-zero bias (what exporters write for none) as no bias
Conv1d         Conv2d of unit height: the [C, N] tensors around it become [C, 1, N]
Sum/AvgPool2d  SumPool2d / AvgPool2d
Flatten        Flatten (per-sample axes; a batch-first start_dim is detected and shifted)
LIF            LIF: ``tau dv/dt = (v_leak - v) + r I``; alpha = 1 - dt/tau (``euler``) or
               exp(-dt/tau) (``exact``), gain = (1 - alpha) r for both. So a discrete
               V[k+1] = a V[k] + b J is tau = dt/(1-a) (euler), r = b/(1-a). A non-zero
               v_leak adds (1 - alpha) v_leak per step under both discretisations, i.e. a
               constant input v_leak / r: it is folded into the bias of the one Affine,
               Linear or Conv that alone feeds the neuron (per channel for a conv).
IF             LIF with alpha = 1, gain = dt r (``dv/dt = r I``)
LI, I, CubaLI  LI (a readout: the membrane of LIF, IF, CubaLIF without threshold is the output)
CubaLIF        LIF with a synaptic current: ``tau_syn di/dt = -i + w_in I``, then the LIF
               on i; each stage discretised as LIF's, current first (the new current
               drives the membrane, as snnTorch's Synaptic): alpha_syn from tau_syn,
               alpha from tau_mem, gain = (1 - alpha) r (1 - alpha_syn) w_in; tau_syn = dt
               (euler) or 0 (exact) is a plain LIF; v_leak as LIF, without current memory only
Threshold      LIF with alpha = 0, gain = 1 (it forgets every step)
Scale          folded into the gain of the neurons it alone feeds, else into the rows of the
               Affine/Linear that alone feeds it, else a diagonal Linear
NIRGraph       flattened: inner nodes are named ``outer.inner``
=============  =================================================================

A gain within four roundings of the file's floats of 1 (a float32 ``r = tau/dt``) is read as 1.
Fan-in edges sum. NIR neurons fire on ``v > v_threshold``, snnmap's on ``v >= v_threshold``;
they differ only where ``v`` equals the threshold exactly. SumPool2d into a LIF with
tau = dt, r = 1, v_leak = 0, v_threshold = 0.5, v_reset = 0 that reads spikes is a max pool
(under both discretisations the window sum, an integer, fires iff it is >= 1, and the
membrane is 0 after every step) and imports as MaxPool2d; the Linear/Conv2d parts that
:mod:`snnmap.frontends.nir_export` splits a Concat into merge back. A cycle is NIR's
one-timestep delay: the edges snnmap recorded when it wrote the file, else in each cycle
the edges into its entry neuron (the one nearest the inputs) from inside the cycle become
recurrent edges (``Edge.delay = 1``). Delay has no IR
counterpart and is an error.
Norse's LIFCell is a CubaLIF whose membrane reads the current of the step before; its
export carries no such delay, so it imports with snnTorch's order (see the README's NIR
section).

Rockpool 3.x's ``to_nir`` writes parameters that NIR's equations do not turn into Rockpool's
own dynamics, and no dt. A graph is read as Rockpool's when its neuron nodes carry the names
Rockpool's modules give them (``1_LIFTorch``, ``3_LIFNeuronTorch``, ``ExpSynTorch``) and every
r is ``tau exp(-dt/tau) / dt`` for one dt (how Rockpool writes r: the dt comes back from it,
see :func:`rockpool_dt`), with w_in = 1, v_leak = v_reset = 0; then, with alpha = exp(-dt/tau_mem)
and beta = exp(-dt/tau_syn) (``exact``), a CubaLIF (``LIFTorch``: ``i = beta (i + x)``,
``v = alpha v + i``) has alpha_syn = beta and gain = beta, a LIF (``LIFNeuronTorch``:
``v = alpha v + x``) gain 1, an LI (``ExpSynTorch``: ``i = beta (i + x)``) gain beta. Rockpool
resets by subtracting the threshold, with many spikes a step: a subtract-reset target's
firing (the float IR resets to v_reset = 0). Rockpool's export drops a neuron's bias.
"""

from __future__ import annotations

import contextlib
import dataclasses
import graphlib
import json
import math
import warnings
from collections.abc import Mapping
from pathlib import Path
from typing import Any, Literal, get_args

import numpy as np

from snnmap.errors import SnnmapError
from snnmap.ir import nodes as ir
from snnmap.ir.graph import Edge, Graph, IRError, stable_topological_order
from snnmap.nn import GAINS

DEFAULT_DT = 1e-4
Discretisation = Literal["euler", "exact"]
DISCRETISATIONS: tuple[str, ...] = get_args(Discretisation)
MAXPOOL_THRESHOLD = 0.5
ROCKPOOL_TAU = {"LIFTorch": "tau_mem", "LIFNeuronTorch": "tau", "ExpSynTorch": "tau"}  # Rockpool module -> the tau its r is made of
ROCKPOOL_NODES = {"LIFTorch": "CubaLIF", "LIFNeuronTorch": "LIF", "ExpSynTorch": "LI"}  # the NIR node each module exports
READOUTS = ("LI", "I", "CubaLI")  # neurons without spikes: their output is the membrane
NEURONS = ("LIF", "IF", "CubaLIF", "Threshold", *READOUTS)
SUPPORTED = ("Input", "Output", "Affine", "Linear", "Conv1d", "Conv2d", "Flatten", "SumPool2d", "AvgPool2d",
             "Scale", *NEURONS, "NIRGraph")
UNSUPPORTED = {
    "Delay": "snnmap has no delay node",
    "None": "the exporting framework left it empty (it could not convert that layer)",
}


class NIRError(SnnmapError):
    """A NIR file or graph that snnmap cannot read or represent."""


def alpha_of(tau, dt: float, discretisation: Discretisation) -> np.ndarray:
    """Membrane decay per step: ``1 - dt/tau`` (euler) or ``exp(-dt/tau)`` (exact)."""
    tau = np.asarray(tau, np.float64)
    with np.errstate(divide="ignore"):
        return 1.0 - dt / tau if discretisation == "euler" else np.exp(-dt / tau)


def tau_of(alpha, dt: float, discretisation: Discretisation) -> np.ndarray:
    """The inverse of :func:`alpha_of`: ``dt/(1-alpha)`` (euler) or ``-dt/ln(alpha)`` (exact)."""
    alpha = np.asarray(alpha, np.float64)
    with np.errstate(divide="ignore"):
        return dt / (1.0 - alpha) if discretisation == "euler" else -dt / np.log(alpha)


def check_time(dt: float, discretisation: str) -> None:
    if not (isinstance(dt, (int, float)) and math.isfinite(dt) and dt > 0):
        raise NIRError(f"dt must be a positive number of seconds, not {dt!r}")
    if discretisation not in DISCRETISATIONS:
        raise NIRError(f"discretisation must be one of {', '.join(DISCRETISATIONS)}, not {discretisation!r}")


def read_nir(path: str | Path, *, dt: float | None = None, discretisation: Discretisation | None = None) -> Graph:
    """Read an ``.nir`` file; ``dt``/``discretisation`` default to what snnmap recorded on export, else 1e-4 / euler."""
    path = Path(path)
    return _convert(_read_file(path), dt, discretisation, str(path), path.stem)


def from_nir(graph: Any, *, dt: float | None = None, discretisation: Discretisation | None = None) -> Graph:
    """Convert an in-memory ``nir.NIRGraph`` (arrays may be torch tensors); see :func:`read_nir`."""
    return _convert(_as_dict(graph), dt, discretisation, "NIR graph", "NIRGraph")


def _read_file(path: Path) -> dict:
    try:
        import h5py
    except ImportError:
        raise NIRError("reading .nir files needs h5py: pip install 'snnmap[nir]'") from None
    if not path.is_file():
        raise NIRError(f"{path}: no such file")
    try:
        with h5py.File(path, "r") as f:
            if "version" not in f or "node" not in f:
                raise NIRError(f"{path}: an HDF5 file without NIR's 'version' and 'node'; write it with nir.write")
            version = _text(f["version"][()])
            if not version.startswith("1."):
                raise NIRError(f"{path}: NIR version {version}; snnmap reads NIR 1.x files")
            return _h5_dict(f["node"], h5py.Group)
    except (OSError, KeyError, RuntimeError, TypeError) as exc:
        reason = str(exc).splitlines()[0] if str(exc) else type(exc).__name__
        raise NIRError(f"{path}: not a readable NIR file (not HDF5, or truncated: {reason})") from None


def _h5_dict(group, group_type) -> dict:
    return {key: _h5_dict(item, group_type) if isinstance(item, group_type) else _plain(item[()]) for key, item in group.items()}


def _text(value) -> str:
    return value.decode("utf8") if isinstance(value, bytes) else str(value)


def _plain(value):
    if isinstance(value, bytes):
        return value.decode("utf8")
    if hasattr(value, "detach"):
        return value.detach().cpu().numpy()
    return value


def _as_dict(node) -> dict:
    """A ``nir`` node object in the layout of the file (``NIRNode.to_dict``)."""
    if isinstance(node, Mapping):
        return dict(node)
    kind = type(node).__name__ if node is not None else "None"
    if not dataclasses.is_dataclass(node) and kind != "NIRGraph":
        return {"type": kind}
    out: dict[str, Any] = {"type": kind, "metadata": dict(getattr(node, "metadata", None) or {})}
    if kind == "NIRGraph":
        return {**out, "nodes": {k: _as_dict(v) for k, v in node.nodes.items()}, "edges": list(node.edges)}
    if kind in ("Input", "Output"):
        types = node.input_type if kind == "Input" else node.output_type
        return {**out, "shape": next(iter(types.values()))}
    skip = ("input_type", "output_type", "metadata")
    out.update({f.name: _plain(getattr(node, f.name)) for f in dataclasses.fields(node) if f.name not in skip})
    if kind == "Flatten":
        out["input_type"] = (node.input_type or {}).get("input")
    return out


def _array(value, name: str, field: str) -> np.ndarray:
    if value is None:
        raise NIRError(f"node {name!r} has no {field!r}")
    try:
        return np.asarray(_plain(value), np.float64)
    except (TypeError, ValueError):
        raise NIRError(f"node {name!r}: {field} is not numeric ({value!r})") from None


def _shape(value) -> tuple[int, ...] | None:
    """A declared shape, or None where the file leaves it open (missing or empty)."""
    value = _plain(value)
    if isinstance(value, Mapping):
        value = next(iter(value.values()), None)
    if value is None:
        return None
    shape = tuple(int(v) for v in np.atleast_1d(np.asarray(value)))
    return shape or None


def _ints(value, name: str, field: str) -> np.ndarray:
    try:
        return np.atleast_1d(np.asarray(_plain(value))).astype(np.int64)
    except (TypeError, ValueError):
        raise NIRError(f"node {name!r}: {field} {value!r} is not an integer") from None


def _pair(value, name: str, field: str) -> tuple[int, int]:
    v = _ints(value, name, field)
    if v.size not in (1, 2):
        raise NIRError(f"node {name!r}: {field} {v.tolist()} is neither an int nor a pair")
    return (int(v[0]), int(v[-1]))


def _flatten_graph(graph: dict, prefix: str = "") -> tuple[dict[str, dict], list[tuple[str, str]]]:
    """Nodes and edges with subgraphs inlined; a subgraph's own Input/Output become pass-throughs."""
    nodes: dict[str, dict] = {}
    edges: list[tuple[str, str]] = []
    ends: dict[str, dict[str, list[str]]] = {"Input": {}, "Output": {}}
    if not isinstance(graph.get("nodes"), Mapping) or "edges" not in graph:
        raise NIRError(f"NIRGraph {prefix.rstrip('.') or '(top)'} has no 'nodes' group or no 'edges'")
    for name, node in graph["nodes"].items():
        full = prefix + name
        if not isinstance(node, Mapping) or "type" not in node:
            raise NIRError(f"node {full!r} has no type")
        if node["type"] != "NIRGraph":
            nodes[full] = dict(node)
            continue
        inner, inner_edges = _flatten_graph(node, full + ".")
        for kind, found in ends.items():
            found[full] = [full + "." + k for k, v in node["nodes"].items() if v["type"] == kind]
            inner.update({k: {"type": "_pass"} for k in found[full]})
        nodes.update(inner)
        edges += inner_edges
    for a, b in _edge_list(graph["edges"], prefix):
        src, dst = ends["Output"].get(a, [a]), ends["Input"].get(b, [b])
        for sub, found in ((a, src), (b, dst)):
            if len(found) != 1:
                raise NIRError(f"edge {a} -> {b}: subgraph {sub!r} has {len(found)} Input/Output nodes to connect; name one as '{sub}.NODE'")
        edges.append((src[0], dst[0]))
    return nodes, edges


def _edge_list(edges, prefix: str) -> list[tuple[str, str]]:
    rows = np.asarray(_plain(edges), dtype=object)
    if rows.size == 0:
        return []
    if rows.ndim != 2 or rows.shape[1] != 2:
        raise NIRError(f"edges must be (source, destination) pairs, got an array of shape {list(rows.shape)}")
    return [(prefix + _text(a), prefix + _text(b)) for a, b in rows]


def _f32(value, name: str, field: str) -> np.ndarray:
    return _array(value, name, field).astype(np.float32)


def _compact(values: np.ndarray) -> np.ndarray:
    """float32; a 0-d array when every neuron shares the value."""
    values = np.asarray(values, np.float32)
    first = values.flat[0]
    return np.array(first, np.float32) if np.all(values == first) else values


def _close(a, b) -> bool:
    return bool(np.allclose(a, b, rtol=1e-6, atol=1e-12))


RANK_OF_INPUT = {"Affine": 1, "Linear": 1, "Conv1d": 2, "Conv2d": 3}


def _gain_mode(recorded: str | None, alpha: np.ndarray, gain: np.ndarray) -> str:
    """The mode snnmap recorded if the values still fit it, else the first that fits ("1", "1-alpha"), else "custom"."""
    modes = {"1": _close(gain, 1.0), "1-alpha": _close(gain, 1.0 - alpha)}
    if recorded == "custom" or (recorded in GAINS and modes[recorded]):
        return recorded
    return next((mode for mode, fits in modes.items() if fits), "custom")


def _convert(data: Any, dt: float | None, discretisation: str | None, where: str, model: str) -> Graph:
    if not isinstance(data, Mapping) or data.get("type") != "NIRGraph":
        kind = data.get("type") if isinstance(data, Mapping) else type(data).__name__
        raise NIRError(f"{where}: the top node is {kind}, not a NIRGraph")
    info = _snnmap_record(data.get("metadata") or {}, where)
    with _reading(where):
        nodes, edges = _flatten_graph(data)
        rockpool = None if info else rockpool_dt(nodes)
    recorded = (info.get("dt"), info.get("discretisation")) if rockpool is None else (rockpool, "exact")
    writer = "snnmap" if rockpool is None else "Rockpool"
    given_dt = dt
    dt = float(recorded[0] if dt is None and recorded[0] is not None else DEFAULT_DT if dt is None else dt)
    discretisation = discretisation or recorded[1] or "euler"
    check_time(dt, discretisation)
    if recorded[0] is None and given_dt is None:
        warnings.warn(f"{where} records no time step; assuming dt={dt:g} s ({discretisation}); pass --dt (and --discretisation) "
                      "with the step the network was trained at, or every leak is wrong", stacklevel=3)
    if recorded[0] is not None and (float(recorded[0]), recorded[1]) != (dt, discretisation):
        warnings.warn(f"{where} was exported by {writer} with dt={float(recorded[0]):g} ({recorded[1]}); reading it with "
                      f"dt={dt:g} ({discretisation}) changes every leak", stacklevel=3)
        info.pop("metadata", None)
    with _reading(where):
        graph = _Builder(nodes, edges, dt, discretisation, info, rockpool=rockpool is not None).build()
    names = list(info.get("nodes", []))
    order = names if sorted(names) == sorted(graph.nodes) else list(graph.nodes)
    rank = {name: i for i, name in enumerate(order)}
    edges = sorted(graph.edges, key=lambda e: (rank[e.dst], e.port, rank[e.src]))
    recorded_edges = [Edge(*e) for e in info.get("edges", [])]
    if sorted(recorded_edges, key=str) == sorted(edges, key=str):
        edges = recorded_edges
    metadata = info.get("metadata", {"frontend": "nir", "model": model, "dt": dt, "discretisation": discretisation})
    return Graph({name: graph.nodes[name] for name in order}, edges, metadata)


@contextlib.contextmanager
def _reading(where: str):
    """Errors met while reading the graph as one-line NIRErrors naming ``where``."""
    try:
        yield
    except (NIRError, IRError) as exc:
        raise NIRError(f"{where}: {exc}") from None
    except (TypeError, ValueError, KeyError, AttributeError, IndexError) as exc:
        raise NIRError(f"{where}: malformed NIR graph ({type(exc).__name__}: {str(exc).splitlines()[0] if str(exc) else ''})") from None


def rockpool_dt(nodes: Mapping[str, dict]) -> float | None:
    """The time step of a graph Rockpool's ``to_nir`` wrote (flattened node dicts), else None.

    Every neuron node is named after the Rockpool module that exports it (the last part of
    its name ends in ``LIFTorch``, ``LIFNeuronTorch`` or ``ExpSynTorch``, of the NIR type that
    module writes), with w_in = 1 and v_leak = v_reset = 0, and every r is ``tau exp(-u) / dt``
    with u = dt / tau: so ``u e^u = 1 / r``, u is Lambert's W of 1 / r, and dt = tau u must
    come out the same for all. Rounded to 6 significant digits (a float32 r holds about 7).
    """
    taus, rs = [], []
    for name, node in nodes.items():
        if node["type"] not in NEURONS:
            continue
        module = next((m for m in ROCKPOOL_TAU if name.rsplit(".", 1)[-1].endswith(m)), None)
        if module is None or node["type"] != ROCKPOOL_NODES[module]:
            return None
        fields = ((ROCKPOOL_TAU[module], None), ("r", None), ("w_in", 1.0), ("v_leak", 0.0), ("v_reset", 0.0))
        try:
            tau, r, w_in, v_leak, v_reset = (np.asarray(_plain(node.get(field, default)), np.float64) for field, default in fields)
        except (TypeError, ValueError):
            return None
        if not (np.all(w_in == 1) and np.all(v_leak == 0) and np.all(v_reset == 0) and np.all((tau > 0) & (r > 0) & np.isfinite(tau * r))):
            return None
        tau, r = np.broadcast_arrays(tau, r)
        taus.append(tau.ravel())
        rs.append(r.ravel())
    if not taus:
        return None
    from scipy.special import lambertw

    steps = np.concatenate(taus) * lambertw(1.0 / np.concatenate(rs)).real
    dt = float(np.median(steps))
    return float(f"{dt:.6g}") if dt > 0 and np.allclose(steps, dt, rtol=1e-5, atol=0) else None


def _snnmap_record(metadata: Mapping, where: str) -> dict:
    """What :mod:`snnmap.frontends.nir_export` kept in the graph's ``snnmap`` metadata (JSON), or {}."""
    text = _plain(metadata.get("snnmap"))
    if text is None:
        return {}
    try:
        record = json.loads(text)
    except (TypeError, ValueError):
        record = None
    if not isinstance(record, dict):
        warnings.warn(f"{where}: ignoring malformed 'snnmap' metadata", stacklevel=4)
        return {}
    return record


class _Builder:
    """NIR node dicts -> IR nodes: check the structure, rewrite the patterns, convert in order."""

    def __init__(self, nodes: dict[str, dict], edges: list[tuple[str, str]], dt: float, discretisation: Discretisation, info: dict,
                 rockpool: bool = False):
        self.nodes, self.dt, self.discretisation, self.info, self.rockpool = nodes, dt, discretisation, info, rockpool
        for a, b in edges:
            for end in (a, b):
                if end not in nodes:
                    raise NIRError(f"dangling edge {a} -> {b}: no node named {end!r}")
        if len(set(edges)) != len(edges):
            warnings.warn("the NIR graph repeats edges; each is kept once", stacklevel=4)
        self.edges: list[tuple[str, str, int]] = [(a, b, 0) for a, b in dict.fromkeys(edges)]
        self.delayed: set[tuple[str, str]] = set()  # recurrent edges (src, dst): the one-step delay of a cycle
        for name in [k for k, v in nodes.items() if v["type"] == "_pass"]:
            self._bypass(name)
        for name, node in nodes.items():
            kind = node["type"]
            if kind in UNSUPPORTED:
                raise NIRError(f"node {name!r} ({kind}) is not supported: {UNSUPPORTED[kind]}")
            if kind not in SUPPORTED:
                raise NIRError(f"node {name!r}: NIR type {kind!r} is not supported; supported: {', '.join(SUPPORTED[:-1])}")
        self._mark_cycles()
        self.order()

    def src(self, name: str) -> list[str]:
        """Same-step sources of ``name`` (recurrent edges excluded)."""
        return [a for a, b, _ in self.edges if b == name and (a, b) not in self.delayed]

    def dst(self, name: str) -> list[str]:
        """Same-step consumers of ``name`` (recurrent edges excluded)."""
        return [b for a, b, _ in self.edges if a == name and (a, b) not in self.delayed]

    def consumers(self, name: str) -> list[str]:
        """Every consumer of ``name``, recurrent edges included."""
        return [b for a, b, _ in self.edges if a == name]

    def _recurrent_into(self, name: str) -> bool:
        return any(b == name for _, b in self.delayed)

    def _mark_cycles(self) -> None:
        """NIR reads a cycle as a one-timestep delay; mark where it sits (``self.delayed``).

        A file snnmap wrote names its recurrent edges. Otherwise, in each strongly connected
        component, the neuron nearest the inputs (shortest path; file order breaks ties) is
        where the cycle is entered, and the edges into it from inside the component are the
        feedback, as w_rec -> lif in snnTorch's RLeaky; repeated until no cycle is left.
        """
        import networkx as nx

        pairs = [(a, b) for a, b, _ in self.edges]
        recorded = self.info.get("delays")
        if isinstance(recorded, list):
            self.delayed = {tuple(e) for e in recorded if isinstance(e, list) and tuple(e) in set(pairs)}
        inputs = [n for n, v in self.nodes.items() if v["type"] == "Input"]
        full = nx.DiGraph(pairs)
        full.add_nodes_from(self.nodes)
        depth = nx.multi_source_dijkstra_path_length(full, inputs) if inputs else {}
        rank = {n: i for i, n in enumerate(self.nodes)}
        while True:
            rest = nx.DiGraph([e for e in pairs if e not in self.delayed])
            cycles = [c for c in nx.strongly_connected_components(rest) if len(c) > 1 or any(rest.has_edge(n, n) for n in c)]
            if not cycles:
                return
            for group in cycles:
                neurons = [n for n in group if self.kind(n) in NEURONS]
                if not neurons:
                    cycle = " -> ".join(a for a, _ in nx.find_cycle(rest.subgraph(group)))
                    raise NIRError(f"cycle through {cycle}: NIR reads a cycle as a one-timestep delay, which snnmap places on the "
                                   "feedback edge into a neuron; this cycle has none")
                head = min(neurons, key=lambda n: (depth.get(n, math.inf), rank[n]))  # the cycle's entry, nearest the inputs
                self.delayed |= {(a, b) for a, b in rest.edges if b == head and a in group}

    def kind(self, name: str) -> str:
        return self.nodes[name]["type"]

    def _bypass(self, name: str) -> None:
        """Remove ``name``, wiring its sources straight to its consumers (a wire that
        passes a recurrent edge stays recurrent)."""
        ins = [a for a, b, _ in self.edges if b == name]
        outs = [(b, p) for a, b, p in self.edges if a == name]
        for a in ins:
            for b, _ in outs:
                if (a, name) in self.delayed or (name, b) in self.delayed:
                    self.delayed.add((a, b))
        self.edges = [e for e in self.edges if name not in e[:2]] + [(a, b, p) for a in ins for b, p in outs]
        del self.nodes[name]

    def order(self) -> list[str]:
        try:
            return stable_topological_order(list(self.nodes), [(a, b) for a, b, _ in self.edges if (a, b) not in self.delayed])
        except graphlib.CycleError as exc:  # _mark_cycles breaks every cycle; this is a guard
            cycle = " -> ".join(exc.args[1][::-1])
            raise NIRError(f"cycle {cycle} left after marking recurrent edges") from None

    def build(self) -> Graph:
        self._merge_concats()
        self._maxpools()
        self._scales()
        nodes: dict[str, ir.Node] = {}
        rank: dict[str, int] = {}
        lifted: dict[str, bool] = {}
        for name in self.order():
            sources = self.src(name)
            if not sources and self.kind(name) != "Input":
                raise NIRError(f"node {name!r} ({self.kind(name)}) has no input edge")
            rank[name] = rank[sources[0]] if sources else 0
            lifted[name] = any(lifted[s] for s in sources)
            nodes[name] = self._node(name, self.nodes[name], rank, lifted)
        edges = [Edge(a, b, p, int((a, b) in self.delayed)) for a, b, p in self.edges]
        shapes = Graph(nodes, edges).shapes()
        for name, node in self.nodes.items():
            if node["type"] in NEURONS:
                nodes[name], drive = self._neuron(name, node, shapes[name], lifted[name])
                if drive is not None:
                    self._fold_drive(name, drive, nodes)
        graph = Graph(nodes, edges)
        graph.shapes()
        for name in self.nodes:
            self._check_declared(name, shapes, lifted)
        return graph

    def _node(self, name: str, node: dict, rank: dict[str, int], lifted: dict[str, bool]) -> ir.Node:
        kind = node["type"]
        match kind:
            case "Input":
                shape = _shape(node.get("shape"))
                if shape is None:
                    raise NIRError(f"node {name!r} (Input) declares no shape")
                ranks = {RANK_OF_INPUT.get(self.kind(c)) for c in self.dst(name)} - {None}
                while len(ranks) == 1 and len(shape) > min(ranks) and shape[0] == 1:  # batch (and time) dims, as Rockpool writes [1, 1, N]
                    shape = shape[1:]
                rank[name], lifted[name] = len(shape), len(shape) == 2 and self._reaches_conv1d(name)
                return ir.Input((shape[0], 1, shape[1]) if lifted[name] else shape)
            case "Output":
                return ir.Output()
            case "Affine" | "Linear":
                weight = _f32(node.get("weight"), name, "weight")
                if weight.ndim != 2:
                    raise NIRError(f"node {name!r} ({kind}): weight must be [out, in], got shape {list(weight.shape)}")
                rank[name], lifted[name] = 1, False
                return ir.Linear(weight, _f32(node.get("bias"), name, "bias") if kind == "Affine" else None)
            case "Conv2d" | "Conv1d":
                return self._conv(name, node, rank, lifted)
            case "SumPool2d" | "AvgPool2d" | "_MaxPool":
                cls = {"SumPool2d": ir.SumPool2d, "AvgPool2d": ir.AvgPool2d, "_MaxPool": ir.MaxPool2d}[kind]
                rank[name], lifted[name] = 3, False
                return cls(*(_pair(node.get(f, 0 if f == "padding" else None), name, f) for f in ("kernel_size", "stride", "padding")))
            case "Flatten":
                return self._flatten(name, node, rank, lifted)
            case "_Concat":
                return ir.Concat(int(node["axis"]))
        zero = np.zeros((), np.float32)
        return ir.LIF(zero, zero, zero, zero)  # a neuron; parameters follow once shapes are known

    def _conv(self, name: str, node: dict, rank: dict[str, int], lifted: dict[str, bool]) -> ir.Conv2d:
        kind = node["type"]
        one_d = kind == "Conv1d"
        weight = _f32(node.get("weight"), name, "weight")
        if weight.ndim != (3 if one_d else 4):
            expected = "K" if one_d else "kH, kW"
            raise NIRError(f"node {name!r} ({kind}): weight has shape {list(weight.shape)}, expected [C_out, C_in/groups, {expected}]")
        if one_d:
            weight = weight[:, :, None, :]
        bias = None if node.get("bias") is None else _f32(node["bias"], name, "bias")
        stride, dilation = (_pair(node.get(f, 1), name, f) for f in ("stride", "dilation"))
        padding = _plain(node.get("padding", 0))
        if isinstance(padding, str):
            if padding not in ("same", "valid"):
                raise NIRError(f"node {name!r} ({kind}): padding {padding!r} must be 'same', 'valid' or ints")
            total = [d * (k - 1) for d, k in zip(dilation, weight.shape[2:])]
            if padding == "same" and (any(t % 2 for t in total) or stride != (1, 1)):
                raise NIRError(f"node {name!r} ({kind}): padding 'same' needs stride 1 and an odd kernel; give explicit padding")
            padding = (0, 0) if padding == "valid" else tuple(t // 2 for t in total)
        else:
            padding = _pair(padding, name, "padding")
        if one_d:
            stride, padding, dilation = (1, stride[1]), (0, padding[1]), (1, dilation[1])
        rank[name], lifted[name] = (2, True) if one_d else (3, False)
        return ir.Conv2d(weight, None if bias is None or not bias.any() else bias, stride, padding, dilation,
                         int(_ints(node.get("groups", 1), name, "groups")[0]))

    def _flatten(self, name: str, node: dict, rank: dict[str, int], lifted: dict[str, bool]) -> ir.Flatten:
        """NIR's per-sample axes; a file whose axes count a batch axis is shifted (and said so where guessed)."""
        start, end = (int(_ints(node.get(f, d), name, f)[0]) for f, d in (("start_dim", 1), ("end_dim", -1)))
        r = rank[name]
        declared = _shape(node.get("input_type"))

        def out_rank(s: int, e: int) -> int | None:
            s, e = (d + r if d < 0 else d for d in (s, e))
            return r - (e - s) if 0 <= s <= e < r else None

        shift = lambda d: d - 1 if d > 0 else d  # noqa: E731
        batch = declared is not None and len(declared) == r + 1
        if (not batch and declared is None and start > 0 and out_rank(start, end) != 1 and out_rank(shift(start), shift(end)) == 1
                and self.dst(name) and all(self.kind(c) in ("Affine", "Linear") for c in self.dst(name))):
            batch = True
            warnings.warn(f"Flatten {name!r}: start_dim {start} read as a batch-first axis (as torch counts), "
                          f"flattening the whole sample for {self.dst(name)[0]!r}", stacklevel=6)
        if batch:
            if start == 0:
                raise NIRError(f"node {name!r} (Flatten) flattens the batch axis into the sample; use start_dim >= 1")
            start, end = shift(start), shift(end)
        new_rank = out_rank(start, end)
        if lifted[name]:
            to_ir = lambda d: 0 if (d + 2 if d < 0 else d) == 0 else 2  # noqa: E731
            lifted[name] = new_rank == 2
            start, end = to_ir(start), to_ir(end)
        rank[name] = new_rank if new_rank is not None else r
        return ir.Flatten(start, end)

    def _reaches_conv1d(self, name: str) -> bool:
        return any(self.kind(c) == "Conv1d" or (self.kind(c) in NEURONS and self._reaches_conv1d(c)) for c in self.dst(name))

    def _param(self, name: str, node: dict, field: str, shape: tuple[int, ...], lifted: bool, default=None) -> np.ndarray:
        value = _array(node.get(field, default), name, field)
        if lifted and value.ndim == 2:
            value = value[:, None, :]
        try:
            return np.broadcast_to(value, shape).astype(np.float64)
        except ValueError:
            raise NIRError(f"node {name!r} ({node['type']}): {field} has shape {list(value.shape)}, the layer is {list(shape)}") from None

    def _neuron(self, name: str, node: dict, shape: tuple[int, ...], lifted: bool) -> tuple[ir.LIF | ir.LI, np.ndarray | None]:
        """The IR neuron, and the constant input ``x`` with ``gain * x = (1 - alpha) v_leak``
        (None when v_leak is 0) that stands for a resting potential."""
        kind = node["type"]

        def p(field: str, default=None) -> np.ndarray:
            return self._param(name, node, field, shape, lifted, default)

        def tau(field: str) -> np.ndarray:
            value = p(field)
            if not np.all(value > 0):  # NaN fails too; inf (no leak) passes
                bad = value[~(value > 0)].ravel()[0]
                raise NIRError(f"node {name!r} ({kind}): {field} = {bad:g} is not a positive time constant; "
                               f"the file is damaged or wrong, write it again with {field} > 0 (in seconds)")
            return value

        zeros, ones = np.zeros(shape), np.ones(shape)
        leak = alpha_syn = zeros
        if kind in ("LIF", "LI"):
            alpha, leak = alpha_of(tau("tau"), self.dt, self.discretisation), p("v_leak", 0.0)
            gain = (alpha if kind == "LI" else ones) if self.rockpool else (1 - alpha) * p("r")
        elif kind in ("IF", "I"):
            alpha, gain = ones, self.dt * p("r")
        elif kind in ("CubaLIF", "CubaLI"):
            alpha_syn = alpha_of(tau("tau_syn"), self.dt, self.discretisation)
            alpha_syn = np.where(np.abs(alpha_syn) <= 1e-6, 0.0, alpha_syn)
            alpha, leak = alpha_of(tau("tau_mem"), self.dt, self.discretisation), p("v_leak", 0.0)
            gain = alpha_syn if self.rockpool else (1 - alpha) * p("r") * (1 - alpha_syn) * p("w_in", 1.0)
        else:
            alpha, gain = zeros, ones
        gain = gain * p("_scale", 1.0)
        gain = np.where(np.abs(gain - 1) <= 4 * self._eps(node), 1.0, gain)
        drive = None
        if np.any(leak != 0):
            if np.any(alpha_syn[leak != 0] != 0):
                raise NIRError(f"node {name!r} ({kind}): v_leak is not 0 on neurons with a synaptic current; snnmap neurons rest at 0 "
                               "and a bias would pass through the current's filter, so only tau_syn = dt (no current memory) folds it")
            if np.any(gain[leak != 0] == 0):
                raise NIRError(f"node {name!r} ({kind}): v_leak is not 0 where the input gain is 0; snnmap neurons rest at 0")
            drive = np.divide((1 - alpha) * leak, gain, out=np.zeros(shape), where=leak != 0)
        for what, a in (("alpha", alpha), ("alpha_syn", alpha_syn)):
            if not np.all((a >= 0) & (a <= 1)):
                raise NIRError(f"node {name!r} ({kind}): its time constant gives {what} {a.min():.3g}..{a.max():.3g}, outside [0, 1], "
                               f"with dt={self.dt:g} ({self.discretisation}); pass a smaller --dt or --discretisation exact")
        if kind in READOUTS:
            return ir.LI(_compact(alpha), _compact(gain), _compact(alpha_syn)), drive
        threshold = p("threshold") if kind == "Threshold" else p("v_threshold")
        reset = zeros if kind == "Threshold" else p("v_reset", 0.0)
        return ir.LIF(_compact(alpha), _compact(gain), _compact(threshold), _compact(reset),
                      _gain_mode(self.info.get("gain_modes", {}).get(name), alpha, gain), _compact(alpha_syn)), drive

    def _fold_drive(self, name: str, drive: np.ndarray, nodes: dict[str, ir.Node]) -> None:
        """Add a neuron's resting-potential input ``drive`` to the bias of the synaptic layer
        that alone feeds it; snnmap neurons rest at 0, so there is nowhere else to put it."""
        sources = self.src(name)
        layer = nodes[sources[0]] if len(sources) == 1 else None
        fix = "snnmap neurons rest at 0, and v_leak folds into the bias of a lone Affine, Linear or Conv feeding the neuron"
        if not isinstance(layer, (ir.Linear, ir.Conv2d)) or self.consumers(sources[0]) != [name]:
            raise NIRError(f"node {name!r} ({self.kind(name)}): v_leak is not 0 and the neuron is not fed by one layer of its own; {fix}")
        if isinstance(layer, ir.Conv2d):
            per_channel = drive.reshape(drive.shape[0], -1)
            if not np.allclose(per_channel, per_channel[:, :1], rtol=1e-6, atol=0):
                raise NIRError(f"node {name!r} ({self.kind(name)}): v_leak / r varies within a channel after a conv; {fix} per channel")
            drive = per_channel[:, 0]
        bias = np.zeros(drive.shape[0], np.float32) if layer.bias is None else layer.bias
        nodes[sources[0]] = dataclasses.replace(layer, bias=(bias + drive).astype(np.float32))

    @staticmethod
    def _eps(node: dict) -> float:
        """The rounding of the file's floats (a float32 ``r = tau/dt`` misses unit gain by a few of them)."""
        kinds = [np.asarray(_plain(node[f])).dtype for f in ("tau", "tau_mem", "tau_syn", "r", "w_in") if node.get(f) is not None]
        return max([float(np.finfo(k).eps) for k in kinds if np.issubdtype(k, np.floating)], default=0.0)

    def _check_declared(self, name: str, shapes: dict[str, tuple[int, ...]], lifted: dict[str, bool]) -> None:
        node, kind = self.nodes[name], self.kind(name)
        sources = self.src(name)
        if not sources:
            return
        actual = shapes[sources[0]]
        if lifted[sources[0]]:
            actual = (actual[0], *actual[2:])
        field, actual = {"Output": ("shape", actual), "Flatten": ("input_type", actual),
                         "Conv2d": ("input_shape", actual[1:]), "Conv1d": ("input_shape", actual[1:])}.get(kind, (None, ()))
        declared = _shape(node.get(field)) if field else None
        while declared is not None and len(declared) > len(actual) and declared[0] == 1:  # leading batch/time dims ([1, 1, N] from Rockpool)
            declared = declared[1:]
        if declared is not None and declared != actual:
            raise NIRError(f"node {name!r} ({kind}): the file declares {field} {list(declared)}, but its input has shape {list(actual)}")

    def _merge_concats(self) -> None:
        """Rejoin the per-port parts that the exporter split a Concat-fed Linear/Conv2d into."""
        for layer, spec in self.info.get("concats", {}).items():
            parts, concat = list(spec.get("parts", [])), spec.get("concat")
            if (layer in self.nodes or not parts or any(p not in self.nodes or len(self.src(p)) != 1 for p in parts)
                    or len({tuple(self.consumers(p)) for p in parts}) != 1):
                continue
            if concat not in self.nodes:
                self.nodes[concat] = {"type": "_Concat", "axis": int(spec.get("axis", 0))}
                self.edges += [(self.src(p)[0], concat, i) for i, p in enumerate(parts)]
            weight = np.concatenate([_array(self.nodes[p].get("weight"), p, "weight") for p in parts], axis=1)
            self.nodes[layer] = {**self.nodes[parts[0]], "weight": weight}
            self.edges += [(concat, layer, 0)] + [(layer, b, q) for a, b, q in self.edges if a == parts[0]]
            self.delayed |= {(layer, b) for a, b in self.delayed if a == parts[0]}
            for p in parts:
                self.edges = [e for e in self.edges if p not in e[:2]]
                self.delayed = {e for e in self.delayed if p not in e}
                del self.nodes[p]

    def _maxpools(self) -> None:
        for name in self.order():
            if self.nodes.get(name, {}).get("type") != "SumPool2d" or len(self.dst(name)) != 1:
                continue
            (lif,) = self.dst(name)
            node = self.nodes[lif]
            flagged = name in self.info.get("maxpools", [])
            spikes = self.src(name) and all(self.kind(s) in (*NEURONS, "_MaxPool") for s in self.src(name))
            by_snnmap = "maxpools" in self.info  # snnmap lists its max pools; the same pattern elsewhere is a sum pool and a LIF
            if node["type"] == "LIF" and self.src(lif) == [name] and (flagged or (spikes and not by_snnmap)) and self._is_or(lif, node):
                self.nodes[name]["type"] = "_MaxPool"
                self._bypass(lif)

    def _is_or(self, name: str, node: dict) -> bool:
        """The LIF that follows a SumPool2d to make it a max pool on spikes."""
        wanted = {"tau": self.dt, "r": 1.0, "v_leak": 0.0, "v_threshold": MAXPOOL_THRESHOLD, "v_reset": 0.0}
        try:
            return all(_close(_array(node.get(f, 0.0 if f == "v_reset" else None), name, f), v) for f, v in wanted.items())
        except NIRError:
            return False

    def _scales(self) -> None:
        for name in [k for k, v in self.nodes.items() if v["type"] == "Scale"]:
            scale = _array(self.nodes[name].get("scale"), name, "scale")
            consumers = self.dst(name)
            sources = self.src(name)
            layer = self.nodes[sources[0]] if len(sources) == 1 and self.consumers(sources[0]) == [name] else {}
            if consumers and all(self.kind(c) in NEURONS and self.src(c) == [name] and not self._recurrent_into(c) for c in consumers):
                for c in consumers:
                    self.nodes[c]["_scale"] = scale * _array(self.nodes[c].get("_scale", 1.0), c, "_scale")
                self._bypass(name)
            elif layer.get("type") in ("Affine", "Linear") and scale.ndim == 1:  # e.g. before a recurrent neuron: scale the layer's rows
                for field in ("weight", "bias"):
                    if layer.get(field) is not None:
                        value = _f32(layer[field], sources[0], field)
                        layer[field] = value * (scale[:, None] if field == "weight" else scale)
                self._bypass(name)
            elif scale.ndim == 1:
                self.nodes[name] = {"type": "Linear", "weight": np.diag(scale)}
            else:
                raise NIRError(f"node {name!r} (Scale): a {scale.ndim}-D scale that does not alone feed neurons has no IR "
                               "counterpart; snnmap folds Scale into the gain of the neurons it feeds, or makes a 1-D Scale a diagonal Linear")
