"""``snnmap export``: a model (.pt or .nir) as a NIR graph for other SNN frameworks and chips."""

from __future__ import annotations

import argparse
from pathlib import Path

from snnmap.commands.args import seconds
from snnmap.folders import check_output_file

HDF5_SIGNATURE = b"\x89HDF\r\n\x1a\n"


def _is_hdf5(path: Path) -> bool:
    with open(path, "rb") as handle:
        return handle.read(len(HDF5_SIGNATURE)) == HDF5_SIGNATURE


def cmd_export(args: argparse.Namespace) -> int:
    from snnmap.frontends import load_graph
    from snnmap.frontends.nir_export import write_nir

    check_output_file(args.output, "a NIR (HDF5) file", _is_hdf5, "model.nir")
    graph = load_graph(args.model, trust_pickle=args.trust_pickle)
    exported = write_nir(graph, args.output, dt=args.dt, discretisation=args.discretisation)
    print(f"wrote {args.output}: NIR graph of {len(exported)} nodes from {len(graph.nodes)} snnmap nodes, "
          f"dt {args.dt:g} s, {args.discretisation} discretisation")
    return 0


def register(sub) -> None:
    from snnmap.frontends.nir import DEFAULT_DT, DISCRETISATIONS

    export = sub.add_parser("export", help="write a model as a NIR graph (.nir)",
                            description="Lower MODEL to the IR and write it as a NIR 1.x graph: LIF leaks become time constants "
                                        "for the time step DT, max pooling a SumPool2d + LIF, a Concat split weights.")
    export.add_argument("model", metavar="MODEL", help="model file (.pt or .nir)")
    export.add_argument("-o", "--output", required=True, metavar="FILE", help="NIR file to write (.nir)")
    export.add_argument("--dt", type=seconds, default=DEFAULT_DT, metavar="DT",
                        help=f"time step in seconds (default {DEFAULT_DT:g}, as snnTorch assumes)")
    export.add_argument("--discretisation", choices=DISCRETISATIONS, default="euler",
                        help="alpha = 1 - dt/tau (euler, default) or exp(-dt/tau) (exact)")
    export.add_argument("--trust-pickle", action="store_true", help="allow a pickled torch.nn.Module (runs code from the file)")
    export.set_defaults(run=cmd_export)
