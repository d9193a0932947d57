"""Xylo Audio 2's neuron semantics as target data: simulator, integer reference and XyloSim agree.

The Xylo options of the NeuronSpec (input added to the current before its leak, bias on the
membrane, per-term membrane saturation, per-event current saturation in source order,
one-step delay between layers, 31 spikes per hidden neuron and 1 per output, 0..15 input
events) are checked here on random Xylo-shaped networks: snnmap's event simulator against
its PyTorch integer reference, and, where ``xylosim`` is installed, against SynSense's
XyloSim 0.1.3 on the same integer configuration.
"""

import dataclasses
import warnings

import numpy as np
import pytest
from hypothesis import HealthCheck, assume, given, settings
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
    accumulation="saturate_per_event", max_input_events=15, weight_exponent="population",
)
"""Xylo Audio 2 as TARGETS.md and XyloSim 0.1.3 define it (weight shift per layer until memories are data)."""


def xylo_like_target():
    base = load_target("generic-core")
    return dataclasses.replace(base, neuron=dataclasses.replace(base.neuron, **XYLO_NEURON))


def _cuba(rng, size):
    f = lambda v: np.asarray(v, np.float32)  # noqa: E731
    return ir.LIF(alpha=f(rng.choice([0.5, 0.75, 0.875, 0.9375])), gain=f(1.0), v_threshold=f(1.0),
                  alpha_syn=f(rng.choice([0.5, 0.75, 0.875])))


def xylo_network(rng, n_in: int, n_hidden: int, n_out: int, recurrent: bool, bias: bool) -> Graph:
    """Input -> Linear -> CUBA LIF (hidden, optionally recurrent) -> Linear -> CUBA LIF (output)."""
    w = lambda scale, *shape: (rng.standard_normal(shape) * scale / np.sqrt(shape[1])).astype(np.float32)  # noqa: E731
    nodes = {"x": ir.Input((n_in,)), "fc_in": ir.Linear(w(1.0, n_hidden, n_in), w(0.1, n_hidden, 1).ravel() if bias else None),
             "hidden": _cuba(rng, n_hidden), "fc_out": ir.Linear(w(3.0, n_out, n_hidden), w(0.1, n_out, 1).ravel() if bias else None),
             "output": _cuba(rng, n_out), "y": ir.Output()}
    edges = [Edge("x", "fc_in"), Edge("fc_in", "hidden"), Edge("hidden", "fc_out"), Edge("fc_out", "output"), Edge("output", "y")]
    if recurrent:
        nodes["fc_rec"] = ir.Linear(w(1.0, n_hidden, n_hidden))
        edges += [Edge("hidden", "fc_rec"), Edge("fc_rec", "hidden", delay=1)]
    return Graph(nodes, edges)


def _compile(graph, rng, n_in, steps=40):
    calibration = {"x": rng.integers(0, 6, (steps, 2, n_in)).astype(np.float32)}
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", QuantizationWarning)
        return compile_graph(graph, xylo_like_target(), calibration)


network_shapes = st.tuples(st.integers(1, 16), st.integers(1, 48), st.integers(1, 8), st.booleans(), st.booleans(), st.integers(0, 2**31))


@settings(max_examples=examples(60), deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(shape=network_shapes)
def test_random_xylo_networks_are_bit_exact_between_simulator_and_reference(shape):
    n_in, n_hidden, n_out, recurrent, bias, seed = shape
    rng = np.random.default_rng(seed)
    compiled = _compile(xylo_network(rng, n_in, n_hidden, n_out, recurrent, bias), rng, n_in)
    events = {"x": rng.integers(0, 20, (50, 2, n_in)).astype(np.float32)}  # above 15 the chip clips
    _, ref = assert_bit_exact(compiled.program, compiled.qgraph, events)
    assert ref.spikes["hidden"].max() <= 31 and ref.spikes["output"].max() <= 1


xylosim = pytest.importorskip("xylosim", reason="xylosim is not installed (pip install 'snnmap[xylo]')")


@settings(max_examples=examples(200), deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(shape=network_shapes)
def test_random_xylo_networks_match_xylosim_step_by_step(shape):
    from snnmap.chips.xylo import run_xylosim
    from snnmap.reference import run_reference

    n_in, n_hidden, n_out, recurrent, bias, seed = shape
    rng = np.random.default_rng(seed)
    compiled = _compile(xylo_network(rng, n_in, n_hidden, n_out, recurrent, bias), rng, n_in)
    config = xylo_configuration(compiled.qgraph)
    assume(max(config.shift_in, config.shift_rec, config.shift_out) <= 7)  # Xylo's weight shift registers hold 0..7
    raster = rng.integers(0, 20, (50, n_in))
    ref = run_reference(compiled.qgraph, {"x": raster[:, None].astype(np.float32)})
    chip = run_xylosim(config, raster)
    np.testing.assert_array_equal(ref.spikes["hidden"][:, 0], chip.hidden_spikes, err_msg="hidden spikes")
    np.testing.assert_array_equal(ref.spikes["output"][:, 0], chip.output_spikes, err_msg="output spikes")
    np.testing.assert_array_equal(ref.membrane["hidden"][0], chip.hidden_membrane[-1], err_msg="hidden membranes")
    np.testing.assert_array_equal(ref.current["hidden"][0], chip.hidden_current[-1], err_msg="hidden currents")
    np.testing.assert_array_equal(ref.membrane["output"][0], chip.output_membrane[-1], err_msg="output membranes")
    np.testing.assert_array_equal(ref.current["output"][0], chip.output_current[-1], err_msg="output currents")


def test_a_plain_lif_is_refused_where_every_input_passes_a_leaking_current(rng):
    graph = xylo_network(rng, 4, 8, 2, False, False)
    plain = Graph({**graph.nodes, "hidden": ir.LIF(np.float32(0.5), np.float32(1.0), np.float32(1.0))}, graph.edges)
    with pytest.raises(SnnmapError, match="'hidden' has no synaptic current.*train the layer with a synaptic current"):
        _compile(plain, rng, 4)


def test_a_conv_is_refused_on_linear_only_neurons(rng):
    f = lambda v: np.asarray(v, np.float32)  # noqa: E731
    nodes = {"x": ir.Input((1, 4, 4)), "conv": ir.Conv2d(rng.standard_normal((2, 1, 3, 3)).astype(np.float32), None, 1, 1),
             "lif": ir.LIF(f(0.5), f(1.0), f(1.0), alpha_syn=f(0.5)), "y": ir.Output()}
    graph = Graph(nodes, [Edge("x", "conv"), Edge("conv", "lif"), Edge("lif", "y")])
    with pytest.raises(SnnmapError, match="layer 'conv' is a convolution; .*Linear"):
        compile_graph(graph, xylo_like_target(), {"x": np.ones((4, 1, 1, 4, 4), np.float32)})
