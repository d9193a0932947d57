"""The compiler's fast paths against their definitions: synapse rows by source, fan-in by target."""

import warnings

import numpy as np
from hypothesis import HealthCheck, given, settings

from conftest import examples
from snnmap.compilers.fold import fold
from snnmap.compilers.lower import lower
from snnmap.compilers import partition
from snnmap.compilers.partition import _fan_in, partition_order
from snnmap.compilers.pipeline import input_encodings
from snnmap.compilers.quantize import quantize, retime
from snnmap.compilers.synapses import NeuronIndex, Synapses, build_synapses
from synapse_expansion import expand
from snnmap.hw_models import load_target
from snnmap.ir import nodes as ir
from snnmap.ir.graph import Edge, Graph
from snnmap.reference import run_float
from test_sim_equivalence import random_networks


def sorted_expansion(qgraph, index: NeuronIndex) -> Synapses:
    """The definition: every spike projection expanded, concatenated in projection order, stably sorted by source id."""
    parts = [p for p in qgraph.projections if not (p.src in qgraph.inputs and qgraph.inputs[p.src].encoding == "dense")]
    expanded = [expand(p, qgraph.source_shape(p.src), qgraph.populations[p.dst].shape, np.int16) for p in parts]
    source = np.concatenate([s + index.offsets[p.src] for p, (s, _, _) in zip(parts, expanded)]).astype(np.int32)
    target = np.concatenate([t + index.offsets[p.dst] for p, (_, t, _) in zip(parts, expanded)]).astype(np.int32)
    weight = np.concatenate([w for _, _, w in expanded])
    shift = np.concatenate([np.full(s.size, p.shift, np.int8) for p, (s, _, _) in zip(parts, expanded)])
    current = np.concatenate([np.full(s.size, p.current, np.int8) for p, (s, _, _) in zip(parts, expanded)])
    order = np.argsort(source, kind="stable")
    indptr = np.concatenate([[0], np.cumsum(np.bincount(source, minlength=index.sources))])
    return Synapses(indptr, target[order], weight[order], shift[order], current[order] if current.any() else None)


def _quantized(graph, calibration, target=None):
    target = target or load_target("generic-core")
    spiking = retime(lower(fold(graph), input_encodings(graph, calibration)), target.neuron)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        return quantize(spiking, target, calibration, run_float(spiking, calibration, target.neuron))


def _assert_same_synapses(qgraph):
    index = NeuronIndex.of(qgraph)
    fast, definition = build_synapses(qgraph, index), sorted_expansion(qgraph, index)
    for name in ("indptr", "target", "weight", "shift", "current"):
        a, b = getattr(fast, name), getattr(definition, name)
        assert (a is None and b is None) or (a.dtype == b.dtype and np.array_equal(a, b)), name
    return index, fast


def _assert_fan_in_groups_rows(qgraph, index, synapses):
    """Fan-in rows in partition order hold each target's sources (as a multiset; dense columns included)."""
    position = np.empty(index.neurons, np.int32)
    position[partition_order(qgraph, index)] = np.arange(index.neurons, dtype=np.int32)
    indptr, sources = _fan_in(qgraph, index, synapses, position)
    rows = np.repeat(np.arange(index.neurons), np.diff(indptr))
    spike_rows = position[synapses.target]
    spike_sources = np.repeat(np.arange(index.sources), np.diff(synapses.indptr))
    expected = np.lexsort((spike_sources, spike_rows))
    keep = sources < index.sources
    got = np.lexsort((sources[keep], rows[keep]))
    assert np.array_equal(rows[keep][got], spike_rows[expected]) and np.array_equal(sources[keep][got], spike_sources[expected])
    assert indptr[-1] == sources.size


@settings(max_examples=examples(40), deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(case=random_networks())
def test_synapse_rows_and_fan_in_match_their_definitions_on_random_networks(case):
    graph, calibration, _ = case
    qgraph = _quantized(graph, calibration)
    index, synapses = _assert_same_synapses(qgraph)
    _assert_fan_in_groups_rows(qgraph, index, synapses)


def test_synapse_rows_with_repeated_channels_crops_and_strides(monkeypatch):
    """A Concat of a layer with itself (repeated source channels and columns), a strided dilated conv, pooling;
    the fan-in's keys built in chunks of a few entries."""
    monkeypatch.setattr(partition, "_CHUNK", 7)
    rng = np.random.default_rng(3)
    f = lambda v: np.asarray(v, np.float32)  # noqa: E731
    lif = lambda: ir.LIF(alpha=f(0.5), gain=f(1.0), v_threshold=f(0.5))  # noqa: E731
    nodes = {"image": ir.Input((2, 9, 7)), "conv": ir.Conv2d(rng.standard_normal((3, 2, 3, 3)).astype(np.float32), None, 2, 2, 2),
             "lif": lif(), "cat": ir.Concat(), "mix": ir.Conv2d(rng.standard_normal((2, 6, 3, 1)).astype(np.float32), None, 1, (1, 0)),
             "mix_lif": lif(), "pool": ir.SumPool2d(2), "pool_lif": lif(), "flat": ir.Flatten(), "flat2": ir.Flatten(), "cat2": ir.Concat(),
             "fc": ir.Linear(rng.standard_normal((4, 2 * 2 * 5 * 4)).astype(np.float32), None), "fc_lif": lif(), "out": ir.Output(), "out2": ir.Output()}
    edges = [Edge("image", "conv"), Edge("conv", "lif"), Edge("lif", "cat", 0), Edge("lif", "cat", 1), Edge("cat", "mix"), Edge("mix", "mix_lif"),
             Edge("mix_lif", "pool"), Edge("pool", "pool_lif"), Edge("mix_lif", "flat"), Edge("mix_lif", "flat2"), Edge("flat", "cat2", 0),
             Edge("flat2", "cat2", 1), Edge("cat2", "fc"), Edge("fc", "fc_lif"), Edge("fc_lif", "out"), Edge("pool_lif", "out2")]
    graph = Graph(nodes, edges)
    calibration = {"image": (rng.random((4, 2, 2, 9, 7)) < 0.5).astype(np.float32)}
    qgraph = _quantized(graph, calibration)
    assert any(p.src_index is not None for p in qgraph.projections)
    index, synapses = _assert_same_synapses(qgraph)
    _assert_fan_in_groups_rows(qgraph, index, synapses)
