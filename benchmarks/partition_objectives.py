"""Partition objectives on the paper's network and a 1.5x-wide one: cores, latency, energy per objective.

For each network and each ``--objective`` (energy, cores, latency) compiles onto generic-core,
simulates the bundled evaluation frames and prints cores against the lower bound, the
multicast cost, KaHyPar's km1 of the partition, packets and hops per frame, latency per step,
energy per frame and its routing part (packets + hops), the wave whose busiest core takes the
largest share of the step (the report's ``waves``), and whether the simulator agrees bit for
bit with the integer reference. A fourth row per network is the energy objective's other
candidate, every max-pool window gathered with its pool neuron (``energy_candidates``; the
objective takes it only where it sends no more packets). The wide network is LidarConfig with
1.5x the conv channels (12, 24, 48) and FC1/FC2 (192, 48), its fixed-seed weights rescaled so
every layer fires, like the demo model's.

With ``kahypar`` importable (GPL-3.0: installed by hand, never a dependency of snnmap) and
``--kahypar-config`` naming one of its km1 presets (config/km1_kKaHyPar_eco_sea20.ini in the
KaHyPar repository), a last row per network is KaHyPar's km1 partition of the same nets (one
per neuron, its pins the neuron and its targets, weighted by its calibration rate), each
block at most one core's neurons and synapse memory (:func:`kahypar_assignment`): its km1
and, where it keeps the other budgets too (input axons, fan-out), its simulated figures; else
the budget it breaks. KaHyPar is slow here: 14 minutes on the paper's network on a busy 2-core
machine, more than 40 on the wide one; leave ``--kahypar-config`` out to skip it.

Usage: python benchmarks/partition_objectives.py [--frames 40] [--kahypar-config PATH]
"""

from __future__ import annotations

import argparse
import dataclasses
import math
import time
import warnings

import numpy as np

HEADER = (f"{'network':<12} {'partition':<22} {'cores':>5} {'bound':>5} {'multicast':>9} {'km1':>6} {'packets':>8} {'hops':>8} {'us/step':>8} "
          f"{'uJ/frame':>8} {'routing uJ':>10} {'compile s':>9} {'critical wave':<18} bit-exact")


def networks():
    import torch

    from snnmap.demo import bundled, load_frames
    from snnmap.frontends import from_torch, load_graph
    from snnmap.models import LidarConfig, build_model, scale_to_spike

    calibration, evaluation = load_frames()
    yield "paper", load_graph(str(bundled("lidar-snn.pt"))), calibration, evaluation
    wide = build_model("lidar-snn", LidarConfig(channels=(12, 24, 48), fc1=192, fc2=48), alpha=0.6, gain="1-alpha", seed=0)
    scale_to_spike(wide, torch.from_numpy(calibration["lidar"]), torch.from_numpy(calibration["kinematics"]))
    yield "wide (1.5x)", from_torch(wide), calibration, evaluation


def rebuild(compiled, part, target, label: str):
    """``compiled``'s program with the partition ``part`` instead, placed and built as compile_graph does."""
    from snnmap.compilers.partition import core_traffic
    from snnmap.compilers.placement import place
    from snnmap.compilers.program import build_program

    part = dataclasses.replace(part, objective=label, lower_bound=compiled.partition.lower_bound, bound_resource=compiled.partition.bound_resource)
    hop_costs = (target.energy.hop_east_west_pj, target.energy.hop_north_south_pj)
    placement = place(core_traffic(part, compiled.index, compiled.rates), target.chip, hop_costs=hop_costs)
    metadata = dict(compiled.program.metadata) | {"partition": {"objective": label, "lower_bound": part.lower_bound,
                                                                "bound_resource": part.bound_resource, "connectivity_cost": part.connectivity_cost}}
    return build_program(compiled.qgraph, compiled.index, compiled.synapses, part, placement, target, metadata)


def km1(core_of: np.ndarray, compiled) -> float:
    """KaHyPar's km1 of ``core_of`` on :func:`nets`: sum over nets of the source's rate x (cores
    holding a pin - 1)."""
    neurons, indptr, pins = nets(compiled)
    net = np.repeat(np.arange(neurons.size, dtype=np.int64), np.diff(indptr))
    cores = int(core_of.max()) + 1
    reached = np.bincount(np.unique(net * cores + core_of[pins]) // cores, minlength=neurons.size)
    return float(np.sum(compiled.rates[neurons] * (reached - 1)))


UNITS = 16  # node-weight units per neuron slot: KaHyPar balances one weight, a neuron's larger share of a core's slots and memory


def nets(compiled) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(neuron, indptr, pins) of one net per neuron with targets, its pins the neuron and its targets."""
    synapses, n = compiled.synapses, compiled.index.neurons
    source = np.repeat(np.arange(n, dtype=np.int64), np.diff(synapses.indptr[: n + 1]))
    pins = np.unique(np.concatenate([source * n + synapses.target[: source.size], np.arange(n, dtype=np.int64) * (n + 1)]))
    net = pins // n
    sizes = np.bincount(net, minlength=n)
    kept = np.flatnonzero(sizes > 1)
    indptr = np.concatenate([[0], np.cumsum(sizes[kept])])
    return kept, indptr, (pins % n)[sizes[net] > 1]


def kahypar_assignment(compiled, config: str) -> np.ndarray:
    """The core of every neuron from KaHyPar's km1 partition of :func:`nets`, weighted by the
    sources' rates. A neuron weighs its
    larger share of a core's neuron slots or synapse memory (in 1/UNITS slots, rounded up) and a
    block at most a core, so every block keeps both budgets; as many blocks as the weights need."""
    import kahypar

    from snnmap.compilers.partition import synapse_bits

    target, n = compiled.program.target, compiled.index.neurons
    slots, capacity = target.core.neurons_per_core, target.core.synapse_memory_bits
    bits = synapse_bits(compiled.qgraph, compiled.index, compiled.synapses, target)
    weight = np.maximum(UNITS, np.ceil(UNITS * slots * bits / capacity)).astype(np.int64)
    limit = UNITS * slots
    cores = math.ceil(weight.sum() / limit * 1.01)  # 1 % slack for KaHyPar's balance
    neurons, indptr, pins = nets(compiled)
    net_weights = np.maximum(np.rint(compiled.rates[neurons] * 1000), 1).astype(np.int64)  # KaHyPar takes integers
    graph = kahypar.Hypergraph(n, indptr.size - 1, indptr.tolist(), pins.tolist(), cores, net_weights.tolist(), weight.tolist())
    context = kahypar.Context()
    context.loadINIconfiguration(config)
    context.setK(cores)
    context.setEpsilon(limit / math.ceil(weight.sum() / cores) - 1)
    context.setSeed(0)
    context.suppressOutput(True)
    kahypar.partition(graph, context)
    return np.array([graph.blockID(i) for i in range(n)], np.int32)


def measure(name: str, label: str, compiled, program, frames, seconds: float, extra: str = "") -> None:
    from snnmap.reference import run_reference
    from snnmap.reports.cost import cost_report
    from snnmap.sim import simulate
    from snnmap.comparison import compare

    qgraph = compiled.qgraph
    trace = simulate(program, frames)
    report = cost_report(program, trace)
    totals, critical = report.totals, report.waves.loc[report.waves["busy_cycles"].idxmax()]
    exact = compare(trace, run_reference(qgraph, frames), list(qgraph.populations), "reference").exact
    frame = totals["frames"]
    routing = totals["energy_packets_pj"] + totals["energy_hops_ew_pj"] + totals["energy_hops_ns_pj"]
    print(f"{name:<12} {label:<22} {totals['cores']:>5} {totals['cores_lower_bound']:>5} {totals['multicast_cost']:>9.0f} "
          f"{km1(program.core_of, compiled):>6.0f} {totals['packets'] / frame:>8.0f} {(totals['hops_ew'] + totals['hops_ns']) / frame:>8.0f} {totals['latency_us']:>8.1f} "
          f"{totals['energy_pj'] / frame / 1e6:>8.3f} {routing / frame / 1e6:>10.4f} {seconds:>9.1f} "
          f"{critical['population'] + f' {critical.step_share:.0%}':<18} {'yes' if exact else 'NO'}{extra}", flush=True)


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--frames", type=int, default=40, help="evaluation frames simulated per network")
    parser.add_argument("--kahypar-config", help="a KaHyPar km1 preset (.ini) for the comparison rows")
    args = parser.parse_args(argv)
    from snnmap.compilers.partition import PartitionError, assigned, energy_candidates
    from snnmap.compilers.pipeline import compile_graph
    from snnmap.compilers.quantize import QuantizationWarning
    from snnmap.hw_models import load_target

    try:
        import kahypar  # noqa: F401
        kahypar_note = None if args.kahypar_config else "kahypar is installed; pass --kahypar-config PATH (a km1 preset) to compare with it"
    except ImportError:
        kahypar_note = "kahypar is not installed (pip install kahypar, GPL-3.0): no KaHyPar comparison"
    target = load_target("generic-core")
    print(HEADER)
    for name, graph, calibration, evaluation in networks():
        frames = {k: v[: args.frames] for k, v in evaluation.items()}
        for objective in ("energy", "cores", "latency"):
            start = time.perf_counter()
            with warnings.catch_warnings():
                warnings.simplefilter("ignore", QuantizationWarning)
                compiled = compile_graph(graph, target, calibration, objective=objective)
            seconds = time.perf_counter() - start
            measure(name, objective, compiled, compiled.program, frames, seconds)
            if objective == "energy":
                energy = compiled
        beside = energy_candidates(energy.qgraph, energy.index, energy.synapses, target, energy.rates).get("pools beside sources")
        if beside is not None:
            chosen = np.array_equal(beside.core_of, energy.partition.core_of)
            measure(name, "energy: pools beside", energy, rebuild(energy, beside, target, "energy (pools beside sources)"), frames,
                    0.0, "  (chosen)" if chosen else "  (candidate, not chosen)")
        if kahypar_note is None:
            start = time.perf_counter()
            core_of = kahypar_assignment(energy, args.kahypar_config)
            seconds = time.perf_counter() - start
            try:
                part = assigned(energy.qgraph, energy.index, energy.synapses, target, energy.rates, core_of)
            except PartitionError as error:
                print(f"{name:<12} {'kahypar km1':<22} {int(core_of.max()) + 1:>5} {'':>5} {'':>9} {km1(core_of, energy):>6.0f}  "
                      f"in {seconds:.0f} s; breaks a budget: {error}", flush=True)
                continue
            measure(name, "kahypar km1", energy, rebuild(energy, part, target, "kahypar km1"), frames, seconds)
    if kahypar_note:
        print(kahypar_note)


if __name__ == "__main__":
    main()
