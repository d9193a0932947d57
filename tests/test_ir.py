import json

import numpy as np
import pytest
import torch
import torch.nn.functional as F
from hypothesis import given, settings
from hypothesis import strategies as st

from snnmap import SnnmapError
from snnmap import ir
from snnmap.frontends import from_torch
from snnmap.ir import Edge, Graph, IRError
from snnmap.models import build_model
from conftest import examples


def f32(*shape, seed=0):
    return np.random.default_rng(seed).standard_normal(shape).astype(np.float32)


def lif():
    return ir.LIF(alpha=np.float32(0.5) * np.ones((), np.float32), gain=np.ones((), np.float32), v_threshold=np.ones((), np.float32))


def chain(*named_nodes, inputs=("x", ir.Input((1, 8, 8)))):
    nodes = dict([inputs, *named_nodes, ("out", ir.Output())])
    names = list(nodes)
    return Graph(nodes, [Edge(a, b) for a, b in zip(names, names[1:])])


def test_shape_inference_through_the_paper_network():
    shapes = from_torch(build_model("lidar-snn", seed=0)).shapes()
    assert shapes["pool1"] == (8, 29, 29) and shapes["flatten"] == (1568,) and shapes["cat"] == (160,) and shapes["output"] == (2,)


def test_concat_and_fan_in_sum():
    nodes = {"a": ir.Input((3,)), "b": ir.Input((4,)), "cat": ir.Concat(), "fc": ir.Linear(f32(2, 7)), "out": ir.Output()}
    g = Graph(nodes, [Edge("b", "cat", 1), Edge("a", "cat", 0), Edge("cat", "fc"), Edge("fc", "out")])
    assert g.inputs_of("cat") == [["a"], ["b"]] and g.shapes()["fc"] == (2,)
    summed = Graph({"a": ir.Input((3,)), "b": ir.Input((3,)), "out": ir.Output()}, [Edge("a", "out"), Edge("b", "out")])
    assert summed.shapes()["out"] == (3,)


@pytest.mark.parametrize("graph, message", [
    (lambda: chain(("fc", ir.Linear(f32(4, 10)))), "expects a flat input"),
    (lambda: chain(("flat", ir.Flatten()), ("fc", ir.Linear(f32(4, 10)))), "input has 64 features, weight expects 10"),
    (lambda: chain(("conv", ir.Conv2d(f32(2, 3, 3, 3)))), "weight expects 3"),
    (lambda: chain(("conv", ir.Conv2d(f32(2, 1, 3, 3), bias=f32(5)))), "bias has shape"),
    (lambda: chain(("pool", ir.MaxPool2d(9))), "does not fit"),
    (lambda: chain(("lif", ir.LIF(alpha=f32(3), gain=f32(), v_threshold=f32()))), "alpha has shape"),
    (lambda: Graph({"x": ir.Input((2,)), "out": ir.Output()}, [Edge("x", "out"), Edge("x", "ghost")]), "dangling edge x -> ghost"),
    (lambda: Graph({"x": ir.Input((2,)), "fc": ir.Linear(f32(2, 2)), "out": ir.Output()}, [Edge("x", "out")]), "'fc' .* has no input edge"),
    (lambda: Graph({"x": ir.Input((2,)), "out": ir.Output()}, []), "has no input edge"),
    (lambda: Graph({"x": ir.Input((2,))}, []), "at least one Input and one Output"),
    (lambda: Graph({"x": ir.Input((2,)), "c": ir.Concat(), "out": ir.Output()}, [Edge("x", "c", 0), Edge("x", "c", 2), Edge("c", "out")]), "without gaps"),
    (lambda: Graph({"x": ir.Input((2,)), "a": ir.ReLU(), "b": ir.ReLU(), "out": ir.Output()},
                   [Edge("x", "a"), Edge("a", "b"), Edge("b", "a"), Edge("b", "out")]), "cycle through"),
    (lambda: Graph({"x": ir.Input((2,)), "odd": object(), "out": ir.Output()}, [Edge("x", "odd"), Edge("odd", "out")]), "unsupported op object"),
])
def test_validation_errors_name_the_problem(graph, message):
    with pytest.raises(IRError, match=message) as info:
        graph().shapes()
    assert "\n" not in str(info.value)


def test_nodes_compare_arrays_by_value():
    w = f32(2, 3)
    assert ir.Linear(w, None) == ir.Linear(w.copy(), None)
    assert ir.Linear(w, None) != ir.Linear(w + 1, None)
    assert ir.MaxPool2d(2) == ir.MaxPool2d((2, 2), stride=2)


def test_save_load_round_trip(tmp_path):
    graph = from_torch(build_model("lidar-snn", seed=0))
    ir.save_graph(graph, tmp_path / "g")
    assert ir.load_graph(tmp_path / "g.json") == graph
    doc = json.loads((tmp_path / "g.json").read_text())
    assert doc["format"] == "snnmap-graph" and doc["version"] == 2


def test_load_rejects_version_format_and_mismatched_arrays(tmp_path):
    graph = chain(("relu", ir.ReLU()))
    ir.save_graph(graph, tmp_path / "g")
    doc = json.loads((tmp_path / "g.json").read_text())
    (tmp_path / "g.json").write_text(json.dumps({**doc, "version": 7}))
    with pytest.raises(SnnmapError, match="version 7 is not supported"):
        ir.load_graph(tmp_path / "g")
    (tmp_path / "g.json").write_text(json.dumps({**doc, "format": "other"}))
    with pytest.raises(SnnmapError, match="not a snnmap-graph file"):
        ir.load_graph(tmp_path / "g")
    ir.save_graph(chain(("fc", ir.Flatten()), ("lin", ir.Linear(f32(2, 64)))), tmp_path / "h")
    (tmp_path / "g.json").write_text(json.dumps(doc))
    (tmp_path / "g.npz").write_bytes((tmp_path / "h.npz").read_bytes())
    with pytest.raises(SnnmapError, match="checksum differs"):
        ir.load_graph(tmp_path / "g")
    (tmp_path / "g.json").write_text("{not json")
    with pytest.raises(SnnmapError, match="not valid JSON"):
        ir.load_graph(tmp_path / "g")
    with pytest.raises(SnnmapError, match="no such file"):
        ir.load_graph(tmp_path / "missing")


def test_load_rejects_unknown_ops(tmp_path):
    ir.save_graph(chain(("relu", ir.ReLU())), tmp_path / "g")
    doc = json.loads((tmp_path / "g.json").read_text())
    doc["nodes"][1]["op"] = "Sigmoid"
    del doc["json_sha256"]  # as a version-1 file from before the checksum, so that the op check is reached
    doc["version"] = 1
    (tmp_path / "g.json").write_text(json.dumps(doc))
    with pytest.raises(SnnmapError, match="unknown op 'Sigmoid'"):
        ir.load_graph(tmp_path / "g")


@settings(max_examples=examples(60), deadline=None)
@given(
    size=st.integers(4, 20), channels=st.integers(1, 4), kernel=st.integers(1, 5), stride=st.integers(1, 3),
    padding=st.integers(0, 2), dilation=st.integers(1, 2), pool=st.integers(1, 3), pool_pad=st.integers(0, 1),
)
def test_shape_inference_matches_torch(size, channels, kernel, stride, padding, dilation, pool, pool_pad):
    x = torch.zeros(1, channels, size, size)
    weight = torch.zeros(3, channels, kernel, kernel)
    try:
        expected = F.max_pool2d(F.conv2d(x, weight, None, stride, padding, dilation), pool, pool, pool_pad).shape[1:]
    except RuntimeError:
        expected = None
    graph = chain(("conv", ir.Conv2d(weight.numpy(), None, stride, padding, dilation)), ("pool", ir.MaxPool2d(pool, pool, pool_pad)),
                  inputs=("x", ir.Input((channels, size, size))))
    if expected is None:
        with pytest.raises(IRError):
            graph.shapes()
    else:
        assert graph.shapes()["pool"] == tuple(expected)
