"""Memory entries as a target's layouts count them (see `snnmap.hw_models.target.WeightMemory`).

A projection's entries depend only on the projection and the memory's layout; a
population's neuron entries on its shape and the core's neuron layout. The mapper and the
report both count with these functions, so a fit verdict and a memory figure cannot disagree.
"""

from __future__ import annotations

import math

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
