"""The cost report's per-core memory figures count entries as the fit check does.

On a whole-layer target (Speck) ``neuron_util`` is the core's neuron entries (its neuron
layout) over its neuron memory and ``synapse_util`` the fill of its fullest weight memory, the
entries of ``snnmap.compilers.memory`` and ``whole_layers.core_load``: at most 1 where a layer
fits, exactly 1 where it fills a memory, and sinabs' ``memory_summary`` entry for entry. On a
split-layer target (generic-core) the figures stay the stored synapses' bits and neurons.
"""

import dataclasses
import importlib.util
import math
import warnings

import numpy as np
import pytest

from snnmap.compilers.memory import neuron_entries, projection_entries
from snnmap.compilers.pipeline import compile_graph
from snnmap.compilers.program import load_program, save_program
from snnmap.compilers.quantize import QuantizationWarning
from snnmap.compilers.whole_layers import core_load
from snnmap.errors import SnnmapError
from snnmap.reports.cost import cost_report
from snnmap.sim import simulate
from test_speck import SPECK, speck_graph

HAS_SINABS = importlib.util.find_spec("sinabs") is not None


def _pow2_bits(n: int) -> int:
    return math.ceil(math.log2(n)) if n > 1 else 0


def conv(c_in: int, c_out: int, k: int, s: int = 1, p: int = 0, pool: int = 1, bias: bool = False) -> dict:
    return dict(kind="conv", c_in=c_in, c_out=c_out, k=k, stride=s, padding=p, pool=pool, bias=bias)


def _compiled(case: dict, seed: int = 0):
    """``case`` compiled onto speck (calibrated on sparse random events), with its cost report of a short run."""
    rng = np.random.default_rng(seed)
    events = lambda steps: {"x": (rng.random((steps, 1, *case["input_shape"])) < 0.2).astype(np.float32)}  # noqa: E731
    graph = speck_graph(case, rng)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", QuantizationWarning)
        compiled = compile_graph(graph, SPECK, events(2))
    return compiled, cost_report(compiled.program, simulate(compiled.program, events(2)))


def _held(compiled) -> list[list[str]]:
    """The populations on each program core."""
    program = compiled.program
    held: list[list[str]] = [[] for _ in range(program.cores)]
    for pop in program.populations:
        held[int(program.core_of[pop.offset])].append(pop.name)
    return held


def _core_of(compiled, name: str) -> int:
    return int(compiled.program.core_of[compiled.program.population(name).offset])


def test_a_layer_that_exactly_fills_a_kernel_memory_reports_synapse_util_1():
    entries = max(m.entries for g in SPECK.core_groups for m in g.core.weight_memories(SPECK.neuron.weight_bits))
    k, c_out = 3, 64
    c_in = entries >> (_pow2_bits(k * k) + _pow2_bits(c_out))  # kernel entries = c_in * 2**(ceil(log2 k*k) + ceil(log2 c_out))
    assert c_in << (_pow2_bits(k * k) + _pow2_bits(c_out)) == entries
    compiled, report = _compiled(dict(input_shape=[c_in, 8, 8], layers=[conv(c_in, c_out, k, p=1)]))
    row = report.cores.iloc[_core_of(compiled, "lif0")]
    assert row["synapse_util"] == 1.0
    assert row["synapse_bits"] == entries * 8
    assert row["neuron_util"] == c_out * 64 / compiled.program.core_budgets()[_core_of(compiled, "lif0")].neurons_per_core


def test_a_layer_that_fills_its_neuron_memory_reports_neuron_util_1():
    neurons = max(g.core.neurons_per_core for g in SPECK.core_groups)
    h = 13  # 13 x 13 outputs take 16 x 16 entries each: the old count (neurons) is 169/256 of it
    c_out = neurons >> (2 * _pow2_bits(h))
    compiled, report = _compiled(dict(input_shape=[1, h, h], layers=[conv(1, c_out, 1)]))
    core = _core_of(compiled, "lif0")
    assert compiled.program.core_budgets()[core].neurons_per_core == neurons
    assert report.cores.iloc[core]["neuron_util"] == 1.0
    assert report.cores.iloc[core]["neurons"] == c_out * h * h


def _random_case(rng: np.random.Generator, i: int) -> dict:
    """A small chain of convs (and maybe a Linear), sizes drawn as tests/data/make_sinabs_memory_cases.py draws them."""
    c, h = int(rng.choice([1, 2])), int(rng.choice([8, 12, 16, 20, 24]))
    layers, shape = [], (c, h, h)
    for _ in range(int(rng.integers(1, 4))):
        k, s = int(rng.choice([1, 3, 3, 5])), int(rng.choice([1, 1, 2]))
        p = int(rng.integers(0, k // 2 + 1))
        c_out = int(rng.choice([2, 4, 8, 12, 16, 32, 64]))
        ho = (shape[1] + 2 * p - k) // s + 1
        if ho < 1:
            break
        pool = int(rng.choice([1, 1, 2]))
        pool = pool if ho // pool >= 1 else 1
        layers.append(conv(shape[0], c_out, k, s, p, pool, bool(rng.random() < 0.5)))
        shape = (c_out, ho // pool, ho // pool)
    if rng.random() < 0.5 and shape[1] <= 8:
        layers.append(dict(kind="linear", c_in=math.prod(shape), c_out=int(rng.choice([2, 10, 16])), pool=1, bias=bool(rng.random() < 0.5)))
    return dict(name=f"random-{i}", input_shape=[c, h, h], layers=layers)


def _sinabs_entries(qgraph) -> list[tuple[int, int]]:
    """(kernel, neuron) entries per layer of sinabs' ``DynapcnnNetwork.memory_summary``."""
    from snnmap.chips.speck import _sinabs, sinabs_model

    *_, DynapcnnNetwork = _sinabs()
    (port,) = qgraph.inputs.values()
    summary = DynapcnnNetwork(sinabs_model(qgraph), input_shape=port.shape, discretize=False).memory_summary()
    return [(int(summary["kernel"][i]), int(summary["neuron"][i])) for i in range(len(qgraph.populations))]


def _fitting_cases(count: int) -> list[dict]:
    rng, cases = np.random.default_rng(2024), []
    while len(cases) < count:
        case = _random_case(rng, len(cases))
        try:
            cases.append((case, *_compiled(case, len(cases))))
        except SnnmapError:  # does not fit speck
            continue
    return cases


@pytest.fixture(scope="module")
def fitting():
    return _fitting_cases(30)


def test_random_fitting_networks_report_the_entries_the_fit_check_counts(fitting):
    weight_bits = SPECK.neuron.weight_bits
    for case, compiled, report in fitting:
        qgraph, budgets = compiled.qgraph, compiled.program.core_budgets()
        cores = report.cores
        assert (cores["neuron_util"] <= 1).all() and (cores["synapse_util"] <= 1).all(), case
        for c, names in enumerate(_held(compiled)):
            core = budgets[c]
            neurons, used, reason = core_load(qgraph, SPECK, core, names)
            assert reason is None and compiled.program.metadata["core_memory"][c] == {"neuron_entries": neurons, "weight_entries": used}
            (memory,) = core.weight_memories(weight_bits)
            assert used == [sum(projection_entries(qgraph, p, memory.layout) for n in names for p in qgraph.into(n))]
            assert neurons == sum(neuron_entries(qgraph.populations[n].shape, core.neuron_layout) for n in names)
            assert cores["neuron_util"].iloc[c] == neurons / core.neurons_per_core, case
            assert cores["synapse_util"].iloc[c] == used[0] / memory.entries, case
            assert cores["synapse_bits"].iloc[c] == used[0] * memory.entry_bits, case


@pytest.mark.skipif(not HAS_SINABS, reason="sinabs is not installed (pip install --no-deps sinabs==3.1.3 pbr)")
def test_random_fitting_networks_report_sinabs_memory_summary(fitting):
    for case, compiled, report in fitting:
        budgets = compiled.program.core_budgets()
        for name, (kernel, neuron) in zip(compiled.qgraph.populations, _sinabs_entries(compiled.qgraph), strict=True):
            c = _core_of(compiled, name)
            (memory,) = budgets[c].weight_memories(SPECK.neuron.weight_bits)
            assert report.cores["neuron_util"].iloc[c] * budgets[c].neurons_per_core == neuron, (case, name)
            assert report.cores["synapse_util"].iloc[c] * memory.entries == kernel, (case, name)


def test_the_core_memory_survives_save_and_load_and_a_program_without_it_keeps_the_old_count(tmp_path):
    compiled, _ = _compiled(dict(input_shape=[2, 12, 12], layers=[conv(2, 8, 3), conv(8, 4, 3, pool=2)]))
    program = compiled.program
    save_program(program, tmp_path)
    assert load_program(tmp_path).metadata["core_memory"] == program.metadata["core_memory"]
    trace = simulate(program, {"x": np.zeros((2, 1, 2, 12, 12), np.float32)})
    older = dataclasses.replace(program, metadata={k: v for k, v in program.metadata.items() if k != "core_memory"})
    cores, budgets = cost_report(older, trace).cores, older.core_budgets()
    bits = cores["synapses"] * (SPECK.neuron.weight_bits + SPECK.core.synapse_index_bits)
    np.testing.assert_array_equal(cores["neuron_util"], cores["neurons"] / [b.neurons_per_core for b in budgets])
    np.testing.assert_array_equal(cores["synapse_bits"], bits)
    np.testing.assert_array_equal(cores["synapse_util"], bits / [b.synapse_memory_bits for b in budgets])


def test_generic_core_per_core_table_keeps_the_stored_synapse_count():
    from test_report import frames, small_network, small_target

    rng = np.random.default_rng(0)
    target = small_target()
    compiled = compile_graph(small_network(rng), target, frames(rng))
    program = compiled.program
    assert "core_memory" not in program.metadata
    cores, part = cost_report(program, simulate(program, frames(rng))).cores, compiled.partition
    bits = part.core_synapses * (target.neuron.weight_bits + target.core.synapse_index_bits)
    np.testing.assert_array_equal(cores["neuron_util"], part.core_neurons / target.core.neurons_per_core)
    np.testing.assert_array_equal(cores["synapse_bits"], bits)
    np.testing.assert_array_equal(cores["synapse_util"], bits / target.core.synapse_memory_bits)
