"""Xylo Audio 2's design rules: the network shape its one SNN core takes, as Rockpool's mapper states it.

The chip has one spike input of up to 16 channels, a hidden pool of current-based LIF neurons
(two synaptic currents each, input and recurrent weight memories) and an output pool of
LIF neurons with one current, fed by the hidden pool only. Each weight memory applies one left
shift to all its weights. Each rule takes the quantized network and returns None, or one line
naming the rule, the layer and the fix; :data:`DESIGN_RULES` lists them in the order they are
checked. The pool sizes and memory capacities are target data and are checked by the compiler.
"""

from __future__ import annotations

from snnmap.chips import base as chip_rules
from snnmap.compilers.qgraph import Projection, QGraph

_KINDS = {"readout": "an LI readout", "pool": "a max pool"}
_FIXES = {"readout": "make it a LIF with a synaptic current (alpha_syn) and read its output spikes",
          "pool": "drop the pool; Xylo takes Linear layers only"}


def _rule(name: str, text: str) -> str:
    return f"xylo-audio2 rule {name}: {text}"


def _outputs(qgraph: QGraph) -> set[str]:
    return set(qgraph.outputs.values())


def memory_of(qgraph: QGraph, p: Projection) -> str:
    """The weight memory that holds ``p``: "in" (from the input), "out" (into the output) or "rec" (hidden to hidden)."""
    return "in" if p.src in qgraph.inputs else "out" if p.dst in _outputs(qgraph) else "rec"


one_spike_input = chip_rules.one_spike_input("xylo-audio2", "Xylo takes one spike input of up to 16 channels")


def one_output_population(qgraph: QGraph) -> str | None:
    """Every network output is read from one population."""
    outputs = sorted(_outputs(qgraph))
    if len(outputs) == 1:
        return None
    return _rule("one_output_population", f"the network's outputs come from layers {', '.join(map(repr, outputs))}; Xylo reads "
                                          "one output population; drive every output from one layer")


def current_based_lif(qgraph: QGraph) -> str | None:
    """Every population is a LIF with a synaptic current (an LI readout or a max pool is not)."""
    for name, pop in qgraph.populations.items():
        if pop.kind == "lif" and pop.current_decay is not None:
            continue
        what = _KINDS.get(pop.kind, "a LIF without a synaptic current")
        fix = _FIXES.get(pop.kind, "train it with a synaptic current (alpha_syn)")
        return _rule("current_based_lif", f"layer {name!r} ({what}) is not a LIF with a synaptic current; Xylo neurons are "
                                          f"current-based LIFs; {fix}")
    return None


def synaptic_currents(qgraph: QGraph) -> str | None:
    """Hidden neurons have at most 2 synaptic currents, output neurons 1."""
    outputs = _outputs(qgraph)
    for name, pop in qgraph.populations.items():
        most = 1 if name in outputs else 2
        if pop.currents > most:
            return _rule("synaptic_currents", f"layer {name!r} has {pop.currents} synaptic currents; Xylo's hidden neurons have 2, "
                                              f"its output neurons 1; feed it through at most {most}")
    return None


def linear_weights_only(qgraph: QGraph) -> str | None:
    """Every projection is a Linear (dense) weight matrix."""
    for p in qgraph.projections:
        if p.op != "linear":
            what = "a convolution" if p.op == "conv2d" else "a sum pool"
            return _rule("linear_weights_only", f"layer {p.layer!r} is {what}; Xylo takes Linear weights only; "
                                                "flatten the input and use Linear layers")
    return None


def outputs_read_hidden_only(qgraph: QGraph) -> str | None:
    """The output population reads hidden neurons only and feeds nothing."""
    outputs = _outputs(qgraph)
    for p in qgraph.projections:
        if p.src in outputs:
            return _rule("outputs_read_hidden_only", f"layer {p.layer!r} reads the output layer {p.src!r}; Xylo's output neurons "
                                                     "feed nothing; read it from a hidden layer instead")
        if p.dst in outputs and p.src in qgraph.inputs:
            return _rule("outputs_read_hidden_only", f"layer {p.layer!r} feeds the output layer {p.dst!r} from the input {p.src!r}; "
                                                     "Xylo's outputs read hidden neurons only; put a hidden layer between them")
    return None


def one_weight_shift_per_memory(qgraph: QGraph) -> str | None:
    """The projections stored in one weight memory (input, recurrent, output) share one weight shift."""
    shifts: dict[str, dict[int, str]] = {"in": {}, "rec": {}, "out": {}}
    for p in qgraph.projections:
        shifts[memory_of(qgraph, p)].setdefault(p.shift, p.layer)
    for memory, layers in shifts.items():
        if len(layers) > 1:
            named = ", ".join(f"{layer!r} {shift}" for shift, layer in sorted(layers.items()))
            return _rule("one_weight_shift_per_memory", f"layers {named} need different weight shifts in Xylo's {memory} weight memory, "
                                                        "which has one; compile with neuron.weight_exponent = \"memory\" (as xylo-audio2 does)")
    return None


DESIGN_RULES = (one_spike_input, one_output_population, current_based_lif, synaptic_currents, linear_weights_only,
                outputs_read_hidden_only, one_weight_shift_per_memory)
