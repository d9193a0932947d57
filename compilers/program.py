"""The Program: a mapped network as plain arrays, written atomically as
``OUTDIR/program.json`` + ``OUTDIR/program.npz`` and loadable on its own.

It holds everything the event simulator needs and nothing it must recompute: the
target, the integer neuron parameters per neuron, the synapse table (CSR by source id),
the multicast routes (per source, its destination cores), the dense input layers,
and the placement of every core on the mesh.
"""

from __future__ import annotations

import dataclasses
import os
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from snnmap import __version__
from snnmap.bundle import read_bundle, write_bundle
from snnmap.compilers.partition import Partition
from snnmap.compilers.placement import Placement, physical_slots
from snnmap.compilers.qgraph import InputPort, QGraph, Shaped
from snnmap.compilers.synapses import NeuronIndex, Synapses
from snnmap.compilers.whole_layers import memory_use
from snnmap.errors import SnnmapError
from snnmap.hw_models.target import Core, Target, target_from_data, target_to_data

FORMAT = "snnmap-program"
VERSION = 3  # 2: a weight exponent per synapse (synapse_shift) instead of one per population; 3: json_sha256 required


@dataclass(frozen=True, eq=False)
class PopulationEntry(Shaped):
    """One population's neurons ``offset .. offset + size`` and its per-layer constants."""

    name: str
    shape: tuple[int, ...]
    kind: str
    offset: int
    decay: int
    alpha: float
    gain: float
    current_decay: int | None = None  # CUBA layers: the synaptic current's decay constant
    extra_current_decays: tuple[int, ...] = ()  # those of currents 1, 2, ... of a neuron with several

    @property
    def current_decays(self) -> tuple[int, ...]:
        """Every synaptic current's decay constant, current 0 first; () without a current state."""
        return () if self.current_decay is None else (self.current_decay, *self.extra_current_decays)


@dataclass(frozen=True, eq=False)
class DenseEntry:
    """A real-valued input layer, computed as MACs: ``floor(W @ x[src_index] * 2**shift)`` into a population."""

    name: str
    input: str
    population: str
    weight: np.ndarray  # int64 [out, columns]
    src_index: np.ndarray | None
    shift: int


@dataclass(frozen=True, eq=False)
class Program:
    target: Target
    inputs: tuple[InputPort, ...]
    input_offsets: dict[str, int]  # spike inputs -> first source id
    populations: tuple[PopulationEntry, ...]
    outputs: dict[str, str]
    neurons: int
    sources: int
    threshold: np.ndarray  # int64 [N]
    bias: np.ndarray  # int64 [N]
    core_of: np.ndarray  # int32 [N]
    synapse_indptr: np.ndarray  # int64 [S + 1]
    synapse_target: np.ndarray  # int32 [nnz]
    synapse_weight: np.ndarray  # int16 [nnz]
    synapse_shift: np.ndarray  # int8 [nnz], the weight exponent: a synapse delivers weight * 2**shift
    route_indptr: np.ndarray  # int64 [S + 1]
    route_core: np.ndarray  # int32 [R]
    route_synapses: np.ndarray  # int32 [R]
    route_nonzero: np.ndarray  # int32 [R]
    dense: tuple[DenseEntry, ...]
    core_chip: np.ndarray  # int32 [cores]
    core_row: np.ndarray  # int32 [cores], tile row on the global mesh
    core_col: np.ndarray  # int32 [cores], tile column on the global mesh (chips side by side)
    core_slot: np.ndarray  # int32 [cores], core within its tile
    metadata: dict[str, Any] = field(default_factory=dict)
    synapse_current: np.ndarray | None = None  # int8 [nnz], the synaptic current of its target (None: current 0 everywhere)

    @property
    def currents(self) -> int:
        """The most synaptic currents any population's neurons have."""
        return max((1 + len(p.extra_current_decays) for p in self.populations), default=1)

    @property
    def cores(self) -> int:
        return int(self.core_chip.size)

    def population(self, name: str) -> PopulationEntry:
        return next(p for p in self.populations if p.name == name)

    def core_budgets(self) -> list[Core]:
        """The budget of every core: its core group's, looked up from where it was placed."""
        return self.target.core_budget(physical_slots(self.placement(), self.target.chip))

    def placement(self) -> Placement:
        """The placement the cores were mapped with (its optimisation costs are not stored)."""
        chip = self.target.chip
        k = self.core_chip.astype(np.int64)
        return Placement(chip=k, tile_row=self.core_row.astype(np.int64), tile_col=self.core_col - k * chip.mesh_cols,
                         global_col=self.core_col.astype(np.int64), slot=self.core_slot.astype(np.int64), cost_before=float("nan"),
                         cost_after=float("nan"), hop_costs=(1.0, 1.0), n_chips=int(k.max()) + 1, mesh_rows=chip.mesh_rows,
                         mesh_cols=chip.mesh_cols, cores_per_tile=chip.cores_per_tile, passes=0, swaps=0)


def build_program(qgraph: QGraph, index: NeuronIndex, synapses: Synapses, partition: Partition, placement: Placement, target: Target,
                  metadata: dict[str, Any] | None = None) -> Program:
    """Assemble the Program from the compiler passes' results."""
    entries, thresholds, biases = [], [], []
    for name, pop in qgraph.populations.items():
        entries.append(PopulationEntry(name, pop.shape, pop.kind, index.offsets[name], pop.decay, pop.alpha, pop.gain, pop.current_decay,
                                       pop.extra_current_decays))
        thresholds.append(np.broadcast_to(pop.threshold, pop.shape).ravel())
        biases.append(np.broadcast_to(pop.bias, pop.shape).ravel())
    dense = tuple(DenseEntry(p.name, p.src, p.dst, p.weight.astype(np.int64), p.src_index, p.shift)
                  for p in qgraph.projections if p.src in qgraph.inputs and qgraph.inputs[p.src].encoding == "dense")
    recorded = {"core_memory": _core_memory(qgraph, index, partition, placement, target)} if target.whole_layers else {}
    return Program(
        target=target, inputs=tuple(qgraph.inputs.values()),
        input_offsets={n: index.offsets[n] for n, p in qgraph.inputs.items() if p.encoding == "spikes"},
        populations=tuple(entries), outputs=dict(qgraph.outputs), neurons=index.neurons, sources=index.sources,
        threshold=np.concatenate(thresholds).astype(np.int64), bias=np.concatenate(biases).astype(np.int64),
        core_of=partition.core_of, synapse_indptr=synapses.indptr, synapse_target=synapses.target, synapse_weight=synapses.weight,
        synapse_shift=synapses.shift,
        route_indptr=partition.route_indptr, route_core=partition.route_core, route_synapses=partition.route_synapses,
        route_nonzero=partition.route_nonzero, dense=dense,
        core_chip=np.asarray(placement.chip, np.int32), core_row=np.asarray(placement.tile_row, np.int32),
        core_col=np.asarray(placement.global_col, np.int32), core_slot=np.asarray(placement.slot, np.int32),
        metadata={"snnmap_version": __version__, **(metadata or {}), **recorded}, synapse_current=synapses.current,
    )


def _core_memory(qgraph: QGraph, index: NeuronIndex, partition: Partition, placement: Placement, target: Target) -> list[dict[str, Any]]:
    """Metadata "core_memory" of a whole-layer target: per core, the neuron entries and the entries per
    weight memory of the populations on it, as the fit check counts them
    (:func:`snnmap.compilers.whole_layers.memory_use`); the cost report reads its memory figures from it."""
    held: list[list[str]] = [[] for _ in range(partition.cores)]
    for name in qgraph.populations:
        held[int(partition.core_of[index.offsets[name]])].append(name)
    return memory_use(qgraph, target, held, target.core_budget(physical_slots(placement, target.chip)))


_ARRAYS = ("threshold", "bias", "core_of", "synapse_indptr", "synapse_target", "synapse_weight", "synapse_shift", "route_indptr", "route_core",
           "route_synapses", "route_nonzero", "core_chip", "core_row", "core_col", "core_slot")


def save_program(program: Program, outdir: str | os.PathLike) -> Path:
    """Write ``OUTDIR/program.json`` and ``OUTDIR/program.npz`` atomically; return the json path."""
    arrays = {name: getattr(program, name) for name in _ARRAYS}
    if program.synapse_current is not None:
        arrays["synapse_current"] = program.synapse_current
    dense_docs = []
    for i, d in enumerate(program.dense):
        arrays[f"dense{i}/weight"] = d.weight
        if d.src_index is not None:
            arrays[f"dense{i}/src_index"] = d.src_index
        dense_docs.append({"name": d.name, "input": d.input, "population": d.population, "shift": d.shift, "has_index": d.src_index is not None})
    document = {
        "format": FORMAT, "version": VERSION,
        "target": target_to_data(program.target),
        "inputs": [dataclasses.asdict(p) for p in program.inputs],
        "input_offsets": program.input_offsets,
        "populations": [dataclasses.asdict(p) for p in program.populations],
        "outputs": program.outputs, "neurons": program.neurons, "sources": program.sources,
        "dense": dense_docs, "metadata": program.metadata,
    }
    path = Path(outdir) / "program.json"
    write_bundle(path, document, arrays)
    return path


def load_program(path: str | os.PathLike) -> Program:
    """Read a program from OUTDIR or its program.json / program.npz, checking format, version and checksum."""
    path = Path(path)
    if path.is_dir():
        path = path / "program.json"
    document, arrays = read_bundle(path, FORMAT, (1, 2, VERSION), unchecked=(1, 2))
    try:
        if document["version"] == 1:
            document, arrays = _from_version_1(document, arrays)
        dense = tuple(
            DenseEntry(d["name"], d["input"], d["population"], arrays[f"dense{i}/weight"],
                       arrays[f"dense{i}/src_index"] if d["has_index"] else None, d["shift"])
            for i, d in enumerate(document["dense"]))
        program = Program(
            target=target_from_data(document["target"], f"{path} (embedded target)"),
            inputs=tuple(InputPort(**{**p, "shape": tuple(p["shape"])}) for p in document["inputs"]),
            input_offsets=document["input_offsets"],
            populations=tuple(PopulationEntry(**{**p, "shape": tuple(p["shape"]), "extra_current_decays": tuple(p.get("extra_current_decays", ()))})
                              for p in document["populations"]),
            outputs=document["outputs"], neurons=document["neurons"], sources=document["sources"],
            dense=dense, metadata=document["metadata"], synapse_current=arrays.get("synapse_current"), **{name: arrays[name] for name in _ARRAYS})
    except (KeyError, TypeError) as exc:
        raise SnnmapError(f"{path}: malformed program ({type(exc).__name__}: {exc}); compile it again") from None
    if program.synapse_indptr.size != program.sources + 1 or program.threshold.size != program.neurons:
        raise SnnmapError(f"{path}: array sizes do not match the program's neuron counts; compile it again")
    return program


def _from_version_1(document: dict[str, Any], arrays: dict[str, np.ndarray]) -> tuple[dict[str, Any], dict[str, np.ndarray]]:
    """A version-1 program held one weight exponent per population: give it to each synapse into it."""
    populations = [{k: v for k, v in p.items() if k != "shift"} for p in document["populations"]]
    per_neuron = np.concatenate([np.full(int(np.prod(p["shape"])), p["shift"], np.int8) for p in document["populations"]])
    return {**document, "populations": populations}, {**arrays, "synapse_shift": per_neuron[arrays["synapse_target"]]}
