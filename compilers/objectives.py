"""What a partition optimises: the lower bound on cores, and the neuron orders and stripes behind each objective.

- ``energy`` (the default): layer by layer in spatial-major order, each core the longest run
  that fits. Neighbouring neurons share their sources, so spikes reach few cores: the fewest
  packets and hops, at the price of memory-bound layers packed onto few, busy cores. The same
  fill with every max-pool window gathered with its pool neuron (:func:`pools_beside_sources`)
  keeps conv spikes on their core; it is taken where it sends no more packets and fewer to
  other cores.
- ``cores``: the same fill on an order that interleaves the neurons of memory-bound layers
  (whose full core of neurons would overflow the synapse memory) with light ones, so that
  each core is full on neurons and memory at once, each memory-bound layer on cores of its
  own; it reaches the lower bound where the budgets allow it.
- ``latency``: every layer striped over all cores of the chips the network needs: core j
  holds the j-th band of every layer, so each layer's work, which sets a wave's time (and,
  pipelined, each core's share of the step), is spread as thin as the cores allow.

The lower bound on cores is the largest of ceil(neurons / neurons_per_core) and
ceil(stored synapse bits / synapse_memory_bits): no partition can use fewer.
"""

from __future__ import annotations

import math
from typing import Literal

import numpy as np

from snnmap.hw_models.target import Target

Objective = Literal["energy", "cores", "latency"]
OBJECTIVES: tuple[str, ...] = ("energy", "cores", "latency")


def lower_bound(neurons: int, stored_bits: int, target: Target) -> tuple[int, str]:
    """(fewest cores any partition needs, the resource that sets it: "neurons" or "synapse memory")."""
    core = target.core
    bounds = {"neurons": math.ceil(neurons / core.neurons_per_core), "synapse memory": math.ceil(stored_bits / core.synapse_memory_bits)}
    resource = max(bounds, key=bounds.get)
    return max(bounds[resource], 1), resource


def interleaved_order(order: np.ndarray, bits: np.ndarray, layer_of: np.ndarray, target: Target) -> np.ndarray:
    """``order`` with the neurons of memory-bound layers spread among the light ones.

    ``bits[i]`` is neuron i's synapse bits, ``layer_of[i]`` its layer. Core by core: the most
    heavy neurons (next in order, of one layer) that still leave room for light ones to fill
    the core's neuron count within its synapse memory, then those light neurons. A heavy layer
    starts a core of its own: every source feeding it sends one packet and holds one routing
    entry per core the layer spans, so a layer run on from the last one's tail costs its
    sources a route each (the wide network's pool3 -> fc1: 5 routes instead of 4, over the
    fan-out budget)."""
    core = target.core
    slots, capacity = core.neurons_per_core, core.synapse_memory_bits
    mean = np.bincount(layer_of, weights=bits) / np.maximum(np.bincount(layer_of), 1)
    heavy = mean[layer_of[order]] * slots > capacity
    streams = [order[heavy], order[~heavy]]
    sums = [np.concatenate([[0], np.cumsum(bits[s])]) for s in streams]
    layer_end = np.append(_run_ends(layer_of[streams[0]]), streams[0].size)  # a core holds one heavy layer at most
    h = light = 0
    parts = []
    while h < streams[0].size or light < streams[1].size:
        k = np.arange(min(slots, layer_end[h] - h) + 1)
        fill = np.minimum(slots - k, streams[1].size - light)
        total = sums[0][h + k] - sums[0][h] + sums[1][light + fill] - sums[1][light]
        fits = np.flatnonzero(total <= capacity)
        take = int(k[fits[-1]]) if fits.size else 0
        parts += [streams[0][h:h + take], streams[1][light:light + int(fill[take])]]
        if take == 0 and fill[take] == 0:  # only heavy neurons are left
            parts.append(streams[0][h:])
            break
        h, light = h + take, light + int(fill[take])
    return np.concatenate(parts)


def pools_beside_sources(order: np.ndarray, source: np.ndarray, target: np.ndarray, is_pool: np.ndarray) -> np.ndarray:
    """``order`` with every pool neuron and the neurons it ORs moved together, to where the
    last of them was: its window's neurons in their order, then the pool neuron.

    ``source``/``target`` are the synapses' source and target ids (``source`` >= N: a spike
    input), ``is_pool[i]`` whether neuron i is a max pool. The fill then puts a conv band and
    the pool band it feeds on one core where the budgets allow: a conv spike stays on its core."""
    neurons = is_pool.size
    position = np.empty(neurons, np.int64)
    position[order] = np.arange(neurons)
    feeds_pool = (source < neurons) & is_pool[target]
    window, pool = source[feeds_pool], target[feeds_pool]
    last = np.full(neurons, -1, np.int64)  # per pool neuron: the position of the last neuron it ORs
    np.maximum.at(last, pool, position[window])
    first = np.full(neurons, neurons, np.int64)  # per neuron feeding pools: the first of its pools' ``last``
    np.minimum.at(first, window, last[pool])
    key = 3 * position  # keys: plain neurons stay, a window sorts at its last neuron (3 L + 1), its pool just after (3 L + 2)
    grouped, moved = first < neurons, last >= 0
    key[grouped] = 3 * first[grouped] + 1
    key[moved] = 3 * last[moved] + 2
    return order[np.argsort(key[order], kind="stable")]


def _run_ends(values: np.ndarray) -> np.ndarray:
    """For every position, the end (exclusive) of the run of equal values it lies in."""
    starts = np.flatnonzero(np.diff(values)) + 1
    ends = np.append(starts, values.size)
    return np.repeat(ends, np.diff(np.concatenate([[0], ends])))


def stripes(order: np.ndarray, layer_of: np.ndarray, cores: int) -> np.ndarray:
    """Core of every neuron (global id) when each layer, in ``order``, is cut into ``cores``
    equal contiguous bands and band j goes to core j."""
    core_of = np.empty(order.size, np.int32)
    layers = layer_of[order]
    for layer in np.unique(layers):
        ids = order[layers == layer]
        core_of[ids] = (np.arange(ids.size, dtype=np.int64) * cores // ids.size).astype(np.int32)
    return core_of
