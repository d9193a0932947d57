"""``snnmap export``: a model (.pt or .nir) as a NIR graph for other SNN frameworks and chips."""

from __future__ import annotations

import argparse
import json
from pathlib import Path

from snnmap.commands.args import seconds
from snnmap.folders import check_output_file

HDF5_SIGNATURE = b"\x89HDF\r\n\x1a\n"


def _is_hdf5(path: Path) -> bool:
    with open(path, "rb") as handle:
        return handle.read(len(HDF5_SIGNATURE)) == HDF5_SIGNATURE


def _is_graph_bundle(path: Path) -> bool:
    """Whether ``path`` is the document half of a snnmap IR bundle (its format tag says so)."""
    from snnmap.ir.serialize import FORMAT

    try:
        return json.loads(path.read_text(encoding="utf-8")).get("format") == FORMAT
    except (ValueError, UnicodeDecodeError, AttributeError):
        return False


def cmd_export(args: argparse.Namespace) -> int:
    from snnmap.frontends import load_graph
    from snnmap.frontends.nir_export import write_nir

    output = Path(args.output)
    if output.suffix.lower() == ".json":
        from snnmap.ir.serialize import save_graph

        check_output_file(output, "a snnmap IR bundle", _is_graph_bundle, "model.json")
        check_output_file(output.with_suffix(".npz"), "the arrays of a snnmap IR bundle", lambda p: _is_graph_bundle(output), "model.json")
        graph = load_graph(args.model, trust_pickle=args.trust_pickle)
        save_graph(graph, output)
        print(f"wrote {output} + {output.with_suffix('.npz').name}: snnmap IR bundle of {len(graph.nodes)} nodes")
        return 0
    check_output_file(args.output, "a NIR (HDF5) file", _is_hdf5, "model.nir")
    graph = load_graph(args.model, trust_pickle=args.trust_pickle)
    exported = write_nir(graph, args.output, dt=args.dt, discretisation=args.discretisation)
    print(f"wrote {args.output}: NIR graph of {len(exported)} nodes from {len(graph.nodes)} snnmap nodes, "
          f"dt {args.dt:g} s, {args.discretisation} discretisation")
    return 0


def register(sub) -> None:
    from snnmap.frontends.nir import DEFAULT_DT, DISCRETISATIONS

    export = sub.add_parser("export", help="write a model as a NIR graph (.nir) or as snnmap's IR bundle (.json)",
                            description="Lower MODEL to the IR and write it as a NIR 1.x graph (FILE.nir: LIF leaks become time "
                                        "constants for the time step DT, max pooling a SumPool2d + LIF, a Concat split weights) or "
                                        "as snnmap's own IR bundle (FILE.json + FILE.npz, checksummed: every command reads it).")
    export.add_argument("model", metavar="MODEL", help="model file (.pt, .nir or .json)")
    export.add_argument("-o", "--output", required=True, metavar="FILE", help="file to write: .nir for NIR, .json for the IR bundle")
    export.add_argument("--dt", type=seconds, default=DEFAULT_DT, metavar="DT",
                        help=f"time step in seconds (default {DEFAULT_DT:g}, as snnTorch assumes)")
    export.add_argument("--discretisation", choices=DISCRETISATIONS, default="euler",
                        help="alpha = 1 - dt/tau (euler, default) or exp(-dt/tau) (exact)")
    export.add_argument("--trust-pickle", action="store_true", help="allow a pickled torch.nn.Module (runs code from the file)")
    export.set_defaults(run=cmd_export)
