"""``snnmap new`` and ``snnmap inspect``: model files of the paper's architecture."""

from __future__ import annotations

import argparse
import json

from snnmap.commands.args import add_model_arguments, alpha, graph_from_args, seed
from snnmap.errors import SnnmapError
from snnmap.nn import GAINS


def cmd_new(args: argparse.Namespace) -> int:
    from snnmap.modelfile import check_model_output, save_model
    from snnmap.models import LidarSNN, build_model

    if args.kind != LidarSNN.kind and (args.alpha is not None or args.gain is not None):
        raise SnnmapError(f"--alpha and --gain apply to {LidarSNN.kind} only; {args.kind} has no leak")
    check_model_output(args.output)
    options = {"alpha": 0.6 if args.alpha is None else args.alpha, "gain": args.gain or "1-alpha"}
    model = build_model(args.kind, seed=args.seed, **options)
    save_model(model, args.output, metadata={"seed": args.seed, "trained": False})
    leak = f", alpha {model.alpha:g}, gain {model.gain}" if model.alpha is not None else ""
    params = sum(p.numel() for p in model.parameters())
    print(f"wrote {args.output}: {args.kind}{leak}, seed {args.seed}, {params:,} parameters (untrained)")
    return 0


def cmd_inspect(args: argparse.Namespace) -> int:
    import pandas as pd

    from snnmap.outputs import number
    from snnmap.reports.layers import layer_table, totals

    graph = graph_from_args(args)
    kind = graph.metadata.get("model", "graph")
    table = layer_table(graph)
    summary = {"file": str(args.model), "model": kind,
               "alpha": graph.metadata.get("alpha"), "gain": graph.metadata.get("gain")}
    if args.json:
        print(json.dumps({**summary, "layers": json.loads(table.to_json(orient="records")), "totals": totals(table)}, indent=2))
        return 0
    leak = f", alpha {summary['alpha']:g}, gain {summary['gain']}" if summary["alpha"] is not None else ""
    print(f"{summary['file']}: {summary['model']}{leak}\n")
    shown = table.assign(alpha=table["alpha"].map(lambda a: "" if pd.isna(a) else f"{a:g}"),
                         **{c: table[c].map(number) for c in ("neurons", "parameters", "synapses")})
    print(shown.to_markdown(index=False, colalign=("left", "left", "left", "left", "right", "right", "right", "right"), disable_numparse=True))
    counts = totals(table)
    print(f"\ntotals: neurons {counts['neurons']:,} (LIF and LI; on hardware each max pool adds its OR neurons, "
          f"{counts['pool_neurons']:,}, so 'snnmap compile' counts {counts['neurons'] + counts['pool_neurons']:,}), "
          f"parameters {counts['parameters']:,}, synapses {counts['synapses']:,} (every weight; compile charges those on "
          "real-valued inputs as MACs)")
    return 0


def register(sub) -> None:
    from snnmap.models import MODELS

    new = sub.add_parser("new", help="write an untrained, seeded model file", description="Write an untrained, seeded model of the paper's architecture.")
    new.add_argument("kind", choices=list(MODELS))
    new.add_argument("--alpha", type=alpha, help="LIF membrane decay in [0, 1] (default 0.6)")
    new.add_argument("--gain", choices=GAINS, help="LIF input gain: 1-alpha as the paper writes it, or 1 (default 1-alpha)")
    new.add_argument("--seed", type=seed, default=0, help="weight initialisation seed (default 0)")
    new.add_argument("-o", "--output", required=True, metavar="FILE", help="model file to write (.pt)")
    new.set_defaults(run=cmd_new)

    inspect = sub.add_parser("inspect", help="print a per-layer table of a model", description="Lower a model to the IR and print its layers and totals.")
    add_model_arguments(inspect)
    inspect.add_argument("--json", action="store_true", help="print JSON instead of a table")
    inspect.set_defaults(run=cmd_inspect)
