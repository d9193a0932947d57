"""The chip contract: every built-in target compiles a network that fits it and verifies bit-exactly
against the reference and against each simulator its chip offers; a simulator it lacks is one line
and exit 2; chip design rules refuse at compile time; a third-party chip registers through an entry point."""

from __future__ import annotations

import dataclasses
import importlib.metadata
import sys
import types
import warnings
from collections.abc import Callable
from pathlib import Path

import numpy as np
import pytest

import snnmap
from snnmap.chips import registry
from snnmap.chips.base import ChipPlugin, ChipModule
from snnmap.cli import main
from snnmap.compilers.pipeline import compile_graph
from snnmap.compilers.quantize import QuantizationWarning
from snnmap.hw_models import load_target
from snnmap.hw_models.target import builtin_names
from snnmap.ir import nodes as ir
from snnmap.ir.graph import Edge, Graph

f = lambda v: np.asarray(v, np.float32)  # noqa: E731


def _weights(rng: np.random.Generator, scale: float, *shape: int) -> np.ndarray:
    return (rng.standard_normal(shape) * scale / np.sqrt(np.prod(shape[1:]))).astype(np.float32)


def dense_network(rng: np.random.Generator, hidden: int = 16) -> tuple[Graph, dict]:
    """8 binary inputs -> Linear -> LIF -> Linear -> LIF (generic-core, loihi)."""
    nodes = {"x": ir.Input((8,)), "fc1": ir.Linear(_weights(rng, 2.0, hidden, 8)), "lif1": ir.LIF(f(0.75), f(1.0), f(1.0)),
             "fc2": ir.Linear(_weights(rng, 3.0, 4, hidden)), "lif2": ir.LIF(f(0.75), f(1.0), f(1.0)), "y": ir.Output()}
    edges = [Edge("x", "fc1"), Edge("fc1", "lif1"), Edge("lif1", "fc2"), Edge("fc2", "lif2"), Edge("lif2", "y")]
    return Graph(nodes, edges), {"x": (rng.random((24, 2, 8)) < 0.3).astype(np.float32)}


def xylo_network(rng: np.random.Generator, readout: bool = False) -> tuple[Graph, dict]:
    """16 input channels of event counts -> Linear -> recurrent current-based LIF -> Linear -> current-based LIF
    (an LI readout with ``readout``)."""
    cuba = lambda: ir.LIF(f(0.75), f(1.0), f(1.0), alpha_syn=f(0.5))  # noqa: E731
    out = ir.LI(f(0.75), f(1.0), alpha_syn=f(0.5)) if readout else cuba()
    nodes = {"x": ir.Input((16,)), "fc_in": ir.Linear(_weights(rng, 1.5, 24, 16)), "hidden": cuba(), "fc_rec": ir.Linear(_weights(rng, 1.0, 24, 24)),
             "fc_out": ir.Linear(_weights(rng, 3.0, 4, 24)), "out": out, "y": ir.Output()}
    edges = [Edge("x", "fc_in"), Edge("fc_in", "hidden"), Edge("hidden", "fc_rec"), Edge("fc_rec", "hidden", delay=1),
             Edge("hidden", "fc_out"), Edge("fc_out", "out"), Edge("out", "y")]
    return Graph(nodes, edges), {"x": rng.integers(0, 6, (30, 2, 16)).astype(np.float32)}


def speck_network(rng: np.random.Generator) -> tuple[Graph, dict]:
    """Spike events on a 1 x 8 x 8 map -> Conv2d -> IF neurons -> 2 x 2 sum pool -> Flatten -> Linear -> IF neurons."""
    if_neurons = lambda: ir.LIF(f(1.0), f(1.0), f(1.0))  # noqa: E731
    nodes = {"x": ir.Input((1, 8, 8)), "conv": ir.Conv2d(_weights(rng, 1.5, 4, 1, 3, 3), None, (1, 1), (1, 1)), "if1": if_neurons(),
             "pool": ir.SumPool2d((2, 2), (2, 2)), "flat": ir.Flatten(), "fc": ir.Linear(_weights(rng, 3.0, 3, 64)), "if2": if_neurons(),
             "y": ir.Output()}
    edges = [Edge("x", "conv"), Edge("conv", "if1"), Edge("if1", "pool"), Edge("pool", "flat"), Edge("flat", "fc"), Edge("fc", "if2"),
             Edge("if2", "y")]
    return Graph(nodes, edges), {"x": (rng.random((20, 2, 1, 8, 8)) < 0.3).astype(np.float32)}


NETWORKS: dict[str, Callable[[np.random.Generator], tuple[Graph, dict]]] = {
    "generic-core": dense_network, "loihi": dense_network, "xylo-audio2": xylo_network, "speck": speck_network}
TARGETS = builtin_names()
PAIRS = [(name, against) for name in TARGETS for against in registry.simulators(load_target(name))]


def _compile(graph: Graph, target: str | Path, events: dict, output: Path | None = None):
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", QuantizationWarning)
        return snnmap.compile(graph, target, calibration=events, output=output)


@pytest.fixture(scope="module")
def compiled(tmp_path_factory) -> Callable[[str], Path]:
    """``compiled(target)``: a folder holding ``out/`` (the target's network compiled onto it) and ``events.npz``."""
    folders: dict[str, Path] = {}

    def get(name: str) -> Path:
        if name not in folders:
            root = tmp_path_factory.mktemp(name)
            graph, events = NETWORKS[name](np.random.default_rng(0))
            np.savez(root / "events.npz", **events)
            _compile(graph, name, events, root / "out")
            folders[name] = root
        return folders[name]

    return get


def test_every_builtin_target_has_a_network_here_and_names_a_registered_chip_or_none():
    assert set(NETWORKS) == set(TARGETS)
    modules = {name: load_target(name).chip.module for name in TARGETS}
    assert modules == {"generic-core": "", "loihi": "", "xylo-audio2": "xylo-audio2", "speck": "speck"}
    assert registry.chip_names()[:2] == ["xylo-audio2", "speck"]
    for name in filter(None, modules.values()):
        assert name in registry.chip_names()


@pytest.mark.parametrize("name", list(registry.BUILTIN))
def test_a_builtin_chip_states_the_interface(name, capsys):
    chip = registry.load_chip(name)
    assert isinstance(chip, ChipPlugin) and chip.name == name and chip.export_config is None
    assert chip.design_rules and all(callable(rule) and rule.__doc__ for rule in chip.design_rules)
    assert chip.simulators and registry.REFERENCE not in chip.simulators
    with pytest.raises(SystemExit):
        main(["verify", "--help"])
    help_text = " ".join(capsys.readouterr().out.split())
    assert all(against in help_text for against in chip.simulators), "the --against help lists every built-in simulator"


@pytest.mark.parametrize("name, against", PAIRS, ids=[f"{n}-{a}" for n, a in PAIRS])
def test_every_builtin_target_verifies_bit_exactly_against_each_simulator(compiled, capsys, name, against):
    root = compiled(name)
    capsys.readouterr()
    status = main(["verify", str(root / "out"), "--against", against, "--input", str(root / "events.npz")])
    captured = capsys.readouterr()
    if status == 2 and " is not installed; " in captured.err:  # a simulator in an optional extra
        pytest.skip(captured.err.strip())
    assert status == 0, captured.err
    line = captured.out
    assert line.startswith("bit-exact: yes (") and not line.startswith("bit-exact: yes (0 spikes"), line
    verdict = snnmap.verify(root / "out", str(root / "events.npz"), against=against)
    assert verdict.exact and verdict.against == against and verdict.spikes > 0


@pytest.mark.parametrize("name", TARGETS)
def test_a_simulator_the_target_lacks_is_one_line_and_exit_2(compiled, capsys, name):
    root = compiled(name)
    offered = list(registry.simulators(load_target(name)))
    lacking = sorted({a for chip in registry.BUILTIN for a in registry.load_chip(chip).simulators} - set(offered)) + ["nosuch"]
    for against in lacking:
        capsys.readouterr()
        assert main(["verify", str(root / "out"), "--against", against]) == 2
        captured = capsys.readouterr()
        message = f"target {name} offers no simulator {against!r}; it can be verified against: {', '.join(offered)}"
        assert captured.err == f"snnmap: error: {message}\n" and captured.out == ""
        assert main(["verify", str(root / "out"), "--against", against, "--input", str(root)]) == 2  # a dataset folder: refused before it is read
        assert capsys.readouterr().err == f"snnmap: error: {message}\n"
        with pytest.raises(snnmap.SnnmapError, match=f"^{message}$"):
            snnmap.verify(root / "out", 4, against=against)


def test_an_li_readout_onto_xylo_is_refused_at_compile_naming_the_rule(tmp_path):
    graph, events = xylo_network(np.random.default_rng(0), readout=True)
    with pytest.raises(snnmap.SnnmapError) as info:
        _compile(graph, "xylo-audio2", events, tmp_path / "out")
    assert str(info.value) == ("xylo-audio2 rule current_based_lif: layer 'out' (an LI readout) is not a LIF with a synaptic current; "
                               "Xylo neurons are current-based LIFs; make it a LIF with a synaptic current (alpha_syn) and read its output spikes")
    assert not (tmp_path / "out").exists()
    _compile(graph, "generic-core", events)  # the rule is Xylo's: a generic core takes the readout


def _xylo_qgraph():
    graph, events = xylo_network(np.random.default_rng(0))
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", QuantizationWarning)
        return compile_graph(graph, load_target("xylo-audio2"), events).qgraph


def _speck_qgraph():
    graph, events = speck_network(np.random.default_rng(0))
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", QuantizationWarning)
        return compile_graph(graph, load_target("speck"), events).qgraph


def _replace_population(q, name: str, **changes):
    return dataclasses.replace(q, populations={**q.populations, name: dataclasses.replace(q.populations[name], **changes)})


def _replace_projection(q, name: str, **changes):
    return dataclasses.replace(q, projections=tuple(dataclasses.replace(p, **changes) if p.name == name else p for p in q.projections))


XYLO_BREAKS = {
    "one_spike_input": lambda q: dataclasses.replace(q, inputs={"x": dataclasses.replace(q.inputs["x"], encoding="dense")}),
    "one_output_population": lambda q: dataclasses.replace(q, outputs={"y": "out", "h": "hidden"}),
    "current_based_lif": lambda q: _replace_population(q, "hidden", current_decay=None),
    "synaptic_currents": lambda q: _replace_population(q, "out", extra_current_decays=(1,)),
    "linear_weights_only": lambda q: _replace_projection(q, "fc_rec", op="conv2d"),
    "outputs_read_hidden_only": lambda q: _replace_projection(q, "fc_in", dst="out"),
    "one_weight_shift_per_memory": lambda q: dataclasses.replace(q, projections=(
        *q.projections, dataclasses.replace(next(p for p in q.projections if p.name == "fc_in"), name="fc_in2", layer="fc_in2", shift=3))),
}
SPECK_BREAKS = {
    "one_spike_input": lambda q: dataclasses.replace(q, inputs={"x": dataclasses.replace(q.inputs["x"], encoding="dense")}),
    "one_threshold_per_layer": lambda q: _replace_population(q, "if2", threshold=np.arange(1, 4, dtype=np.int64)),
    "bias_per_channel": lambda q: _replace_population(q, "if1", bias=np.arange(4 * 8 * 8, dtype=np.int64).reshape(4, 8, 8)),
    "square_tiling_pool": lambda q: dataclasses.replace(q, metadata={**q.metadata, "pooled_inputs": {
        layer: {**pooled, "stride": [1, 1]} for layer, pooled in q.metadata["pooled_inputs"].items()}}),
}


@pytest.mark.parametrize("chip, make, breaks", [("xylo-audio2", _xylo_qgraph, XYLO_BREAKS), ("speck", _speck_qgraph, SPECK_BREAKS)])
def test_each_design_rule_passes_the_fitting_network_and_names_itself_when_broken(chip, make, breaks):
    rules = registry.load_chip(chip).design_rules
    assert sorted(rule.__name__ for rule in rules) == sorted(breaks)
    qgraph = make()
    assert [rule(qgraph) for rule in rules] == [None] * len(rules)
    for rule in rules:
        message = rule(breaks[rule.__name__](qgraph))
        assert message is not None and message.startswith(f"{chip} rule {rule.__name__}: ") and "\n" not in message, (rule.__name__, message)
        assert "'" in message and "; " in message.partition(": ")[2], message  # names what breaks it, then the fix


def test_the_xylo_configuration_writer_refuses_with_the_same_rules():
    from snnmap.chips.xylo import xylo_configuration

    broken = XYLO_BREAKS["linear_weights_only"](_xylo_qgraph())
    with pytest.raises(snnmap.SnnmapError, match="^xylo-audio2 rule linear_weights_only: layer 'fc_rec' is a convolution"):
        xylo_configuration(broken)


# --- a third-party chip ---


def _acme_module() -> types.ModuleType:
    """A chip package: cores of 32 neurons and a simulator that is snnmap's reference under another name."""
    from snnmap.reference import run_reference

    def small_layers(qgraph):
        """Every layer fits one Acme core of 32 neurons."""
        wide = [(name, pop.size) for name, pop in qgraph.populations.items() if pop.size > 32]
        return f"acme rule small_layers: layer {wide[0][0]!r} has {wide[0][1]} neurons, an Acme core 32; narrow the layer" if wide else None

    module = types.ModuleType("acme_snnmap_chip")
    module.CHIP = ChipModule("acme", (small_layers,), {"acmesim": run_reference})
    module.NOT_A_CHIP = object()
    return module


@pytest.fixture
def acme(monkeypatch, tmp_path) -> Path:
    """The acme chip registered through a fake entry point, and a target file (generic-core's tables) naming it."""
    monkeypatch.setitem(sys.modules, "acme_snnmap_chip", _acme_module())
    points = [importlib.metadata.EntryPoint(name, f"acme_snnmap_chip:{attr}", registry.ENTRY_POINT_GROUP)
              for name, attr in (("acme", "CHIP"), ("broken", "NOT_A_CHIP"))]
    real = importlib.metadata.entry_points

    def entry_points(**params):
        return points if params.get("group") == registry.ENTRY_POINT_GROUP else real(**params)

    monkeypatch.setattr(importlib.metadata, "entry_points", entry_points)
    text = (Path(__file__).resolve().parents[1] / "hw_models" / "targets" / "generic-core.toml").read_text()
    assert text.count('module = ""') == 1
    path = tmp_path / "acme-core.toml"
    path.write_text(text.replace('name = "generic-core"', 'name = "acme-core"', 1).replace('module = ""', 'module = "acme"', 1))
    return path


def test_a_third_party_chip_registered_through_an_entry_point_is_found(acme, tmp_path, capsys):
    assert registry.chip_names() == ["xylo-audio2", "speck", "acme", "broken"]
    assert registry.load_chip("acme").name == "acme"
    graph, events = dense_network(np.random.default_rng(0))
    np.savez(tmp_path / "events.npz", **events)
    _compile(graph, acme, events, tmp_path / "out")
    capsys.readouterr()
    assert main(["verify", str(tmp_path / "out"), "--against", "acmesim", "--input", str(tmp_path / "events.npz")]) == 0
    assert capsys.readouterr().out.startswith("bit-exact: yes (")
    assert main(["verify", str(tmp_path / "out"), "--against", "xylosim"]) == 2
    assert capsys.readouterr().err == "snnmap: error: target acme-core offers no simulator 'xylosim'; it can be verified against: reference, acmesim\n"
    wide, _ = dense_network(np.random.default_rng(0), hidden=40)
    with pytest.raises(snnmap.SnnmapError, match="^acme rule small_layers: layer 'lif1' has 40 neurons, an Acme core 32; narrow the layer$"):
        _compile(wide, acme, events)


def test_a_chip_module_nobody_registers_or_a_broken_entry_point_is_one_line(acme, tmp_path):
    graph, events = dense_network(np.random.default_rng(0))
    for module, message in (("nosuch", "target acme-core: no chip is registered as 'nosuch' (registered: xylo-audio2, speck, acme, broken); "
                                        "install the package that provides it"),
                            ("broken", "target acme-core: entry point 'broken' (acme_snnmap_chip:NOT_A_CHIP) loads an object of type object, not a snnmap chip")):
        path = tmp_path / f"{module}.toml"
        path.write_text(acme.read_text().replace('module = "acme"', f'module = "{module}"', 1))
        with pytest.raises(snnmap.SnnmapError) as info:
            _compile(graph, path, events)
        assert str(info.value).startswith(message) and "\n" not in str(info.value), str(info.value)


def test_a_bad_chip_module_key_is_a_one_line_target_error(tmp_path):
    text = (Path(__file__).resolve().parents[1] / "hw_models" / "targets" / "generic-core.toml").read_text()
    path = tmp_path / "bad.toml"
    for value, message in (('"not a name"', 'chip.module = "not a name" is not a chip name'), ("3", "chip.module = 3 has type integer; use a string")):
        path.write_text(text.replace('module = ""', f"module = {value}", 1))
        with pytest.raises(snnmap.SnnmapError, match=message):
            load_target(path)
