"""A small numpy transcription of Lava's bit-accurate Loihi models, independent of snnmap.

Written from lava-nc 0.10.0 (read, not imported: its wheel installs on Python 3.10 only):
- lava/proc/lif/models.py: AbstractPyLifModelFixed (scale_bias, subthr_dynamics, reset_voltage,
  run_spk; its constants ds_offset 1, dm_offset 0, 24-bit u and v, decay_shift 12, vth_shift and
  act_shift 6) and PyLifModelBitAcc (scale_threshold, spiking_activation: v > vth << 6);
- lava/proc/dense/models.py: AbstractPyDenseModelBitAcc.run_spk (send last step's a_buff,
  then a_buff = (sum of weights of this step's spikes) << weight_exp, or >> -weight_exp);
- lava/proc/sparse/models.py: AbstractPySparseModelBitAcc.run_spk, the same with scipy.sparse weights;
- lava/utils/weightutils.py: clip_weights and truncate_weights for sign mode MIXED.

It keeps Lava's integer types (int32 states, an int64 product for each decay) and its
single-subtraction wrap of u. A LIF here takes vth per neuron (Lava: one per LIF process, so a
per-channel threshold is one process per channel). Nothing here comes from snnmap's spec.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import scipy.sparse

UV_BITS = 24
MAX_UV = 2 ** (UV_BITS - 1)
DECAY_SHIFT, DECAY_UNITY = 12, 2**12
VTH_SHIFT = ACT_SHIFT = 6
DS_OFFSET, DM_OFFSET = 1, 0


@dataclass(frozen=True)
class Lif:
    """One LIF process: du, dv (12-bit), vth (17-bit, per neuron here), bias_mant (13-bit) and bias_exp (0..7) per neuron."""

    du: int
    dv: int
    vth: np.ndarray
    bias_mant: np.ndarray
    bias_exp: np.ndarray


@dataclass(frozen=True)
class Dense:
    """One Dense (ndarray weights) or Sparse (scipy.sparse weights) process from ``src`` (a Lif or an
    input) to the Lif ``dst``: weights [dst, src] as given to Lava, and weight_exp."""

    src: str
    dst: str
    weights: np.ndarray | scipy.sparse.spmatrix
    weight_exp: int


def mixed_weights(weights, num_weight_bits: int = 8):
    """clip_weights(num_bits=8) then truncate_weights(num_weight_bits) for sign mode MIXED (Dense and
    Sparse do both on their first step; on a sparse matrix, to its stored values)."""
    drop = 8 - num_weight_bits + 1
    if scipy.sparse.issparse(weights):
        w = scipy.sparse.csr_matrix(weights, dtype=np.int32, copy=True)
        w.data = (np.clip(w.data, -(2**8), 2**8 - 1) >> drop) << drop
        w.eliminate_zeros()
        return w
    w = np.clip(weights.astype(np.int32), -(2**8), 2**8 - 1)
    return (w >> drop) << drop


def _decay(x: np.ndarray, factor: int) -> np.ndarray:
    """sign(x * factor) * (|x * factor| >> 12), the product in int64, the result back in int32."""
    y = x.astype(np.int64) * factor
    return (np.sign(y) * np.right_shift(np.abs(y), DECAY_SHIFT)).astype(np.int32)


def lif_step(p: Lif, u: np.ndarray, v: np.ndarray, a_in: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """One run_spk of PyLifModelBitAcc: (u, v, spikes) from the received a_in (int32)."""
    bias = np.where(p.bias_exp >= 0, np.left_shift(p.bias_mant.astype(np.int32), p.bias_exp), np.right_shift(p.bias_mant.astype(np.int32), -p.bias_exp))
    vth = np.left_shift(p.vth.astype(np.int32), VTH_SHIFT)
    current = _decay(u, DECAY_UNITY - (p.du + DS_OFFSET))
    current = current + np.left_shift(a_in.astype(np.int32), ACT_SHIFT)
    wrapped = np.where(current > MAX_UV, current - 2 * MAX_UV, current)
    wrapped = np.where(wrapped <= -MAX_UV, current + 2 * MAX_UV, wrapped)
    u = wrapped.astype(np.int32)
    volt = _decay(v, DECAY_UNITY - (p.dv + DM_OFFSET)) + u + bias
    v = np.clip(volt, -MAX_UV + 1, MAX_UV - 1).astype(np.int32)
    spikes = v > vth
    return u, np.where(spikes, 0, v).astype(np.int32), spikes


def run(lifs: dict[str, Lif], denses: list[Dense], inputs: dict[str, np.ndarray]) -> tuple[dict, dict, dict]:
    """Run the network on inputs ``{name: [T, B, n]}``, spikes or graded integers (a generator sends step t's in step t).

    Every process runs once per step; a Dense sends the a_buff of the last step before it takes
    this step's spikes, so each Dense delays by one step, the inputs' too. Returns the spikes
    ``[T, B, n]`` of every Lif and its final u and v ``[B, n]``."""
    steps, batch = next(iter(inputs.values())).shape[:2]
    size = {name: p.vth.size for name, p in lifs.items()}
    u = {name: np.zeros((batch, n), np.int32) for name, n in size.items()}
    v = {name: np.zeros((batch, n), np.int32) for name, n in size.items()}
    buffers = [np.zeros((batch, size[d.dst]), np.int32) for d in denses]
    weights = [mixed_weights(d.weights) for d in denses]
    spikes = {name: np.zeros((steps, batch, n), bool) for name, n in size.items()}
    for t in range(steps):
        a_in = {name: np.zeros((batch, n), np.int32) for name, n in size.items()}
        for k, d in enumerate(denses):  # each Dense sends first ...
            a_in[d.dst] = a_in[d.dst] + buffers[k]
        for name, p in lifs.items():
            u[name], v[name], spikes[name][t] = lif_step(p, u[name], v[name], a_in[name])
        sent = {name: x[t].reshape(batch, -1).astype(np.int32) for name, x in inputs.items()} | {name: spikes[name][t].astype(np.int32) for name in lifs}
        for k, d in enumerate(denses):  # ... then takes this step's spikes for the next
            accum = np.asarray(sent[d.src] @ weights[k].T, np.int32)
            buffers[k] = (np.left_shift(accum, d.weight_exp) if d.weight_exp > 0 else np.right_shift(accum, -d.weight_exp)).astype(np.int32)
    return spikes, u, v
