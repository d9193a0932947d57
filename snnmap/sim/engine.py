"""Cycle-level event simulator: runs a Program on input spike trains, per core and timestep.

A timestep runs in *waves*: wave 0 delivers the input spikes; wave k+1 updates the k-th
population on its cores, then routes the spikes it emits and delivers them through the
CSR synapse tables of the destination cores (synaptic delay 0: later populations see
them in the same step; delay 1: they accumulate for the next step). A population reads
and clears its accumulated input before it fires, so its spikes onto itself (recurrent
synapses) wait for the next step. Dense (real-valued) inputs are matrix products charged as MACs
on the cores of their target neurons. Every operation is counted per core and step; a
core's busy time in a wave is ``SOPs*t_sop + updates*t_update + packets*t_packet`` plus
``MACs*t_sop``, a wave lasts as long as its busiest core plus its longest route
(``hops_ew*t_ew + hops_ns*t_ns``), and a timestep is the sum of its waves plus the
mesh barrier. Under synaptic delay 1 the layers of a step do not wait for each other (each
works on the last step's spikes), so the step is pipelined: it lasts as long as the core
with the most work over all its waves, plus the longest route, plus the barrier. Input
spikes enter the mesh at tile (0, 0) of chip 0.

The loops over neurons and events are the numba kernels of :mod:`snnmap.sim.kernels`
(the neuron update, delivery with its per-core counters, and under per-event saturation,
``accumulation = "saturate_per_event"``, whose result depends on the order of the events,
each spiking source's row added in turn); Python runs once per population and step.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, field

import numpy as np

from snnmap.compilers.program import Program
from snnmap.encoding import check_inputs, quantize_input
from snnmap.sim import kernels

COUNTERS = ("sops", "sops_nonzero", "updates_active", "updates_inactive", "packets", "hops_ew", "hops_ns", "macs", "cycles")


@dataclass(frozen=True, eq=False)
class Trace:
    """What a run did: spikes ``[T, B, *shape]`` and final membranes ``[B, *shape]`` per
    population; counters ``[T, B, cores]`` (packets and hops by sending core; those of
    input packets from the host on their destination core); latency ``[T, B]`` in cycles;
    ``core_packets[i, j]`` packets from core i to j over the whole run (row ``cores`` is the host)."""

    spikes: dict[str, np.ndarray]
    membrane: dict[str, np.ndarray]
    counters: dict[str, np.ndarray]
    latency_cycles: np.ndarray
    core_packets: np.ndarray
    readout: dict[str, np.ndarray]  # every step's membrane ``[T, B, *shape]`` of the readout populations
    current: dict[str, np.ndarray] = field(default_factory=dict)  # final synaptic currents ``[B, *shape]`` of CUBA populations (``[B, currents, *shape]`` with several)


_ROWS = (*kernels.TALLY, "updates_active", "updates_inactive", "macs", "cycles")  # the counters in the engine's order: deliver's first
_ACTIVE, _INACTIVE, _MACS, _CYCLES = range(len(kernels.TALLY), len(_ROWS))


class _Layer:
    """One population's constants and per-step buffers in the engine."""

    def __init__(self, program: Program, pop, batch: int, cap: int):
        self.lo, self.hi = pop.offset, pop.offset + pop.size
        size, cores = self.hi - self.lo, program.cores
        self.cap, self.readout = cap, pop.kind == "readout"
        self.core = np.ascontiguousarray(program.core_of[self.lo:self.hi], np.int64)
        self.per_core = np.bincount(self.core, minlength=cores)[None, :]
        self.threshold = np.ascontiguousarray(program.threshold[self.lo:self.hi], np.int64)
        bias, zero = np.ascontiguousarray(program.bias[self.lo:self.hi], np.int64), np.zeros(size, np.int64)
        self.input_bias, self.membrane_bias = (bias, zero) if program.target.neuron.bias_target == "input" else (zero, bias)
        self.current, self.spikes = np.empty((batch, size), np.int64), np.empty((batch, size), np.int64)
        self.decays = pop.current_decays  # one per synaptic current; () without a current state
        self.drives = [np.empty((batch, size), np.int64) for _ in self.decays[1:]]  # J_k of currents 1, 2, ...
        self.no_input = (np.zeros((batch, size), np.int64), np.zeros(size, np.int64)) if self.drives else ()  # currents 1, 2, ...: no dense input, no bias
        self.active = np.zeros((batch, cores), np.int64)
        self.events = tuple(np.empty(batch * size, np.int64) for _ in range(3))  # (sample, source, count) of its spikes


class _Machine:
    def __init__(self, program: Program, batch: int):
        self.p, self.batch = program, batch
        self.currents = program.currents  # synaptic input slots per neuron: slot neuron * currents + k feeds current k
        self.acc = np.zeros(batch * program.neurons * self.currents)  # synaptic input per slot, kept across steps for recurrent synapses
        t = program.target
        spec = t.neuron
        self.codes = kernels.spec_codes(spec)
        # synaptic delay 1: population spikes accumulate for the next step; per-event saturation replays them in order
        self.acc_next = np.zeros_like(self.acc) if spec.synaptic_delay else self.acc
        self.per_event = spec.accumulation == "saturate_per_event"
        self.events_now: list[tuple[np.ndarray, np.ndarray, np.ndarray]] = []  # (sample, source, count) due this step
        self.events_next: list[tuple[np.ndarray, np.ndarray, np.ndarray]] = []  # ... due in the next step
        outputs = set(program.outputs.values())
        self.caps = {pop.name: spec.spike_cap(pop.name in outputs) for pop in program.populations}
        self.cores = program.cores
        i64 = lambda x: np.ascontiguousarray(x, np.int64)  # noqa: E731  (one dtype per kernel argument: one compiled version)
        slots = program.synapse_target if program.synapse_current is None else program.synapse_target.astype(np.int64) * self.currents + program.synapse_current
        self.synapse_indptr, self.synapse_target = i64(program.synapse_indptr), np.ascontiguousarray(slots, np.int32)
        weight = np.ldexp(program.synapse_weight.astype(np.float64), program.synapse_shift)  # what each synapse delivers: w * 2**e
        narrow = weight.astype(np.float32)  # exact for int16 weights at every stored exponent: half the bytes per synapse
        self.weight = narrow if np.array_equal(narrow, weight) else weight
        self.route_indptr, self.route_core = i64(program.route_indptr), i64(program.route_core)
        self.route_synapses, self.route_nonzero = i64(program.route_synapses), i64(program.route_nonzero)
        # per route entry: the sending core (host for inputs), hops, and the per-hop latency
        route_source = np.repeat(np.arange(program.sources), np.diff(program.route_indptr))
        host = np.zeros(1, np.int32)
        source_core = np.where(route_source < program.neurons, program.core_of[np.minimum(route_source, program.neurons - 1)], -1)
        src_col = np.where(source_core >= 0, program.core_col[np.maximum(source_core, 0)], host)
        src_row = np.where(source_core >= 0, program.core_row[np.maximum(source_core, 0)], host)
        self.route_sender = i64(source_core)
        self.route_use = np.zeros(program.route_core.size, np.int64)
        self.hops_ew = i64(np.abs(program.core_col[program.route_core] - src_col))
        self.hops_ns = i64(np.abs(program.core_row[program.route_core] - src_row))
        self.route_ns = self.hops_ew * t.timing.hop_east_west_ns + self.hops_ns * t.timing.hop_north_south_ns
        self.ns = {"sop": t.timing.synaptic_op_ns, "update": t.timing.neuron_update_ns, "packet": t.timing.spike_packet_ns}
        tiles = np.unique(np.stack([program.core_row, program.core_col]), axis=1).shape[1]
        self.barrier_ns = t.timing.barrier_ns(tiles)
        self.tally = np.zeros((len(kernels.TALLY), batch, self.cores))
        self.layers = [_Layer(program, pop, batch, self.caps[pop.name]) for pop in program.populations]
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
        counters = np.zeros((len(_ROWS), B, cores))
        acc, tally = self.acc, self.tally
        sops, packets = tally[kernels.TALLY.index("sops")], tally[kernels.TALLY.index("packets")]

        def deliver(wave: int, batch_index: np.ndarray, source: np.ndarray, count: np.ndarray) -> None:
            if source.size == 0:
                return
            into = acc if wave == 0 else self.acc_next  # inputs arrive in their own step, population spikes after the delay
            if self.per_event:
                (self.events_now if wave == 0 else self.events_next).append((batch_index, source, count))
            kernels.deliver(batch_index, source, count, not self.per_event, self.synapse_indptr, self.synapse_target, self.weight, into, N * self.currents,
                            self.route_indptr, self.route_core, self.route_synapses, self.route_nonzero, self.route_sender,
                            self.hops_ew, self.hops_ns, self.route_ns, tally, counters[:len(kernels.TALLY)], route_ns[wave], self.route_use)
            work[wave] += sops * self.ns["sop"] + packets * self.ns["packet"]

        for name, spikes in spike_inputs.items():
            counts = spikes.reshape(B, -1)
            b, local = np.nonzero(counts)
            deliver(0, b.astype(np.int64), local + p.input_offsets[name], counts[b, local].astype(np.int64))
        dense_current = np.zeros((B, N), np.int64)
        for d, macs in zip(p.dense, self.dense_macs):
            x = dense_inputs[d.input].reshape(B, -1)
            x = x if d.src_index is None else x[:, d.src_index]
            product = x @ d.weight.T
            offset = p.population(d.population).offset
            shifted = product << d.shift if d.shift >= 0 else product >> -d.shift
            dense_current[:, offset:offset + d.weight.shape[0]] += shifted
            counters[_MACS] += macs
            work[0] += macs * self.ns["sop"]
        acc_view = acc.reshape(B, N, self.currents)
        events = self._ordered_events() if self.per_event else None
        for wave, (pop, layer) in enumerate(zip(p.populations, self.layers), start=1):
            lo, hi = layer.lo, layer.hi
            current = layer.current
            # a population's spikes onto itself (recurrent) accumulate for the next step: the drive clears its input
            kernels.drive(self.codes, acc_view[:, lo:hi, 0], dense_current[:, lo:hi], layer.input_bias, current)
            for k, drive in enumerate(layer.drives, start=1):
                kernels.drive(self.codes, acc_view[:, lo:hi, k], *layer.no_input, drive)
            registers = state.get((pop.name, "current"), ())
            if self.per_event:
                for k, (decay, register) in enumerate(zip(layer.decays, registers)):
                    kernels.replay(self.codes, decay, *events, self.synapse_indptr, self.synapse_target, self.weight, lo, register, self.currents, k)
                current = registers[0] if len(registers) == 1 else sum(registers)
            else:
                for decay, register, drive in zip(layer.decays, registers, [current, *layer.drives]):
                    kernels.currents(self.codes, decay, register, drive)
                if layer.drives:
                    current = current + sum(layer.drives)  # J = the sum of the currents, exact
            v = state[pop.name]
            layer.active[:] = 0
            fired = kernels.population_step(self.codes, pop.decay, layer.threshold, layer.membrane_bias, layer.cap, layer.readout, v,
                                            current, layer.core, lo, layer.spikes, layer.active, *layer.events)
            if layer.readout:  # no fire, no reset: the membrane is the output
                out.readout[pop.name][t] = v.reshape(B, *pop.shape)
            out.spikes[pop.name][t] = layer.spikes.reshape(B, *pop.shape)
            counters[_ACTIVE] += layer.active
            counters[_INACTIVE] += layer.per_core - layer.active
            work[wave] += layer.per_core * self.ns["update"]
            deliver(wave, *(e[:fired] for e in layer.events))
        if self.acc_next is not acc:  # the delayed spikes become the next step's input
            self.acc, self.acc_next = self.acc_next, acc
        self.events_now, self.events_next = self.events_next, []
        counters[_CYCLES] = p.target.timing.cycles(1.0) * (work.sum(axis=0))
        for row, name in enumerate(_ROWS):
            out.counters[name][t] = counters[row]
        if p.target.neuron.synaptic_delay:  # pipelined: every layer works on the last step's spikes at once
            latency_ns = work.sum(axis=0).max(axis=1) + route_ns.max(axis=0) + self.barrier_ns
        else:
            latency_ns = work.max(axis=2).sum(axis=0) + route_ns.sum(axis=0) + self.barrier_ns
        out.latency_cycles[t] = p.target.timing.cycles(1.0) * latency_ns

    def _ordered_events(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """This step's events under per-event saturation, in the spec's order: the input events
        (whose source ids follow the neurons') first, then by source id, then by sample."""
        if not self.events_now:
            return tuple(np.zeros(0, np.int64) for _ in range(3))
        b, source, count = (np.concatenate(parts) for parts in zip(*self.events_now))
        order = np.lexsort((b, source, source < self.p.neurons))
        return b[order], source[order], count[order]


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
    state.update({(pop.name, "current"): [np.zeros((batch, pop.size), np.int64) for _ in pop.current_decays]
                  for pop in program.populations if pop.current_decays})
    for t in range(steps):
        spike_inputs = {n: quantized[n][t] for n, port in ports.items() if port.encoding == "spikes"}
        dense_inputs = {n: quantized[n][t] for n, port in ports.items() if port.encoding == "dense"}
        machine.step(t, spike_inputs, dense_inputs, state, out)
    out.membrane.update({pop.name: state[pop.name].reshape(batch, *pop.shape) for pop in program.populations})
    out.current.update({pop.name: _final_current(pop, state[pop.name, "current"]) for pop in program.populations if pop.current_decays})
    sender = np.where(machine.route_sender >= 0, machine.route_sender, program.cores)
    np.add.at(out.core_packets, (sender, program.route_core), machine.route_use)
    return out


def _final_current(pop, registers: list[np.ndarray]) -> np.ndarray:
    """A population's final currents: ``[B, *shape]``, or ``[B, currents, *shape]`` with several."""
    batch = registers[0].shape[0]
    if len(registers) == 1:
        return registers[0].reshape(batch, *pop.shape)
    return np.stack(registers, axis=1).reshape(batch, len(registers), *pop.shape)
