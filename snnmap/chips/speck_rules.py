"""Speck's design rules: what its DYNAP-CNN cores impose on a network's shape beyond the target's tables.

The chip takes one stream of input events; each core holds one threshold for its layer and
one bias per output channel, and pools the spikes it sends by square sum-pool windows that
tile the map (SumPool2d(k), the pooling snnmap folds into the next layer). Each rule takes the
quantized network and returns None, or one line naming the rule, the layer and the fix;
:data:`DESIGN_RULES` lists them in the order they are checked. What only sinabs' model of the
chip cannot take (a layer that is not the next link of one chain, integrate-and-fire neurons
the target data would have to change) is refused by :func:`snnmap.chips.speck.sinabs_model`
at verify time.
"""

from __future__ import annotations

import numpy as np

from snnmap.chips import base as chip_rules
from snnmap.compilers.qgraph import QGraph


def _rule(name: str, text: str) -> str:
    return f"speck rule {name}: {text}"


one_spike_input = chip_rules.one_spike_input("speck", "Speck takes one stream of input events")


def one_threshold_per_layer(qgraph: QGraph) -> str | None:
    """Every neuron of a layer has the same threshold."""
    for name, pop in qgraph.populations.items():
        values = np.unique(np.asarray(pop.threshold))
        if values.size > 1:
            return _rule("one_threshold_per_layer", f"layer {name!r} has {values.size} different thresholds; a Speck core holds "
                                                    "one per layer; compile with neuron.per_channel_weight_scales = false (as speck does)")
    return None


def bias_per_channel(qgraph: QGraph) -> str | None:
    """A layer's bias is one value per output channel, the same at every position."""
    for name, pop in qgraph.populations.items():
        bias = np.broadcast_to(pop.bias, pop.shape).reshape(pop.shape[0], -1)
        if np.any(bias != bias[:, :1]):
            return _rule("bias_per_channel", f"layer {name!r} has a bias that varies over positions; a Speck core holds one bias "
                                             "per output channel; give the layer a per-channel bias")
    return None


def square_tiling_pool(qgraph: QGraph) -> str | None:
    """A sum pool before a layer has a square window whose stride is its size."""
    for layer, pooled in qgraph.metadata.get("pooled_inputs", {}).items():
        k, s = tuple(pooled["pool"]), tuple(pooled["stride"])
        if k[0] != k[1] or s != k:
            return _rule("square_tiling_pool", f"layer {layer!r} follows a {k[0]}x{k[1]} pool of stride {s}; Speck pools square "
                                               "windows that tile the map; use SumPool2d(k)")
    return None


DESIGN_RULES = (one_spike_input, one_threshold_per_layer, bias_per_channel, square_tiling_pool)
