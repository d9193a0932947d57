"""Lowering, quantization, partitioning and program files on the paper's network and on small cases."""

import dataclasses
import json

import numpy as np
import pytest

from snnmap import SnnmapError
from snnmap.compilers.lower import LoweringError, lower
from snnmap.compilers.partition import PartitionError
from snnmap.compilers.pipeline import compile_graph
from snnmap.bundle import read_bundle, write_bundle
from snnmap.compilers.program import load_program, save_program
from snnmap.compilers.qgraph import load_qgraph, save_qgraph
from snnmap.compilers.quantize import QuantizationError, QuantizationWarning, quantize
from snnmap.frontends import from_torch
from snnmap.hw_models import load_target
from snnmap.ir import nodes as ir
from snnmap.ir.graph import Edge, Graph
from snnmap.models import build_model
from snnmap.reference import run_reference


def f32(v):
    return np.asarray(v, np.float32)


def test_lowering_the_paper_network():
    spiking = lower(from_torch(build_model("lidar-snn", seed=0)), {"kinematics": "dense"})
    kinds = {name: pop.kind for name, pop in spiking.populations.items()}
    assert kinds["pool1"] == "pool" and kinds["conv1_lif"] == "lif" and len(kinds) == 10
    fc4 = {p.name: p for p in spiking.into("fc4_lif")}
    assert set(fc4) == {"fc4[fc1_lif]", "fc4[fc3_lif]"}
    assert fc4["fc4[fc1_lif]"].weight.shape == (2, 128) and fc4["fc4[fc3_lif]"].weight.shape == (2, 32)
    assert spiking.inputs["kinematics"].encoding == "dense" and spiking.outputs == {"output": "fc4_lif"}


@pytest.mark.parametrize("kind, message", [
    ("cnn", "is not spiking"),
    ("maxpool-of-dense", "max pooling maps to OR neurons only on spikes"),
    ("linear-output", "the network must end in a LIF layer"),
])
def test_lowering_errors(kind, message):
    if kind == "cnn":
        graph = from_torch(build_model("lidar-cnn", seed=0))
        encodings = {"kinematics": "dense"}
    else:
        nodes = {"x": ir.Input((1, 4, 4))}
        if kind == "maxpool-of-dense":
            nodes |= {"pool": ir.MaxPool2d(2), "out": ir.Output()}
            edges = [Edge("x", "pool"), Edge("pool", "out")]
        else:
            nodes |= {"flat": ir.Flatten(), "fc": ir.Linear(f32(np.ones((2, 16)))), "out": ir.Output()}
            edges = [Edge("x", "flat"), Edge("flat", "fc"), Edge("fc", "out")]
        graph, encodings = Graph(nodes, edges), {"x": "dense"}
    with pytest.raises(LoweringError, match=message):
        lower(graph, encodings)


def test_quantized_weights_fill_the_8_bit_range_and_scales_are_recorded(paper_compiled):
    compiled, _ = paper_compiled
    spec = compiled.qgraph.spec
    for p in compiled.qgraph.projections:
        assert spec.weight_min <= p.weight.min() and p.weight.max() <= spec.weight_max
    conv1 = compiled.qgraph.populations["conv1_lif"]
    assert conv1.decay == round(0.6 * 4096) and conv1.scale.shape == conv1.shape
    assert np.abs(next(p for p in compiled.qgraph.projections if p.name == "conv1").weight).max() == 127
    summary = compiled.quantization
    assert {"spike_agreement", "float_rate", "quantized_rate", "membrane_scale_min", "command_mse"} <= set(summary.columns)
    assert (summary["spike_agreement"] > 0.8).all() and (summary["saturated"] == 0).all()


def _single_lif_graph(weight, alpha=0.5, gain=0.5):
    nodes = {"x": ir.Input((3,)), "fc": ir.Linear(f32(weight)), "lif": ir.LIF(alpha=f32(alpha), gain=f32(gain), v_threshold=f32(1.0)), "out": ir.Output()}
    return Graph(nodes, [Edge("x", "fc"), Edge("fc", "lif"), Edge("lif", "out")])


def _two_projections(weak: float):
    """One LIF fed by two projections (a Concat split), the second ``weak`` times the first."""
    nodes = {"a": ir.Input((2,)), "b": ir.Input((2,)), "cat": ir.Concat(), "fc": ir.Linear(f32([[1.0, 1.0, weak, weak]])),
             "lif": ir.LIF(alpha=f32(0.5), gain=f32(1.0), v_threshold=f32(1.0)), "out": ir.Output()}
    graph = Graph(nodes, [Edge("a", "cat", 0), Edge("b", "cat", 1), Edge("cat", "fc"), Edge("fc", "lif"), Edge("lif", "out")])
    return lower(graph), {"a": np.ones((4, 1, 2), np.float32), "b": np.ones((4, 1, 2), np.float32)}


def _with_neuron(name: str, **neuron):
    target = load_target(name)
    return dataclasses.replace(target, neuron=dataclasses.replace(target.neuron, **neuron))


def test_a_weak_projection_is_refused_under_one_shared_exponent():
    spiking, inputs = _two_projections(1e-4)
    with pytest.raises(QuantizationError, match=r"layer 'fc\[b\]' quantizes to all zeros.*weight_exponent = \"projection\""):
        quantize(spiking, _with_neuron("generic-core", weight_exponent="population"), inputs)


def test_a_weak_projection_keeps_its_resolution_with_its_own_exponent():
    spiking, inputs = _two_projections(1e-4)
    qgraph = quantize(spiking, load_target("generic-core"), inputs)
    strong, weak = qgraph.projections
    assert np.abs(strong.weight).max() == 127 and 64 <= np.abs(weak.weight).max() <= 127  # both use the top bit of 8
    assert strong.shift - weak.shift == 13  # 1e-4 ~ 2**-13.3: the weak one keeps 13 more bits
    fine = np.ldexp(weak.weight.astype(float), weak.shift) / np.ldexp(strong.weight.astype(float), strong.shift)
    np.testing.assert_allclose(fine, 1e-4, rtol=0.01)


def test_a_projection_below_half_a_membrane_unit_is_refused_even_with_its_own_exponent():
    spiking, inputs = _two_projections(1e-9)
    with pytest.raises(QuantizationError, match=r"layer 'fc\[b\]' quantizes to all zeros.*even at weight exponent 0"):
        quantize(spiking, load_target("generic-core"), inputs)


def test_zero_gain_is_a_loud_warning():
    spiking = lower(_single_lif_graph(np.ones((1, 3)), alpha=1.0, gain=0.0))
    with pytest.warns(QuantizationWarning, match="can never fire"):
        quantize(spiking, load_target("generic-core"), {"x": np.ones((3, 1, 3), np.float32)})


def _shrunk(**core):
    target = load_target("generic-core")
    return dataclasses.replace(target, core=dataclasses.replace(target.core, **core),
                               chip=dataclasses.replace(target.chip, max_chips=1))


def test_network_too_large_for_the_target(lidar_batch):
    calibration = {"lidar": lidar_batch[0][:4].numpy(), "kinematics": lidar_batch[1][:4].numpy()}
    graph = from_torch(build_model("lidar-snn", alpha=0.6, gain="1", seed=0))
    with pytest.raises(PartitionError, match=r"needs \d+ cores but generic-core offers 128 \(1 chip x 128 cores\); layer 'conv1_lif' alone takes 109, limited by neurons per core; allow more chips") as info:
        compile_graph(graph, _shrunk(neurons_per_core=256), calibration)
    assert "\n" not in str(info.value)
    with pytest.raises(PartitionError, match=r"layer 'fc1_lif' cannot fit one neuron on a core: neuron 0 needs 1,568 input axons .* offers 1,000 axons"):
        compile_graph(graph, _shrunk(max_input_axons=1000), calibration)


def test_program_and_qgraph_files_round_trip(paper_compiled, tmp_path, paper_frames):
    compiled, _ = paper_compiled
    save_program(compiled.program, tmp_path)
    save_qgraph(compiled.qgraph, tmp_path / "qgraph")
    program = load_program(tmp_path)
    assert program.target == compiled.program.target and program.cores == compiled.program.cores
    np.testing.assert_array_equal(program.synapse_weight, compiled.program.synapse_weight)
    qgraph = load_qgraph(tmp_path / "qgraph")
    small = {k: v[:5] for k, v in paper_frames.items()}
    a, b = run_reference(qgraph, small), run_reference(compiled.qgraph, small)
    assert all(np.array_equal(a.spikes[n], b.spikes[n]) for n in a.spikes)
    document = json.loads((tmp_path / "program.json").read_text())
    (tmp_path / "program.json").write_text(json.dumps({**document, "version": 99}))
    with pytest.raises(SnnmapError, match="snnmap-program version 99 is not supported"):
        load_program(tmp_path)
    (tmp_path / "program.json").write_text(json.dumps(document))
    (tmp_path / "program.npz").write_bytes(b"truncated")
    with pytest.raises(SnnmapError, match="checksum differs"):
        load_program(tmp_path)


def test_partition_respects_every_budget(paper_compiled):
    compiled, _ = paper_compiled
    part, core = compiled.partition, load_target("generic-core").core
    assert part.core_neurons.max() <= core.neurons_per_core and part.core_axons.max() <= core.max_input_axons
    assert part.core_synapses.max() * 8 <= core.synapse_memory_bits and part.core_routes.max() <= core.max_fanout
    assert part.core_neurons.sum() == compiled.program.neurons
    # fc1 (200,704 synapses, 1.6 Mbit) cannot sit on one 1 Mbit core
    fc1 = compiled.program.population("fc1_lif")
    assert np.unique(compiled.program.core_of[fc1.offset:fc1.offset + fc1.size]).size >= 2


def test_core_traffic_is_sparse_and_counts_one_packet_per_route(paper_compiled):
    """Per source neuron on a core and destination core, its rate: summed here route by route."""
    from snnmap.compilers.partition import core_traffic

    compiled, _ = paper_compiled
    part, index, rates = compiled.partition, compiled.index, compiled.rates
    traffic = core_traffic(part, index, rates)
    assert traffic.format == "csr" and traffic.shape == (part.cores, part.cores)
    dense = np.zeros((part.cores, part.cores))
    for source in range(index.neurons):
        for destination in part.route_core[part.route_indptr[source]:part.route_indptr[source + 1]]:
            dense[part.core_of[source], destination] += rates[source]
    np.testing.assert_allclose(traffic.toarray(), dense, rtol=1e-12, atol=0)


def test_fan_out_budget_shrinks_the_cores_of_the_layer_that_reaches_too_far():
    """8 inputs fully connected to 64 neurons spread over 8 cores: 8 neurons x 8 destination
    cores = 64 routing entries per core, over a budget of 40, so the source layer must split."""
    rng = np.random.default_rng(0)
    nodes = {"x": ir.Input((8,)), "fa": ir.Linear(f32(np.eye(8))), "a": ir.LIF(alpha=f32(0.5), gain=f32(1.0), v_threshold=f32(0.5)),
             "fb": ir.Linear(f32(rng.standard_normal((64, 8)))), "b": ir.LIF(alpha=f32(0.5), gain=f32(1.0), v_threshold=f32(0.5)),
             "out": ir.Output()}
    graph = Graph(nodes, [Edge("x", "fa"), Edge("fa", "a"), Edge("a", "fb"), Edge("fb", "b"), Edge("b", "out")])
    target = _shrunk(neurons_per_core=8, max_fanout=40)
    target = dataclasses.replace(target, chip=dataclasses.replace(target.chip, max_chips=4))
    compiled = compile_graph(graph, target, {"x": (rng.random((4, 1, 8)) < 0.5).astype(np.float32)})
    assert compiled.partition.core_routes.max() <= 40
    a = compiled.program.population("a")
    assert np.unique(compiled.program.core_of[a.offset:a.offset + a.size]).size >= 2
    with pytest.raises(PartitionError, match="routing entries"):
        compile_graph(graph, _shrunk(neurons_per_core=8, max_fanout=4), {"x": np.ones((2, 1, 8), np.float32)})
    few_cores = dataclasses.replace(target, chip=dataclasses.replace(target.chip, cores_per_chip=10, max_chips=1))
    with pytest.raises(PartitionError, match=r"limited by the fan-out budget .*use a target with more fan-out \(core.max_fanout"):
        compile_graph(graph, dataclasses.replace(few_cores, core=dataclasses.replace(few_cores.core, max_fanout=12)),
                      {"x": (rng.random((4, 1, 8)) < 0.5).astype(np.float32)})


def test_a_version_1_program_with_one_exponent_per_population_still_loads(paper_compiled, tmp_path, paper_frames):
    """Folders compiled before per-projection exponents: the population's exponent goes to each synapse into it."""
    from snnmap.sim import simulate

    compiled, _ = paper_compiled
    save_program(compiled.program, tmp_path)
    document, arrays = read_bundle(tmp_path / "program.json", "snnmap-program", (3,))
    program = compiled.program
    shifts = {pop.name: int(np.unique(program.synapse_shift[np.isin(program.synapse_target, np.arange(pop.offset, pop.offset + pop.size))]).max(initial=0))
              for pop in program.populations}
    old = {**{k: v for k, v in document.items() if k != "npz_sha256"}, "version": 1,
           "populations": [{**p, "shift": shifts[p["name"]]} for p in document["populations"]]}
    write_bundle(tmp_path / "program.json", old, {k: v for k, v in arrays.items() if k != "synapse_shift"})
    loaded = load_program(tmp_path)
    np.testing.assert_array_equal(loaded.synapse_shift, program.synapse_shift)
    small = {k: v[:3] for k, v in paper_frames.items()}
    a, b = simulate(loaded, small), simulate(program, small)
    assert all(np.array_equal(a.spikes[n], b.spikes[n]) for n in a.spikes)


def test_a_huge_real_valued_input_is_named_as_the_cause():
    spiking = lower(_single_lif_graph(np.ones((1, 3))), {"x": "dense"})
    with pytest.raises(QuantizationError, match=r"layer 'fc' .*its real-valued input 'x' reaches about 1e\+30 .*check that input's values"):
        quantize(spiking, load_target("generic-core"), {"x": np.full((3, 1, 3), 1e30, np.float32)})
