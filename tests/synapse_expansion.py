"""The definition that :func:`snnmap.compilers.synapses.build_synapses` must reproduce: every
projection expanded tap by tap to (source, target, weight), the order its CSR rows keep
(sorted by source, ties in this order). Kept for the tests only, as the compiler's oracle."""

import numpy as np

from snnmap.compilers.qgraph import Projection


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
