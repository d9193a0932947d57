"""Partition objectives on the paper's network and a 1.5x-wide one: cores, latency, energy per objective.

For each network and each ``--objective`` (energy, cores, latency) compiles onto generic-core,
simulates the bundled evaluation frames and prints cores against the lower bound, the
multicast cost, latency per step, energy per frame and its routing part (packets + hops),
and whether the simulator agrees bit for bit with the integer reference. The wide network is
LidarConfig with 1.5x the conv channels (12, 24, 48) and FC1/FC2 (192, 48), its fixed-seed
weights rescaled so every layer fires, like the demo model's. KaHyPar (GPL, never a
dependency) is not used here; the issue's KaHyPar figures were measured separately.

Usage: python benchmarks/partition_objectives.py [--frames 40]
"""

from __future__ import annotations

import argparse
import time
import warnings

import numpy as np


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


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--frames", type=int, default=40, help="evaluation frames simulated per network")
    args = parser.parse_args(argv)
    from snnmap.compilers.pipeline import compile_graph
    from snnmap.compilers.quantize import QuantizationWarning
    from snnmap.hw_models import load_target
    from snnmap.reference import run_reference
    from snnmap.reports.cost import cost_report
    from snnmap.sim import simulate
    from snnmap.verify import compare

    target = load_target("generic-core")
    print(f"{'network':<12} {'objective':<9} {'neurons':>8} {'cores':>5} {'bound':>5} {'multicast':>9} {'us/step':>8} {'uJ/frame':>8} "
          f"{'routing uJ':>10} {'compile s':>9}  bit-exact")
    for name, graph, calibration, evaluation in networks():
        frames = {k: v[: args.frames] for k, v in evaluation.items()}
        for objective in ("energy", "cores", "latency"):
            start = time.perf_counter()
            with warnings.catch_warnings():
                warnings.simplefilter("ignore", QuantizationWarning)
                compiled = compile_graph(graph, target, calibration, objective=objective)
            seconds = time.perf_counter() - start
            trace = simulate(compiled.program, frames)
            totals = cost_report(compiled.program, trace).totals
            exact = compare(trace, run_reference(compiled.qgraph, frames), list(compiled.qgraph.populations), "reference").exact
            routing = totals["energy_packets_pj"] + totals["energy_hops_ew_pj"] + totals["energy_hops_ns_pj"]
            frame = totals["frames"]
            print(f"{name:<12} {objective:<9} {compiled.index.neurons:>8,} {totals['cores']:>5} {totals['cores_lower_bound']:>5} "
                  f"{totals['multicast_cost']:>9.0f} {totals['latency_us']:>8.1f} {totals['energy_pj'] / frame / 1e6:>8.3f} "
                  f"{routing / frame / 1e6:>10.4f} {seconds:>9.1f}  {'yes' if exact else 'NO'}", flush=True)


if __name__ == "__main__":
    main()
