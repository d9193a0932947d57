"""The integer neuron specification: the one normative statement of what a target's neurons compute.

The PyTorch integer reference and the event simulator each implement this text on their own;
`snnmap.hw_models.conformance` holds hand-derived vectors both must reproduce. Bit-exact means
the same spike counts for every neuron at every timestep and the same membrane afterwards.

Float model approximated
------------------------
V[k+1] = alpha*V[k] + g*I[k+1]; spike when V[k+1] >= 1; then V = 0, with the input current
I[k+1] = J[k] for a plain LIF, or I[k+1] = alpha_syn*I[k] + J[k] for a current-based
(CUBA) LIF whose synaptic current decays by alpha_syn per step. The gain g and the
threshold 1 are folded into the integer weights, bias and threshold by the quantizer
(w_int ~ w*g*theta), so the integer neuron below has no separate gain.

Quantities (all integers)
-------------------------
- v: the membrane, a signed `state_bits` integer in [state_min, state_max], the range that
  `membrane_range` names, with h = 2**(state_bits-1): "twos_complement" [-h, h - 1] (the
  default), "symmetric" [-(h - 1), h - 1], "lower_open" [-(h - 1), h] (the interval (-h, h]).
  The synaptic current i of step 1b lies in the range that `current_range` names.
- w: weights, signed `weight_bits` integers in [weight_min, weight_max].
- s: incoming spike counts, integers in 0..max_spikes_per_step (0 or 1 when that is 1); a
  network input carries 0..max_input_events events per channel per step (more are clipped).
- bias: b = m * 2**x with m a signed `bias_bits` integer and x in 0..bias_exponent_max (a
  mantissa and an exponent; bias_exponent_max = 0, the default, is a plain integer).
- theta: the threshold, m * 2**threshold_shift with the mantissa m in 1..2**(threshold_bits-1) - 1
  (a signed register holding a positive value); threshold_max is the largest theta.
- The decay constant of a layer, `NeuronParams.decay`, read according to `decay`:
  multiplicative: numerator d in 0..2**D with D = decay_bits (d = floor(alpha*2**D + 1/2),
  see `NeuronSpec.decay_numerator`); shift: shift amount n in 0..min(state_bits, 2**D - 1), a
  D-bit register; linear: leak L in
  0..state_max; none: ignored. A membrane decay is at least `decay_min` (default 0) and a
  current decay at most `current_decay_max` (default 2**24: no limit below the form's own).
- R(x), applied to the exact rational x: floor(x) when rounding = "floor", trunc(x)
  (round toward zero) when rounding = "toward_zero". The two differ only for negative x
  that is not an integer: R(-2.5) is -3 under floor and -2 toward zero.

The update, per neuron, per timestep, in this order
---------------------------------------------------
1. Input. J = sum over incoming projections p of (sum over p's synapses of w*s) * 2**e_p,
   accumulated exactly in int64 with no saturation or wrap, so splitting a neuron's fan-in
   across cores cannot change J; then J = J * 2**input_shift (the synaptic input aligned to
   the state's high bits; default 0), plus the bias when bias_target = "input" (the bias is
   not shifted). e_p >= 0 is p's weight exponent: one per
   layer, shared by every projection into it, when weight_exponent = "population"; each
   projection's own when weight_exponent = "projection" (so a weak projection keeps its
   resolution next to a strong one); one per weight memory when weight_exponent = "memory":
   the projections stored in the same memory of a core (the memory that takes their source
   kind, where the partition put their targets) share the largest exponent any of them needs,
   as Xylo's three weight shift registers (input, recurrent, output) do; the stored exponent (the part beyond input_shift) is at
   most weight_exponent_max (Xylo's weight shift registers hold 0..7; Speck's weights have no
   exponent, 0). Real-valued (dense) inputs may also shift right.
1b. Synaptic current, only for a layer with a current decay (a CUBA layer; it needs
   synaptic_current = true; current_required = true means every layer must have one): a
   second state i, a signed state_bits integer that starts at 0 and is never reset. With
   leak(x) the leak of step 2 applied with the layer's current decay constant and bound the
   clip or wrap of step 3, but into the current's range (`current_range`) and by
   `current_overflow` ("as_membrane", the default: as `overflow` says):
   - current_update = "leak_then_add": i = bound(leak(i) + J)
   - current_update = "add_then_leak": i = leak(bound(i + J))  (the input of this step is
     already leaked once when it reaches the membrane)
   With accumulation = "saturate_per_event", bound(x + J) is replaced by adding the
   contributions one source neuron at a time, x = bound(x + c_j) for each source j in
   ascending order: network inputs first (by port, then channel) in this step, then the
   neurons of the populations (by population, then flat index) that fired in the previous
   step; c_j is j's spike count times its weights into this neuron (times 2**e_p). This
   needs synaptic_delay = 1, current_required = true and bias_target = "membrane".
   Then J = i from here on. A layer without a current decay skips this step.
   A layer with several synaptic currents (at most synaptic_currents, or
   output_synaptic_currents for a layer that drives a network output; Xylo's hidden neurons
   have two, its output neurons one) does this for each
   current k on its own: J_k sums only the projections into current k (the bias joins current
   0), i_k has its own decay constant and is bounded on its own, and per-event contributions
   go to their own current. Then J = sum over k of i_k, exact.
2. Leak, giving v' from v:
   - multiplicative: v' = R(v*d / 2**D)   (d = 2**D keeps v; d = 0 gives v' = 0;
                     under floor, v = -1 stays -1 for every 0 < d < 2**D)
   - shift:          dv = R(v / 2**n); if dv == 0 and v != 0 then dv = sign(v); v' = v - dv
                     (a minimum step of one toward zero; n = 0 gives v' = 0)
   - linear:         v' = v - sign(v)*min(|v|, L)
   - none:           v' = v
3. Integrate, with b the bias when bias_target = "membrane" and 0 otherwise, and bound(u)
   = clip(u, state_min, state_max) when overflow = "saturate", or
   ((u - state_min) mod 2**state_bits) + state_min when overflow = "wrap" (which needs a
   range of 2**state_bits values: "twos_complement" or "lower_open", not "symmetric"):
   - membrane_saturation = "once":     v = bound(v' + J + b)  (exact sum, bounded once)
   - membrane_saturation = "per_term": l = wrap(v' - v) (the leak step, held in a
     two's complement state_bits register: it wraps even under saturate); d = bound(l + J); d = bound(d + b);
     v = bound(v + d)
4. Fire. With c(x) meaning x >= theta (threshold_compare ">=") or x > theta (">"), the
   neuron emits k spikes, k the largest integer in 0..M with M = max_spikes_per_step, or
   output_max_spikes_per_step for a population that drives a network output (0: the same), with
   c(v - (j-1)*theta) for every j in 1..k. So k = 1 if c(v) else 0 when
   max_spikes_per_step = 1; for ">=" k = min(M, v // theta) and for ">" k = min(M, (v-1) // theta)
   when c(v) holds.
5. Reset, when k > 0: v = 0 for reset = "zero"; v = v - k*theta for reset = "subtract".
   More than one spike per step requires reset = "subtract". Neither reset can overflow.

A readout layer (neurons without spikes: NIR's LI, I and CubaLI) skips steps 4 and 5; its
membrane after step 3 is its output at every step (as a probe on Loihi reads it).

Between layers: spikes a layer emits in step t are the s of the next layer in step
t + synaptic_delay (0: the same step, layers evaluated in topological order; 1: the next,
so all layers of a step work on the previous step's spikes). A recurrent or feedback
projection always delivers in the next step. Network inputs are delivered in the step they
are given, whatever the delay.
The membrane starts at 0 unless stated otherwise; the leak of a step acts on the membrane
left by the previous step's reset.

Per-layer constants: decay applies to a whole layer. When per_channel_weight_scales is true the
target also allows theta and bias per output channel, so each channel can carry its own weight
scale; otherwise one scale per layer.

Loihi as Lava defines it
------------------------
The options `membrane_range`, `current_overflow`, `current_range`, `input_shift`,
`threshold_shift`, `bias_exponent_max`, `decay_min` and `current_decay_max` (defaults: the
meaning every target had before them) exist for Intel Loihi 1 as Lava's bit-accurate LIF
model defines it (lava-nc 0.10.0, lava/proc/lif/models.py, class AbstractPyLifModelFixed and
PyLifModelBitAcc; lava/proc/dense/models.py, AbstractPyDenseModelBitAcc):
- u' = sign(x)*(|x| >> 12), x = u*(4096 - (du + 1)) (ds_offset = 1, models.py:94,145-153):
  toward-zero multiplicative decay with d = 4095 - du in 0..4095, so current_decay_max = 4095.
- a_in << 6 joins u (act_shift = 6, models.py:108,155-157): input_shift = 6; the bias is
  added to v unshifted (models.py:185): bias_target = "membrane".
- u wraps once: above 2**23 it loses 2**24, at or below -2**23 it gains 2**24
  (models.py:158-171): current_overflow = "wrap" with current_range = "lower_open", the range
  (-2**23, 2**23]. This is the modular wrap above wherever |leak(u) + J| < 3 * 2**23 (always
  when the synaptic sum is below 2**18, so |J| < 2**24 after the shift; beyond, Lava's single
  subtraction and its int32 shift leave the 24-bit range, which no 24-bit register holds).
- v' = sign(y)*(|y| >> 12), y = v*(4096 - dv) (dm_offset = 0, models.py:95,174-184):
  d = 4096 - dv in 1..4096, so decay_min = 1 (a membrane cannot forget everything in a step).
- v = clip(v' + u + bias, -(2**23 - 1), 2**23 - 1) (models.py:176-186): overflow =
  "saturate" with membrane_range = "symmetric".
- bias = bias_mant << bias_exp, bias_mant 13-bit signed, bias_exp 0..7 (models.py:84-85,
  110-122, 254-256): bias_bits = 13, bias_exponent_max = 7.
- spike when v > vth << 6, vth 17-bit unsigned (models.py:262,268-278): threshold_compare
  ">", threshold_shift = 6, threshold_bits = 18 (mantissa 1..131071; vth = 0 is not used).
- v = 0 after a spike, u is not reset (models.py:188-192); no refractory period
  (PyLifModelBitAcc's docstring lists it as missing, models.py:245-247).
- a_out is the weighted sum of the previous step's spikes (Dense sends a_buff before it
  accumulates, dense/models.py:93-107): synaptic_delay = 1. Lava also delays the network
  input by a step; snnmap delivers inputs in their own step, so snnmap's step t is Lava's
  step t + 1 on the same inputs (Lava's step 0 sees no input).
- Dense's a_out = (sum of w*s) << weight_exp per connection process, weights clipped and
  truncated by sign mode (dense/models.py:83-107; lava/utils/weightutils.py:204-295): with
  sign_mode MIXED and num_weight_bits 8 a weight is an even integer in -256..254, i.e. 2*w
  with w a signed 8-bit integer, so snnmap's w * 2**e_p is Lava's weight 2*w at weight_exp
  e_p - 1 (weight_exponent = "projection", one per Dense).

The generic-core choice
-----------------------
rounding toward zero, saturate, threshold compare >=, reset to zero, 1 spike per step,
synaptic delay 0 (so it agrees step for step with the PyTorch model), multiplicative decay
with 12 fraction bits, 8-bit weights with a weight exponent per projection (as Loihi's per
synapse group), 24-bit membrane, per-channel weight scales allowed,
and a 24-bit synaptic current for CUBA layers (Loihi's compartment current u).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Literal

import numpy as np

from snnmap.errors import SnnmapError
from snnmap.hw_models._fields import FieldError, bounded, check_fields, toml_repr

Decay = Literal["multiplicative", "shift", "linear", "none"]
Rounding = Literal["floor", "toward_zero"]
Overflow = Literal["saturate", "wrap"]
Compare = Literal[">=", ">"]
Reset = Literal["zero", "subtract"]
WeightExponent = Literal["population", "projection", "memory"]
CurrentUpdate = Literal["leak_then_add", "add_then_leak"]
BiasTarget = Literal["input", "membrane"]
MembraneSaturation = Literal["once", "per_term"]
Accumulation = Literal["exact", "saturate_per_event"]
StateRange = Literal["twos_complement", "symmetric", "lower_open"]
CurrentOverflow = Literal["as_membrane", "saturate", "wrap"]


@dataclass(frozen=True)
class NeuronParams:
    """Constants of one layer: `decay` is d, n or L as the spec's `decay` form reads it."""

    decay: int
    threshold: int
    bias: int = 0


@dataclass(frozen=True)
class NeuronSpec:
    """A target's integer neuron format and semantics (see the module docstring). Constants only.

    Widths stop at 32 bits (decay_bits at 24), so the leak's product v*d stays below 2**55, exact
    in int64; the quantizer keeps a layer's summed input below 2**53, exact in float64.
    """

    weight_bits: int = bounded(1, 32)
    state_bits: int = bounded(2, 32)
    threshold_bits: int = bounded(2, 32)
    bias_bits: int = bounded(1, 32)
    decay: Decay
    decay_bits: int = bounded(1, 24)
    rounding: Rounding
    overflow: Overflow
    threshold_compare: Compare
    reset: Reset
    max_spikes_per_step: int = bounded(1, 65535)
    synaptic_delay: int = bounded(0, 1)
    per_channel_weight_scales: bool
    synaptic_current: bool = False  # optional in target files, so targets written before CUBA support still load
    weight_exponent: WeightExponent = "population"  # optional, so targets written before per-projection exponents still load
    # optional, with the defaults every target before the real-chip options had:
    current_update: CurrentUpdate = "leak_then_add"
    current_required: bool = False
    bias_target: BiasTarget = "input"
    membrane_saturation: MembraneSaturation = "once"
    accumulation: Accumulation = "exact"
    output_max_spikes_per_step: int = bounded(0, 65535, default=0)
    max_input_events: int = bounded(1, 65535, default=1)
    # optional, for Loihi as Lava models it (see "Loihi as Lava defines it"); the defaults keep older targets' meaning:
    membrane_range: StateRange = "twos_complement"
    current_overflow: CurrentOverflow = "as_membrane"
    current_range: StateRange = "twos_complement"
    input_shift: int = bounded(0, 16, default=0)
    threshold_shift: int = bounded(0, 16, default=0)
    bias_exponent_max: int = bounded(0, 16, default=0)
    decay_min: int = bounded(0, 1 << 24, default=0)
    current_decay_max: int = bounded(0, 1 << 24, default=1 << 24)
    weight_exponent_max: int = bounded(0, 32, default=32)  # the largest stored weight exponent (Xylo's shift registers: 7; Speck: 0)
    synaptic_currents: int = bounded(1, 16, default=1)  # the most synaptic currents a neuron has (Xylo's hidden neurons: 2)
    output_synaptic_currents: int = bounded(0, 16, default=0)  # those of a neuron that drives a network output (0: the same; Xylo: 1)

    def __post_init__(self) -> None:
        check_fields(self)
        for name, shift in (("weight_bits", 0), ("threshold_bits", self.threshold_shift), ("bias_bits", self.bias_exponent_max)):
            if getattr(self, name) + shift > self.state_bits:
                plus = f" + {shift}" if shift else ""
                raise FieldError(
                    "NeuronSpec",
                    name,
                    f"= {getattr(self, name)}{plus} is wider than state_bits = {self.state_bits}; "
                    f"use at most {self.state_bits - shift} or widen state_bits",
                )
        for name, overflow, range_name in (("overflow", self.overflow, "membrane_range"), ("current_overflow", self.current_mode, "current_range")):
            if overflow == "wrap" and getattr(self, range_name) == "symmetric":
                raise FieldError("NeuronSpec", range_name, f'= "symmetric" has 2**state_bits - 1 values, which {name} = "wrap" cannot wrap into; '
                                 'use "twos_complement" or "lower_open", or saturate')
        if self.decay_min > self.decay_max():
            raise FieldError("NeuronSpec", "decay_min", f"= {self.decay_min} is above the largest {self.decay} decay, {self.decay_max()}; use at most {self.decay_max()}")
        if self.input_shift and self.accumulation != "exact":
            raise FieldError("NeuronSpec", "input_shift", f'= {self.input_shift} shifts the summed input, which accumulation = "saturate_per_event" never forms; use 0 or accumulation = "exact"')
        for name in ("max_spikes_per_step", "output_max_spikes_per_step"):
            if getattr(self, name) > 1 and self.reset != "subtract":
                raise FieldError("NeuronSpec", name, f'= {getattr(self, name)} needs reset = "subtract"; set reset = "subtract" or {name} = 1')
        if self.current_required and not self.synaptic_current:
            raise FieldError("NeuronSpec", "current_required", "= true needs synaptic_current = true; set both or neither")
        if self.accumulation == "saturate_per_event":
            needs = {"synaptic_delay": 1, "current_required": True, "bias_target": "membrane"}
            wrong = [f"{k} = {toml_repr(v)}" for k, v in needs.items() if getattr(self, k) != v]
            if wrong:
                raise FieldError("NeuronSpec", "accumulation", f'= "saturate_per_event" orders contributions by step and source, so it needs {", ".join(wrong)}')

    @property
    def state_min(self) -> int:
        """Lowest membrane value (``membrane_range``)."""
        return _range(self.state_bits, self.membrane_range)[0]

    @property
    def state_max(self) -> int:
        """Highest membrane value (``membrane_range``)."""
        return _range(self.state_bits, self.membrane_range)[1]

    @property
    def current_min(self) -> int:
        """Lowest synaptic current value (``current_range``)."""
        return _range(self.state_bits, self.current_range)[0]

    @property
    def current_max(self) -> int:
        """Highest synaptic current value (``current_range``)."""
        return _range(self.state_bits, self.current_range)[1]

    @property
    def current_mode(self) -> Overflow:
        """The current's overflow: ``current_overflow``, or ``overflow`` under "as_membrane"."""
        return self.overflow if self.current_overflow == "as_membrane" else self.current_overflow

    @property
    def weight_min(self) -> int:
        return -(1 << (self.weight_bits - 1))

    @property
    def weight_max(self) -> int:
        return (1 << (self.weight_bits - 1)) - 1

    @property
    def bias_min(self) -> int:
        """Most negative bias: the lowest mantissa at the largest exponent."""
        return -(1 << (self.bias_bits - 1)) << self.bias_exponent_max

    @property
    def bias_max(self) -> int:
        """Largest bias: the highest mantissa at the largest exponent."""
        return ((1 << (self.bias_bits - 1)) - 1) << self.bias_exponent_max

    @property
    def threshold_step(self) -> int:
        """2**threshold_shift: thresholds are multiples of it, and it is the smallest."""
        return 1 << self.threshold_shift

    @property
    def threshold_max(self) -> int:
        """Largest threshold: the highest mantissa, shifted by threshold_shift."""
        return ((1 << (self.threshold_bits - 1)) - 1) << self.threshold_shift

    def current_decay_limit(self) -> int:
        """Largest valid current decay constant: :meth:`decay_max`, capped by current_decay_max."""
        return min(self.decay_max(), self.current_decay_max)

    def round_bias(self, bias: np.ndarray) -> np.ndarray:
        """The representable bias m * 2**x nearest to each value of ``bias`` (a float array): x the
        smallest exponent in 0..bias_exponent_max at which the rounded mantissa fits bias_bits
        (values beyond the largest exponent are clipped)."""
        lo, hi = -(1 << (self.bias_bits - 1)), (1 << (self.bias_bits - 1)) - 1
        bias = np.asarray(bias, np.float64)
        out = np.clip(np.rint(bias / 2.0**self.bias_exponent_max), lo, hi) * 2.0**self.bias_exponent_max
        for x in range(self.bias_exponent_max - 1, -1, -1):  # a smaller exponent wherever its mantissa still fits
            mantissa = np.rint(bias / 2.0**x)
            out = np.where((mantissa >= lo) & (mantissa <= hi), mantissa * 2.0**x, out)
        return out

    def bias_representable(self, bias: np.ndarray | list[int]) -> bool:
        """Whether every value of the integer array ``bias`` is some m * 2**x of the spec."""
        bias = np.asarray(bias, np.int64)
        return bool(np.array_equal(self.round_bias(bias.astype(np.float64)), bias))

    @property
    def decay_one(self) -> int:
        """2**decay_bits: the multiplicative numerator that means no leak."""
        return 1 << self.decay_bits

    def current_limit(self, drives_output: bool) -> int:
        """Most synaptic currents a neuron has: output_synaptic_currents (when set) for a
        population that drives a network output, else synaptic_currents."""
        return self.output_synaptic_currents if drives_output and self.output_synaptic_currents else self.synaptic_currents

    def spike_cap(self, drives_output: bool) -> int:
        """Most spikes a neuron emits per step: output_max_spikes_per_step (when set) for a
        population that drives a network output, else max_spikes_per_step."""
        return self.output_max_spikes_per_step if drives_output and self.output_max_spikes_per_step else self.max_spikes_per_step

    @property
    def spike_dtype(self) -> str:
        """The numpy dtype that holds a step's spike counts: uint8 up to 255 spikes, else int64."""
        return "uint8" if max(self.max_spikes_per_step, self.output_max_spikes_per_step) < 256 else "int64"

    def decay_max(self) -> int:
        """Largest valid `NeuronParams.decay` for this spec's decay form (0 for "none")."""
        return {
            "multiplicative": self.decay_one,
            "shift": min(self.state_bits, (1 << self.decay_bits) - 1),
            "linear": self.state_max,
            "none": 0,
        }[self.decay]

    def decay_numerator(self, alpha: float) -> int:
        """d = floor(alpha*2**D + 1/2) for 0 <= alpha <= 1: the multiplicative decay of alpha."""
        _check_alpha(alpha, upper_open=False)
        return math.floor(alpha * self.decay_one + 0.5)

    def decay_shift(self, alpha: float) -> int:
        """n = floor(log2(1/(1-alpha)) + 1/2), capped at :meth:`decay_max`, for 0 <= alpha < 1.

        The shift whose multiplicative equivalent 1 - 2**-n is nearest to alpha on a log
        scale of (1 - alpha). alpha = 1 cannot be represented: the shift form always leaks.
        """
        _check_alpha(alpha, upper_open=True)
        return min(self.decay_max(), math.floor(math.log2(1.0 / (1.0 - alpha)) + 0.5))

    def alpha_of(self, decay: int) -> float:
        """The alpha a decay constant stands for (multiplicative: d/2**D; shift: 1 - 2**-n; none: 1)."""
        if self.decay == "multiplicative":
            return decay / self.decay_one
        if self.decay == "shift":
            return 1.0 - 2.0**-decay
        if self.decay == "none":
            return 1.0
        raise SnnmapError(
            "a linear leak subtracts a constant and has no alpha; "
            "use a target with multiplicative or shift decay to compare against alpha"
        )

    def check_params(self, params: NeuronParams) -> None:
        """Raise SnnmapError unless `params` are representable under this spec."""
        checks = (
            ("decay", params.decay, self.decay_min, self.decay_max()),
            ("threshold", params.threshold, self.threshold_step, self.threshold_max),
            ("bias", params.bias, self.bias_min, self.bias_max),
        )
        for name, value, lo, hi in checks:
            if type(value) is not int or not lo <= value <= hi:
                raise SnnmapError(
                    f"NeuronParams.{name} = {value!r} is out of range for this target; "
                    f"use an integer in {lo}..{hi}"
                )
        if params.threshold % self.threshold_step:
            raise SnnmapError(f"NeuronParams.threshold = {params.threshold} is not a multiple of 2**{self.threshold_shift}; "
                              f"use a mantissa shifted left by threshold_shift = {self.threshold_shift}")
        if not self.bias_representable([params.bias]):
            raise SnnmapError(f"NeuronParams.bias = {params.bias} is no {self.bias_bits}-bit mantissa times 2**0..{self.bias_exponent_max}; "
                              "round it with NeuronSpec.round_bias")

    def check_current_decay(self, decay: int) -> None:
        """Raise SnnmapError unless ``decay`` is a valid current decay constant under this spec."""
        if type(decay) is not int or not 0 <= decay <= self.current_decay_limit():
            raise SnnmapError(f"current decay = {decay!r} is out of range for this target; use an integer in 0..{self.current_decay_limit()}")


def _range(bits: int, kind: str) -> tuple[int, int]:
    """[lo, hi] of a ``bits``-wide signed state under a StateRange."""
    half = 1 << (bits - 1)
    return {"twos_complement": (-half, half - 1), "symmetric": (1 - half, half - 1), "lower_open": (1 - half, half)}[kind]


def _check_alpha(alpha: float, *, upper_open: bool) -> None:
    ok = isinstance(alpha, (int, float)) and not isinstance(alpha, bool)
    if ok and (0.0 <= alpha < 1.0 or (alpha == 1.0 and not upper_open)):
        return
    if ok and alpha == 1.0:
        raise SnnmapError(
            "alpha = 1 (no leak) cannot be expressed by shift decay, which always leaks at least 1; "
            'use alpha < 1 or a target with decay "multiplicative" or "none"'
        )
    raise SnnmapError(f"alpha = {alpha!r} is outside the leak range; use a number in 0..1")
