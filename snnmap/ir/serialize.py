"""Save and load a Graph as ``STEM.json`` (structure, parameters) + ``STEM.npz`` (arrays)."""

from __future__ import annotations

import dataclasses
import os

import numpy as np

from snnmap.bundle import read_bundle, write_bundle
from snnmap.errors import SnnmapError
from snnmap.ir.graph import Edge, Graph, IRError
from snnmap.ir.nodes import NODE_TYPES

FORMAT = "snnmap-graph"
VERSION = 2  # 2: json_sha256 required


def save_graph(graph: Graph, path: str | os.PathLike) -> None:
    """Validate ``graph`` and write it; ``path`` may end in .json, .npz or neither."""
    graph.shapes()
    arrays: dict[str, np.ndarray] = {}
    node_docs = []
    for name, node in graph.nodes.items():
        keys = {}
        for field, array in node.arrays().items():
            keys[field] = key = f"{name}/{field}"
            arrays[key] = array
        node_docs.append({"name": name, "op": node.op, "params": node.params(), "arrays": keys})
    document = {
        "format": FORMAT,
        "version": VERSION,
        "nodes": node_docs,
        "edges": [[e.src, e.dst, e.port] + ([e.delay] if e.delay else []) for e in graph.edges],
        "metadata": dict(graph.metadata),
    }
    write_bundle(path, document, arrays)


def load_graph(path: str | os.PathLike) -> Graph:
    """Read a graph written by :func:`save_graph`, validate it, and return it."""
    document, arrays = read_bundle(path, FORMAT, (1, VERSION), unchecked=(1,))
    try:
        nodes = {}
        for doc in document["nodes"]:
            cls = NODE_TYPES.get(doc["op"])
            if cls is None:
                raise IRError(f"{path}: node {doc['name']!r} has unknown op {doc['op']!r}; supported: {', '.join(NODE_TYPES)}")
            fields = {f.name for f in dataclasses.fields(cls)}
            values = {**doc["params"], **{field: arrays[key] for field, key in doc["arrays"].items()}}
            unknown = set(values) - fields
            if unknown:
                raise IRError(f"{path}: node {doc['name']!r} ({doc['op']}) has unknown fields {sorted(unknown)}")
            nodes[doc["name"]] = cls(**{k: tuple(v) if isinstance(v, list) else v for k, v in values.items()})
        edges = [Edge(*edge) for edge in document["edges"]]
        graph = Graph(nodes, edges, document.get("metadata", {}))
    except SnnmapError:
        raise
    except (KeyError, TypeError, ValueError) as exc:
        raise SnnmapError(f"{path}: malformed graph document ({type(exc).__name__}: {exc}); write it again with save_graph") from None
    graph.shapes()
    return graph
