"""The kernel simulator against the numpy simulator it replaced (tests/numpy_engine.py): the
same Trace, spikes, membranes, currents, readouts, every counter, latency and core packets, bit
for bit, on random networks under every spec option and on every built-in target."""

import dataclasses
import warnings

import numpy as np
import numpy_engine
import pytest
from hypothesis import HealthCheck, event, given, settings
from hypothesis import strategies as st
from snnmap.compilers.pipeline import compile_graph
from snnmap.compilers.quantize import QuantizationWarning
from snnmap.hw_models import load_target

from snnmap import SnnmapError
from snnmap.sim import simulate
from conftest import examples
from test_sim_equivalence import SPEC_VARIANTS, random_networks, tiny_target
from test_xylo import _random_compiled, network_shapes

# beyond the equivalence test's variants: every decay form, both roundings, the Loihi register
# options, both current orders, wide spike caps and event counts
KERNEL_VARIANTS = SPEC_VARIANTS + [
    {"decay": "linear"},
    {"decay": "none", "rounding": "floor"},
    {"decay": "shift", "overflow": "wrap", "state_bits": 12, "threshold_bits": 12, "bias_bits": 12},
    {"membrane_range": "symmetric", "current_overflow": "wrap", "current_range": "lower_open", "input_shift": 6, "threshold_shift": 6,
     "state_bits": 24, "threshold_bits": 18, "bias_bits": 13, "threshold_compare": ">", "synaptic_delay": 1, "current_required": True,
     "bias_target": "membrane"},
    {"membrane_range": "lower_open", "current_overflow": "saturate", "current_range": "symmetric", "overflow": "wrap", "state_bits": 12,
     "threshold_bits": 12, "bias_bits": 12},
    {"current_update": "add_then_leak", "current_required": True, "rounding": "floor"},
    {"reset": "subtract", "max_spikes_per_step": 32767, "output_max_spikes_per_step": 2, "max_input_events": 7},
    {"reset": "subtract", "max_spikes_per_step": 255, "max_input_events": 300},
]  # per-event saturation takes no convolution; xylo-audio2's random networks below exercise it


def assert_same_trace(program, inputs):
    """The kernel engine's Trace equals the numpy engine's in every array, dtype included."""
    ours, theirs = simulate(program, inputs), numpy_engine.simulate(program, inputs)
    for part in ("spikes", "membrane", "readout", "current", "counters"):
        a, b = getattr(ours, part), getattr(theirs, part)
        assert a.keys() == b.keys(), part
        for name in a:
            assert a[name].dtype == b[name].dtype, f"{part} {name}"
            np.testing.assert_array_equal(a[name], b[name], err_msg=f"{part} of {name}")
    np.testing.assert_array_equal(ours.latency_cycles, theirs.latency_cycles, err_msg="latency")
    np.testing.assert_array_equal(ours.core_packets, theirs.core_packets, err_msg="core packets")
    return ours


def _compile(graph, target, calibration):
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", QuantizationWarning)
        return compile_graph(graph, target, calibration)


@settings(max_examples=examples(80), deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(case=random_networks(), neurons=st.sampled_from([3, 8, 32]), memory=st.sampled_from([400, 1 << 20]),
       variant=st.sampled_from(KERNEL_VARIANTS))
def test_random_networks_run_the_same_on_the_kernels_as_on_numpy(case, neurons, memory, variant):
    graph, calibration, rng = case
    try:
        target = tiny_target(neurons, memory, **variant)
        compiled = _compile(graph, target, calibration)
    except SnnmapError as exc:  # a correct refusal (the equivalence test says which); nothing to run
        event(f"refused: {str(exc)[:40]}")
        return
    events = target.neuron.max_input_events
    fresh = {k: (rng.integers(0, events + 2, v.shape) if events > 1 else rng.random(v.shape) < 0.5).astype(np.float32) if k == "image"
             else rng.standard_normal(v.shape).astype(np.float32) * 3 for k, v in calibration.items()}
    trace = assert_same_trace(compiled.program, fresh)
    event("spiking" if any(s.any() for s in trace.spikes.values()) else "silent")


def test_the_paper_network_runs_the_same_on_the_kernels(paper_compiled, paper_frames):
    compiled, _ = paper_compiled
    frames = {k: v[:12] for k, v in paper_frames.items()}
    trace = assert_same_trace(compiled.program, frames)
    assert trace.counters["sops"].sum() > 0
    batched = {k: np.concatenate([v, v[:, :, ::-1] if k == "lidar" else v], axis=1) for k, v in frames.items()}  # batch 2
    assert_same_trace(compiled.program, batched)


def _loihi_case(seed: int):
    from test_loihi import _loihi, random_network

    rng = np.random.default_rng(seed)
    graph = random_network(rng, 12, 30, 4, recurrent=True, cuba=True, bias=True)
    compiled = _compile(graph, _loihi(7), {"x": (rng.random((30, 2, 12)) < 0.4).astype(np.float32)})
    return compiled, {"x": (rng.random((40, 3, 12)) < 0.5).astype(np.float32)}


def _speck_case(seed: int):
    from test_speck import SPECK, _case, speck_graph

    case = _case("lidar-image-branch-fc1-32")
    rng = np.random.default_rng(seed)
    compiled = _compile(speck_graph(case, rng), SPECK, {"x": (rng.random((8, 2, *case["input_shape"])) < 0.2).astype(np.float32)})
    return compiled, {"x": (rng.random((6, 1, *case["input_shape"])) < 0.2).astype(np.float32)}


@pytest.mark.parametrize("build", [_loihi_case, _speck_case], ids=["loihi", "speck"])
def test_loihi_and_speck_run_the_same_on_the_kernels(build):
    compiled, inputs = build(3)
    assert_same_trace(compiled.program, inputs)


@settings(max_examples=examples(30), deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(shape=network_shapes.filter(lambda shape: shape[-1] == 1))  # the frozen oracle has one current per neuron; two are
def test_random_xylo_networks_run_the_same_on_the_kernels(shape):  # checked against the reference and XyloSim (test_xylo.py)
    """xylo-audio2: per-event saturation in its order, up to 31 spikes a step, event counts up to 15."""
    compiled, rng = _random_compiled(shape)
    if compiled is None:
        return
    trace = assert_same_trace(compiled.program, {"x": rng.integers(0, 20, (30, 2, shape[0])).astype(np.float32)})
    event("multi-spike" if trace.spikes["hidden"].max() > 1 else "at most one spike")


def test_generic_core_with_a_dense_input_and_cuba_runs_the_same_on_the_kernels(rng):
    from snnmap.ir import nodes as ir
    from snnmap.ir.graph import Edge, Graph

    f = lambda v: np.asarray(v, np.float32)  # noqa: E731
    w = lambda *shape: (rng.standard_normal(shape) * 2 / np.sqrt(shape[1])).astype(np.float32)  # noqa: E731
    nodes = {"s": ir.Input((10,)), "k": ir.Input((3,)), "fs": ir.Linear(w(6, 10), w(6, 1).ravel()), "fk": ir.Linear(w(6, 3), None),
             "lif": ir.LIF(f(0.8), f(1.0), f(0.5), alpha_syn=f(0.5)), "y": ir.Output()}
    edges = [Edge("s", "fs"), Edge("k", "fk"), Edge("fs", "lif"), Edge("fk", "lif"), Edge("lif", "y")]
    inputs = {"s": (rng.random((20, 2, 10)) < 0.5).astype(np.float32), "k": rng.standard_normal((20, 2, 3)).astype(np.float32)}
    compiled = _compile(Graph(nodes, edges), dataclasses.replace(load_target("generic-core")), inputs)
    assert compiled.program.dense
    assert_same_trace(compiled.program, inputs)


def test_the_kernel_cache_stays_out_of_the_installed_package():
    """numba's default cache sits beside the source: in site-packages, which pip leaves behind on
    uninstall (and the left-over folder then shadows a later editable install)."""
    from pathlib import Path

    import numba

    import snnmap
    import snnmap.jit  # noqa: F401  (sets the cache folder)

    cache = Path(numba.config.CACHE_DIR).resolve()
    assert numba.config.CACHE_DIR and Path(snnmap.__file__).resolve().parent not in cache.parents
