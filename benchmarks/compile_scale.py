"""Compile time per pass, growth and peak memory: the paper's network and a generated
network at three sizes, the largest >= 1 M neurons and >= 100 M synapses.

Usage: python benchmarks/compile_scale.py [--case paper|large|both] [--sizes 80,113,160]

Each compile runs in a fresh subprocess so that its peak resident memory (ru_maxrss) is its
own. The generated network is three 3x3 convolutions (1->16->16->16 channels) on a
size x size spike image; at 160 it has 1,228,800 neurons and 121.8 M synapses and needs
about 1,300 cores, so it compiles for generic-core (up to 16 chips). Every step of the
pipeline is timed (the passes and, between them, the float and integer reference runs);
a step's growth exponent is the least-squares slope of log time against log synapses over
the sizes. Placement works on the core-to-core traffic, so its time is also given against
that matrix's non-zeros.
"""

from __future__ import annotations

import argparse
import functools
import json
import resource
import subprocess
import sys
import time

import numpy as np

# The functions compile_graph calls, in order; each is timed where the pipeline module looks it up.
STEPS = ("fold", "lower", "retime", "check_leaks", "run_float", "quantize", "run_reference", "quantization_summary", "build_synapses",
         "source_rates", "partition", "check_event_order", "shared_shifts", "core_traffic", "place", "cnn_macs", "build_program")


def large_graph(size: int = 160, channels: int = 16, seed: int = 0):
    from snnmap.ir import nodes as ir
    from snnmap.ir.graph import Edge, Graph

    rng = np.random.default_rng(seed)
    f = lambda v: np.asarray(v, np.float32)  # noqa: E731
    nodes, edges, last, c_in = {"image": ir.Input((1, size, size))}, [], "image", 1
    for i in range(3):
        weight = (rng.standard_normal((channels, c_in, 3, 3)) / np.sqrt(9 * c_in)).astype(np.float32)
        nodes[f"conv{i}"] = ir.Conv2d(weight, None, 1, 1)
        nodes[f"lif{i}"] = ir.LIF(alpha=f(0.6), gain=f(1.0), v_threshold=f(0.5))
        edges += [Edge(last, f"conv{i}"), Edge(f"conv{i}", f"lif{i}")]
        last, c_in = f"lif{i}", channels
    nodes["out"] = ir.Output()
    edges.append(Edge(last, "out"))
    return Graph(nodes, edges)


def _peak_gib() -> float:
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024**2


def _timed(steps: dict, name: str, function):
    """``function``, adding its wall and CPU seconds to ``steps[name]`` and ``steps[name + ' cpu']``
    and setting ``steps[name + ' peak']`` to the peak memory after it."""
    @functools.wraps(function)
    def wrapper(*args, **kwargs):
        start, cpu = time.perf_counter(), time.process_time()
        try:
            return function(*args, **kwargs)
        finally:
            steps[name] = steps.get(name, 0.0) + time.perf_counter() - start
            steps[f"{name} cpu"] = steps.get(f"{name} cpu", 0.0) + time.process_time() - cpu
            steps[f"{name} peak"] = _peak_gib()
    return wrapper


def run_case(case: str, size: int) -> dict:
    from snnmap.compilers import pipeline
    from snnmap.compilers.partition import core_traffic
    from snnmap.hw_models import load_target

    if case == "paper":
        from snnmap.demo import MODEL, bundled, load_frames
        from snnmap.frontends import from_torch
        from snnmap.modelfile import load_model

        graph, calibration = from_torch(load_model(bundled(MODEL))), load_frames()[0]
    else:
        graph = large_graph(size)
        calibration = {"image": (np.random.default_rng(1).random((4, 1, 1, size, size)) < 0.1).astype(np.float32)}
    steps: dict[str, float] = {}
    for name in STEPS:
        setattr(pipeline, name, _timed(steps, name, getattr(pipeline, name)))
    compiled = _timed(steps, "total", pipeline.compile_graph)(graph, load_target("generic-core"), calibration)
    return {"case": case, "size": size, "neurons": compiled.program.neurons, "synapses": compiled.synapses.count,
            "cores": compiled.program.cores, "chips": compiled.placement.n_chips, "seconds": steps["total"], "peak_gib": _peak_gib(), "steps": steps,
            "traffic_nonzeros": core_traffic(compiled.partition, compiled.index, compiled.rates).nnz}


def _child(case: str, size: int) -> dict:
    out = subprocess.run([sys.executable, __file__, "--case", case, "--size", str(size), "--child"], capture_output=True, text=True, check=True)
    return json.loads(out.stdout.strip().splitlines()[-1])


def _summary(r: dict) -> str:
    label = r["case"] if r["case"] == "paper" else f"{r['case']} {r['size']}"
    return (f"{label:>10}: {r['neurons']:>10,} neurons {r['synapses']:>12,} synapses -> {r['cores']:,} cores on "
            f"{r['chips']} chip(s): compile {r['seconds']:.1f} s, peak memory {r['peak_gib']:.2f} GiB")


def growth(runs: list[dict]) -> str:
    """A table of every step's wall and CPU seconds at each size, their growth exponents and
    the peak memory after the step (CPU time is the steadier figure on a shared machine)."""
    logs = np.log([r["synapses"] for r in runs])
    slope = lambda seconds: np.polyfit(logs, np.log(np.maximum(seconds, 1e-6)), 1)[0] if len(runs) > 1 else float("nan")  # noqa: E731
    header = " | ".join(f"{r['size']} ({r['synapses'] / 1e6:.1f} M syn.) wall / cpu s" for r in runs)
    lines = [f"| step | {header} | exponent wall / cpu | peak after (GiB, largest) |", "|---|" + "---:|" * (len(runs) + 2)]
    for name in (*STEPS, "total"):
        wall, cpu = ([r["steps"].get(key, 0.0) for r in runs] for key in (name, f"{name} cpu"))
        lines.append(f"| {name} | " + " | ".join(f"{w:.2f} / {c:.2f}" for w, c in zip(wall, cpu))
                     + f" | {slope(wall):.2f} / {slope(cpu):.2f} | {runs[-1]['steps'].get(f'{name} peak', float('nan')):.2f} |")
    return "\n".join(lines)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--case", choices=("paper", "large", "both"), default="both")
    parser.add_argument("--sizes", default="80,113,160", help="image sizes of the generated network, comma-separated")
    parser.add_argument("--size", type=int, default=160, help=argparse.SUPPRESS)
    parser.add_argument("--child", action="store_true", help=argparse.SUPPRESS)
    args = parser.parse_args()
    if args.child:
        print(json.dumps(run_case(args.case, args.size)))
        return
    if args.case in ("paper", "both"):
        print(_summary(_child("paper", 0)))
    if args.case in ("large", "both"):
        runs = [_child("large", int(size)) for size in args.sizes.split(",")]
        for r in runs:
            print(_summary(r))
        print(growth(runs))
        if len(runs) > 1:
            nonzeros = [r["traffic_nonzeros"] for r in runs]
            place = [r["steps"]["place"] for r in runs]
            slope = lambda x, y: np.polyfit(np.log(x), np.log(y), 1)[0]  # noqa: E731
            per_nonzero = ", ".join(f"{1e6 * p / z:.0f}" for p, z in zip(place, nonzeros))
            print(f"core-to-core traffic non-zeros {', '.join(f'{z:,}' for z in nonzeros)} "
                  f"(synapses^{slope([r['synapses'] for r in runs], nonzeros):.2f}); place grows as "
                  f"non-zeros^{slope(nonzeros, place):.2f}: {per_nonzero} us per non-zero")
        print("goals: the largest in < 30 s and < 3 GB (2.79 GiB) peak; every step's exponent <= 1.1")


if __name__ == "__main__":
    main()
