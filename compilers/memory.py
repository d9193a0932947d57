"""Memory entries as a target's layouts count them (see `snnmap.hw_models.target.WeightMemory`).

A projection's entries depend only on the projection and the memory's layout; a
population's neuron entries on its shape and the core's neuron layout. The mapper and the
report both count with these functions, so a fit verdict and a memory figure cannot disagree.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence

import networkx as nx
import numpy as np

from snnmap.compilers.qgraph import Projection, QGraph
from snnmap.hw_models.target import Core, WeightMemory
from snnmap.reports.counting import projection_fanout


def _pow2_bits(n: int) -> int:
    """ceil(log2 n) for n >= 1."""
    return max(int(n) - 1, 0).bit_length()


def neuron_entries(shape: tuple[int, ...], layout: str) -> int:
    """Neuron memory entries of a population: its size ("packed"), or for "power_of_two"
    C * 2**(ceil(log2 H) + ceil(log2 W)) for a (C, H, W) map (a flat population: its size)."""
    if layout == "power_of_two" and len(shape) == 3:
        c, h, w = shape
        return c << (_pow2_bits(h) + _pow2_bits(w))
    return math.prod(shape)


def kernel_geometry(qgraph: QGraph, p: Projection) -> tuple[int, int, int]:
    """(c_in, kernel taps kh*kw, c_out) of a projection read as a convolution, as a chip that
    pools spikes in hardware stores it: a pool folded into the layer (graph metadata
    "pooled_inputs") is undone, so the kernel is the layer's own on the pooled input. A Linear
    on a (C, H, W) source is a conv with an H x W kernel; on a flat source of n values, n
    channels of 1 x 1; c_in of a conv is its weight's (per group)."""
    pooled = qgraph.metadata.get("pooled_inputs", {}).get(p.layer)
    weight_shape = tuple(pooled["weight_shape"]) if pooled else p.weight.shape
    src_shape = tuple(pooled["input_shape"]) if pooled else qgraph.source_shape(p.src)
    c_out = p.weight.shape[0]  # the projection's own, which a narrowed layer changes
    if p.op == "conv2d":
        _, c_in, kh, kw = weight_shape
        return c_in, kh * kw, c_out
    _, columns = weight_shape
    if len(src_shape) == 3 and p.src_index is None and columns == math.prod(src_shape):
        return src_shape[0], src_shape[1] * src_shape[2], c_out
    return columns, 1, c_out


def projection_entries(qgraph: QGraph, p: Projection, layout: str) -> int:
    """Entries projection ``p`` takes in a memory of ``layout``."""
    if layout == "kernel_power_of_two":
        if p.op == "sumpool":
            return 0
        c_in, taps, c_out = kernel_geometry(qgraph, p)
        return c_in << (_pow2_bits(taps) + _pow2_bits(c_out))
    if layout == "kernel" and p.op == "conv2d":
        return int(p.weight.size)
    fanout = projection_fanout(p, qgraph.source_shape(p.src), qgraph.populations[p.dst].shape, nonzero=layout == "sparse")
    return int(fanout.sum())  # the synapses (non-zero ones for "sparse"), from the geometry: nothing is expanded


def has_bias(qgraph: QGraph, name: str) -> bool:
    """Whether population ``name`` was trained with a bias (which takes bias memory even where it
    quantizes to zero); qgraphs written before this was recorded: a non-zero integer bias."""
    biased = qgraph.metadata.get("biased_layers")
    return name in biased if biased is not None else bool(np.any(qgraph.populations[name].bias))


def source_kind(qgraph: QGraph, p: Projection, local: set[str]) -> str:
    """"input", "local" (the source sits on the same core as the target) or "remote"."""
    if p.src in qgraph.inputs:
        return "input"
    return "local" if p.src in local else "remote"


def memory_for(core: Core, weight_bits: int, kind: str) -> int | None:
    """Index of the first memory of ``core`` that stores synapses from a ``kind`` source, or None."""
    for i, memory in enumerate(core.weight_memories(weight_bits)):
        if memory.sources in ("any", kind):
            return i
    return None


def describe(memory: WeightMemory) -> str:
    """E.g. 'the 32,000-entry sparse memory for local sources'."""
    return f"the {memory.entries:,}-entry {memory.layout.replace('_', ' ')} memory for {memory.sources} sources"


def shared_shifts(qgraph: QGraph, core_of: np.ndarray, offsets: Mapping[str, int], budgets: Sequence[Core]) -> dict[str, int]:
    """Under ``weight_exponent = "memory"``: the stored weight exponent of every spike-driven
    projection, the largest of those stored in the same weight memory (on each core that holds
    some of its targets, the memory that takes its source kind), so that each memory holds one
    exponent; projections linked through memories they share (a layer split over cores) share it too."""
    spikes = [p for p in qgraph.projections if not (p.src in qgraph.inputs and qgraph.inputs[p.src].encoding == "dense")]
    cores_of = {name: np.unique(core_of[offsets[name]:offsets[name] + pop.size]) for name, pop in qgraph.populations.items()}
    local = {int(c): {name for name, cores in cores_of.items() if c in cores} for c in np.unique(core_of)}
    links = nx.Graph()
    for p in spikes:
        links.add_node(p.name)
        for core in cores_of[p.dst].tolist():
            links.add_edge(p.name, ("memory", core, memory_for(budgets[core], qgraph.spec.weight_bits, source_kind(qgraph, p, local[core]))))
    shifts = {p.name: p.shift for p in spikes}
    out = {}
    for group in nx.connected_components(links):
        names = [n for n in group if n in shifts]
        out.update(dict.fromkeys(names, max(shifts[n] for n in names)))
    return out
