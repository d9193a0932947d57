"""Speck (DYNAP-CNN) as sinabs 3.1.3 maps onto it: memory per layer, the fit verdict, one layer per core.

``tests/data/sinabs_memory_cases.json`` holds what sinabs itself says about 99 conv networks
(80 random, 19 at the chip's limits): per layer the kernel, neuron and bias entries of
``DynapcnnLayer.memory_summary``, the cores ``find_chip_layers`` allows, and the verdict of
``get_valid_mapping`` on the speck2f constraints (``benchmarks/sinabs_memory_cases.py``
regenerates it where sinabs is installed). snnmap builds the same networks as IR graphs
(conv -> IF neurons -> sum pool, Flatten, Linear) and must agree entry for entry.
"""

import json
import warnings
from pathlib import Path

import numpy as np
import pytest

from snnmap import SnnmapError
from snnmap.compilers.memory import has_bias, neuron_entries, projection_entries
from snnmap.compilers.pipeline import compile_graph
from snnmap.compilers.quantize import QuantizationWarning
from snnmap.compilers.whole_layers import core_load, map_whole_layers
from snnmap.hw_models import load_target
from snnmap.ir import nodes as ir
from snnmap.ir.graph import Edge, Graph

CASES = json.loads((Path(__file__).parent / "data" / "sinabs_memory_cases.json").read_text())["cases"]
BUILT = [c for c in CASES if "construct_error" not in c]
SPECK = load_target("speck")


def speck_graph(case: dict, rng: np.random.Generator) -> Graph:
    """The case's network: per layer a Conv2d or Linear, IF neurons (alpha 1), and a sum pool of
    the spikes before the next layer (a pool after the last layer is left out: it takes no core)."""
    f = lambda v: np.asarray(v, np.float32)  # noqa: E731
    nodes: dict[str, ir.Node] = {"x": ir.Input(tuple(case["input_shape"]))}
    edges, previous = [], "x"
    for i, layer in enumerate(case["layers"]):
        bias = rng.uniform(0.05, 0.2, layer["c_out"]).astype(np.float32) if layer["bias"] else None
        if layer["kind"] == "conv":
            k = layer["k"]
            weight = rng.standard_normal((layer["c_out"], layer["c_in"], k, k)).astype(np.float32) / (2 * k)
            nodes[f"w{i}"] = ir.Conv2d(weight, bias, (layer["stride"],) * 2, (layer["padding"],) * 2)
        else:
            if "flatten" not in nodes:
                nodes["flatten"] = ir.Flatten()
                edges.append(Edge(previous, "flatten"))
                previous = "flatten"
            nodes[f"w{i}"] = ir.Linear(rng.standard_normal((layer["c_out"], layer["c_in"])).astype(np.float32) / (2 * np.sqrt(layer["c_in"])), bias)
        nodes[f"lif{i}"] = ir.LIF(f(1.0), f(1.0), f(1.0))
        edges += [Edge(previous, f"w{i}"), Edge(f"w{i}", f"lif{i}")]
        previous = f"lif{i}"
        if layer["pool"] > 1 and i + 1 < len(case["layers"]):
            nodes[f"pool{i}"] = ir.SumPool2d((layer["pool"],) * 2, (layer["pool"],) * 2)
            edges.append(Edge(previous, f"pool{i}"))
            previous = f"pool{i}"
    nodes["y"] = ir.Output()
    edges.append(Edge(previous, "y"))
    return Graph(nodes, edges)


def _quantized(case: dict):
    from snnmap.compilers.fold import fold
    from snnmap.compilers.lower import lower
    from snnmap.compilers.pipeline import input_encodings
    from snnmap.compilers.quantize import quantize, retime

    rng = np.random.default_rng(abs(hash(case["name"])) % 2**32)
    calibration = {"x": rng.integers(0, 2, (2, 1, *case["input_shape"])).astype(np.float32)}
    folded = fold(speck_graph(case, rng))
    spiking = retime(lower(folded, input_encodings(folded, calibration, SPECK.neuron.max_input_events)), SPECK.neuron)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", QuantizationWarning)
        return quantize(spiking, SPECK, calibration)


@pytest.mark.parametrize("case", BUILT, ids=[c["name"] for c in BUILT])
def test_memory_per_layer_and_the_fit_verdict_equal_sinabs(case):
    qgraph = _quantized(case)
    names = list(qgraph.populations)
    assert len(names) == len(case["memory"])
    budgets = SPECK.core_budget(np.arange(SPECK.chip.cores_per_chip))
    for name, sinabs in zip(names, case["memory"]):
        (projection,) = qgraph.into(name)
        kernel = projection_entries(qgraph, projection, "kernel_power_of_two")
        neuron = neuron_entries(qgraph.populations[name].shape, "power_of_two")
        bias = qgraph.populations[name].shape[0] if has_bias(qgraph, name) else 0
        assert (kernel, neuron, bias) == (sinabs["kernel"], sinabs["neuron"], sinabs["bias"]), name
        fits = [c for c, core in enumerate(budgets) if core_load(qgraph, SPECK, core, [name])[2] is None]
        assert fits == sinabs["fits_cores"], name
    try:
        assignment, _ = map_whole_layers(qgraph, SPECK)
    except SnnmapError:
        assert case["verdict"] == "no-fit"
    else:
        assert case["verdict"] == "fit"
        assert sorted(assignment) == sorted(names) and len(set(assignment.values())) == len(names)


def _case(name: str) -> dict:
    return next(c for c in CASES if c["name"] == name)


def test_the_papers_image_branch_stops_at_fc1_with_the_widest_that_fits():
    with pytest.raises(SnnmapError) as info:
        map_whole_layers(_quantized(_case("lidar-image-branch-fc1-128")), SPECK)
    assert str(info.value) == (
        "layer 'lif3' fits no core of speck: needs 262,144 entries in the 65,536-entry kernel power of two memory for any sources; "
        "narrow the layer or use a larger target; the widest 'lif3' that fits a core has 32 of its 128 output channels")


def test_the_image_branch_with_fc1_32_compiles_onto_speck_one_layer_per_core_and_is_bit_exact():
    from conftest import assert_bit_exact

    case = _case("lidar-image-branch-fc1-32")
    rng = np.random.default_rng(5)
    graph = speck_graph(case, rng)
    calibration = {"x": (rng.random((8, 2, *case["input_shape"])) < 0.2).astype(np.float32)}
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", QuantizationWarning)
        compiled = compile_graph(graph, SPECK, calibration)
    part, index = compiled.partition, compiled.index
    core_of = {name: int(part.core_slot[part.core_of[index.offsets[name]]]) for name in compiled.qgraph.populations}
    assert len(set(core_of.values())) == 5 and core_of["lif3"] in (5, 6)  # FC1 (64 Ki kernel entries) fits only cores 5 and 6
    assert core_of["lif0"] in (0, 1, 2, 3, 4)  # conv1's 32 Ki neuron entries need a 32 or 64 Ki neuron memory
    assert compiled.folded.nodes["w1"].crop == (58, 58)  # conv2 reads the 58 of 59 rows that the 2x2 pool covers
    assert_bit_exact(compiled.program, compiled.qgraph, {"x": (rng.random((12, 1, *case["input_shape"])) < 0.2).astype(np.float32)})


def test_a_layer_feeding_three_layers_is_refused_on_speck_two_destinations():
    f = lambda v: np.asarray(v, np.float32)  # noqa: E731
    rng = np.random.default_rng(0)
    conv = lambda c_in, c_out: ir.Conv2d(rng.standard_normal((c_out, c_in, 3, 3)).astype(np.float32), None, 1, 1)  # noqa: E731
    nodes = {"x": ir.Input((1, 8, 8)), "w0": conv(1, 2), "lif0": ir.LIF(f(1), f(1), f(1))}
    edges = [Edge("x", "w0"), Edge("w0", "lif0")]
    for i in (1, 2, 3):
        nodes |= {f"w{i}": conv(2, 2), f"lif{i}": ir.LIF(f(1), f(1), f(1)), f"y{i}": ir.Output()}
        edges += [Edge("lif0", f"w{i}"), Edge(f"w{i}", f"lif{i}"), Edge(f"lif{i}", f"y{i}")]
    with warnings.catch_warnings(), pytest.raises(SnnmapError, match=r"core \d \(lif0\) sends to 3 cores, speck allows 2; feed at most 2 layers from one layer"):
        warnings.simplefilter("ignore", QuantizationWarning)
        compile_graph(Graph(nodes, edges), SPECK, {"x": (rng.random((4, 1, 1, 8, 8)) < 0.3).astype(np.float32)})


def test_the_papers_network_at_alpha_1_reaches_the_fc1_verdict():
    """The bundled LidarSNN at alpha 1 (the IF network Speck's neurons compute): the resource
    check comes before calibration, so the verdict is FC1, and the line says how wide it may be."""
    import dataclasses
    from importlib import resources

    from snnmap.frontends import load_graph

    demo = resources.files("snnmap.demo")
    graph = load_graph(str(demo / "lidar-snn.pt"))
    integrate_and_fire = lambda v: dataclasses.replace(v, alpha=np.ones_like(v.alpha)) if isinstance(v, ir.LIF) else v  # noqa: E731
    graph = Graph({k: integrate_and_fire(v) for k, v in graph.nodes.items()}, graph.edges, graph.metadata)
    frames = np.load(str(demo / "frames.npz"))
    with warnings.catch_warnings(), pytest.raises(SnnmapError, match=r"layer 'fc1_lif' fits no core of speck: needs 262,144 entries in the 65,536-entry "
                                                                      r".* the widest 'fc1_lif' that fits a core has 32 of its 128 output channels"):
        warnings.simplefilter("ignore", QuantizationWarning)
        compile_graph(graph, SPECK, {name: frames[name][:4] for name in graph.input_names})


needs_sinabs = pytest.mark.skipif(__import__("importlib").util.find_spec("sinabs") is None,
                                  reason="sinabs is not installed (pip install --no-deps sinabs==3.1.3 pbr)")


def _against_sinabs(case: dict, seed: int, calibration_shape: tuple[int, int], events_shape: tuple[int, int]):
    """Compile ``case`` onto speck (calibrated on sparse random events) and run fresh events on
    snnmap's simulator and on sinabs: (the verdict, sinabs' run)."""
    from snnmap.chips.speck import sinabs_run
    from snnmap.sim import simulate
    from snnmap.comparison import compare

    rng = np.random.default_rng(seed)
    events = lambda shape: {"x": (rng.random((*shape, *case["input_shape"])) < 0.1).astype(np.float32)}  # noqa: E731
    graph, calibration = speck_graph(case, rng), events(calibration_shape)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", QuantizationWarning)
        compiled = compile_graph(graph, SPECK, calibration)
    inputs = events(events_shape)
    expected = sinabs_run(compiled.qgraph, inputs)
    return compare(simulate(compiled.program, inputs), expected, list(compiled.qgraph.populations), "sinabs"), expected


@needs_sinabs
@pytest.mark.parametrize("seed", [0, 1, 2])
def test_the_image_branch_with_fc1_32_matches_sinabs_spike_for_spike(seed):
    verdict, expected = _against_sinabs(_case("lidar-image-branch-fc1-32"), seed, (16, 2), (20, 2))
    assert verdict.exact, verdict.line()
    assert sum(expected.spikes[name].any() for name in expected.spikes) >= 4, {name: int(s.sum()) for name, s in expected.spikes.items()}


@needs_sinabs
@pytest.mark.parametrize("index", range(0, 80, 8))
def test_random_speck_networks_that_fit_match_sinabs(index):
    """Every tenth random case of the memory file (that sinabs can build and map), compiled and run on both."""
    case = next(c for c in BUILT[index:] if c["verdict"] == "fit" and max(c["input_shape"][1:]) <= 64)
    verdict, _ = _against_sinabs(case, index, (8, 1), (10, 1))
    assert verdict.exact, f"{case['name']}: {verdict.line()}"


@needs_sinabs
def test_verify_against_sinabs_through_the_cli(tmp_path, capsys):
    from snnmap.cli import main
    from snnmap.frontends.nir_export import write_nir

    case = _case("lidar-image-branch-fc1-16")
    rng = np.random.default_rng(3)
    write_nir(speck_graph(case, rng), tmp_path / "branch.nir")
    np.savez(tmp_path / "events.npz", x=(rng.random((12, 2, *case["input_shape"])) < 0.1).astype(np.float32))
    assert main(["compile", str(tmp_path / "branch.nir"), "--target", "speck", "--input", str(tmp_path / "events.npz"), "-o", str(tmp_path / "out")]) == 0
    capsys.readouterr()
    assert main(["verify", str(tmp_path / "out"), "--against", "sinabs", "--input", str(tmp_path / "events.npz"), "--frames", "12"]) == 0
    assert capsys.readouterr().out.startswith("bit-exact: yes")


def test_a_missing_sinabs_is_one_line_saying_how_to_install_it(monkeypatch):
    import sys

    from snnmap.chips.speck import sinabs_model

    monkeypatch.setitem(sys.modules, "sinabs", None)
    monkeypatch.setitem(sys.modules, "sinabs.layers", None)
    with pytest.raises(SnnmapError, match=r"sinabs is not installed; pip install --no-deps sinabs==3.1.3 pbr"):
        sinabs_model(_quantized(_case("k1-c_out-1")))


def test_a_leaky_network_onto_speck_is_refused_in_one_line_naming_the_layer(tmp_path, capsys):
    from importlib import resources

    from snnmap.cli import main

    model = resources.files("snnmap.demo") / "lidar-snn.pt"
    assert main(["compile", str(model), "--target", "speck", "-o", str(tmp_path / "out")]) != 0
    err = capsys.readouterr().err.strip().splitlines()
    assert err[-1] == ("snnmap: error: LIF 'conv1_lif' has alpha 0.6, but the target's neurons do not leak (decay = \"none\", "
                       "integrate-and-fire); train the network with alpha = 1 or use a target with a leak")
    assert not (tmp_path / "out").exists()
