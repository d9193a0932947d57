"""Per-layer summary of a float Graph: the table behind ``snnmap inspect``."""

from __future__ import annotations

import numpy as np
import pandas as pd

from snnmap.ir import nodes as ir
from snnmap.ir.graph import Graph
from snnmap.reports.counting import neuron_count, parameter_count, synapse_count

COLUMNS = ["layer", "type", "input_shape", "output_shape", "neurons", "parameters", "synapses", "alpha"]


def _alpha(node: ir.Node) -> float | None:
    if not isinstance(node, (ir.LIF, ir.LI)):
        return None
    values = np.unique(node.alpha)
    return float(values[0]) if values.size == 1 else float(values.mean())


def layer_table(graph: Graph) -> pd.DataFrame:
    """One row per node in graph order; shapes are per sample."""
    shapes = graph.shapes()
    rows = []
    for name, node in graph.nodes.items():
        sources = graph.inputs_of(name)
        in_shapes = [shapes[ports[0]] for ports in sources]
        in_shape = in_shapes[0] if len(in_shapes) == 1 else None
        rows.append({
            "layer": name,
            "type": node.op,
            "input_shape": " + ".join("x".join(map(str, s)) for s in in_shapes),
            "output_shape": "x".join(map(str, shapes[name])),
            "neurons": neuron_count(node, shapes[name]),
            "parameters": parameter_count(node),
            "synapses": synapse_count(node, in_shape, shapes[name]),
            "alpha": _alpha(node),
        })
    return pd.DataFrame(rows, columns=COLUMNS)


def totals(table: pd.DataFrame) -> dict[str, int]:
    """Neurons (LIF and LI layers), parameters and synapses summed, and ``pool_neurons``: the
    OR neurons the hardware path lowers each max pool to (one per pooled output)."""
    sums = {key: int(table[key].sum()) for key in ("neurons", "parameters", "synapses")}
    pools = table[table["type"] == "MaxPool2d"]["output_shape"]
    sums["pool_neurons"] = int(sum(np.prod([int(d) for d in shape.split("x")]) for shape in pools))
    return sums
