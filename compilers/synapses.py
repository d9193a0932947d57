"""Explicit synapses: every projection of spike sources expanded to (source, target, weight).

Neuron numbering: population neurons get global ids ``0..N-1`` (populations in order,
each flattened in C order); spike-input neurons get source ids ``N..S-1`` after them.
Convolutions and pooling windows expand border-aware: a tap on padding is no synapse.
Dense (real-valued) inputs are not expanded; their projections stay matrices.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from snnmap.compilers.qgraph import Projection, QGraph


@dataclass(frozen=True, eq=False)
class NeuronIndex:
    """Where each population's neurons and each spike input's sources start."""

    offsets: dict[str, int]  # population or spike input -> first global / source id
    sizes: dict[str, int]
    neurons: int  # N: population neurons
    sources: int  # S: population neurons + spike-input neurons

    @classmethod
    def of(cls, qgraph: QGraph) -> NeuronIndex:
        offsets, sizes, cursor = {}, {}, 0
        spike_inputs = [p for p in qgraph.inputs.values() if p.encoding == "spikes"]
        for name, size in [(n, p.size) for n, p in qgraph.populations.items()] + [(p.name, p.size) for p in spike_inputs]:
            offsets[name], sizes[name] = cursor, size
            cursor += size
        neurons = sum(p.size for p in qgraph.populations.values())
        return cls(offsets, sizes, neurons, cursor)


def _axis_taps(size: int, out: int, kernel: int, stride: int, padding: int, dilation: int, tap: int) -> tuple[np.ndarray, np.ndarray]:
    """Output positions along one axis whose tap ``tap`` lands inside the input, and those input positions."""
    positions = np.arange(out)
    inputs = positions * stride - padding + tap * dilation
    valid = (inputs >= 0) & (inputs < size)
    return positions[valid], inputs[valid]


def expand(p: Projection, src_shape: tuple[int, ...], dst_shape: tuple[int, ...], weight_dtype=np.float64) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """``(source local index, target local index, weight)`` of every synapse of ``p``
    (indices int32, weights in ``weight_dtype``), built tap by tap into preallocated arrays."""
    if p.op == "linear":
        out, columns = p.weight.shape
        source_cols = np.arange(columns, dtype=np.int32) if p.src_index is None else p.src_index.astype(np.int32)
        return np.tile(source_cols, out), np.repeat(np.arange(out, dtype=np.int32), columns), p.weight.astype(weight_dtype).ravel()
    _, height, width = src_shape
    rows, columns = (height, width) if p.crop is None else p.crop  # taps outside a crop are no synapses
    c_out, out_h, out_w = dst_shape
    channels = np.arange(src_shape[0] if p.src_index is None else len(p.src_index), dtype=np.int32)
    src_channel = channels if p.src_index is None else p.src_index.astype(np.int32)
    if p.op == "conv2d":
        per_group_in, per_group_out = p.weight.shape[1], c_out // p.groups
        pairs_out = np.repeat(np.arange(c_out, dtype=np.int32), per_group_in)
        pairs_in_group = np.tile(np.arange(per_group_in, dtype=np.int32), c_out)
        pairs_in = (pairs_out // per_group_out) * per_group_in + pairs_in_group
        kernel = p.weight.astype(weight_dtype)
        pair_weight = lambda ky, kx: kernel[pairs_out, pairs_in_group, ky, kx]  # noqa: E731
    else:
        pairs_out = pairs_in = channels
        pair_weight = lambda ky, kx: np.full(channels.size, p.weight, weight_dtype)  # noqa: E731
    taps = []
    for ky in range(p.kernel_size[0]):
        oy, iy = _axis_taps(rows, out_h, p.kernel_size[0], p.stride[0], p.padding[0], p.dilation[0], ky)
        for kx in range(p.kernel_size[1]):
            ox, ix = _axis_taps(columns, out_w, p.kernel_size[1], p.stride[1], p.padding[1], p.dilation[1], kx)
            taps.append((ky, kx, ((oy[:, None] * out_w + ox[None, :]).ravel().astype(np.int32),
                                  (iy[:, None] * width + ix[None, :]).ravel().astype(np.int32))))
    total = sum(pairs_out.size * out_pos.size for *_, (out_pos, _) in taps)
    sources, targets = np.empty(total, np.int32), np.empty(total, np.int32)
    weights = np.empty(total, weight_dtype)
    src_base = src_channel[pairs_in] * np.int32(height * width)
    dst_base = pairs_out * np.int32(out_h * out_w)
    cursor = 0
    for ky, kx, (out_pos, in_pos) in taps:
        n = pairs_out.size * out_pos.size
        sources[cursor:cursor + n] = (src_base[:, None] + in_pos[None, :]).ravel()
        targets[cursor:cursor + n] = (dst_base[:, None] + out_pos[None, :]).ravel()
        weights[cursor:cursor + n] = np.repeat(pair_weight(ky, kx), out_pos.size)
        cursor += n
    return sources, targets, weights


@dataclass(frozen=True, eq=False)
class Synapses:
    """All spike-driven synapses as CSR rows by source id: ``target[indptr[s]:indptr[s+1]]``;
    a synapse delivers ``weight * 2**shift``, ``shift`` its projection's weight exponent."""

    indptr: np.ndarray  # int64 [S + 1]
    target: np.ndarray  # int32 [nnz], global neuron id
    weight: np.ndarray  # int16 [nnz]
    shift: np.ndarray  # int8 [nnz]
    current: np.ndarray | None = None  # int8 [nnz], the target's synaptic current it feeds; None where every one feeds current 0

    @property
    def count(self) -> int:
        return int(self.target.size)


def build_synapses(qgraph: QGraph, index: NeuronIndex) -> Synapses:
    """Expand every projection from a spike source and sort the synapses by source id."""
    parts = [p for p in qgraph.projections if not (p.src in qgraph.inputs and qgraph.inputs[p.src].encoding == "dense")]
    expanded = [expand(p, qgraph.source_shape(p.src), qgraph.populations[p.dst].shape, np.int16) for p in parts]
    total = sum(src.size for src, _, _ in expanded)
    source = np.empty(total, np.int32)
    target = np.empty(total, np.int32)
    weight = np.empty(total, np.int16)
    shift = np.empty(total, np.int8)
    current = np.empty(total, np.int8) if any(p.current for p in parts) else None
    cursor = 0
    for p, (src, dst, w) in zip(parts, expanded):
        n = src.size
        source[cursor:cursor + n] = src + np.int32(index.offsets[p.src])
        target[cursor:cursor + n] = dst + np.int32(index.offsets[p.dst])
        weight[cursor:cursor + n] = w
        shift[cursor:cursor + n] = p.shift
        if current is not None:
            current[cursor:cursor + n] = p.current
        cursor += n
    del expanded
    order = np.argsort(source, kind="stable")
    indptr = np.zeros(index.sources + 1, np.int64)
    np.cumsum(np.bincount(source, minlength=index.sources), out=indptr[1:])
    del source
    return Synapses(indptr, target[order], weight[order], shift[order], None if current is None else current[order])
