"""The values between the compiler passes: the spiking graph and the quantized QGraph.

Both describe a network as neuron *populations* (a LIF layer, or the OR-neurons a max
pool lowers to) fed by weighted *projections* from sources (populations or network
inputs). Flatten and Concat do not survive: they only reindex, and projections carry
that reindexing as ``src_index``. A projection's input is

- ``linear``: ``x = flat(src)[src_index]`` (all of ``flat(src)`` when None), then ``W @ x``;
- ``conv2d``: ``x = src[src_index]`` (a channel selection; all channels when None), cropped
  to its top-left ``crop`` rows and columns where set, then
  ``conv2d(x, W, stride, padding, dilation, groups)``;
- ``sumpool``: ``x = src[src_index]``, then ``W * sum over each window`` (W a scalar).

A projection with ``delay`` 1 is recurrent: it reads its source's spikes of the previous
step; its source is the population itself or a later one (feedback).

In the :class:`SpikingGraph` weights are floats and a population's input current is
``J = sum of its projections + bias``. In the :class:`QGraph` they are integers and a
projection contributes ``acc * 2**shift`` (``floor(acc / 2**-shift)`` for a negative shift,
which only dense inputs use) to the exact int64 current.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Mapping
from dataclasses import dataclass, field
from types import MappingProxyType
from typing import Any, Literal

import numpy as np

from snnmap.bundle import read_bundle, write_bundle
from snnmap.errors import SnnmapError
from snnmap.hw_models.neuron import NeuronSpec
from snnmap.ir.nodes import Shape

Encoding = Literal["spikes", "dense"]
ProjectionOp = Literal["linear", "conv2d", "sumpool"]


class Shaped:
    """A value with a per-sample ``shape``; ``size`` is its element count."""

    shape: Shape

    @property
    def size(self) -> int:
        return int(np.prod(self.shape))


@dataclass(frozen=True, eq=False)
class InputPort(Shaped):
    """A network input: binary ``spikes`` (events, SOPs) or real-valued ``dense`` (MACs)."""

    name: str
    shape: Shape
    encoding: Encoding
    scale_exponent: int = 0  # dense, quantized: x_int = round(x * 2**scale_exponent)
    bits: int = 0  # dense, quantized: signed width of x_int


@dataclass(frozen=True, eq=False)
class Projection:
    """Weighted connections from ``src`` into the input current of population ``dst``."""

    name: str
    layer: str  # the float IR node it came from
    src: str
    dst: str
    op: ProjectionOp
    weight: np.ndarray
    src_index: np.ndarray | None = None
    stride: tuple[int, int] = (1, 1)
    padding: tuple[int, int] = (0, 0)
    dilation: tuple[int, int] = (1, 1)
    groups: int = 1
    kernel_size: tuple[int, int] = (1, 1)
    shift: int = 0
    delay: int = 0
    crop: tuple[int, int] | None = None  # conv2d: it reads only the top-left crop of its source map
    current: int = 0  # which synaptic current of ``dst`` it feeds (0 unless dst has several)

    def with_weight(self, weight: np.ndarray, shift: int) -> Projection:
        return dataclasses.replace(self, weight=weight, shift=shift)


@dataclass(frozen=True, eq=False)
class Population(Shaped):
    """Float neurons: ``I = alpha_syn*I + J``, ``V = alpha*V + gain*I``; spike when
    ``V >= v_threshold``; reset V to 0 (``I = J`` when ``alpha_syn`` is 0).

    ``kind`` is "lif", "pool" (a max pool on spikes: unit weights, threshold 1, no
    memory) or "readout" (an LI: never fires, threshold +inf; its membrane is the output).
    Arrays broadcast to ``shape``; ``bias`` is added to J before the gain.
    ``extra_alpha_syn`` are the decays of currents 1, 2, ... of a neuron with several
    synaptic currents (Xylo's two): ``I_k = alpha_syn_k*I_k + J_k``, ``V = alpha*V + gain*sum_k I_k``,
    J_k the projections with ``current == k`` (the bias joins J_0).
    """

    name: str
    shape: Shape
    kind: Literal["lif", "pool", "readout"]
    alpha: float
    gain: np.ndarray
    v_threshold: np.ndarray
    bias: np.ndarray
    alpha_syn: float = 0.0
    extra_alpha_syn: tuple[float, ...] = ()

    @property
    def current_alphas(self) -> tuple[float, ...]:
        """The decay of every synaptic current, current 0 first."""
        return (self.alpha_syn, *self.extra_alpha_syn)

    @property
    def currents(self) -> int:
        """How many synaptic currents a neuron has (the drives J_k its projections feed)."""
        return 1 + len(self.extra_alpha_syn)


class _Network:
    """Lookups shared by SpikingGraph and QGraph."""

    inputs: Mapping[str, InputPort]
    populations: Mapping
    projections: tuple[Projection, ...]

    def into(self, population: str) -> list[Projection]:
        return [p for p in self.projections if p.dst == population]

    def source_shape(self, name: str) -> Shape:
        return (self.inputs[name] if name in self.inputs else self.populations[name]).shape


@dataclass(frozen=True, eq=False)
class SpikingGraph(_Network):
    """The lowered float network: inputs, populations in evaluation order, projections."""

    inputs: Mapping[str, InputPort]
    populations: Mapping[str, Population]
    projections: tuple[Projection, ...]
    outputs: Mapping[str, str]  # output name -> population
    metadata: Mapping[str, Any] = field(default_factory=dict)


@dataclass(frozen=True, eq=False)
class QPopulation(Shaped):
    """Integer neurons per the target's NeuronSpec; ``scale`` is integer membrane units per
    float unit (per output channel where the target allows it); ``current_decay`` is the
    CUBA current's decay constant, None for a layer without a current state;
    ``extra_current_decays`` those of currents 1, 2, ... (a neuron with several currents)."""

    name: str
    shape: Shape
    kind: Literal["lif", "pool", "readout"]
    decay: int
    threshold: np.ndarray  # int64, broadcast to shape
    bias: np.ndarray  # int64, broadcast to shape
    scale: np.ndarray  # float64, broadcast to shape
    alpha: float
    gain: float
    current_decay: int | None = None
    alpha_syn: float = 0.0
    extra_current_decays: tuple[int, ...] = ()

    @property
    def current_decays(self) -> tuple[int, ...]:
        """The decay constant of every synaptic current, current 0 first; () without a current state."""
        return () if self.current_decay is None else (self.current_decay, *self.extra_current_decays)

    @property
    def currents(self) -> int:
        """How many synaptic currents a neuron has (the drives J_k its projections feed)."""
        return 1 + len(self.extra_current_decays)


@dataclass(frozen=True, eq=False)
class QGraph(_Network):
    """The quantized network for one target's integer neuron format."""

    inputs: Mapping[str, InputPort]
    populations: Mapping[str, QPopulation]
    projections: tuple[Projection, ...]
    outputs: Mapping[str, str]
    spec: NeuronSpec
    target: str
    metadata: Mapping[str, Any] = field(default_factory=dict)

    def __post_init__(self) -> None:
        for name in ("inputs", "populations", "outputs", "metadata"):
            object.__setattr__(self, name, MappingProxyType(dict(getattr(self, name))))


QGRAPH_FORMAT = "snnmap-qgraph"
QGRAPH_VERSION = 2  # 2: json_sha256 required
_PROJECTION_ARRAYS = ("weight", "src_index")


def save_qgraph(qgraph: QGraph, path) -> None:
    """Write ``STEM.json`` + ``STEM.npz`` (see :mod:`snnmap.bundle`)."""
    arrays: dict[str, np.ndarray] = {}
    populations = []
    for name, pop in qgraph.populations.items():
        for key in ("threshold", "bias", "scale"):
            arrays[f"pop/{name}/{key}"] = getattr(pop, key)
        populations.append({"name": name, "shape": list(pop.shape), "kind": pop.kind, "decay": pop.decay, "alpha": pop.alpha, "gain": pop.gain,
                            "current_decay": pop.current_decay, "alpha_syn": pop.alpha_syn,
                            **({"extra_current_decays": list(pop.extra_current_decays)} if pop.extra_current_decays else {})})
    projections = []
    for i, p in enumerate(qgraph.projections):
        doc = {f.name: getattr(p, f.name) for f in dataclasses.fields(p) if f.name not in _PROJECTION_ARRAYS}
        for key in _PROJECTION_ARRAYS:
            if getattr(p, key) is not None:
                arrays[f"proj/{i}/{key}"] = getattr(p, key)
        projections.append(doc)
    document = {
        "format": QGRAPH_FORMAT, "version": QGRAPH_VERSION, "target": qgraph.target, "spec": dataclasses.asdict(qgraph.spec),
        "inputs": [dataclasses.asdict(p) for p in qgraph.inputs.values()], "populations": populations,
        "projections": projections, "outputs": dict(qgraph.outputs), "metadata": dict(qgraph.metadata),
    }
    write_bundle(path, document, arrays)


def load_qgraph(path) -> QGraph:
    """Read a QGraph written by :func:`save_qgraph`."""
    document, arrays = read_bundle(path, QGRAPH_FORMAT, (1, QGRAPH_VERSION), unchecked=(1,))
    try:
        populations = {
            d["name"]: QPopulation(d["name"], tuple(d["shape"]), d["kind"], d["decay"], arrays[f"pop/{d['name']}/threshold"],
                                   arrays[f"pop/{d['name']}/bias"], arrays[f"pop/{d['name']}/scale"], d["alpha"], d["gain"],
                                   d.get("current_decay"), d.get("alpha_syn", 0.0), tuple(d.get("extra_current_decays", ())))
            for d in document["populations"]}
        projections = tuple(
            Projection(**{k: tuple(v) if isinstance(v, list) else v for k, v in d.items()},
                       **{key: arrays.get(f"proj/{i}/{key}") for key in _PROJECTION_ARRAYS})
            for i, d in enumerate(document["projections"]))
        inputs = {d["name"]: InputPort(**{**d, "shape": tuple(d["shape"])}) for d in document["inputs"]}
        return QGraph(inputs, populations, projections, document["outputs"], NeuronSpec(**document["spec"]), document["target"], document["metadata"])
    except (KeyError, TypeError, ValueError) as exc:
        raise SnnmapError(f"{path}: malformed qgraph ({type(exc).__name__}: {exc}); compile again") from None
