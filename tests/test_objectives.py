"""Partition objectives on the paper's network: the fewest cores reach the lower bound, latency
striping shortens the step, every one stays bit-exact; the report's bound and multicast cost
agree with an independent count."""

import math
import warnings
from importlib import resources

import numpy as np
import pytest

from conftest import assert_bit_exact
from snnmap.compilers.objectives import interleaved_order, lower_bound, pools_beside_sources, stripes
from snnmap.compilers.partition import energy_candidates, expected_packets
from snnmap.compilers.pipeline import compile_graph
from snnmap.compilers.quantize import QuantizationWarning
from snnmap.frontends import load_graph
from snnmap.hw_models import load_target
from snnmap.reports.cost import cost_report
from snnmap.sim import simulate

TARGET = load_target("generic-core")


@pytest.fixture(scope="module")
def paper():
    demo = resources.files("snnmap.demo")
    frames = np.load(str(demo / "frames.npz"))
    graph = load_graph(str(demo / "lidar-snn.pt"))
    calibration = {name: frames[name] for name in graph.input_names}
    evaluation = {name: frames[f"eval_{name}"][:24] for name in graph.input_names}
    compiled = {}
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", QuantizationWarning)
        for objective in ("energy", "cores", "latency"):
            compiled[objective] = compile_graph(graph, TARGET, calibration, objective=objective)
    return compiled, evaluation


def _report(compiled, evaluation):
    return cost_report(compiled.program, simulate(compiled.program, evaluation)).totals


def test_cores_reach_the_lower_bound_and_stay_bit_exact(paper):
    compiled, evaluation = paper
    energy, cores = compiled["energy"], compiled["cores"]
    assert cores.partition.cores == cores.partition.lower_bound == math.ceil(cores.index.neurons / TARGET.core.neurons_per_core) == 58
    assert energy.partition.cores > cores.partition.cores
    assert np.bincount(cores.partition.core_of).max() <= TARGET.core.neurons_per_core
    assert_bit_exact(cores.program, cores.qgraph, {k: v[:8] for k, v in evaluation.items()})


def test_the_wide_network_reaches_its_bound_within_the_fan_out_budget():
    """The paper's network 1.5x wide (88,786 neurons, bound 87): fc1 on four cores, not five, so a
    core of pool3 neurons needs 4 x 1,024 routing entries, within generic-core's 4,096."""
    import torch

    from snnmap.demo import load_frames
    from snnmap.frontends import from_torch
    from snnmap.models import LidarConfig, build_model, scale_to_spike

    calibration, evaluation = load_frames()
    wide = build_model("lidar-snn", LidarConfig(channels=(12, 24, 48), fc1=192, fc2=48), alpha=0.6, gain="1-alpha", seed=0)
    scale_to_spike(wide, torch.from_numpy(calibration["lidar"]), torch.from_numpy(calibration["kinematics"]))
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", QuantizationWarning)
        compiled = compile_graph(from_torch(wide), TARGET, calibration, objective="cores")
    part = compiled.partition
    assert part.cores == part.lower_bound == math.ceil(compiled.index.neurons / TARGET.core.neurons_per_core) == 87
    assert part.core_routes.max() <= TARGET.core.max_fanout and np.unique(part.core_of[compiled.index.offsets["fc1_lif"]:][:192]).size == 4
    assert_bit_exact(compiled.program, compiled.qgraph, {k: v[:4] for k, v in evaluation.items()})


def test_latency_striping_shortens_the_step_by_a_third_and_stays_bit_exact(paper):
    compiled, evaluation = paper
    before, after = _report(compiled["energy"], evaluation), _report(compiled["latency"], evaluation)
    assert after["latency_us"] < 0.7 * before["latency_us"], (before["latency_us"], after["latency_us"])
    assert after["objective"] == "latency" and after["cores"] == TARGET.chip.cores_per_chip
    assert_bit_exact(compiled["latency"].program, compiled["latency"].qgraph, {k: v[:8] for k, v in evaluation.items()})


def test_the_report_states_the_bound_and_a_multicast_cost_an_independent_count_confirms(paper):
    compiled, evaluation = paper
    c = compiled["energy"]
    totals = _report(c, evaluation)
    program = c.program
    stored_bits = int(program.synapse_target.size + sum(d.weight.size for d in program.dense)) * (TARGET.neuron.weight_bits + TARGET.core.synapse_index_bits)
    assert (totals["cores_lower_bound"], totals["cores_bound_resource"]) == lower_bound(program.neurons, stored_bits, TARGET) == (58, "neurons")
    source = np.repeat(np.arange(program.sources), np.diff(program.synapse_indptr))[: program.synapse_indptr[program.neurons]]
    pairs = np.unique(source.astype(np.int64) * program.cores + program.core_of[program.synapse_target[: source.size]])
    destinations = np.bincount(pairs // program.cores, minlength=program.neurons)
    assert totals["multicast_cost"] == pytest.approx(float(np.sum(c.rates[: program.neurons] * np.maximum(destinations - 1, 0))))
    assert totals["objective"] == "energy"


def test_energy_keeps_the_bands_where_pools_beside_their_convs_would_cost_packets(paper):
    """Beside its conv band a pool's spikes mostly stay on their core, but the conv layer spreads over
    more cores and so do the inputs' packets: with more packets the default keeps the bands."""
    compiled, _ = paper
    c = compiled["energy"]
    candidates = energy_candidates(c.qgraph, c.index, c.synapses, TARGET, c.rates)
    np.testing.assert_array_equal(c.partition.core_of, candidates["bands"].core_of)
    beside = candidates["pools beside sources"]
    source = np.repeat(np.arange(c.index.sources), np.diff(c.synapses.indptr))
    pool = c.index.offsets["pool1"]
    into_pool = (c.synapses.target >= pool) & (c.synapses.target < pool + c.index.sizes["pool1"]) & (source < c.index.neurons)
    together = beside.core_of[source[into_pool]] == beside.core_of[c.synapses.target[into_pool]]
    assert together.mean() > 0.95 > (candidates["bands"].core_of[source[into_pool]] == candidates["bands"].core_of[c.synapses.target[into_pool]]).mean()
    (bands_packets, bands_remote), (packets, remote) = (expected_packets(p, c.index, c.rates) for p in (candidates["bands"], beside))
    assert remote < 0.7 * bands_remote and packets > bands_packets


def test_a_pool_window_gathers_where_its_last_neuron_was():
    """Neurons 0-4 conv, 5-6 pool: pool 5 ORs 0 and 2, pool 6 ORs 1 and 3, 4 feeds no pool; the windows
    gather where their last neuron was: 0 1 2 3 4 becomes 0 2 5 1 3 6 4."""
    source, target = np.array([0, 2, 1, 3]), np.array([5, 5, 6, 6])
    is_pool = np.array([False] * 5 + [True] * 2)
    assert list(pools_beside_sources(np.arange(7), source, target, is_pool)) == [0, 2, 5, 1, 3, 6, 4]


def test_interleaving_fills_every_core_with_neurons_and_memory():
    """Two layers: 3 heavy neurons per core would overflow memory alone; mixed with light ones, 2 cores suffice."""
    target = TARGET
    slots, capacity = target.core.neurons_per_core, target.core.synapse_memory_bits
    heavy_bits, light_bits = capacity // 600, capacity // 4096  # 1,024 heavy neurons need 1.7 cores of memory
    bits = np.concatenate([np.full(slots, heavy_bits), np.full(slots, light_bits)])
    layer_of = np.repeat([0, 1], slots)
    order = interleaved_order(np.arange(2 * slots), bits, layer_of, target)
    assert sorted(order) == list(range(2 * slots))
    cores = [order[:slots], order[slots:]]
    assert all(bits[c].sum() <= capacity for c in cores)


def test_each_heavy_layer_starts_a_core_so_its_sources_reach_the_fewest_cores():
    """Heavy layers A (600) and B (500), at most 527 heavy per core beside light neurons: run on from A's
    tail, B would span two cores and every source feeding B would send two packets; it starts a core instead."""
    slots, capacity = TARGET.core.neurons_per_core, TARGET.core.synapse_memory_bits
    bits = np.concatenate([np.full(1100, capacity // 600), np.full(4 * slots - 1100, capacity // 4096)])
    layer_of = np.repeat([0, 1, 2], [600, 500, 4 * slots - 1100])
    order = interleaved_order(np.arange(bits.size), bits, layer_of, TARGET)
    core_of = np.empty(bits.size, np.int64)
    core_of[order] = np.arange(bits.size) // slots
    assert np.unique(core_of[layer_of == 1]).size == 1 and np.unique(core_of[layer_of == 0]).size == 2
    assert all(np.bincount(core_of, weights=bits) <= capacity) and np.bincount(core_of).max() == slots


def test_stripes_put_band_j_of_every_layer_on_core_j():
    layer_of = np.repeat([0, 1], [10, 4])
    core_of = stripes(np.arange(14), layer_of, 4)
    assert list(core_of[:10]) == [0, 0, 0, 1, 1, 2, 2, 2, 3, 3] and list(core_of[10:]) == [0, 1, 2, 3]
