"""Hand-derived conformance vectors for the integer neuron of `snnmap.hw_models.neuron`.

Every implementation of the neuron (the PyTorch integer reference, the event simulator) must
reproduce these vectors through `check_conformance`. Each vector fixes a NeuronSpec (the
generic-core spec `BASE` with a few fields overridden), one layer's NeuronParams, an initial
membrane for a few neurons, the synaptic input of each step, and the membrane and spike
counts after each step, derived by hand from the module docstring of `neuron`.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from snnmap.hw_models.neuron import NeuronParams, NeuronSpec

BASE = NeuronSpec(
    weight_bits=8,
    state_bits=24,
    threshold_bits=24,
    bias_bits=24,
    decay="multiplicative",
    decay_bits=12,
    rounding="toward_zero",
    overflow="saturate",
    threshold_compare=">=",
    reset="zero",
    max_spikes_per_step=1,
    synaptic_delay=0,
    per_channel_weight_scales=True,
    synaptic_current=True,
    weight_exponent="projection",
    current_update="leak_then_add",
    current_required=False,
    bias_target="input",
    membrane_saturation="once",
    accumulation="exact",
    output_max_spikes_per_step=0,
    max_input_events=1,
)
"""The neuron of the built-in generic-core target."""

LOIHI = dataclasses.replace(
    BASE,
    threshold_bits=18,
    bias_bits=13,
    threshold_compare=">",
    synaptic_delay=1,
    current_required=True,
    bias_target="membrane",
    membrane_range="symmetric",
    current_overflow="wrap",
    current_range="lower_open",
    input_shift=6,
    threshold_shift=6,
    bias_exponent_max=7,
    decay_min=1,
    current_decay_max=4095,
)
"""The neuron of the built-in loihi target: Lava's PyLifModelBitAcc (see `neuron`'s docstring)."""

Step = Callable[[NeuronSpec, NeuronParams, np.ndarray, np.ndarray], tuple[Any, Any]]
"""step(spec, params, v, J) -> (v_new, spikes) on int64 arrays with one entry per neuron.

J is the synaptic input sum(w*s) of the step, before the input shift and without bias; the
step shifts it by input_shift and adds params.bias where the spec's bias_target puts it (into
J, or onto the membrane in step 3).
spikes are the spike counts k of the step (bools are accepted where k <= 1).
"""


@dataclass(frozen=True)
class ConformanceVector:
    """One hand-derived case: after step t the membrane is expected_v[t] and the spikes expected_spikes[t]."""

    name: str
    description: str
    spec: NeuronSpec
    params: NeuronParams
    v0: tuple[int, ...]
    currents: tuple[tuple[int, ...], ...]
    expected_v: tuple[tuple[int, ...], ...]
    expected_spikes: tuple[tuple[int, ...], ...]


_SMALL = {"weight_bits": 8, "state_bits": 8, "threshold_bits": 8, "bias_bits": 8}
"""An 8-bit membrane, [-128, 127], so that the bounds are reached by small numbers."""

_XYLO16 = {"weight_bits": 8, "state_bits": 16, "threshold_bits": 16, "bias_bits": 16, "decay": "shift", "rounding": "floor",
           "reset": "subtract"}
"""16-bit registers with floor shift decay and subtract reset (Xylo Audio 2's format, as its target file gives it)."""

_Rows = Sequence[Sequence[int]]


def _rows(rows: _Rows) -> tuple[tuple[int, ...], ...]:
    return tuple(tuple(r) for r in rows)


def _vec(
    name: str,
    description: str,
    overrides: dict[str, Any],
    params: tuple[int, int, int],
    v0: Sequence[int],
    currents: _Rows,
    expected_v: _Rows,
    expected_spikes: _Rows | None = None,
) -> ConformanceVector:
    spikes = expected_spikes if expected_spikes is not None else [[0] * len(v0)] * len(currents)
    return ConformanceVector(
        name,
        description,
        dataclasses.replace(BASE, **overrides),
        NeuronParams(*params),
        tuple(v0),
        _rows(currents),
        _rows(expected_v),
        _rows(spikes),
    )


_VECTORS = (
    _vec("impulse_half", "impulse response, d = 2048 (alpha 1/2), 101/2 truncates to 50",
         {}, (2048, 1000, 0), [0, 0],
         [[800, 101], [0, 0], [0, 0], [0, 0]],
         [[800, 101], [400, 50], [200, 25], [100, 12]]),
    _vec("impulse_alpha_0_9", "impulse response, d = round(0.9*4096) = 3686",
         {}, (3686, 2000, 0), [0],
         [[1000], [0], [0], [0]],
         [[1000], [899], [809], [728]]),
    _vec("leak_before_input", "the leak acts on the old membrane, then the input adds: 100/2 + 100",
         {}, (2048, 1000, 0), [100],
         [[100], [100]],
         [[150], [175]]),
    _vec("constant_input_periodic", "constant input 60, alpha 1/2, threshold 100: spikes every third step",
         {}, (2048, 100, 0), [0],
         [[60]] * 6,
         [[60], [90], [0], [60], [90], [0]],
         [[0], [0], [1], [0], [0], [1]]),
    _vec("negative_toward_zero", "negative membranes, multiplicative, round toward zero: -5/2 -> -2, -1/2 -> 0",
         {}, (2048, 1000, 0), [-5, -7, 5, -1],
         [[0, 0, 0, 0], [0, 0, 0, 0]],
         [[-2, -3, 2, 0], [-1, -1, 1, 0]]),
    _vec("negative_floor", "negative membranes, multiplicative, floor: -5/2 -> -3, -1/2 -> -1 (stuck at -1)",
         {"rounding": "floor"}, (2048, 1000, 0), [-5, -7, 5, -1],
         [[0, 0, 0, 0], [0, 0, 0, 0]],
         [[-3, -4, 2, -1], [-2, -2, 1, -1]]),
    _vec("decay_bits_4_toward_zero", "D = 4, d = 15: -17*15/16 = -15.94 -> -15, -15/16 -> 0",
         {"decay_bits": 4}, (15, 1000, 0), [-17, 17, -1],
         [[0, 0, 0]],
         [[-15, 15, 0]]),
    _vec("decay_bits_4_floor", "D = 4, d = 15, floor: -15.94 -> -16, -15/16 -> -1",
         {"decay_bits": 4, "rounding": "floor"}, (15, 1000, 0), [-17, 17, -1],
         [[0, 0, 0]],
         [[-16, 15, -1]]),
    _vec("decay_zero", "d = 0: the membrane is forgotten every step",
         {}, (0, 1000, 0), [500, -500],
         [[7, -7], [0, 0]],
         [[7, -7], [0, 0]]),
    _vec("decay_one", "d = 2**D: no leak, the membrane integrates",
         {}, (4096, 20000, 0), [12345, -12345],
         [[0, 0], [1, -1], [0, 0]],
         [[12345, -12345], [12346, -12346], [12346, -12346]]),
    _vec("threshold_exact_ge", "input exactly at threshold fires under >=",
         {}, (4096, 100, 0), [0, 0, 0],
         [[100, 99, 101]],
         [[0, 99, 0]],
         [[1, 0, 1]]),
    _vec("threshold_exact_gt", "input exactly at threshold does not fire under >",
         {"threshold_compare": ">"}, (4096, 100, 0), [0, 0, 0],
         [[100, 99, 101]],
         [[100, 99, 0]],
         [[0, 0, 1]]),
    _vec("bias", "bias 3 is added every step; a synaptic input of -3 cancels it",
         {}, (4096, 10, 3), [0, 0],
         [[0, -3], [0, -3], [0, -3], [4, -3]],
         [[3, 0], [6, 0], [9, 0], [0, 0]],
         [[0, 0], [0, 0], [0, 0], [1, 0]]),
    _vec("saturate_bounds", "8-bit membrane saturates at 127 and -128 (no spike: 127 > 127 is false)",
         {**_SMALL, "threshold_compare": ">"}, (4096, 127, 0), [100, -100],
         [[50, -50], [10, -10], [-20, 20]],
         [[127, -128], [127, -128], [107, -108]]),
    _vec("saturate_large_input", "a 10**12 input is exact in int64 and saturates to the 24-bit bounds",
         {}, (4096, 8388607, 0), [0, 0],
         [[10**12, -(10**12)], [0, 0]],
         [[0, -8388608], [0, -8388608]],
         [[1, 0], [0, 0]]),
    _vec("saturate_before_subtract", "120 + 100 saturates to 127 before the spike, so subtract leaves 27",
         {**_SMALL, "reset": "subtract"}, (4096, 100, 0), [120, 0],
         [[100, 0]],
         [[27, 0]],
         [[1, 0]]),
    _vec("wrap", "8-bit membrane wraps: 150 -> -106, -150 -> 106, 220 -> -36, 256005 -> 5",
         {**_SMALL, "overflow": "wrap", "threshold_compare": ">"}, (4096, 127, 0), [100, -100, 120, 0],
         [[50, -50, 100, 256005], [10, -10, 0, 0]],
         [[-106, 106, -36, 5], [-96, 96, -36, 5]]),
    _vec("reset_subtract", "subtract reset keeps the excess, which can fire again",
         {"reset": "subtract"}, (4096, 100, 0), [0, 0],
         [[150, 250], [0, 0]],
         [[50, 150], [50, 50]],
         [[1, 1], [0, 1]]),
    _vec("reset_zero", "zero reset drops the excess",
         {}, (4096, 100, 0), [0, 0],
         [[150, 250], [0, 0]],
         [[0, 0], [0, 0]],
         [[1, 1], [0, 0]]),
    _vec("multi_spike_ge", "up to 4 spikes per step under >=: 250 -> 2, 1000 -> 4 (capped), 100 -> 1",
         {"reset": "subtract", "max_spikes_per_step": 4}, (4096, 100, 0), [0, 0, 0, 0],
         [[250, 1000, 100, 99]],
         [[50, 600, 0, 99]],
         [[2, 4, 1, 0]]),
    _vec("multi_spike_gt", "up to 4 spikes per step under >: 250 -> 2, 1000 -> 4 (capped), 100 -> 0",
         {"reset": "subtract", "max_spikes_per_step": 4, "threshold_compare": ">"}, (4096, 100, 0),
         [0, 0, 0, 0],
         [[250, 1000, 100, 99]],
         [[50, 600, 100, 99]],
         [[2, 4, 0, 0]]),
    _vec("shift_toward_zero", "shift 2, round toward zero, minimum step of one toward zero",
         {"decay": "shift"}, (2, 1000, 0), [100, -100, 3, -3, 1, -1, 0],
         [[0] * 7, [0] * 7],
         [[75, -75, 2, -2, 0, 0, 0], [57, -57, 1, -1, 0, 0, 0]]),
    _vec("shift_floor", "shift 2, floor: -75 >> 2 = -19 so -75 -> -56; -1 >> 2 = -1 so -1 -> 0",
         {"decay": "shift", "rounding": "floor"}, (2, 1000, 0), [100, -100, 3, -3, 1, -1, 0],
         [[0] * 7, [0] * 7],
         [[75, -75, 2, -2, 0, 0, 0], [57, -56, 1, -1, 0, 0, 0]]),
    _vec("shift_zero", "shift 0 removes the whole membrane before the input",
         {"decay": "shift"}, (0, 1000, 0), [5, -5],
         [[3, -3]],
         [[3, -3]]),
    _vec("shift_min_step", "shift 24 = state_bits: the step is always the minimum of one",
         {"decay": "shift"}, (24, 1000, 0), [1000, -1000],
         [[0, 0], [0, 0]],
         [[999, -999], [998, -998]]),
    _vec("linear_leak", "linear leak 3 toward zero, never past it",
         {"decay": "linear"}, (3, 1000, 0), [10, -10, 2, -2, 0, 0],
         [[0, 0, 0, 0, 0, 1], [0, 0, 0, 0, 0, 1]],
         [[7, -7, 0, 0, 0, 1], [4, -4, 0, 0, 0, 1]]),
    _vec("decay_none", "no leak: the membrane integrates",
         {"decay": "none"}, (0, 1000, 0), [5, -5],
         [[1, -1], [1, -1]],
         [[6, -6], [7, -7]]),
    _vec("membrane_bias_once", "bias on the membrane, bounded once: -30000 + 40000 - 20000; 30000 + 20000 saturates and fires",
         {**_XYLO16, "decay": "none", "bias_target": "membrane"}, (0, 32767, -20000), [-30000, 30000],
         [[40000, 40000]],
         [[-10000, 0]],
         [[0, 1]]),
    _vec("membrane_per_term", "per-term saturation: d = sat(0 + 40000) = 32767, d = sat(d - 20000) = 12767, v = sat(v + d)",
         {**_XYLO16, "decay": "none", "bias_target": "membrane", "membrane_saturation": "per_term"}, (0, 32767, -20000), [-30000, 30000],
         [[40000, 40000]],
         [[-17233, 0]],
         [[0, 1]]),
    _vec("per_term_leak_step_wraps", "per-term: shift 0 leaks -32768 by a step of 32768, which wraps to -32768 and pins it; 100 leaks to 0",
         {**_XYLO16, "membrane_saturation": "per_term"}, (0, 32767, 0), [-32768, 100],
         [[0, 5], [0, 0]],
         [[-32768, 5], [-32768, 0]]),
    _vec("once_leak_step_does_not_wrap", "bounded once, the same shift 0 leak clears -32768 to 0",
         _XYLO16, (0, 32767, 0), [-32768, 100],
         [[0, 5]],
         [[0, 5]]),
    _vec("saturate_symmetric", "membrane_range symmetric: an 8-bit membrane saturates at 127 and -127, not -128",
         {**_SMALL, "threshold_compare": ">", "membrane_range": "symmetric"}, (4096, 127, 0), [100, -100],
         [[50, -50]],
         [[127, -127]]),
    _vec("input_shift_threshold_shift", "input_shift 2: J = 3 adds 12; threshold 2 << 2 = 8 (a multiple of 4): 12 fires, 4 + 4 = 8 does not under >",
         {"input_shift": 2, "threshold_shift": 2, "threshold_bits": 8, "threshold_compare": ">"}, (4096, 8, 0), [0, 4],
         [[3, 1]],
         [[0, 8]],
         [[1, 0]]),
    _vec("bias_mantissa_exponent", "bias -3 << 7 = -384 is added unshifted by input_shift 6; J = 1 adds 64",
         {"input_shift": 6, "bias_bits": 13, "bias_exponent_max": 7}, (4096, 1000, -384), [0],
         [[0], [1]],
         [[-384], [-704]]),
)


CurrentStep = Callable[[NeuronSpec, int, np.ndarray, np.ndarray], Any]
"""current_step(spec, current_decay, i, J) -> i_new: step 1b (the CUBA synaptic current) on int64 arrays."""


@dataclass(frozen=True)
class CurrentVector:
    """A hand-derived case of step 1b: after step t the current is expected_i[t]."""

    name: str
    description: str
    spec: NeuronSpec
    current_decay: int
    i0: tuple[int, ...]
    inputs: tuple[tuple[int, ...], ...]
    expected_i: tuple[tuple[int, ...], ...]


def _current(name: str, description: str, overrides: dict[str, Any], decay: int, i0: Sequence[int], inputs: _Rows, expected: _Rows) -> CurrentVector:
    return CurrentVector(name, description, dataclasses.replace(BASE, **overrides), decay, tuple(i0), _rows(inputs), _rows(expected))


_CURRENT_VECTORS = (
    _current("current_impulse_half", "the current leaks like the membrane: d = 2048, 101/2 truncates to 50",
             {}, 2048, [0, 0], [[800, 101], [0, 0], [0, 0]], [[800, 101], [400, 50], [200, 25]]),
    _current("current_accumulates", "d = 3686 (alpha_syn 0.9): 100, 89.99 -> 89 + 100, 170.08 -> 170 + 100",
             {}, 3686, [0], [[100], [100], [100]], [[100], [189], [270]]),
    _current("current_floor", "floor rounds a negative current down: R(-101/2) = -51",
             {"rounding": "floor"}, 2048, [-101], [[0]], [[-51]]),
    _current("current_saturates", "8-bit current without leak saturates at 127 and -128 and is never reset",
             _SMALL, 4096, [120, -120], [[10, -10], [5, -5]], [[127, -128], [127, -128]]),
    _current("current_wraps", "8-bit current under wrap: 120 + 10 = 130 wraps to -126",
             {**_SMALL, "overflow": "wrap"}, 4096, [120], [[10]], [[-126]]),
    _current("current_shift", "shift decay n = 1: 3 - R(3/2) = 3 - 1 = 2, then 2 - 1 = 1",
             {"decay": "shift"}, 1, [3], [[0], [0]], [[2], [1]]),
    _current("add_then_leak_impulse", "input first, then the leak (Xylo): 100 -> 50 -> 25 -> 13 -> 7 -> 4 (minimum step 1)",
             {**_XYLO16, "current_update": "add_then_leak"}, 1, [0], [[100], [0], [0], [0], [0]], [[50], [25], [13], [7], [4]]),
    _current("add_then_leak_62", "shift 2: 62 - (62 >> 2) = 47 where leak-then-add keeps 62; then 47 + 62 = 109 -> 109 - 27 = 82",
             {**_XYLO16, "current_update": "add_then_leak"}, 2, [0], [[62], [62]], [[47], [82]]),
    _current("add_then_leak_saturates_first", "32000 + 1000 saturates to 32767 before the leak: 32767 - 16383 = 16384",
             {**_XYLO16, "current_update": "add_then_leak"}, 1, [32000], [[1000]], [[16384]]),
    _current("current_wraps_lower_open", "8-bit current wrapping into (-128, 128] while the membrane saturates: 128 stays, -128 -> 128, 129 -> -127",
             {**_SMALL, "current_overflow": "wrap", "current_range": "lower_open"}, 4096, [120, -120, 120], [[8, -8, 9]], [[128, 128, -127]]),
    _current("current_saturates_apart", "current_overflow saturate under a wrapping membrane: 120 + 10 stays 127",
             {**_SMALL, "overflow": "wrap", "current_overflow": "saturate"}, 4096, [120], [[10]], [[127]]),
)


def check_current_conformance(step: CurrentStep, vectors: Sequence[CurrentVector] | None = None) -> list[str]:
    """Run a step-1b implementation through the current vectors; one description per failing vector."""
    failures: list[str] = []
    for vec in _CURRENT_VECTORS if vectors is None else vectors:
        i = np.array(vec.i0, dtype=np.int64)
        for t, (inputs, want) in enumerate(zip(vec.inputs, vec.expected_i)):
            got = np.asarray(step(vec.spec, vec.current_decay, i.copy(), np.array(inputs, dtype=np.int64))).astype(np.int64)
            if got.tolist() != list(want):
                failures.append(f"{vec.name} step {t} ({vec.description}): i {i.tolist()}, J {list(inputs)}: current {got.tolist()}, expected {list(want)}")
                break
            i = np.array(want, dtype=np.int64)
    return failures


CompartmentStep = Callable[[NeuronSpec, NeuronParams, int, np.ndarray, np.ndarray, np.ndarray], tuple[Any, Any, Any]]
"""step(spec, params, current_decay, i, v, J) -> (i_new, v_new, spikes): steps 1 to 5 of a CUBA
layer on int64 arrays, J the synaptic sum of the step before the input shift and without bias."""


@dataclass(frozen=True)
class CompartmentVector:
    """A hand-derived case of the whole update with a current (Loihi's compartment: u is i):
    after step t the current is expected_i[t], the membrane expected_v[t], the spikes expected_spikes[t]."""

    name: str
    description: str
    spec: NeuronSpec
    params: NeuronParams
    current_decay: int
    i0: tuple[int, ...]
    v0: tuple[int, ...]
    inputs: tuple[tuple[int, ...], ...]
    expected_i: tuple[tuple[int, ...], ...]
    expected_v: tuple[tuple[int, ...], ...]
    expected_spikes: tuple[tuple[int, ...], ...]


def _lava(name: str, description: str, du: int, dv: int, vth: int, bias: tuple[int, int], u0: Sequence[int], v0: Sequence[int],
          inputs: _Rows, expected_u: _Rows, expected_v: _Rows, expected_spikes: _Rows | None = None) -> CompartmentVector:
    """A LOIHI vector in Lava's own parameters: du, dv (12-bit), vth (17-bit), bias (bias_mant, bias_exp).

    Lava's u factor is 4096 - (du + 1) and its v factor 4096 - dv (lava/proc/lif/models.py:145-184),
    its threshold vth << 6 (models.py:273) and its bias bias_mant << bias_exp (models.py:117-121)."""
    spikes = expected_spikes if expected_spikes is not None else [[0] * len(u0)] * len(inputs)
    params = NeuronParams(decay=4096 - dv, threshold=vth << 6, bias=bias[0] << bias[1])
    return CompartmentVector(name, description, LOIHI, params, 4095 - du, tuple(u0), tuple(v0), _rows(inputs), _rows(expected_u),
                             _rows(expected_v), _rows(spikes))


_COMPARTMENT_VECTORS = (
    _lava("loihi_impulse", "du 2047 (u halves), dv 1024 (v keeps 3/4): a_in 10 -> u 640 -> 320 -> 160; v 640 -> 480 + 320 -> 600 + 160",
          2047, 1024, 100, (0, 0), [0, 0], [0, 0], [[10, -10], [0, 0], [0, 0]],
          [[640, -640], [320, -320], [160, -160]], [[640, -640], [800, -800], [760, -760]]),
    _lava("loihi_toward_zero", "sign(x)*(|x| >> 12): u -3 * 2048 -> -1 (floor would give -2); v -5 * 2048 -> -2, then + u",
          2047, 2048, 100, (0, 0), [-3, 3], [-5, 5], [[0, 0]],
          [[-1, 1]], [[-3, 3]]),
    _lava("loihi_threshold_gt", "vth 1 is 64: v = 64 does not fire (v > 64 is false), 128 fires and resets v but not u; du 4095 forgets u",
          4095, 0, 1, (0, 0), [0, 0], [0, 0], [[1, 2], [0, 0]],
          [[64, 128], [0, 0]], [[64, 0], [64, 0]], [[0, 1], [0, 0]]),
    _lava("loihi_u_not_reset", "du 0 keeps 4095/4096 of u: 4096 -> 4095 -> 4094 (16769025 >> 12); dv 4095 keeps 1/4096 of v; both steps fire",
          0, 4095, 10, (0, 0), [4096], [0], [[0], [0]],
          [[4095], [4094]], [[0], [0]], [[1], [1]]),
    _lava("loihi_bias", "bias_mant -3 << bias_exp 7 = -384 joins v unshifted each step; a_in 1 adds 64",
          4095, 0, 1000, (-3, 7), [0], [0], [[0], [0], [0], [1]],
          [[0], [0], [0], [64]], [[-384], [-768], [-1152], [-1472]]),
    _lava("loihi_v_clip", "v clips to +-(2**23 - 1): 8388000 + 6400 -> 8388607 fires (> vth 131071 << 6 = 8388544); -8394400 -> -8388607",
          4095, 0, 131071, (0, 0), [0, 0], [8388000, -8388000], [[100, -100], [0, 0]],
          [[6400, -6400], [0, 0]], [[0, -8388607], [0, -8388607]], [[1, 0], [0, 0]]),
    _lava("loihi_u_wrap_edges", "u wraps into (-2**23, 2**23]: a_in << 6 = 2**23 stays, 2**23 + 64 -> -8388544, -2**23 -> 2**23, -2**23 - 64 -> 8388544",
          4095, 0, 131071, (0, 0), [0, 0, 0, 0], [0, 0, 0, 0], [[131072, 131073, -131072, -131073]],
          [[8388608, -8388544, 8388608, 8388544]], [[0, -8388544, 0, 8388544]], [[1, 0, 1, 0]]),
    _lava("loihi_u_wrap_after_decay", "du 0: 8388000 decays to 8385952, + 100 << 6 = 8392352 wraps to -8384864 (and the mirror image)",
          0, 0, 131071, (0, 0), [8388000, -8388000], [0, 0], [[100, -100]],
          [[-8384864, 8384864]], [[-8384864, 8384864]]),
    _lava("loihi_decay_min", "dv 4095 keeps 1/4096 of v: 8388607 -> 2047 -> 0 (v never loses everything in one step)",
          4095, 4095, 131071, (0, 0), [0, 0], [8388607, -8388607], [[0, 0], [0, 0]],
          [[0, 0], [0, 0]], [[2047, -2047], [0, 0]]),
)


def load_compartment_vectors() -> list[CompartmentVector]:
    """The vectors of the whole update with a current, in a fixed order."""
    return list(_COMPARTMENT_VECTORS)


def check_compartment_conformance(step: CompartmentStep, vectors: Sequence[CompartmentVector] | None = None) -> list[str]:
    """Run a whole-update implementation through the compartment vectors; one description per failing vector."""
    failures: list[str] = []
    for vec in load_compartment_vectors() if vectors is None else vectors:
        i, v = np.array(vec.i0, dtype=np.int64), np.array(vec.v0, dtype=np.int64)
        for t, (inputs, want_i, want_v, want_s) in enumerate(zip(vec.inputs, vec.expected_i, vec.expected_v, vec.expected_spikes)):
            got = [np.asarray(x).astype(np.int64).tolist() for x in step(vec.spec, vec.params, vec.current_decay, i.copy(), v.copy(), np.array(inputs, dtype=np.int64))]
            if got != [list(want_i), list(want_v), list(want_s)]:
                failures.append(f"{vec.name} step {t} ({vec.description}): i {i.tolist()}, v {v.tolist()}, J {list(inputs)}: "
                                f"current, membrane, spikes {got}, expected {[list(want_i), list(want_v), list(want_s)]}")
                break
            i, v = np.array(want_i, dtype=np.int64), np.array(want_v, dtype=np.int64)
    return failures


def load_vectors() -> list[ConformanceVector]:
    """All conformance vectors, in a fixed order."""
    return list(_VECTORS)


def check_conformance(step: Step, vectors: Sequence[ConformanceVector] | None = None) -> list[str]:
    """Run `step` through the vectors; return one description per failing vector (empty: conformant).

    Each step receives copies of the expected previous membrane, so one wrong step is reported
    once, at the first step where it differs.
    """
    failures: list[str] = []
    for vec in load_vectors() if vectors is None else vectors:
        v = np.array(vec.v0, dtype=np.int64)
        for t, (cur, want_v, want_s) in enumerate(zip(vec.currents, vec.expected_v, vec.expected_spikes)):
            J = np.array(cur, dtype=np.int64)
            try:
                got_v, got_s = step(vec.spec, vec.params, v.copy(), J.copy())
                got_v = np.asarray(got_v).astype(np.int64)
                got_s = np.asarray(got_s).astype(np.int64)
            except Exception as exc:  # a conformance run reports, it does not stop
                failures.append(f"{vec.name} step {t}: step raised {type(exc).__name__}: {exc}")
                break
            if got_v.tolist() != list(want_v) or got_s.tolist() != list(want_s):
                failures.append(
                    f"{vec.name} step {t} ({vec.description}): v0 {v.tolist()}, J {list(cur)}: "
                    f"membrane {got_v.tolist()} spikes {got_s.tolist()}, "
                    f"expected {list(want_v)} and {list(want_s)}"
                )
                break
            v = np.array(want_v, dtype=np.int64)
    return failures
