"""The event simulator against the PyTorch integer reference: bit-exact on every input."""

import dataclasses
import re
import warnings

import numpy as np
import pytest
import torch
from hypothesis import HealthCheck, assume, event, given, settings
from hypothesis import strategies as st
from snnmap.compilers.pipeline import compile_graph
from snnmap.compilers.quantize import QuantizationWarning
from snnmap.hw_models import load_target
from snnmap.hw_models.conformance import check_compartment_conformance, check_conformance, check_current_conformance

from snnmap import SnnmapError
from snnmap.ir import nodes as ir
from snnmap.ir.graph import Edge, Graph
from snnmap.reference import integer_current, integer_drive, integer_step
from snnmap.sim import simulate
from snnmap.sim.neuron import current_step, drive, neuron_step
from conftest import assert_bit_exact, examples

SPEC_VARIANTS = [
    {},
    {"rounding": "floor"},
    {"overflow": "wrap", "state_bits": 12, "threshold_bits": 12, "bias_bits": 12},
    {"decay": "shift"},
    {"threshold_compare": ">"},
    {"reset": "subtract"},
    {"reset": "subtract", "max_spikes_per_step": 3},
    {"weight_bits": 4},
    {"per_channel_weight_scales": False},
    {"weight_exponent": "population"},
    {"weight_exponent": "population", "weight_bits": 4},
    {"synaptic_delay": 1},
    {"synaptic_delay": 1, "reset": "subtract", "max_spikes_per_step": 3, "output_max_spikes_per_step": 1, "max_input_events": 3},
    {"bias_target": "membrane", "current_update": "add_then_leak"},
    {"membrane_saturation": "per_term", "bias_target": "membrane", "state_bits": 12, "threshold_bits": 12, "bias_bits": 12},
    {"current_required": True, "decay": "shift", "rounding": "floor"},
]


def tiny_target(neurons_per_core: int, synapse_bits: int, **neuron):
    """generic-core shrunk so that small layers split across cores, tiles and chips."""
    base = load_target("generic-core")
    chip = dataclasses.replace(base.chip, cores_per_chip=4, cores_per_tile=2, mesh_rows=1, mesh_cols=2, max_chips=256)
    core = dataclasses.replace(base.core, neurons_per_core=neurons_per_core, synapse_memory_bits=synapse_bits)
    return dataclasses.replace(base, chip=chip, core=core, neuron=dataclasses.replace(base.neuron, **neuron))


def _lif(draw, shape):
    alpha = draw(st.sampled_from([0.0, 0.5, 0.9, 1.0]))
    gain = 1.0 if alpha == 1.0 else draw(st.sampled_from([1.0 - alpha, 1.0]))
    f = lambda v: np.asarray(v, np.float32)  # noqa: E731
    alpha_syn = draw(st.sampled_from([0.0, 0.0, 0.5, 0.8]))  # a CUBA current in half of the layers
    return ir.LIF(alpha=f(alpha), gain=f(gain), v_threshold=f(draw(st.sampled_from([0.5, 1.0]))), alpha_syn=f(alpha_syn))


@st.composite
def random_networks(draw):
    """Random graphs of conv, pooling (max/sum/avg), linear and concat between LIF layers
    (plain and current-based, some with recurrent conv or linear weights onto themselves or
    feedback from the last layer), ending in a LIF or an LI readout."""
    rng = np.random.default_rng(draw(st.integers(0, 2**31)))
    scale = draw(st.sampled_from([0.5, 1.5, 4.0]))
    w = lambda *shape: (rng.standard_normal(shape) * scale / np.sqrt(np.prod(shape[1:]))).astype(np.float32)  # noqa: E731
    channels, size = draw(st.integers(1, 3)), draw(st.integers(4, 8))
    nodes = {"image": ir.Input((channels, size, size))}
    edges = []
    last, shape = "image", (channels, size, size)
    for i in range(draw(st.integers(1, 2))):
        out, k = draw(st.integers(1, 3)), draw(st.sampled_from([1, 3]))
        stride, dilation = draw(st.integers(1, 2)), draw(st.integers(1, 2))
        groups = draw(st.sampled_from([g for g in (1, 2, 3) if out % g == 0 and shape[0] % g == 0]))
        nodes[f"conv{i}"] = ir.Conv2d(w(out, shape[0] // groups, k, k), w(out) if draw(st.booleans()) else None, stride,
                                      dilation * (k // 2), dilation, groups)
        side = (shape[1] - 1) // stride + 1
        nodes[f"lif{i}"] = _lif(draw, None)
        edges += [Edge(last, f"conv{i}"), Edge(f"conv{i}", f"lif{i}")]
        if draw(st.booleans()):  # a recurrent conv on the layer's own spikes
            nodes[f"rec{i}"] = ir.Conv2d(w(out, out, 3, 3), None, 1, 1)
            edges += [Edge(f"lif{i}", f"rec{i}"), Edge(f"rec{i}", f"lif{i}", delay=1)]
        last, shape = f"lif{i}", (out, side, side)
        if side >= 2 and draw(st.booleans()):
            kind = draw(st.sampled_from(["max", "sum", "avg"]))
            if kind == "max":
                nodes[f"pool{i}"] = ir.MaxPool2d(2)
                edges.append(Edge(last, f"pool{i}"))
            else:
                nodes[f"pool{i}"] = (ir.SumPool2d if kind == "sum" else ir.AvgPool2d)(2)
                nodes[f"pool{i}_lif"] = _lif(draw, None)
                edges += [Edge(last, f"pool{i}"), Edge(f"pool{i}", f"pool{i}_lif")]
            last, shape = (f"pool{i}" if kind == "max" else f"pool{i}_lif"), (shape[0], side // 2, side // 2)
    nodes["flat"] = ir.Flatten()
    edges.append(Edge(last, "flat"))
    features = int(np.prod(shape))
    branch = draw(st.booleans())
    if branch:  # a second, dense-input path joined by Concat, as in the paper's network
        nodes["kin"] = ir.Input((3,))
        nodes["fk"] = ir.Linear(w(4, 3), w(4))
        nodes["fk_lif"] = _lif(draw, None)
        nodes["cat"] = ir.Concat()
        edges += [Edge("kin", "fk"), Edge("fk", "fk_lif"), Edge("flat", "cat", 0), Edge("fk_lif", "cat", 1)]
        head, features = "cat", features + 4
    else:
        head = "flat"
    outputs = draw(st.integers(1, 5))
    nodes["fc"] = ir.Linear(w(outputs, features), w(outputs))
    readout = draw(st.booleans())
    lif = _lif(draw, None)
    nodes["fc_lif"] = ir.LI(lif.alpha, lif.gain, lif.alpha_syn) if readout else lif
    nodes["out"] = ir.Output()
    edges += [Edge(head, "fc"), Edge("fc", "fc_lif"), Edge("fc_lif", "out")]
    if not readout and draw(st.booleans()):  # an all-to-all recurrent Linear with a bias
        nodes["fc_rec"] = ir.Linear(w(outputs, outputs), w(outputs))
        edges += [Edge("fc_lif", "fc_rec"), Edge("fc_rec", "fc_lif", delay=1)]
    if branch and not readout and draw(st.booleans()):  # feedback from the last layer into the kinematics branch: a longer cycle
        nodes["fb"] = ir.Linear(w(4, outputs), None)
        edges += [Edge("fc_lif", "fb"), Edge("fb", "fk_lif", delay=1)]
    graph = Graph(nodes, edges)
    steps, batch = 6, draw(st.integers(1, 2))
    inputs = {"image": (rng.random((steps, batch, channels, size, size)) < 0.4).astype(np.float32)}
    if branch:
        inputs["kin"] = rng.standard_normal((steps, batch, 3)).astype(np.float32)
    return graph, inputs, rng


# outcomes that are correct refusals, not failures: a neuron too big for the tiny core,
# OR neurons on a multi-spike target, alpha 1 on a shift-decay target, a projection too weak
# for the weight format next to the others into its layer
REFUSALS = ("cannot fit one neuron", "OR neurons compute a max only for binary spikes", "shift decay always leaks", "quantizes to all zeros")


@settings(max_examples=examples(60), deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(case=random_networks(), neurons=st.sampled_from([3, 8, 32]), memory=st.sampled_from([400, 4000, 1 << 20]),
       variant=st.sampled_from(SPEC_VARIANTS))
def test_random_networks_split_across_cores_and_chips_are_bit_exact(case, neurons, memory, variant):
    graph, calibration, rng = case
    target = tiny_target(neurons, memory, **variant)
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", QuantizationWarning)
            compiled = compile_graph(graph, target, calibration)
    except SnnmapError as exc:
        reason = next((reason for reason in REFUSALS if reason in str(exc)), None)
        assert reason is not None, exc
        event(f"refused: {reason}")  # counted by --hypothesis-show-statistics
        return
    events = target.neuron.max_input_events  # above 1, spike inputs carry event counts; counts above the limit are clipped
    fresh = {k: (rng.integers(0, events + 2, v.shape) if events > 1 else rng.random(v.shape) < 0.5).astype(np.float32) if k == "image"
             else rng.standard_normal(v.shape).astype(np.float32) * 3 for k, v in calibration.items()}
    assert_bit_exact(compiled.program, compiled.qgraph, fresh)
    event("compiled and bit-exact")
    if neurons == 3 and compiled.program.neurons > 12:  # at most 3 neurons per core, 4 cores per chip
        assert compiled.program.cores > 4 and compiled.placement.n_chips > 1


def _as_numpy(step, shift):
    def adapted(spec, params, v, current):
        input_bias, membrane_bias = (params.bias, 0) if spec.bias_target == "input" else (0, params.bias)
        out = step(spec, params.decay, np.full(np.shape(v), params.threshold, np.int64), np.asarray(v, np.int64),
                   shift(spec, np.asarray(current, np.int64), input_bias), membrane_bias)
        return tuple(np.asarray(x) for x in out)
    return adapted


def _reference_step(spec, decay, threshold, v, current, bias):
    return integer_step(spec, decay, torch.from_numpy(threshold), torch.from_numpy(v), torch.from_numpy(current), bias)


def _reference_drive(spec, synaptic, input_bias):
    return integer_drive(spec, torch.from_numpy(synaptic), input_bias).numpy()


def test_both_implementations_pass_the_conformance_vectors():
    assert check_conformance(_as_numpy(_reference_step, _reference_drive)) == []
    assert check_conformance(_as_numpy(neuron_step, drive)) == []


def test_both_implementations_pass_the_compartment_vectors():
    """Steps 1 to 5 with a current (Loihi's u and v, hand-derived from Lava's formulas), each implementation's own functions."""
    def reference(spec, params, decay, i, v, synaptic):
        input_bias, membrane_bias = (params.bias, 0) if spec.bias_target == "input" else (0, params.bias)
        i = integer_current(spec, decay, torch.from_numpy(i), integer_drive(spec, torch.from_numpy(synaptic), input_bias))[0]
        v, spikes = integer_step(spec, params.decay, torch.full(v.shape, params.threshold), torch.from_numpy(v), i, membrane_bias)
        return i.numpy(), v.numpy(), spikes.numpy()

    def simulator(spec, params, decay, i, v, synaptic):
        input_bias, membrane_bias = (params.bias, 0) if spec.bias_target == "input" else (0, params.bias)
        i = current_step(spec, decay, i, drive(spec, synaptic, input_bias))
        v, spikes = neuron_step(spec, params.decay, np.full(v.shape, params.threshold, np.int64), v, i, membrane_bias)
        return i, v, spikes

    assert check_compartment_conformance(reference) == []
    assert check_compartment_conformance(simulator) == []
    wrong = lambda spec, params, decay, i, v, synaptic: simulator(dataclasses.replace(spec, current_range="twos_complement"), params, decay, i, v, synaptic)  # noqa: E731
    assert [f.split()[0] for f in check_compartment_conformance(wrong)] == ["loihi_u_wrap_edges"]


def test_both_implementations_pass_the_current_vectors():
    def reference_current(spec, decay, i, current):
        return integer_current(spec, decay, torch.from_numpy(i), torch.from_numpy(current))[0].numpy()

    assert check_current_conformance(reference_current) == []
    assert check_current_conformance(current_step) == []
    wrong = lambda spec, decay, i, current: current_step(spec, decay, i, current) + (i != 0)  # noqa: E731
    assert len(check_current_conformance(wrong)) >= 4


def test_paper_network_is_bit_exact_over_many_frames(paper_compiled, paper_frames):
    compiled, _ = paper_compiled
    trace, ref = assert_bit_exact(compiled.program, compiled.qgraph, paper_frames)
    assert all(ref.spikes[name].any() for name in ref.spikes), "every layer should fire"
    assert trace.counters["sops"].sum() > 0


def _dyadic_recurrent_graph(rng):
    """Recurrent and CUBA layers with weights in quarters, so float32 and float64 agree exactly."""
    q = lambda *shape: (rng.integers(-6, 7, shape) / 4).astype(np.float32)  # noqa: E731
    f = lambda v: np.asarray(v, np.float32)  # noqa: E731
    nodes = {"x": ir.Input((2, 5, 5)), "conv": ir.Conv2d(q(3, 2, 3, 3), q(3), 1, 1), "l1": ir.LIF(f(0.5), f(1.0), f(1.0), alpha_syn=f(0.5)),
             "rc": ir.Conv2d(q(3, 3, 3, 3), None, 1, 1), "flat": ir.Flatten(), "fc": ir.Linear(q(4, 75), q(4)),
             "l2": ir.LIF(f(0.75), f(1.0), f(1.0)), "rec": ir.Linear(q(4, 4), q(4)), "out": ir.Output()}
    edges = [Edge("x", "conv"), Edge("conv", "l1"), Edge("l1", "rc"), Edge("rc", "l1", delay=1), Edge("l1", "flat"), Edge("flat", "fc"),
             Edge("fc", "l2"), Edge("l2", "rec"), Edge("rec", "l2", delay=1), Edge("l2", "out")]
    return Graph(nodes, edges)


def test_recurrent_and_cuba_layers_lower_exactly_and_run_bit_exactly(rng):
    from snnmap.compilers.lower import lower
    from snnmap.interpreter import run_graph
    from snnmap.reference import run_float

    graph = _dyadic_recurrent_graph(rng)
    x = (rng.random((16, 3, 2, 5, 5)) < 0.5).astype(np.float32)
    ours = run_graph(graph, {"x": x}, record=["l1", "l2"]).recorded
    lowered = lower(graph)
    assert {p.name: p.delay for p in lowered.projections} == {"conv": 0, "rc": 1, "fc": 0, "rec": 1}
    theirs = run_float(lowered, {"x": x}).spikes
    for name in ("l1", "l2"):
        assert 0 < ours[name].mean() < 1
        np.testing.assert_array_equal(ours[name], theirs[name], err_msg=name)
    compiled = compile_graph(graph, tiny_target(8, 4000), {"x": x})
    assert compiled.program.cores > 2
    fresh = {"x": (rng.random((12, 2, 2, 5, 5)) < 0.5).astype(np.float32)}
    trace, ref = assert_bit_exact(compiled.program, compiled.qgraph, fresh)
    assert ref.spikes["l2"].any()
    from snnmap.reports.counting import sops_from_spikes

    assert trace.counters["sops"].sum() == sops_from_spikes(compiled.qgraph, ref.spikes, fresh)[0]  # recurrent SOPs counted once per spike
    from snnmap.comparison import compare

    assert set(ref.current) == {"l1"} and compare(trace, ref, list(ref.spikes)).exact
    trace.current["l1"][0].flat[0] += 1
    verdict = compare(trace, ref, list(ref.spikes))
    assert not verdict.exact and verdict.mismatch.what == "current" and "final current" in verdict.line()


def test_cycles_need_a_delay_and_only_self_recurrence_lowers(rng, tmp_path):
    from snnmap.compilers.lower import LoweringError, lower
    from snnmap.ir.serialize import load_graph, save_graph

    graph = _dyadic_recurrent_graph(rng)
    save_graph(graph, tmp_path / "g")
    assert load_graph(tmp_path / "g") == graph
    undelayed = Graph(graph.nodes, [Edge(e.src, e.dst, e.port) for e in graph.edges])
    with pytest.raises(SnnmapError, match="cycle through .* without a delay"):
        undelayed.shapes()
    mismatched = Graph(graph.nodes, [e for e in graph.edges if e.dst != "l1" or not e.delay] + [Edge("rc", "l2", delay=1)])
    with pytest.raises(SnnmapError, match="recurrent edge rc -> l2: .* must match"):
        mismatched.shapes()
    forward = Graph({**graph.nodes, "skip": ir.Linear(np.full((4, 75), 0.25, np.float32))}, [*graph.edges, Edge("flat", "skip"), Edge("skip", "l2", delay=1)])
    with pytest.raises(LoweringError, match="recurrent edge skip -> l2: it reads 'l1', which comes before 'l2', so the delay closes no cycle"):
        lower(forward)


def test_feedback_from_a_later_layer_is_exact_in_the_references_and_on_the_simulator(rng):
    """A two-layer cycle a -> b -> (delayed) a: the references evaluate it step-major."""
    from snnmap.compilers.lower import lower
    from snnmap.interpreter import run_graph
    from snnmap.reference import run_float
    from snnmap.reports.counting import sops_from_spikes

    q = lambda *shape: (rng.integers(-4, 7, shape) / 4).astype(np.float32)  # noqa: E731
    f = lambda v: np.asarray(v, np.float32)  # noqa: E731
    nodes = {"x": ir.Input((4,)), "fc1": ir.Linear(q(6, 4), q(6)), "a": ir.LIF(f(0.5), f(1.0), f(1.0), alpha_syn=f(0.25)),
             "fc2": ir.Linear(q(5, 6), q(5)), "b": ir.LIF(f(0.75), f(1.0), f(1.0)), "fb": ir.Linear(q(6, 5), q(6)), "out": ir.Output()}
    edges = [Edge("x", "fc1"), Edge("fc1", "a"), Edge("a", "fc2"), Edge("fc2", "b"), Edge("b", "fb"), Edge("fb", "a", delay=1), Edge("b", "out")]
    graph = Graph(nodes, edges)
    x = (rng.random((25, 3, 4)) < 0.5).astype(np.float32)
    ours = run_graph(graph, {"x": x}, record=["a", "b"]).recorded
    lowered = lower(graph)
    assert [(p.src, p.dst) for p in lowered.projections if p.delay] == [("b", "a")]
    theirs = run_float(lowered, {"x": x}).spikes
    for name in ("a", "b"):
        assert 0 < ours[name].mean() < 1
        np.testing.assert_array_equal(ours[name], theirs[name], err_msg=name)
    compiled = compile_graph(graph, tiny_target(3, 4000), {"x": x})
    fresh = {"x": (rng.random((20, 2, 4)) < 0.5).astype(np.float32)}
    trace, ref = assert_bit_exact(compiled.program, compiled.qgraph, fresh)
    assert ref.spikes["b"].any() and compiled.program.cores >= 4
    assert trace.counters["sops"].sum() == sops_from_spikes(compiled.qgraph, ref.spikes, fresh)[0]


@settings(max_examples=examples(25), deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(case=random_networks())
def test_random_networks_round_trip_through_nir(case, tmp_path_factory):
    """Export to NIR and read back is the identity on random graphs, CUBA, recurrent and readout layers included."""
    from snnmap.frontends.nir import read_nir
    from snnmap.frontends.nir_export import write_nir

    graph, _, _ = case
    path = tmp_path_factory.mktemp("nir") / "g.nir"
    # NIR has no current-based integrate-and-fire (a CubaLIF needs tau_mem < inf): a correct refusal
    assume(not any(isinstance(n, (ir.LIF, ir.LI)) and n.alpha_syn.any() and (n.alpha == 1).any() for n in graph.nodes.values()))
    write_nir(graph, path)
    assert read_nir(path) == graph


def test_a_recurrent_layers_bias_drives_the_first_step_too():
    """Before the first step the network has emitted no spikes, so a recurrent Linear gives its bias (as snnTorch's RLeaky)."""
    from snnmap.compilers.lower import lower
    from snnmap.interpreter import run_graph
    from snnmap.reference import run_float

    f = lambda v: np.asarray(v, np.float32)  # noqa: E731
    nodes = {"x": ir.Input((2,)), "fc": ir.Linear(np.zeros((2, 2), np.float32)), "l": ir.LIF(f(0.5), f(1.0), f(0.5)),
             "rec": ir.Linear(np.zeros((2, 2), np.float32), f([0.8, 0.3])), "out": ir.Output()}
    graph = Graph(nodes, [Edge("x", "fc"), Edge("fc", "l"), Edge("l", "rec"), Edge("rec", "l", delay=1), Edge("l", "out")])
    x = np.zeros((3, 1, 2), np.float32)
    ours = run_graph(graph, {"x": x}).outputs["out"][:, 0]
    np.testing.assert_array_equal(ours, [[1, 0], [1, 0], [1, 1]])  # 0.3, then 0.15 + 0.3 = 0.45, then 0.525
    np.testing.assert_array_equal(run_float(lower(graph), {"x": x}).spikes["l"][:, 0], ours)


def test_a_neuron_fed_only_through_a_delay_is_a_clear_error():
    f = lambda v: np.asarray(v, np.float32)  # noqa: E731
    nodes = {"x": ir.Input((2,)), "l": ir.LIF(f(0.5), f(1.0), f(1.0)), "rec": ir.Linear(np.eye(2, dtype=np.float32)), "out": ir.Output()}
    graph = Graph(nodes, [Edge("l", "rec"), Edge("rec", "l", delay=1), Edge("l", "out"), Edge("x", "rec")])
    with pytest.raises(SnnmapError, match="'l' \\(LIF\\) has only recurrent inputs"):
        graph.shapes()


def _weak_next_to_strong(case: str, rng):
    """The three networks the deep property run refused under one exponent per layer: a conv
    beside a strong recurrent conv onto its layer; a recurrent Linear beside a strong
    feed-forward one; one half of a Concat-split Linear beside the other half."""
    f = lambda v: np.asarray(v, np.float32)  # noqa: E731
    w = lambda scale, *shape: (rng.standard_normal(shape) * scale).astype(np.float32)  # noqa: E731
    lif = lambda: ir.LIF(f(0.5), f(1.0), f(1.0))  # noqa: E731
    if case == "recurrent conv":
        nodes = {"x": ir.Input((1, 5, 5)), "conv0": ir.Conv2d(w(0.6, 2, 1, 3, 3), None, 1, 1), "lif0": lif(),
                 "rec0": ir.Conv2d(w(300.0, 2, 2, 3, 3), None, 1, 1), "flat": ir.Flatten(), "fc": ir.Linear(w(0.5, 3, 50)),
                 "fc_lif": lif(), "out": ir.Output()}
        edges = [Edge("x", "conv0"), Edge("conv0", "lif0"), Edge("lif0", "rec0"), Edge("rec0", "lif0", delay=1), Edge("lif0", "flat"),
                 Edge("flat", "fc"), Edge("fc", "fc_lif"), Edge("fc_lif", "out")]
        return Graph(nodes, edges), {}
    if case == "recurrent linear":
        nodes = {"x": ir.Input((1, 4, 4)), "flat": ir.Flatten(), "fc": ir.Linear(w(1.0, 3, 16)), "fc_lif": lif(),
                 "fc_rec": ir.Linear(w(0.02, 3, 3)), "out": ir.Output()}
        edges = [Edge("x", "flat"), Edge("flat", "fc"), Edge("fc", "fc_lif"), Edge("fc_lif", "fc_rec"), Edge("fc_rec", "fc_lif", delay=1),
                 Edge("fc_lif", "out")]
        return Graph(nodes, edges), {"weight_bits": 4}
    nodes = {"x": ir.Input((1, 4, 4)), "pool0": ir.MaxPool2d(2), "flat": ir.Flatten(), "kin": ir.Input((3,)), "fk": ir.Linear(w(1.0, 4, 3)),
             "fk_lif": lif(), "cat": ir.Concat(), "fc": ir.Linear(np.concatenate([w(0.02, 2, 4), w(2.0, 2, 4)], axis=1)),
             "fc_lif": lif(), "out": ir.Output()}
    edges = [Edge("x", "pool0"), Edge("pool0", "flat"), Edge("kin", "fk"), Edge("fk", "fk_lif"), Edge("flat", "cat", 0), Edge("fk_lif", "cat", 1),
             Edge("cat", "fc"), Edge("fc", "fc_lif"), Edge("fc_lif", "out")]
    return Graph(nodes, edges), {"weight_bits": 4}


@pytest.mark.parametrize("case, weak", [("recurrent conv", "conv0"), ("recurrent linear", "fc_rec"), ("concat split", "fc[pool0]")])
def test_a_weak_projection_beside_a_strong_one_compiles_with_its_own_exponent(case, weak, rng):
    graph, neuron = _weak_next_to_strong(case, rng)
    inputs = {"x": (rng.random((8, 2, *graph.nodes["x"].shape)) < 0.5).astype(np.float32)}
    if "kin" in graph.nodes:
        inputs["kin"] = rng.standard_normal((8, 2, 3)).astype(np.float32)
    with pytest.raises(SnnmapError, match=f"layer {re.escape(repr(weak))} quantizes to all zeros"):
        compile_graph(graph, tiny_target(8, 4000, weight_exponent="population", **neuron), inputs)
    compiled = compile_graph(graph, tiny_target(8, 4000, **neuron), inputs)
    shifts = {p.name: p.shift for p in compiled.qgraph.projections}
    assert shifts[weak] < max(shifts.values()) and np.abs(next(p.weight for p in compiled.qgraph.projections if p.name == weak)).max() > 0
    fresh = {k: (rng.random(v.shape) < 0.5).astype(np.float32) if k == "x" else rng.standard_normal(v.shape).astype(np.float32) for k, v in inputs.items()}
    _, ref = assert_bit_exact(compiled.program, compiled.qgraph, fresh)
    layer = next(p.dst for p in compiled.qgraph.projections if p.name == weak)
    assert 0 < ref.spikes[layer].mean() < 1, "the layer the weak projection feeds should fire, but not always"


def test_a_delay_1_target_pipelines_its_layers_within_a_step(rng):
    """Delay 0: a step is the sum over layers of the busiest core. Delay 1: the layers overlap,
    so the step is the core with the most work over all layers (one tile here: no hops)."""
    graph = _dyadic_recurrent_graph(rng)
    base = tiny_target(8, 4000)
    one_tile = dataclasses.replace(base, chip=dataclasses.replace(base.chip, cores_per_chip=16, cores_per_tile=16, mesh_rows=1, mesh_cols=1, max_chips=1))
    x = {"x": (rng.random((10, 1, 2, 5, 5)) < 0.5).astype(np.float32)}
    latency = {}
    for delay in (0, 1):
        target = dataclasses.replace(one_tile, neuron=dataclasses.replace(one_tile.neuron, synaptic_delay=delay))
        compiled = compile_graph(graph, target, x)
        assert compiled.program.cores > 2
        trace = simulate(compiled.program, x)
        barrier = target.timing.cycles(target.timing.barrier_ns(1))
        busiest = trace.counters["cycles"].max(axis=2)  # each core's work over all its waves
        if delay:
            np.testing.assert_allclose(trace.latency_cycles, busiest + barrier)
        else:
            assert np.all(trace.latency_cycles >= busiest + barrier) and np.any(trace.latency_cycles > busiest + barrier)
        latency[delay] = trace.latency_cycles.mean()
    assert latency[1] < latency[0]
