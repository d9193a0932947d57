"""Networks as Rockpool 3.1 writes them: its own ``to_nir`` export imports, spikes as Rockpool
does, and a Rockpool-trained network compiles onto xylo-audio2 bit-exactly against XyloSim.

Rockpool (AGPL-3.0) is a test tool, installed beside snnmap with
``pip install --no-deps rockpool==3.1.0`` and never imported by the package. Only
``rockpool.nn`` is used: ``rockpool.devices.xylo`` imports samna.

Rockpool resets by subtracting the threshold and sends up to ``max_spikes_per_dt`` spikes a
step, which snnmap's float IR (reset to 0, one spike) does not; a subtract-reset target's float
run does, and with Xylo's caps (31 per hidden neuron, 1 per output, as Rockpool's SynNet sets
them) it is compared here with Rockpool's own ``evolve``, spike count for spike count.
"""

import importlib.util
import re
import tomllib
import warnings
from pathlib import Path

import numpy as np
import pytest
import torch

from snnmap.compilers.fold import fold
from snnmap.compilers.lower import lower
from snnmap.compilers.pipeline import input_encodings
from snnmap.frontends.nir import from_nir, read_nir
from snnmap.hw_models import load_target
from snnmap.interpreter import run_graph
from snnmap.reference import run_float
from snnmap.sim import simulate

try:
    from rockpool.nn.combinators import Sequential
    from rockpool.nn.modules import ExpSynTorch, LIFNeuronTorch, LIFTorch, LinearTorch, to_nir
except ImportError as exc:
    ROCKPOOL_MISSING = f"rockpool cannot be imported ({exc}); install it with pip install --no-deps rockpool==3.1.0"
else:
    ROCKPOOL_MISSING = None
needs_rockpool = pytest.mark.skipif(ROCKPOOL_MISSING is not None, reason=str(ROCKPOOL_MISSING))

pytestmark = pytest.mark.filterwarnings("ignore:nirtorch.extract_nir_graph is being deprecated:DeprecationWarning")
XYLO = load_target("xylo-audio2")
ROOT = Path(__file__).resolve().parents[1]
BENCHMARK = ROOT / "benchmarks" / "rockpool_xylo.py"


def test_snnmap_neither_requires_nor_imports_rockpool():
    """Rockpool's AGPL stays out of snnmap: no requirement (not even an extra), no import in any package folder."""
    project = tomllib.loads((ROOT / "pyproject.toml").read_text())
    requirements = [*project["project"]["dependencies"], *(r for extra in project["project"]["optional-dependencies"].values() for r in extra)]
    assert [r for r in requirements if re.match(r"rockpool\b", r, re.I)] == []
    folders = {"snnmap", *project["tool"]["setuptools"]["package-dir"].values()}
    importers = [str(path.relative_to(ROOT)) for folder in sorted(folders) for path in (ROOT / folder).rglob("*.py")
                 if re.search(r"^\s*(import|from)\s+rockpool\b", path.read_text(), re.M)]
    assert importers == []


def rockpool_stack(neuron: str):
    """8 -> 12 -> 3, dt 1 ms, Xylo's spike caps; ``neuron`` "cuba" (``LIFTorch``: a synaptic
    current, exported as CubaLIF) or "lif" (``LIFNeuronTorch``, exported as LIF)."""
    torch.manual_seed(0)

    def layer(n: int, tau_mem: float, tau_syn: float, cap: int):
        if neuron == "cuba":
            return LIFTorch(n, tau_mem=tau_mem, tau_syn=tau_syn, dt=1e-3, max_spikes_per_dt=cap)
        return LIFNeuronTorch(n, tau_mem=tau_mem, dt=1e-3, max_spikes_per_dt=cap)

    return Sequential(LinearTorch((8, 12), has_bias=False), layer(12, 0.02, 0.005, 31),
                      LinearTorch((12, 3), has_bias=False), layer(3, 0.01, 0.004, 1))


def rockpool_spikes(net, x: np.ndarray) -> tuple[dict[str, np.ndarray], float]:
    """Every neuron layer's spike counts by Rockpool's own ``evolve`` on ``x`` [T, B, N], as
    [T, B, N], and how close any membrane came to a count boundary (k thresholds, k = 1 up to
    the cap: where float32 against float64 rounding could change a count)."""
    with torch.no_grad():
        _, _, record = net(torch.from_numpy(np.ascontiguousarray(x.transpose(1, 0, 2))), record=True)
    layers = {name: module for name, module in net.modules().items() if isinstance(module, (LIFTorch, LIFNeuronTorch))}
    spikes = {name: record[f"{name}_output"].numpy() for name in layers}
    margin = np.inf
    for name, module in layers.items():
        threshold, cap = module.threshold.detach().numpy(), float(module.max_spikes_per_dt)
        v = (record[name]["vmem"].numpy() + spikes[name] * threshold) / threshold  # before the reset, in thresholds
        margin = min(margin, float(np.abs(v - np.clip(np.round(v), 1, cap)).min()))
    return {name: s.transpose(1, 0, 2) for name, s in spikes.items()}, margin


def float_spikes(graph, x: np.ndarray) -> dict[str, np.ndarray]:
    """The imported network's float run with xylo-audio2's firing (subtract reset, 31 / 1 spikes)."""
    inputs = {"input": x}
    return run_float(lower(fold(graph), input_encodings(graph, inputs, XYLO.neuron.max_input_events)), inputs, XYLO.neuron).spikes


def rename(graph, suffix: str):
    """The same NIR graph with every node renamed, so its names are no longer Rockpool's."""
    import nir

    name = lambda n: n if n in ("input", "output") else n + suffix  # noqa: E731
    return nir.NIRGraph({name(k): v for k, v in graph.nodes.items()}, [(name(a), name(b)) for a, b in graph.edges], type_check=False)


@needs_rockpool
@pytest.mark.parametrize("neuron", ["cuba", "lif"])
def test_rockpool_export_imports_with_its_dt_and_spikes_like_rockpool(neuron, rng, tmp_path):
    """Issue 12: Rockpool's ``to_nir`` writes r = tau exp(-dt/tau)/dt, w_in = 1, no dt and a
    [1, 1, N] Output. snnmap reads Rockpool's dt back from r and its dynamics, i = beta (i + x),
    v = alpha v + i (``LIFTorch``) or v = alpha v + x (``LIFNeuronTorch``), and the imported
    network spikes as Rockpool's evolve does, count for count. Read under NIR's equations (the
    same graph under other node names) it does not."""
    import nir

    net = rockpool_stack(neuron)
    exported = to_nir(net, torch.zeros(1, 1, 8))
    hidden, out = (n for n, node in exported.nodes.items() if isinstance(node, (nir.CubaLIF, nir.LIF)))
    assert list(exported.nodes["output"].output_type["output"]) == [1, 1, 3]
    nir.write(tmp_path / "rockpool.nir", exported)
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # no "records no time step": the dt comes from r
        graph = read_nir(tmp_path / "rockpool.nir")
    assert (graph.metadata["dt"], graph.metadata["discretisation"]) == (1e-3, "exact")
    lif = graph.nodes[hidden]
    np.testing.assert_allclose(lif.alpha, np.exp(-1 / 20), rtol=1e-6)
    np.testing.assert_allclose(lif.gain, np.exp(-1 / 5) if neuron == "cuba" else 1.0, rtol=1e-6)
    x = (rng.random((50, 2, 8)) < 0.3).astype(np.float32) * 2
    theirs, margin = rockpool_spikes(net, x)
    assert margin > 1e-4
    ours = float_spikes(graph, x)
    assert theirs[hidden].max() > 1 and theirs[out].sum() > 0  # multi-spike steps in the hidden layer, output spikes
    for name in (hidden, out):
        np.testing.assert_array_equal(ours[name], theirs[name], err_msg=f"spike counts of {name}")
    as_nir = from_nir(rename(exported, "_net"), dt=1e-3, discretisation="exact")
    assert not np.array_equal(float_spikes(as_nir, x)[hidden + "_net"], theirs[hidden])


@needs_rockpool
def test_rockpool_exp_syn_imports_as_a_readout_that_filters_as_rockpool(rng):
    """``ExpSynTorch`` (i = beta (i + x)) exports as an LI and imports as a readout with alpha =
    gain = beta; its membrane is Rockpool's synaptic current, step for step."""
    torch.manual_seed(0)
    net = Sequential(LinearTorch((8, 3), has_bias=False), ExpSynTorch(3, tau=0.01, dt=1e-3))
    graph = from_nir(to_nir(net, torch.zeros(1, 1, 8)))
    readout = graph.nodes["1_ExpSynTorch"]
    np.testing.assert_allclose((readout.alpha, readout.gain), (np.exp(-0.1), np.exp(-0.1)), rtol=1e-6)
    x = (rng.random((50, 2, 8)) < 0.3).astype(np.float32)
    with torch.no_grad():
        theirs = net(torch.from_numpy(np.ascontiguousarray(x.transpose(1, 0, 2))))[0].numpy().transpose(1, 0, 2)
    assert np.abs(theirs).max() > 1
    np.testing.assert_allclose(run_graph(graph, {"input": x}).outputs["output"], theirs, rtol=1e-5, atol=1e-5)


@needs_rockpool
@pytest.mark.parametrize("change", ["names", "r"])
def test_only_rockpools_own_parametrisation_is_read_as_rockpool(change):
    """A graph is Rockpool's only when its neuron nodes have Rockpool's names and every r gives
    one dt; otherwise it is read under NIR's equations and records no time step."""
    import nir

    exported = to_nir(rockpool_stack("cuba"), torch.zeros(1, 1, 8))
    if change == "names":
        exported = rename(exported, "_net")
    else:
        node = exported.nodes["3_LIFTorch"]
        exported.nodes["3_LIFTorch"] = nir.CubaLIF(node.tau_syn, node.tau_mem, node.r * 2, node.v_leak, node.v_threshold)
    with pytest.warns(UserWarning, match="records no time step; assuming dt=0.0001 s"):
        from_nir(exported)


def load_benchmark():
    spec = importlib.util.spec_from_file_location("rockpool_xylo", BENCHMARK)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


@needs_rockpool
def test_rockpool_trained_network_verifies_bit_exactly_against_xylosim(tmp_path):
    """Issue 9: a Rockpool-trained LinearTorch/LIFTorch network, exported by Rockpool's
    ``to_nir``, compiles onto xylo-audio2 and XyloSim agrees with snnmap's simulator on every
    step's spikes and the final membranes and currents, with spikes in both layers."""
    pytest.importorskip("xylosim.v2", reason="xylosim is not installed: pip install 'snnmap[xylo]'")
    benchmark = load_benchmark()
    net = benchmark.train(hidden=16, epochs=8, steps=50, log=lambda line: None)
    compiled, verdict = benchmark.onto_xylo(net, tmp_path, steps=50, batch=2)
    assert verdict.exact, verdict.line()
    assert verdict.against == "xylosim" and verdict.steps == 50 and verdict.batch == 2
    trace = simulate(compiled.program, {"input": np.random.default_rng(1).integers(0, 3, (50, 2, 16)).astype(np.float32)})
    assert all(trace.spikes[p.name].sum() > 0 for p in compiled.program.populations), "a layer never fires: the check would be vacuous"
