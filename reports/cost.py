"""Cost report of a simulated run: per layer, per core and totals, as pandas DataFrames
that render to Markdown, CSV and a stable JSON schema.

``cost_report(program, trace)`` reads the Program (sizes, synapse and route tables,
placement) and the Trace of ``snnmap.sim.simulate`` (spikes, counters per step, sample and
core, latency). Energy figures, memory widths and per-core capacities come from
``target`` (default ``program.target``); cycles are converted to time with the clock of
``program.target``, whose timing produced the trace. Counting follows
:mod:`snnmap.reports.counting`: one SOP is one (spike, synapse) pair, border-aware; ``frames`` = steps x
batch, and "per step" means the mean over steps and samples (total / frames).

Energy (pJ), every figure cited in ``sources``::

    sops            = SOPs (zero weights included) * energy.synaptic_op_pj
    updates_active  = active neuron updates * energy.neuron_update_active_pj
    updates_inactive= inactive neuron updates * energy.neuron_update_inactive_pj
    packets         = spike packets * energy.spike_packet_pj
    hops_ew, hops_ns= hops * energy.hop_east_west_pj, hops * energy.hop_north_south_pj
    dense_macs      = dense-input MACs * energy.synaptic_op_pj  (as the simulator times a MAC as one SOP)
    static          = energy.static_power_mw * run time (mW * ns = pJ), once for the whole system
    spikes          = spikes emitted * energy.spike_generated_pj  (only where the target prices it, > 0)

Latency per step: the trace's (the simulator's waves) unless ``timing.step_model`` is
"core_pipelines", then :func:`step_latency_cycles` (each core's send and receive pipelines
side by side, as SANA-FE; see ``hw_models.target.Timing``).

CNN comparison, "compute-only" and "memory-inclusive" side by side (Horowitz,
ISSCC 2014, 45 nm): compute-only charges the CNN twin ``MACs * energy.mac_pj`` and the SNN
``SOPs * energy.ac_pj + dense MACs * energy.mac_pj``; memory-inclusive adds one weight read
per operation, Horowitz's 64-bit SRAM read from a 32 KB array (20 pJ) scaled linearly to
the weight width: ``20 pJ * bits / 64`` with 32-bit (fp32) CNN weights and the target's
``neuron.weight_bits`` SNN weights. The on-target estimate is ``energy_pj``.

Memory: weights = synapses * (neuron.weight_bits + core.synapse_index_bits) (spike synapses
stored expanded, plus dense-input synapses); neuron state = neurons * (neuron.state_bits +
neuron.threshold_bits + neuron.bias_bits), plus state_bits more per neuron of a CUBA layer
(its synaptic current); routing = routing entries (one per source neuron
and destination core) * core.routing_entry_bits.

Per core (:func:`core_memory_figures`), on a whole-layer target, memory counts as the fit check
counts it (``snnmap.compilers.memory``, entries recorded at compile time in the program's
metadata "core_memory"): ``neuron_util`` = the neuron entries of the populations on the core
(its ``neuron_layout``) / ``neurons_per_core``; ``synapse_bits`` = the entries used in its weight
memories (each memory's layout) * their ``entry_bits``; ``synapse_util`` = the fill of its
fullest weight memory, entries used / entries, so a layer that fits has every figure <= 1 and
one that fills a memory exactly 1. On a split-layer target (and for programs compiled before
the entries were recorded): neurons / neurons_per_core, the stored synapses' bits (as above)
and those / synapse_memory_bits.

SOP conventions: ``sops`` counts every synaptic event the chip performs, including the
max-pool OR neurons' (population kind "pool": one op per spike and window tap; about 1 % on
the bundled demo network). The CNN twin counts pooling as 0 MACs, and NeuroBench
(``SynapticOperations``, weight layers only) and sinabs count no pooling ops, so the report
also gives ``sops_weights`` = ``sops`` - ``sops_pool``, the synaptic operations of weight
layers (Conv2d, Linear) only, and compares that with the CNN's MACs like with like
(``sops_weights_over_macs``; ``sops_over_macs`` is the all-ops ratio). A sum or average pool
that stays a spiking layer feeds LIF neurons and is counted with the weight layers.

Per layer (one row per population, plus a row ``(spike inputs)`` for the packets and hops
the host sends): synapses and SOPs are those *into* the population, packets and hops those its
neurons *send*. SOPs driven by input spikes (the trace holds no input spikes) are each
core's SOP counter minus the SOPs its population-driven synapses explain, split over the
populations by their input synapses on that core; active/inactive updates are each core's
counters split by the populations' neurons on it. Both are exact whenever a core holds
neurons of one population only, and layer sums always equal the totals.

JSON schema (``report.to_json()``, ``report.json``): ``schema`` = "snnmap-report",
``version`` = 2, ``model`` {name, alpha, gain, source, snnmap_version}, ``target`` {name,
description, origin}, ``totals`` (below), ``comparison`` (records: estimate, cnn_pj,
snn_pj, cnn_over_snn, basis), ``sources`` {figure path: citation}, ``layers``, ``cores`` and
``waves`` (records with the columns of :data:`LAYER_COLUMNS`, :data:`CORE_COLUMNS` and
:data:`WAVE_COLUMNS`), and ``json_sha256``, the SHA-256 of the rest as canonical JSON
(:func:`snnmap.bundle.document_sha256`): an edited or damaged report is refused on load.
Version 1, the same without the checksum, still loads, unchecked.

Waves (``report.waves``, :func:`wave_busy_cycles`): one row per wave of the simulator's step,
wave 0 the input spikes and dense inputs, wave k the k-th population, as
``snnmap.sim.engine`` runs them. A core's busy time in a wave is its SOPs, neuron updates,
packets and MACs priced by ``timing``; the wave's ``critical_core`` is its busiest core in the
most steps, ``busy_cycles`` the busiest core's cycles (whichever it is) summed over the steps,
and ``step_share`` that over the run's latency cycles: under sequential waves the step is the
sum of these plus the longest routes and the barrier, so the shares say which waves set the
step. ``imbalance`` is the wave's busy_cycles over the mean busy cycles of the cores it busies.

Totals (``report.totals``, JSON ``totals``), one line per key: ``key`` [unit]: meaning

- ``model`` [-]: model name from the program metadata (None when unknown)
- ``target`` [-]: target name the energy figures come from
- ``alpha`` [-]: membrane leak of the model (None when layers differ)
- ``gain`` [-]: input gain mode of the model, "1-alpha" or 1 (or the gain value)
- ``steps`` [steps]: timesteps T of the run
- ``batch`` [samples]: samples B of the run
- ``frames`` [frames]: T * B, the frames the CNN twin would process
- ``neurons`` [neurons]: neurons of all populations
- ``synapses`` [synapses]: stored synapses, spike-driven plus dense-input
- ``synapses_nonzero`` [synapses]: of those, with a non-zero weight
- ``cores`` [cores]: cores used
- ``chips`` [chips]: chips used
- ``objective`` [-]: what the partition optimised: "energy", "cores", "latency" or "whole layers" (None for programs compiled before it was recorded)
- ``cores_lower_bound`` [cores]: fewest cores any partition needs, max(ceil(neurons / neurons_per_core), ceil(synapse bits / synapse_memory_bits)); on a whole-layer target the cores its mapping rules take
- ``cores_bound_resource`` [-]: the resource that sets cores_lower_bound
- ``multicast_cost`` [spikes/step]: sum over source neurons of calibration rate * (destination cores - 1), the partition's connectivity
- ``busiest_core`` [-]: the core with the most busy cycles over the run (the one that sets a pipelined step)
- ``busiest_core_share`` [-]: its busy cycles over the mean core's
- ``step_timing`` [-]: how a step's time is composed: "sequential waves" (synaptic delay 0: the sum of every wave's busiest core), "pipelined waves" (delay 1: the core with the most work over all waves), or the target's other ``timing.step_model``, timed as pipelined here
- ``critical_core`` [-]: the core that sets the step: pipelined, the one with the most work over all waves in the most steps; sequential, the critical core of the wave with the largest step_share (the ``waves`` table has every wave's)
- ``critical_core_share`` [-]: the busy cycles that set the step (pipelined: the busiest core's over all waves; sequential: that wave's busiest core's), summed over the steps, over the run's latency cycles
- ``memory_weight_bits`` [bits]: synapse memory, synapses * (weight_bits + synapse_index_bits)
- ``memory_state_bits`` [bits]: neuron state, neurons * (state_bits + threshold_bits + bias_bits), + state_bits for a CUBA current
- ``memory_routing_bits`` [bits]: routing entries * routing_entry_bits
- ``memory_bits`` [bits]: sum of the three memory terms
- ``spikes`` [spikes]: spikes emitted by all populations
- ``rate`` [spikes/neuron/step]: spikes / (neurons * frames)
- ``sops`` [SOPs]: synaptic operations, zero weights included (equals the trace counters)
- ``sops_nonzero`` [SOPs]: synaptic operations on non-zero weights
- ``sops_per_step`` [SOPs/step]: sops / frames
- ``sops_nonzero_per_step`` [SOPs/step]: sops_nonzero / frames
- ``sops_pool`` [SOPs]: of sops, the max-pool OR neurons' operations (populations of kind "pool")
- ``sops_pool_per_step`` [SOPs/step]: sops_pool / frames
- ``sops_pool_share`` [-]: sops_pool / sops (None without SOPs)
- ``sops_weights`` [SOPs]: sops without pool ops, synaptic operations of weight layers only (NeuroBench's and sinabs' convention)
- ``sops_weights_per_step`` [SOPs/step]: sops_weights / frames
- ``dense_macs`` [MACs]: MACs charged for real-valued (dense) inputs
- ``dense_macs_per_step`` [MACs/step]: dense_macs / frames
- ``macs`` [MACs]: MACs of the CNN twin over the same frames
- ``macs_per_step`` [MACs/step]: MACs of the CNN twin per frame
- ``sops_over_macs`` [-]: sops / macs, all SNN ops against the CNN twin's MACs (None without MACs)
- ``sops_weights_over_macs`` [-]: sops_weights / macs, like with like: neither counts pooling (None without MACs)
- ``updates_active`` [updates]: neuron updates with non-zero input or state
- ``updates_inactive`` [updates]: the other neuron updates
- ``packets`` [packets]: spike packets, one per spike and destination core (host packets included)
- ``hops_ew`` [hops]: east-west mesh hops of all packets (host packets enter at tile (0, 0))
- ``hops_ns`` [hops]: north-south mesh hops of all packets (host packets enter at tile (0, 0))
- ``max_link_load`` [packets]: core-to-core packets over the run on the busiest directed mesh link (XY routing)
- ``max_link_load_per_step`` [packets/step]: max_link_load / frames
- ``energy_sops_pj`` [pJ]: sops * synaptic_op_pj
- ``energy_updates_active_pj`` [pJ]: updates_active * neuron_update_active_pj
- ``energy_updates_inactive_pj`` [pJ]: updates_inactive * neuron_update_inactive_pj
- ``energy_packets_pj`` [pJ]: packets * spike_packet_pj
- ``energy_hops_ew_pj`` [pJ]: hops_ew * hop_east_west_pj
- ``energy_hops_ns_pj`` [pJ]: hops_ns * hop_north_south_pj
- ``energy_dense_macs_pj`` [pJ]: dense_macs * synaptic_op_pj
- ``energy_static_pj`` [pJ]: static_power_mw * run_time_us * 1000 (mW * us = nJ)
- ``energy_spikes_pj`` [pJ]: spikes * spike_generated_pj, a ninth term of energy_pj (present only when the target's spike_generated_pj > 0)
- ``energy_pj`` [pJ]: on-target energy estimate, the sum of the eight energy terms
- ``energy_per_step_pj`` [pJ/step]: energy_pj / frames
- ``latency_cycles`` [cycles]: mean timestep latency (slowest core + network + barrier)
- ``latency_max_cycles`` [cycles]: slowest timestep
- ``latency_us`` [us]: latency_cycles / clock_mhz
- ``run_time_us`` [us]: all frames one after another, sum of the timestep latencies
- ``cnn_compute_pj`` [pJ]: compute-only estimate for the CNN twin, macs * mac_pj
- ``snn_compute_pj`` [pJ]: compute-only estimate for the SNN, sops * ac_pj + dense_macs * mac_pj
- ``cnn_memory_pj`` [pJ]: memory-inclusive CNN estimate, cnn_compute_pj + macs * weight_read_cnn_pj
- ``snn_memory_pj`` [pJ]: memory-inclusive SNN estimate, snn_compute_pj + (sops + dense_macs) * weight_read_snn_pj
- ``weight_read_cnn_pj`` [pJ]: one CNN weight read, 20 pJ * 32 / 64 (Horowitz 32 KB SRAM)
- ``weight_read_snn_pj`` [pJ]: one SNN weight read, 20 pJ * weight_bits / 64 (Horowitz 32 KB SRAM)
"""

from __future__ import annotations

import dataclasses
import json
import math
import os
import re
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd

from snnmap.atomic import atomic_write
from snnmap.bundle import document_sha256
from snnmap.compilers.program import Program
from snnmap.compilers.routing import route
from snnmap.encoding import quantize_input
from snnmap.errors import SnnmapError
from snnmap.hw_models.target import Energy, Target, Timing
from snnmap.sim.engine import Trace

FORMAT = "snnmap-report"
VERSION = 2  # 2: the json_sha256 checksum, required
SRAM_READ_PJ = 20.0  # Horowitz ISSCC 2014: 64-bit read from a 32 KB SRAM array
SRAM_READ_BITS = 64
CNN_WEIGHT_BITS = 32
HOROWITZ_SRAM = ("Horowitz, ISSCC 2014 (45 nm, 0.9 V): SRAM 64-bit read from a 32 KB array, 20 pJ; "
                 "scaled linearly to the weight width (20 pJ * bits / 64)")
INPUT_ROW = "(spike inputs)"

LAYER_COLUMNS = [
    "layer", "kind", "ir_layers", "shape", "neurons", "synapses", "synapses_nonzero", "cores",
    "memory_weight_bits", "memory_state_bits", "memory_routing_bits", "memory_bits",
    "spikes", "rate", "sops", "sops_nonzero", "sops_per_step", "sops_nonzero_per_step",
    "sops_weights", "sops_weights_per_step", "cnn_macs_per_step", "cnn_macs", "dense_macs", "dense_macs_per_step",
    "updates_active", "updates_inactive", "packets", "hops_ew", "hops_ns",
    "energy_sops_pj", "energy_updates_active_pj", "energy_updates_inactive_pj", "energy_packets_pj",
    "energy_hops_ew_pj", "energy_hops_ns_pj", "energy_dense_macs_pj", "energy_pj",
]
CORE_COLUMNS = [
    "core", "chip", "row", "col", "layers", "neurons", "neuron_util", "synapses", "synapse_bits", "synapse_util",
    "input_axons", "axon_util", "routes", "fanout_util", "routing_util", "sops", "sops_nonzero",
    "updates_active", "updates_inactive", "packets", "hops_ew", "hops_ns", "dense_macs", "busy_cycles", "energy_pj",
]
WAVE_COLUMNS = ["wave", "population", "cores_busy", "critical_core", "critical_steps", "busy_cycles", "busy_cycles_per_step",
                "imbalance", "step_share"]
_ENERGY_TERMS = {  # report column stem -> Energy field that prices it
    "sops": "synaptic_op_pj", "updates_active": "neuron_update_active_pj", "updates_inactive": "neuron_update_inactive_pj",
    "packets": "spike_packet_pj", "hops_ew": "hop_east_west_pj", "hops_ns": "hop_north_south_pj", "dense_macs": "synaptic_op_pj",
}
_MD_LAYER_COLUMNS = ["layer", "kind", "neurons", "synapses", "cores", "memory_bits", "rate", "sops", "sops_per_step",
                     "sops_weights_per_step", "cnn_macs_per_step", "dense_macs", "packets", "hops_ew", "hops_ns", "energy_pj"]
_MD_CORE_COLUMNS = ["core", "chip", "row", "col", "layers", "neurons", "neuron_util", "synapse_util", "axon_util",
                    "fanout_util", "sops", "packets", "busy_cycles", "energy_pj"]


def totals_schema() -> dict[str, tuple[str, str]]:
    """``{key: (unit, meaning)}`` of every totals key, read from this module's docstring."""
    return {m[1]: (m[2], m[3]) for m in re.finditer(r"^- ``(\w+)`` \[([^\]]*)\]: (.+)$", __doc__, re.M)}


@dataclass(frozen=True, eq=False)
class CostReport:
    """Per-layer, per-core and comparison tables, the totals and the citations of the figures used."""

    model: dict[str, Any]
    target: dict[str, Any]
    totals: dict[str, Any]
    layers: pd.DataFrame
    cores: pd.DataFrame
    comparison: pd.DataFrame
    sources: dict[str, str]
    waves: pd.DataFrame = dataclasses.field(default_factory=lambda: pd.DataFrame(columns=WAVE_COLUMNS))

    def to_json(self) -> dict[str, Any]:
        """The report as JSON-ready plain values (NaN as None); see the module docstring for the schema."""
        return {
            "schema": FORMAT, "version": VERSION, "model": _native(self.model), "target": _native(self.target),
            "totals": _native(self.totals), "comparison": _records(self.comparison), "sources": dict(self.sources),
            "layers": _records(self.layers), "cores": _records(self.cores), "waves": _records(self.waves),
        }

    def to_markdown(self, max_cores: int = 32) -> str:
        """Title, model/target line, totals, CNN comparison, layers, cores (the ``max_cores``
        using most energy, the full table is in cores.csv) and sources."""
        t, schema = self.totals, totals_schema()
        totals = pd.DataFrame([{"key": k, "value": v, "unit": schema[k][0], "meaning": schema[k][1]} for k, v in t.items()])
        cores = self.cores
        note = ""
        if len(cores) > max_cores:
            cores = cores.nlargest(max_cores, "energy_pj").sort_values("core")
            note = f"\n{max_cores} of {len(self.cores)} cores shown (those using most energy); all are in cores.csv.\n"
        sources = pd.DataFrame([{"figure": k, "source": v} for k, v in self.sources.items()])
        return "\n".join([
            "# snnmap cost report", "",
            f"**Model** {self.model.get('name') or 'unnamed'} (alpha {_fmt(self.model.get('alpha'))}, gain {_fmt(self.model.get('gain'))})"
            f" on **target** {self.target['name']}: {self.target['description']}. "
            f"{t['steps']} steps x {t['batch']} samples; {t['cores']} cores on {t['chips']} chip(s)"
            + (f" (lower bound {t['cores_lower_bound']}, set by {t['cores_bound_resource']}; partitioned for {t['objective']})" if t.get("objective") else "")
            + (f"; {t['step_timing']}, critical core {t['critical_core']} ({_fmt(t['critical_core_share'])} of the step)" if t.get("step_timing") else "")
            + ".", "",
            "## Totals", "", _table(totals), "",
            "## SOPs against the CNN twin's MACs", "", _table(self.conventions()), "",
            "## Energy against the CNN twin", "", _table(self.comparison), "",
            "## Layers", "", "SOPs and synapses into each population; packets and hops sent by it. All columns are in layers.csv.", "",
            _table(self.layers[_MD_LAYER_COLUMNS]), "",
            "## Cores", note, _table(cores[_MD_CORE_COLUMNS]), "",
            "## Waves", "", "Wave 0 delivers the inputs, wave k runs the k-th population; busy_cycles: the wave's busiest core, "
            "summed over the steps; step_share: that over the run's latency.", "", _table(self.waves), "",
            "## Sources", "", _table(sources), "",
        ])

    def conventions(self) -> pd.DataFrame:
        """SOPs counted both ways, per frame, each against the CNN twin's MACs per frame."""
        t = self.totals
        rows = [("all synaptic ops (snnmap, on-chip)", "weight layers + max-pool OR neurons", t["sops"], t["sops_over_macs"]),
                ("weight layers only (NeuroBench, sinabs)", "Conv2d and Linear synapses; pooling 0, as in the CNN twin",
                 t["sops_weights"], t["sops_weights_over_macs"])]
        frames = t["frames"] or 1
        return pd.DataFrame([{"convention": name, "counts": counts, "sops": sops, "sops_per_step": sops / frames,
                              "cnn_macs_per_step": t["macs_per_step"], "sops_over_macs": ratio}
                             for name, counts, sops, ratio in rows])

    def to_csv(self, path_or_dir: str | os.PathLike) -> list[Path]:
        """Write layers.csv, cores.csv, totals.csv (key, value, unit, meaning), comparison.csv and
        waves.csv into the directory ``path_or_dir`` atomically; return their paths."""
        outdir = Path(path_or_dir)
        schema = totals_schema()
        totals = pd.DataFrame([{"key": k, "value": v, "unit": schema[k][0], "meaning": schema[k][1]} for k, v in self.totals.items()])
        paths = []
        for name, frame in (("layers", self.layers), ("cores", self.cores), ("totals", totals), ("comparison", self.comparison),
                            ("waves", self.waves)):
            path = outdir / f"{name}.csv"
            atomic_write(path, lambda handle, frame=frame: frame.to_csv(handle, index=False), "w")
            paths.append(path)
        return paths


def cost_report(program: Program, trace: Trace, *, target: Target | None = None,
                inputs: Mapping[str, np.ndarray] | None = None) -> CostReport:
    """Cost of the run ``trace`` of ``program``, priced with ``target`` (default ``program.target``);
    ``inputs``, the run's inputs, time the host's packets exactly under ``step_model = "message_fifo"``."""
    target = target or program.target
    run_inputs = inputs
    e, core, neuron = target.energy, target.core, target.neuron
    steps, batch = trace.latency_cycles.shape
    frames = steps * batch
    n, cores, pops = program.neurons, program.cores, program.populations
    per_core = {name: trace.counters[name].sum(axis=(0, 1)) for name in trace.counters}

    def count(keys: np.ndarray, size: int, weights: np.ndarray | None = None) -> np.ndarray:
        return np.bincount(keys, weights=weights, minlength=size).astype(np.float64)

    pop_of = np.empty(n, np.int64)
    emitted, fired = np.zeros(program.sources), np.zeros(program.sources)
    for i, pop in enumerate(pops):
        pop_of[pop.offset:pop.offset + pop.size] = i
        spikes = trace.spikes[pop.name].reshape(frames, pop.size)
        emitted[pop.offset:pop.offset + pop.size] = spikes.sum(axis=0)
        fired[pop.offset:pop.offset + pop.size] = (spikes > 0).sum(axis=0)
    neurons_at = count(pop_of * cores + program.core_of, len(pops) * cores).reshape(len(pops), cores)

    syn_source = np.repeat(np.arange(program.sources), np.diff(program.synapse_indptr))
    syn_pop, syn_core = pop_of[program.synapse_target], program.core_of[program.synapse_target]
    nonzero = (program.synapse_weight != 0).astype(np.float64)
    from_input = syn_source >= n
    input_synapses = count(syn_pop[from_input] * cores + syn_core[from_input], len(pops) * cores).reshape(len(pops), cores)
    input_share = input_synapses / np.maximum(input_synapses.sum(axis=0), 1)
    sops = count(syn_pop, len(pops), emitted[syn_source]) + input_share @ (per_core["sops"] - count(syn_core, cores, emitted[syn_source]))
    sops_nz = (count(syn_pop, len(pops), emitted[syn_source] * nonzero)
               + input_share @ (per_core["sops_nonzero"] - count(syn_core, cores, emitted[syn_source] * nonzero)))

    route_source = np.repeat(np.arange(program.sources), np.diff(program.route_indptr))
    on_core = route_source < n
    sender = program.core_of[route_source[on_core]]
    receiver = program.route_core[on_core]
    route_pop = pop_of[route_source[on_core]]
    route_fired = fired[route_source[on_core]]
    hops_ew = np.abs(program.core_col[receiver] - program.core_col[sender]).astype(np.float64)
    hops_ns = np.abs(program.core_row[receiver] - program.core_row[sender]).astype(np.float64)
    routes = count(route_pop, len(pops))
    core_routes = count(sender, cores)
    axons = count(program.route_core, cores)

    layer_dense, layer_dense_nz, core_dense = np.zeros(len(pops)), np.zeros(len(pops)), np.zeros(cores)
    dense_keys = []
    width = sum(p.size for p in program.inputs)
    input_base = dict(zip([p.name for p in program.inputs], np.cumsum([0] + [p.size for p in program.inputs])))
    for d in program.dense:
        i = next(j for j, p in enumerate(pops) if p.name == d.population)
        rows, columns = d.weight.shape
        layer_dense[i] += d.weight.size
        layer_dense_nz[i] += np.count_nonzero(d.weight)
        on = program.core_of[pops[i].offset:pops[i].offset + rows]
        core_dense += count(on, cores) * columns
        cols = np.arange(columns) if d.src_index is None else d.src_index
        dense_keys.append((np.unique(on)[:, None] * width + input_base[d.input] + cols[None, :]).ravel())
    if dense_keys:
        axons += count(np.unique(np.concatenate(dense_keys)) // width, cores)

    bits_per_synapse = neuron.weight_bits + core.synapse_index_bits
    bits_per_neuron = neuron.state_bits + neuron.threshold_bits + neuron.bias_bits
    macs_per_step = program.metadata.get("cnn_macs_per_step", {})
    layers = pd.DataFrame({
        "layer": [p.name for p in pops], "kind": [p.kind for p in pops],
        "ir_layers": [",".join(program.metadata.get("layers", {}).get(p.name, [])) for p in pops],
        "shape": ["x".join(map(str, p.shape)) for p in pops],
        "neurons": [p.size for p in pops],
        "synapses": count(syn_pop, len(pops)) + layer_dense,
        "synapses_nonzero": count(syn_pop, len(pops), nonzero) + layer_dense_nz,
        "cores": (neurons_at > 0).sum(axis=1),
        "routes": routes,
        "spikes": [float(emitted[p.offset:p.offset + p.size].sum()) for p in pops],
        "sops": sops, "sops_nonzero": sops_nz,
        "cnn_macs_per_step": [int(macs_per_step.get(p.name, 0)) for p in pops],
        "dense_macs": layer_dense * frames,
        "updates_active": neurons_at / np.maximum(neurons_at.sum(axis=0), 1) @ per_core["updates_active"],
        "updates_inactive": neurons_at / np.maximum(neurons_at.sum(axis=0), 1) @ per_core["updates_inactive"],
        "packets": count(route_pop, len(pops), route_fired),
        "hops_ew": count(route_pop, len(pops), route_fired * hops_ew),
        "hops_ns": count(route_pop, len(pops), route_fired * hops_ns),
    })
    if program.input_offsets:
        inputs = {"layer": INPUT_ROW, "kind": "input", "ir_layers": ",".join(program.input_offsets), "shape": "",
                  **{key: per_core[key].sum() - layers[key].sum() for key in ("packets", "hops_ew", "hops_ns")}}
        layers = pd.concat([layers, pd.DataFrame([inputs])], ignore_index=True).fillna({c: 0 for c in layers.columns if c not in inputs})
    layers["memory_weight_bits"] = layers["synapses"] * bits_per_synapse
    registers = [len(p.current_decays) for p in pops] + [0] * (len(layers) - len(pops))  # synaptic current registers per neuron
    layers["memory_state_bits"] = layers["neurons"] * (bits_per_neuron + np.asarray(registers) * neuron.state_bits)
    layers["memory_routing_bits"] = layers.pop("routes") * core.routing_entry_bits
    layers["memory_bits"] = layers["memory_weight_bits"] + layers["memory_state_bits"] + layers["memory_routing_bits"]
    layers["rate"] = np.where(layers["neurons"] > 0, layers["spikes"] / np.maximum(layers["neurons"] * frames, 1), np.nan)
    layers["sops_weights"] = layers["sops"].where(layers["kind"] != "pool", 0.0)
    for column in ("sops", "sops_nonzero", "sops_weights", "dense_macs"):
        layers[f"{column}_per_step"] = layers[column] / frames
    layers["cnn_macs"] = layers["cnn_macs_per_step"] * frames
    for stem, figure in _ENERGY_TERMS.items():
        layers[f"energy_{stem}_pj"] = layers[stem] * getattr(e, figure)
    layers["energy_pj"] = layers[[f"energy_{stem}_pj" for stem in _ENERGY_TERMS]].sum(axis=1) + layers["spikes"] * e.spike_generated_pj
    layers = _tidy(layers[LAYER_COLUMNS])

    stored = count(syn_core, cores) + core_dense
    budgets = program.core_budgets()
    budget = lambda key: np.array([getattr(b, key) for b in budgets], np.float64)  # noqa: E731
    neuron_util, synapse_bits, synapse_util = core_memory_figures(program, neurons_at.sum(axis=0), stored * bits_per_synapse)
    energy_core = sum(per_core[{"dense_macs": "macs"}.get(stem, stem)] * getattr(e, figure) for stem, figure in _ENERGY_TERMS.items())
    energy_core = energy_core + count(program.core_of, cores, emitted[:n]) * e.spike_generated_pj
    cores_table = _tidy(pd.DataFrame({
        "core": np.arange(cores), "chip": program.core_chip, "row": program.core_row, "col": program.core_col,
        "layers": [",".join(pops[i].name for i in np.nonzero(neurons_at[:, c])[0]) for c in range(cores)],
        "neurons": neurons_at.sum(axis=0), "neuron_util": neuron_util,
        "synapses": stored, "synapse_bits": synapse_bits, "synapse_util": synapse_util,
        "input_axons": axons, "axon_util": axons / budget("max_input_axons"),
        "routes": core_routes, "fanout_util": core_routes / budget("max_fanout"),
        "routing_util": core_routes * budget("routing_entry_bits") / budget("routing_memory_bits"),
        "sops": per_core["sops"], "sops_nonzero": per_core["sops_nonzero"], "updates_active": per_core["updates_active"],
        "updates_inactive": per_core["updates_inactive"], "packets": per_core["packets"], "hops_ew": per_core["hops_ew"],
        "hops_ns": per_core["hops_ns"], "dense_macs": per_core["macs"], "busy_cycles": per_core["cycles"], "energy_pj": energy_core,
    })[CORE_COLUMNS])

    latency = step_latency_cycles(program, trace, run_inputs)
    busy = wave_busy_cycles(program, trace)
    waves = wave_table(program, busy, latency)
    totals = _totals(program, trace, target, layers, per_core, frames, latency, critical_core(program, busy, latency, waves))
    comparison = pd.DataFrame([
        {"estimate": "compute-only (Horowitz 45 nm)", "cnn_pj": totals["cnn_compute_pj"], "snn_pj": totals["snn_compute_pj"],
         "basis": "CNN: MACs x mac_pj; SNN: SOPs x ac_pj + dense MACs x mac_pj"},
        {"estimate": "memory-inclusive (Horowitz 45 nm)", "cnn_pj": totals["cnn_memory_pj"], "snn_pj": totals["snn_memory_pj"],
         "basis": f"compute-only + one weight read per op: 20 pJ per 64-bit read (32 KB SRAM) x bits/64, CNN {CNN_WEIGHT_BITS}-bit, "
                  f"SNN {neuron.weight_bits}-bit weights"},
        {"estimate": f"on-target ({target.name})", "cnn_pj": np.nan, "snn_pj": totals["energy_pj"],
         "basis": "the target's own figures: SOPs, neuron updates, packets, hops, dense MACs, static"},
    ])
    comparison.insert(3, "cnn_over_snn", comparison["cnn_pj"] / comparison["snn_pj"].where(comparison["snn_pj"] > 0))
    sources = {f"energy.{f.name}": target.source(f"energy.{f.name}") or "not cited in the target file" for f in _used(Energy, target.energy)}
    sources |= {f"timing.{f.name}": program.target.source(f"timing.{f.name}") or "not cited in the target file"
                for f in _used(Timing, program.target.timing)}
    sources["horowitz.sram_read_64bit_32kb"] = HOROWITZ_SRAM
    model = {"name": totals["model"], "alpha": totals["alpha"], "gain": totals["gain"],
             "source": program.metadata.get("frontend"), "snnmap_version": program.metadata.get("snnmap_version")}
    return CostReport(model, {"name": target.name, "description": target.description, "origin": target.origin},
                      totals, layers, cores_table, comparison, sources, waves)


def core_memory_figures(program: Program, neurons: np.ndarray, synapse_bits: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """``(neuron_util, synapse_bits, synapse_util)`` of every core (module docstring, "Memory").

    With the program's metadata "core_memory" (whole-layer targets): the neuron entries over
    ``neurons_per_core``; the bits of the weight-memory entries used; the fill of the core's
    fullest weight memory (entries used / entries, 0 where a memory holds nothing, inf where a
    memory of no entries holds some). Without it (split-layer targets, and programs compiled
    before it was recorded): ``neurons`` over ``neurons_per_core``, ``synapse_bits`` (the
    stored synapses' bits) as given and over ``synapse_memory_bits``."""
    budgets = program.core_budgets()
    recorded = program.metadata.get("core_memory")
    if recorded is None:
        return (neurons / np.array([b.neurons_per_core for b in budgets], np.float64), synapse_bits,
                synapse_bits / np.array([b.synapse_memory_bits for b in budgets], np.float64))
    weight_bits = program.target.neuron.weight_bits
    neuron_util, bits, fill = (np.zeros(program.cores) for _ in range(3))
    for c, (use, core) in enumerate(zip(recorded, budgets, strict=True)):
        memories = core.weight_memories(weight_bits)
        neuron_util[c] = use["neuron_entries"] / core.neurons_per_core
        bits[c] = sum(u * m.entry_bits for u, m in zip(use["weight_entries"], memories, strict=True))
        fill[c] = max((u / m.entries if m.entries else (np.inf if u else 0.0) for u, m in zip(use["weight_entries"], memories)), default=0.0)
    return neuron_util, bits, fill


def wave_busy_cycles(program: Program, trace: Trace) -> np.ndarray:
    """Busy cycles ``[waves, T * B, cores]`` of every core in every wave, step and sample, as the
    simulator charges them (SOPs and MACs x synaptic_op_ns, neuron updates x neuron_update_ns,
    packets x spike_packet_ns), rebuilt from the trace's spikes and per-core counters and the
    program's routes. Wave k >= 1: the (k-1)-th population's updates on its cores, the SOPs its
    spikes cause on the receiving cores and the packets it sends; wave 0: what is left of each
    core's counters (input SOPs, the host's packets, dense MACs). Summed over the waves it is
    ``trace.counters["cycles"]``."""
    from scipy import sparse

    timing = program.target.timing
    steps, batch = trace.latency_cycles.shape
    frames, n, cores = steps * batch, program.neurons, program.cores
    route_source = np.repeat(np.arange(program.sources), np.diff(program.route_indptr))
    on = route_source < n
    synapses_to = sparse.csr_matrix((program.route_synapses[on].astype(np.float64), (route_source[on], program.route_core[on])), shape=(n, cores))
    packets_from = sparse.csr_matrix((np.diff(program.route_indptr)[:n].astype(np.float64), (np.arange(n), program.core_of)), shape=(n, cores))
    sops, packets = (trace.counters[name].reshape(frames, cores).copy() for name in ("sops", "packets"))
    ns = np.zeros((len(program.populations) + 1, frames, cores))
    for wave, pop in enumerate(program.populations, start=1):
        rows = slice(pop.offset, pop.offset + pop.size)
        spikes = sparse.csr_matrix(trace.spikes[pop.name].reshape(frames, pop.size)).astype(np.float64)
        wave_sops = (spikes @ synapses_to[rows]).toarray()
        wave_packets = (spikes.sign() @ packets_from[rows]).toarray()  # one packet per spiking source and destination core
        sops -= wave_sops
        packets -= wave_packets
        updates = np.bincount(program.core_of[rows], minlength=cores)
        ns[wave] = wave_sops * timing.synaptic_op_ns + wave_packets * timing.spike_packet_ns + updates * timing.neuron_update_ns
    ns[0] = (sops + trace.counters["macs"].reshape(frames, cores)) * timing.synaptic_op_ns + packets * timing.spike_packet_ns
    return timing.cycles(1.0) * ns


def wave_table(program: Program, busy: np.ndarray, latency: np.ndarray) -> pd.DataFrame:
    """One row per wave from ``busy`` (:func:`wave_busy_cycles`) and the steps' ``latency``
    cycles: the columns of :data:`WAVE_COLUMNS` (module docstring, "Waves")."""
    waves, frames, cores = busy.shape
    peak = busy.max(axis=2)
    wave_of = np.repeat(np.arange(waves), frames)
    steps_led = np.bincount(wave_of * cores + busy.argmax(axis=2).ravel(), weights=(peak > 0).ravel(),
                            minlength=waves * cores).reshape(waves, cores)
    led = steps_led.max(axis=1) > 0
    per_core = busy.sum(axis=1)
    cores_busy = (per_core > 0).sum(axis=1)
    busy_cycles = peak.sum(axis=1)
    mean_busy = per_core.sum(axis=1) / np.maximum(cores_busy, 1)
    run = latency.sum()
    return _tidy(pd.DataFrame({
        "wave": np.arange(waves), "population": [INPUT_ROW] + [p.name for p in program.populations], "cores_busy": cores_busy,
        "critical_core": np.where(led, steps_led.argmax(axis=1), np.nan), "critical_steps": steps_led.max(axis=1) / frames,
        "busy_cycles": busy_cycles, "busy_cycles_per_step": busy_cycles / frames,
        "imbalance": busy_cycles / np.where(mean_busy > 0, mean_busy, np.nan),
        "step_share": busy_cycles / run if run > 0 else np.nan,
    })[WAVE_COLUMNS])


def critical_core(program: Program, busy: np.ndarray, latency: np.ndarray, waves: pd.DataFrame) -> dict[str, Any]:
    """``step_timing``, ``critical_core`` and ``critical_core_share`` (module docstring) under the
    timing model in force, from ``busy`` (:func:`wave_busy_cycles`) and the steps' ``latency``."""
    timing, run = program.target.timing, latency.sum()
    if timing.step_model == "waves" and not program.target.neuron.synaptic_delay:
        row = waves.loc[waves["busy_cycles"].idxmax()]  # the largest step_share, also where the target has no timing
        return {"step_timing": "sequential waves", "critical_core": row["critical_core"], "critical_core_share": row["step_share"]}
    work = busy.sum(axis=0)
    core = int(np.bincount(work.argmax(axis=1), minlength=program.cores).argmax())
    return {"step_timing": "pipelined waves" if timing.step_model == "waves" else timing.step_model, "critical_core": core,
            "critical_core_share": float(work.max(axis=1).sum() / run) if run > 0 else None}


def _used(cls: type, value: Any) -> list[dataclasses.Field]:
    """The fields of an Energy or Timing table, less the optional ones left at their default
    (so a target that does not use them reports as before)."""
    return [f for f in dataclasses.fields(cls) if f.default is dataclasses.MISSING or getattr(value, f.name) != f.default]


def step_latency_cycles(program: Program, trace: Trace, inputs: Mapping[str, np.ndarray] | None = None) -> np.ndarray:
    """Latency of every step and sample ``[T, B]`` in cycles under ``program.target.timing.step_model``.

    "waves": ``trace.latency_cycles``. The other two models give each core two pipelines
    that run side by side, as SANA-FE's cores do: one updates the core's neurons in order and
    sends their packets, the other receives packets. Per step, sample and core::

        send      = neurons * neuron_update_ns + active * neuron_update_active_ns
                    + spikes * spike_generated_ns + packets sent * spike_packet_ns
        service   = message_in_ns + synapses * synaptic_op_ns       (one received packet)

    "core_pipelines" (SANA-FE's "simple" model): ``step = max over cores of
    max(send, sum of service) + barrier``. "message_fifo" (SANA-FE's "detailed" model): a
    neuron's packets leave when the sending pipeline reaches it
    (the updates before it, then ``spike_packet_ns`` per packet), arrive after their route
    (``hops_ew * hop_east_west_ns + hops_ns * hop_north_south_ns``) and queue first come,
    first served at the receiving core in order of sending; with arrivals a and services s,
    packet i finishes at ``S_i + max over j <= i of (a_j - S_{j-1})``, S the running sum of s.
    ``step = max(last neuron update of any core, last packet served) + barrier``. Dense-input
    MACs take ``synaptic_op_ns`` each on the receiving pipeline (in "message_fifo" a lower
    bound on the step, not queued with the packets). With
    ``timing.link_buffer_packets`` > 0 packets also wait for SANA-FE's congestion estimate
    (:func:`_congested_finish`, an event loop: about 6 us per packet). The trace
    counts active updates per core, not per neuron, so a silent neuron is taken as active
    with its core's share of active silent neurons. The host sends the input packets from
    tile (0, 0), ``spike_packet_ns`` each: in input order when ``inputs`` (the run's inputs
    ``{name: [T, B, ...]}``) are given, else in order of destination core.
    """
    timing = program.target.timing
    if timing.step_model == "waves":
        return trace.latency_cycles
    from scipy import sparse

    steps, batch = trace.latency_cycles.shape
    frames, n, cores = steps * batch, program.neurons, program.cores
    spikes = np.zeros((frames, n))
    for pop in program.populations:
        spikes[:, pop.offset:pop.offset + pop.size] = trace.spikes[pop.name].reshape(frames, pop.size)
    routes = np.diff(program.route_indptr)[:n]
    route_source = np.repeat(np.arange(n), routes)
    route_core = program.route_core[: route_source.size]
    on_core = sparse.csr_matrix((np.ones(n), (np.arange(n), program.core_of)), shape=(n, cores))
    to_core = sparse.csr_matrix((np.ones(route_source.size), (route_source, route_core)), shape=(n, cores))
    to_core_synapses = sparse.csr_matrix((program.route_synapses[: route_source.size].astype(np.float64), (route_source, route_core)), shape=(n, cores))
    counter = lambda name: trace.counters[name].reshape(frames, cores)  # noqa: E731
    emitted, sent = spikes @ on_core, (spikes * routes) @ on_core
    host = counter("packets") - sent  # packets on a core's counter that it did not send came from the host
    host_sops = counter("sops") - spikes @ to_core_synapses
    neurons = np.bincount(program.core_of, minlength=cores)
    active = counter("updates_active")
    send = (neurons * timing.neuron_update_ns + active * timing.neuron_update_active_ns
            + emitted * timing.spike_generated_ns + sent * timing.spike_packet_ns)
    host_send = host.sum(axis=1) * timing.spike_packet_ns
    tiles = np.unique(np.stack([program.core_row, program.core_col]), axis=1).shape[1]
    macs = counter("macs") * timing.synaptic_op_ns  # dense-input MACs on the receiving pipeline, as the simulator times them
    if timing.step_model == "core_pipelines":
        receive = (spikes @ to_core + host) * timing.message_in_ns + counter("sops") * timing.synaptic_op_ns + macs
        step_ns = np.maximum(np.maximum(send, receive).max(axis=1), host_send)
    else:
        step_ns = np.maximum(np.maximum(send, macs).max(axis=1), host_send)
        step_ns = np.maximum(step_ns, _fifo_finish(program, timing, spikes, active, emitted, host, host_sops, _input_events(program, inputs, frames)))
    return timing.cycles(1.0) * (step_ns + timing.barrier_ns(tiles)).reshape(steps, batch)


def _fifo_finish(program: Program, timing: Timing, spikes: np.ndarray, active: np.ndarray, emitted: np.ndarray,
                 host: np.ndarray, host_sops: np.ndarray, input_events: np.ndarray | None) -> np.ndarray:
    """The time the last received packet of each frame is served (see :func:`step_latency_cycles`), ``[frames]``."""
    frames, n = spikes.shape
    cores = program.cores
    core = program.core_of.astype(np.int64)
    routes = np.diff(program.route_indptr)[:n]
    neurons = np.bincount(core, minlength=cores)
    # silent neurons: each counted active with its core's share of active silent neurons
    silent_share = np.clip((active - emitted) / np.maximum(neurons - emitted, 1), 0.0, 1.0)
    fired = spikes > 0
    update = timing.neuron_update_ns + timing.neuron_update_active_ns * np.where(fired, 1.0, silent_share[:, core])
    own = update + spikes * (timing.spike_generated_ns + routes * timing.spike_packet_ns)
    order = np.lexsort((np.arange(n), core))  # each core's neurons in id order, as SANA-FE updates them
    running = np.cumsum(own[:, order], axis=1)
    first = np.searchsorted(core[order], np.arange(cores))
    core_start = np.concatenate([np.zeros((frames, 1)), running], axis=1)[:, first]
    before = np.empty_like(running)
    before[:, order] = running - own[:, order] - core_start[:, core[order]]  # work of the core before each neuron

    f, src = np.nonzero(fired)
    count = routes[src]
    entry = np.repeat(program.route_indptr[src], count) + (np.arange(int(count.sum())) - np.repeat(np.cumsum(count) - count, count))
    k = entry - np.repeat(program.route_indptr[src], count)  # the packet's rank among its neuron's packets
    msg_frame = np.repeat(f, count)
    msg_src = np.repeat(src, count)
    leave = (before[msg_frame, msg_src] + update[msg_frame, msg_src] + timing.spike_generated_ns
             + (k + 1) * timing.spike_packet_ns)
    dest = program.route_core[entry].astype(np.int64)
    sender = core[msg_src]
    hop_ns = (np.abs(program.core_col[dest] - program.core_col[sender]) * timing.hop_east_west_ns
              + np.abs(program.core_row[dest] - program.core_row[sender]) * timing.hop_north_south_ns)
    service = timing.message_in_ns + program.route_synapses[entry] * timing.synaptic_op_ns

    if input_events is not None:  # each spiking input in order sends one packet per destination core
        hf, local = np.nonzero(input_events)
        source = local + n
        per_input = np.diff(program.route_indptr)[source] * input_events[hf, local]
        h_entry = np.repeat(program.route_indptr[source], per_input) + (np.arange(int(per_input.sum())) - np.repeat(np.cumsum(per_input) - per_input, per_input))
        h_frame = np.repeat(hf, per_input)
        rank = np.arange(h_frame.size) - np.searchsorted(h_frame, h_frame)
        h_leave = (rank + 1) * timing.spike_packet_ns
        h_dest = program.route_core[h_entry].astype(np.int64)
        h_service = timing.message_in_ns + program.route_synapses[h_entry] * timing.synaptic_op_ns
    else:  # in order of destination core
        hf, hd = np.nonzero(host > 0)
        per_core = host[hf, hd].astype(np.int64)
        h_frame, h_dest = np.repeat(hf, per_core), np.repeat(hd, per_core)
        rank = np.arange(h_frame.size) - np.searchsorted(h_frame, h_frame)
        h_leave = (rank + 1) * timing.spike_packet_ns
        h_service = timing.message_in_ns + (host_sops[hf, hd] / host[hf, hd]).repeat(per_core) * timing.synaptic_op_ns
    h_hops = (program.core_col[h_dest] * timing.hop_east_west_ns + program.core_row[h_dest] * timing.hop_north_south_ns)

    frame = np.concatenate([msg_frame, h_frame])
    leave = np.concatenate([leave, h_leave])
    dest = np.concatenate([dest, h_dest])
    service = np.concatenate([service, h_service])
    if timing.link_buffer_packets:
        host_slot = program.target.chip.cores_per_tile  # the host sits beside tile (0, 0)'s cores
        sender = np.concatenate([sender, np.full(h_frame.size, cores)])
        coords = np.stack([np.r_[program.core_col, 0], np.r_[program.core_row, 0], np.r_[program.core_slot, host_slot]])
        return _congested_finish(timing, frames, cores, frame, sender, leave, dest, service, coords)
    arrive = leave + np.concatenate([hop_ns, h_hops])
    queue = frame * cores + dest
    pick = np.lexsort((leave, queue))
    queue, arrive, service = queue[pick], arrive[pick], service[pick]
    served = np.cumsum(service)
    starts = np.r_[0, np.nonzero(np.diff(queue))[0] + 1] if queue.size else np.zeros(0, np.int64)
    segment = np.zeros(queue.size, np.int64)
    segment[starts[1:]] = 1
    segment = np.cumsum(segment)
    served -= np.repeat(np.r_[0.0, served[starts[1:] - 1]] if starts.size else np.zeros(0), np.diff(np.r_[starts, queue.size]))
    slack = arrive - (served - service)  # a_j - S_{j-1}
    big = 4.0 * (np.abs(slack).max(initial=0.0) + 1.0)
    finish = served + np.maximum.accumulate(slack + segment * big) - segment * big
    last = np.zeros(frames)
    np.maximum.at(last, queue // cores, finish)
    return last


def _input_events(program: Program, inputs: Mapping[str, np.ndarray] | None, frames: int) -> np.ndarray | None:
    """Spike input events ``[frames, sources - neurons]`` by source id, or None without inputs."""
    if inputs is None:
        return None
    events = np.zeros((frames, program.sources - program.neurons), np.int64)
    for port in program.inputs:
        if port.encoding == "spikes":
            counts = quantize_input(port, np.asarray(inputs[port.name]), program.target.neuron.max_input_events)
            start = program.input_offsets[port.name] - program.neurons
            events[:, start:start + port.size] = counts.reshape(frames, port.size)
    return events


def _route_links(col: int, row: int, slot: int, dcol: int, drow: int) -> list[tuple[int, int, int]]:
    """The (column, row, link) entries a packet occupies under dimension-order routing, as
    SANA-FE's scheduler counts them: the sending core's output link, then each tile's link
    in the direction of travel, ending in the destination tile (links 0-3: east, west,
    north, south; 4 + slot: a core's own link)."""
    links, direction = [], 4 + slot
    step = 1 if dcol > col else -1
    for x in range(col, dcol, step):
        links.append((x, row, 4 + slot) if x == col else (x, row, 0 if step > 0 else 1))
        direction = 0 if step > 0 else 1
    step = 1 if drow > row else -1
    for y in range(row, drow, step):
        links.append((dcol, y, 4 + slot) if (col == dcol and y == row) else (dcol, y, direction))
        direction = 2 if step > 0 else 3
    links.append((dcol, drow, 4 + slot) if (col, row) == (dcol, drow) else (dcol, drow, direction))
    return links


def _congested_finish(timing: Timing, frames: int, cores: int, frame: np.ndarray, sender: np.ndarray, leave: np.ndarray,
                      dest: np.ndarray, service: np.ndarray, coords: np.ndarray) -> np.ndarray:
    """:func:`_fifo_finish` with SANA-FE's congestion estimate (``timing.link_buffer_packets`` > 0).

    Packets are taken in order of sending. A packet in flight (sent, not yet received) adds
    ``1 / (hops + 2)`` to every link of its route; a new packet's route holds ``m`` = the sum
    over its links; with ``mu`` the mean service time of the packets in flight it waits
    ``(m - (hops + 1) * link_buffer_packets) * mu`` before leaving when that is positive (and
    so does every later packet of its sender), and spends ``max(route time, m * mu / (hops + 1))``
    in the network. An event loop in Python: the estimate depends on the order of events.
    """
    import heapq

    last = np.zeros(frames)
    order = np.lexsort((leave, sender, frame))
    frame, sender, leave, dest, service = frame[order], sender[order], leave[order], dest[order], service[order]
    bounds = np.searchsorted(frame, np.arange(frames + 1))
    buffer = timing.link_buffer_packets
    rows, slots = int(coords[1].max()) + 1, int(coords[2].max()) + 1
    paths: dict[tuple[int, int], tuple[list[int], int, float, float]] = {}  # (sender, receiver) -> links, hops, route ns, share

    def path(s: int, d: int) -> tuple[list[int], int, float, float]:
        col, row, slot = (int(v) for v in coords[:, s])
        dcol, drow = int(coords[0, d]), int(coords[1, d])
        links = [(x * rows + y) * (4 + slots) + k for x, y, k in _route_links(col, row, slot, dcol, drow)]
        route_ns = abs(dcol - col) * timing.hop_east_west_ns + abs(drow - row) * timing.hop_north_south_ns
        return links, len(links) - 1, route_ns, 1.0 / (len(links) + 1)

    for f in range(frames):
        lo, hi = bounds[f], bounds[f + 1]
        if lo == hi:
            continue
        snd, lv, dst, srv = (a[lo:hi].tolist() for a in (sender, leave, dest, service))
        starts = [0] + [i for i in range(1, len(snd)) if snd[i] != snd[i - 1]]
        ends = starts[1:] + [len(snd)]
        ready = [(lv[a], a, b) for a, b in zip(starts, ends)]
        heapq.heapify(ready)
        density = [0.0] * (int(coords[0].max()) + 1) * rows * (4 + slots)
        in_flight: list[tuple[float, int]] = []
        finished = [0.0] * cores
        mean, count, latest = 0.0, 0, 0.0
        while ready:
            sent, i, end = heapq.heappop(ready)
            if sent > latest:
                latest = sent
            while in_flight and in_flight[0][0] <= sent:  # packets received by now leave the network
                j = heapq.heappop(in_flight)[1]
                links, _, _, share = paths[snd[j], dst[j]]
                for link in links:
                    density[link] -= share
                mean = mean + (mean - srv[j]) / (count - 1) if count > 1 else 0.0
                count -= 1
            d = dst[i]
            key = (snd[i], d)
            if key not in paths:
                paths[key] = path(*key)
            links, hops, route_ns, share = paths[key]
            m = sum(density[link] for link in links)
            if m > (hops + 1) * buffer:
                sent += (m - (hops + 1) * buffer) * mean
            earliest = sent + max(route_ns, m * mean / (hops + 1))
            received = max(finished[d], earliest)
            finished[d] = received + srv[i]
            if finished[d] > latest:
                latest = finished[d]
            for link in links:
                density[link] += share
            mean += (srv[i] - mean) / (count + 1)
            count += 1
            heapq.heappush(in_flight, (received, i))
            if i + 1 < end:
                heapq.heappush(ready, (sent + (lv[i + 1] - lv[i]), i + 1, end))
        last[f] = latest
    return last


def _model_value(program: Program, key: str) -> Any:
    """``alpha`` or ``gain`` from the program metadata, else the common value of the LIF populations."""
    meta = program.metadata
    for place in (meta, meta.get("source") if isinstance(meta.get("source"), dict) else {}):
        if key in place:
            return place[key]
    values = {getattr(p, key) for p in program.populations if p.kind == "lif"}
    return values.pop() if len(values) == 1 else None


def _totals(program: Program, trace: Trace, target: Target, layers: pd.DataFrame, per_core: dict, frames: int,
            latency: np.ndarray, critical: dict[str, Any]) -> dict[str, Any]:
    e, neuron = target.energy, target.neuron
    steps, batch = trace.latency_cycles.shape
    t: dict[str, Any] = {
        "model": program.metadata.get("model"), "target": target.name,
        "alpha": _model_value(program, "alpha"), "gain": _model_value(program, "gain"),
        "steps": steps, "batch": batch, "frames": frames,
        "neurons": program.neurons, "cores": program.cores, "chips": int(np.unique(program.core_chip).size),
    }
    mapped = program.metadata.get("partition", {})
    t |= {"objective": mapped.get("objective"), "cores_lower_bound": mapped.get("lower_bound"), "cores_bound_resource": mapped.get("bound_resource"),
          "multicast_cost": mapped.get("connectivity_cost")}
    busy = per_core["cycles"].astype(np.float64)
    t["busiest_core"] = int(np.argmax(busy))
    t["busiest_core_share"] = float(busy.max() / busy.mean()) if busy.mean() > 0 else None
    t |= critical
    for key in ("synapses", "synapses_nonzero", "memory_weight_bits", "memory_state_bits", "memory_routing_bits", "memory_bits", "spikes"):
        t[key] = layers[key].sum()
    t["rate"] = t["spikes"] / (program.neurons * frames)
    counters = {"sops": "sops", "sops_nonzero": "sops_nonzero", "dense_macs": "macs", "updates_active": "updates_active",
                "updates_inactive": "updates_inactive", "packets": "packets", "hops_ew": "hops_ew", "hops_ns": "hops_ns"}
    for key, counter in counters.items():
        t[key] = per_core[counter].sum()
    t["sops_weights"] = layers["sops_weights"].sum()
    t["sops_pool"] = t["sops"] - t["sops_weights"]
    t["sops_pool_share"] = t["sops_pool"] / t["sops"] if t["sops"] else None
    for key in ("sops", "sops_nonzero", "sops_pool", "sops_weights", "dense_macs"):
        t[f"{key}_per_step"] = t[key] / frames
    loads = route(program.placement(), program.target.chip, trace.core_packets[: program.cores])
    t["max_link_load"] = loads.max_link_load
    t["max_link_load_per_step"] = loads.max_link_load / frames
    t["macs_per_step"] = sum(int(v) for v in program.metadata.get("cnn_macs_per_step", {}).values())
    t["macs"] = t["macs_per_step"] * frames
    t["sops_over_macs"] = t["sops"] / t["macs"] if t["macs"] else None
    t["sops_weights_over_macs"] = t["sops_weights"] / t["macs"] if t["macs"] else None
    clock_mhz = program.target.timing.clock_mhz
    t["run_time_us"] = latency.sum() / clock_mhz
    for stem, figure in _ENERGY_TERMS.items():
        t[f"energy_{stem}_pj"] = t[stem] * getattr(e, figure)
    t["energy_static_pj"] = e.static_power_mw * t["run_time_us"] * 1e3
    if e.spike_generated_pj > 0:
        t["energy_spikes_pj"] = t["spikes"] * e.spike_generated_pj
    t["energy_pj"] = sum(t.get(f"energy_{stem}_pj", 0.0) for stem in (*_ENERGY_TERMS, "static", "spikes"))
    t["energy_per_step_pj"] = t["energy_pj"] / frames
    t["latency_cycles"] = latency.mean()
    t["latency_max_cycles"] = latency.max()
    t["latency_us"] = t["latency_cycles"] / clock_mhz
    t["weight_read_cnn_pj"] = SRAM_READ_PJ * CNN_WEIGHT_BITS / SRAM_READ_BITS
    t["weight_read_snn_pj"] = SRAM_READ_PJ * neuron.weight_bits / SRAM_READ_BITS
    t["cnn_compute_pj"] = t["macs"] * e.mac_pj
    t["snn_compute_pj"] = t["sops"] * e.ac_pj + t["dense_macs"] * e.mac_pj
    t["cnn_memory_pj"] = t["cnn_compute_pj"] + t["macs"] * t["weight_read_cnn_pj"]
    t["snn_memory_pj"] = t["snn_compute_pj"] + (t["sops"] + t["dense_macs"]) * t["weight_read_snn_pj"]
    order = list(totals_schema())
    return {key: _native(t[key]) for key in sorted(t, key=order.index)}


def write_report(report: CostReport, outdir: str | os.PathLike) -> Path:
    """Write report.md, layers.csv, cores.csv, totals.csv, comparison.csv and, last,
    report.json into ``outdir`` (created), each atomically; return ``outdir``."""
    outdir = Path(outdir)
    if outdir.exists() and not outdir.is_dir():
        raise SnnmapError(f"report folder {outdir} is a file; pass a folder path for the report")
    report.to_csv(outdir)
    atomic_write(outdir / "report.md", lambda handle: handle.write(report.to_markdown()), "w")
    document = report.to_json()
    text = json.dumps({**document, "json_sha256": document_sha256(document)}, indent=1, allow_nan=False)
    atomic_write(outdir / "report.json", lambda handle: handle.write(text + "\n"), "w")
    return outdir


def load_report(outdir: str | os.PathLike) -> dict[str, Any]:
    """Read ``outdir/report.json`` (or that file itself), checking its schema name, version and
    checksum (a version-1 report, from before the checksum, is read unchecked)."""
    path = Path(outdir)
    path = path / "report.json" if path.is_dir() else path
    if not path.is_file():
        raise SnnmapError(f"no report at {outdir} ({path} does not exist); pass a folder written by 'snnmap compile -o OUTDIR'")
    try:
        document = json.loads(path.read_text(encoding="utf-8"))
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as exc:
        raise SnnmapError(f"{path} is not a readable JSON report ({type(exc).__name__}); write the report again") from None
    found = (document.get("schema"), document.get("version")) if isinstance(document, dict) else (None, None)
    if found not in ((FORMAT, 1), (FORMAT, VERSION)):
        raise SnnmapError(f"{path} has schema {found[0]!r} version {found[1]!r}, expected {FORMAT!r} version {VERSION}; "
                          "write the report again with this snnmap")
    if found[1] == VERSION and document.get("json_sha256") != document_sha256(document):
        what = "has no checksum" if "json_sha256" not in document else "does not match its checksum"
        raise SnnmapError(f"{path}: the report {what} (edited or damaged); write it again with 'snnmap compile' "
                          "(or restore the file)")
    return {k: v for k, v in document.items() if k != "json_sha256"}


def _tidy(frame: pd.DataFrame) -> pd.DataFrame:
    """Float columns that hold whole numbers become int64."""
    for column in frame.columns:
        values = frame[column].to_numpy()
        if values.dtype.kind == "f" and np.isfinite(values).all() and (values == np.rint(values)).all() and np.all(np.abs(values) < 2**53):
            frame[column] = values.astype(np.int64)
    return frame


def _native(value: Any) -> Any:
    """Plain JSON values: numpy scalars to int/float/bool, NaN and inf to None, containers recursively."""
    if isinstance(value, dict):
        return {str(k): _native(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [_native(v) for v in value]
    if isinstance(value, (bool, np.bool_)):
        return bool(value)
    if isinstance(value, (int, np.integer)):
        return int(value)
    if isinstance(value, (float, np.floating)):
        value = float(value)
        return value if math.isfinite(value) else None
    return value


def _records(frame: pd.DataFrame) -> list[dict[str, Any]]:
    return [_native(dict(zip(frame.columns, row))) for row in frame.itertuples(index=False, name=None)]


def _fmt(value: Any) -> str:
    if value is None or (isinstance(value, float) and not math.isfinite(value)):
        return ""
    if isinstance(value, (bool, np.bool_, str)):
        return str(value)
    if isinstance(value, (int, np.integer)):
        return f"{int(value):,}"
    value = float(value)
    if value.is_integer() and abs(value) < 2**53:
        return f"{int(value):,}"
    return f"{value:,.0f}" if abs(value) >= 1e4 else f"{value:.4g}"


def _table(frame: pd.DataFrame) -> str:
    """A GitHub Markdown table with numbers formatted for reading."""
    return frame.map(_fmt).to_markdown(index=False, disable_numparse=True)
