"""NIR graphs made by real frameworks import, compile bit-exactly and spike as their sources do.

The frameworks fire on ``v > threshold`` (snnTorch, Norse) where snnmap fires on ``v >=``:
the networks here use random real-valued weights, and the snnTorch test checks that no
membrane lands exactly on a threshold, the one case where the two would differ. snnTorch
Leaky layers use reset "zero": NIR has no subtractive reset (snnTorch exports "subtract"
as a reset to 0 all the same). Rockpool's exports are checked in ``tests/test_rockpool.py``.
"""

from itertools import pairwise

import nir
import numpy as np
import pytest
import snntorch as snn
import torch
from snntorch import utils as snn_utils
from snntorch.export_nir import export_to_nir
from snntorch.import_nir import import_from_nir

from snnmap.cli import main
from snnmap.compilers.pipeline import compile_graph
from snnmap.frontends.nir import from_nir, read_nir
from snnmap.frontends.nir_export import to_nir
from snnmap.hw_models import load_target
from snnmap.interpreter import run_graph
from snnmap.ir import nodes as ir
from snnmap.ir.graph import Edge, Graph
from snnmap.reference import run_reference
from snnmap.sim import simulate

T = 30
pytestmark = pytest.mark.filterwarnings("ignore:nirtorch.extract_nir_graph is being deprecated:DeprecationWarning")


def leaky(shape, beta: float, threshold: float = 1.0, **kwargs):
    """snnTorch 1.0 exports only per-neuron parameters (NIR's type check rejects scalar ones)."""
    return snn.Leaky(beta=torch.full(shape, beta), threshold=torch.full(shape, threshold), init_hidden=True, reset_mechanism="zero", **kwargs)


def snntorch_conv_net():
    torch.manual_seed(0)
    net = torch.nn.Sequential(
        torch.nn.Conv2d(2, 4, 3, padding=1), leaky((4, 8, 8), 0.8),
        torch.nn.AvgPool2d((2, 2), (2, 2)), leaky((4, 4, 4), 0.7, 0.9),
        torch.nn.Flatten(), torch.nn.Linear(64, 10), leaky((10,), 0.9, output=True))
    with torch.no_grad():
        net[0].weight *= 3
        net[5].weight *= 4
    return net


def spikes(rng, batch: int, shape=(2, 8, 8), rate: float = 0.3) -> np.ndarray:
    return (rng.random((T, batch, *shape)) < rate).astype(np.float32)


def assert_bit_exact(graph, calibration, inputs):
    compiled = compile_graph(graph, load_target("generic-core"), calibration)
    trace, ref = simulate(compiled.program, inputs), run_reference(compiled.qgraph, inputs)
    assert sum(s.sum() for s in ref.spikes.values()) > 0
    for name in ref.spikes:
        np.testing.assert_array_equal(trace.spikes[name], ref.spikes[name], err_msg=name)
        np.testing.assert_array_equal(trace.membrane[name], ref.membrane[name], err_msg=name)


@pytest.fixture(scope="module")
def snntorch_file(tmp_path_factory):
    net = snntorch_conv_net()
    path = tmp_path_factory.mktemp("snntorch") / "csnn.nir"
    nir.write(str(path), export_to_nir(net, torch.zeros(1, 2, 8, 8), ignore_dims=[0]))
    return net, path


def test_snntorch_conv_snn_spikes_like_snntorch(snntorch_file, rng):
    net, path = snntorch_file
    graph = read_nir(path)
    x = spikes(rng, 3)
    theirs, margin = snntorch_spikes(net, x)
    assert margin > 0, "a membrane hits its threshold exactly"
    ours = run_graph(graph, {"input": x}, record=list(theirs)).recorded
    for name, spiked in theirs.items():
        assert spiked.sum() > 0
        np.testing.assert_array_equal(ours[name], spiked, err_msg=f"spikes of layer {name}")
    assert graph.nodes["1"].alpha == np.float32(0.8) and graph.nodes["1"].gain == 1 and graph.nodes["1"].gain_mode == "1"


def test_snntorch_conv_snn_compiles_and_verifies_bit_exactly(snntorch_file, rng):
    _, path = snntorch_file
    assert_bit_exact(read_nir(path), {"input": spikes(rng, 2)}, {"input": spikes(rng, 2)})


def test_snntorch_file_through_compile_and_verify_cli(snntorch_file, tmp_path, rng, capsys):
    _, path = snntorch_file
    frames = tmp_path / "frames.npz"
    np.savez(frames, input=(rng.random((50, 2, 2, 8, 8)) < 0.3).astype(np.float32))
    out = tmp_path / "out"
    assert main(["compile", str(path), "--target", "generic-core", "--input", str(frames), "-o", str(out)]) == 0
    assert main(["verify", str(out), "--input", str(frames)]) == 0
    assert "bit-exact: yes" in capsys.readouterr().out


def snntorch_pooled_net(order: str):
    """snnTorch's commonest conv SNNs with an average pool on a linear path: "spikes" pools a
    Leaky's spikes into the Linear (Conv2d -> Leaky -> AvgPool2d -> Flatten -> Linear -> Leaky),
    "currents" pools the conv's currents (the tutorial order Conv2d -> AvgPool2d -> Leaky)."""
    torch.manual_seed(6)
    conv, pool = torch.nn.Conv2d(2, 4, 3, padding=1), torch.nn.AvgPool2d(2)
    middle = [leaky((4, 8, 8), 0.8), pool] if order == "spikes" else [pool, leaky((4, 4, 4), 0.8)]
    net = torch.nn.Sequential(conv, *middle, torch.nn.Flatten(), torch.nn.Linear(64, 10), leaky((10,), 0.9, output=True))
    with torch.no_grad():
        conv.weight *= 3
        net[4].weight *= 4
    return net


def snntorch_spikes(net, x: np.ndarray) -> tuple[dict[str, np.ndarray], float]:
    """Every Leaky's spikes over ``x`` [T, B, ...] by snnTorch itself, keyed by layer index, and
    the closest any membrane came to its threshold."""
    layers = {str(i): m for i, m in enumerate(net) if isinstance(m, snn.Leaky)}
    recorded = {name: [] for name in layers}
    for name, layer in layers.items():
        layer.register_forward_hook(lambda m, args, out, name=name: recorded[name].append(out[0] if isinstance(out, tuple) else out))
    snn_utils.reset(net)
    margin = np.inf
    with torch.no_grad():
        for t in range(x.shape[0]):
            net(torch.from_numpy(x[t]))
            margin = min([margin, *(float((layer.mem - layer.threshold).abs().min()) for layer in layers.values())])
    return {name: torch.stack(v).numpy() for name, v in recorded.items()}, margin


@pytest.mark.parametrize("order", ["spikes", "currents"])
def test_snntorch_pools_on_a_linear_path_fold_spike_like_snntorch_and_compile_bit_exactly(order, tmp_path, rng, capsys, one_torch_thread):
    """Issue 12: the average pool folds into the Linear after it or the conv before it; the
    float network spikes as snnTorch's before and after the fold (no membrane comes within
    1e-5 of a threshold, so float rounding cannot flip a spike) and compiles bit-exactly."""
    net = snntorch_pooled_net(order)
    nir.write(str(tmp_path / "net.nir"), export_to_nir(net, torch.zeros(1, 2, 8, 8), ignore_dims=[0]))
    graph = read_nir(tmp_path / "net.nir")
    x = spikes(rng, 3)
    theirs, margin = snntorch_spikes(net, x)
    assert margin > 1e-5
    compiled = compile_graph(graph, load_target("generic-core"), {"input": spikes(rng, 2)})
    folded = compiled.folded
    assert [n for n, node in folded.nodes.items() if isinstance(node, ir.AvgPool2d)] == [] and {"0", "4"} <= set(folded.nodes)
    for g in (graph, folded):
        ours = run_graph(g, {"input": x}, record=list(theirs)).recorded
        for name, spiked in theirs.items():
            assert spiked.sum() > 0
            np.testing.assert_array_equal(ours[name], spiked, err_msg=f"spikes of layer {name}")
    fresh = {"input": spikes(rng, 2)}
    trace, ref = simulate(compiled.program, fresh), run_reference(compiled.qgraph, fresh)
    for name in ref.spikes:
        assert ref.spikes[name].any()
        np.testing.assert_array_equal(trace.spikes[name], ref.spikes[name], err_msg=name)
        np.testing.assert_array_equal(trace.membrane[name], ref.membrane[name], err_msg=name)
    frames = tmp_path / "frames.npz"
    np.savez(frames, input=(rng.random((50, 2, 2, 8, 8)) < 0.3).astype(np.float32))
    assert main(["compile", str(tmp_path / "net.nir"), "--target", "generic-core", "--input", str(frames), "-o", str(tmp_path / "out")]) == 0
    assert main(["verify", str(tmp_path / "out"), "--input", str(frames)]) == 0
    assert "bit-exact: yes" in capsys.readouterr().out


def test_snntorch_synaptic_without_current_memory_is_a_lif(tmp_path, rng):
    """Synaptic(alpha=0) exports as a CubaLIF with tau_syn = dt, which NIR defines as the Leaky
    it is compared with here (snnTorch's own Synaptic "zero" reset also drops the input of the
    step after a spike, which its NIR export cannot express)."""
    torch.manual_seed(1)
    synaptic = snn.Synaptic(alpha=torch.zeros(5), beta=torch.full((5,), 0.8), threshold=torch.ones(5), init_hidden=True, reset_mechanism="zero")
    net = torch.nn.Sequential(torch.nn.Linear(6, 5), synaptic, torch.nn.Linear(5, 3), leaky((3,), 0.6, output=True))
    twin = torch.nn.Sequential(net[0], leaky((5,), 0.8), net[2], net[3])
    with torch.no_grad():
        net[0].weight *= 4
        net[2].weight *= 6
    nir.write(str(tmp_path / "syn.nir"), export_to_nir(net, torch.zeros(1, 6), ignore_dims=[0]))
    graph = read_nir(tmp_path / "syn.nir")
    assert graph.nodes["1"].alpha == np.float32(0.8) and graph.nodes["1"].gain == 1
    x = rng.random((T, 2, 6)).astype(np.float32)
    snn_utils.reset(twin)
    with torch.no_grad():
        theirs = torch.stack([twin(torch.from_numpy(x[t]))[0] for t in range(T)]).numpy()
    assert theirs.sum() > 0
    np.testing.assert_array_equal(run_graph(graph, {"input": x}).outputs["output"], theirs)


def test_snntorch_synaptic_with_current_memory_is_a_cuba_lif_and_compiles_bit_exactly(tmp_path, rng):
    """Synaptic(alpha=0.7, beta=0.8) exports as a CubaLIF whose current decays by alpha; it
    imports as snnTorch's syn = alpha*syn + x, mem = beta*mem + syn (unit gain) and runs
    bit-exactly on generic-core's CUBA neurons."""
    torch.manual_seed(2)
    synaptic = snn.Synaptic(alpha=torch.full((5,), 0.7), beta=torch.full((5,), 0.8), threshold=torch.ones(5), init_hidden=True,
                            reset_mechanism="zero")
    net = torch.nn.Sequential(torch.nn.Linear(6, 5), synaptic, torch.nn.Linear(5, 3), leaky((3,), 0.6, output=True))
    with torch.no_grad():
        net[0].weight *= 2
        net[2].weight *= 6
    nir.write(str(tmp_path / "cuba.nir"), export_to_nir(net, torch.zeros(1, 6), ignore_dims=[0]))
    graph = read_nir(tmp_path / "cuba.nir")
    node = graph.nodes["1"]
    assert (node.alpha_syn, node.alpha, node.gain) == (np.float32(0.7), np.float32(0.8), 1)
    x = rng.random((T, 2, 6)).astype(np.float32)
    assert run_graph(graph, {"input": x}).outputs["output"].any()
    assert_bit_exact(graph, {"input": x}, {"input": rng.random((T, 3, 6)).astype(np.float32)})


def test_snntorch_recurrent_leaky_imports_its_cycle_as_a_delay_and_compiles_bit_exactly(tmp_path, rng):
    """RLeaky's cycle lif -> w_rec -> lif becomes a recurrent edge into the LIF: the LIF
    reads W_rec s[k-1]. Checked against that recurrence written out (snnTorch's own RLeaky
    "zero" reset also zeroes the input of the step after a spike, which NIR cannot express)."""
    torch.manual_seed(3)
    rleaky = snn.RLeaky(beta=torch.full((5,), 0.8), threshold=torch.ones(5), linear_features=5, init_hidden=True, reset_mechanism="zero")
    net = torch.nn.Sequential(torch.nn.Linear(6, 5), rleaky)
    with torch.no_grad():
        net[0].weight *= 3
        rleaky.recurrent.weight *= 2
    nir.write(str(tmp_path / "rec.nir"), export_to_nir(net, torch.zeros(1, 6), ignore_dims=[0]))
    graph = read_nir(tmp_path / "rec.nir")
    assert [(e.src, e.dst) for e in graph.edges if e.delay] == [("1.w_rec", "1.lif")]
    x = rng.random((T, 2, 6)).astype(np.float32)
    fc, rec = (m.weight.detach().numpy().astype(np.float64) for m in (net[0], rleaky.recurrent))
    bias = net[0].bias.detach().numpy() + rleaky.recurrent.bias.detach().numpy()
    v, s, expected = np.zeros((2, 5)), np.zeros((2, 5)), []
    for t in range(T):
        v = 0.8 * v + x[t] @ fc.T + s @ rec.T + bias
        s = (v >= 1.0).astype(np.float64)
        v, expected = v * (1 - s), [*expected, s]
    ours = run_graph(graph, {"input": x}).outputs["output"]
    assert 0 < ours.mean() < 1
    np.testing.assert_array_equal(ours, np.array(expected, np.float32))
    assert_bit_exact(graph, {"input": x}, {"input": rng.random((T, 3, 6)).astype(np.float32)})


def test_snnmap_export_runs_in_snntorch(rng):
    """The other direction: snnTorch's importer runs snnmap's export and spikes as snnmap does."""
    f = lambda v: np.asarray(v, np.float32)  # noqa: E731
    lif = lambda alpha, threshold=1.0: ir.LIF(f(alpha), f(1.0), f(threshold), gain_mode="1")  # noqa: E731
    nodes = {"x": ir.Input((2, 8, 8)), "conv": ir.Conv2d(f(rng.standard_normal((4, 2, 3, 3)) * 0.8), f(rng.standard_normal(4) * 0.1), 1, 1),
             "l1": lif(0.8), "pool": ir.AvgPool2d(2), "l2": lif(0.6, 0.45), "output": ir.Output()}
    order = list(nodes)
    graph = Graph(nodes, [Edge(a, b) for a, b in pairwise(order)])
    net = import_from_nir(to_nir(graph))
    x = spikes(rng, 3)
    with torch.no_grad():
        theirs = torch.stack([net(torch.from_numpy(x[t]))[0] for t in range(T)]).numpy()
    assert theirs.sum() > 0
    np.testing.assert_array_equal(run_graph(graph, {"x": x}).outputs["output"], theirs)


def test_norse_conv_snn_spikes_like_norse_and_compiles(rng):
    """Norse 1.1 writes LIFBox tau as dt / tau_mem_inv (dt times the time constant), so its
    alpha = 1 - dt*tau_mem_inv comes back with snnmap's dt = dt_norse**2."""
    norse = pytest.importorskip("norse.torch")
    torch.manual_seed(2)
    params = lambda inv, th: norse.LIFBoxParameters(tau_mem_inv=torch.tensor(inv), v_th=torch.tensor(th))  # noqa: E731
    net = norse.SequentialState(torch.nn.Conv2d(1, 4, 3, padding=1), norse.LIFBoxCell(params(200.0, 0.3)),
                                torch.nn.Conv2d(4, 3, 3, stride=2), norse.LIFBoxCell(params(100.0, 0.2)))
    with torch.no_grad():
        net[0].weight *= 8
        net[2].weight *= 6
    graph = from_nir(norse.to_nir(net, torch.zeros(1, 1, 8, 8), dt=1e-3), dt=1e-3 ** 2)
    assert graph.nodes["input"].shape == (1, 8, 8) and graph.nodes["1"].alpha == np.float32(0.8)
    x = spikes(rng, 2, (1, 8, 8), 0.4)
    state, theirs = None, []
    with torch.no_grad():
        for t in range(T):
            z, state = net(torch.from_numpy(x[t]), state)
            theirs.append(z)
    theirs = torch.stack(theirs).numpy()
    assert theirs.sum() > 50
    np.testing.assert_array_equal(run_graph(graph, {"input": x}).outputs["output"], theirs)
    assert_bit_exact(graph, {"input": x}, {"input": spikes(rng, 1, (1, 8, 8), 0.4)})


def test_sinabs_iaf_and_lif_spike_like_sinabs(rng):
    """sinabs counts tau in steps with alpha = exp(-1/tau) and IF as v += r*I: dt = 1, exact.

    sinabs pins nir<=1.0.4, which snnTorch 1.0 cannot write with; this runs where sinabs is
    installed beside nir 1.0.8 with ``pip install --no-deps sinabs``."""
    sl = pytest.importorskip("sinabs.layers")
    from sinabs.activation import MembraneReset, SingleSpike
    from sinabs.nir import to_nir as sinabs_to_nir

    torch.manual_seed(1)
    kw = {"spike_fn": SingleSpike, "reset_fn": MembraneReset(), "batch_size": 1}
    net = torch.nn.Sequential(
        torch.nn.Conv2d(2, 4, 3, padding=1), sl.IAFSqueeze(spike_threshold=torch.tensor(1.0), **kw),
        sl.SumPool2d(2), sl.LIFSqueeze(tau_mem=torch.tensor(5.0), spike_threshold=torch.tensor(0.8), norm_input=True, **kw),
        torch.nn.Flatten(), torch.nn.Linear(64, 6), sl.IAFSqueeze(spike_threshold=torch.tensor(1.0), **kw))
    with torch.no_grad():
        net[0].weight *= 2
        net[5].weight *= 4
    graph = from_nir(sinabs_to_nir(net, torch.zeros(1, 2, 8, 8)), dt=1.0, discretisation="exact")
    for layer in net:
        if hasattr(layer, "reset_states"):
            layer.reset_states()
    x = spikes(rng, 1)
    with torch.no_grad():
        theirs = net(torch.from_numpy(x[:, 0])).numpy()
    assert theirs.sum() > 10
    np.testing.assert_array_equal(run_graph(graph, {"input": x}).outputs["output"][:, 0], theirs)


LAVA_DL_MISSING = ("lava-dl cannot be installed on Python 3.11: its releases (0.4.0, 0.5.0, 0.6.0) require Python < 3.11, "
                   "and 0.6.0 also lava-nc 0.10.0, numpy < 2 and torch < 2.4; nor does 0.6.0 export NIR (it writes netx HDF5)")


def test_lava_dl_export():
    """Lava-DL is on NIR's list of writers, but no release installs beside snnmap's Python 3.11
    and torch 2.13, and the last one has no NIR export: the skip says so under ``-ra``."""
    lava_dl = pytest.importorskip("lava.lib.dl", reason=LAVA_DL_MISSING)
    pytest.skip(f"lava-dl is importable here ({lava_dl.__file__}), but 0.6.0, the release last checked, writes netx HDF5, not NIR")
