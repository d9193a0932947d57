"""The simulator as it was before its compiled kernels: numpy over all events (np.repeat to
expand CSR rows, np.bincount to accumulate) and the numpy neuron update. Frozen here as the
oracle that tests/test_sim_kernels.py holds the kernel engine to, counters and latency included;
not used by snnmap itself."""

from __future__ import annotations

from collections.abc import Mapping

import numpy as np

from snnmap.compilers.program import Program
from snnmap.encoding import check_inputs, quantize_input
from snnmap.hw_models.neuron import NeuronSpec
from snnmap.sim.engine import COUNTERS, Trace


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




def _expand(indptr: np.ndarray, rows: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Entry indices of CSR ``rows`` (concatenated) and each row's entry count."""
    starts, lengths = indptr[rows], indptr[rows + 1] - indptr[rows]
    return np.arange(int(lengths.sum())) + np.repeat(starts - (np.cumsum(lengths) - lengths), lengths), lengths


class _Machine:
    def __init__(self, program: Program, batch: int):
        self.p, self.batch = program, batch
        self.acc = np.zeros(batch * program.neurons)  # synaptic input per neuron, kept across steps for recurrent synapses
        t = program.target
        spec = t.neuron
        # synaptic delay 1: population spikes accumulate for the next step; per-event saturation replays them in order
        self.acc_next = np.zeros_like(self.acc) if spec.synaptic_delay else self.acc
        self.per_event = spec.accumulation == "saturate_per_event"
        self.events_now: list[tuple[np.ndarray, np.ndarray, np.ndarray]] = []  # (sample, source, count) due this step
        self.events_next: list[tuple[np.ndarray, np.ndarray, np.ndarray]] = []  # ... due in the next step
        outputs = set(program.outputs.values())
        self.caps = {pop.name: spec.spike_cap(pop.name in outputs) for pop in program.populations}
        self.cores = program.cores
        self.weight = np.ldexp(program.synapse_weight.astype(np.float64), program.synapse_shift)  # what each synapse delivers: w * 2**e
        # per route entry: the sending core (host for inputs), hops, and the per-hop latency
        route_source = np.repeat(np.arange(program.sources), np.diff(program.route_indptr))
        host = np.zeros(1, np.int32)
        source_core = np.where(route_source < program.neurons, program.core_of[np.minimum(route_source, program.neurons - 1)], -1)
        src_col = np.where(source_core >= 0, program.core_col[np.maximum(source_core, 0)], host)
        src_row = np.where(source_core >= 0, program.core_row[np.maximum(source_core, 0)], host)
        self.route_sender = source_core
        self.route_use = np.zeros(program.route_core.size, np.int64)
        self.hops_ew = np.abs(program.core_col[program.route_core] - src_col)
        self.hops_ns = np.abs(program.core_row[program.route_core] - src_row)
        self.route_ns = self.hops_ew * t.timing.hop_east_west_ns + self.hops_ns * t.timing.hop_north_south_ns
        self.ns = {"sop": t.timing.synaptic_op_ns, "update": t.timing.neuron_update_ns, "packet": t.timing.spike_packet_ns}
        tiles = np.unique(np.stack([program.core_row, program.core_col]), axis=1).shape[1]
        self.barrier_ns = t.timing.barrier_ns(tiles)
        # per population: each neuron's (sample, core) slot, and its neurons per core
        self.slots, self.per_core = {}, {}
        for pop in program.populations:
            core = program.core_of[pop.offset:pop.offset + pop.size]
            self.slots[pop.name] = np.arange(batch)[:, None] * self.cores + core[None, :]
            self.per_core[pop.name] = np.bincount(core, minlength=self.cores)[None, :]
        self.dense_macs = []
        for d in program.dense:
            pop = program.population(d.population)
            rows = program.core_of[pop.offset:pop.offset + d.weight.shape[0]]
            self.dense_macs.append(np.bincount(rows, minlength=self.cores) * d.weight.shape[1])

    def step(self, t: int, spike_inputs: dict[str, np.ndarray], dense_inputs: dict[str, np.ndarray], state: dict, out):
        p, B, N, cores = self.p, self.batch, self.p.neurons, self.cores
        waves = len(p.populations) + 1
        work = np.zeros((waves, B, cores))  # busy ns per wave, sample and core
        route_ns = np.zeros((waves, B))
        counters = {name: np.zeros((B, cores)) for name in COUNTERS}
        acc = self.acc
        used: list[np.ndarray] = []  # route entries that carried a packet this step

        def deliver(wave: int, batch_index: np.ndarray, source: np.ndarray, count: np.ndarray) -> None:
            if source.size == 0:
                return
            into = acc if wave == 0 else self.acc_next  # inputs arrive in their own step, population spikes after the delay
            if self.per_event:
                (self.events_now if wave == 0 else self.events_next).append((batch_index, source, count))
            else:
                single = bool(np.all(count == 1))
                synapse, lengths = _expand(p.synapse_indptr, source)
                weights = self.weight[synapse] if single else self.weight[synapse] * np.repeat(count, lengths)
                targets = p.synapse_target[synapse] if B == 1 else p.synapse_target[synapse] + np.repeat(batch_index * N, lengths)
                np.add(into, np.bincount(targets, weights=weights, minlength=B * N), out=into)
            route, lengths = _expand(p.route_indptr, source)
            b, c, k = np.repeat(batch_index, lengths), p.route_core[route], np.repeat(count, lengths)
            slot = b * cores + c
            sops = np.bincount(slot, weights=p.route_synapses[route] * k, minlength=B * cores).reshape(B, cores)
            counters["sops"] += sops
            counters["sops_nonzero"] += np.bincount(slot, weights=p.route_nonzero[route] * k, minlength=B * cores).reshape(B, cores)
            sender = self.route_sender[route]
            from_core = sender >= 0
            # packets (and their hops) are charged to the sending core; the host's to the receiving core
            charge = np.where(from_core, b * cores + np.maximum(sender, 0), slot)
            packets = np.bincount(charge, minlength=B * cores).reshape(B, cores)
            counters["packets"] += packets
            counters["hops_ew"] += np.bincount(charge, weights=self.hops_ew[route], minlength=B * cores).reshape(B, cores)
            counters["hops_ns"] += np.bincount(charge, weights=self.hops_ns[route], minlength=B * cores).reshape(B, cores)
            used.append(route)
            work[wave] += sops * self.ns["sop"] + packets * self.ns["packet"]
            if B == 1:
                route_ns[wave, 0] = max(route_ns[wave, 0], self.route_ns[route].max(initial=0.0))
            else:
                np.maximum.at(route_ns[wave], b, self.route_ns[route])

        for name, spikes in spike_inputs.items():
            counts = spikes.reshape(B, -1)
            b, local = np.nonzero(counts)
            deliver(0, b, local + p.input_offsets[name], counts[b, local])
        dense_current = np.zeros((B, N), np.int64)
        for d, macs in zip(p.dense, self.dense_macs):
            x = dense_inputs[d.input].reshape(B, -1)
            x = x if d.src_index is None else x[:, d.src_index]
            product = x @ d.weight.T
            offset = p.population(d.population).offset
            shifted = product << d.shift if d.shift >= 0 else product >> -d.shift
            dense_current[:, offset:offset + d.weight.shape[0]] += shifted
            counters["macs"] += macs
            work[0] += macs * self.ns["sop"]
        acc_view = acc.reshape(B, N)
        spec = p.target.neuron
        for wave, pop in enumerate(p.populations, start=1):
            lo, hi = pop.offset, pop.offset + pop.size
            synaptic = np.rint(acc_view[:, lo:hi]).astype(np.int64)
            acc_view[:, lo:hi] = 0  # a population's spikes onto itself (recurrent) now accumulate for the next step
            bias = p.bias[lo:hi]
            input_bias, membrane_bias = (bias, 0) if spec.bias_target == "input" else (0, bias)
            current = drive(spec, synaptic + dense_current[:, lo:hi], input_bias)
            if self.per_event:
                current = state[pop.name, "current"] = self._replay_events(pop, state[pop.name, "current"])
            elif pop.current_decay is not None:
                current = state[pop.name, "current"] = current_step(spec, pop.current_decay, state[pop.name, "current"], current)
            v_before = state[pop.name]
            if pop.kind == "readout":  # no fire, no reset: the membrane is the output
                v = membrane_step(spec, pop.decay, v_before, current, membrane_bias)
                spikes = np.zeros_like(v)
                out.readout[pop.name][t] = v.reshape(B, *pop.shape)
            else:
                v, spikes = neuron_step(spec, pop.decay, p.threshold[lo:hi], v_before, current, membrane_bias, self.caps[pop.name])
            state[pop.name] = v
            out.spikes[pop.name][t] = spikes.reshape(B, *pop.shape)
            active = (current != 0) | (v_before != 0)
            slot_active = np.bincount(self.slots[pop.name][active], minlength=B * cores).reshape(B, cores)
            per_core = self.per_core[pop.name]
            counters["updates_active"] += slot_active
            counters["updates_inactive"] += per_core - slot_active
            work[wave] += per_core * self.ns["update"]
            b, local = np.nonzero(spikes)
            deliver(wave, b, local + lo, spikes[b, local])
        if used:
            self.route_use += np.bincount(np.concatenate(used), minlength=self.route_use.size)
        if self.acc_next is not acc:  # the delayed spikes become the next step's input
            self.acc, self.acc_next = self.acc_next, acc
        self.events_now, self.events_next = self.events_next, []
        counters["cycles"] = p.target.timing.cycles(1.0) * (work.sum(axis=0))
        for name in COUNTERS:
            out.counters[name][t] = counters[name]
        if p.target.neuron.synaptic_delay:  # pipelined: every layer works on the last step's spikes at once
            latency_ns = work.sum(axis=0).max(axis=1) + route_ns.max(axis=0) + self.barrier_ns
        else:
            latency_ns = work.max(axis=2).sum(axis=0) + route_ns.sum(axis=0) + self.barrier_ns
        out.latency_cycles[t] = p.target.timing.cycles(1.0) * latency_ns


    def _replay_events(self, pop, i: np.ndarray) -> np.ndarray:
        """A population's current register under per-event saturation: this step's input
        events, then last step's population spikes, one source neuron at a time in the
        spec's order (inputs, whose source ids follow the neurons', first), bounded after each."""
        p, spec, lo, hi = self.p, self.p.target.neuron, pop.offset, pop.offset + pop.size
        x = current_start(spec, pop.current_decay, i)
        if self.events_now:  # the last step's population spikes, then this step's inputs (wave 0)
            b, source, count = (np.concatenate(parts) for parts in zip(*self.events_now))
            order = np.lexsort((b, source, source < p.neurons))  # inputs (ids >= neurons) first, then by source id
            for sample, src, c in zip(b[order], source[order], count[order]):
                row = slice(p.synapse_indptr[src], p.synapse_indptr[src + 1])
                targets = p.synapse_target[row]
                mine = (targets >= lo) & (targets < hi)
                if not mine.any():
                    continue
                delta = np.zeros(pop.size, np.int64)
                np.add.at(delta, targets[mine] - lo, np.rint(self.weight[row][mine]).astype(np.int64) * int(c))
                touched = np.unique(targets[mine] - lo)
                x[sample, touched] = bound_current(spec, x[sample, touched] + delta[touched])
        return current_finish(spec, pop.current_decay, x)


def simulate(program: Program, inputs: Mapping[str, np.ndarray]) -> Trace:
    """Run ``program`` from zero state on ``inputs`` ``{name: [T, B, *shape]}`` (dense inputs real-valued)."""
    ports = {port.name: port for port in program.inputs}
    max_events = program.target.neuron.max_input_events
    steps, batch = check_inputs(ports, inputs, max_events)
    quantized = {name: quantize_input(port, np.asarray(inputs[name]), max_events) for name, port in ports.items()}
    machine = _Machine(program, batch)
    out = Trace(
        spikes={pop.name: np.zeros((steps, batch, *pop.shape), program.target.neuron.spike_dtype) for pop in program.populations},
        membrane={},
        counters={name: np.zeros((steps, batch, program.cores)) for name in COUNTERS},
        latency_cycles=np.zeros((steps, batch)),
        core_packets=np.zeros((program.cores + 1, program.cores), np.int64),
        readout={pop.name: np.zeros((steps, batch, *pop.shape), np.int64) for pop in program.populations if pop.kind == "readout"},
    )
    state = {pop.name: np.zeros((batch, pop.size), np.int64) for pop in program.populations}
    state.update({(pop.name, "current"): np.zeros((batch, pop.size), np.int64) for pop in program.populations if pop.current_decay is not None})
    for t in range(steps):
        spike_inputs = {n: quantized[n][t] for n, port in ports.items() if port.encoding == "spikes"}
        dense_inputs = {n: quantized[n][t] for n, port in ports.items() if port.encoding == "dense"}
        machine.step(t, spike_inputs, dense_inputs, state, out)
    out.membrane.update({pop.name: state[pop.name].reshape(batch, *pop.shape) for pop in program.populations})
    out.current.update({pop.name: state[pop.name, "current"].reshape(batch, *pop.shape) for pop in program.populations if pop.current_decay is not None})
    sender = np.where(machine.route_sender >= 0, machine.route_sender, program.cores)
    np.add.at(out.core_packets, (sender, program.route_core), machine.route_use)
    return out
