"""Partitioning: assign neurons to cores within every per-core budget.

Neurons are visited population by population, conv maps in spatial-major order (row,
column, then channel), so that a core holds a band of the map with all its channels and
an input pixel's synapses land on as few cores as possible. Cores are filled greedily:
each takes the longest run of the next neurons that keeps within its neuron count,
synapse memory (``synapses * (weight_bits + synapse_index_bits)``) and distinct input
axons. Spikes are multicast, so the traffic cost is the hypergraph connectivity
``sum over sources of rate * (destination cores - 1)``; routing entries per core
(one per source neuron and destination core) are checked against the fan-out and
routing-memory budgets after a fill, which is redone with fewer neurons per core for
the layers of a core over budget.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass

import numpy as np
from scipy import sparse

from snnmap.compilers.objectives import OBJECTIVES, Objective, interleaved_order, lower_bound, pools_beside_sources, stripes
from snnmap.compilers.qgraph import QGraph
from snnmap.compilers.synapses import NeuronIndex, Synapses
from snnmap.compilers.whole_layers import map_whole_layers
from snnmap.errors import SnnmapError
from snnmap.hw_models.target import Target


class PartitionError(SnnmapError):
    """The network, or one of its layers, does not fit the target."""


@dataclass(frozen=True, eq=False)
class Partition:
    """Neuron-to-core assignment, the multicast routes, and per-core resource use."""

    core_of: np.ndarray  # int32 [N]
    cores: int
    route_indptr: np.ndarray  # int64 [S + 1]: routes of source s are route_core[route_indptr[s]:route_indptr[s+1]]
    route_core: np.ndarray  # int32 [R]: a destination core of the source
    route_synapses: np.ndarray  # int32 [R]: synapses of the source on that core
    route_nonzero: np.ndarray  # int32 [R]: of those, with a non-zero weight
    core_neurons: np.ndarray  # [cores]
    core_synapses: np.ndarray  # [cores] stored synapses (spike and dense)
    core_axons: np.ndarray  # [cores] distinct input axons
    core_routes: np.ndarray  # [cores] routing entries (source on the core x destination core)
    connectivity_cost: float  # sum over population sources of rate * (destination cores - 1)
    core_slot: np.ndarray | None = None  # [cores] the physical core (chip * cores_per_chip + index) the mapper chose; None: placement chooses
    objective: str = ""  # what the partition optimised (snnmap.compilers.objectives)
    lower_bound: int = 0  # fewest cores any partition needs
    bound_resource: str = ""  # the resource that sets the bound


def partition_order(qgraph: QGraph, index: NeuronIndex) -> np.ndarray:
    """Global neuron ids in the order cores are filled."""
    parts = []
    for name, pop in qgraph.populations.items():
        ids = np.arange(pop.size).reshape(pop.shape)
        if ids.ndim == 3:
            ids = ids.transpose(1, 2, 0)
        parts.append(ids.ravel() + index.offsets[name])
    return np.concatenate(parts)


def _fan_in(qgraph: QGraph, index: NeuronIndex, synapses: Synapses, position: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Fan-in rows in partition order: ``(indptr [N+1], sources)``, each row's sources in
    increasing id; dense inputs count as sources with ids ``S + k``. One in-place sort of
    ``row << bits | source`` keys, built and read back in chunks."""
    bits = int(index.sources + sum(port.size for port in qgraph.inputs.values() if port.encoding == "dense") - 1).bit_length()
    dense = list(_dense_projections(qgraph, index))
    key = np.empty(synapses.count + sum(p.weight.size for p, _ in dense), np.int64)
    for lo, hi in _chunks(synapses.indptr):
        span = slice(synapses.indptr[lo], synapses.indptr[hi])
        np.left_shift(position[synapses.target[span]], np.int64(bits), out=key[span])
        key[span] |= np.repeat(np.arange(lo, hi, dtype=np.int64), np.diff(synapses.indptr[lo:hi + 1]))
    cursor = synapses.count
    for p, offset in dense:
        out, columns = p.weight.shape
        cols = np.arange(columns) if p.src_index is None else p.src_index
        block = (position[np.arange(out) + index.offsets[p.dst]].astype(np.int64)[:, None] << bits | (cols + offset)[None, :]).ravel()
        key[cursor:cursor + block.size] = block
        cursor += block.size
    key.sort()
    indptr = np.searchsorted(key, np.arange(index.neurons + 1, dtype=np.int64) << bits)
    sources = np.empty(key.size, np.int32)
    for start in range(0, key.size, _CHUNK):
        np.bitwise_and(key[start:start + _CHUNK], (1 << bits) - 1, out=sources[start:start + _CHUNK], casting="unsafe")
    return indptr, sources


_CHUNK = 1 << 18  # entries per chunk of a per-synapse temporary (a few MB: in cache)


def _chunks(indptr: np.ndarray):
    """``(lo, hi)`` ranges of CSR rows holding about ``_CHUNK`` entries each."""
    bounds = np.unique(np.append(np.searchsorted(indptr, np.arange(0, indptr[-1], _CHUNK), side="right") - 1, indptr.size - 1))
    return zip(bounds[:-1].tolist(), bounds[1:].tolist())


def _dense_projections(qgraph: QGraph, index: NeuronIndex):
    """``(projection, id of its input's first column)`` of every dense input projection; input ids start at ``S``."""
    offset = index.sources
    for name, port in qgraph.inputs.items():
        if port.encoding != "dense":
            continue
        for p in qgraph.projections:
            if p.src == name:
                yield p, offset
        offset += port.size


def _layer_of(qgraph: QGraph, index: NeuronIndex, neuron: int) -> tuple[str, int]:
    for name in qgraph.populations:
        if index.offsets[name] <= neuron < index.offsets[name] + index.sizes[name]:
            return name, neuron - index.offsets[name]
    raise AssertionError(neuron)


@dataclass(frozen=True)
class _Fill:
    assignment: np.ndarray  # core per partition position
    axons: np.ndarray
    synapses: np.ndarray
    limit: list[str]  # the budget that ended each core


class _TooManyRoutes(Exception):
    def __init__(self, core: int, routes: int, bits: int):
        self.core, self.routes, self.bits = core, routes, bits


def partition(qgraph: QGraph, index: NeuronIndex, synapses: Synapses, target: Target, rates: np.ndarray,
              objective: Objective = "energy") -> Partition:
    """Assign every neuron to a core for ``objective`` (see :mod:`snnmap.compilers.objectives`);
    ``rates`` are spikes per step per source id (length S).

    Routing entries depend on where the targets land, so they are checked after a fill;
    a core over its fan-out budget caps its layers' neurons per core in proportion and the
    fill is redone (at most a few times)."""
    if objective not in OBJECTIVES:
        raise PartitionError(f"objective {objective!r} is not one of {', '.join(OBJECTIVES)}; pick one of them")
    if target.whole_layers:
        part = _whole_layer_partition(qgraph, index, synapses, target, rates)
        return dataclasses.replace(part, objective="whole layers", lower_bound=part.cores, bound_resource="the target's whole-layer rules")
    if target.core.conv_weight_storage != "expanded":
        raise PartitionError(f"target {target.name!r} stores convolution kernels shared but lets layers span cores; snnmap counts shared "
                             "kernels only for whole layers: set core.split_layers = false, or conv_weight_storage = \"expanded\"")
    order = partition_order(qgraph, index)
    layer_of = _layer_of_neurons(qgraph, index)
    bits = synapse_bits(qgraph, index, synapses, target)
    bound, resource = lower_bound(index.neurons, int(bits.sum()), target)
    if objective == "latency":
        part = _striped(qgraph, index, synapses, target, rates, order, layer_of, bound)
    elif objective == "energy":
        part = _fewest_packets(energy_candidates(qgraph, index, synapses, target, rates), index, rates)
    else:
        part = _fill_in_order(qgraph, index, synapses, target, rates, order, layer_of)
        if part.cores > bound:
            packed = _fill_in_order(qgraph, index, synapses, target, rates, interleaved_order(order, bits, layer_of, target), layer_of)
            part = packed if packed.cores < part.cores else part
    return dataclasses.replace(part, objective=part.objective or objective, lower_bound=bound, bound_resource=resource)


def energy_candidates(qgraph: QGraph, index: NeuronIndex, synapses: Synapses, target: Target, rates: np.ndarray) -> dict[str, Partition]:
    """The fills the energy objective chooses from: ``"bands"`` (every layer in spatial-major
    order) and, where the network has max pools and that fill fits, ``"pools beside sources"``
    (every pool window, the conv neurons a pool neuron ORs, gathered with its pool neuron, so a
    conv band and its pool band share a core where they fit)."""
    order = partition_order(qgraph, index)
    layer_of = _layer_of_neurons(qgraph, index)
    candidates = {"bands": _fill_in_order(qgraph, index, synapses, target, rates, order, layer_of)}
    is_pool = np.array([pop.kind == "pool" for pop in qgraph.populations.values()])[layer_of]
    if is_pool.any():
        source = np.repeat(np.arange(index.sources, dtype=np.int32), np.diff(synapses.indptr))
        beside = pools_beside_sources(order, source, synapses.target, is_pool)
        try:
            candidates["pools beside sources"] = _fill_in_order(qgraph, index, synapses, target, rates, beside, layer_of)
        except PartitionError:  # the bands fit; this layout does not
            pass
    return candidates


def expected_packets(part: Partition, index: NeuronIndex, rates: np.ndarray) -> tuple[float, float]:
    """(packets per step, of those to another core than the sender's) at the calibration
    ``rates``: one packet per spike and destination core; every host packet is remote."""
    route_source = np.repeat(np.arange(index.sources), np.diff(part.route_indptr))
    sender = np.where(route_source < index.neurons, part.core_of[np.minimum(route_source, index.neurons - 1)], -1)
    rate = rates[route_source]
    return float(rate.sum()), float(rate[sender != part.route_core].sum())


def _fewest_packets(candidates: dict[str, Partition], index: NeuronIndex, rates: np.ndarray) -> Partition:
    """The bands, unless another candidate sends no more packets and fewer of them to other
    cores: packets are known before placement, hops only after it, so no packet is traded for
    a hop that placement might not save."""
    best = candidates["bands"]
    packets, remote = expected_packets(best, index, rates)
    for part in candidates.values():
        more, far = expected_packets(part, index, rates)
        if more <= packets and far < remote:
            best, packets, remote = part, more, far
    return best


def _layer_of_neurons(qgraph: QGraph, index: NeuronIndex) -> np.ndarray:
    """Population number of every neuron (global id)."""
    return np.repeat(np.arange(len(qgraph.populations)), [index.sizes[n] for n in qgraph.populations])


def synapse_bits(qgraph: QGraph, index: NeuronIndex, synapses: Synapses, target: Target) -> np.ndarray:
    """Synapse memory every neuron takes on its core, in bits: its stored synapses (spike-driven
    and dense-input) x (weight_bits + synapse_index_bits)."""
    stored = np.bincount(synapses.target, minlength=index.neurons) + _dense_columns(qgraph, index)
    return stored * (target.neuron.weight_bits + target.core.synapse_index_bits)


def _dense_columns(qgraph: QGraph, index: NeuronIndex) -> np.ndarray:
    """Stored weights of dense (real-valued) input layers per neuron: one per input column."""
    columns = np.zeros(index.neurons, np.int64)
    for p in qgraph.projections:
        if p.src in qgraph.inputs and qgraph.inputs[p.src].encoding == "dense":
            rows, width = p.weight.shape
            columns[index.offsets[p.dst]:index.offsets[p.dst] + rows] += width
    return columns


def _fill_in_order(qgraph: QGraph, index: NeuronIndex, synapses: Synapses, target: Target, rates: np.ndarray, order: np.ndarray,
                   layer_of: np.ndarray) -> Partition:
    core = target.core
    position = np.empty(index.neurons, np.int32)
    position[order] = np.arange(index.neurons, dtype=np.int32)
    indptr, sources = _fan_in(qgraph, index, synapses, position)
    layer_at = layer_of[order]
    caps = np.full(len(qgraph.populations), core.neurons_per_core)
    for _ in range(8):
        fill = _fill(qgraph, index, target, order, indptr, sources, caps[layer_at])
        core_of = np.empty(index.neurons, np.int32)
        core_of[order] = fill.assignment
        try:
            budgets = [core] * len(fill.axons)
            return _routes(index, synapses, target, rates, core_of, budgets, fill.axons, fill.synapses)
        except _TooManyRoutes as exc:
            over = exc
            layers = np.unique(layer_at[fill.assignment == over.core])
            held = int(np.sum(fill.assignment == over.core))
            budget = min(core.max_fanout / over.routes, core.routing_memory_bits / max(over.bits, 1))
            if held == 1:
                break
            caps[layers] = np.minimum(caps[layers], max(1, int(held * budget * 0.95)))
    raise PartitionError(
        f"core {over.core} needs {over.routes:,} routing entries ({over.bits:,} bits), {target.name} allows {core.max_fanout:,} entries "
        f"and {core.routing_memory_bits:,} bits per core, even with fewer neurons per core; its neurons reach too many cores: "
        "use a target with more fan-out or narrow the layers they feed")


def _striped(qgraph: QGraph, index: NeuronIndex, synapses: Synapses, target: Target, rates: np.ndarray, order: np.ndarray,
             layer_of: np.ndarray, bound: int) -> Partition:
    """Every layer striped over all cores of the fewest chips on which the stripes keep every
    budget; the energy fill, marked so, where no chip count does."""
    per_chip = target.chip.cores_per_chip
    for chips in range(math.ceil(bound / per_chip), target.chip.max_chips + 1):
        _, core_of = np.unique(stripes(order, layer_of, chips * per_chip), return_inverse=True)
        try:
            return assigned(qgraph, index, synapses, target, rates, core_of.astype(np.int32))
        except PartitionError:
            continue
    part = _fill_in_order(qgraph, index, synapses, target, rates, order, layer_of)
    return dataclasses.replace(part, objective="energy (stripes over every core break a budget)")


def assigned(qgraph: QGraph, index: NeuronIndex, synapses: Synapses, target: Target, rates: np.ndarray, core_of: np.ndarray) -> Partition:
    """The partition that puts neuron i on core ``core_of[i]`` (cores 0..max, e.g. an outside
    partitioner's), with its routes; PartitionError names the first per-core budget it breaks."""
    core = target.core
    cores = int(core_of.max()) + 1
    axons, stored = _usage(qgraph, index, synapses, core_of, cores)
    use = {"neurons": (np.bincount(core_of, minlength=cores), core.neurons_per_core),
           "synapse bits": (stored * (target.neuron.weight_bits + core.synapse_index_bits), core.synapse_memory_bits),
           "input axons": (axons, core.max_input_axons)}
    for name, (used, limit) in use.items():
        if used.max() > limit:
            raise PartitionError(f"core {int(used.argmax())} holds {int(used.max()):,} {name}, a {target.name} core allows {limit:,}; "
                                 "assign fewer neurons to it")
    try:
        return _routes(index, synapses, target, rates, core_of, [core] * cores, axons, stored)
    except _TooManyRoutes as over:
        raise PartitionError(f"core {over.core} needs {over.routes:,} routing entries ({over.bits:,} bits), a {target.name} core allows "
                             f"{core.max_fanout:,} entries and {core.routing_memory_bits:,} bits; spread the sources on it over more cores") from None


def _usage(qgraph: QGraph, index: NeuronIndex, synapses: Synapses, core_of: np.ndarray, cores: int) -> tuple[np.ndarray, np.ndarray]:
    """(distinct input axons, stored synapses) per core: spike sources and dense input columns."""
    source = np.repeat(np.arange(index.sources, dtype=np.int64), np.diff(synapses.indptr))
    on = core_of[synapses.target].astype(np.int64)
    axons = np.bincount(np.unique(on * index.sources + source) // index.sources, minlength=cores)
    stored = np.bincount(on, minlength=cores)
    for p in qgraph.projections:
        if p.src in qgraph.inputs and qgraph.inputs[p.src].encoding == "dense":
            rows, width = p.weight.shape
            on_dense = core_of[index.offsets[p.dst]:index.offsets[p.dst] + rows]
            stored += np.bincount(on_dense, minlength=cores) * width
            axons += (np.bincount(on_dense, minlength=cores) > 0) * width
    return axons, stored


def _fill(qgraph: QGraph, index: NeuronIndex, target: Target, order: np.ndarray, indptr: np.ndarray, sources: np.ndarray,
          cap: np.ndarray) -> _Fill:
    """Greedy fill in partition order; ``cap[i]``: most neurons a core may hold when it starts at position i."""
    core = target.core
    bits_per_synapse = target.neuron.weight_bits + core.synapse_index_bits
    row_synapses = np.diff(indptr)
    assignment = np.empty(index.neurons, np.int32)
    core_axons, core_synapses, core_limit = [], [], []
    start = 0
    while start < index.neurons:
        stop = min(start + int(cap[start]), index.neurons)
        window = sources[indptr[start]:indptr[stop]]
        entry_rows = np.repeat(np.arange(stop - start), row_synapses[start:stop])
        _, first = np.unique(window, return_index=True)
        axons = np.cumsum(np.bincount(entry_rows[first], minlength=stop - start))
        memory = np.cumsum(row_synapses[start:stop]) * bits_per_synapse
        fits = (axons <= core.max_input_axons) & (memory <= core.synapse_memory_bits)
        take = int(np.argmin(fits)) if not fits.all() else stop - start
        if take == stop - start:
            capped = stop - start == int(cap[start])
            core_limit.append("none" if not capped else "neurons" if int(cap[start]) == core.neurons_per_core else "fan-out")
        else:
            core_limit.append("input axons" if axons[take] > core.max_input_axons else "synapse memory")
        if take == 0:
            name, local = _layer_of(qgraph, index, int(order[start]))
            raise PartitionError(
                f"layer {name!r} cannot fit one neuron on a core: neuron {local} needs {int(axons[0]):,} input axons and "
                f"{int(memory[0]):,} synapse bits, a {target.name} core offers {core.max_input_axons:,} axons and "
                f"{core.synapse_memory_bits:,} bits; reduce the layer's fan-in (smaller kernels or a narrower input) or use a target with larger cores")
        assignment[start:start + take] = len(core_axons)
        core_axons.append(int(axons[take - 1]))
        core_synapses.append(int(row_synapses[start:start + take].sum()))
        start += take
    cores = len(core_axons)
    if cores > target.chip.max_cores:
        first_core = np.concatenate([[0], np.flatnonzero(np.diff(assignment)) + 1])  # partition position where each core starts
        layer_of_core = np.searchsorted([index.offsets[n] for n in qgraph.populations], order[first_core], side="right") - 1
        names = list(qgraph.populations)
        per_layer = np.bincount(layer_of_core, minlength=len(names))
        biggest = int(np.argmax(per_layer))
        limits = [core_limit[c] for c in np.flatnonzero(layer_of_core == biggest)]
        limit = max(set(limits), key=limits.count)
        binding = {"fan-out": "the fan-out budget (core.max_fanout routing entries and core.routing_memory_bits per core: each "
                              "core's neurons may reach only so many cores, so fewer neurons fit)"}.get(limit, f"{limit} per core")
        fix = ("use a target with more fan-out (core.max_fanout, core.routing_memory_bits) or narrow the layers it feeds" if limit == "fan-out"
               else "allow more chips (chip.max_chips), use larger cores, or shrink the largest layers")
        raise PartitionError(
            f"the network needs {cores:,} cores but {target.name} offers {target.chip.max_cores:,} "
            f"({target.chip.max_chips} chip{'s' if target.chip.max_chips > 1 else ''} x {target.chip.cores_per_chip} cores); layer "
            f"{names[biggest]!r} alone takes {int(per_layer[biggest]):,}, limited by {binding}; {fix}")
    return _Fill(assignment, np.array(core_axons), np.array(core_synapses), core_limit)


def _whole_layer_partition(qgraph: QGraph, index: NeuronIndex, synapses: Synapses, target: Target, rates: np.ndarray) -> Partition:
    assignment, budgets = map_whole_layers(qgraph, target)
    used = sorted(set(assignment.values()))
    core_of = np.empty(index.neurons, np.int32)
    for name, slot in assignment.items():
        core_of[index.offsets[name]:index.offsets[name] + index.sizes[name]] = used.index(slot)
    cores = len(used)
    axons, stored = _usage(qgraph, index, synapses, core_of, cores)
    channels = sum(port.size for port in qgraph.inputs.values())
    if target.chip.input_channels and channels > target.chip.input_channels:
        raise PartitionError(f"the network has {channels:,} input channels, {target.name} takes {target.chip.input_channels:,}; "
                             "narrow the input layer")
    chosen = [budgets[slot] for slot in used]
    for c, core in enumerate(chosen):
        if axons[c] > core.max_input_axons:
            names = ", ".join(n for n, slot in assignment.items() if slot == used[c])
            raise PartitionError(f"core {used[c]} ({names}) reads {int(axons[c]):,} distinct sources, {target.name} allows {core.max_input_axons:,} "
                                 "input axons there; narrow the layers feeding it")
    part = _routes(index, synapses, target, rates, core_of, chosen, axons, stored)
    return dataclasses.replace(part, core_slot=np.asarray(used, np.int32))


def _routes(index, synapses, target, rates, core_of, budgets, core_axons, core_synapses) -> Partition:
    cores = len(budgets)
    unique, counts, nonzero = [], [], []
    for lo, hi in _chunks(synapses.indptr):  # synapses are sorted by source: each chunk of rows is grouped on its own
        span = slice(synapses.indptr[lo], synapses.indptr[hi])
        # key = (source * cores + destination core) * 2 + (weight == 0): sorting groups the routes, the low bit counts zeros
        key = np.repeat(np.arange(lo, hi, dtype=np.int64) * (2 * cores), np.diff(synapses.indptr[lo:hi + 1]))
        key += core_of[synapses.target[span]].astype(np.int64) << 1
        key |= synapses.weight[span] == 0
        key.sort()
        pair = key >> 1
        starts = np.flatnonzero(np.concatenate([[True], pair[1:] != pair[:-1]])) if key.size else np.zeros(0, np.int64)
        unique.append(pair[starts])
        counts.append(np.diff(np.append(starts, key.size)).astype(np.int32))
        nonzero.append(np.add.reduceat(1 - (key & 1), starts).astype(np.int32) if starts.size else np.zeros(0, np.int32))
    unique = np.concatenate(unique) if unique else np.zeros(0, np.int64)
    counts = np.concatenate(counts) if counts else np.zeros(0, np.int32)
    nonzero = np.concatenate(nonzero) if nonzero else np.zeros(0, np.int32)
    route_source, route_core = unique // cores, (unique % cores).astype(np.int32)
    route_indptr = np.concatenate([[0], np.cumsum(np.bincount(route_source, minlength=index.sources))])
    on_core = route_source < index.neurons
    core_routes = np.bincount(core_of[route_source[on_core]], minlength=cores)
    routing_bits = core_routes * np.array([b.routing_entry_bits for b in budgets], np.int64)
    over = np.flatnonzero((core_routes > np.array([b.max_fanout for b in budgets])) | (routing_bits > np.array([b.routing_memory_bits for b in budgets])))
    if over.size:
        worst = int(over[np.argmax(core_routes[over])])
        raise _TooManyRoutes(worst, int(core_routes[worst]), int(routing_bits[worst]))
    destinations = np.diff(route_indptr)[: index.neurons]
    cost = float(np.sum(rates[: index.neurons] * np.maximum(destinations - 1, 0)))
    return Partition(core_of, cores, route_indptr, route_core, counts, nonzero, np.bincount(core_of, minlength=cores),
                     core_synapses, core_axons, core_routes, cost)


def core_traffic(partition: Partition, index: NeuronIndex, rates: np.ndarray) -> sparse.csr_array:
    """Expected packets per step from core i to core j (one packet per source and destination core), sparse."""
    route_source = np.repeat(np.arange(index.sources), np.diff(partition.route_indptr))
    on_core = route_source < index.neurons
    src_core = partition.core_of[route_source[on_core]]
    shape = (partition.cores, partition.cores)
    return sparse.csr_array((rates[route_source[on_core]].astype(np.float64), (src_core, partition.route_core[on_core])), shape=shape)
