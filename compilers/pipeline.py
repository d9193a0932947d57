"""The compiler: one explicit list of passes from a float Graph to a Program.

    fold -> lower -> retime -> check leaks -> (check fit) -> quantize -> expand synapses -> partition
         -> check event order -> (share weight exponents -> quantize -> expand synapses) -> check design rules
         -> place -> build program

The two checks refuse, before calibration, what the target cannot hold: a leak its neurons
cannot represent, and (on a target that maps whole layers) layers that fit no core. Where a
target's weight memories each hold one exponent (``weight_exponent = "memory"``, Xylo), the
partition says which projections share a memory, and they are quantized again with its
exponent (weights only shrink, so the partition still holds). The final quantized network
then meets the design rules of the chip the target names (:mod:`snnmap.chips.registry`).

Each pass is a plain function; after each one the pipeline checks the value it made
and, on failure, names the pass and the passes that ran before it.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping
from dataclasses import dataclass

import numpy as np
import pandas as pd
from tqdm.auto import tqdm

from snnmap.chips.registry import check_design_rules
from snnmap.compilers.fold import fold
from snnmap.compilers.lower import lower
from snnmap.compilers.memory import shared_shifts
from snnmap.compilers.objectives import Objective
from snnmap.compilers.partition import Partition, core_traffic, partition
from snnmap.compilers.placement import Placement, place
from snnmap.compilers.program import Program, build_program
from snnmap.compilers.qgraph import Encoding, QGraph, SpikingGraph
from snnmap.compilers.quantize import check_leaks, quantization_summary, quantize, retime
from snnmap.compilers.synapses import NeuronIndex, Synapses, build_synapses
from snnmap.compilers.whole_layers import check_fit
from snnmap.errors import InternalError, SnnmapError
from snnmap.hw_models.neuron import NeuronParams
from snnmap.hw_models.target import Target
from snnmap.ir import nodes as ir
from snnmap.ir.graph import Graph
from snnmap.reports.counting import synapse_count
from snnmap.reference import IntegerRun, run_float, run_reference


class PassError(InternalError):
    """A compiler pass produced an inconsistent value, or failed with an exception that is not
    a user error: a bug, not bad input."""


@dataclass(frozen=True, eq=False)
class Compiled:
    """Everything the passes made; ``program`` is what gets written and simulated;
    ``folded`` is the graph that lowering read."""

    folded: Graph
    spiking: SpikingGraph
    qgraph: QGraph
    quantization: pd.DataFrame
    index: NeuronIndex
    synapses: Synapses
    rates: np.ndarray  # spikes per step per source id on the calibration inputs
    partition: Partition
    placement: Placement
    program: Program


def input_encodings(graph: Graph, calibration: Mapping[str, np.ndarray], max_events: int = 1) -> dict[str, Encoding]:
    """Each input's encoding: as the model declares it (``graph.metadata["input_encodings"]``),
    else "spikes" when all its calibration values are event counts the target takes (0 or 1;
    whole numbers >= 0 where ``max_events`` > 1, the chip clipping any above it) and "dense" otherwise."""
    declared = dict(graph.metadata.get("input_encodings", {}))

    def events(values: np.ndarray) -> bool:
        return bool(np.all((values >= 0) & (values <= (1 if max_events == 1 else np.inf)) & (values == np.round(values))))

    return {name: declared.get(name) or ("spikes" if events(np.asarray(calibration[name])) else "dense") for name in graph.input_names}


def source_rates(index: NeuronIndex, qgraph: QGraph, run: IntegerRun, calibration: Mapping[str, np.ndarray]) -> np.ndarray:
    """Mean spikes per step of every source id (population neurons, then spike inputs)."""
    rates = np.zeros(index.sources)
    values = {**run.spikes, **{n: np.asarray(calibration[n]) for n, p in qgraph.inputs.items() if p.encoding == "spikes"}}
    for name, value in values.items():
        offset = index.offsets[name]
        rates[offset:offset + index.sizes[name]] = value.reshape(-1, index.sizes[name]).mean(axis=0)
    return rates


def cnn_macs(graph: Graph, spiking: SpikingGraph) -> dict[str, int]:
    """MACs per step of the CNN twin, per population: the border-aware synapses of the
    Conv2d and Linear layers that feed it (pooling is comparisons, not MACs)."""
    shapes = graph.shapes()
    macs = {}
    for name in spiking.populations:
        layers = {p.layer for p in spiking.into(name)}
        total = 0
        for layer in layers:
            node = graph.nodes[layer]
            if isinstance(node, (ir.Conv2d, ir.Linear)):
                (src,) = graph.inputs_of(layer)[0]
                total += synapse_count(node, shapes[src], shapes[layer])
        macs[name] = total
    return macs


def _check_qgraph(q: QGraph) -> None:
    spec = q.spec
    for p in q.projections:
        if p.weight.min() < spec.weight_min or p.weight.max() > spec.weight_max or np.any(p.weight != np.rint(p.weight)):
            raise PassError(f"projection {p.name!r} has weights outside the {spec.weight_bits}-bit range")
    for pop in q.populations.values():
        for threshold, bias in ((pop.threshold.min(), pop.bias.min()), (pop.threshold.max(), pop.bias.max())):
            spec.check_params(NeuronParams(pop.decay, int(threshold), int(bias)))
        if np.any(pop.threshold % spec.threshold_step) or not spec.bias_representable(pop.bias):
            raise PassError(f"population {pop.name!r} has a threshold or bias the target's mantissa and exponent formats cannot hold")
        for decay in pop.current_decays:
            spec.check_current_decay(decay)


def _check_partition(part: Partition, target: Target) -> None:
    slots = np.arange(part.cores) if part.core_slot is None else part.core_slot
    budgets = np.array([core.neurons_per_core for core in target.core_budget(slots)])
    if np.any(part.core_neurons > budgets) or part.core_of.min() < 0:
        raise PassError("a core holds more neurons than the target allows")


def check_event_order(qgraph: QGraph, part: Partition, index: NeuronIndex) -> None:
    """Under per-event saturation the order of a neuron's input events changes its current, and
    the spec orders them by source; a chip fixes that order only for sources on one core (Xylo's
    one SNN core), so a population fed by spikes from several cores is refused."""
    if qgraph.spec.accumulation != "saturate_per_event":
        return
    for name in qgraph.populations:
        sources = {p.src for p in qgraph.into(name) if p.src in qgraph.populations}
        cores = sorted({int(c) for src in sources for c in np.unique(part.core_of[index.offsets[src]:index.offsets[src] + index.sizes[src]])})
        if len(cores) > 1:
            raise SnnmapError(f"population {name!r} receives spikes from {len(cores)} cores ({', '.join(map(str, cores))}); under per-event "
                              "saturation their order is the chip's arrival order, which snnmap does not model; map its sources onto one core")


def _check_program(program: Program) -> None:
    if program.synapse_indptr[-1] != program.synapse_target.size or program.route_indptr[-1] != program.route_core.size:
        raise PassError("the program's CSR tables are inconsistent")


def compile_graph(graph: Graph, target: Target, calibration: Mapping[str, np.ndarray], *, seed: int = 0, progress: bool = False,
                  objective: Objective = "energy") -> Compiled:
    """Run every pass on ``graph`` for ``target``, calibrating on ``calibration`` ``{input: [T, B, ...]}``,
    partitioning for ``objective`` (see :mod:`snnmap.compilers.objectives`); ``progress`` shows a bar on a terminal."""
    with tqdm(total=11 + target.whole_layers + 3 * (target.neuron.weight_exponent == "memory"), desc="compile", disable=None if progress else True, leave=False) as bar:
        return _run_passes(graph, target, calibration, seed, bar, objective)


def _run_passes(graph: Graph, target: Target, calibration: Mapping[str, np.ndarray], seed: int, bar, objective: Objective) -> Compiled:
    done: list[str] = []

    def run(name: str, function: Callable, *args, check: Callable | None = None, **kwargs):
        bar.set_postfix_str(name)
        try:
            value = function(*args, **kwargs)
            if check is not None:
                check(value)
        except SnnmapError:
            raise
        except Exception as exc:
            after = f" after {', '.join(done)}" if done else ""
            raise PassError(f"pass {name!r} failed{after}: {type(exc).__name__}: {exc}") from exc
        done.append(name)
        bar.update()
        return value

    folded = run("fold", fold, graph, check=Graph.shapes)
    spiking = run("lower", lower, folded, input_encodings(folded, calibration, target.neuron.max_input_events))
    spiking = run("retime", retime, spiking, target.neuron)
    run("check leaks", check_leaks, spiking, target.neuron)
    if target.whole_layers:
        run("check fit", check_fit, spiking, target)
    float_run = run_float(spiking, calibration, target.neuron)
    qgraph = run("quantize", quantize, spiking, target, calibration, float_run, check=_check_qgraph)
    index = NeuronIndex.of(qgraph)

    def integer_side(q: QGraph) -> tuple[IntegerRun, Synapses, np.ndarray]:
        """The reference run on the calibration frames, the expanded synapses and the source rates of ``q``."""
        ran = run_reference(q, calibration)
        return ran, run("expand synapses", build_synapses, q, index), source_rates(index, q, ran, calibration)

    integer_run, synapses, rates = integer_side(qgraph)
    part = run("partition", partition, qgraph, index, synapses, target, rates, objective, check=lambda p: _check_partition(p, target))
    run("check event order", check_event_order, qgraph, part, index)
    if target.neuron.weight_exponent == "memory":  # each weight memory holds one exponent: the largest its projections need
        slots = np.arange(part.cores) if part.core_slot is None else part.core_slot
        shifts = run("share weight exponents", shared_shifts, qgraph, part.core_of, index.offsets, target.core_budget(slots))
        if any(shifts[p.name] != p.shift for p in qgraph.projections if p.name in shifts):
            qgraph = run("quantize", quantize, spiking, target, calibration, float_run, shifts, check=_check_qgraph)
            integer_run, synapses, rates = integer_side(qgraph)
    run("check design rules", check_design_rules, qgraph, target)
    summary = quantization_summary(spiking, qgraph, calibration, float_run, integer_run)  # of the final qgraph: its warnings once
    hop_costs = (target.energy.hop_east_west_pj, target.energy.hop_north_south_pj)
    placement = run("place", place, core_traffic(part, index, rates), target.chip, seed=seed, hop_costs=hop_costs, slots=part.core_slot)
    layers = {name: sorted({p.layer for p in spiking.into(name)}) for name in spiking.populations}
    metadata = {"layers": layers, "cnn_macs_per_step": cnn_macs(graph, spiking), "calibration_steps": int(next(iter(calibration.values())).shape[0]),
                "calibration_batch": int(next(iter(calibration.values())).shape[1]), **dict(qgraph.metadata),
                "partition": {"objective": part.objective, "lower_bound": part.lower_bound, "bound_resource": part.bound_resource,
                              "connectivity_cost": part.connectivity_cost}}
    program = run("build program", build_program, qgraph, index, synapses, part, placement, target, metadata, check=_check_program)
    return Compiled(folded, spiking, qgraph, summary, index, synapses, rates, part, placement, program)
