"""NIR import and export: the round trip, the mapping maths, real-file shapes, and every bad file."""

import json
import warnings
from itertools import pairwise

import h5py
import nir
import numpy as np
import pytest
import torch
import torch.nn.functional as F

from snnmap.cli import main
from snnmap.frontends import from_torch
from snnmap.frontends.nir import NIRError, alpha_of, from_nir, read_nir, tau_of
from snnmap.frontends.nir_export import to_nir, write_nir
from snnmap.interpreter import run_graph
from snnmap.ir import nodes as ir
from snnmap.ir.graph import Edge, Graph
from snnmap.models import build_model

f32 = lambda v: np.asarray(v, np.float32)  # noqa: E731


def write_raw(path, nodes: dict, edges: list, version: str = "1.0.8", metadata: dict | None = None):
    """A NIR file laid out as nir.write lays it out, without nir's checks (to write odd and bad files)."""

    def fill(group, values: dict):
        for key, value in values.items():
            if isinstance(value, dict):
                fill(group.create_group(key), value)
            elif isinstance(value, str) or key == "edges":
                data = np.array(value, dtype=object).reshape(-1, 2) if key == "edges" else value
                group.create_dataset(key, data=data, dtype=h5py.string_dtype())
            else:
                group.create_dataset(key, data=np.asarray(value))

    with h5py.File(path, "w") as f:
        f.create_dataset("version", data=version, dtype=h5py.string_dtype())
        fill(f.create_group("node"), {"type": "NIRGraph", "nodes": nodes, "edges": edges, "metadata": metadata or {}})
    return path


def lif(shape, tau=1e-3, r=None, threshold=1.0, **extra) -> dict:
    """A NIR LIF with alpha = 0.9 at dt = 1e-4 and unit gain (r = tau/dt), as snnTorch writes it."""
    r = tau / 1e-4 if r is None else r
    full = lambda v: np.full(shape, v, np.float32)  # noqa: E731
    return {"type": "LIF", "tau": full(tau), "r": full(r), "v_leak": full(0.0), "v_threshold": full(threshold), "v_reset": full(0.0), **extra}


def mlp(rng, n_in=6, n_out=4, neuron: dict | None = None) -> tuple[dict, list]:
    nodes = {"input": {"type": "Input", "shape": np.array([n_in])},
             "fc": {"type": "Affine", "weight": rng.standard_normal((n_out, n_in)).astype(np.float32), "bias": np.zeros(n_out, np.float32)},
             "lif": neuron if neuron is not None else lif((n_out,)), "output": {"type": "Output", "shape": np.array([n_out])}}
    return nodes, [("input", "fc"), ("fc", "lif"), ("lif", "output")]


@pytest.fixture(scope="module")
def lidar_graph():
    return from_torch(build_model("lidar-snn", seed=0))


# --- snnmap -> NIR -> snnmap ------------------------------------------------------------------

@pytest.mark.parametrize("discretisation", ["euler", "exact"])
def test_lidar_snn_round_trip_is_the_identity(lidar_graph, tmp_path, discretisation):
    path = tmp_path / "lidar.nir"
    write_nir(lidar_graph, path, discretisation=discretisation)
    assert read_nir(path) == lidar_graph
    assert nir.read(str(path)) is not None  # NIR's own reader, type checking on, accepts the file


def _variants():
    rng = np.random.default_rng(5)
    w = lambda *shape: rng.standard_normal(shape).astype(np.float32)  # noqa: E731
    lif = lambda alpha=0.7, gain=1.0, threshold=1.0, **kw: ir.LIF(f32(alpha), f32(gain), f32(threshold), **kw)  # noqa: E731
    chain = lambda nodes: Graph(nodes, [Edge(a, b) for a, b in pairwise(list(nodes))])  # noqa: E731
    yield "max pool on an input, avg pool, grouped conv", chain({
        "x": ir.Input((4, 8, 8)), "mp": ir.MaxPool2d(2), "conv": ir.Conv2d(w(4, 2, 3, 3), None, 1, 1, groups=2), "l1": lif(gain_mode="1"),
        "avg": ir.AvgPool2d(2, padding=1), "l2": lif(0.0, 1.0, 0.5, v_reset=f32(-0.25)), "flat": ir.Flatten(), "fc": ir.Linear(w(3, 36)),
        "l3": lif(1.0, 0.25, np.linspace(0.5, 1, 3)), "output": ir.Output()})
    nodes = {"x": ir.Input((1, 6, 6)), "c1": ir.Conv2d(w(2, 1, 3, 3), w(2), 1, 1), "l1": lif(0.5, 0.5, gain_mode="1-alpha"),
             "c2": ir.Conv2d(w(3, 1, 1, 1), w(3)), "l2": lif(), "cat": ir.Concat(), "sum": ir.SumPool2d(3, 1, 1), "l3": lif(0.9, 0.1),
             "c3": ir.Conv2d(w(2, 5, 2, 2), w(2), 2), "l4": lif(0.2, rng.random((2, 3, 3))), "output": ir.Output()}
    edges = [Edge("x", "c1"), Edge("c1", "l1"), Edge("x", "c2"), Edge("c2", "l2"), Edge("l1", "sum"), Edge("sum", "l3"),
             Edge("l3", "cat", 0), Edge("l2", "cat", 1)]
    yield "channel concat into a conv, sum pool", Graph(nodes, edges + [Edge("cat", "c3"), Edge("c3", "l4"), Edge("l4", "output")])
    nodes = {"x": ir.Input((5,)), "fc": ir.Linear(w(4, 5), w(4)), "l1": lif(0.8, 1.0, alpha_syn=f32(0.6)), "rec": ir.Linear(w(4, 4), w(4)),
             "l2": lif(0.5, 1.0), "fc2": ir.Linear(w(3, 4)), "l3": lif(0.9, 0.5, alpha_syn=rng.random(3).astype(np.float32)), "output": ir.Output()}
    edges = [Edge("x", "fc"), Edge("fc", "l1"), Edge("l1", "rec"), Edge("rec", "l1", delay=1), Edge("l1", "fc2"), Edge("fc2", "l3"),
             Edge("l3", "output")]
    yield "recurrent CUBA layer, per-neuron current decay", Graph({k: v for k, v in nodes.items() if k != "l2"}, edges)


@pytest.mark.parametrize("label, graph", list(_variants()), ids=lambda v: v if isinstance(v, str) else "")
def test_round_trip_of_other_graphs(label, graph, tmp_path):
    graph.shapes()
    write_nir(graph, tmp_path / "g.nir")
    assert read_nir(tmp_path / "g.nir") == graph


def test_round_trip_keeps_gain_mode_and_if_neurons(tmp_path):
    graph = from_torch(build_model("lidar-snn", seed=1, alpha=1.0, gain="1"))
    exported = to_nir(graph, dt=1e-3)
    assert type(exported.nodes["conv1_lif"]).__name__ == "IF" and np.all(exported.nodes["conv1_lif"].r == 1e3)
    write_nir(graph, tmp_path / "if.nir", dt=1e-3)
    assert read_nir(tmp_path / "if.nir") == graph


def test_export_broadcasts_parameters_sets_conv_shapes_and_splits_concat(lidar_graph):
    exported = to_nir(lidar_graph)
    shapes = lidar_graph.shapes()
    lif1 = exported.nodes["conv1_lif"]
    assert type(lif1).__name__ == "LIF" and all(getattr(lif1, f).shape == (8, 59, 59) for f in ("tau", "r", "v_leak", "v_threshold"))
    np.testing.assert_allclose(lif1.tau, 1e-4 / 0.4, rtol=1e-6)
    np.testing.assert_allclose(lif1.r, 1.0, rtol=1e-6)  # gain "1-alpha" is r = 1
    assert tuple(exported.nodes["conv2"].input_shape) == shapes["pool1"][1:]
    assert list(exported.nodes["lidar"].input_type["input"]) == [1, 59, 59]
    pool, gate = exported.nodes["pool1"], exported.nodes["pool1.max"]
    assert type(pool).__name__ == "SumPool2d" and np.all(gate.tau == 1e-4) and np.all(gate.v_threshold == 0.5)
    assert ("pool1", "pool1.max") in exported.edges and ("pool1.max", "conv2") in exported.edges
    fc4 = [exported.nodes[f"fc4.{p}"] for p in (0, 1)]
    assert [type(n).__name__ for n in fc4] == ["Affine", "Linear"] and [n.weight.shape[1] for n in fc4] == [128, 32]
    assert {("fc1_lif", "fc4.0"), ("fc3_lif", "fc4.1"), ("fc4.0", "fc4_lif"), ("fc4.1", "fc4_lif")} <= set(exported.edges)
    record = json.loads(exported.metadata["snnmap"])
    assert record["dt"] == 1e-4 and record["metadata"]["alpha"] == 0.6 and record["maxpools"] == ["pool1", "pool2", "pool3"]
    assert not any(getattr(n, "metadata", None) for n in exported.nodes.values())


def test_reading_with_another_dt_than_exported_warns_and_rescales(lidar_graph, tmp_path):
    write_nir(lidar_graph, tmp_path / "m.nir", dt=1e-3)
    with pytest.warns(UserWarning, match="dt=0.001"):
        graph = read_nir(tmp_path / "m.nir", dt=1e-4)
    assert graph.nodes["conv1_lif"].alpha == f32(1 - 0.1 * 0.4) and graph.metadata["frontend"] == "nir"


def test_discretisation_maths():
    assert alpha_of(1e-3, 1e-4, "euler") == pytest.approx(0.9) and alpha_of(1e-3, 1e-4, "exact") == pytest.approx(np.exp(-0.1))
    for method in ("euler", "exact"):
        assert alpha_of(tau_of(0.37, 1e-4, method), 1e-4, method) == pytest.approx(0.37, rel=1e-12)
    assert alpha_of(tau_of(0.0, 1e-4, "exact"), 1e-4, "exact") == 0.0


@pytest.mark.parametrize("discretisation", ["euler", "exact"])
def test_max_pool_pattern_equals_max_pooling_on_spikes(rng, discretisation):
    """SumPool2d -> LIF(tau=dt, r=1, v_threshold=0.5, v_reset=0) under either discretisation is MaxPool2d on spikes."""
    alpha = f32(alpha_of(1e-4, 1e-4, discretisation))
    gate = ir.LIF(alpha=alpha, gain=f32(1 - alpha), v_threshold=f32(0.5))
    base = {"x": ir.Input((2, 6, 6))}
    pattern = Graph({**base, "p": ir.SumPool2d(2), "g": gate, "output": ir.Output()}, [Edge("x", "p"), Edge("p", "g"), Edge("g", "output")])
    maxpool = Graph({**base, "p": ir.MaxPool2d(2), "output": ir.Output()}, [Edge("x", "p"), Edge("p", "output")])
    spikes = (rng.random((30, 3, 2, 6, 6)) < 0.2).astype(np.float32)
    np.testing.assert_array_equal(run_graph(pattern, {"x": spikes}).outputs["output"], run_graph(maxpool, {"x": spikes}).outputs["output"])


@pytest.mark.parametrize("graph, message", [
    (from_torch(build_model("lidar-cnn", seed=0)), "not spiking"),
    (Graph({"a": ir.Input((3,)), "b": ir.Input((2,)), "cat": ir.Concat(), "l": ir.LIF(f32(0.5), f32(1), f32(1)), "output": ir.Output()},
           [Edge("a", "cat", 0), Edge("b", "cat", 1), Edge("cat", "l"), Edge("l", "output")]), "no concatenation"),
    (Graph({"a": ir.Input((3,)), "fc": ir.Linear(np.eye(3, dtype=np.float32)), "l": ir.LIF(f32(1.0), f32(1), f32(1), alpha_syn=f32(0.5)),
            "output": ir.Output()}, [Edge("a", "fc"), Edge("fc", "l"), Edge("l", "output")]), "synaptic current needs alpha < 1"),
])
def test_export_refuses_what_nir_cannot_hold(graph, message):
    with pytest.raises(NIRError, match=message):
        to_nir(graph)


# --- NIR -> snnmap: the shapes real files carry -----------------------------------------------

def test_scalar_and_per_neuron_parameters_and_missing_v_reset(tmp_path, rng):
    nodes, edges = mlp(rng)
    per_neuron = read_nir(write_raw(tmp_path / "a.nir", nodes, edges))
    scalar = {k: np.float32(v[0]) for k, v in lif((4,)).items() if k != "type" and k != "v_reset"}
    nodes["lif"] = {"type": "LIF", **scalar}
    compact = read_nir(write_raw(tmp_path / "b.nir", nodes, edges))
    assert dict(per_neuron.nodes) == dict(compact.nodes) and per_neuron.edges == compact.edges
    neuron = compact.nodes["lif"]
    assert neuron.alpha == f32(0.9) and neuron.gain == f32(1.0) and neuron.v_reset == 0 and neuron.gain_mode == "1"
    nodes["lif"]["v_threshold"] = np.linspace(0.5, 1.0, 4).astype(np.float32)
    assert read_nir(write_raw(tmp_path / "c.nir", nodes, edges)).nodes["lif"].v_threshold.shape == (4,)


@pytest.mark.parametrize("discretisation", ["euler", "exact"])
def test_v_leak_folds_into_the_bias_and_keeps_nirs_dynamics(tmp_path, rng, discretisation):
    n_in, n, steps, dt, tau = 6, 4, 40, 1e-4, 1e-3
    leak = np.array([0.5, -0.3, 0.0, 0.8], np.float32)
    neuron = lif((n,), r=np.float32(3.0), v_leak=leak)
    nodes, edges = mlp(rng, n_in, n, neuron)
    graph = read_nir(write_raw(tmp_path / "leak.nir", nodes, edges), discretisation=discretisation)
    x = (rng.random((steps, 1, n_in)) < 0.4).astype(np.float32)
    spikes = run_graph(graph, {"input": x}).outputs["output"][:, 0]
    decay = 1 - dt / tau if discretisation == "euler" else np.exp(-dt / tau)
    fc = nodes["fc"]
    v, expected = np.zeros(n), []
    for t in range(steps):  # NIR's LIF, discretised: v relaxes towards v_leak + r I
        v = decay * v + (1 - decay) * (leak + 3.0 * (fc["weight"] @ x[t, 0] + fc["bias"]))
        expected.append(v >= 1.0)
        v = np.where(expected[-1], 0.0, v)
    np.testing.assert_array_equal(spikes, np.array(expected, np.float32))
    assert 0 < spikes.mean() < 1
    bias = graph.nodes["fc"].bias
    np.testing.assert_allclose(bias - fc["bias"], leak / 3.0, rtol=1e-5, atol=1e-7)

    conv_leak = np.broadcast_to(np.array([0.2, 0.0], np.float32)[:, None, None], (2, 3, 3)).copy()
    conv = {"input": {"type": "Input", "shape": np.array([1, 3, 3])},
            "conv": {"type": "Conv2d", "weight": rng.standard_normal((2, 1, 3, 3)).astype(np.float32), "padding": 1, "bias": np.zeros(2, np.float32)},
            "lif": lif((2, 3, 3), v_leak=conv_leak), "output": {"type": "Output", "shape": np.array([2, 3, 3])}}
    conv_edges = [("input", "conv"), ("conv", "lif"), ("lif", "output")]
    folded = read_nir(write_raw(tmp_path / "conv.nir", conv, conv_edges)).nodes["conv"].bias
    np.testing.assert_allclose(folded, [0.02, 0.0], atol=1e-7)  # v_leak / r with r = tau / dt = 10
    conv_leak[0, 1, 1] = 0.5
    with pytest.raises(NIRError, match="'lif'.*varies within a channel"):
        read_nir(write_raw(tmp_path / "conv2.nir", conv, conv_edges))


@pytest.mark.parametrize("discretisation", ["euler", "exact"])
def test_cubalif_with_a_synaptic_current_follows_nirs_dynamics_and_compiles_bit_exactly(tmp_path, rng, discretisation):
    from snnmap.compilers.pipeline import compile_graph
    from snnmap.hw_models import load_target
    from snnmap.reference import run_reference
    from snnmap.sim import simulate

    n_in, n, steps, dt = 6, 4, 40, 1e-4
    tau_syn, tau_mem, r, w_in = 5e-4, 1e-3, 4.0, 1.5
    vec = lambda v: np.full(n, v, np.float32)  # noqa: E731
    cuba = {"type": "CubaLIF", "tau_syn": vec(tau_syn), "tau_mem": vec(tau_mem), "r": vec(r), "v_leak": vec(0.0),
            "v_threshold": vec(1.0), "w_in": vec(w_in)}
    nodes, edges = mlp(rng, n_in, n, cuba)
    graph = read_nir(write_raw(tmp_path / "cuba.nir", nodes, edges), discretisation=discretisation)
    decay = (lambda tau: 1 - dt / tau) if discretisation == "euler" else (lambda tau: np.exp(-dt / tau))
    assert graph.nodes["lif"].alpha_syn == f32(decay(tau_syn)) and graph.nodes["lif"].alpha == f32(decay(tau_mem))
    x = (rng.random((steps, 2, n_in)) < 0.4).astype(np.float32)
    fc = nodes["fc"]
    i, v, expected = np.zeros((2, n)), np.zeros((2, n)), []
    for t in range(steps):  # NIR's CubaLIF, each stage discretised on its own, the current first
        i = decay(tau_syn) * i + (1 - decay(tau_syn)) * w_in * (x[t] @ fc["weight"].T + fc["bias"])
        v = decay(tau_mem) * v + (1 - decay(tau_mem)) * r * i
        expected.append(v >= 1.0)
        v = np.where(expected[-1], 0.0, v)
    spikes = run_graph(graph, {"input": x}).outputs["output"]
    np.testing.assert_array_equal(spikes, np.array(expected, np.float32))
    assert 0 < spikes.mean() < 1

    compiled = compile_graph(graph, load_target("generic-core"), {"input": x})
    assert compiled.qgraph.populations["lif"].current_decay == round(decay(tau_syn) * 4096)
    fresh = {"input": (rng.random((steps, 3, n_in)) < 0.4).astype(np.float32)}
    trace, ref = simulate(compiled.program, fresh), run_reference(compiled.qgraph, fresh)
    assert ref.spikes["lif"].any()
    np.testing.assert_array_equal(trace.spikes["lif"], ref.spikes["lif"])
    np.testing.assert_array_equal(trace.membrane["lif"], ref.membrane["lif"])
    write_nir(graph, tmp_path / "again.nir", discretisation=discretisation)
    back = read_nir(tmp_path / "again.nir", discretisation=discretisation)
    assert back.nodes["lif"] == graph.nodes["lif"] and back.nodes["fc"] == graph.nodes["fc"]


@pytest.mark.parametrize("kind", ["LI", "I", "CubaLI"])
def test_readouts_are_membranes_and_compile_bit_exactly(tmp_path, rng, kind):
    from snnmap.compilers.pipeline import compile_graph
    from snnmap.hw_models import load_target
    from snnmap.reference import run_reference
    from snnmap.sim import simulate
    from snnmap.comparison import compare

    n_in, n, steps, dt = 6, 3, 30, 1e-4
    vec = lambda v: np.full(n, v, np.float32)  # noqa: E731
    params = {"LI": {"tau": vec(1e-3), "r": vec(2.0), "v_leak": vec(0.0)}, "I": {"r": vec(5e3)},
              "CubaLI": {"tau_syn": vec(5e-4), "tau_mem": vec(1e-3), "r": vec(2.0), "v_leak": vec(0.0), "w_in": vec(1.0)}}[kind]
    nodes, edges = mlp(rng, n_in, 5)
    nodes |= {"fc2": {"type": "Affine", "weight": rng.standard_normal((n, 5)).astype(np.float32), "bias": vec(0.1)}, "readout": {"type": kind, **params},
              "output": {"type": "Output", "shape": np.array([n])}}
    edges = [("input", "fc"), ("fc", "lif"), ("lif", "fc2"), ("fc2", "readout"), ("readout", "output")]
    graph = read_nir(write_raw(tmp_path / "ro.nir", nodes, edges))
    assert isinstance(graph.nodes["readout"], ir.LI)
    x = (rng.random((steps, 2, n_in)) < 0.5).astype(np.float32)
    trace = run_graph(graph, {"input": x}, record=["lif"])
    i = v = np.zeros((2, n))
    a_mem = {"LI": 0.9, "I": 1.0, "CubaLI": 0.9}[kind]
    a_syn = 0.8 if kind == "CubaLI" else 0.0
    gain = {"LI": 0.1 * 2.0, "I": dt * 5e3, "CubaLI": 0.1 * 2.0 * 0.2}[kind]
    expected = []
    for t in range(steps):
        i = a_syn * i + trace.recorded["lif"][t] @ nodes["fc2"]["weight"].T + 0.1
        v = a_mem * v + gain * i
        expected.append(v)
    np.testing.assert_allclose(trace.outputs["output"], np.array(expected), rtol=1e-4, atol=1e-5)
    write_nir(graph, tmp_path / "back.nir")
    assert read_nir(tmp_path / "back.nir") == graph

    compiled = compile_graph(graph, load_target("generic-core"), {"input": x})
    assert compiled.qgraph.populations["readout"].kind == "readout"
    fresh = {"input": (rng.random((steps, 3, n_in)) < 0.5).astype(np.float32)}
    sim, ref = simulate(compiled.program, fresh), run_reference(compiled.qgraph, fresh)
    assert compare(sim, ref, list(ref.spikes)).exact and np.abs(ref.readout["readout"]).max() > 100
    assert not ref.spikes["readout"].any()


def test_conv_int_and_tuple_fields_same_valid_padding_and_batch_axes(tmp_path, rng):
    w = rng.standard_normal((3, 2, 3, 3)).astype(np.float32)
    nodes = {
        "input": {"type": "Input", "shape": np.array([1, 2, 8, 8])},  # a batch axis of 1, as nirtorch writes without ignore_dims
        "c1": {"type": "Conv2d", "weight": w, "bias": np.zeros(3, np.float32), "stride": 1, "padding": "same", "dilation": 1, "groups": 1},
        "l1": lif((3, 8, 8)),
        "c2": {"type": "Conv2d", "weight": rng.standard_normal((4, 3, 3, 3)).astype(np.float32),
               "bias": np.ones(4, np.float32), "stride": np.array([2, 2]), "padding": "valid", "dilation": np.array([1, 1]), "groups": 1,
               "input_shape": np.array([8, 8])},
        "l2": lif((4, 3, 3)),
        "pool": {"type": "SumPool2d", "kernel_size": 3, "stride": np.array([3, 3]), "padding": np.array([0, 0])},
        "l3": lif((4, 1, 1)),
        "flat": {"type": "Flatten", "start_dim": 1, "end_dim": -1, "input_type": np.array([1, 4, 1, 1])},
        "fc": {"type": "Linear", "weight": rng.standard_normal((2, 4)).astype(np.float32)},
        "l4": lif((2,)), "output": {"type": "Output", "shape": np.array([1, 2])},
    }
    order = ["input", "c1", "l1", "c2", "l2", "pool", "l3", "flat", "fc", "l4", "output"]
    graph = read_nir(write_raw(tmp_path / "conv.nir", nodes, list(pairwise(order))))
    g = graph.nodes
    assert g["input"].shape == (2, 8, 8) and g["c1"].padding == (1, 1) and g["c1"].bias is None
    assert g["c2"].stride == (2, 2) and g["c2"].padding == (0, 0) and g["pool"].kernel_size == (3, 3)
    assert g["flat"].start_dim == 0 and g["fc"].bias is None and graph.shapes()["output"] == (2,)


def test_flatten_default_start_dim_counts_the_batch_axis_with_a_warning(tmp_path, rng):
    nodes = {"input": {"type": "Input", "shape": np.array([2, 3, 3])}, "flat": {"type": "Flatten"},
             "fc": {"type": "Linear", "weight": rng.standard_normal((4, 18)).astype(np.float32)}, "l": lif((4,)),
             "output": {"type": "Output", "shape": np.array([4])}}
    order = list(nodes)
    with pytest.warns(UserWarning, match="batch-first"):
        graph = read_nir(write_raw(tmp_path / "f.nir", nodes, list(pairwise(order))))
    assert graph.shapes()["flat"] == (18,)


def test_conv1d_is_a_conv2d_of_unit_height(tmp_path, rng):
    w = rng.standard_normal((3, 2, 5)).astype(np.float32) * 0.8
    fc = rng.standard_normal((4, 3 * 16)).astype(np.float32)
    nodes = {"input": {"type": "Input", "shape": np.array([2, 16])},
             "conv": {"type": "Conv1d", "weight": w, "bias": np.full(3, 0.1, np.float32), "stride": 1, "padding": 2, "dilation": 1,
                      "groups": 1, "input_shape": 16},
             "l1": lif((3, 16)), "flat": {"type": "Flatten", "start_dim": 0, "end_dim": -1, "input_type": np.array([3, 16])},
             "fc": {"type": "Linear", "weight": fc}, "l2": lif((4,)), "output": {"type": "Output", "shape": np.array([4])}}
    order = list(nodes)
    graph = read_nir(write_raw(tmp_path / "c1.nir", nodes, list(pairwise(order))))
    assert graph.nodes["input"].shape == (2, 1, 16) and graph.nodes["conv"].weight.shape == (3, 2, 1, 5)
    x = (rng.random((20, 2, 2, 16)) < 0.4).astype(np.float32)
    trace = run_graph(graph, {"input": x[:, :, :, None, :]}, record=["l1"])
    v, spikes = torch.zeros(2, 3, 16), []
    for t in range(20):
        v = np.float32(0.9) * v + F.conv1d(torch.from_numpy(x[t]), torch.from_numpy(w), torch.full((3,), 0.1), padding=2)
        s = (v >= 1).float()
        v, spikes = v * (1 - s), spikes + [s]
    np.testing.assert_array_equal(trace.recorded["l1"][:, :, :, 0], torch.stack(spikes).numpy())


def test_if_threshold_cubalif_scale_fan_in_and_subgraphs(tmp_path, rng):
    n = 4
    vec = lambda v: np.full(n, v, np.float32)  # noqa: E731
    w = lambda: rng.standard_normal((n, n)).astype(np.float32)  # noqa: E731
    inner = {"type": "NIRGraph", "nodes": {"in": {"type": "Input", "shape": np.array([n])}, "fc": {"type": "Linear", "weight": w()},
                                           "th": {"type": "Threshold", "threshold": vec(0.3)}, "out": {"type": "Output", "shape": np.array([n])}},
             "edges": [("in", "fc"), ("fc", "th"), ("th", "out")]}
    nodes = {"input": {"type": "Input", "shape": np.array([n])},
             "a": {"type": "Affine", "weight": w(), "bias": vec(0.1)}, "b": {"type": "Linear", "weight": w()},
             "if": {"type": "IF", "r": vec(2e4), "v_threshold": vec(1.0)},
             "fc": {"type": "Linear", "weight": w()}, "scale": {"type": "Scale", "scale": vec(0.5)},
             "cuba": {"type": "CubaLIF", "tau_syn": vec(1e-4), "tau_mem": vec(5e-4), "r": vec(5.0), "v_leak": vec(0), "v_threshold": vec(1.0),
                      "w_in": vec(2.0)},
             "sub": inner, "diag": {"type": "Scale", "scale": np.arange(1, n + 1, dtype=np.float32)}, "l": lif((n,)),
             "output": {"type": "Output", "shape": np.array([n])}}
    edges = [("input", "a"), ("input", "b"), ("a", "if"), ("b", "if"), ("if", "fc"), ("fc", "scale"), ("scale", "cuba"),
             ("cuba", "sub"), ("sub", "diag"), ("diag", "l"), ("cuba", "l"), ("l", "output")]
    write_raw(tmp_path / "mix.nir", nodes, edges)
    graph = read_nir(tmp_path / "mix.nir")
    g = graph.nodes
    assert g["if"].alpha == 1 and g["if"].gain == f32(2.0) and set(graph.inputs_of("if")[0]) == {"a", "b"}
    assert "scale" not in g and g["cuba"].alpha == f32(0.8) and g["cuba"].gain == f32(0.2 * 5 * 2 * 0.5)
    assert g["sub.th"].alpha == 0 and g["sub.th"].gain == 1 and g["sub.th"].v_threshold == f32(0.3)
    assert graph.inputs_of("sub.fc") == [["cuba"]] and np.array_equal(g["diag"].weight, np.diag(np.arange(1, n + 1)).astype(np.float32))
    assert run_graph(graph, {"input": rng.random((10, 2, n)).astype(np.float32)}).outputs["output"].shape == (10, 2, n)


def test_a_scale_before_a_recurrent_neuron_scales_only_its_feed_forward_input(rng):
    nodes, edges = mlp(rng)
    nodes |= {"scale": {"type": "Scale", "scale": np.full(4, 3.0, np.float32)}, "w_rec": {"type": "Linear", "weight": np.eye(4, dtype=np.float32)}}
    edges = [("input", "fc"), ("fc", "scale"), ("scale", "lif"), ("lif", "w_rec"), ("w_rec", "lif"), ("lif", "output")]
    graph = from_nir({"type": "NIRGraph", "nodes": nodes, "edges": edges})
    assert "scale" not in graph.nodes and graph.nodes["lif"].gain == 1  # folded into fc's rows instead
    np.testing.assert_allclose(graph.nodes["fc"].weight, 3 * nodes["fc"]["weight"])
    x = rng.random((20, 2, 6)).astype(np.float32)
    v, s, expected = np.zeros((2, 4)), np.zeros((2, 4)), []
    for t in range(20):
        v = 0.9 * v + 3.0 * (x[t] @ nodes["fc"]["weight"].T + nodes["fc"]["bias"]) + s
        s = (v >= 1.0).astype(np.float64)
        v, expected = v * (1 - s), [*expected, s]
    np.testing.assert_array_equal(run_graph(graph, {"input": x}).outputs["output"], np.array(expected, np.float32))
    from snnmap.compilers.pipeline import compile_graph
    from snnmap.hw_models import load_target
    from snnmap.reference import run_reference
    from snnmap.sim import simulate
    from snnmap.comparison import compare

    compiled = compile_graph(graph, load_target("generic-core"), {"input": x})
    assert compare(simulate(compiled.program, {"input": x}), run_reference(compiled.qgraph, {"input": x}), ["lif"]).exact


def test_in_memory_graph_with_torch_tensors(rng):
    nodes, edges = mlp(rng)
    nodes = {k: {f: torch.from_numpy(v) if isinstance(v, np.ndarray) else v for f, v in node.items()} for k, node in nodes.items()}
    graph = from_nir({"type": "NIRGraph", "nodes": nodes, "edges": edges})
    assert graph.nodes["fc"].weight.dtype == np.float32 and graph.metadata["frontend"] == "nir"


# --- bad files: one line each, naming the node or the problem ---------------------------------

def _bad_files(tmp_path, rng):
    good = write_raw(tmp_path / "good.nir", *mlp(rng))
    nodes, edges = mlp(rng)
    yield "missing", tmp_path / "absent.nir", "no such file"
    (tmp_path / "text.nir").write_text("not hdf5")
    yield "not hdf5", tmp_path / "text.nir", "not a readable NIR file"
    (tmp_path / "cut.nir").write_bytes(good.read_bytes()[:1500])
    yield "truncated", tmp_path / "cut.nir", "not a readable NIR file"
    with h5py.File(tmp_path / "plain.nir", "w") as f:
        f["x"] = 1
    yield "hdf5 but not nir", tmp_path / "plain.nir", "without NIR's 'version'"
    yield "version 2", write_raw(tmp_path / "v2.nir", nodes, edges, version="2.0.0"), "NIR version 2.0.0"
    yield "dangling edge", write_raw(tmp_path / "d.nir", nodes, edges + [("lif", "ghost")]), "no node named 'ghost'"
    yield "shape mismatch", write_raw(tmp_path / "s.nir", {**nodes, "fc": {**nodes["fc"], "weight": np.ones((4, 5), np.float32)}}, edges), "'fc'.*features"
    yield "declared shape", write_raw(tmp_path / "o.nir", {**nodes, "output": {"type": "Output", "shape": np.array([7])}}, edges), "'output'.*declares"
    yield "parameter shape", write_raw(tmp_path / "p.nir", {**nodes, "lif": lif((3,))}, edges), "'lif'.*tau has shape"
    yield "unknown type", write_raw(tmp_path / "u.nir", {**nodes, "fc": {"type": "Fancy"}}, edges), "'fc'.*'Fancy' is not supported"
    li = {"type": "LI", "tau": np.full(4, 1e-3), "r": np.ones(4), "v_leak": np.zeros(4)}
    yield "LI into a layer", write_raw(tmp_path / "li.nir", {**nodes, "li": li, "fc2": {"type": "Linear", "weight": np.eye(4, dtype=np.float32)}},
                                       [("input", "fc"), ("fc", "li"), ("li", "fc2"), ("fc2", "lif"), ("lif", "output")]), "li -> fc2: an LI readout"
    yield "cycle off a neuron", write_raw(tmp_path / "cy.nir", {**nodes, "rec": {"type": "Linear", "weight": np.eye(4, 6, dtype=np.float32)}},
                                          edges + [("fc", "rec"), ("rec", "fc")]), "cycle through (fc -> rec|rec -> fc).*feedback edge into a neuron; this cycle has none"
    yield "v_leak", write_raw(tmp_path / "vl.nir", {**nodes, "lif": lif((4,), v_leak=np.full(4, 0.2)), "fc2": nodes["fc"]},
                              edges + [("input", "fc2"), ("fc2", "lif")]), "'lif'.*v_leak.*not fed by one layer"
    yield "euler alpha < 0", write_raw(tmp_path / "dt.nir", {**nodes, "lif": lif((4,), tau=5e-5)}, edges), "'lif'.*outside \\[0, 1\\].*smaller --dt"
    yield "NaN tau", write_raw(tmp_path / "nan.nir", {**nodes, "lif": lif((4,), tau=np.nan)}, edges), "'lif' \\(LIF\\): tau = nan is not a positive time constant"
    yield "negative tau", write_raw(tmp_path / "neg.nir", {**nodes, "lif": lif((4,), tau=-1e-3)}, edges), "tau = -0.001 is not a positive time constant"
    cuba = {"type": "CubaLIF", "tau_syn": np.full(4, 5e-5), "tau_mem": np.full(4, 1e-3), "r": np.ones(4), "v_leak": np.zeros(4), "v_threshold": np.ones(4)}
    leaky_cuba = {**cuba, "tau_syn": np.full(4, 5e-4), "v_leak": np.full(4, 0.1)}
    yield "v_leak through a current", write_raw(tmp_path / "cl.nir", {**nodes, "lif": leaky_cuba}, edges), "'lif' \\(CubaLIF\\): v_leak .*synaptic current"
    yield "euler alpha_syn < 0", write_raw(tmp_path / "cu.nir", {**nodes, "lif": cuba}, edges), "'lif' \\(CubaLIF\\).*alpha_syn .*outside"
    yield "no input shape", write_raw(tmp_path / "i.nir", {**nodes, "input": {"type": "Input"}}, edges), "'input'.*no shape"
    yield "missing field", write_raw(tmp_path / "m.nir", {**nodes, "fc": {"type": "Affine", "bias": np.zeros(4)}}, edges), "'fc' has no 'weight'"


def test_every_bad_file_is_one_line_naming_the_problem(tmp_path, rng):
    cases = list(_bad_files(tmp_path, rng))
    for label, path, message in cases:
        with pytest.raises(NIRError, match=message) as caught:
            read_nir(path)
        assert "\n" not in str(caught.value), label
    assert len(cases) == 20


def test_export_command_and_cli_errors(tmp_path, capsys, lidar_graph):
    assert main(["new", "lidar-snn", "-o", str(tmp_path / "m.pt")]) == 0
    assert main(["export", str(tmp_path / "m.pt"), "-o", str(tmp_path / "m.nir"), "--dt", "1e-3"]) == 0
    assert "wrote" in capsys.readouterr().out and read_nir(tmp_path / "m.nir").metadata["model"] == "lidar-snn"
    assert main(["inspect", str(tmp_path / "m.nir"), "--json"]) == 0
    shown = json.loads(capsys.readouterr().out)
    assert shown["model"] == "lidar-snn" and shown["alpha"] == 0.6
    (tmp_path / "bad.nir").write_text("x")
    assert main(["inspect", str(tmp_path / "bad.nir")]) == 2
    assert "not a readable NIR file" in capsys.readouterr().err
    with pytest.raises(SystemExit):
        main(["export", str(tmp_path / "m.pt"), "-o", str(tmp_path / "x.nir"), "--dt", "-1"])
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        assert read_nir(tmp_path / "m.nir").nodes["fc1_lif"] == lidar_graph.nodes["fc1_lif"]


def test_inspect_and_compile_read_nir_time_constants_with_dt(tmp_path, capsys):
    from snnmap.cli import main

    assert main(["new", "lidar-snn", "--alpha", "0.5", "-o", str(tmp_path / "m.pt")]) == 0
    assert main(["export", str(tmp_path / "m.pt"), "-o", str(tmp_path / "m.nir"), "--dt", "1e-3"]) == 0
    capsys.readouterr()
    assert main(["inspect", str(tmp_path / "m.nir"), "--json", "--dt", "5e-4"]) == 0
    shown = capsys.readouterr()
    assert "changes every leak" in shown.err
    rows = {row["layer"]: row for row in json.loads(shown.out)["layers"]}
    assert rows["conv1_lif"]["alpha"] == pytest.approx(0.75)  # tau = 1 ms / (1 - 0.5) = 2 ms, read at dt 0.5 ms: 1 - 0.5/2
    assert main(["inspect", str(tmp_path / "m.pt"), "--dt", "1e-3"]) == 2
    assert "apply to .nir models only" in capsys.readouterr().err


def test_recurrent_cuba_network_with_a_readout_through_compile_and_verify_cli(tmp_path, rng, capsys):
    """A file a Lava-DL or Rockpool user might bring: a recurrent CUBA hidden layer and a
    leaky-integrator readout, through the real entry point."""
    from snnmap.cli import main

    n_in, hidden, out = 6, 8, 3
    vec = lambda n, v: np.full(n, v, np.float32)  # noqa: E731
    nodes = {"input": {"type": "Input", "shape": np.array([n_in])},
             "fc": {"type": "Affine", "weight": (rng.standard_normal((hidden, n_in)) * 2).astype(np.float32), "bias": vec(hidden, 0.1)},
             "cuba": {"type": "CubaLIF", "tau_syn": vec(hidden, 5e-4), "tau_mem": vec(hidden, 1e-3), "r": vec(hidden, 10.0),
                      "v_leak": vec(hidden, 0.0), "v_threshold": vec(hidden, 1.0), "w_in": vec(hidden, 1.0)},
             "w_rec": {"type": "Linear", "weight": (rng.standard_normal((hidden, hidden)) * 0.5).astype(np.float32)},
             "fc2": {"type": "Affine", "weight": rng.standard_normal((out, hidden)).astype(np.float32), "bias": vec(out, 0.0)},
             "li": {"type": "LI", "tau": vec(out, 2e-3), "r": vec(out, 20.0), "v_leak": vec(out, 0.0)},
             "output": {"type": "Output", "shape": np.array([out])}}
    edges = [("input", "fc"), ("fc", "cuba"), ("cuba", "w_rec"), ("w_rec", "cuba"), ("cuba", "fc2"), ("fc2", "li"), ("li", "output")]
    path = write_raw(tmp_path / "rnn.nir", nodes, edges)
    frames = tmp_path / "frames.npz"
    np.savez(frames, input=(rng.random((60, 2, n_in)) < 0.4).astype(np.float32))
    assert main(["inspect", str(path)]) == 0
    assert main(["compile", str(path), "--target", "generic-core", "--input", str(frames), "-o", str(tmp_path / "out")]) == 0
    assert main(["verify", str(tmp_path / "out"), "--input", str(frames)]) == 0
    shown = capsys.readouterr().out
    assert "bit-exact: yes" in shown and "readout_rel_rmse" in (tmp_path / "out" / "quantization.md").read_text()


def test_a_foreign_file_with_a_two_layer_cycle_gets_its_delay_on_the_feedback_edge(tmp_path, rng):
    from snnmap.compilers.pipeline import compile_graph
    from snnmap.hw_models import load_target
    from snnmap.reference import run_reference
    from snnmap.sim import simulate
    from snnmap.comparison import compare

    w = lambda *shape: (rng.standard_normal(shape) * 1.5).astype(np.float32)  # noqa: E731
    nodes = {"input": {"type": "Input", "shape": np.array([4])}, "fc1": {"type": "Affine", "weight": w(6, 4), "bias": np.zeros(6, np.float32)},
             "a": lif((6,)), "fc2": {"type": "Linear", "weight": w(5, 6)}, "b": lif((5,)), "fb": {"type": "Linear", "weight": w(6, 5)},
             "output": {"type": "Output", "shape": np.array([5])}}
    edges = [("input", "fc1"), ("fc1", "a"), ("a", "fc2"), ("fc2", "b"), ("b", "fb"), ("fb", "a"), ("b", "output")]
    graph = read_nir(write_raw(tmp_path / "loop.nir", nodes, edges))
    assert [(e.src, e.dst) for e in graph.edges if e.delay] == [("fb", "a")]
    x = (rng.random((30, 2, 4)) < 0.5).astype(np.float32)
    compiled = compile_graph(graph, load_target("generic-core"), {"input": x})
    ref = run_reference(compiled.qgraph, {"input": x})
    assert ref.spikes["a"].any() and ref.spikes["b"].any()
    assert compare(simulate(compiled.program, {"input": x}), ref, ["a", "b"]).exact
