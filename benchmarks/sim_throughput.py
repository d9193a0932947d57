"""Simulator and reference throughput on the paper's full LidarSNN, in SOPs per second.

Usage: python benchmarks/sim_throughput.py [--frames 200] [--threads 1]

Compiles the bundled demo model for generic-core, then runs the event simulator and the
PyTorch integer reference on the same generated drive (batch 1) and prints SOPs, wall
time and SOP/s for each, beside the limit of numpy's own scatter-add (``np.bincount`` per
step) on the same (target, weight) pairs. The simulator's first call in a process loads its
compiled kernels from numba's cache (or compiles them, once per install); it is timed apart
from the warm runs (best of ``--repeat``). ``--threads 1`` pins numpy and torch to one core
(the goal is stated per core).
"""

from __future__ import annotations

import argparse
import os
import sys
import time


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--frames", type=int, default=200)
    parser.add_argument("--threads", type=int, default=1)
    parser.add_argument("--repeat", type=int, default=3)
    args = parser.parse_args()
    for var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
        os.environ[var] = str(args.threads)

    import torch

    torch.set_num_threads(args.threads)
    from snnmap.compilers.pipeline import compile_graph
    from snnmap.data import sample_inputs
    from snnmap.demo import MODEL, bundled, load_frames
    from snnmap.frontends import from_torch
    from snnmap.hw_models import load_target
    from snnmap.modelfile import load_model
    from snnmap.reference import run_reference
    from snnmap.sim import simulate
    from snnmap.comparison import compare

    calibration, _ = load_frames()
    compiled = compile_graph(from_torch(load_model(bundled(MODEL))), load_target("generic-core"), calibration)
    lidar, kinematics = sample_inputs(args.frames, 1, seed=7)
    inputs = {"lidar": lidar, "kinematics": kinematics}
    start = time.perf_counter()
    simulate(compiled.program, {k: v[:1] for k, v in inputs.items()})
    first_s = time.perf_counter() - start
    sim_s = float("inf")
    for _ in range(args.repeat):
        start = time.perf_counter()
        trace = simulate(compiled.program, inputs)
        sim_s = min(sim_s, time.perf_counter() - start)
    scatter_s = scatter_add_limit(compiled.program, trace, inputs)
    start = time.perf_counter()
    reference = run_reference(compiled.qgraph, inputs)
    ref_s = time.perf_counter() - start
    sops = float(trace.counters["sops"].sum())
    verdict = compare(trace, reference, [p.name for p in compiled.program.populations])
    print(f"network: LidarSNN (paper, full size), {compiled.program.neurons:,} neurons, {compiled.synapses.count:,} synapses, "
          f"{compiled.program.cores} cores; {args.frames} frames, batch 1, {args.threads} thread(s)", file=sys.stdout)
    print(f"SOPs: {sops:,.0f} ({sops / args.frames:,.0f} per frame); bit-exact: {'yes' if verdict.exact else 'no'}")
    print(f"simulator: {sim_s:.2f} s, {sops / sim_s / 1e6:.1f} M SOP/s warm, best of {args.repeat}  (goal >= 200 M SOP/s on one core); "
          f"first call (kernels from the cache or compiled) {first_s:.2f} s")
    print(f"numpy scatter-add (np.bincount per step) on the same synapses: {scatter_s:.2f} s, {sops / scatter_s / 1e6:.1f} M SOP/s")
    print(f"reference: {ref_s:.2f} s, {sops / ref_s / 1e6:.1f} M SOP/s")


def scatter_add_limit(program, trace, inputs) -> float:
    """Seconds numpy's np.bincount takes to add, step by step, every synapse row of every source
    that spiked in ``trace`` (the inputs' events included): the peer of the simulator's delivery."""
    import numpy as np

    steps = trace.latency_cycles.shape[0]
    weight = np.ldexp(program.synapse_weight.astype(np.float64), program.synapse_shift)
    pairs = []
    for t in range(steps):
        sources = [np.flatnonzero(inputs[port.name][t]) + program.input_offsets[port.name] for port in program.inputs if port.name in program.input_offsets]
        sources += [np.flatnonzero(trace.spikes[pop.name][t]) + pop.offset for pop in program.populations]
        rows = np.concatenate(sources)
        synapse = np.concatenate([np.arange(program.synapse_indptr[r], program.synapse_indptr[r + 1]) for r in rows])
        pairs.append((program.synapse_target[synapse], weight[synapse]))
    start = time.perf_counter()
    for target, w in pairs:
        np.bincount(target, weights=w, minlength=program.neurons)
    return time.perf_counter() - start


if __name__ == "__main__":
    main()
