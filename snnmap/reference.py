"""PyTorch references over a SpikingGraph (float) or a QGraph (integer), dense per layer.

Both evaluate the network layer by layer, vectorised over batch and time (a network with
feedback from a later layer step by step instead, see :func:`_evaluate`): every
projection is one torch op (linear, conv2d, or a sum pool) on the source's spikes of
all steps and samples at once, in float64 — exact for the integer path, whose values stay far below
2**53. The integer neuron update implements the NeuronSpec docstring
(``snnmap.hw_models.neuron``) with int64 tensors; the event simulator implements the
same text separately, and ``snnmap verify`` compares the two.
"""

from __future__ import annotations

from collections.abc import Mapping
import dataclasses
from dataclasses import dataclass

import numpy as np
import torch
import torch.nn.functional as F

from snnmap.compilers.qgraph import Projection, QGraph, SpikingGraph
from snnmap.encoding import check_inputs, quantize_input
from snnmap.errors import SnnmapError
from snnmap.hw_models.neuron import NeuronSpec


def apply_projection(p: Projection, x: torch.Tensor, dst_shape: tuple[int, ...]) -> torch.Tensor:
    """The projection's contribution ``[B, *dst_shape]`` from source values ``x`` ``[B, *src_shape]`` (float64)."""
    batch = x.shape[0]
    index = None if p.src_index is None else torch.from_numpy(p.src_index)
    weight = torch.from_numpy(np.asarray(p.weight, np.float64))
    if p.op == "linear":
        flat = x.reshape(batch, -1)
        flat = flat if index is None else flat[:, index]
        return (flat @ weight.T).reshape(batch, *dst_shape)
    x = x if index is None else x[:, index]
    if p.op == "conv2d":
        x = x if p.crop is None else x[..., :p.crop[0], :p.crop[1]]
        return F.conv2d(x, weight, None, p.stride, p.padding, p.dilation, p.groups)
    return F.avg_pool2d(x, p.kernel_size, p.stride, p.padding, divisor_override=1) * weight


@dataclass(frozen=True)
class FloatRun:
    """Float spikes ``[T, B, *shape]`` per population, the largest |V| per output channel,
    and the membranes ``[T, B, *shape]`` of readout populations (their output)."""

    spikes: dict[str, np.ndarray]
    peak_membrane: dict[str, np.ndarray]
    readout: dict[str, np.ndarray] = dataclasses.field(default_factory=dict)


def _delayed(x: torch.Tensor) -> torch.Tensor:
    """``x [T, ...]`` one step later: step t holds step t-1, step 0 zeros."""
    return torch.cat([torch.zeros_like(x[:1]), x[:-1]])


def _into_current(p: Projection, part: torch.Tensor, currents: int) -> torch.Tensor:
    """A projection's contribution ``[N, *shape]`` as the drive of a population with ``currents``
    synaptic currents: itself for one, else ``[N, currents, *shape]``, zero but at ``p.current``."""
    if currents == 1:
        return part
    out = torch.zeros(part.shape[0], currents, *part.shape[1:], dtype=part.dtype)
    out[:, p.current] = part
    return out


def _layer_current(network: SpikingGraph | QGraph, name: str, values: Mapping[str, torch.Tensor], contribution) -> torch.Tensor:
    """Input current ``[T, B, *shape]`` of population ``name`` from its sources evaluated
    before it, for every step at once (a delayed projection reads its source one step late);
    its recurrent projections onto itself are left to :func:`_recurrent`. A population with
    several synaptic currents gets ``[T, B, currents, *shape]``, one drive per current."""
    pop = network.populations[name]
    steps, batch = next(iter(values.values())).shape[:2]
    total = None
    for p in network.into(name):
        if p.src == name:
            continue
        source = _delayed(values[p.src]) if p.delay else values[p.src]
        part = _into_current(p, contribution(p, source.reshape(steps * batch, *network.source_shape(p.src)), pop.shape), pop.currents)
        total = part if total is None else total + part
    return total.reshape(steps, batch, *total.shape[1:])


def _recurrent(network: SpikingGraph | QGraph, name: str, contribution):
    """``previous spikes [B, *shape] -> their current into the next step`` for a population's
    recurrent projections onto itself, or None without any."""
    pop = network.populations[name]
    loops = [p for p in network.into(name) if p.src == name]
    if not loops:
        return None
    return lambda spikes: sum(_into_current(p, contribution(p, spikes, pop.shape), pop.currents) for p in loops)


def _has_feedback(network: SpikingGraph | QGraph) -> bool:
    """Whether a projection reads a population that is evaluated after its destination."""
    order = {name: i for i, name in enumerate(network.populations)}
    return any(p.src in order and order[p.src] > order[p.dst] for p in network.projections)


def _evaluate(network: SpikingGraph | QGraph, values: dict[str, torch.Tensor], contribution, neurons) -> None:
    """Run every population; ``values[name]`` receives its spikes ``[T, B, *shape]`` (float64).

    ``neurons(name, pop)`` returns the layer's update, ``drive [B, *shape] -> spikes``,
    called once per step in order. Layer-major (each projection one op over all steps) when
    no projection feeds back from a later population; otherwise step-major, each
    projection per step on its source's spikes of this step (delay 0) or the last (delay 1).
    """
    steps, batch = next(iter(values.values())).shape[:2]
    if not _has_feedback(network):
        for name, pop in network.populations.items():
            update, recurrent = neurons(name, pop), _recurrent(network, name, contribution)
            current = _layer_current(network, name, values, contribution)
            spikes = torch.empty(steps, batch, *pop.shape, dtype=torch.float64)
            for t in range(steps):
                spikes[t] = update(current[t] if recurrent is None or t == 0 else current[t] + recurrent(spikes[t - 1]))
            values[name] = spikes
        return
    updates = {name: neurons(name, pop) for name, pop in network.populations.items()}
    for name, pop in network.populations.items():
        values[name] = torch.zeros(steps, batch, *pop.shape, dtype=torch.float64)
    for t in range(steps):
        for name, pop in network.populations.items():
            parts = [_into_current(p, contribution(p, values[p.src][t - p.delay].reshape(batch, *network.source_shape(p.src)), pop.shape), pop.currents)
                     for p in network.into(name) if t >= p.delay]
            drive_shape = (pop.currents,) * (pop.currents > 1) + pop.shape
            values[name][t] = updates[name](sum(parts) if parts else torch.zeros(batch, *drive_shape, dtype=torch.float64))


def run_float(network: SpikingGraph, inputs: Mapping[str, np.ndarray], spec: NeuronSpec | None = None) -> FloatRun:
    """Run the lowered float network: ``I = alpha_syn*I + J + bias``, ``V = alpha*V + gain*I``,
    spike ``V >= theta``, reset V to 0. The peak per channel covers V and, for a CUBA layer,
    ``gain*I`` (the current register holds the same units).

    With a target's ``spec``, neurons fire as the target's do: under reset = "subtract" a
    neuron emits ``k = min(cap, floor(V / theta))`` spikes and keeps ``V - k theta``, with the
    target's spike cap (its output cap for the layers that drive an output; an OR neuron of a
    max pool stays binary), so calibration sees the spike counts the chip will produce."""
    check_inputs(network.inputs, inputs, max_events=None)
    values = {k: torch.as_tensor(np.asarray(v, np.float64)) for k, v in inputs.items()}
    peak, readout = {}, {}
    outputs = set(network.outputs.values())

    def neurons(name, pop):
        gain, threshold, bias = (torch.from_numpy(a) for a in (pop.gain, pop.v_threshold, pop.bias))
        cap = 1 if spec is None or pop.kind == "pool" else spec.spike_cap(name in outputs)
        subtract = spec is not None and spec.reset == "subtract" and pop.kind == "lif"  # a readout never fires (threshold +inf)
        state = {"v": 0.0, "i": 0.0}
        peak[name] = np.zeros(pop.shape[0])
        channel_max = lambda x: x.abs().transpose(0, 1).reshape(pop.shape[0], -1).amax(dim=1).numpy()  # noqa: E731

        alphas = torch.tensor(pop.current_alphas, dtype=torch.float64).reshape(-1, *(1,) * len(pop.shape))

        def update(drive):
            if pop.currents > 1:  # drive [B, currents, *shape]: each current decays on its own, the bias joins current 0
                drive = drive.clone()
                drive[:, 0] += bias
                i = state["i"] = alphas * state["i"] + drive
                peak[name] = np.maximum(peak[name], channel_max(gain * i.abs().amax(dim=1)))
                i = i.sum(dim=1)
            else:
                drive = drive + bias
                i = state["i"] = pop.alpha_syn * state["i"] + drive if pop.alpha_syn else drive
                if pop.alpha_syn:
                    peak[name] = np.maximum(peak[name], channel_max(gain * i))
            v = pop.alpha * state["v"] + gain * i
            peak[name] = np.maximum(peak[name], channel_max(v))
            if subtract:
                spikes = torch.where(v >= threshold, torch.clamp(torch.floor(v / threshold), 0, cap), 0.0)
                state["v"] = v - spikes * threshold
            else:
                spikes = (v >= threshold).to(torch.float64)
                state["v"] = v * (1.0 - spikes)
            if pop.kind == "readout":
                readout.setdefault(name, []).append(v)
            return spikes
        return update

    with torch.no_grad():
        _evaluate(network, values, apply_projection, neurons)
    dtype = np.uint8 if spec is None else spec.spike_dtype
    return FloatRun({n: values[n].numpy().astype(dtype) for n in network.populations}, peak,
                    {n: torch.stack(r).numpy() for n, r in readout.items()})


def integer_step(spec: NeuronSpec, decay: int, threshold: torch.Tensor, v: torch.Tensor, current: torch.Tensor,
                 bias: torch.Tensor | int = 0, cap: int | None = None) -> tuple[torch.Tensor, torch.Tensor]:
    """One timestep of the NeuronSpec update on int64 tensors; ``current`` holds an input bias,
    ``bias`` is the membrane bias (bias_target = "membrane"). Returns the membrane and the spike counts."""
    v, count, _ = integer_update(spec, decay, threshold, v, current, bias, cap)
    return v, count


def integer_leak(spec: NeuronSpec, decay: int, x: torch.Tensor) -> torch.Tensor:
    """Step 2 of the NeuronSpec (the leak) on int64 tensors; ``decay`` an int, or an int64 tensor
    that broadcasts to ``x`` (one constant per current register)."""
    rounding = "trunc" if spec.rounding == "toward_zero" else "floor"
    match spec.decay:
        case "multiplicative":
            return torch.div(x * decay, spec.decay_one, rounding_mode=rounding)
        case "shift":
            step = torch.div(x, 2**decay, rounding_mode=rounding)
            return x - torch.where((step == 0) & (x != 0), torch.sign(x), step)
        case "linear":
            return x - torch.sign(x) * torch.clamp(x.abs(), max=decay)
    return x


def _integer_wrap(spec: NeuronSpec, u: torch.Tensor, lo: int | None = None) -> torch.Tensor:
    """u modulo 2**state_bits into [lo, lo + 2**state_bits); by default two's complement (the per-term leak register)."""
    lo = -(2 ** (spec.state_bits - 1)) if lo is None else lo
    return torch.remainder(u - lo, 2**spec.state_bits) + lo


def _bounded(u: torch.Tensor, spec: NeuronSpec, mode: str, lo: int, hi: int) -> tuple[torch.Tensor, torch.Tensor]:
    outside = (u > hi) | (u < lo)
    if mode == "saturate":
        return torch.clamp(u, lo, hi), outside
    return _integer_wrap(spec, u, lo), outside


def integer_bound(spec: NeuronSpec, u: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
    """Step 3's saturation or wrap into the membrane range; also returns where ``u`` left it."""
    return _bounded(u, spec, spec.overflow, spec.state_min, spec.state_max)


def integer_bound_current(spec: NeuronSpec, u: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
    """Step 1b's saturation or wrap into the current's range; also returns where ``u`` left it."""
    return _bounded(u, spec, spec.current_mode, spec.current_min, spec.current_max)


def integer_drive(spec: NeuronSpec, synaptic: torch.Tensor, input_bias: torch.Tensor | int = 0) -> torch.Tensor:
    """Step 1's J on int64 tensors: the synaptic sum times 2**input_shift, plus the input bias."""
    return synaptic * 2**spec.input_shift + input_bias


def integer_current(spec: NeuronSpec, current_decay: int, i: torch.Tensor, current: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
    """Step 1b, the CUBA synaptic current, ``bound(leak(i) + J)`` or ``leak(bound(i + J))``, and where it left the range."""
    if spec.current_update == "add_then_leak":
        added, outside = integer_bound_current(spec, i + current)
        return integer_leak(spec, current_decay, added), outside
    return integer_bound_current(spec, integer_leak(spec, current_decay, i) + current)


def integer_membrane(spec: NeuronSpec, decay: int, v: torch.Tensor, current: torch.Tensor, bias: torch.Tensor | int = 0) -> tuple[torch.Tensor, torch.Tensor]:
    """Steps 2 and 3: the integrated membrane, and where a sum left the state range."""
    leaked = integer_leak(spec, decay, v)
    if spec.membrane_saturation == "once":
        return integer_bound(spec, leaked + current + bias)
    step, first = integer_bound(spec, _integer_wrap(spec, leaked - v) + current)
    step, second = integer_bound(spec, step + bias)
    v, third = integer_bound(spec, v + step)
    return v, first | second | third


def integer_update(spec: NeuronSpec, decay: int, threshold: torch.Tensor, v: torch.Tensor, current: torch.Tensor,
                   bias: torch.Tensor | int = 0, cap: int | None = None) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
    """:func:`integer_step` that also returns where a sum of step 3 left the state range (saturated or wrapped)."""
    cap = spec.max_spikes_per_step if cap is None else cap
    u, outside = integer_membrane(spec, decay, v, current, bias)
    strict = spec.threshold_compare == ">"
    fires = u > threshold if strict else u >= threshold
    if cap == 1:
        count = fires.to(torch.int64)
    else:
        count = torch.where(fires, torch.clamp(torch.div(u - int(strict), threshold, rounding_mode="floor"), max=cap), 0)
    if spec.reset == "zero":
        return torch.where(count > 0, torch.zeros_like(u), u), count, outside
    return u - count * threshold, count, outside


@dataclass(frozen=True)
class IntegerRun:
    """Integer reference results: spike counts ``[T, B, *shape]`` per population, final membranes ``[B, *shape]``,
    and every step's membrane of the readout populations (which never fire)."""

    spikes: dict[str, np.ndarray]
    membrane: dict[str, np.ndarray]
    saturated: dict[str, int]  # neuron-steps whose membrane or current left the state range (clipped or wrapped), per population
    readout: dict[str, np.ndarray] = dataclasses.field(default_factory=dict)  # readout membranes [T, B, *shape], int64
    current: dict[str, np.ndarray] = dataclasses.field(default_factory=dict)  # final synaptic currents [B, *shape] of CUBA layers ([B, currents, *shape] with several)


def projection_current(p: Projection, x: torch.Tensor, dst_shape: tuple[int, ...]) -> torch.Tensor:
    """Exact int64 contribution of an integer projection, with its shift applied."""
    acc = torch.round(apply_projection(p, x, dst_shape)).to(torch.int64)
    return acc * 2**p.shift if p.shift >= 0 else torch.div(acc, 2**-p.shift, rounding_mode="floor")


def run_reference(network: QGraph, inputs: Mapping[str, np.ndarray]) -> IntegerRun:
    """Run the QGraph bit-exactly per its NeuronSpec from zero membranes, layer by layer
    (step by step under per-event saturation, see :func:`_evaluate_per_event`)."""
    check_inputs(network.inputs, inputs, network.spec.max_input_events)
    spec = network.spec
    per_event = spec.accumulation == "saturate_per_event"
    values = {k: torch.from_numpy(quantize_input(network.inputs[k], v, spec.max_input_events).astype(np.float64)) for k, v in inputs.items()}
    membrane, saturated, readout, currents = {}, {}, {}, {}
    outputs = set(network.outputs.values())

    def neurons(name, pop):
        threshold, bias = torch.from_numpy(pop.threshold), torch.from_numpy(pop.bias)
        input_bias, membrane_bias = (bias, 0) if spec.bias_target == "input" else (0, bias)
        cap = spec.spike_cap(name in outputs)
        saturated[name] = 0

        several = pop.currents > 1
        decays = torch.tensor(pop.current_decays, dtype=torch.int64).reshape(-1, *(1,) * len(pop.shape)) if several else pop.current_decay

        def update(drive):
            if several and not per_event:  # drive [B, currents, *shape]; the input bias joins current 0
                drive = integer_drive(spec, drive)
                drive[:, 0] += input_bias
            else:
                drive = integer_drive(spec, drive, input_bias)
            if pop.current_decay is not None and not per_event:  # per-event currents are built by _evaluate_per_event
                drive, clipped = integer_current(spec, decays, currents.get(name, torch.zeros_like(drive)), drive)
                currents[name], saturated[name] = drive, saturated[name] + int(clipped.sum())
                drive = drive.sum(dim=1) if several else drive
            v = membrane.get(name, torch.zeros_like(drive))
            if pop.kind == "readout":  # NeuronSpec: a readout skips fire and reset
                v, outside = integer_membrane(spec, pop.decay, v, drive, membrane_bias)
                counts = torch.zeros_like(v)
                readout.setdefault(name, []).append(v)
            else:
                v, counts, outside = integer_update(spec, pop.decay, threshold, v, drive, membrane_bias, cap)
            membrane[name], saturated[name] = v, saturated[name] + int(outside.sum())
            return counts.to(torch.float64)
        return update

    if per_event:
        _evaluate_per_event(network, values, neurons, currents, saturated)
    else:
        _evaluate(network, values, projection_current, neurons)
    final_currents = {n: _current_shape(network.populations[n], c).numpy() for n, c in currents.items()}
    return IntegerRun({n: values[n].numpy().astype(spec.spike_dtype) for n in network.populations}, {n: m.numpy() for n, m in membrane.items()},
                      saturated, {n: torch.stack(r).numpy() for n, r in readout.items()}, final_currents)


def _current_shape(pop, current: torch.Tensor) -> torch.Tensor:
    """Final currents as :class:`IntegerRun` holds them: ``[B, *shape]``, or ``[B, currents, *shape]``
    for a neuron with several."""
    return current.reshape(current.shape[0], *(pop.currents,) * (pop.currents > 1), *pop.shape)


def _source_columns(network: QGraph, name: str) -> tuple[list[tuple[str, int]], torch.Tensor]:
    """Every source neuron feeding population ``name`` in the NeuronSpec's per-event order
    (network inputs by port and channel, then populations by order and flat index) and its
    weights into each current register, ``[K, currents * size]`` int64 (current k's registers
    at ``k*size..``) with the projection's exponent applied (summed when two projections share
    a source neuron and a current)."""
    ranks = {src: i for i, src in enumerate([*network.inputs, *network.populations])}
    pop = network.populations[name]
    size = pop.size
    columns: dict[tuple[str, int], torch.Tensor] = {}
    for p in network.into(name):
        if p.op != "linear":
            raise SnnmapError(f"projection {p.name!r}: per-event saturation is defined for Linear projections only")
        flat = np.arange(p.weight.shape[1]) if p.src_index is None else p.src_index
        weight = torch.from_numpy(p.weight.astype(np.int64)) * 2**p.shift
        registers = slice(p.current * size, (p.current + 1) * size)
        for k, j in enumerate(flat.tolist()):
            column = columns.setdefault((p.src, j), torch.zeros(pop.currents * size, dtype=torch.int64))
            column[registers] += weight[:, k]
    keys = sorted(columns, key=lambda key: (ranks[key[0]], key[1]))
    return keys, torch.stack([columns[k] for k in keys]) if keys else torch.zeros(0, pop.currents * size, dtype=torch.int64)


def _evaluate_per_event(network: QGraph, values: dict[str, torch.Tensor], neurons, currents: dict, saturated: dict) -> None:
    """Step-major evaluation for accumulation = "saturate_per_event": each population's
    current register takes its sources' contributions one source neuron at a time in the
    spec's order, bounded after each, then ``neurons``' update runs on the finished current.
    Inputs count in the step they arrive, population spikes (all delayed) in the next."""
    spec = network.spec
    steps, batch = next(iter(values.values())).shape[:2]
    updates = {name: neurons(name, pop) for name, pop in network.populations.items()}
    sources = {name: _source_columns(network, name) for name in network.populations}
    for name, pop in network.populations.items():
        values[name] = torch.zeros(steps, batch, *pop.shape, dtype=torch.float64)
    decays = {name: torch.tensor(pop.current_decays, dtype=torch.int64).repeat_interleave(pop.size) for name, pop in network.populations.items()}
    for t in range(steps):
        for name, pop in network.populations.items():
            keys, weights = sources[name]
            decay = decays[name]  # per register
            i = currents.get(name, torch.zeros(batch, pop.currents * pop.size, dtype=torch.int64))
            x = i if spec.current_update == "add_then_leak" else integer_leak(spec, decay, i)
            for (src, j), weight in zip(keys, weights):
                step = t if src in network.inputs else t - 1
                if step < 0:
                    continue
                count = values[src][step].reshape(batch, -1)[:, j].to(torch.int64)
                if count.any():
                    x, outside = integer_bound_current(spec, x + count[:, None] * weight[None, :])
                    saturated[name] += int(outside.sum())
            currents[name] = integer_leak(spec, decay, x) if spec.current_update == "add_then_leak" else x
            values[name][t] = updates[name](currents[name].reshape(batch, pop.currents, *pop.shape).sum(dim=1))
