"""The fold pass: pools next to weight layers fold exactly, keep names, expand to the real taps."""

import numpy as np
import pytest
import torch
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from snnmap.compilers.fold import FoldError, Window, compose, fold
from snnmap.compilers.lower import lower
from snnmap.compilers.pipeline import compile_graph
from synapse_expansion import expand
from snnmap.frontends import from_torch
from snnmap.hw_models import load_target
from snnmap.interpreter import _Evaluator, run_graph
from snnmap.ir import nodes as ir
from snnmap.ir.graph import Edge, Graph
from snnmap.nn import LIF

T = 6
f32 = lambda v: np.asarray(v, np.float32)  # noqa: E731
POOLS = [(1, 1), (2, 1), (2, 2), (3, 1), (3, 2)]  # (kernel, stride): windows without gaps between them


def _lif(draw) -> ir.LIF:
    """Dyadic parameters: float32 membranes stay exact over T steps."""
    return ir.LIF(f32(draw(st.sampled_from([0.5, 1.0]))), f32(draw(st.sampled_from([0.5, 1.0]))), f32(draw(st.sampled_from([0.5, 1.0]))))


def _pool(draw, size: int, fit: str) -> tuple[ir.Node, int]:
    """A sum or average pool on ``size`` pixels and its output size; averages are 2x2 at most
    (weights 1/4: dyadic). ``fit`` "tile": windows side by side over every pixel (before a
    padded conv); "cover": every pixel in some window (before a Linear); "any"."""
    fits = {"tile": lambda k, s: k == s and size % k == 0, "cover": lambda k, s: (size - k) % s == 0, "any": lambda k, s: True}[fit]
    k, s = draw(st.sampled_from([(k, s) for k, s in POOLS if k <= size and fits(k, s)]))
    return (ir.AvgPool2d if k <= 2 and draw(st.booleans()) else ir.SumPool2d)(k, s), (size - k) // s + 1


@st.composite
def pooled_networks(draw):
    """Input -> [pool] -> conv0 -> pools -> LIF [-> spiking sum pool -> LIF] -> pools -> conv1 ->
    [pool] -> LIF -> pools -> Flatten [-> diagonal Linear, a NIR Scale] -> Linear -> LIF, weights in
    quarters. Returns the graph, a spike input, and per weight layer the ops from its spike
    source (source shape, [(name, node)]) for the tap count."""
    rng = np.random.default_rng(draw(st.integers(0, 2**31)))
    q = lambda *shape: (rng.integers(-3, 7, shape) / 4).astype(np.float32)  # noqa: E731
    channels, size = draw(st.integers(1, 2)), draw(st.integers(10, 16))
    nodes, edges, chains = {"x": ir.Input((channels, size, size))}, [], {}
    state = {"last": "x", "shape": (channels, size, size)}

    def pools(prefix: str, count: int, fit: str) -> list[tuple[str, ir.Node]]:
        ops = []
        for j in range(count):
            if state["shape"][1] < 2:
                break
            pool, side = _pool(draw, state["shape"][1], fit)
            ops.append((f"{prefix}{j}", pool))
            state["shape"] = (state["shape"][0], side, side)
        return ops

    def add(name: str, ops: list[tuple[str, ir.Node]], src_shape) -> None:
        chains[name] = (src_shape, ops)
        for op_name, node in ops:
            nodes[op_name] = node
            edges.append(Edge(state["last"], op_name))
            state["last"] = op_name
        nodes[f"{name}_lif"] = _lif(draw)
        edges.append(Edge(state["last"], f"{name}_lif"))
        state["last"] = f"{name}_lif"

    for i in range(2):
        src_shape, padding = state["shape"], draw(st.integers(0, 1))
        ops = pools(f"a{i}", draw(st.sampled_from([1, 2, 0] if i else [0, 1])), "tile" if padding else "any")
        c, side = state["shape"][:2]
        k = draw(st.sampled_from([k for k in (1, 2, 3) if k <= side + 2 * padding]))
        stride = draw(st.sampled_from([1, 2])) if k > 1 else 1
        out = draw(st.integers(1, 3))
        ops.append((f"conv{i}", ir.Conv2d(q(out, c, k, k), q(out) if draw(st.booleans()) else None, stride, padding)))
        state["shape"] = (out, (side + 2 * padding - k) // stride + 1, (side + 2 * padding - k) // stride + 1)
        ops += pools(f"b{i}", draw(st.sampled_from([1, 2, 0] if i == 0 else [1, 0])), "any")
        add(f"conv{i}", ops, src_shape)
        if i == 0 and state["shape"][1] >= 2 and draw(st.booleans()):
            nodes["spool"], nodes["spool_lif"] = ir.SumPool2d(2), _lif(draw)
            edges += [Edge(state["last"], "spool"), Edge("spool", "spool_lif")]
            state["last"], state["shape"] = "spool_lif", (state["shape"][0], state["shape"][1] // 2, state["shape"][2] // 2)
    src_shape = state["shape"]
    ops = pools("head", draw(st.sampled_from([1, 2, 0])), "cover")
    features = int(np.prod(state["shape"]))
    ops.append(("flat", ir.Flatten()))
    if draw(st.booleans()):
        ops.append(("scale", ir.Linear(np.diag(q(features)))))
    outputs = draw(st.integers(1, 4))
    ops.append(("fc", ir.Linear(q(outputs, features), q(outputs))))
    add("fc", ops, src_shape)
    nodes["out"] = ir.Output()
    edges.append(Edge(state["last"], "out"))
    x = (rng.random((T, 2, channels, size, size)) < 0.5).astype(np.float32)
    return Graph(nodes, edges), x, chains


def _spikes_and_membranes(graph: Graph, x: np.ndarray | dict[str, np.ndarray]) -> dict[str, np.ndarray]:
    """Every LIF's spikes and membrane (after the reset) per step, from the float interpreter;
    ``x`` feeds the input "x", or is ``{input: [T, B, ...]}``."""
    feeds = x if isinstance(x, dict) else {"x": x}
    evaluator, lifs = _Evaluator(graph), graph.of_type(ir.LIF)
    steps = {f"{n}/{what}": [] for n in lifs for what in ("spikes", "membrane")}
    with torch.no_grad():
        for t in range(next(iter(feeds.values())).shape[0]):
            values = evaluator.step({name: torch.from_numpy(v[t]) for name, v in feeds.items()})
            for n in lifs:
                steps[f"{n}/spikes"].append(values[n].numpy())
                steps[f"{n}/membrane"].append(evaluator.membrane[n].numpy().copy())
    return {k: np.stack(v) for k, v in steps.items()}


def _positive(node: ir.Node) -> ir.Node:
    """The same layer with all weights positive and no bias: its nonzero outputs are its taps."""
    if isinstance(node, (ir.Conv2d, ir.Linear)):
        return type(node)(**{**vars(node), "weight": (np.abs(node.weight) + 0.25).astype(np.float32), "bias": None})
    return node


def _real_taps(src_shape, ops) -> int:
    """(source neuron, target neuron) pairs that the unfolded ops connect."""
    nodes = {"x": ir.Input(src_shape), **{name: _positive(node) for name, node in ops}, "out": ir.Output()}
    names = ["x", *(name for name, _ in ops), "out"]
    graph = Graph(nodes, [Edge(a, b) for a, b in zip(names, names[1:])])
    size = int(np.prod(src_shape))
    probe = np.eye(size, dtype=np.float32).reshape(1, size, *src_shape)
    return int(np.count_nonzero(run_graph(graph, {"x": probe}).outputs["out"]))


def _expanded_synapses(src_shape, ops) -> int:
    nodes = {"x": ir.Input(src_shape), **dict(ops), "lif": ir.LIF(f32(0.5), f32(1.0), f32(1.0)), "out": ir.Output()}
    names = ["x", *(name for name, _ in ops), "lif", "out"]
    spiking = lower(fold(Graph(nodes, [Edge(a, b) for a, b in zip(names, names[1:])])))
    (projection,) = spiking.projections
    return expand(projection, src_shape, spiking.populations["lif"].shape)[0].size


@settings(max_examples=40, deadline=None, suppress_health_check=[HealthCheck.too_slow, HealthCheck.function_scoped_fixture])
@given(case=pooled_networks())
def test_folding_pools_into_weight_layers_changes_no_spike_and_no_membrane(case, one_torch_thread):
    graph, x, chains = case
    folded = fold(graph)
    assert not [n for n, node in folded.nodes.items() if isinstance(node, (ir.SumPool2d, ir.AvgPool2d)) and n != "spool"]
    assert ("spool" in folded.nodes) == ("spool" in graph.nodes), "a pool from spikes into a LIF is a spiking layer and stays"
    assert set(folded.of_type(ir.Conv2d)) == {"conv0", "conv1"} and folded.of_type(ir.Linear) == ["fc"]
    before, after = _spikes_and_membranes(graph, x), _spikes_and_membranes(folded, x)
    assert before.keys() == after.keys()
    for key in before:
        np.testing.assert_array_equal(after[key], before[key], err_msg=key)
    lower(folded)
    for name, (src_shape, ops) in chains.items():
        assert _expanded_synapses(src_shape, ops) == _real_taps(src_shape, ops), name


def test_a_3x3_conv_after_a_2x2_pool_is_one_6x6_conv_of_twice_the_stride():
    pool, conv = Window(2, 2, 0), Window(3, 1, 1)
    composite, taps = compose(pool, conv)
    assert composite == Window(6, 2, 2, 1)
    np.testing.assert_array_equal(taps, [[0, 1], [2, 3], [4, 5]])  # conv tap t2, pool tap t1 -> 2 t2 + t1
    assert compose(Window(3, 1, 1), Window(2, 2, 0))[0] == Window(4, 2, 1, 1)  # the conv first: snnTorch's Conv2d -> AvgPool2d
    assert compose(Window(1, 2, 0), Window(2, 2, 0))[0] == Window(2, 4, 0, 2)  # offsets {0, 2}: dilation 2, no zero tap


def _chain(*ops: tuple[str, ir.Node], shape=(1, 8, 8)) -> Graph:
    nodes = {"x": ir.Input(shape), **dict(ops), "lif": ir.LIF(f32(0.5), f32(1.0), f32(1.0)), "out": ir.Output()}
    names = ["x", *(name for name, _ in ops), "lif", "out"]
    return Graph(nodes, [Edge(a, b) for a, b in zip(names, names[1:])])


def _spiking_conv(bias=None) -> tuple[str, ir.Node]:
    return "conv", ir.Conv2d(np.full((2, 1, 3, 3), 0.25, np.float32), bias, 1, 1)


HIDES = r"{} 'pool' cannot fold into Conv2d 'conv' exactly: the conv's zero padding would hide input rows that the pool's overlapping windows read"


@pytest.mark.parametrize("ops, size, message", [
    ((("pool", ir.SumPool2d(2)), _spiking_conv()), 8, None),
    ((("pool", ir.SumPool2d(2)), _spiking_conv()), 9, None),  # the pool leaves row 8 out: the folded conv is cropped to rows 0..7
    ((("pool", ir.AvgPool2d(3, 2)), _spiking_conv()), 9, HIDES.format("AvgPool2d")),  # overlapping windows reach under the padding
    ((("pool", ir.AvgPool2d(3, 1, 1, count_include_pad=False)), _spiking_conv()), 8, r"count_include_pad=False and padding \[1, 1\] divides border"),
    ((_spiking_conv(f32([0.5, 0.25])), ("pool", ir.SumPool2d(3, 1, 1))), 8, r"SumPool2d 'pool' pads the currents of Conv2d 'conv'"),
    ((_spiking_conv(), ("pool", ir.SumPool2d(3, 1, 1))), 8, r"SumPool2d 'pool' pads the currents of Conv2d 'conv', where the folded conv would read"),
])
def test_folds_that_would_not_be_exact_are_refused_in_one_line(ops, size, message, one_torch_thread):
    graph = _chain(*ops, shape=(1, size, size))
    if message is None:
        x = (np.random.default_rng(0).random((1, 3, 1, size, size)) < 0.5).astype(np.float32)
        folded = fold(graph)
        assert folded.nodes["conv"].crop == (None if size % 2 == 0 else (size - 1, size - 1))
        np.testing.assert_array_equal(_spikes_and_membranes(folded, x)["lif/membrane"], _spikes_and_membranes(graph, x)["lif/membrane"])
        return
    with pytest.raises(FoldError, match=message) as info:
        fold(graph)
    assert "\n" not in str(info.value)


def test_an_average_that_excludes_padding_folds_into_a_linear_by_position(one_torch_thread):
    """A Linear takes a column per input pixel, so border windows' smaller divisors fold too."""
    q = np.random.default_rng(1).integers(-4, 5, (3, 2 * 16)) / 4
    graph = _chain(("pool", ir.AvgPool2d(2, 2, 1, count_include_pad=False)), ("flat", ir.Flatten()), ("fc", ir.Linear(q.astype(np.float32))),
                   shape=(2, 6, 6))
    folded = fold(graph)
    assert list(folded.nodes) == ["x", "flat", "fc", "lif", "out"] and folded.nodes["fc"].weight.shape == (3, 72)
    x = (np.random.default_rng(2).random((4, 3, 2, 6, 6)) < 0.5).astype(np.float32)
    np.testing.assert_array_equal(_spikes_and_membranes(folded, x)["lif/membrane"], _spikes_and_membranes(graph, x)["lif/membrane"])


def tutorial_csnn() -> torch.nn.Sequential:
    """snnTorch's tutorial CSNN order, Conv2d -> MaxPool2d -> Leaky, with snnmap's LIF."""
    torch.manual_seed(0)
    net = torch.nn.Sequential(torch.nn.Conv2d(1, 4, 3, padding=1), torch.nn.MaxPool2d(2), LIF(0.8, "1"), torch.nn.Flatten(),
                              torch.nn.Linear(64, 3), LIF(0.9, "1"))
    net.input_shapes = {"input": (1, 8, 8)}
    return net


MAX_OVER_CURRENTS = (r"MaxPool2d '_1' takes the max over the synaptic currents of Conv2d '_0', which is not linear and which no spiking chip "
                     r"computes; pool the spikes instead: _0 -> LIF -> MaxPool2d \(snnTorch: Conv2d -> Leaky -> MaxPool2d\)")


def test_a_max_over_currents_is_refused_with_the_spike_domain_order(one_torch_thread):
    graph = from_torch(tutorial_csnn())
    with pytest.raises(FoldError, match=MAX_OVER_CURRENTS):
        compile_graph(graph, load_target("generic-core"), {"input": np.zeros((2, 1, 1, 8, 8), np.float32)})


def test_the_tutorial_csnn_through_the_cli_is_a_one_line_error(tmp_path, capsys):
    from snnmap.cli import main

    torch.save(tutorial_csnn(), tmp_path / "csnn.pt")
    np.savez(tmp_path / "frames.npz", input=np.zeros((40, 1, 1, 8, 8), np.float32))
    code = main(["compile", str(tmp_path / "csnn.pt"), "--trust-pickle", "--target", "generic-core", "--input", str(tmp_path / "frames.npz"),
                 "-o", str(tmp_path / "out")])
    errors = [line for line in capsys.readouterr().err.splitlines() if line.startswith("snnmap: error:")]
    assert code == 2 and len(errors) == 1 and "max over the synaptic currents" in errors[0] and not (tmp_path / "out").exists()


def test_a_nir_scale_between_a_neuron_and_an_affine_folds_into_the_affine(one_torch_thread):
    """The reader makes such a Scale a diagonal Linear (it feeds no neuron and no layer feeds it
    alone); the fold multiplies it into the Affine's columns, so the network compiles."""
    from snnmap.frontends.nir import from_nir
    from snnmap.reference import run_reference
    from snnmap.sim import simulate

    rng = np.random.default_rng(3)
    q = lambda *shape: (rng.integers(-2, 7, shape) / 4).astype(np.float32)  # noqa: E731
    lif = lambda n: {"type": "LIF", "tau": np.full(n, 2e-4, np.float32), "r": np.full(n, 2.0, np.float32), "v_leak": np.zeros(n, np.float32),  # noqa: E731
                     "v_threshold": np.ones(n, np.float32), "v_reset": np.zeros(n, np.float32)}
    nodes = {"input": {"type": "Input", "shape": np.array([4])}, "fc1": {"type": "Affine", "weight": q(5, 4), "bias": q(5)}, "l1": lif(5),
             "s": {"type": "Scale", "scale": q(5)}, "fc2": {"type": "Affine", "weight": q(3, 5), "bias": q(3)}, "l2": lif(3),
             "output": {"type": "Output", "shape": np.array([3])}}
    names = list(nodes)
    graph = from_nir({"type": "NIRGraph", "nodes": nodes, "edges": list(zip(names, names[1:]))})
    assert isinstance(graph.nodes["s"], ir.Linear)
    folded = fold(graph)
    assert "s" not in folded.nodes and folded.inputs_of("fc2") == [["l1"]]
    x = (rng.random((T, 3, 4)) < 0.6).astype(np.float32)
    before, after = _spikes_and_membranes(graph, {"input": x}), _spikes_and_membranes(folded, {"input": x})
    for key in before:
        np.testing.assert_array_equal(after[key], before[key], err_msg=key)
    assert before["l2/spikes"].any()
    compiled = compile_graph(graph, load_target("generic-core"), {"input": x})
    trace, ref = simulate(compiled.program, {"input": x}), run_reference(compiled.qgraph, {"input": x})
    for name in ref.spikes:
        np.testing.assert_array_equal(trace.spikes[name], ref.spikes[name], err_msg=name)
