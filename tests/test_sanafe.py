"""Energy and latency priced as SANA-FE's Loihi file prices them, checked against SANA-FE 2.2.9.

The target is generic-core with synaptic_delay = 1 and the built-in loihi target's [energy]
and [timing] tables (``snnmap.chips.sanafe.sanafe_target``). SANA-FE runs exactly the compiled synapses,
weights, thresholds and placement (``snnmap.chips.sanafe``); its spikes must equal snnmap's
(after its one-step delay), its energy per step be within 5 % and its latency per step within
10 % of snnmap's. The SANA-FE tests skip when ``sanafe`` is not installed.
"""

import dataclasses
import importlib.util
import sys
import warnings
from pathlib import Path

import numpy as np
import pytest

from snnmap import SnnmapError
from snnmap.compilers.pipeline import compile_graph
from snnmap.hw_models import load_target
from snnmap.hw_models.target import Timing
from snnmap.ir import nodes as ir
from snnmap.ir.graph import Edge, Graph
from snnmap.reports.cost import cost_report, step_latency_cycles
from snnmap.sim import simulate

needs_sanafe = pytest.mark.skipif(importlib.util.find_spec("sanafe") is None or importlib.util.find_spec("yaml") is None,
                                  reason="sanafe is not installed (pip install 'snnmap[sanafe]')")


def priced_target(tmp_path: Path, neurons_per_core: int = 1024):
    from snnmap.chips.sanafe import sanafe_target

    return sanafe_target(neurons_per_core)


def lif(alpha=0.75):
    return ir.LIF(alpha=np.float32(alpha), gain=np.float32(1.0), v_threshold=np.float32(1.0))


def linear_network(rng, sizes, scale=2.0, bias=False):
    nodes, edges, prev = {"x": ir.Input((sizes[0],))}, [], "x"
    for i, (a, b) in enumerate(zip(sizes, sizes[1:])):
        weight = (rng.standard_normal((b, a)) * scale / np.sqrt(a)).astype(np.float32)
        nodes[f"fc{i}"] = ir.Linear(weight, (rng.standard_normal(b) * 0.1).astype(np.float32) if bias else None)
        nodes[f"l{i}"] = lif(rng.choice([0.5, 0.75, 0.9]))
        edges += [Edge(prev, f"fc{i}"), Edge(f"fc{i}", f"l{i}")]
        prev = f"l{i}"
    nodes["y"] = ir.Output()
    return Graph(nodes, [*edges, Edge(prev, "y")])


def conv_network(rng, side=10, c1=1, c2=4):
    conv = lambda co, ci: ir.Conv2d((rng.standard_normal((co, ci, 3, 3)) * 2.0 / 3 / np.sqrt(ci)).astype(np.float32), padding=(1, 1))  # noqa: E731
    nodes = {"x": ir.Input((c1, side, side)), "conv1": conv(c2, c1), "l0": lif(), "pool": ir.MaxPool2d((2, 2), (2, 2)),
             "conv2": conv(c2, c2), "l1": lif(), "y": ir.Output()}
    edges = [Edge("x", "conv1"), Edge("conv1", "l0"), Edge("l0", "pool"), Edge("pool", "conv2"), Edge("conv2", "l1"), Edge("l1", "y")]
    return Graph(nodes, edges)


def compiled(graph, target, inputs):
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        return compile_graph(graph, target, inputs).program


# --- the optional energy and timing keys, without SANA-FE ---

def test_optional_keys_keep_generic_core():
    target = load_target("generic-core")
    assert target.energy.spike_generated_pj == 0.0
    assert (target.timing.step_model, target.timing.barrier_table, target.timing.message_in_ns) == ("waves", (), 0.0)


def test_priced_tables_load_with_a_source_for_every_number(tmp_path):
    target = priced_target(tmp_path)
    assert target.energy.spike_generated_pj == 69.3 and target.energy.spike_packet_pj == 111.0
    assert target.timing.step_model == "message_fifo"
    assert [target.timing.barrier_ns(t) for t in (1, 2, 3, 4, 28, 29, 32)] == [600.0, 1000.0, 1000.0, 1400.0, 1400.0, 1800.0, 1800.0]
    for table in ("energy", "timing"):
        for f in dataclasses.fields(getattr(target, table)):
            assert "SANA-FE 2.2.9" in target.sources[f"{table}.{f.name}"] or f.name in ("mac_pj", "ac_pj", "clock_mhz"), f.name
    assert "Davies" in target.source("core.neurons_per_core")  # generic-core's other sources are kept


@pytest.mark.parametrize("table", [[[2, 600.0]], [[1, 600.0], [1, 700.0]], [[1, -1.0]], [[1]], "x"])
def test_a_bad_barrier_table_is_one_line(table):
    base = load_target("generic-core").timing
    with pytest.raises(SnnmapError, match=r"barrier_table .*\[\[tiles, ns\]"):
        dataclasses.replace(base, barrier_model="table", barrier_table=table)
    with pytest.raises(SnnmapError, match="barrier_table is empty"):
        Timing(**{**dataclasses.asdict(base), "barrier_model": "table", "barrier_table": ()})


def test_spike_energy_and_pipelined_latency_by_hand(tmp_path):
    """One input neuron -> one LIF neuron on one core: every step's cost from the prices."""
    target = priced_target(tmp_path)
    graph = Graph({"x": ir.Input((1,)), "fc": ir.Linear(np.array([[2.0]], np.float32)), "l": lif(0.5), "y": ir.Output()},
                  [Edge("x", "fc"), Edge("fc", "l"), Edge("l", "y")])
    x = np.ones((4, 1, 1), np.float32)
    program = compiled(graph, target, {"x": x})
    trace = simulate(program, {"x": x})
    totals = cost_report(program, trace).totals
    assert totals["energy_spikes_pj"] == pytest.approx(totals["spikes"] * 69.3)
    assert totals["spikes"] == 4 and totals["packets"] == 4  # the input's packets; the output has no synapses
    e = target.energy
    assert totals["energy_pj"] == pytest.approx(4 * (e.synaptic_op_pj + e.neuron_update_active_pj + 69.3 + 111.0))
    # per step: the host sends one packet (5.1 ns), the core serves it (16 + 3.8 ns); the neuron updates and fires (6 + 3.7 + 30 ns)
    t = target.timing
    assert np.allclose(step_latency_cycles(program, trace), max(5.1 + 16.0 + 3.8, 6.0 + 3.7 + 30.0) + 600.0)
    for model, buffer in (("message_fifo", 0), ("core_pipelines", 16)):
        timing = dataclasses.replace(t, step_model=model, link_buffer_packets=buffer)
        other = dataclasses.replace(program, target=dataclasses.replace(target, timing=timing))
        assert np.allclose(step_latency_cycles(other, trace), max(6.0 + 3.7 + 30.0, 19.8, 5.1) + 600.0)


def test_missing_sanafe_says_how_to_install(monkeypatch, tmp_path):
    from snnmap.chips import sanafe

    monkeypatch.setitem(sys.modules, "sanafe", None)
    program = compiled(linear_network(np.random.default_rng(0), [4, 3]), priced_target(tmp_path), {"x": np.ones((2, 1, 4), np.float32)})
    with pytest.raises(SnnmapError, match=r"pip install 'snnmap\[sanafe\]'"):
        sanafe.run_sanafe(program, {"x": np.ones((2, 1, 4), np.float32)})


# --- against SANA-FE ---

@needs_sanafe
def test_delay_zero_is_refused(tmp_path):
    from snnmap.chips.sanafe import run_sanafe

    target = priced_target(tmp_path)
    target = dataclasses.replace(target, neuron=dataclasses.replace(target.neuron, synaptic_delay=0))
    program = compiled(linear_network(np.random.default_rng(0), [4, 3]), target, {"x": np.ones((2, 1, 4), np.float32)})
    with pytest.raises(SnnmapError, match="synaptic_delay 0"):
        run_sanafe(program, {"x": np.ones((2, 1, 4), np.float32)})


CASES = [  # (network, neurons per core, input rate): small, spread over cores, a conv net with pooling, biases
    ("linear", [20, 40, 10], 16, 0.3, False),
    ("linear", [32, 64, 48, 8], 32, 0.2, False),
    ("linear", [16, 24, 12], 8, 0.3, True),
    ("conv", None, 64, 0.3, False),
]


@needs_sanafe
@pytest.mark.parametrize("case", CASES, ids=["small", "spread", "bias", "conv"])
def test_sanafe_agrees(tmp_path, case):
    from snnmap.chips.sanafe import compare

    kind, sizes, per_core, rate, bias = case
    rng = np.random.default_rng(7)
    graph = linear_network(rng, sizes, bias=bias) if kind == "linear" else conv_network(rng)
    shape = (sizes[0],) if kind == "linear" else (1, 10, 10)
    x = (rng.random((30, 1, *shape)) < rate).astype(np.float32)
    program = compiled(graph, priced_target(tmp_path, per_core), {"x": x})
    c = compare(program, {"x": x})
    assert c.spikes_equal and c.spikes > 0
    for term in ("synaptic_ops", "spikes", "messages", "hops"):
        assert c.ratios[term] == pytest.approx(1.0, rel=1e-9), term
    assert c.ratios["neuron_updates"] == pytest.approx(1.0, rel=1e-3)  # SANA-FE: a neuron whose inputs sum to 0 is active
    assert abs(c.energy_per_step_pj[0] / c.energy_per_step_pj[1] - 1) < 0.05
    assert abs(c.ratios["latency"] - 1) < 0.10, c.latency_per_step_ns
