"""Whole-layer mapping: every population on one core, for chips whose cores differ.

Used when a target's cores do not split layers (Xylo's neuron pools, Speck's nine cores).
The physical cores are the target's core groups on each of up to ``chip.max_chips`` chips.
A core *fits* a set of populations when it may hold each of them (``holds``), holds no
more than ``layers_per_core`` of them, their neuron entries (its ``neuron_layout``) fit
``neurons_per_core``, their biased output channels fit ``bias_entries``, every projection
into them has a memory for its source kind, and each memory's entries (its layout) fit its
capacity.

- One layer per core (every group has ``layers_per_core = 1``): the assignment is a
  minimum-cost bipartite matching of populations to the cores that fit them (scipy's
  ``linear_sum_assignment``), the cost of a pair being the entries its core leaves unused
  (neuron memory plus weight memories). It finds an assignment whenever one exists, and
  among those the tightest, which keeps the large cores free.
- Otherwise: first fit, populations in topological order, each onto the first core (by
  index) that still fits it together with what the core holds already.

Then each core's neurons may send to at most ``max_destination_cores`` other cores.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Sequence
from typing import Any

import numpy as np
from scipy.optimize import linear_sum_assignment

from snnmap.compilers.memory import describe, has_bias, memory_for, neuron_entries, projection_entries, source_kind
from snnmap.compilers.qgraph import QGraph
from snnmap.errors import SnnmapError
from snnmap.hw_models.target import Core, Target

_UNFIT = 1e18


class WholeLayerError(SnnmapError):
    """No core, or no assignment, fits the network's layers."""


def _role(qgraph: QGraph, name: str) -> str:
    return "output" if name in set(qgraph.outputs.values()) else "hidden"


def core_load(qgraph: QGraph, target: Target, core: Core, held: list[str]) -> tuple[int, list[int], str | None]:
    """(neuron entries, entries per weight memory, the first reason ``held`` does not fit, with its fix, or None)."""
    neurons, used, problems = _load(qgraph, target, core, held)
    return neurons, used, problems[0][1] if problems else None


def memory_use(qgraph: QGraph, target: Target, held: Sequence[Sequence[str]], budgets: Sequence[Core]) -> list[dict[str, Any]]:
    """Per core ``c``, the entries the fit check (:func:`core_load`) counts for the populations
    ``held[c]`` on the core with budget ``budgets[c]``: ``{"neuron_entries": int, "weight_entries":
    [int, one per memory of budgets[c].weight_memories(target.neuron.weight_bits)]}``."""
    use = []
    for names, core in zip(held, budgets, strict=True):
        neurons, used, _ = _load(qgraph, target, core, list(names))
        use.append({"neuron_entries": int(neurons), "weight_entries": [int(u) for u in used]})
    return use


def _load(qgraph: QGraph, target: Target, core: Core, held: list[str]) -> tuple[int, list[int], list[tuple[float, str]]]:
    """(neuron entries, entries per weight memory, [(needed / available, reason)] of every budget ``held`` breaks)."""
    weight_bits = target.neuron.weight_bits
    memories = core.weight_memories(weight_bits)
    used = [0] * len(memories)
    neurons = sum(neuron_entries(qgraph.populations[n].shape, core.neuron_layout) for n in held)
    local = set(held)
    problems: list[tuple[float, str]] = []
    for name in held:
        role = _role(qgraph, name)
        if core.holds not in ("any", role):
            problems.append((np.inf, f"its {core.holds} cores cannot hold {'an' if role == 'output' else 'a'} {role} layer"))
        for p in qgraph.into(name):
            kind = source_kind(qgraph, p, local)
            m = memory_for(core, weight_bits, kind)
            if m is None:
                takes = ", ".join(sorted({x.sources for x in memories}))
                problems.append((np.inf, f"no weight memory of the core takes synapses from {kind} sources ({p.src!r} -> {name!r}; it takes {takes}); "
                                         "connect the layer only to sources that core reads"))
                continue
            used[m] += projection_entries(qgraph, p, memories[m].layout)
    if core.layers_per_core and len(held) > core.layers_per_core:
        problems.append((np.inf, f"a core holds at most {core.layers_per_core} layer{'s' if core.layers_per_core > 1 else ''}"))
    if neurons > core.neurons_per_core:
        problems.append((neurons / core.neurons_per_core,
                         f"needs {neurons:,} neuron entries, the core has {core.neurons_per_core:,}; narrow the layer or use a larger target"))
    biases = sum(qgraph.populations[n].shape[0] for n in held if has_bias(qgraph, n))
    if core.bias_entries and biases > core.bias_entries:
        problems.append((biases / core.bias_entries,
                         f"needs {biases:,} bias entries, the core has {core.bias_entries:,}; narrow the layer or train it without a bias"))
    for memory, entries in zip(memories, used):
        if entries > memory.entries:
            problems.append((entries / max(memory.entries, 1), f"needs {entries:,} entries in {describe(memory)}; narrow the layer or use a larger target"))
    return neurons, used, problems


def _slack(qgraph: QGraph, target: Target, core: Core, name: str) -> float:
    neurons, used, reason = core_load(qgraph, target, core, [name])
    if reason:
        return _UNFIT
    memories = core.weight_memories(target.neuron.weight_bits)
    return float(core.neurons_per_core - neurons + sum(m.entries - u for m, u in zip(memories, used)))


def map_whole_layers(qgraph: QGraph, target: Target) -> tuple[dict[str, int], list[Core]]:
    """Population -> physical core (chip * cores_per_chip + core index), and the physical cores' budgets."""
    slots = target.chip.cores_per_chip * target.chip.max_chips
    budgets = target.core_budget(np.arange(slots))
    names = list(qgraph.populations)
    if all(g.core.layers_per_core == 1 for g in target.core_groups):
        cost = np.array([[_slack(qgraph, target, budgets[c], n) for c in range(slots)] for n in names])
        _refuse_unfit(qgraph, target, names, cost, budgets)
        if len(names) > slots:
            raise WholeLayerError(f"the network has {len(names)} layers but {target.name} holds one layer per core on {slots} cores; "
                                  "merge or remove layers")
        rows, cols = linear_sum_assignment(cost)
        if np.any(cost[rows, cols] >= _UNFIT):
            raise WholeLayerError(f"no assignment of the network's {len(names)} layers to {target.name}'s {slots} cores fits every layer "
                                  "(each fits some core, but not all at once); shrink the largest layers")
        assignment = {names[r]: int(c) for r, c in zip(rows, cols)}
    else:
        assignment = {}
        for name in names:
            for c in range(slots):
                held = [n for n, at in assignment.items() if at == c]
                if core_load(qgraph, target, budgets[c], [*held, name])[2] is None:
                    assignment[name] = c
                    break
            else:
                raise WholeLayerError(_unfit(qgraph, target, name, budgets, assignment))
    _check_destinations(qgraph, target, assignment, budgets)
    return assignment, budgets


def _reason(qgraph: QGraph, target: Target, name: str, budgets: list[Core], assignment: dict[str, int]) -> str:
    """Why no core takes ``name``: the broken budget of the core that comes closest (the smallest
    needed / available), among the cores that may hold its kind of layer (all cores if none may)."""
    eligible = [c for c, core in enumerate(budgets) if core.holds in ("any", _role(qgraph, name))] or list(range(len(budgets)))
    problems = [max(_load(qgraph, target, budgets[c], [n for n, at in assignment.items() if at == c] + [name])[2]) for c in eligible]
    return min(problems)[1]


def _narrowed(qgraph: QGraph, name: str, width: int) -> QGraph:
    """``qgraph`` with population ``name`` cut to its first ``width`` output channels (features) and the weights into it
    (a recurrent projection onto itself also loses the inputs from the cut neurons)."""
    pop = qgraph.populations[name]

    def cut(p):
        if p.dst != name or p.op == "sumpool":
            return p
        return dataclasses.replace(p, weight=p.weight[:width, :width] if p.src == name else p.weight[:width])

    projections = tuple(cut(p) for p in qgraph.projections)
    populations = {**qgraph.populations, name: dataclasses.replace(pop, shape=(width, *pop.shape[1:]))}
    return dataclasses.replace(qgraph, populations=populations, projections=projections)


def widest_fit(qgraph: QGraph, target: Target, name: str, budgets: list[Core]) -> int:
    """The most output channels (features) of layer ``name`` that fit some core on its own (0: none).

    Every entry count grows with the width, so a binary search finds it."""
    def fits(width: int) -> bool:
        narrow = _narrowed(qgraph, name, width)
        return any(core_load(narrow, target, core, [name])[2] is None for core in budgets)

    lo, hi = 0, qgraph.populations[name].shape[0]
    while lo < hi:
        mid = (lo + hi + 1) // 2
        lo, hi = (mid, hi) if fits(mid) else (lo, mid - 1)
    return lo


def _unfit(qgraph: QGraph, target: Target, name: str, budgets: list[Core], assignment: dict[str, int]) -> str:
    """The one-line refusal of a layer that fits no core, with the widest version of it that would fit alone."""
    reason = _reason(qgraph, target, name, budgets, assignment)
    widest = widest_fit(qgraph, target, name, budgets) if "narrow the layer" in reason else 0
    hint = f"; the widest {name!r} that fits a core has {widest:,} of its {qgraph.populations[name].shape[0]:,} output channels" if widest else ""
    return f"layer {name!r} fits no core of {target.name}: {reason}{hint}"


def check_fit(network, target: Target) -> None:
    """Before quantization, on the float network: refuse layers that fit no core, or no
    assignment, so that the resource verdict comes before any neuron-format refusal. A sparse
    memory counts no entries here (they depend on the integer weights); the partition checks
    it again on the quantized network."""
    shapes_only = dataclasses.replace(network, projections=tuple(dataclasses.replace(p, weight=np.zeros_like(p.weight)) for p in network.projections))
    map_whole_layers(shapes_only, target)


def _refuse_unfit(qgraph: QGraph, target: Target, names: list[str], cost: np.ndarray, budgets: list[Core]) -> None:
    for i, name in enumerate(names):
        if np.all(cost[i] >= _UNFIT):
            raise WholeLayerError(_unfit(qgraph, target, name, budgets, {}))


def _check_destinations(qgraph: QGraph, target: Target, assignment: dict[str, int], budgets: list[Core]) -> None:
    for core in sorted(set(assignment.values())):
        limit = budgets[core].max_destination_cores
        if not limit:
            continue
        sources = {n for n, c in assignment.items() if c == core}
        destinations = {assignment[p.dst] for p in qgraph.projections if p.src in sources} - {core}
        if len(destinations) > limit:
            raise WholeLayerError(f"core {core} ({', '.join(sorted(sources))}) sends to {len(destinations)} cores, {target.name} allows "
                                  f"{limit}; feed at most {limit} layers from one layer")
