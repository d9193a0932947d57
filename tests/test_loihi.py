"""The built-in loihi target: Lava's bit-accurate LIF and Dense models (lava-nc 0.10.0).

Random networks compiled onto `loihi` run in snnmap's simulator, its integer reference and
an independent numpy transcription of Lava's formulas (tests/lava_bitacc.py) and must agree
on every spike and on the final u and v. Lava's Dense delays every input by a step, the
network input's too, while snnmap delivers inputs in their own step: snnmap is fed the
inputs one step late (a zero step first) to run Lava's timeline.
"""

from __future__ import annotations

import dataclasses
import re
import tomllib
import warnings
from importlib import resources
from pathlib import Path

import numpy as np
import pytest
import scipy.sparse
from hypothesis import HealthCheck, event, given, settings
from hypothesis import strategies as st

import lava_bitacc as lava
from conftest import assert_bit_exact, examples
from snnmap.compilers.pipeline import compile_graph
from snnmap.compilers.quantize import QuantizationWarning
from snnmap.errors import SnnmapError
from snnmap.hw_models.conformance import load_compartment_vectors
from snnmap.hw_models.target import field_paths, load_target
from snnmap.ir import nodes as ir
from snnmap.ir.graph import Edge, Graph
from test_hw_targets import _error, _variant, _write

_TEXT = resources.files("snnmap.hw_models.targets").joinpath("loihi.toml").read_text("utf-8")


def _mantissa_exponent(bias: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Lava's (bias_mant, bias_exp) of an effective bias: the smallest exponent whose 13-bit mantissa is exact."""
    exp = np.zeros(bias.shape, np.int64)
    for x in range(7, -1, -1):
        fits = (bias % 2**x == 0) & (np.abs(bias // 2**x) <= 4095) & (bias // 2**x >= -4096)
        exp = np.where(fits, x, exp)
    return bias >> exp, exp


def dense_matrix(p, src_shape: tuple[int, ...], dst_shape: tuple[int, ...]) -> scipy.sparse.csr_matrix:
    """A projection's weights as one sparse [dst, src] matrix (a Lava Sparse), expanded here on its
    own: Linear as it is; Conv2d (groups 1) and sum pooling by the textbook index rule
    in[y * stride - padding + k * dilation]."""
    if p.op == "linear":
        return scipy.sparse.csr_matrix(np.asarray(p.weight, np.int64))
    (channels, height, width), (_, out_h, out_w) = src_shape, dst_shape
    kh, kw = p.weight.shape[2:] if p.op == "conv2d" else p.kernel_size
    dil = p.dilation if p.op == "conv2d" else (1, 1)
    y, x = np.meshgrid(np.arange(out_h), np.arange(out_w), indexing="ij")
    rows, cols, values = [], [], []
    for o in range(dst_shape[0]):
        for c in ([o] if p.op == "sumpool" else range(channels)):
            for i in range(kh):
                for j in range(kw):
                    iy, ix = y * p.stride[0] - p.padding[0] + i * dil[0], x * p.stride[1] - p.padding[1] + j * dil[1]
                    inside = (iy >= 0) & (iy < height) & (ix >= 0) & (ix < width)
                    rows.append(((o * out_h + y) * out_w + x)[inside])
                    cols.append(((c * height + iy) * width + ix)[inside])
                    values.append(np.full(int(inside.sum()), int(p.weight) if p.op == "sumpool" else int(p.weight[o, c, i, j])))
    shape = (int(np.prod(dst_shape)), int(np.prod(src_shape)))
    return scipy.sparse.csr_matrix((np.concatenate(values), (np.concatenate(rows), np.concatenate(cols))), shape=shape, dtype=np.int64)


def lava_network(qgraph) -> tuple[dict[str, lava.Lif], list[lava.Dense]]:
    """Lava's processes for a compiled network: du = 4095 - current decay, dv = 4096 - decay,
    vth = threshold >> 6, weights 2w at weight_exp = shift - 1 (sign mode MIXED), one Dense per projection."""
    lifs = {}
    for name, pop in qgraph.populations.items():
        threshold, bias = np.broadcast_to(pop.threshold, pop.shape).ravel(), np.broadcast_to(pop.bias, pop.shape).ravel()
        assert not np.any(threshold % 64)
        mant, exp = _mantissa_exponent(bias)
        lifs[name] = lava.Lif(du=4095 - pop.current_decay, dv=4096 - pop.decay, vth=threshold >> 6, bias_mant=mant, bias_exp=exp)
    denses = []
    for p in qgraph.projections:
        assert p.src_index is None
        matrix = dense_matrix(p, qgraph.source_shape(p.src), qgraph.populations[p.dst].shape)
        matrix = matrix.toarray() if p.op == "linear" else matrix  # Dense for Linear, Sparse for the expanded kernels
        denses.append(lava.Dense(p.src, p.dst, 2 * matrix, p.shift - 1))
    return lifs, denses


def test_the_transcription_passes_the_compartment_vectors():
    """Lava's formulas, transcribed, against the vectors derived by hand from the same formulas."""
    for vec in load_compartment_vectors():
        mant, exp = _mantissa_exponent(np.array([vec.params.bias]))
        p = lava.Lif(4095 - vec.current_decay, 4096 - vec.params.decay, np.array([vec.params.threshold >> 6]), mant, exp)
        u, v = np.array(vec.i0, np.int32), np.array(vec.v0, np.int32)
        for inputs, want_u, want_v, want_s in zip(vec.inputs, vec.expected_i, vec.expected_v, vec.expected_spikes):
            u, v, s = lava.lif_step(p, u, v, np.array(inputs, np.int32))
            assert (u.tolist(), v.tolist(), s.astype(int).tolist()) == (list(want_u), list(want_v), list(want_s)), vec.name


def test_lava_weight_rules():
    """MIXED weights of 8 bits are even and in -256..254: 2w for every signed 8-bit w passes unchanged."""
    w = np.arange(-128, 128)
    assert np.array_equal(lava.mixed_weights(2 * w), 2 * w)
    assert lava.mixed_weights(np.array([3, -3, 300, -300])).tolist() == [2, -4, 254, -256]


def _f(v) -> np.ndarray:
    return np.asarray(v, np.float32)


def random_network(rng: np.random.Generator, n_in: int, hidden: int, n_out: int, recurrent: bool, cuba: bool, bias: bool) -> Graph:
    """Input spikes -> Linear -> LIF (CUBA, recurrent, biased at will) -> Linear -> LIF."""
    w = lambda scale, *shape: (rng.standard_normal(shape) * scale / np.sqrt(shape[1])).astype(np.float32)  # noqa: E731
    alpha = lambda: _f(rng.choice([0.0, 0.5, 0.6, 0.9, 1.0]))  # noqa: E731
    syn = lambda: _f(rng.choice([0.5, 0.8]) if cuba else 0.0)  # noqa: E731
    nodes = {"x": ir.Input((n_in,)), "fc1": ir.Linear(w(2.0, hidden, n_in), w(0.3, hidden, 1).ravel() if bias else None),
             "lif1": ir.LIF(alpha(), _f(1.0), _f(1.0), alpha_syn=syn()),
             "fc2": ir.Linear(w(3.0, n_out, hidden), w(0.3, n_out, 1).ravel() if bias else None),
             "lif2": ir.LIF(alpha(), _f(1.0), _f(1.0), alpha_syn=syn()), "y": ir.Output()}
    edges = [Edge("x", "fc1"), Edge("fc1", "lif1"), Edge("lif1", "fc2"), Edge("fc2", "lif2"), Edge("lif2", "y")]
    if recurrent:
        nodes["rec"] = ir.Linear(w(1.0, hidden, hidden))
        edges += [Edge("lif1", "rec"), Edge("rec", "lif1", delay=1)]
    return Graph(nodes, edges)


def _loihi(neurons_per_core: int):
    target = load_target("loihi")
    return dataclasses.replace(target, core=dataclasses.replace(target.core, neurons_per_core=neurons_per_core))


shapes = st.tuples(st.integers(1, 24), st.integers(1, 40), st.integers(1, 6), st.booleans(), st.booleans(), st.booleans(),
                   st.sampled_from([1024, 7]), st.sampled_from([0.4, 0.03]), st.integers(0, 2**31))


@settings(max_examples=examples(25), deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(shape=shapes)
def test_random_networks_on_loihi_match_lava(shape):
    n_in, hidden, n_out, recurrent, cuba, bias, per_core, density, seed = shape
    rng = np.random.default_rng(seed)
    graph = random_network(rng, n_in, hidden, n_out, recurrent, cuba, bias)
    calibration = {"x": (rng.random((30, 2, n_in)) < density).astype(np.float32)}  # sparse calibration: dense inputs then clip and wrap
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", QuantizationWarning)
            compiled = compile_graph(graph, _loihi(per_core), calibration)
    except SnnmapError as exc:
        assert "quantizes to all zeros" in str(exc), exc
        event("refused: quantizes to all zeros")
        return
    steps = 40
    x = (rng.random((steps, 3, n_in)) < rng.uniform(0.1, 0.9)).astype(np.float32)
    late = np.concatenate([np.zeros_like(x[:1]), x[:-1]])  # Lava's Dense delays the input by a step
    trace, ref = assert_bit_exact(compiled.program, compiled.qgraph, {"x": late})
    spikes, u, v = lava.run(*lava_network(compiled.qgraph), {"x": x})
    for name in compiled.qgraph.populations:
        np.testing.assert_array_equal(ref.spikes[name].reshape(spikes[name].shape), spikes[name], err_msg=f"spikes of {name}")
        np.testing.assert_array_equal(ref.membrane[name].reshape(v[name].shape), v[name], err_msg=f"v of {name}")
        np.testing.assert_array_equal(ref.current[name].reshape(u[name].shape), u[name], err_msg=f"u of {name}")
    event("wrapped or clipped" if sum(ref.saturated.values()) else "in range")
    event("output spiked" if spikes["lif2"].any() else "output silent")


def test_a_conv_and_max_pool_network_on_loihi_matches_lava():
    """The paper's layer kinds (Conv2d, LIF, max pool as OR neurons, Flatten, Linear) against Lava's formulas."""
    rng = np.random.default_rng(11)
    w = lambda scale, *shape: (rng.standard_normal(shape) * scale).astype(np.float32)  # noqa: E731
    nodes = {"x": ir.Input((1, 8, 8)), "conv": ir.Conv2d(w(0.6, 3, 1, 3, 3), w(0.1, 3), (1, 1), (1, 1)),
             "lif1": ir.LIF(_f(0.6), _f(1.0), _f(1.0)), "pool": ir.MaxPool2d((2, 2), (2, 2)), "flat": ir.Flatten(),
             "fc": ir.Linear(w(0.4, 4, 48), w(0.1, 4)), "lif2": ir.LIF(_f(0.9), _f(1.0), _f(1.0), alpha_syn=_f(0.5)), "y": ir.Output()}
    names = list(nodes)
    graph = Graph(nodes, [Edge(a, b) for a, b in zip(names, names[1:])])
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", QuantizationWarning)
        compiled = compile_graph(graph, _loihi(20), {"x": (rng.random((30, 2, 1, 8, 8)) < 0.4).astype(np.float32)})
    x = (rng.random((40, 2, 1, 8, 8)) < 0.4).astype(np.float32)
    _, ref = assert_bit_exact(compiled.program, compiled.qgraph, {"x": np.concatenate([np.zeros_like(x[:1]), x[:-1]])})
    spikes, u, v = lava.run(*lava_network(compiled.qgraph), {"x": x})
    assert {q.kind for q in compiled.qgraph.populations.values()} == {"lif", "pool"}
    for name in compiled.qgraph.populations:
        assert spikes[name].any(), name
        np.testing.assert_array_equal(ref.spikes[name].reshape(spikes[name].shape), spikes[name], err_msg=f"spikes of {name}")
        np.testing.assert_array_equal(ref.membrane[name].reshape(v[name].shape), v[name], err_msg=f"v of {name}")
        np.testing.assert_array_equal(ref.current[name].reshape(u[name].shape), u[name], err_msg=f"u of {name}")


def test_quantized_parameters_fit_lavas_registers():
    rng = np.random.default_rng(3)
    graph = random_network(rng, 12, 30, 4, recurrent=True, cuba=True, bias=True)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", QuantizationWarning)
        q = compile_graph(graph, load_target("loihi"), {"x": (rng.random((30, 2, 12)) < 0.4).astype(np.float32)}).qgraph
    for pop in q.populations.values():
        assert np.all(pop.threshold % 64 == 0) and 64 <= pop.threshold.min() and pop.threshold.max() >> 6 <= 131071
        mant, exp = _mantissa_exponent(np.asarray(pop.bias))
        assert np.array_equal(mant << exp, pop.bias) and np.all(np.abs(mant) <= 4096)
        assert 1 <= pop.decay <= 4096 and 0 <= pop.current_decay <= 4095
    for p in q.projections:
        assert p.shift >= 0 and -128 <= p.weight.min() and p.weight.max() <= 127


def test_loihi_cites_every_number():
    """Every key the file writes has an inline source and a [sources] entry, and it writes every [neuron] field
    (keys it leaves out of other tables take their defaults: tables that grow keep older files valid)."""
    target, data = load_target("loihi"), tomllib.loads(_TEXT)
    written = {f"{section}.{key}" for section, table in data.items() if isinstance(table, dict) and section != "sources" for key in table}
    assert {p for p in field_paths() if p.startswith("neuron.")} <= written
    assert [p for p in sorted(written) if target.source(p) is None] == []
    section, commented = "", set()
    for line in _TEXT.splitlines():
        if m := re.match(r"\[(\w+)\]", line):
            section = m.group(1)
        elif section != "sources" and (m := re.match(r"(\w+)\s*=.*#\s*(.+)", line)):
            commented.add(f"{section}.{m.group(1)}")
    assert commented == written
    lava_keys = [k for k, v in data["sources"]["neuron"].items() if not v.startswith("choice")]
    assert len(lava_keys) >= 25 and all("lava-nc 0.10.0" in target.sources[f"neuron.{k}"] for k in lava_keys)


_NEW_KEYS = ("membrane_range", "current_overflow", "current_range", "input_shift", "threshold_shift", "bias_exponent_max", "decay_min",
             "current_decay_max")


def test_generic_core_keeps_its_meaning(tmp_path: Path):
    """generic-core sets the new keys to their defaults: without them it loads to the same neuron."""
    path = _write(tmp_path, _variant(**{f"neuron__{k}": ... for k in _NEW_KEYS}, **{f"sources__neuron__{k}": ... for k in _NEW_KEYS}))
    assert load_target(path).neuron == load_target("generic-core").neuron


@pytest.mark.parametrize("changes, expected", [
    ({"membrane_range": "symmetric", "overflow": "wrap"}, 'neuron.membrane_range = "symmetric" has 2\\*\\*state_bits - 1 values'),
    ({"current_overflow": "wrap", "current_range": "symmetric"}, "neuron.current_range"),
    ({"threshold_shift": 7}, "neuron.threshold_bits = 18 \\+ 7 is wider than state_bits = 24; use at most 17"),
    ({"bias_exponent_max": 12}, "neuron.bias_bits = 13 \\+ 12 is wider"),
    ({"decay_min": 5000}, "neuron.decay_min = 5000 is above the largest multiplicative decay, 4096"),
    ({"current_range": "lower"}, 'neuron.current_range = "lower" is not allowed; use one of "twos_complement", "symmetric", "lower_open"'),
    ({"input_shift": 17}, "neuron.input_shift = 17 is out of range; use an integer in 0..16"),
    ({"accumulation": "saturate_per_event"}, 'neuron.input_shift = 6 shifts the summed input, which accumulation = "saturate_per_event" never forms'),
])
def test_bad_loihi_options_are_one_line_errors(tmp_path: Path, changes, expected):
    data = tomllib.loads(_TEXT)
    data["neuron"].update(changes)
    assert re.search(expected, _error(tmp_path, data)), _error(tmp_path, data)


def test_params_outside_the_mantissa_formats_are_refused():
    from snnmap.hw_models.neuron import NeuronParams

    spec = load_target("loihi").neuron
    spec.check_params(NeuronParams(decay=1, threshold=64 * 7, bias=-3 << 7))
    with pytest.raises(SnnmapError, match="not a multiple of 2\\*\\*6"):
        spec.check_params(NeuronParams(decay=1, threshold=100, bias=0))
    with pytest.raises(SnnmapError, match="no 13-bit mantissa times 2\\*\\*0..7"):
        spec.check_params(NeuronParams(decay=1, threshold=64, bias=4097))
    with pytest.raises(SnnmapError, match="decay = 0 is out of range.*1..4096"):
        spec.check_params(NeuronParams(decay=0, threshold=64, bias=0))
    assert spec.round_bias(np.array([4097.0, 4095.0, -5000.0, 1e9])).tolist() == [4096.0, 4095.0, -5000.0, 524160.0]


def test_the_paper_network_compiles_and_verifies_on_loihi(tmp_path, capsys):
    from snnmap.cli import main
    from snnmap.demo import MODEL, bundled

    assert main(["targets"]) == 0
    assert "\nloihi: 128 cores/chip" in capsys.readouterr().out
    out = tmp_path / "loihi"
    assert main(["compile", str(bundled(MODEL)), "--target", "loihi", "--calibration-frames", "8", "-o", str(out)]) == 0
    assert "SOPs per frame" in capsys.readouterr().out
    assert main(["verify", str(out), "--frames", "8", "--seed", "2"]) == 0
    assert capsys.readouterr().out.startswith("bit-exact: yes (")


def test_the_paper_network_on_loihi_matches_lava():
    """The bundled LidarSNN compiled onto loihi: simulator, reference and Lava's formulas agree
    on every spike of every layer, with the kinematics as the graded integers snnmap quantized."""
    from snnmap.demo import MODEL, bundled, load_frames
    from snnmap.encoding import quantize_input
    from snnmap.frontends import load_graph

    calibration, evaluation = load_frames()
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", QuantizationWarning)
        compiled = compile_graph(load_graph(bundled(MODEL)), load_target("loihi"), {k: v[:8, :2] for k, v in calibration.items()})
    frames = {k: v[:12] for k, v in evaluation.items()}
    late = {k: np.concatenate([np.zeros_like(v[:1]), v[:-1]]) for k, v in frames.items()}
    _, ref = assert_bit_exact(compiled.program, compiled.qgraph, late)
    graded = {k: quantize_input(compiled.qgraph.inputs[k], v, 1) for k, v in frames.items()}
    spikes, u, v = lava.run(*lava_network(compiled.qgraph), graded)
    for name in compiled.qgraph.populations:
        np.testing.assert_array_equal(ref.spikes[name].reshape(spikes[name].shape), spikes[name], err_msg=f"spikes of {name}")
        np.testing.assert_array_equal(ref.membrane[name].reshape(v[name].shape), v[name], err_msg=f"v of {name}")
        np.testing.assert_array_equal(ref.current[name].reshape(u[name].shape), u[name], err_msg=f"u of {name}")
    assert all(spikes[name].any() for name in spikes)


def test_programs_from_before_the_new_keys_load_unchanged():
    """A compiled folder embeds its target's tables; one written before the keys existed has none of them."""
    from snnmap.hw_models.target import target_from_data, target_to_data

    data = target_to_data(load_target("generic-core"))
    for key in _NEW_KEYS:
        del data["neuron"][key], data["sources"][f"neuron.{key}"]
    assert target_from_data(data, "old program.json").neuron == load_target("generic-core").neuron


def test_decays_beyond_lavas_offsets_move_to_the_limit_with_a_warning():
    rng = np.random.default_rng(5)
    nodes = {"x": ir.Input((4,)), "fc": ir.Linear((rng.standard_normal((3, 4)) * 2).astype(np.float32)),
             "lif": ir.LIF(_f(0.0), _f(1.0), _f(1.0), alpha_syn=_f(1.0)), "y": ir.Output()}
    graph = Graph(nodes, [Edge("x", "fc"), Edge("fc", "lif"), Edge("lif", "y")])
    with pytest.warns(QuantizationWarning) as caught:
        q = compile_graph(graph, load_target("loihi"), {"x": (rng.random((20, 2, 4)) < 0.5).astype(np.float32)}).qgraph
    messages = " ".join(str(w.message) for w in caught)
    assert "alpha 0 becomes 0.000244141, the smallest membrane decay" in messages
    assert "alpha 1 becomes 0.999756, the largest current decay" in messages
    assert (q.populations["lif"].decay, q.populations["lif"].current_decay) == (1, 4095)
