"""Xylo Audio 2's neuron semantics as target data: simulator, integer reference and XyloSim agree.

The Xylo options of the NeuronSpec (input added to the current before its leak, bias on the
membrane, per-term membrane saturation, per-event current saturation in source order,
one-step delay between layers, 31 spikes per hidden neuron and 1 per output, 0..15 input
events) are checked here on random Xylo-shaped networks: snnmap's event simulator against
its PyTorch integer reference, and, where ``xylosim`` is installed, against SynSense's
XyloSim 0.1.3 on the same integer configuration.
"""

import dataclasses
import importlib.util
import warnings

import numpy as np
import pytest
from hypothesis import HealthCheck, event, given, settings
from hypothesis import strategies as st

from conftest import assert_bit_exact, examples
from snnmap import SnnmapError
from snnmap.chips.xylo import xylo_configuration
from snnmap.compilers.pipeline import compile_graph
from snnmap.compilers.quantize import QuantizationWarning
from snnmap.hw_models import load_target
from snnmap.ir import nodes as ir
from snnmap.ir.graph import Edge, Graph

XYLO_NEURON = dict(
    weight_bits=8, state_bits=16, threshold_bits=16, bias_bits=16, decay="shift", decay_bits=4, rounding="floor",
    overflow="saturate", threshold_compare=">=", reset="subtract", max_spikes_per_step=31, output_max_spikes_per_step=1,
    synaptic_delay=1, per_channel_weight_scales=True, synaptic_current=True, current_required=True,
    current_update="add_then_leak", bias_target="membrane", membrane_saturation="per_term",
    accumulation="saturate_per_event", max_input_events=15, weight_exponent="memory",
)
"""Xylo Audio 2 as its target file and XyloSim 0.1.3 define it."""


def xylo_like_target():
    return load_target("xylo-audio2")


def test_the_builtin_target_has_xylos_neurons_and_pools():
    target = load_target("xylo-audio2")
    assert target.neuron == dataclasses.replace(target.neuron, **XYLO_NEURON)
    hidden, output = target.core_groups
    assert (hidden.name, hidden.core.neurons_per_core, output.name, output.core.neurons_per_core) == ("hidden", 1000, "output", 8)
    assert target.chip.input_channels == 16
    assert [(m.sources, m.layout, m.entries) for m in hidden.core.memory] == [("input", "expanded", 16000), ("local", "sparse", 32000)]


def _dash_alpha(rng, most: int) -> float:
    """A random decay alpha = 1 - 2**-dash, dash in 1..most (the shift decay represents it exactly)."""
    return 1.0 - 2.0 ** -int(rng.integers(1, most + 1))


def _cuba(rng, currents: int = 1):
    f = lambda v: np.asarray(v, np.float32)  # noqa: E731
    alpha_syn = [_dash_alpha(rng, 5) for _ in range(currents)]
    return ir.LIF(alpha=f(_dash_alpha(rng, 6)), gain=f(1.0), v_threshold=f(1.0), alpha_syn=f(alpha_syn if currents > 1 else alpha_syn[0]), currents=currents)


def xylo_network(rng, n_in: int, n_hidden: int, n_out: int, recurrent: bool, bias: bool, currents: int = 1) -> Graph:
    """Input -> Linear -> CUBA LIF (hidden, optionally recurrent) -> Linear -> CUBA LIF (output).
    With ``currents`` 2 the hidden neurons have both of Xylo's synaptic currents, each with its
    own dash: a second input layer feeds current 1, and the recurrent layer a random one."""
    w = lambda scale, *shape: (rng.standard_normal(shape) * scale / np.sqrt(shape[1])).astype(np.float32)  # noqa: E731
    nodes = {"x": ir.Input((n_in,)), "fc_in": ir.Linear(w(1.0, n_hidden, n_in), w(0.1, n_hidden, 1).ravel() if bias else None),
             "hidden": _cuba(rng, currents), "fc_out": ir.Linear(w(3.0, n_out, n_hidden), w(0.1, n_out, 1).ravel() if bias else None),
             "output": _cuba(rng), "y": ir.Output()}
    edges = [Edge("x", "fc_in"), Edge("fc_in", "hidden"), Edge("hidden", "fc_out"), Edge("fc_out", "output"), Edge("output", "y")]
    if currents > 1:
        nodes["fc_in_slow"] = ir.Linear(w(rng.choice([0.3, 1.0, 3.0]), n_hidden, n_in))
        edges += [Edge("x", "fc_in_slow"), Edge("fc_in_slow", "hidden", port=1)]
    if recurrent:
        nodes["fc_rec"] = ir.Linear(w(1.0, n_hidden, n_hidden))
        edges += [Edge("hidden", "fc_rec"), Edge("fc_rec", "hidden", port=int(rng.integers(currents)), delay=1)]
    return Graph(nodes, edges)


def _compile(graph, rng, n_in, steps=40):
    calibration = {"x": rng.integers(0, 6, (steps, 2, n_in)).astype(np.float32)}
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", QuantizationWarning)
        return compile_graph(graph, xylo_like_target(), calibration)


network_shapes = st.tuples(st.integers(1, 16), st.integers(1, 48), st.integers(1, 8), st.booleans(), st.booleans(), st.integers(0, 2**31), st.sampled_from([1, 2]))
needs_xylosim = pytest.mark.skipif(importlib.util.find_spec("xylosim") is None, reason="xylosim is not installed (pip install 'snnmap[xylo]')")


def _random_compiled(shape):
    """A random Xylo-shaped network compiled for Xylo's neurons and its generator, or None
    where the quantizer correctly refuses it (a projection too weak even at weight exponent 0)."""
    n_in, n_hidden, n_out, recurrent, bias, seed, currents = shape
    rng = np.random.default_rng(seed)
    try:
        compiled = _compile(xylo_network(rng, n_in, n_hidden, n_out, recurrent, bias, currents), rng, n_in)
    except SnnmapError as exc:
        assert "quantizes to all zeros" in str(exc), exc
        event("refused: quantizes to all zeros")
        return None, rng
    return compiled, rng


@settings(max_examples=examples(60), deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(shape=network_shapes)
def test_random_xylo_networks_are_bit_exact_between_simulator_and_reference(shape):
    compiled, rng = _random_compiled(shape)
    if compiled is None:
        return
    events = {"x": rng.integers(0, 20, (50, 2, shape[0])).astype(np.float32)}  # above 15 the chip clips
    _, ref = assert_bit_exact(compiled.program, compiled.qgraph, events)
    assert ref.spikes["hidden"].max() <= 31 and ref.spikes["output"].max() <= 1


@needs_xylosim
@settings(max_examples=examples(200), deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(shape=network_shapes)
def test_random_xylo_networks_match_xylosim_step_by_step(shape):
    from snnmap.chips.xylo import run_xylosim
    from snnmap.reference import run_reference

    compiled, rng = _random_compiled(shape)
    if compiled is None:
        return
    n_in = shape[0]
    config = xylo_configuration(compiled.qgraph)
    assert max(config.shift_in, config.shift_rec, config.shift_out) <= 7  # Xylo's weight shift registers hold 0..7
    raster = rng.integers(0, 20, (50, n_in))
    ref = run_reference(compiled.qgraph, {"x": raster[:, None].astype(np.float32)})
    chip = run_xylosim(config, raster)
    np.testing.assert_array_equal(ref.spikes["hidden"][:, 0], chip.hidden_spikes, err_msg="hidden spikes")
    np.testing.assert_array_equal(ref.spikes["output"][:, 0], chip.output_spikes, err_msg="output spikes")
    np.testing.assert_array_equal(ref.membrane["hidden"][0], chip.hidden_membrane[-1], err_msg="hidden membranes")
    currents = shape[-1]
    np.testing.assert_array_equal(ref.current["hidden"][0], chip.hidden_current[-1][:currents].squeeze(0) if currents == 1 else chip.hidden_current[-1],
                                  err_msg="hidden currents")
    np.testing.assert_array_equal(chip.hidden_current[-1][currents:], 0, err_msg="an unused synapse")
    np.testing.assert_array_equal(ref.membrane["output"][0], chip.output_membrane[-1], err_msg="output membranes")
    np.testing.assert_array_equal(ref.current["output"][0], chip.output_current[-1], err_msg="output currents")
    event("some register saturated" if sum(ref.saturated.values()) else "no register saturated")  # --hypothesis-show-statistics
    event("outputs spiked" if chip.output_spikes.any() else "outputs silent")
    event(f"{currents} synaptic current(s)")


def test_a_plain_lif_is_refused_where_every_input_passes_a_leaking_current(rng):
    graph = xylo_network(rng, 4, 8, 2, False, False)
    plain = Graph({**graph.nodes, "hidden": ir.LIF(np.float32(0.5), np.float32(1.0), np.float32(1.0))}, graph.edges)
    with pytest.raises(SnnmapError, match="'hidden' has no synaptic current.*train the layer with a synaptic current"):
        _compile(plain, rng, 4)


def test_a_conv_is_refused_on_linear_only_neurons(rng):
    f = lambda v: np.asarray(v, np.float32)  # noqa: E731
    nodes = {"x": ir.Input((1, 4, 4)), "conv": ir.Conv2d(rng.standard_normal((2, 1, 3, 3)).astype(np.float32), None, 1, 1),
             "lif": ir.LIF(f(0.5), f(1.0), f(1.0), alpha_syn=f(0.5)), "flat": ir.Flatten(), "fc": ir.Linear(rng.standard_normal((2, 32)).astype(np.float32)),
             "out": ir.LIF(f(0.5), f(1.0), f(1.0), alpha_syn=f(0.5)), "y": ir.Output()}
    graph = Graph(nodes, [Edge("x", "conv"), Edge("conv", "lif"), Edge("lif", "flat"), Edge("flat", "fc"), Edge("fc", "out"), Edge("out", "y")])
    with pytest.raises(SnnmapError, match="layer 'conv' is a convolution; .*Linear"):
        compile_graph(graph, xylo_like_target(), {"x": np.ones((4, 1, 1, 4, 4), np.float32)})


@needs_xylosim
def test_verify_against_xylosim_through_the_cli(tmp_path, rng, capsys):
    from snnmap.cli import main
    from snnmap.frontends.nir_export import write_nir

    write_nir(xylo_network(rng, 12, 40, 4, True, True), tmp_path / "net.nir")
    np.savez(tmp_path / "events.npz", x=rng.integers(0, 20, (60, 2, 12)).astype(np.float32))
    assert main(["compile", str(tmp_path / "net.nir"), "--target", "xylo-audio2", "--input", str(tmp_path / "events.npz"), "-o", str(tmp_path / "out")]) == 0
    capsys.readouterr()
    assert main(["verify", str(tmp_path / "out"), "--against", "xylosim", "--input", str(tmp_path / "events.npz"), "--frames", "60"]) == 0
    line = capsys.readouterr().out
    assert line.startswith("bit-exact: yes") and "over 60 timesteps x 2 samples" in line and not line.startswith("bit-exact: yes (0 spikes")


@needs_xylosim
def test_a_spec_that_is_not_xylos_is_caught_by_xylosim(rng):
    """The same network under snnmap's default current order (leak, then add) disagrees with the chip."""
    from snnmap.chips.xylo import xylosim_run
    from snnmap.sim import simulate
    from snnmap.comparison import compare

    graph = xylo_network(rng, 8, 24, 3, True, False)
    base = xylo_like_target()
    wrong = dataclasses.replace(base, neuron=dataclasses.replace(base.neuron, current_update="leak_then_add"))
    calibration = {"x": rng.integers(0, 6, (40, 2, 8)).astype(np.float32)}
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", QuantizationWarning)
        compiled = compile_graph(graph, wrong, calibration)
    events = {"x": rng.integers(0, 20, (40, 1, 8)).astype(np.float32)}
    verdict = compare(simulate(compiled.program, events), xylosim_run(compiled.qgraph, events), list(compiled.qgraph.populations), "xylosim")
    assert not verdict.exact and "xylosim" in verdict.line().splitlines()[1]


def test_a_missing_xylosim_is_one_line_saying_how_to_install_it(monkeypatch, rng):
    import sys

    from snnmap.chips.xylo import run_xylosim

    compiled = _compile(xylo_network(rng, 4, 8, 2, False, False), rng, 4)
    monkeypatch.setitem(sys.modules, "xylosim.v2", None)
    with pytest.raises(SnnmapError, match=r"xylosim is not installed; pip install 'snnmap\[xylo\]'"):
        run_xylosim(xylo_configuration(compiled.qgraph), np.zeros((3, 4), np.int64))


def test_networks_xylo_cannot_hold_are_one_line_errors(rng):
    f = lambda v: np.asarray(v, np.float32)  # noqa: E731
    direct = Graph({"x": ir.Input((4,)), "fc": ir.Linear(rng.standard_normal((2, 4)).astype(np.float32)),
                    "output": ir.LIF(f(0.5), f(1.0), f(1.0), alpha_syn=f(0.5)), "y": ir.Output()},
                   [Edge("x", "fc"), Edge("fc", "output"), Edge("output", "y")])
    with pytest.raises(SnnmapError, match=r"layer 'output' fits no core of xylo-audio2: no weight memory of the core takes synapses from input sources \('x' -> 'output'; it takes remote\)"):
        _compile(direct, rng, 4)
    plain = compile_graph(xylo_network(rng, 4, 8, 2, False, False), load_target("generic-core"), {"x": np.ones((4, 1, 4), np.float32)})
    with pytest.raises(SnnmapError, match="not a LIF with a synaptic current; Xylo neurons are current-based"):
        xylo_configuration(dataclasses.replace(plain.qgraph, populations={k: dataclasses.replace(v, current_decay=None) for k, v in plain.qgraph.populations.items()}))


def test_an_integrating_current_with_a_bias_is_refused_and_without_one_compiles(rng):
    f = lambda v: np.asarray(v, np.float32)  # noqa: E731
    for bias, ok in ((None, True), (np.full(3, 0.1, np.float32), False)):
        graph = Graph({"x": ir.Input((4,)), "fc_in": ir.Linear(rng.standard_normal((3, 4)).astype(np.float32), bias),
                       "hidden": ir.LIF(f(0.5), f(1.0), f(1.0), alpha_syn=f(1.0)), "fc_out": ir.Linear(rng.standard_normal((2, 3)).astype(np.float32)),
                       "output": _cuba(rng), "y": ir.Output()},
                      [Edge("x", "fc_in"), Edge("fc_in", "hidden"), Edge("hidden", "fc_out"), Edge("fc_out", "output"), Edge("output", "y")])
        base = xylo_like_target()
        multiplicative = dataclasses.replace(base, neuron=dataclasses.replace(base.neuron, decay="multiplicative", decay_bits=12))
        calibration = {"x": rng.integers(0, 4, (10, 1, 4)).astype(np.float32)}
        if ok:
            compile_graph(graph, multiplicative, calibration)
        else:
            with pytest.raises(SnnmapError, match="'hidden': its bias feeds a current without leak"):
                compile_graph(graph, multiplicative, calibration)


@pytest.mark.parametrize("n_in, n_hidden, n_out, recurrent, message", [
    (17, 8, 2, False, "the network has 17 input channels, xylo-audio2 takes 16; narrow the input layer"),
    (4, 1001, 2, False, "layer 'hidden' fits no core of xylo-audio2: needs 1,001 neuron entries, the core has 1,000; narrow the layer or use a larger target; the widest 'hidden' that fits a core has 1,000 of its 1,001 output channels"),
    (4, 8, 9, False, "layer 'output' fits no core of xylo-audio2: needs 9 neuron entries, the core has 8"),
    (4, 200, 2, True, r"layer 'hidden' fits no core of xylo-audio2: needs 3[0-9],[0-9]{3} entries in the 32,000-entry sparse memory for local sources"),
])
def test_networks_beyond_xylos_pools_and_memories_name_the_limit(rng, n_in, n_hidden, n_out, recurrent, message):
    with pytest.raises(SnnmapError, match=message):
        _compile(xylo_network(rng, n_in, n_hidden, n_out, recurrent, False), rng, n_in, steps=4)


def test_hidden_layers_share_the_hidden_pool_and_outputs_take_the_output_pool(rng):
    compiled = _compile(xylo_network(rng, 6, 30, 3, True, False), rng, 6)
    program = compiled.program
    assert program.cores == 2 and list(compiled.partition.core_slot) == [0, 1]
    assert [b.neurons_per_core for b in program.core_budgets()] == [1000, 8]


def test_per_event_saturation_refuses_a_layer_fed_from_two_cores(rng):
    """Two hidden layers on two hidden pools both feed the outputs: the order of their events is
    no longer the one the spec fixes, so the compile stops with one line."""
    xylo = load_target("xylo-audio2")
    hidden, output = xylo.groups
    small = dataclasses.replace(hidden, count=2, core=dataclasses.replace(hidden.core, neurons_per_core=40))
    two_pools = dataclasses.replace(xylo, groups=(small, output), chip=dataclasses.replace(xylo.chip, cores_per_chip=3, cores_per_tile=3))
    w = lambda *shape: (rng.standard_normal(shape) / np.sqrt(shape[1])).astype(np.float32)  # noqa: E731
    graph = Graph({"x": ir.Input((4,)), "fa": ir.Linear(w(30, 4)), "a": _cuba(rng), "fb": ir.Linear(w(30, 4)), "b": _cuba(rng),
                   "oa": ir.Linear(w(2, 30)), "ob": ir.Linear(w(2, 30)), "output": _cuba(rng), "y": ir.Output()},
                  [Edge("x", "fa"), Edge("fa", "a"), Edge("x", "fb"), Edge("fb", "b"), Edge("a", "oa"), Edge("b", "ob"),
                   Edge("oa", "output"), Edge("ob", "output"), Edge("output", "y")])
    with pytest.raises(SnnmapError, match="population 'output' receives spikes from 2 cores \\(0, 1\\); under per-event saturation"):
        compile_graph(graph, two_pools, {"x": rng.integers(0, 4, (10, 1, 4)).astype(np.float32)})


def test_a_readout_under_subtract_reset_calibrates_to_finite_peaks(rng):
    """A readout never fires (threshold +inf): the float run under a subtract-reset target must not
    reset it (0 spikes x inf would make its membrane and calibration peak NaN)."""
    from snnmap.compilers.lower import lower
    from snnmap.reference import run_float

    f = lambda v: np.asarray(v, np.float32)  # noqa: E731
    graph = Graph({"x": ir.Input((4,)), "fc": ir.Linear(rng.standard_normal((3, 4)).astype(np.float32)), "hidden": _cuba(rng),
                   "fc_out": ir.Linear(rng.standard_normal((2, 3)).astype(np.float32)), "out": ir.LI(f(0.5), f(1.0), alpha_syn=f(0.5)),
                   "y": ir.Output()},
                  [Edge("x", "fc"), Edge("fc", "hidden"), Edge("hidden", "fc_out"), Edge("fc_out", "out"), Edge("out", "y")])
    run = run_float(lower(graph), {"x": rng.integers(0, 3, (20, 2, 4)).astype(np.float32)}, load_target("xylo-audio2").neuron)
    assert np.isfinite(run.readout["out"]).all() and np.isfinite(run.peak_membrane["out"]).all() and run.peak_membrane["out"].max() > 0
