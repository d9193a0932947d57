"""Xylo Audio 2 (SYNS61201): what target data cannot say, its configuration and its vendor simulator.

:func:`xylo_configuration` turns a QGraph quantized for a Xylo-like neuron spec into the
integer configuration of the chip's one core: input weights ``[inputs, hidden, 2]``,
recurrent weights ``[hidden, hidden, 2]`` (hidden-to-hidden projections, feed-forward
between hidden layers included), output weights ``[hidden, outputs]``, one weight shift per
memory, and per neuron dashes (shift decays), thresholds and biases. Hidden neurons are
the non-output populations in order, each flattened, as the NeuronSpec orders sources.
A hidden neuron's synapse k is snnmap's synaptic current k (a LIF with ``currents = 2``);
a hidden layer with one current uses synapse 0 and leaves synapse 1 empty.

:func:`run_xylosim` drives SynSense's XyloSim (pip package ``xylosim``, the ``xylo``
extra) on that configuration the way Rockpool 3.1's ``XyloSim.from_specification`` does,
without samna, and returns every step's spikes and final states.

:data:`CHIP` is the chip module the ``xylo-audio2`` target names: Xylo's design rules
(:mod:`snnmap.chips.xylo_rules`, checked at compile time) and the ``xylosim`` simulator.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from snnmap.chips.base import ChipModule, check_rules
from snnmap.chips.xylo_rules import DESIGN_RULES, memory_of
from snnmap.compilers.qgraph import QGraph
from snnmap.encoding import check_inputs, quantize_input
from snnmap.errors import SnnmapError
from snnmap.reference import IntegerRun

INSTALL = "pip install 'snnmap[xylo]' (or pip install xylosim==0.1.3; it builds with a C++ compiler)"


@dataclass(frozen=True, eq=False)
class XyloConfiguration:
    """The integer configuration of one Xylo core (the names of Rockpool's specification)."""

    weights_in: np.ndarray  # int [inputs, hidden, 2]
    weights_rec: np.ndarray  # int [hidden, hidden, 2]
    weights_out: np.ndarray  # int [hidden, outputs]
    shift_in: int
    shift_rec: int
    shift_out: int
    dash_mem: np.ndarray  # [hidden]
    dash_syn: np.ndarray  # [hidden, 2], synapses 0 and 1
    threshold: np.ndarray  # [hidden]
    bias: np.ndarray  # [hidden]
    dash_mem_out: np.ndarray  # [outputs]
    dash_syn_out: np.ndarray  # [outputs]
    threshold_out: np.ndarray  # [outputs]
    bias_out: np.ndarray  # [outputs]
    hidden: tuple[tuple[str, int], ...]  # (population, first hidden index) in order
    output: str


@dataclass(frozen=True, eq=False)
class XyloRecord:
    """What XyloSim did: spike counts ``[T, hidden]`` and ``[T, outputs]``; membranes and
    synaptic currents ``[T, hidden]`` / ``[T, outputs]`` at the end of each step."""

    hidden_spikes: np.ndarray
    output_spikes: np.ndarray
    hidden_membrane: np.ndarray
    hidden_current: np.ndarray  # [T, 2, hidden]: synapses 0 and 1
    output_membrane: np.ndarray
    output_current: np.ndarray


def xylo_configuration(qgraph: QGraph) -> XyloConfiguration:
    """The Xylo configuration of ``qgraph``; a one-line SnnmapError naming the first of Xylo's design rules it breaks."""
    check_rules(DESIGN_RULES, qgraph)
    (port,) = qgraph.inputs.values()
    (output,) = set(qgraph.outputs.values())
    hidden, cursor = [], 0
    for name, pop in qgraph.populations.items():
        if name != output:
            hidden.append((name, cursor))
            cursor += pop.size
    first = dict(hidden)
    n_in, n_out = port.size, qgraph.populations[output].size
    weights = {"in": np.zeros((n_in, cursor, 2), np.int64), "rec": np.zeros((cursor, cursor, 2), np.int64), "out": np.zeros((cursor, n_out), np.int64)}
    shifts: dict[str, set[int]] = {"in": set(), "rec": set(), "out": set()}
    for p in qgraph.projections:
        memory = memory_of(qgraph, p)
        shifts[memory].add(p.shift)
        columns = np.arange(p.weight.shape[1]) if p.src_index is None else p.src_index
        pre = columns + (first[p.src] if memory != "in" else 0)
        if memory == "out":
            weights["out"][np.ix_(pre, np.arange(n_out))] += p.weight.T.astype(np.int64)
        else:
            post = first[p.dst] + np.arange(p.weight.shape[0])
            weights[memory][np.ix_(pre, post, [p.current])] += p.weight.T.astype(np.int64)[:, :, None]
    flat = lambda name, field: np.broadcast_to(getattr(qgraph.populations[name], field), qgraph.populations[name].shape).ravel()  # noqa: E731
    per_hidden = lambda field: np.concatenate([flat(n, field) for n, _ in hidden]) if hidden else np.zeros(0, np.int64)  # noqa: E731
    per_hidden_const = lambda field: np.concatenate([np.full(qgraph.populations[n].size, getattr(qgraph.populations[n], field)) for n, _ in hidden])  # noqa: E731
    dashes = lambda pop: (pop.current_decays + (0,))[:2]  # noqa: E731  (an unused synapse 1 keeps dash 0)
    dash_syn = np.concatenate([np.tile(dashes(qgraph.populations[n]), (qgraph.populations[n].size, 1)) for n, _ in hidden]) if hidden else np.zeros((0, 2), np.int64)
    out_pop = qgraph.populations[output]
    return XyloConfiguration(
        weights["in"], weights["rec"], weights["out"], *(next(iter(shifts[m]), 0) for m in ("in", "rec", "out")),
        per_hidden_const("decay"), dash_syn, per_hidden("threshold"), per_hidden("bias"),
        np.full(n_out, out_pop.decay), np.full(n_out, out_pop.current_decay), flat(output, "threshold"), flat(output, "bias"),
        tuple(hidden), output)


def _synapse_lists(xv2, weights: np.ndarray) -> list[list]:
    """Per pre-synaptic neuron, its non-zero synapses as XyloSynapse(post, synapse, weight), synapse 0 first."""
    return [[xv2.XyloSynapse(int(post), syn, int(weights[pre, post, syn])) for syn in range(weights.shape[2])
             for post in np.flatnonzero(weights[pre, :, syn])] for pre in range(weights.shape[0])]


def run_xylosim(config: XyloConfiguration, raster: np.ndarray) -> XyloRecord:
    """Run XyloSim from zero state on input events ``raster [T, inputs]`` (counts; the chip clips at 15)."""
    try:
        import xylosim.v2 as xv2
    except ImportError:
        raise SnnmapError(f"xylosim is not installed; {INSTALL}") from None
    hidden, outputs = config.weights_rec.shape[0], config.weights_out.shape[1]
    synapses = (_synapse_lists(xv2, config.weights_in), _synapse_lists(xv2, config.weights_rec), _synapse_lists(xv2, config.weights_out[:, :, None]))
    ints = lambda a: [int(x) for x in a]  # noqa: E731
    layer = xv2.XyloLayer(
        synapses_in=synapses[0], synapses_rec=synapses[1], synapses_out=synapses[2], aliases=[[] for _ in range(hidden)],
        threshold=ints(config.threshold), threshold_out=ints(config.threshold_out),
        has_bias=bool(np.any(config.bias) or np.any(config.bias_out)), bias=ints(config.bias), bias_out=ints(config.bias_out),
        weight_shift_inp=config.shift_in, weight_shift_rec=config.shift_rec, weight_shift_out=config.shift_out,
        dash_mem=ints(config.dash_mem), dash_mem_out=ints(config.dash_mem_out),
        dash_syns=[[int(d) for d in pair] for pair in config.dash_syn], dash_syns_out=[[int(d)] for d in config.dash_syn_out], name="snnmap")
    output_spikes = np.asarray(layer.evolve(np.minimum(raster, 255).astype(int).tolist()), np.int64).reshape(-1, outputs)  # synapses stays alive: XyloLayer holds raw pointers into it
    per_step = lambda record, n: np.asarray(record, np.int64).reshape(n, -1).T  # noqa: E731
    return XyloRecord(np.asarray(layer.rec_recurrent_spikes, np.int64).reshape(-1, hidden), output_spikes,
                      per_step(layer.rec_v_mem, hidden), np.stack([per_step(layer.rec_i_syn, hidden), per_step(layer.rec_i_syn2, hidden)], axis=1),
                      per_step(layer.rec_v_mem_out, outputs), per_step(layer.rec_i_syn_out, outputs))


def xylosim_run(qgraph: QGraph, inputs: dict[str, np.ndarray]) -> IntegerRun:
    """Run ``qgraph`` on XyloSim, one sample at a time from zero state, as an :class:`IntegerRun`
    (spike counts of every step, final membranes and currents) to compare with snnmap's simulator."""
    check_inputs(qgraph.inputs, inputs, qgraph.spec.max_input_events)
    config = xylo_configuration(qgraph)
    (port,) = qgraph.inputs.values()
    events = quantize_input(port, np.asarray(inputs[port.name]), qgraph.spec.max_input_events)
    steps, batch = events.shape[:2]
    records = [run_xylosim(config, events[:, b].reshape(steps, -1)) for b in range(batch)]
    spikes, membrane, current = {}, {}, {}
    pools = [(name, first, "hidden") for name, first in config.hidden] + [(config.output, 0, "output")]
    for name, first, pool in pools:
        shape = qgraph.populations[name].shape
        cut = lambda a: a[..., first:first + int(np.prod(shape))]  # noqa: E731
        spikes[name] = np.stack([cut(getattr(r, f"{pool}_spikes")) for r in records], axis=1).reshape(steps, batch, *shape).astype(qgraph.spec.spike_dtype)
        membrane[name] = np.stack([cut(getattr(r, f"{pool}_membrane")[-1]) for r in records]).reshape(batch, *shape)
        currents = qgraph.populations[name].currents
        final = [getattr(r, f"{pool}_current")[-1] for r in records]  # hidden: [2, hidden], synapses 0 and 1
        current[name] = np.stack([cut(c if pool == "output" else c[:currents] if currents > 1 else c[0]) for c in final]).reshape(batch, *(currents,) * (currents > 1), *shape)
    return IntegerRun(spikes, membrane, {name: 0 for name in spikes}, {}, current)


CHIP = ChipModule("xylo-audio2", DESIGN_RULES, {"xylosim": xylosim_run})
