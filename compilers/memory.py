"""Memory entries as a target's layouts count them (see `snnmap.hw_models.target.WeightMemory`).

A projection's entries depend only on the projection and the memory's layout; a
population's neuron entries on its shape and the core's neuron layout. The mapper and the
report both count with these functions, so a fit verdict and a memory figure cannot disagree.
"""

from __future__ import annotations

import math

import numpy as np

from snnmap.compilers.qgraph import Projection, QGraph
from snnmap.compilers.synapses import expand
from snnmap.hw_models.target import Core, WeightMemory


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


def kernel_geometry(p: Projection, src_shape: tuple[int, ...]) -> tuple[int, int, int]:
    """(c_in, kernel taps kh*kw, c_out) of a projection read as a convolution (a Linear on a
    (C, H, W) source is a conv with an H x W kernel; on a flat source of n values, n channels of 1 x 1)."""
    if p.op == "conv2d":
        c_out, per_group_in, kh, kw = p.weight.shape
        return per_group_in * p.groups, kh * kw, c_out
    out, columns = p.weight.shape
    if len(src_shape) == 3 and p.src_index is None and columns == math.prod(src_shape):
        return src_shape[0], src_shape[1] * src_shape[2], out
    return columns, 1, out


def projection_entries(qgraph: QGraph, p: Projection, layout: str) -> int:
    """Entries projection ``p`` takes in a memory of ``layout``."""
    src_shape = qgraph.source_shape(p.src)
    if layout == "kernel_power_of_two":
        if p.op == "sumpool":
            return 0
        c_in, taps, c_out = kernel_geometry(p, src_shape)
        return c_in << (_pow2_bits(taps) + _pow2_bits(c_out))
    if layout == "kernel" and p.op == "conv2d":
        return int(p.weight.size)
    if p.op == "linear":
        return int(p.weight.size if layout != "sparse" else np.count_nonzero(p.weight))
    _, _, weight = expand(p, src_shape, qgraph.populations[p.dst].shape, np.int16)
    return int(weight.size if layout != "sparse" else np.count_nonzero(weight))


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
