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
        return F.conv2d(x, weight, None, p.stride, p.padding, p.dilation, p.groups)
    return F.avg_pool2d(x, p.kernel_size, p.stride, p.padding, divisor_override=1) * weight


@dataclass(frozen=True)
class FloatRun:
    """Float spikes ``[T, B, *shape]`` per population, the largest |V| per output channel,
    and the membranes ``[T, B, *shape]`` of readout populations (their output)."""

    spikes: dict[str, np.ndarray]
    peak_membrane: dict[str, np.ndarray]
    readout: dict[str, np.ndarray] = dataclasses.field(default_factory=dict)


def _layer_current(network: SpikingGraph | QGraph, name: str, values: Mapping[str, torch.Tensor], contribution) -> torch.Tensor:
    """Same-step input current ``[T, B, *shape]`` of population ``name`` for every step at
    once (zero synaptic delay and a feed-forward order make layer-major evaluation exact)."""
    shape = network.populations[name].shape
    steps, batch = next(iter(values.values())).shape[:2]
    total = None
    for p in network.into(name):
        if p.delay:
            continue
        part = contribution(p, values[p.src].reshape(steps * batch, *network.source_shape(p.src)), shape)
        total = part if total is None else total + part
    return total.reshape(steps, batch, *shape)


def _recurrent(network: SpikingGraph | QGraph, name: str, contribution):
    """``previous spikes [B, *shape] -> their current into the next step`` for a population's
    recurrent projections onto itself, or None without any."""
    shape = network.populations[name].shape
    loops = [p for p in network.into(name) if p.delay]
    if not loops:
        return None
    return lambda spikes: sum(contribution(p, spikes, shape) for p in loops)


def _evaluate(network: SpikingGraph | QGraph, values: dict[str, torch.Tensor], contribution, neurons) -> None:
    """Run every population; ``values[name]`` receives its spikes ``[T, B, *shape]`` (float64).

    ``neurons(name, pop)`` returns the layer's update, ``drive [B, *shape] -> spikes``,
    called once per step in order. Layer-major (each projection one op over all steps) when
    no projection feeds back from a later population; otherwise step-major, each
    projection per step on its source's spikes of this step (delay 0) or the last (delay 1).
    """
    steps, batch = next(iter(values.values())).shape[:2]
    if not any(p.delay and p.src != p.dst for p in network.projections):
        for name, pop in network.populations.items():
            update, recurrent = neurons(name, pop), _recurrent(network, name, contribution)
            current = _layer_current(network, name, values, contribution)
            spikes = torch.empty(current.shape, dtype=torch.float64)
            for t in range(steps):
                spikes[t] = update(current[t] if recurrent is None or t == 0 else current[t] + recurrent(spikes[t - 1]))
            values[name] = spikes
        return
    updates = {name: neurons(name, pop) for name, pop in network.populations.items()}
    for name, pop in network.populations.items():
        values[name] = torch.zeros(steps, batch, *pop.shape, dtype=torch.float64)
    for t in range(steps):
        for name, pop in network.populations.items():
            parts = [contribution(p, values[p.src][t - p.delay].reshape(batch, *network.source_shape(p.src)), pop.shape)
                     for p in network.into(name) if t >= p.delay]
            values[name][t] = updates[name](sum(parts[1:], parts[0]))


def run_float(network: SpikingGraph, inputs: Mapping[str, np.ndarray]) -> FloatRun:
    """Run the lowered float network: ``I = alpha_syn*I + J + bias``, ``V = alpha*V + gain*I``,
    spike ``V >= theta``, reset V to 0. The peak per channel covers V and, for a CUBA layer,
    ``gain*I`` (the current register holds the same units)."""
    check_inputs(network.inputs, inputs)
    values = {k: torch.as_tensor(np.asarray(v, np.float64)) for k, v in inputs.items()}
    peak, readout = {}, {}

    def neurons(name, pop):
        gain, threshold, bias = (torch.from_numpy(a) for a in (pop.gain, pop.v_threshold, pop.bias))
        state = {"v": 0.0, "i": 0.0}
        peak[name] = np.zeros(pop.shape[0])
        channel_max = lambda x: x.abs().transpose(0, 1).reshape(pop.shape[0], -1).amax(dim=1).numpy()  # noqa: E731

        def update(drive):
            drive = drive + bias
            i = state["i"] = pop.alpha_syn * state["i"] + drive if pop.alpha_syn else drive
            if pop.alpha_syn:
                peak[name] = np.maximum(peak[name], channel_max(gain * i))
            v = pop.alpha * state["v"] + gain * i
            peak[name] = np.maximum(peak[name], channel_max(v))
            spikes = (v >= threshold).to(torch.float64)
            state["v"] = v * (1.0 - spikes)
            if pop.kind == "readout":
                readout.setdefault(name, []).append(v)
            return spikes
        return update

    with torch.no_grad():
        _evaluate(network, values, apply_projection, neurons)
    return FloatRun({n: values[n].numpy().astype(np.uint8) for n in network.populations}, peak,
                    {n: torch.stack(r).numpy() for n, r in readout.items()})


def integer_step(spec: NeuronSpec, decay: int, threshold: torch.Tensor, v: torch.Tensor, current: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
    """One timestep of the NeuronSpec update on int64 tensors; ``current`` already holds the bias.

    Returns the new membrane and the spike counts.
    """
    v, count, _ = integer_update(spec, decay, threshold, v, current)
    return v, count


def integer_leak(spec: NeuronSpec, decay: int, x: torch.Tensor) -> torch.Tensor:
    """Step 2 of the NeuronSpec (the leak) on int64 tensors."""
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


def integer_bound(spec: NeuronSpec, u: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
    """Step 3's saturation or wrap; also returns where ``u`` left the state range."""
    outside = (u > spec.state_max) | (u < spec.state_min)
    if spec.overflow == "saturate":
        return torch.clamp(u, spec.state_min, spec.state_max), outside
    return torch.remainder(u - spec.state_min, 2**spec.state_bits) + spec.state_min, outside


def integer_current(spec: NeuronSpec, current_decay: int, i: torch.Tensor, current: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
    """Step 1b, the CUBA synaptic current: ``bound(leak(i) + J)`` and where it left the range."""
    return integer_bound(spec, integer_leak(spec, current_decay, i) + current)


def integer_update(spec: NeuronSpec, decay: int, threshold: torch.Tensor, v: torch.Tensor, current: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
    """:func:`integer_step` that also returns where ``v' + J`` left the state range (saturated or wrapped)."""
    u, outside = integer_bound(spec, integer_leak(spec, decay, v) + current)
    strict = spec.threshold_compare == ">"
    fires = u > threshold if strict else u >= threshold
    if spec.max_spikes_per_step == 1:
        count = fires.to(torch.int64)
    else:
        count = torch.where(fires, torch.clamp(torch.div(u - int(strict), threshold, rounding_mode="floor"), max=spec.max_spikes_per_step), 0)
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
    current: dict[str, np.ndarray] = dataclasses.field(default_factory=dict)  # final synaptic currents [B, *shape] of CUBA layers


def projection_current(p: Projection, x: torch.Tensor, dst_shape: tuple[int, ...]) -> torch.Tensor:
    """Exact int64 contribution of an integer projection, with its shift applied."""
    acc = torch.round(apply_projection(p, x, dst_shape)).to(torch.int64)
    return acc * 2**p.shift if p.shift >= 0 else torch.div(acc, 2**-p.shift, rounding_mode="floor")


def run_reference(network: QGraph, inputs: Mapping[str, np.ndarray]) -> IntegerRun:
    """Run the QGraph bit-exactly per its NeuronSpec from zero membranes, layer by layer."""
    check_inputs(network.inputs, inputs)
    spec = network.spec
    values = {k: torch.from_numpy(quantize_input(network.inputs[k], v).astype(np.float64)) for k, v in inputs.items()}
    membrane, saturated, readout, currents = {}, {}, {}, {}

    def neurons(name, pop):
        threshold, bias = torch.from_numpy(pop.threshold), torch.from_numpy(pop.bias)
        saturated[name] = 0

        def update(drive):
            drive = drive + bias
            v = membrane.get(name, torch.zeros_like(drive))
            if pop.current_decay is not None:
                drive, clipped = integer_current(spec, pop.current_decay, currents.get(name, torch.zeros_like(drive)), drive)
                currents[name], saturated[name] = drive, saturated[name] + int(clipped.sum())
            if pop.kind == "readout":  # NeuronSpec: a readout skips fire and reset
                v, outside = integer_bound(spec, integer_leak(spec, pop.decay, v) + drive)
                counts = torch.zeros_like(v)
                readout.setdefault(name, []).append(v)
            else:
                v, counts, outside = integer_update(spec, pop.decay, threshold, v, drive)
            membrane[name], saturated[name] = v, saturated[name] + int(outside.sum())
            return counts.to(torch.float64)
        return update

    _evaluate(network, values, projection_current, neurons)
    return IntegerRun({n: values[n].numpy().astype(spec.spike_dtype) for n in network.populations}, {n: m.numpy() for n, m in membrane.items()},
                      saturated, {n: torch.stack(r).numpy() for n, r in readout.items()}, {n: c.numpy() for n, c in currents.items()})
