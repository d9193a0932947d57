"""The simulator's integer neuron update on plain arrays: the kernels of
:mod:`snnmap.sim.kernels` (written from the NeuronSpec text on their own; the PyTorch
reference has a separate implementation, and the conformance vectors and ``snnmap verify``
hold the two together), shaped for callers outside the engine such as the conformance vectors."""

from __future__ import annotations

import numpy as np

from snnmap.hw_models.neuron import NeuronSpec
from snnmap.sim import kernels


def _block(x, like: np.ndarray) -> np.ndarray:
    """``x`` broadcast to ``like``'s shape as a fresh int64 ``[1, n]`` block."""
    return np.array(np.broadcast_to(np.asarray(x, np.int64), like.shape), np.int64).reshape(1, -1)


def drive(spec: NeuronSpec, synaptic: np.ndarray, input_bias: np.ndarray | int = 0) -> np.ndarray:
    """Step 1's J: the exact synaptic sum (below 2**53) shifted left by input_shift, plus an input bias (unshifted)."""
    synaptic = np.asarray(synaptic)
    out = np.empty((1, synaptic.size), np.int64)
    kernels.drive(kernels.spec_codes(spec), synaptic.astype(np.float64).reshape(1, -1), np.zeros((1, synaptic.size), np.int64),
                  _block(input_bias, synaptic)[0], out)
    return out.reshape(synaptic.shape)


def current_step(spec: NeuronSpec, current_decay: int, i: np.ndarray, current: np.ndarray) -> np.ndarray:
    """Step 1b with exact accumulation: ``bound(leak(i) + J)`` or ``leak(bound(i + J))``; int64 arrays."""
    i = np.asarray(i)
    register, x = _block(i, i), _block(current, i)
    kernels.currents(kernels.spec_codes(spec), int(current_decay), register, x)
    return register.reshape(i.shape)


def neuron_step(spec: NeuronSpec, decay: int, threshold: np.ndarray, v: np.ndarray, current: np.ndarray,
                bias: np.ndarray | int = 0, cap: int | None = None) -> tuple[np.ndarray, np.ndarray]:
    """Leak, integrate, saturate or wrap, fire, reset; int64 arrays; returns the membrane and
    the spike counts. ``bias`` is the membrane bias (bias_target = "membrane"); an input bias is
    already in ``current``."""
    v = np.asarray(v)
    state, spikes, n = _block(v, v), np.empty((1, v.size), np.int64), v.size
    cap = spec.max_spikes_per_step if cap is None else cap
    events = np.empty(n, np.int64)
    kernels.population_step(kernels.spec_codes(spec), int(decay), _block(threshold, v)[0], _block(bias, v)[0], int(cap), False, state,
                            _block(current, v), np.zeros(n, np.int64), 0, spikes, np.zeros((1, 1), np.int64), events, events.copy(),
                            events.copy())
    return state.reshape(v.shape), spikes.reshape(v.shape)
