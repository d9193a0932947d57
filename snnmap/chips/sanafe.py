"""SANA-FE 2.2.9 (pip package ``sanafe``, the ``sanafe`` extra): run a compiled Program on
SANA-FE's calibrated Loihi model and read back spikes, energy and latency per step.

:func:`sanafe_architecture` writes SANA-FE's bundled Loihi architecture file
(``sanafe/examples/loihi.yaml``: every price and latency, the synchronisation table) onto
the target's mesh (``chip.mesh_rows`` x ``chip.mesh_cols`` tiles of ``chip.cores_per_tile``
cores; SANA-FE numbers tile ``col * mesh_rows + row``, x = column, y = row) plus one host
core in tile (0, 0) that holds the input neurons (SANA-FE's ``input`` soma, free), so
input spikes enter the mesh where snnmap's host packets do.

:func:`run_sanafe` builds SANA-FE's network from exactly the program's synapses (weights
``w * 2**e``), thresholds, biases, leaks and placement, in units of 1/64: SANA-FE's
leaky_integrate_fire computes ``v = trunc64(v * leak) + bias + input`` with ``trunc64`` a
truncation toward zero to a multiple of 1/64, so a snnmap membrane v is SANA-FE's 64 v and
the multiplicative leak ``trunc(v d / 2**decay_bits)`` is reproduced exactly. SANA-FE fires
on ``v > threshold`` and resets to 0: a ``>=`` threshold t becomes ``t - 1/2``. It has no
saturation, so spikes agree while no membrane reaches the state bounds.

SANA-FE delivers every spike one step later (inputs included), so its step ``i + 1`` holds
snnmap's step ``i`` of the populations: the run takes T + 1 steps, biases switch on after
step 0, and the figures returned are aligned to snnmap's steps (see :class:`SanafeRun`).
"""

from __future__ import annotations

import dataclasses
import importlib.util
import os
import tempfile
import time
from collections.abc import Mapping
from dataclasses import dataclass
from importlib import resources

import numpy as np

from snnmap.compilers.program import Program
from snnmap.encoding import check_inputs, quantize_input
from snnmap.errors import SnnmapError
from snnmap.hw_models.target import Target, load_target

INSTALL = "pip install 'snnmap[sanafe]' (SANA-FE 2.2.9 and PyYAML)"
SCALE = 64.0  # SANA-FE's Loihi LIF quantizes the membrane to 1/64


@dataclass(frozen=True, eq=False)
class SanafeRun:
    """A SANA-FE run aligned to snnmap's steps ``t = 0..T-1``.

    ``spikes[pop]`` ``[T, *shape]``: SANA-FE's spikes of step t + 1. ``energy_pj`` per term
    (``synapse``, ``soma``, ``network``, ``total``) over the run, less step 0's soma term
    (the updates of a step -1 that snnmap does not have). ``latency_ns`` ``[T]``: SANA-FE's
    sim time of steps 1..T. ``counts``: totals of ``spikes`` (populations only), ``packets``,
    ``hops``; ``wall_s``: seconds spent in ``SpikingChip.sim``.
    """

    spikes: dict[str, np.ndarray]
    energy_pj: dict[str, float]
    latency_ns: np.ndarray
    counts: dict[str, int]
    wall_s: float
    steps: int


def _no_aliases():
    import yaml

    class NoAliases(yaml.SafeDumper):
        def ignore_aliases(self, data) -> bool:  # SANA-FE's YAML reader resolves no anchors
            return True

    return NoAliases


def _sanafe():
    try:
        import sanafe
    except ImportError:
        raise SnnmapError(f"SANA-FE is not installed; {INSTALL}") from None
    if importlib.util.find_spec("yaml") is None:  # SANA-FE reads its architecture file with PyYAML
        raise SnnmapError(f"PyYAML, which SANA-FE needs, is not installed; {INSTALL}")
    return sanafe


def loihi_architecture_file() -> dict:
    """SANA-FE's bundled Loihi architecture file, parsed."""
    _sanafe()
    import yaml

    return yaml.safe_load(resources.files("sanafe.examples").joinpath("loihi.yaml").read_text(encoding="utf-8"))


def sanafe_architecture(program: Program, host_inputs: int) -> dict:
    """SANA-FE's Loihi core, tile and sync prices on the program's mesh, plus a host core
    in tile 0 with ``host_inputs`` input somas; core names are ``c<snnmap core>`` and ``host``."""
    chip = program.target.chip
    if np.any(program.core_chip != 0):
        raise SnnmapError("the program spans several chips, SANA-FE's Loihi file models one; compile onto one chip (fewer cores)")
    loihi = loihi_architecture_file()["architecture"]
    tile, core = loihi["tile"][0], loihi["tile"][0]["core"][0]
    lif = next(s for s in core["soma"] if s["attributes"]["model"] == "leaky_integrate_fire")
    free_input = next(s for s in core["soma"] if s["attributes"]["model"] == "input")
    units = {k: core[k] for k in ("axon_in", "dendrite", "synapse", "axon_out")}
    index = {(int(r), int(c), int(s)): k for k, (r, c, s) in enumerate(zip(program.core_row, program.core_col, program.core_slot))}
    tiles = []
    for col in range(chip.mesh_cols):
        for row in range(chip.mesh_rows):
            cores = [{"name": f"c{index[row, col, slot]}" if (row, col, slot) in index else f"free_{row}_{col}_{slot}",
                      "attributes": core["attributes"], "soma": [lif], **units} for slot in range(chip.cores_per_tile)]
            if row == col == 0:
                host_soma = {"name": f"host_input[0..{max(host_inputs, 1) - 1}]", "attributes": free_input["attributes"]}
                cores.append({"name": "host", "attributes": {**core["attributes"], "max_neurons_supported": max(host_inputs, 1)},
                              "soma": [host_soma], **units})
            tiles.append({"name": f"tile_{row}_{col}", "attributes": tile["attributes"], "core": cores})
    attributes = {**loihi["attributes"], "width": chip.mesh_cols, "height": chip.mesh_rows}
    return {"architecture": {"name": "snnmap_loihi", "attributes": attributes, "tile": tiles}}


def _check(program: Program) -> None:
    spec = program.target.neuron
    problems = []
    if program.dense:
        problems.append("a dense (real-valued) input; map a spike-input network")
    if spec.synaptic_delay != 1:
        problems.append("synaptic_delay 0; SANA-FE delays every spike one step, use a target with synaptic_delay = 1")
    if spec.decay not in ("multiplicative", "none"):
        problems.append(f"decay {spec.decay!r}; SANA-FE's LIF leak is multiplicative")
    if spec.decay == "multiplicative" and spec.rounding != "toward_zero":
        problems.append("rounding 'floor'; SANA-FE truncates the leaked membrane toward zero")
    if spec.reset != "zero" or spec.max_spikes_per_step != 1:
        problems.append("a subtractive or multi-spike reset; SANA-FE's LIF spikes once and resets to 0")
    if spec.max_input_events != 1:
        problems.append("input event counts above 1; SANA-FE's input neurons spike at most once a step")
    if any(p.current_decay is not None for p in program.populations):
        problems.append("a synaptic current; SANA-FE does not round the decayed current as snnmap does")
    if problems:
        raise SnnmapError(f"SANA-FE cannot run this program: {problems[0]}")


def run_sanafe(program: Program, inputs: Mapping[str, np.ndarray], *, timing_model: str = "detailed") -> SanafeRun:
    """Run ``program`` on SANA-FE for ``inputs`` ``{name: [T, 1, *shape]}`` (one sample) under
    SANA-FE's ``timing_model`` ("simple", "detailed" or "cycle")."""
    sanafe = _sanafe()
    import yaml

    _check(program)
    ports = {port.name: port for port in program.inputs}
    steps, batch = check_inputs(ports, inputs, program.target.neuron.max_input_events)
    if batch != 1:
        raise SnnmapError(f"SANA-FE runs one sample at a time, got a batch of {batch}; pass [T, 1, ...] inputs")
    spikes_in = {name: quantize_input(port, np.asarray(inputs[name]), program.target.neuron.max_input_events).reshape(steps, -1) > 0 for name, port in ports.items()}
    n_inputs = sum(port.size for port in program.inputs)

    arch_doc = sanafe_architecture(program, n_inputs)
    with tempfile.TemporaryDirectory() as folder:
        path = os.path.join(folder, "arch.yaml")
        with open(path, "w", encoding="utf-8") as handle:
            yaml.dump(arch_doc, handle, Dumper=_no_aliases(), sort_keys=False)
        arch = sanafe.load_arch(path)
    cores = {c.name.removesuffix("[0]"): c for c in arch.cores()}  # SANA-FE appends an index to unreplicated names
    net = sanafe.Network()
    groups, host_unit = {}, 0
    for port in program.inputs:
        group = net.create_neuron_group(f"in:{port.name}", port.size)
        train = np.vstack([spikes_in[port.name], np.zeros((1, port.size), bool)])  # T + 1 SANA-FE steps
        for i, neuron in enumerate(group.neurons):
            neuron.set_attributes(soma_hw_name=f"host_input[{host_unit}]", model_attributes={"spikes": train[:, i].tolist()})
            neuron.map_to_core(cores["host"])
            host_unit += 1
        groups[f"in:{port.name}"] = (group, program.input_offsets[port.name], port.size)
    spec = program.target.neuron
    half = 0.5 if spec.threshold_compare == ">=" else 0.0
    for pop in program.populations:
        lo, hi = pop.offset, pop.offset + pop.size
        threshold = (program.threshold[lo:hi] - half) / SCALE if pop.kind != "readout" else np.full(pop.size, 1e30)
        leak = pop.decay / 2**spec.decay_bits if spec.decay == "multiplicative" else 1.0
        group = net.create_neuron_group(pop.name, pop.size, soma_hw_name=_lif_name(arch_doc), log_spikes=True)
        for i, neuron in enumerate(group.neurons):
            neuron.set_attributes(model_attributes={"threshold": float(threshold[i]), "leak_decay": float(leak),
                                                    "reset": 0.0, "reset_mode": "hard", "bias": 0.0})
            neuron.map_to_core(cores[f"c{program.core_of[lo + i]}"])
        groups[pop.name] = (group, lo, pop.size)
    _connect(program, groups)

    chip = sanafe.SpikingChip(arch)
    try:
        chip.load(net)
    except sanafe.HardwareMappingError as exc:
        raise SnnmapError(f"SANA-FE cannot map the program ({str(exc).splitlines()[0]}); "
                          "compile onto a target whose cores fit SANA-FE's Loihi cores (1,024 neurons)") from None
    start = time.perf_counter()
    first = chip.sim(1, timing_model=timing_model, spike_trace=True, perf_trace=True)
    if np.any(program.bias):  # biases act from snnmap's step 0 on, i.e. SANA-FE's step 1
        mapped = chip.mapped_neuron_groups
        for pop in program.populations:
            bias = program.bias[pop.offset:pop.offset + pop.size] / SCALE
            for i in np.nonzero(bias)[0]:
                mapped[pop.name][int(i)].set_attributes(model_attributes={"bias": float(bias[i])})
    rest = chip.sim(steps, timing_model=timing_model, spike_trace=True, perf_trace=True)
    wall = time.perf_counter() - start
    return _aligned(program, first, rest, steps, wall)


def _lif_name(arch_doc: dict) -> str:
    """Name of the leaky_integrate_fire soma in the generated architecture."""
    return arch_doc["architecture"]["tile"][0]["core"][0]["soma"][0]["name"]


def _connect(program: Program, groups: dict) -> None:
    """One sparse connection call per (source group, target population) pair, weights w 2**e / 64."""
    source = np.repeat(np.arange(program.sources), np.diff(program.synapse_indptr))
    target = program.synapse_target.astype(np.int64)
    weight = np.ldexp(program.synapse_weight.astype(np.float64), program.synapse_shift) / SCALE
    names = list(groups)
    starts = np.array([groups[n][1] for n in names])
    order = np.argsort(starts)
    src_group = order[np.searchsorted(starts[order], source, side="right") - 1]
    pops = [n for n in names if not n.startswith("in:")]
    pop_starts = np.array([groups[n][1] for n in pops])
    dst_group = np.searchsorted(pop_starts, target, side="right") - 1
    for s in np.unique(src_group):
        for d in np.unique(dst_group[src_group == s]):
            pick = (src_group == s) & (dst_group == d)
            src, src_lo, _ = groups[names[s]]
            dst, dst_lo, _ = groups[pops[d]]
            pairs = list(zip((source[pick] - src_lo).tolist(), (target[pick] - dst_lo).tolist()))
            src.connect_neurons_sparse(dst, {"weight": weight[pick].tolist()}, pairs)


def _aligned(program: Program, first: dict, rest: dict, steps: int, wall: float) -> SanafeRun:
    spikes = {pop.name: np.zeros((steps, *pop.shape), np.int64) for pop in program.populations}
    flat = {name: value.reshape(steps, -1) for name, value in spikes.items()}
    for t, fired in enumerate(rest["spike_trace"]):  # SANA-FE step t + 1 = snnmap step t
        for address in fired:
            if address.group_name in flat:
                flat[address.group_name][t, address.neuron_offset] += 1
    perf0, perf = first["perf_trace"], rest["perf_trace"]
    energy = {term: 1e12 * (float(np.sum(perf[f"{term}_energy"])) + float(np.sum(perf0[f"{term}_energy"])))
              for term in ("synapse", "soma", "network", "total")}
    step0_soma = 1e12 * float(np.sum(perf0["soma_energy"]))
    energy["soma"] -= step0_soma
    energy["total"] -= step0_soma
    counts = {"spikes": int(sum(v.sum() for v in spikes.values())), "packets": int(first["packets_sent"] + rest["packets_sent"]),
              "hops": int(np.sum(perf0["hops"]) + np.sum(perf["hops"]))}
    return SanafeRun(spikes, energy, 1e9 * np.asarray(perf["sim_time"], np.float64), counts, wall, steps)


def sanafe_target(neurons_per_core: int | None = None) -> Target:
    """What SANA-FE's Loihi model computes: generic-core's neurons with the one-step delay
    between layers that SANA-FE has, priced and timed by the built-in ``loihi`` target
    (SANA-FE's Loihi architecture file), optionally with fewer neurons per core (more cores)."""
    base, priced = load_target("generic-core"), load_target("loihi")
    core = base.core if neurons_per_core is None else dataclasses.replace(base.core, neurons_per_core=neurons_per_core)
    sources = {k: v for k, v in base.sources.items() if not k.startswith(("energy", "timing"))}
    sources |= {k: v for k, v in priced.sources.items() if k.startswith(("energy", "timing"))}
    return dataclasses.replace(base, name="generic-core-sanafe", core=core, neuron=dataclasses.replace(base.neuron, synaptic_delay=1),
                               energy=priced.energy, timing=priced.timing, sources=sources,
                               description="generic-core's neurons with a one-step delay, priced by SANA-FE's Loihi file")


@dataclass(frozen=True)
class Comparison:
    """snnmap against SANA-FE on one program and input: per-term energy (pJ over the run),
    energy and latency per step, their ratios snnmap / SANA-FE, whether every spike agrees,
    each simulator's wall time (snnmap's ``simulate``, SANA-FE's ``sim``) and that of snnmap's
    cost report (its step latency model included)."""

    snnmap_pj: dict[str, float]
    sanafe_pj: dict[str, float]
    ratios: dict[str, float]
    energy_per_step_pj: tuple[float, float]
    latency_per_step_ns: tuple[float, float]
    spikes_equal: bool
    spikes: int
    wall_s: tuple[float, float]
    report_s: float


def compare(program: Program, inputs: Mapping[str, np.ndarray]) -> Comparison:
    """Simulate ``program`` on ``inputs`` (one sample, ``[T, 1, ...]``) with snnmap and SANA-FE
    and compare term by term: synaptic ops, neuron updates, spikes generated, messages, hops.

    SANA-FE's spike and message terms are its counts at the Loihi file's prices
    (``energy_spike_out``, ``energy_message_out``); its update term is its soma energy less
    the spike term, its hop term its network energy less the message term.
    """
    from snnmap.reports.cost import cost_report
    from snnmap.sim import simulate

    simulate(program, {name: value[:1] for name, value in inputs.items()})  # warm: the timed run does not pay for loading the kernels
    start = time.perf_counter()
    trace = simulate(program, inputs)
    wall = time.perf_counter() - start
    start = time.perf_counter()
    totals = cost_report(program, trace, inputs=inputs).totals
    report = time.perf_counter() - start
    run = run_sanafe(program, inputs)
    loihi = loihi_architecture_file()["architecture"]["tile"][0]["core"][0]
    spike_out = 1e12 * next(s for s in loihi["soma"] if s["attributes"]["model"] == "leaky_integrate_fire")["attributes"]["energy_spike_out"]
    message_out = 1e12 * loihi["axon_out"][0]["attributes"]["energy_message_out"]
    ours = {"synaptic_ops": totals["sops"] * program.target.energy.synaptic_op_pj,
            "neuron_updates": totals["energy_updates_active_pj"] + totals["energy_updates_inactive_pj"],
            "spikes": totals.get("energy_spikes_pj", 0.0), "messages": totals["energy_packets_pj"],
            "hops": totals["energy_hops_ew_pj"] + totals["energy_hops_ns_pj"], "total": totals["energy_pj"]}
    spikes_pj, messages_pj = run.counts["spikes"] * spike_out, run.counts["packets"] * message_out
    theirs = {"synaptic_ops": run.energy_pj["synapse"], "neuron_updates": run.energy_pj["soma"] - spikes_pj,
              "spikes": spikes_pj, "messages": messages_pj, "hops": run.energy_pj["network"] - messages_pj,
              "total": run.energy_pj["total"]}
    steps = run.steps
    latency = (totals["latency_us"] * 1e3, float(run.latency_ns.mean()))
    theirs = {k: v if abs(v) > 1e-6 * theirs["total"] else 0.0 for k, v in theirs.items()}  # differences of sums: drop rounding residue
    ratios = {k: ours[k] / theirs[k] if theirs[k] else (1.0 if not ours[k] else float("inf")) for k in ours}
    ratios["latency"] = latency[0] / latency[1]
    equal = all(np.array_equal(trace.spikes[p.name][:, 0], run.spikes[p.name]) for p in program.populations)
    return Comparison(ours, theirs, ratios, (ours["total"] / steps, theirs["total"] / steps), latency, equal,
                      run.counts["spikes"], (wall, run.wall_s), report)
