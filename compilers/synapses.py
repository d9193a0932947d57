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
    """Every projection from a spike source expanded straight into CSR rows by source id;
    a row holds its projections in projection order, each in the order of its tap-by-tap
    expansion (the stable sort of that expansion by source; ``tests/synapse_expansion.py``
    is the definition), with no sort and no per-synapse index array."""
    parts = [p for p in qgraph.projections if not (p.src in qgraph.inputs and qgraph.inputs[p.src].encoding == "dense")]
    rows = [source_rows(p, qgraph.source_shape(p.src), qgraph.populations[p.dst].shape, index.offsets[p.dst]) for p in parts]
    counts = np.zeros(index.sources, np.int64)
    for p, (lengths, _) in zip(parts, rows):
        counts[index.offsets[p.src]:index.offsets[p.src] + lengths.size] += lengths
    indptr = np.zeros(index.sources + 1, np.int64)
    np.cumsum(counts, out=indptr[1:])
    del counts
    target, weight, shift = np.empty(indptr[-1], np.int32), np.empty(indptr[-1], np.int16), np.empty(indptr[-1], np.int8)
    current = np.empty(indptr[-1], np.int8) if any(p.current for p in parts) else None
    for src in dict.fromkeys(p.src for p in parts):
        mine = [i for i, p in enumerate(parts) if p.src == src]
        region = slice(indptr[index.offsets[src]], indptr[index.offsets[src] + index.sizes[src]])
        slots = _interleave([rows[i][0] for i in mine], index.sizes[src])
        for j, i in enumerate(mine):
            where = slice(None) if slots is None else slots == j
            _write(rows[i][1], target[region], weight[region], where)
            shift[region][where] = parts[i].shift
            if current is not None:
                current[region][where] = parts[i].current
    return Synapses(indptr, target, weight, shift, current)


def _interleave(lengths: list[np.ndarray], sources: int) -> np.ndarray | None:
    """Which of a source's projections each synapse of the source's rows belongs to (None for one projection)."""
    if len(lengths) == 1:
        return None
    padded = np.zeros((len(lengths), sources), np.int64)
    for j, n in enumerate(lengths):
        padded[j, :n.size] = n
    return np.repeat(np.tile(np.arange(len(lengths), dtype=np.int16), sources), padded.T.ravel())


def _write(write, target: np.ndarray, weight: np.ndarray, where) -> None:
    """Run ``write`` into ``target[where]``, ``weight[where]``: in place for a slice, through buffers for a mask."""
    if isinstance(where, slice):
        write(target, weight)
        return
    n = int(np.count_nonzero(where))
    t, w = np.empty(n, target.dtype), np.empty(n, weight.dtype)
    write(t, w)
    target[where], weight[where] = t, w


def source_rows(p: Projection, src_shape: tuple[int, ...], dst_shape: tuple[int, ...], dst_offset: int):
    """``(row length per source neuron, write)``: ``write(target, weight)`` fills two arrays of
    ``lengths.sum()`` entries with the synapses of ``p`` sorted by source, ties in
    the expansion's order (targets offset by ``dst_offset``, weights int16)."""
    return (_linear_rows if p.op == "linear" else _window_rows)(p, src_shape, dst_shape, dst_offset)


def _linear_rows(p: Projection, src_shape, dst_shape, dst_offset: int):
    """Source s's row: for every output o, the columns j reading s in order (``W[o, j]``)."""
    out, columns = p.weight.shape
    source_cols = np.arange(columns) if p.src_index is None else np.asarray(p.src_index, np.int64)
    by_source = np.argsort(source_cols, kind="stable")
    per_source = np.bincount(source_cols, minlength=int(np.prod(src_shape)))
    group_size = per_source[source_cols[by_source]]  # columns reading each sorted column's source
    first = np.searchsorted(source_cols[by_source], source_cols[by_source])  # the first sorted column of that source
    position = first[None, :] * out + np.arange(out)[:, None] * group_size[None, :] + (np.arange(columns) - first)[None, :]

    def write(target: np.ndarray, weight: np.ndarray) -> None:
        target[position] = np.arange(out, dtype=np.int32)[:, None] + np.int32(dst_offset)
        weight[position] = p.weight[:, by_source].astype(np.int16)

    return per_source * out, write


def _window_rows(p: Projection, src_shape, dst_shape, dst_offset: int):
    """Conv2d and sum-pool rows: source (c, y, x)'s row lists, for each kernel tap in order
    whose output lands on the map, the (output channel, input channel) pairs reading channel c."""
    _, height, width = src_shape
    c_out, out_h, out_w = dst_shape
    pairs_out, pairs_in, pair_weight = _pairs(p, c_out)
    src_channel = pairs_in if p.src_index is None else np.asarray(p.src_index, np.int64)[pairs_in]
    valid, out_pos = _tap_outputs(p, height, width, out_h, out_w)  # [H * W, taps]
    position, tap = out_pos[valid].astype(np.int32), np.nonzero(valid)[1]
    per_pixel = valid.sum(axis=1)
    pairs_of = [np.flatnonzero(src_channel == c) for c in range(src_shape[0])]
    lengths = np.concatenate([per_pixel * k.size for k in pairs_of])
    dst_base = (pairs_out * out_h * out_w + dst_offset).astype(np.int32)

    def write(target: np.ndarray, weight: np.ndarray) -> None:
        cursor = 0
        for k in pairs_of:
            n = position.size * k.size
            np.add(position[:, None], dst_base[k][None, :], out=target[cursor:cursor + n].reshape(position.size, k.size))
            np.take(pair_weight[:, k], tap, axis=0, out=weight[cursor:cursor + n].reshape(position.size, k.size))
            cursor += n

    return lengths, write


def _pairs(p: Projection, c_out: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """``(output channel, projection input channel)`` of every channel pair in the expansion's
    order, and the int16 weight of each tap and pair ``[taps, pairs]``."""
    taps = p.kernel_size[0] * p.kernel_size[1]
    if p.op == "conv2d":
        per_group_in, per_group_out = p.weight.shape[1], c_out // p.groups
        pairs_out = np.repeat(np.arange(c_out), per_group_in)
        in_group = np.tile(np.arange(per_group_in), c_out)
        kernel = p.weight.astype(np.int16)[pairs_out, in_group].reshape(pairs_out.size, taps).T
        return pairs_out, (pairs_out // per_group_out) * per_group_in + in_group, np.ascontiguousarray(kernel)
    channels = np.arange(c_out)
    return channels, channels, np.full((taps, channels.size), p.weight, np.int16)


def _tap_outputs(p: Projection, height: int, width: int, out_h: int, out_w: int) -> tuple[np.ndarray, np.ndarray]:
    """For every source pixel and kernel tap ``[H * W, taps]``: whether the tap lands on an
    output position from that pixel (inside the crop), and that position ``oy * out_w + ox``."""
    rows, columns = (height, width) if p.crop is None else p.crop
    oy = _axis_outputs(height, rows, out_h, p.kernel_size[0], p.stride[0], p.padding[0], p.dilation[0])  # [H, KH]
    ox = _axis_outputs(width, columns, out_w, p.kernel_size[1], p.stride[1], p.padding[1], p.dilation[1])  # [W, KW]
    valid = (oy[:, None, :, None] >= 0) & (ox[None, :, None, :] >= 0)
    out_pos = oy[:, None, :, None] * out_w + ox[None, :, None, :]
    shape = (height * width, p.kernel_size[0] * p.kernel_size[1])
    return valid.reshape(shape), out_pos.reshape(shape)


def _axis_outputs(size: int, inside: int, out: int, kernel: int, stride: int, padding: int, dilation: int) -> np.ndarray:
    """``[size, kernel]``: the output position whose tap reads each input position, -1 for none (the inverse of the expansion's per-tap walk)."""
    inputs = np.arange(size)[:, None] + padding - np.arange(kernel)[None, :] * dilation
    outputs = inputs // stride
    hit = (inputs % stride == 0) & (inputs >= 0) & (outputs < out) & (np.arange(size)[:, None] < inside)
    return np.where(hit, outputs, -1)
