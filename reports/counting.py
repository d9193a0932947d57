"""Counting rules shared by inspection and cost reports.

A synapse is one (input neuron, output neuron) connection that exists in the layer;
for convolutions and pooling windows it is border-aware: taps that fall on padding
are not synapses. Zero-valued weights still count here.
"""

from __future__ import annotations

import math

import numpy as np

from snnmap.ir import nodes as ir
from snnmap.ir.nodes import Shape


def valid_taps(size: int, out_size: int, kernel: int, stride: int, padding: int, dilation: int = 1) -> np.ndarray:
    """For each output position along one axis, how many kernel taps land inside the input."""
    origin = np.arange(out_size)[:, None] * stride - padding + np.arange(kernel)[None, :] * dilation
    return ((origin >= 0) & (origin < size)).sum(axis=1)


def window_connections(in_shape: Shape, out_shape: Shape, kernel, stride, padding, dilation=(1, 1)) -> int:
    """Sum over output pixels of in-bounds window taps, for one input-output channel pair."""
    return math.prod(
        int(valid_taps(in_shape[i + 1], out_shape[i + 1], kernel[i], stride[i], padding[i], dilation[i]).sum())
        for i in range(2)
    )


def synapse_count(node: ir.Node, in_shape: Shape | None, out_shape: Shape) -> int:
    """Connections of a weight or pooling layer; 0 for everything else."""
    match node:
        case ir.Conv2d():
            c_out, c_in_per_group = node.weight.shape[:2]
            return c_out * c_in_per_group * window_connections(in_shape, out_shape, node.weight.shape[2:], node.stride, node.padding, node.dilation)
        case ir.Linear():
            return int(node.weight.size)
        case ir.MaxPool2d() | ir.SumPool2d() | ir.AvgPool2d():
            return out_shape[0] * window_connections(in_shape, out_shape, node.kernel_size, node.stride, node.padding)
    return 0


def neuron_count(node: ir.Node, out_shape: Shape) -> int:
    """Stateful or activation units: LIF and LI neurons, and ReLU/tanh units of a CNN twin."""
    return math.prod(out_shape) if isinstance(node, (ir.LIF, ir.LI, ir.ReLU, ir.Tanh)) else 0


def parameter_count(node: ir.Node) -> int:
    """Trainable weights and biases."""
    return sum(a.size for k, a in node.arrays().items() if k in ("weight", "bias"))


def tap_hits(size: int, out_size: int, kernel: int, stride: int, padding: int, dilation: int = 1) -> np.ndarray:
    """``hits[k, i]`` = 1 when kernel tap ``k`` of some output position along one axis lands
    on input position ``i`` (0 when it only ever lands on padding); ``[kernel, size]``.

    An output ``o`` in ``0..out_size-1`` reads input ``o*stride - padding + k*dilation``, so for a
    fixed tap distinct outputs read distinct inputs and every entry is 0 or 1. Summed over
    ``i`` it is :func:`valid_taps` summed over outputs, per tap.
    """
    origin = np.arange(out_size)[:, None] * stride - padding + np.arange(kernel)[None, :] * dilation
    valid = (origin >= 0) & (origin < size)
    hits = np.zeros((kernel, size), np.int64)
    np.add.at(hits, (np.broadcast_to(np.arange(kernel), origin.shape)[valid], origin[valid]), 1)
    return hits


def projection_fanout(p, src_shape: Shape, dst_shape: Shape, *, nonzero: bool = False) -> np.ndarray:
    """Synapses of each source neuron in projection ``p`` (a ``compilers.qgraph.Projection``),
    ``[*src_shape]`` int64, from the layer geometry alone; with ``nonzero`` only those whose
    weight is not zero.

    - linear: source column ``j`` (``flat(src)[src_index[j]]``) reaches every output row,
      ``fanout = out`` (non-zero: the non-zero entries of weight column ``j``).
    - conv2d: input pixel ``(c, y, x)`` reaches
      ``sum over ky, kx of K[c, ky, kx] * hits_y[ky, y] * hits_x[kx, x]`` outputs, with ``hits`` from
      :func:`tap_hits` per axis and ``K[c, ky, kx]`` the number of output channels of ``c``'s group
      (non-zero: whose weight at tap ``(ky, kx)`` is not zero): border-aware, so a corner pixel of
      a 3x3 convolution with padding 1 reaches 4 positions per output channel; pixels outside a
      conv's ``crop`` reach none.
    - sumpool: the same with one output channel per input channel and ``K = 1`` (0 for a zero weight).

    Channel or column selections (``src_index``) add up onto the selected source neurons.
    """
    if p.op == "linear":
        weight = np.asarray(p.weight)
        per_column = (weight != 0).sum(axis=0) if nonzero else np.full(weight.shape[1], weight.shape[0])
        fanout = np.zeros(math.prod(src_shape), np.int64)
        np.add.at(fanout, np.arange(weight.shape[1]) if p.src_index is None else p.src_index, per_column)
        return fanout.reshape(src_shape)
    channels = src_shape[0] if p.src_index is None else len(p.src_index)
    if p.op == "conv2d":
        weight = np.asarray(p.weight)
        c_out, per_group_in, kh, kw = weight.shape
        taps = (weight != 0) if nonzero else np.ones(weight.shape, bool)
        kernel = taps.reshape(p.groups, c_out // p.groups, per_group_in, kh, kw).sum(axis=1).reshape(p.groups * per_group_in, kh, kw)
        dilation = p.dilation
    else:
        kh, kw = p.kernel_size
        keep = np.broadcast_to(np.asarray(p.weight) != 0, (channels,)) if nonzero else np.ones(channels, bool)
        kernel = np.broadcast_to(keep[:, None, None], (channels, kh, kw))
        dilation = (1, 1)
    rows, columns = src_shape[1:] if p.crop is None else p.crop  # a cropped conv reads only the crop
    hy = np.pad(tap_hits(rows, dst_shape[1], kh, p.stride[0], p.padding[0], dilation[0]), ((0, 0), (0, src_shape[1] - rows)))
    hx = np.pad(tap_hits(columns, dst_shape[2], kw, p.stride[1], p.padding[1], dilation[1]), ((0, 0), (0, src_shape[2] - columns)))
    selected = np.einsum("cab,ay,bx->cyx", kernel.astype(np.int64), hy, hx)
    fanout = np.zeros(src_shape, np.int64)
    np.add.at(fanout, np.arange(channels) if p.src_index is None else p.src_index, selected)
    return fanout


def sops_from_spikes(qgraph, spikes: dict[str, np.ndarray], inputs: dict[str, np.ndarray]) -> tuple[int, int]:
    """Total SOPs ``(with zero weights, non-zero weights only)`` of a run, counted from its spikes.

    ``spikes`` maps every population to its spike counts ``[T, B, *shape]`` (the integer
    reference's ``IntegerRun.spikes``), ``inputs`` every input to ``[T, B, *shape]``. For each
    projection from a spike source: ``SOPs = sum over source neurons of (spikes it emitted over
    all steps and samples) * (its fan-out in the projection)``, the fan-out from
    :func:`projection_fanout`: the geometry, not the compiled synapse tables. Dense
    (real-valued) inputs cost MACs, not SOPs, and are skipped.
    """
    total = nonzero = 0
    for p in qgraph.projections:
        port = qgraph.inputs.get(p.src)
        if port is not None and port.encoding == "dense":
            continue
        source = inputs[p.src] if port is not None else spikes[p.src]
        src_shape, dst_shape = qgraph.source_shape(p.src), qgraph.populations[p.dst].shape
        counts = np.asarray(source, np.int64).reshape(-1, *src_shape).sum(axis=0)
        total += int((counts * projection_fanout(p, src_shape, dst_shape)).sum())
        nonzero += int((counts * projection_fanout(p, src_shape, dst_shape, nonzero=True)).sum())
    return total, nonzero
