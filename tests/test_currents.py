"""Neurons with several synaptic currents (Xylo's two per hidden neuron), and weight exponents
shared per weight memory: the IR, the float semantics, both integer implementations, the
quantizer's memory exponents, and the one-line refusals."""

import dataclasses
import importlib.util
import warnings
from pathlib import Path

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from conftest import assert_bit_exact, examples
from snnmap import SnnmapError
from snnmap.compilers.pipeline import compile_graph
from snnmap.compilers.quantize import QuantizationWarning
from snnmap.frontends.nir_export import NIRError, to_nir
from snnmap.hw_models import load_target
from snnmap.hw_models.target import Target
from snnmap.interpreter import run_graph
from snnmap.ir import load_graph, save_graph
from snnmap.ir import nodes as ir
from snnmap.ir.graph import Edge, Graph, IRError

f32 = lambda v: np.asarray(v, np.float32)  # noqa: E731


def two_current_network(rng, n_in: int, n_hidden: int, n_out: int, alphas=(0.5, 0.875), recurrent_port: int | None = None,
                        slow_scale: float = 1.0) -> Graph:
    """Input -> (fast Linear into current 0, slow Linear into current 1) -> LIF with two currents -> Linear -> CUBA LIF."""
    w = lambda scale, *shape: (rng.standard_normal(shape) * scale / np.sqrt(shape[1])).astype(np.float32)  # noqa: E731
    nodes = {"x": ir.Input((n_in,)), "fast": ir.Linear(w(1.5, n_hidden, n_in)), "slow": ir.Linear(w(1.5 * slow_scale, n_hidden, n_in)),
             "hidden": ir.LIF(f32(0.75), f32(1.0), f32(1.0), alpha_syn=f32(alphas), currents=2),
             "fc_out": ir.Linear(w(3.0, n_out, n_hidden)), "output": ir.LIF(f32(0.75), f32(1.0), f32(1.0), alpha_syn=f32(0.5)), "y": ir.Output()}
    edges = [Edge("x", "fast"), Edge("fast", "hidden"), Edge("x", "slow"), Edge("slow", "hidden", port=1),
             Edge("hidden", "fc_out"), Edge("fc_out", "output"), Edge("output", "y")]
    if recurrent_port is not None:
        nodes["rec"] = ir.Linear(w(1.0, n_hidden, n_hidden))
        edges += [Edge("hidden", "rec"), Edge("rec", "hidden", port=recurrent_port, delay=1)]
    return Graph(nodes, edges)


def test_the_float_semantics_sum_currents_that_decay_on_their_own(rng):
    graph = two_current_network(rng, 3, 4, 2)
    x = (rng.random((12, 2, 3)) < 0.5).astype(np.float32)
    trace = run_graph(graph, {"x": x}, record=["hidden"])
    fast, slow = (graph.nodes[k].weight.astype(np.float32) for k in ("fast", "slow"))
    i0 = i1 = v = np.zeros((2, 4), np.float32)
    expected = []
    for t in range(12):  # i_k = alpha_syn_k * i_k + x_k, v = alpha * v + gain * (i_0 + i_1), reset to 0
        i0, i1 = np.float32(0.5) * i0 + x[t] @ fast.T, np.float32(0.875) * i1 + x[t] @ slow.T
        v = np.float32(0.75) * v + (i0 + i1)
        spikes = (v >= 1).astype(np.float32)
        v = v * (1 - spikes)
        expected.append(spikes)
    np.testing.assert_array_equal(trace.recorded["hidden"], np.stack(expected))
    assert trace.recorded["hidden"].any()


def test_the_ir_checks_ports_and_decays_and_the_graph_round_trips(rng, tmp_path):
    graph = two_current_network(rng, 3, 4, 2, recurrent_port=1)
    save_graph(graph, tmp_path / "net")
    assert load_graph(tmp_path / "net") == graph
    with pytest.raises(IRError, match="alpha_syn has shape \\[\\]; use one decay per current, shape \\[2\\]"):
        Graph({**graph.nodes, "hidden": dataclasses.replace(graph.nodes["hidden"], alpha_syn=f32(0.5))}, graph.edges).shapes()
    wrong_port = [dataclasses.replace(e, port=2) if e.src == "slow" else e for e in graph.edges]
    with pytest.raises(IRError, match="has 2 synaptic currents, fed on ports 0..1; got ports \\[0, 1, 2\\]"):
        Graph(graph.nodes, wrong_port).shapes()


def test_a_bias_on_a_second_current_and_a_nir_export_are_one_line_refusals(rng):
    graph = two_current_network(rng, 3, 4, 2)
    biased = {**graph.nodes, "slow": dataclasses.replace(graph.nodes["slow"], bias=f32(np.ones(4)))}
    with pytest.raises(SnnmapError, match="Linear 'slow' has a bias and feeds synaptic current 1; a bias enters current 0 only"):
        compile_graph(Graph(biased, graph.edges), two_currents("generic-core"), {"x": np.ones((4, 1, 3), np.float32)})
    with pytest.raises(SnnmapError, match="LIF 'hidden' has 2 synaptic currents, the target's neurons have 1; feed its inputs into 1 current"):
        compile_graph(graph, load_target("generic-core"), {"x": np.ones((4, 1, 3), np.float32)})
    two_out = {**graph.nodes, "output": graph.nodes["hidden"], "fc_out_slow": graph.nodes["fc_out"]}
    edges = [*graph.edges, Edge("hidden", "fc_out_slow"), Edge("fc_out_slow", "output", port=1)]
    with pytest.raises(SnnmapError, match="LIF 'output' has 2 synaptic currents, the target's output neurons have 1"):
        compile_graph(Graph(two_out, edges), load_target("xylo-audio2"), {"x": np.ones((4, 1, 3), np.float32)})
    with pytest.raises(NIRError, match="LIF 'hidden' has 2 synaptic currents; NIR's CubaLIF has one"):
        to_nir(graph)


def two_currents(name: str) -> Target:
    """A built-in target whose neurons have two synaptic currents."""
    target = load_target(name)
    return dataclasses.replace(target, neuron=dataclasses.replace(target.neuron, synaptic_currents=2))


def _compile(graph: Graph, target: Target, rng, n_in: int):
    calibration = {"x": (rng.random((30, 2, n_in)) < 0.4).astype(np.float32)}
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", QuantizationWarning)
        return compile_graph(graph, target, calibration)


@settings(max_examples=examples(30), deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(target=st.sampled_from(["generic-core", "loihi"]), n_in=st.integers(1, 8), n_hidden=st.integers(1, 24),
       alphas=st.tuples(*[st.sampled_from([0.0, 0.5, 0.9, 0.99])] * 2), recurrent=st.sampled_from([None, 0, 1]), seed=st.integers(0, 2**31))
def test_random_two_current_networks_are_bit_exact_between_simulator_and_reference(target, n_in, n_hidden, alphas, recurrent, seed):
    rng = np.random.default_rng(seed)
    compiled = _compile(two_current_network(rng, n_in, n_hidden, 2, alphas, recurrent), two_currents(target), rng, n_in)
    hidden = compiled.qgraph.populations["hidden"]
    assert hidden.currents == 2 and len(hidden.current_decays) == 2
    events = {"x": (rng.random((40, 2, n_in)) < 0.4).astype(np.float32)}
    trace, _ = assert_bit_exact(compiled.program, compiled.qgraph, events)
    assert trace.current["hidden"].shape == (2, 2, n_hidden)


def test_projections_in_one_xylo_memory_share_its_weight_exponent(rng):
    """The two input layers of a two-current hidden layer share Xylo's input weight memory, so they
    store one weight shift, the one the stronger needs; with a shift per projection they would not."""
    graph = two_current_network(rng, 8, 16, 2, slow_scale=1 / 16)
    xylo = load_target("xylo-audio2")
    per_projection = dataclasses.replace(xylo, chip=dataclasses.replace(xylo.chip, module=""), neuron=dataclasses.replace(xylo.neuron, weight_exponent="projection"))
    shifts = lambda compiled: {p.name: p.shift for p in compiled.qgraph.projections}  # noqa: E731
    own, shared = shifts(_compile(graph, per_projection, np.random.default_rng(1), 8)), shifts(_compile(graph, xylo, np.random.default_rng(1), 8))
    assert own["fast"] > own["slow"]
    assert shared["fast"] == shared["slow"] == own["fast"] and shared["fc_out"] == own["fc_out"]


@pytest.mark.skipif(importlib.util.find_spec("xylosim") is None, reason="xylosim is not installed (pip install 'snnmap[xylo]')")
def test_the_readme_two_current_example_runs_and_is_bit_exact_against_xylosim(capsys):
    readme = (Path(__file__).parents[1] / "README.md").read_text()
    start = readme.index("```python\nimport numpy as np\nimport snnmap\n")
    block = readme[start + len("```python\n"):readme.index("```\n", start + 10)]
    exec(compile(block, "README.md", "exec"), {})
    assert capsys.readouterr().out.startswith("bit-exact: yes (")


def _hand_network(target: Target, weights: tuple[int, int], decays: tuple[int, int], decay: int, threshold: int):
    """One input channel into one neuron's two currents (weights[k] into current k), which feeds
    an output neuron, as a QGraph and the Program the compiler's back half makes of it."""
    from snnmap.compilers.partition import core_traffic, partition
    from snnmap.compilers.placement import place
    from snnmap.compilers.program import build_program
    from snnmap.compilers.qgraph import InputPort, Projection, QGraph, QPopulation
    from snnmap.compilers.synapses import NeuronIndex, build_synapses

    one = lambda v: np.full((1,), v, np.int64)  # noqa: E731
    pop = QPopulation("n", (1,), "lif", decay, one(threshold), one(0), np.ones(1), 1.0, 1.0, decays[0], 0.5, decays[1:])
    out = QPopulation("o", (1,), "lif", decay, one(threshold), one(0), np.ones(1), 1.0, 1.0, decays[0])
    projections = tuple(Projection(f"w{k}", f"w{k}", "x", "n", "linear", np.full((1, 1), w, np.float64), current=k) for k, w in enumerate(weights))
    projections += (Projection("out", "out", "n", "o", "linear", np.ones((1, 1)), delay=target.neuron.synaptic_delay),)
    qgraph = QGraph({"x": InputPort("x", (1,), "spikes")}, {"n": pop, "o": out}, projections, {"y": "o"}, target.neuron, target.name)
    index = NeuronIndex.of(qgraph)
    synapses = build_synapses(qgraph, index)
    rates = np.ones(index.sources)
    part = partition(qgraph, index, synapses, target, rates, "energy")
    placement = place(core_traffic(part, index, rates), target.chip, slots=part.core_slot)
    return qgraph, build_program(qgraph, index, synapses, part, placement, target)


@pytest.mark.parametrize("target, weights, decays, decay, expected", [
    # generic-core (leak, then add; 12-bit multiplicative decay toward zero; one saturation of the exact sum):
    # i0 100 -> 50 -> 25 (d 2048), i1 60 -> 45 -> 33 (d 3072, 33.75 truncated), v += i0 + i1 without leak: 160, 255, 313
    ("generic-core", (100, 60), (2048, 3072), 4096, [(100, 60, 160), (50, 45, 255), (25, 33, 313)]),
    # xylo-audio2 (add, then leak by v >> dash; per-term saturation): i0 40 -> 20 -> 10 -> 5 (dash 1), i1 20 -> 15 -> 12 -> 9
    # (dash 2); v: 0 + 35 = 35; 35 - 17 + 22 = 40; 40 - 20 + 14 = 34
    ("xylo-audio2", (40, 20), (1, 2), 1, [(20, 15, 35), (10, 12, 40), (5, 9, 34)]),
])
def test_two_currents_decay_apart_and_sum_into_the_membrane_as_derived_by_hand(target, weights, decays, decay, expected):
    from snnmap.reference import run_reference
    from snnmap.sim import simulate

    spec = load_target(target)
    spec = dataclasses.replace(spec, neuron=dataclasses.replace(spec.neuron, synaptic_currents=2))
    qgraph, program = _hand_network(spec, weights, decays, decay, threshold=1000)
    for steps, (i0, i1, v) in enumerate(expected, start=1):
        inputs = {"x": np.array([1.0] + [0.0] * (steps - 1), np.float32).reshape(steps, 1, 1)}
        for run in (run_reference(qgraph, inputs), simulate(program, inputs)):
            assert run.current["n"].ravel().tolist() == [i0, i1] and run.membrane["n"].ravel().tolist() == [v]
