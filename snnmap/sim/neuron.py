"""The integer neuron update in numpy, written from the NeuronSpec text on its own
(the PyTorch reference has a separate implementation; the conformance vectors and
``snnmap verify`` hold the two together)."""

from __future__ import annotations

import numpy as np

from snnmap.hw_models.neuron import NeuronSpec


def _round_div(numerator: np.ndarray, power: int, rounding: str) -> np.ndarray:
    """R(numerator / 2**power) exactly, floor or toward zero."""
    floor = numerator >> power
    if rounding == "floor":
        return floor
    return np.where((numerator < 0) & (floor << power != numerator), floor + 1, floor)


def _leak(spec: NeuronSpec, decay: int, x: np.ndarray) -> np.ndarray:
    """Step 2 of the spec (the leak) with decay constant ``decay``."""
    if spec.decay == "multiplicative":
        return _round_div(x * decay, spec.decay_bits, spec.rounding)
    if spec.decay == "shift":
        step = _round_div(x, decay, spec.rounding)
        return x - np.where((step == 0) & (x != 0), np.sign(x), step)
    if spec.decay == "linear":
        return x - np.sign(x) * np.minimum(np.abs(x), decay)
    return x


def _wrap_into(spec: NeuronSpec, lo: int, u: np.ndarray) -> np.ndarray:
    """u modulo 2**state_bits into [lo, lo + 2**state_bits)."""
    return ((u - lo) & ((1 << spec.state_bits) - 1)) + lo


def _wrap(spec: NeuronSpec, u: np.ndarray) -> np.ndarray:
    """The two's complement register of the per-term leak step."""
    return _wrap_into(spec, -(1 << (spec.state_bits - 1)), u)


def bound(spec: NeuronSpec, u: np.ndarray) -> np.ndarray:
    """Step 3's saturation or wrap into the membrane's range."""
    if spec.overflow == "saturate":
        return np.clip(u, spec.state_min, spec.state_max)
    return _wrap_into(spec, spec.state_min, u)


def bound_current(spec: NeuronSpec, u: np.ndarray) -> np.ndarray:
    """Step 1b's saturation or wrap into the current's range."""
    if spec.current_mode == "saturate":
        return np.clip(u, spec.current_min, spec.current_max)
    return _wrap_into(spec, spec.current_min, u)


def drive(spec: NeuronSpec, synaptic: np.ndarray, input_bias: np.ndarray | int = 0) -> np.ndarray:
    """Step 1's J: the exact synaptic sum shifted left by input_shift, plus an input bias (unshifted)."""
    return (synaptic << spec.input_shift) + input_bias


def current_start(spec: NeuronSpec, current_decay: int, i: np.ndarray) -> np.ndarray:
    """Step 1b before the input arrives: the leaked current, or the current itself when the input is added first."""
    return i if spec.current_update == "add_then_leak" else _leak(spec, current_decay, i)


def current_finish(spec: NeuronSpec, current_decay: int, x: np.ndarray) -> np.ndarray:
    """Step 1b after the input was added to :func:`current_start`: leak it now when the input came first."""
    return _leak(spec, current_decay, x) if spec.current_update == "add_then_leak" else x


def current_step(spec: NeuronSpec, current_decay: int, i: np.ndarray, current: np.ndarray) -> np.ndarray:
    """Step 1b with exact accumulation: ``bound(leak(i) + J)`` or ``leak(bound(i + J))``; int64 arrays."""
    return current_finish(spec, current_decay, bound_current(spec, current_start(spec, current_decay, i) + current))


def membrane_step(spec: NeuronSpec, decay: int, v: np.ndarray, current: np.ndarray, bias: np.ndarray | int = 0) -> np.ndarray:
    """Steps 2 and 3: leak, then integrate the drive ``current`` and the membrane ``bias``."""
    leaked = _leak(spec, decay, v)
    if spec.membrane_saturation == "once":
        return bound(spec, leaked + current + bias)
    increment = bound(spec, bound(spec, _wrap(spec, leaked - v) + current) + bias)
    return bound(spec, v + increment)


def fire(spec: NeuronSpec, threshold: np.ndarray, v: np.ndarray, cap: int) -> tuple[np.ndarray, np.ndarray]:
    """Steps 4 and 5: at most ``cap`` spikes, then the reset; returns the membrane and the counts."""
    above = v - threshold
    fired = above > 0 if spec.threshold_compare == ">" else above >= 0
    if cap == 1:
        spikes = fired.astype(np.int64)
    else:
        whole = (v - (spec.threshold_compare == ">")) // threshold
        spikes = np.where(fired, np.minimum(whole, cap), 0)
    if spec.reset == "zero":
        return np.where(spikes > 0, 0, v), spikes
    return v - spikes * threshold, spikes


def neuron_step(spec: NeuronSpec, decay: int, threshold: np.ndarray, v: np.ndarray, current: np.ndarray,
                bias: np.ndarray | int = 0, cap: int | None = None) -> tuple[np.ndarray, np.ndarray]:
    """Leak, integrate, saturate or wrap, fire, reset; int64 arrays. ``bias`` is the membrane
    bias (bias_target = "membrane"); an input bias is already in ``current``."""
    return fire(spec, threshold, membrane_step(spec, decay, v, current, bias), spec.max_spikes_per_step if cap is None else cap)
