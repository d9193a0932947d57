r"""Quantization: SpikingGraph + target -> QGraph, with scales calibrated on sample inputs.

For a LIF population with gain g, threshold :math:`\theta` and weights W, the integer
membrane is :math:`v \approx M V` with a membrane scale M per output channel (per layer
when the target has no per-channel scales). Synapses store
:math:`w = \mathrm{round}(M g W / 2^e)` in the target's weight width and deliver
:math:`w \cdot 2^e` (a weight exponent, as Loihi's); the threshold is
:math:`\mathrm{round}(M\theta)`, the bias :math:`\mathrm{round}(M g b)`, the decay the
fixed-point :math:`\alpha`. M and e are as large as the formats allow: the largest
weight fills the weight range, and M keeps the threshold, the bias and twice the largest
membrane seen on the calibration inputs inside their registers; the calibration runs the
float network with the target's own firing (its reset and spike caps: a subtract-reset,
31-spike Xylo or Speck layer sends counts, not single spikes, downstream), so the peaks are
those the chip will see. The stored weight exponent is at most ``weight_exponent_max``. Where the target sets a
weight exponent per projection (``neuron.weight_exponent = "projection"``), e is the
strongest projection's and every other projection p takes the smallest
:math:`e_p \le e` at which its own largest weight still fills the range, so a weak
projection keeps :math:`e - e_p` more bits than under one shared exponent; under one exponent per
weight memory (``"memory"``) the pipeline quantizes twice, the second time raising each
projection's exponent to the largest of its memory (``shifts``). A CUBA layer's current
register holds :math:`M g I` (the same units as the membrane, so the weights serve both)
and its decay is the fixed-point :math:`\alpha_{syn}`; its peak counts in the headroom. Dense (real-valued)
inputs become ``round(x * 2**m)`` in :data:`DENSE_INPUT_BITS` bits, and their
projections shift by ``e_p - m``. Where the current leaks the step's input before the
membrane reads it (``current_update = "add_then_leak"``) the weights carry a further
:math:`1/\alpha_{syn}` (of the current they feed, for a neuron with several), and a bias the target adds to the membrane is the float bias's
steady state after the current's filter, :math:`g b / (1 - \alpha_{syn})`.
On a target with mantissa formats (Loihi as Lava models it) a synapse delivers
:math:`w \cdot 2^{e + s}` with s the input shift (so e counts from 0 above it), the threshold is
the nearest mantissa times :math:`2^{\text{threshold\_shift}}`, the bias the nearest mantissa times
:math:`2^x` (``NeuronSpec.round_bias``), and decays move to the target's limits (decay_min,
current_decay_max) with a warning; an OR neuron's weight is the smallest whose one shifted
spike passes the smallest threshold.
"""

from __future__ import annotations

import dataclasses
import math
import warnings
from collections.abc import Mapping

import numpy as np
import pandas as pd

from snnmap.compilers.qgraph import InputPort, Population, Projection, QGraph, QPopulation, SpikingGraph
from snnmap.errors import SnnmapError
from snnmap.hw_models.neuron import NeuronSpec
from snnmap.hw_models.target import Target
from snnmap.reference import FloatRun, IntegerRun, run_float, run_reference

DENSE_INPUT_BITS = 16
HEADROOM = 0.5  # the calibrated peak membrane may use half of the state range


class QuantizationError(SnnmapError):
    """A layer cannot be represented in the target's integer formats."""


class QuantizationWarning(UserWarning):
    """A layer quantizes badly (never fires, saturates); the compile goes on."""


def _per_channel(values: np.ndarray, shape: tuple[int, ...]) -> np.ndarray:
    """Largest |value| per output channel (axis 0) of an array broadcast to ``shape``."""
    return np.abs(np.broadcast_to(values, shape)).reshape(shape[0], -1).max(axis=1)


def _channel_column(values: np.ndarray, shape: tuple[int, ...]) -> np.ndarray:
    """A per-channel vector as an array that broadcasts to ``shape``."""
    return values.reshape((-1,) + (1,) * (len(shape) - 1))


def _weight_extent(p: Projection, channels: int) -> np.ndarray:
    """Largest |weight| per output channel of a projection."""
    if p.op == "sumpool":
        return np.full(channels, abs(float(p.weight)))
    return np.abs(p.weight).reshape(p.weight.shape[0], -1).max(axis=1)


def _decay(spec: NeuronSpec, alpha: float, name: str, current: bool = False) -> int:
    """The decay constant of ``alpha``: the membrane's (at least decay_min) or, with ``current``,
    the current's (at most current_decay_max); a constant moved to that limit is a warning."""
    match spec.decay:
        case "multiplicative":
            d = spec.decay_numerator(alpha)
        case "shift":
            if alpha == 1.0:
                raise QuantizationError(f"LIF {name!r} has alpha 1 but the target's shift decay always leaks; use a target with multiplicative decay")
            d = spec.decay_shift(alpha)
        case "none":
            if alpha != 1.0:
                raise QuantizationError(f"LIF {name!r} has alpha {alpha:g}, but the target's neurons do not leak (decay = \"none\", "
                                        "integrate-and-fire); train the network with alpha = 1 or use a target with a leak")
            return 0
        case _:
            raise QuantizationError(f"LIF {name!r}: a linear-leak target cannot represent alpha {alpha:g}; use a target with multiplicative or shift decay")
    kept = min(d, spec.current_decay_limit()) if current else max(d, spec.decay_min)
    if kept != d:
        warnings.warn(f"LIF {name!r}: alpha {alpha:g} becomes {spec.alpha_of(kept):.6g}, the {'largest current' if current else 'smallest membrane'} "
                      "decay the target allows", QuantizationWarning, stacklevel=4)
    return kept


def _current_decays(spec: NeuronSpec, pop: Population) -> tuple[int, ...]:
    """The decay constant of each synaptic current; () when the layer has no current memory. On a
    target whose neurons always have one, a plain layer gets a current that forgets each step."""
    alphas = pop.current_alphas
    if not any(alphas) and len(alphas) == 1 and not spec.current_required:
        return ()
    if not spec.synaptic_current:
        raise QuantizationError(f"LIF {pop.name!r} has a synaptic current (alpha_syn {max(alphas):g}) but the target's neurons have none; "
                                "use a target with neuron.synaptic_current = true")
    if not all(alphas) and spec.current_update == "add_then_leak":
        raise QuantizationError(f"{'max pool' if pop.kind == 'pool' else 'LIF'} {pop.name!r} has no synaptic current, but the target's neurons "
                                "leak every input through a current before it reaches the membrane; train the layer with a synaptic "
                                "current (a CUBA LIF: snnTorch Synaptic, NIR CubaLIF, alpha_syn > 0)")
    return tuple(_decay(spec, a, f"{pop.name} (current {k})" if k else f"{pop.name} (current)", current=True) for k, a in enumerate(alphas))


def _current_gain(spec: NeuronSpec, alpha_syn: float) -> float:
    """Factor on the weights that keeps a current register at M g I: 1/alpha_syn when the
    register leaks the step's input before the membrane reads it (add_then_leak), else 1."""
    return 1.0 / alpha_syn if spec.current_update == "add_then_leak" and alpha_syn else 1.0


def retime(network: SpikingGraph, spec: NeuronSpec) -> SpikingGraph:
    """The network as the target times it: under synaptic_delay 1 every projection from a
    population delivers one step later (inputs still arrive in their own step)."""
    if not spec.synaptic_delay:
        return network
    delayed = tuple(dataclasses.replace(p, delay=1) if p.src in network.populations else p for p in network.projections)
    return dataclasses.replace(network, projections=delayed)


def _check_per_event(network: SpikingGraph, spec: NeuronSpec) -> None:
    """Per-event saturation orders single source neurons: only spike inputs and Linear projections have them."""
    if spec.accumulation != "saturate_per_event":
        return
    for port in network.inputs.values():
        if port.encoding != "spikes":
            raise QuantizationError(f"input {port.name!r} is real-valued, but this target takes event (spike) inputs only; encode it as spikes")
    for p in network.projections:
        if p.op != "linear":
            raise QuantizationError(f"layer {p.layer!r} is a {'convolution' if p.op == 'conv2d' else 'pooling'}; this target's neurons take "
                                    "fully connected (Linear) weights only; flatten the input and use Linear layers")


def _check_currents(network: SpikingGraph, spec: NeuronSpec) -> None:
    """Refuse a layer with more synaptic currents than the target's neurons have."""
    outputs = set(network.outputs.values())
    for pop in network.populations.values():
        limit = spec.current_limit(pop.name in outputs)
        if pop.currents > limit:
            where = "output neurons" if pop.name in outputs and spec.output_synaptic_currents else "neurons"
            raise QuantizationError(f"LIF {pop.name!r} has {pop.currents} synaptic currents, the target's {where} have {limit}; "
                                    f"feed its inputs into {limit} current{'s' if limit > 1 else ''} (LIF currents = {limit})")


def _dense_port(port: InputPort, values: np.ndarray) -> InputPort:
    if port.encoding == "spikes":
        return port
    peak = float(np.abs(values).max()) if values.size else 0.0
    limit = 2 ** (DENSE_INPUT_BITS - 1) - 1
    exponent = math.floor(math.log2(limit / peak)) if peak > 0 else 0
    return InputPort(port.name, port.shape, "dense", exponent, DENSE_INPUT_BITS)


def _quantize_population(pop: Population, projections: list[Projection], spec: NeuronSpec, peak: np.ndarray,
                         ports: Mapping[str, InputPort], floors: Mapping[str, int]) -> tuple[QPopulation, list[Projection]]:
    shape, channels = pop.shape, pop.shape[0]
    _check_exact_accumulation(pop.name, projections, spec)
    if pop.kind == "pool":
        return _or_neurons(pop, projections, spec)
    alphas = pop.current_alphas
    base = _per_channel(pop.gain, shape)
    gain = base * _current_gain(spec, alphas[0])  # the units of current 0, which the bias joins
    units = [base * _current_gain(spec, alphas[p.current]) for p in projections]  # per projection, its current's
    threshold = _per_channel(pop.v_threshold, shape)
    drive = np.max([unit * _weight_extent(p, channels) for p, unit in zip(projections, units)], axis=0)
    bias = gain * _per_channel(pop.bias, shape) * _membrane_bias_gain(spec, pop)
    readout = pop.kind == "readout"  # never fires: its threshold (+inf) bounds nothing, its peak bounds the scale
    peak = peak * max(_current_gain(spec, a) for a in alphas)  # an add-then-leak register holds I / alpha_syn before its leak
    reach = peak if readout else np.maximum(peak, threshold)
    room = HEADROOM * spec.state_max / np.where(reach > 0, reach, 1.0)
    if not readout:
        room = np.minimum(room, spec.threshold_max / threshold)
    room = np.minimum(room, np.where(bias > 0, spec.bias_max / np.where(bias > 0, bias, 1), np.inf))
    if not spec.per_channel_weight_scales or any(p.op == "sumpool" for p in projections):  # a pooling weight is one scalar for all channels
        live = drive > 0
        drive = np.full(channels, drive.max())
        room = np.full(channels, room[live].min() if live.any() else room.min())
    live = drive > 0
    if not live.any():
        warnings.warn(f"LIF {pop.name!r} receives no input after the gain (gain {float(gain.max()):g}): it can never fire", QuantizationWarning, stacklevel=3)
        scale = np.ones(channels)
        exponent = 0
    else:
        ideal = np.floor(np.log2(room[live] * drive[live] / spec.weight_max))
        # the exponent in membrane units: the input shift is its smallest value, the stored shift is the rest
        largest = min(max(spec.input_shift, spec.state_bits - spec.weight_bits), spec.input_shift + spec.weight_exponent_max)
        exponent = int(np.clip(ideal.min(), spec.input_shift, largest))
        scale = np.where(live, np.minimum(spec.weight_max * 2.0**exponent / np.where(live, drive, 1), room), room)
    quantized = []
    for p, unit in zip(projections, units):
        source = ports.get(p.src)
        below = spec.input_shift + (source.scale_exponent if source is not None and source.encoding == "dense" else 0)  # own - shift
        own = exponent if spec.weight_exponent == "population" else _own_exponent(p, exponent, scale * unit, channels, spec)
        if p.name in floors:  # the exponent its weight memory shares
            own = max(own, floors[p.name] + below)
        factor = scale * unit / 2.0**own
        if p.op == "sumpool":
            weight = np.rint(float(p.weight) * factor)
            if np.unique(weight).size != 1:
                raise QuantizationError(f"pooling {p.name!r} into {pop.name!r} needs one weight for all channels; the target's per-channel scales differ")
            weight = weight[:1].reshape(())
        else:
            weight = np.rint(p.weight * _channel_column(factor, p.weight.shape))
        weight = np.clip(weight, spec.weight_min, spec.weight_max)
        if live.any() and not weight.any():
            raise QuantizationError(_all_zeros(p, pop, spec, source, shared=p.name in floors))
        quantized.append(p.with_weight(weight, own - below))
    column = lambda v: np.broadcast_to(_channel_column(v, shape), shape).copy()  # noqa: E731
    strict = 1 if spec.threshold_compare == ">" else 0  # V >= theta  <=>  v > round(M theta) - 1 on integers
    step = spec.threshold_step  # thresholds are mantissas << threshold_shift
    mantissa = np.clip(np.rint((scale * threshold - strict) / step), 1, spec.threshold_max // step)
    q_threshold = np.full(channels, spec.threshold_max, np.int64) if readout else (mantissa * step).astype(np.int64)
    bias_units = pop.bias * pop.gain * _current_gain(spec, alphas[0]) * _membrane_bias_gain(spec, pop)
    q_bias = spec.round_bias(np.clip(np.rint(np.broadcast_to(bias_units, shape) * np.broadcast_to(_channel_column(scale, shape), shape)),
                                     spec.bias_min, spec.bias_max))
    qpop = QPopulation(pop.name, shape, pop.kind, _decay(spec, pop.alpha, pop.name), column(q_threshold), q_bias.astype(np.int64),
                       column(scale), pop.alpha, float(base.max()), *_current_fields(spec, pop))
    return qpop, quantized


def _current_fields(spec: NeuronSpec, pop: Population) -> tuple[int | None, float, tuple[int, ...]]:
    """QPopulation's current_decay, alpha_syn and extra_current_decays."""
    decays = _current_decays(spec, pop)
    return (decays[0] if decays else None), pop.alpha_syn, decays[1:]


def _membrane_bias_gain(spec: NeuronSpec, pop: Population) -> float:
    """Factor that turns the float bias (added to the current, before its filter) into a
    bias added to the membrane: the filter's steady-state gain, 1/(1 - alpha_syn), divided by
    the current gain (the membrane bias does not pass the register); exact without a current."""
    if spec.bias_target != "membrane":
        return 1.0
    if pop.alpha_syn >= 1.0:
        if np.any(pop.bias):
            raise QuantizationError(f"LIF {pop.name!r}: its bias feeds a current without leak (a ramp), which a membrane bias cannot "
                                    "reproduce; remove the bias or give the current a leak (alpha_syn < 1)")
        return 1.0  # no bias to convert
    return 1.0 / ((1.0 - pop.alpha_syn) * _current_gain(spec, pop.alpha_syn))


def _own_exponent(p: Projection, shared: int, units: np.ndarray, channels: int, spec: NeuronSpec) -> int:
    """A projection's own weight exponent: the smallest e in 0..shared at which its largest
    weight, ``units * |W|`` integer units per channel, still fits the weight range.

    ``shared`` is the exponent at which the population's strongest projection fills the
    range, so that projection keeps it and a weaker one gains ``shared - e`` bits.
    """
    reach = float((units * _weight_extent(p, channels)).max())
    if reach <= 0:
        return shared
    spare = math.floor(math.log2(spec.weight_max * 2.0**shared / reach))
    return max(spec.input_shift, shared - max(0, spare))


def _all_zeros(p: Projection, pop: Population, spec: NeuronSpec, source: InputPort | None, shared: bool = False) -> str:
    problem = f"layer {p.name!r} quantizes to all zeros on {spec.weight_bits}-bit weights: "
    if shared:
        return problem + ("it shares its weight memory's exponent with a projection that needs far larger weights; "
                          "rescale the layers so that the projections stored in one weight memory have similar weights")
    if source is not None and source.encoding == "dense":
        peak = (2 ** (DENSE_INPUT_BITS - 1) - 1) / 2.0**source.scale_exponent
        return problem + (f"its real-valued input {source.name!r} reaches about {10.0 ** round(math.log10(peak)):.0e} on the calibration frames, which makes the "
                          f"membrane of {pop.name!r} too coarse for its weights; check that input's values and units (--input)")
    if spec.weight_exponent == "projection":
        return problem + (f"its weights stay below half an integer membrane unit of {pop.name!r} even at weight exponent 0 "
                          "(the membrane scale is bounded by the threshold, the bias and the calibrated peak); "
                          "rescale the layers or use a target with wider state_bits")
    return problem + (f"its weights are below 1/{spec.weight_max} of the largest weight into {pop.name!r}, which shares its weight "
                      'exponent; rescale the layers, use wider weights or a target with neuron.weight_exponent = "projection"')


def _or_neurons(pop: Population, projections: list[Projection], spec: NeuronSpec) -> tuple[QPopulation, list[Projection]]:
    """A max pool on binary spikes as OR neurons: the smallest threshold, the smallest weight
    whose one spike (times 2**input_shift) reaches it (under ">": passes it), and the
    strongest leak. The membrane is 0 after every step (no input, or a spike and its reset),
    so a leak that keeps a little (decay_min > 0) still forgets everything."""
    if spec.max_spikes_per_step != 1:
        raise QuantizationError(f"max pool {pop.name!r}: OR neurons compute a max only for binary spikes; this target emits up to "
                                f"{spec.max_spikes_per_step} spikes per step, use SumPool2d or a target with one spike per step")
    full_leak = {"multiplicative": spec.decay_min, "shift": 0, "linear": spec.state_max}
    if spec.decay not in full_leak:
        raise QuantizationError(f"max pool {pop.name!r}: OR neurons need a leak that clears the membrane each step; this target has no leak")
    theta = spec.threshold_step
    unit = max(1, -(-(theta + (spec.threshold_compare == ">")) // 2**spec.input_shift))
    shape = pop.shape
    qpop = QPopulation(pop.name, shape, "pool", full_leak[spec.decay], np.full(shape, theta, np.int64), np.zeros(shape, np.int64), np.ones(shape), 0.0, 1.0,
                       *_current_fields(spec, pop))
    return qpop, [p.with_weight(np.full_like(p.weight, unit), 0) for p in projections]


def _fan_in(p: Projection) -> int:
    if p.op == "linear":
        return p.weight.shape[1]
    kernel = int(np.prod(p.kernel_size))
    return kernel * (p.weight.shape[1] if p.op == "conv2d" else 1)


def _check_exact_accumulation(name: str, projections: list[Projection], spec: NeuronSpec) -> None:
    """Both implementations accumulate synaptic input in float64 and int64: it must stay exact."""
    bound = sum(_fan_in(p) for p in projections) * max(abs(spec.weight_min), spec.weight_max) * spec.max_spikes_per_step
    if bound * 2 ** (spec.state_bits - spec.weight_bits + spec.input_shift) >= 2**53:
        raise QuantizationError(f"population {name!r}: its input could reach {bound:.3g} x 2^{spec.state_bits - spec.weight_bits + spec.input_shift}, beyond exact "
                                "float64 accumulation (2^53); use narrower weights or split the layer's fan-in")


def check_leaks(network: SpikingGraph, spec: NeuronSpec) -> None:
    """Refuse, before anything is calibrated, a layer whose leak the target cannot represent."""
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", QuantizationWarning)  # moved constants warn once, when quantize sets them
        for pop in network.populations.values():
            if pop.kind != "pool":
                _decay(spec, pop.alpha, pop.name)


def quantize(network: SpikingGraph, target: Target, calibration: Mapping[str, np.ndarray], float_run: FloatRun | None = None,
             shifts: Mapping[str, int] | None = None) -> QGraph:
    """Quantize ``network`` for ``target``, calibrating membrane scales on ``calibration`` inputs ``[T, B, ...]``;
    ``shifts`` gives projections (by name) the smallest stored weight exponent they may take (under
    ``weight_exponent = "memory"``, the exponent their weight memory shares, see
    :func:`snnmap.compilers.memory.shared_shifts`)."""
    spec = target.neuron
    network = retime(network, spec)
    _check_per_event(network, spec)
    _check_currents(network, spec)
    float_run = float_run or run_float(network, calibration, spec)
    ports = {name: _dense_port(port, np.asarray(calibration[name])) for name, port in network.inputs.items()}
    populations, projections = {}, []
    for name, pop in network.populations.items():
        qpop, qprojs = _quantize_population(pop, network.into(name), spec, float_run.peak_membrane[name], ports, shifts or {})
        populations[name] = qpop
        projections += qprojs
    order = {p.name: i for i, p in enumerate(network.projections)}
    projections.sort(key=lambda p: order[p.name])
    metadata = {**network.metadata, "dense_input_bits": DENSE_INPUT_BITS, "headroom": HEADROOM,
                "biased_layers": sorted(name for name, pop in network.populations.items() if np.any(pop.bias))}
    return QGraph(ports, populations, tuple(projections), network.outputs, spec, target.name, metadata)


def _relative_rmse(reference: np.ndarray, value: np.ndarray) -> float:
    """RMS(value - reference) / RMS(reference); 0 when both are 0, NaN when only the reference is."""
    scale, error = float(np.sqrt(np.mean(reference**2))), float(np.sqrt(np.mean((value - reference) ** 2)))
    if scale == 0:
        return 0.0 if error == 0 else math.nan
    return error / scale


def quantization_summary(network: SpikingGraph, qgraph: QGraph, inputs: Mapping[str, np.ndarray],
                         float_run: FloatRun | None = None, integer_run: IntegerRun | None = None) -> pd.DataFrame:
    """Float versus quantized on ``inputs``: per population the spike agreement, firing
    rates, saturated membranes, and the scales used; the output rows add the command MSE,
    readouts the relative RMS error of their dequantized membrane (v / M against V).

    ``silent`` marks a spiking population whose float and quantized spikes are both zero
    on every input frame: one warning names them all, and says so first when an output
    population is among them (the agreement and command MSE of a silent network say nothing)."""
    float_run = float_run or run_float(network, inputs, qgraph.spec)
    integer_run = integer_run or run_reference(qgraph, inputs)
    outputs = set(qgraph.outputs.values())
    rows = []
    for name, qpop in qgraph.populations.items():
        f, q = float_run.spikes[name], integer_run.spikes[name]
        exponents = {p.shift for p in qgraph.into(name)}
        rows.append({
            "population": name,
            "kind": qpop.kind,
            "neurons": qpop.size,
            "silent": qpop.kind != "readout" and not f.any() and not q.any(),
            **({"spike_agreement": None, "float_rate": None, "quantized_rate": None} if qpop.kind == "readout" else
               {"spike_agreement": float((f == q).mean()), "float_rate": float(f.mean()), "quantized_rate": float(q.mean())}),
            "saturated": integer_run.saturated[name],
            "membrane_scale_min": float(qpop.scale.min()),
            "membrane_scale_max": float(qpop.scale.max()),
            "weight_shift": ",".join(map(str, sorted(exponents))),
            "decay": qpop.decay,
            "threshold_max": int(qpop.threshold.max()),
            "command_mse": float(np.mean(((2.0 * f - 1.0) - (2.0 * q - 1.0)) ** 2)) if name in outputs and qpop.kind != "readout" else None,
            "readout_rel_rmse": _relative_rmse(float_run.readout[name], integer_run.readout[name] / qpop.scale) if qpop.kind == "readout" else None,
        })
    table = pd.DataFrame(rows)
    for row in table.itertuples():
        if row.saturated:
            warnings.warn(f"population {row.population!r}: {row.saturated} membrane or current values hit the state bounds on the calibration inputs", QuantizationWarning, stacklevel=2)
    silent = list(table.loc[table["silent"], "population"])
    if silent:
        dead = [n for n in silent if n in outputs]
        head = (f"the network is (nearly) silent: its output {', '.join(dead)} never fires, so spike agreement 1 and command MSE 0 mean nothing; "
                if dead else "")
        warnings.warn(f"{head}{len(silent)} of {int((table['kind'] != 'readout').sum())} spiking layers fire no spike on any calibration frame, "
                      f"float or quantized: {', '.join(silent)}; train the model, or calibrate on inputs that make it fire "
                      "(recorded frames of its task)", QuantizationWarning, stacklevel=2)
    return table
