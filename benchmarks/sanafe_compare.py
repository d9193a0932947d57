"""snnmap against SANA-FE 2.2.9 on the same compiled programs: spikes, energy and latency per step.

The target is generic-core with synaptic_delay = 1 and the built-in loihi target's
SANA-FE-priced [energy] and [timing] tables (``snnmap.chips.sanafe.sanafe_target``). Networks: the paper's conv
branch (the bundled demo LidarSNN's lidar -> conv1..3 -> pools -> fc1, its trained-for-firing
weights, 20 of the bundled LIDAR frames) and ``--networks`` random 2-3 layer networks
(linear or conv, 40 steps). Prints per network the ratios snnmap / SANA-FE per energy term,
energy per step, latency per step and the spike check, then the spread, then the wall time of
both simulators on the conv branch. Needs ``pip install 'snnmap[sanafe]'``.

    python benchmarks/sanafe_compare.py [--networks 20] [--steps 20]
"""

from __future__ import annotations

import argparse
import sys
import warnings

import numpy as np

from snnmap.chips.sanafe import compare, sanafe_target
from snnmap.compilers.pipeline import compile_graph
from snnmap.ir import nodes as ir
from snnmap.ir.graph import Edge, Graph

TERMS = ("synaptic_ops", "neuron_updates", "spikes", "messages", "hops", "total", "latency")


def conv_branch() -> tuple[Graph, dict[str, np.ndarray]]:
    """The demo LidarSNN's lidar branch up to fc1's LIF, and its bundled frames."""
    import snnmap.demo as demo
    from snnmap.frontends import from_torch
    from snnmap.modelfile import load_model

    model = load_model(demo.bundled(demo.MODEL))
    graph = from_torch(model[0] if isinstance(model, tuple) else model)
    keep = ["lidar", "conv1", "conv1_lif", "pool1", "conv2", "conv2_lif", "pool2", "conv3", "conv3_lif", "pool3", "flatten", "fc1", "fc1_lif"]
    nodes = {name: graph.nodes[name] for name in keep} | {"output": ir.Output()}
    edges = [e for e in graph.edges if e.src in keep and e.dst in keep] + [Edge("fc1_lif", "output")]
    _, evaluation = demo.load_frames()
    return Graph(nodes, edges), {"lidar": evaluation["lidar"]}


def random_network(rng: np.random.Generator) -> tuple[Graph, dict[str, np.ndarray], int]:
    """A random feed-forward network (input -> 1-2 hidden LIF layers -> LIF output, linear or
    conv2d), its inputs ``[40, 1, ...]`` and a neurons-per-core limit that spreads it over cores."""
    f = lambda v: np.asarray(v, np.float32)  # noqa: E731
    lif = lambda: ir.LIF(alpha=f(rng.choice([0.5, 0.75, 0.9])), gain=f(1.0), v_threshold=f(1.0))  # noqa: E731
    steps = 40
    if rng.random() < 0.5:
        sizes = [int(rng.integers(8, 64))] + [int(rng.integers(8, 96)) for _ in range(int(rng.integers(2, 4)))]
        nodes, edges, prev = {"x": ir.Input((sizes[0],))}, [], "x"
        for i, (a, b) in enumerate(zip(sizes, sizes[1:])):
            nodes[f"fc{i}"] = ir.Linear((rng.standard_normal((b, a)) * rng.uniform(1.0, 3.0) / np.sqrt(a)).astype(np.float32))
            nodes[f"l{i}"] = lif()
            edges += [Edge(prev, f"fc{i}"), Edge(f"fc{i}", f"l{i}")]
            prev = f"l{i}"
        x = (rng.random((steps, 1, sizes[0])) < rng.uniform(0.05, 0.4)).astype(np.float32)
    else:
        side, c1, c2 = int(rng.integers(6, 14)), int(rng.integers(1, 3)), int(rng.integers(2, 6))
        conv = lambda co, ci: ir.Conv2d((rng.standard_normal((co, ci, 3, 3)) * rng.uniform(1.0, 3.0) / 3 / np.sqrt(ci)).astype(np.float32), padding=(1, 1))  # noqa: E731
        nodes = {"x": ir.Input((c1, side, side)), "conv1": conv(c2, c1), "l0": lif(), "conv2": conv(c2, c2), "l1": lif()}
        edges = [Edge("x", "conv1"), Edge("conv1", "l0"), Edge("l0", "conv2"), Edge("conv2", "l1")]
        prev = "l1"
        x = (rng.random((steps, 1, c1, side, side)) < rng.uniform(0.05, 0.4)).astype(np.float32)
    nodes["y"] = ir.Output()
    edges.append(Edge(prev, "y"))
    return Graph(nodes, edges), {"x": x}, int(rng.choice([16, 32, 64, 128]))


def compile_quietly(graph: Graph, target, inputs: dict[str, np.ndarray]):
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        return compile_graph(graph, target, inputs).program


def row(name: str, c) -> str:
    ratios = " ".join(f"{c.ratios[k]:7.4f}" for k in TERMS)
    return (f"{name:<14} {ratios}  {c.energy_per_step_pj[0] / 1e6:8.4f} {c.energy_per_step_pj[1] / 1e6:8.4f} "
            f"{c.latency_per_step_ns[0] / 1e3:8.3f} {c.latency_per_step_ns[1] / 1e3:8.3f}  {'yes' if c.spikes_equal else 'NO'}")


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--networks", type=int, default=20)
    parser.add_argument("--steps", type=int, default=20, help="frames of the conv branch")
    parser.add_argument("--seed", type=int, default=0)
    args = parser.parse_args(argv)
    target = sanafe_target()
    header = f"{'network':<14} " + " ".join(f"{k[:7]:>7}" for k in TERMS) + "  uJ/step  SANA-FE  us/step  SANA-FE  spikes equal"
    print("ratios snnmap / SANA-FE per energy term (energy over the run), latency per step; then energy and latency per step")
    print(header)
    graph, frames = conv_branch()
    inputs = {"lidar": frames["lidar"][: args.steps]}
    program = compile_quietly(graph, target, inputs)
    results = [("conv branch", compare(program, inputs))]
    print(row("conv branch", results[0][1]), f"({program.cores} cores)", flush=True)
    rng = np.random.default_rng(args.seed)
    for i in range(args.networks):
        graph, inputs, per_core = random_network(rng)
        program = compile_quietly(graph, sanafe_target(per_core), inputs)
        c = compare(program, inputs)
        results.append((f"random {i}", c))
        print(row(f"random {i}", c), f"({program.cores} cores, {c.spikes} spikes)", flush=True)
    for key in TERMS:
        values = np.array([c.ratios[key] for _, c in results if np.isfinite(c.ratios[key])])
        print(f"{key:<15} ratio min {values.min():.4f} median {np.median(values):.4f} max {values.max():.4f}")
    print(f"spikes identical on {sum(c.spikes_equal for _, c in results)} of {len(results)} networks")
    ours, theirs = results[0][1].wall_s
    print(f"conv branch, {args.steps} steps: snnmap simulate {ours:.3f} s, SANA-FE sim {theirs:.3f} s ({theirs / ours:.1f}x); "
          f"snnmap's cost report (latency model included) {results[0][1].report_s:.3f} s")
    return 0


if __name__ == "__main__":
    sys.exit(main())
