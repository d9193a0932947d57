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


def _bound(spec: NeuronSpec, u: np.ndarray) -> np.ndarray:
    """Step 3's saturation or wrap into the state range."""
    if spec.overflow == "saturate":
        return np.clip(u, spec.state_min, spec.state_max)
    return ((u - spec.state_min) & ((1 << spec.state_bits) - 1)) + spec.state_min


def current_step(spec: NeuronSpec, current_decay: int, i: np.ndarray, current: np.ndarray) -> np.ndarray:
    """Step 1b: the CUBA synaptic current ``bound(leak(i) + J)``; int64 arrays."""
    return _bound(spec, _leak(spec, current_decay, i) + current)


def neuron_step(spec: NeuronSpec, decay: int, threshold: np.ndarray, v: np.ndarray, current: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Leak, integrate, saturate or wrap, fire, reset; int64 arrays; ``current`` includes the bias."""
    v = _bound(spec, _leak(spec, decay, v) + current)
    above = v - threshold
    fired = above > 0 if spec.threshold_compare == ">" else above >= 0
    if spec.max_spikes_per_step == 1:
        spikes = fired.astype(np.int64)
    else:
        whole = (v - (spec.threshold_compare == ">")) // threshold
        spikes = np.where(fired, np.minimum(whole, spec.max_spikes_per_step), 0)
    if spec.reset == "zero":
        v = np.where(spikes > 0, 0, v)
    else:
        v = v - spikes * threshold
    return v, spikes
