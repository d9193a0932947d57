"""``snnmap targets``, ``compile``, ``verify``, ``report`` and ``demo``: the hardware path."""

from __future__ import annotations

import argparse
import functools
import os
import warnings
from collections.abc import Callable, Mapping
from pathlib import Path

from snnmap.commands.args import add_model_arguments, frame_count, graph_from_args, process_count, seed, sequence_count
from snnmap.errors import Note
from snnmap.compilers.objectives import OBJECTIVES


def _frames(args: argparse.Namespace, shapes: dict, encodings: Callable[[], Mapping[str, str]], frames: int | None, batch: int,
            seed: int, flag: str, doing: str | None = None) -> dict:
    """Generated frames (``frames``, default DEFAULT_FRAMES, spikes or dense per input as
    ``encodings()`` says), or those of ``--input`` (whole unless ``frames`` was given); ``flag``
    is the option that set ``frames``. With ``doing`` ("calibrating on"), one warning line on
    stderr says which generated frames it uses, where :func:`~snnmap.inputs.generated_note` has words for them."""
    from snnmap.inputs import DEFAULT_FRAMES, generated_inputs, generated_note, read_inputs

    if args.input:
        return read_inputs(args.input, shapes, frames, flag, "--input")
    count, kinds = frames or DEFAULT_FRAMES, encodings()
    note = generated_note(shapes, count, batch, seed, kinds) if doing else None
    if note:
        warnings.warn(f"{doing} {note}; pass --input FILE for your own frames", Note)
    return generated_inputs(shapes, count, batch, seed, kinds)


def _program_encodings(outdir: str) -> dict[str, str]:
    """Each input's encoding as the compiled folder ``outdir`` records it."""
    from snnmap.compilers.program import load_program

    return {port.name: port.encoding for port in load_program(outdir).inputs}


def cmd_targets(args: argparse.Namespace) -> int:
    from snnmap.hw_models import list_targets

    for _, summary in list_targets():
        print(summary)
    return 0


def cmd_compile(args: argparse.Namespace) -> int:
    from snnmap.inputs import graph_encodings
    from snnmap.outputs import compile_summary, compile_to_dir

    graph = graph_from_args(args)
    shapes = {name: graph.nodes[name].shape for name in graph.input_names}
    encodings = functools.partial(graph_encodings, graph)
    calibration = _frames(args, shapes, encodings, args.calibration_frames, 4 if not args.input else 1, args.seed, "--calibration-frames",
                          "calibrating on")
    evaluation = (_frames(args, shapes, encodings, args.calibration_frames, 1, args.seed + 1, "--calibration-frames")
                  if not args.input else calibration)
    outdir = Path(args.output or f"{Path(args.model).stem}-{Path(args.target).stem}")
    report = compile_to_dir(graph, args.target, calibration, evaluation, outdir, seed=args.seed, objective=args.objective)
    print(compile_summary(report))
    print(f"\nwrote {outdir}/: program.json + program.npz, qgraph, quantization.md, report.md, report.json, CSVs")
    return 0


def cmd_verify(args: argparse.Namespace) -> int:
    from snnmap.outputs import verify_dir

    if args.input and Path(args.input).is_dir():
        from snnmap.outputs import check_against
        from snnmap.verify_dataset import verify_dataset

        check_against(args.outdir, args.against)
        verdict = verify_dataset(args.outdir, args.input, against=args.against, frames=args.frames, sequences=args.sequences,
                                 workers=args.workers)
        print(verdict.line())
        return 0 if verdict.exact else 1
    for flag, value, what in (("--sequences", args.sequences, "selects sequences of"), ("--workers", args.workers, "spreads the sequences of")):
        if value is not None:
            from snnmap.errors import SnnmapError

            raise SnnmapError(f"{flag} {what} a dataset folder; pass --input DATASET_DIR, or drop {flag}")
    encodings = functools.partial(_program_encodings, args.outdir)
    verdict = verify_dir(args.outdir, lambda shapes: _frames(args, shapes, encodings, args.frames, 1, args.seed, "--frames", "verifying on"),
                         args.against)
    print(verdict.line())
    return 0 if verdict.exact else 1


def cmd_demo(args: argparse.Namespace) -> int:
    from snnmap.demo import MODEL, bundled, load_frames
    from snnmap.frontends import load_graph
    from snnmap.outputs import compile_summary, compile_to_dir, verify_dir

    graph = load_graph(bundled(MODEL))
    calibration, evaluation = load_frames()
    outdir = Path(args.output)
    print(f"demo: the paper's LidarSNN (untrained, fixed-seed weights scaled to spike) on generic-core, "
          f"{evaluation['lidar'].shape[0]} bundled LIDAR frames\n")
    report = compile_to_dir(graph, "generic-core", calibration, evaluation, outdir)
    print(compile_summary(report))
    verdict = verify_dir(outdir, lambda shapes: evaluation)
    print(f"\n{verdict.line()}")
    print(f"\nwrote {outdir}/ (program, quantization.md, report.md, report.json, CSVs); next: snnmap report {outdir}")
    return 0 if verdict.exact else 1


def cmd_report(args: argparse.Namespace) -> int:
    from snnmap.outputs import render_report

    if args.against is None:
        if args.tolerance or args.rtol:
            from snnmap.errors import SnnmapError

            raise SnnmapError("--tolerance and --rtol apply with --against OLD_OUT; add it or drop them")
        print(render_report(args.outdir, args.format))
        return 0
    from snnmap.api import diff_reports
    from snnmap.outputs import _existing

    diff = diff_reports(_existing(args.outdir), args.against, dict(args.tolerance or []), rtol=args.rtol)
    print(diff.text())
    return 0 if diff.ok else 1


def _tolerance(text: str) -> tuple[str, float]:
    key, _, value = text.partition("=")
    try:
        tolerance = float(value)
    except ValueError:
        tolerance = -1.0
    if not key or not tolerance >= 0 or tolerance != tolerance or tolerance == float("inf"):
        raise argparse.ArgumentTypeError(f"expected KEY=RELATIVE_TOLERANCE such as energy_pj=0.01, not {text!r}")
    return key, tolerance


def _rtol(text: str) -> float:
    try:
        value = float(text)
    except ValueError:
        value = -1.0
    if not (0 <= value < float("inf")):
        raise argparse.ArgumentTypeError(f"expected a relative tolerance >= 0 such as 0.01, not {text!r}")
    return value


def register(sub) -> None:
    targets = sub.add_parser("targets", help="list the built-in hardware targets", description="List the built-in targets, one line each.")
    targets.set_defaults(run=cmd_targets)

    comp = sub.add_parser("compile", help="quantize, partition and place a model; write the program and its cost report",
                          description="Compile MODEL for TARGET: lower, quantize (calibrated on frames), partition, place, route; "
                                      "write OUTDIR/program.json + program.npz, the quantization summary and the cost report.")
    add_model_arguments(comp)
    comp.add_argument("--target", required=True, metavar="TARGET", help="a built-in target name (see 'snnmap targets') or a .toml file")
    comp.add_argument("-o", "--output", metavar="OUTDIR", help="output folder (default MODEL-TARGET)")
    comp.add_argument("--calibration-frames", type=frame_count, metavar="N",
                      help="frames to calibrate on: generated (default 32, 4 drives), or the first N of --input (default: a frames "
                           "file whole, a dataset's sequences cut to 32 frames or to the shortest)")
    comp.add_argument("--input", metavar="FILE", help="calibrate on these frames (a frames .npz or a dataset folder) instead")
    comp.add_argument("--seed", type=seed, default=0, help="seed of the generated frames and the placement (default 0)")
    comp.add_argument("--objective", choices=OBJECTIVES, default="energy",
                      help="what the partition optimises: energy (default: layer bands, fewest packets and hops), cores (the fewest, "
                           "down to the lower bound) or latency (every layer striped over all cores of the chips needed)")
    comp.set_defaults(run=cmd_compile)

    ver = sub.add_parser("verify", help="check the simulator against the PyTorch integer reference, bit for bit",
                         description="Run the compiled program on the event simulator and on the PyTorch integer reference with the "
                                     "same inputs; print 'bit-exact: yes' or 'bit-exact: no' with the first difference (exit 1).")
    ver.add_argument("outdir", metavar="OUTDIR", help="a folder written by 'snnmap compile'")
    ver.add_argument("--frames", type=frame_count, metavar="N",
                     help="timesteps to run: generated (default 32), the first N of a frames file (default all), or at most N "
                          "of each dataset sequence (default all)")
    ver.add_argument("--seed", type=seed, default=0, help="seed of the generated frames (default 0)")
    ver.add_argument("--input", metavar="FILE", help="frames .npz or dataset folder instead of generated frames; a dataset is "
                                                     "verified one sequence at a time, every frame, each from zero state")
    ver.add_argument("--sequences", type=sequence_count, metavar="N", help="with a dataset --input: only its first N sequences (default all)")
    ver.add_argument("--workers", type=process_count, metavar="N",
                     help=f"with a dataset --input: processes verifying sequences in parallel (default all cores, here {os.cpu_count()})")
    ver.add_argument("--against", default="reference", metavar="NAME",
                     help="what to compare the simulator with: 'reference', snnmap's PyTorch integer reference (default), or a "
                          "simulator the folder's target offers: built in, xylosim (SynSense's XyloSim, for xylo-audio2; needs the "
                          "xylo extra) and sinabs (sinabs' Speck model, for speck; pip install --no-deps sinabs==3.1.3 pbr); a "
                          "third-party chip may offer others")
    ver.set_defaults(run=cmd_verify)

    demo = sub.add_parser("demo", help="compile, verify and report the bundled LidarSNN in one go",
                          description="Compile the bundled LidarSNN for generic-core, verify it bit-exactly on bundled LIDAR frames, "
                                      "and print and write the cost report.")
    demo.add_argument("-o", "--output", default="snnmap-demo", metavar="OUTDIR", help="output folder (default snnmap-demo)")
    demo.set_defaults(run=cmd_demo)

    rep = sub.add_parser("report", help="print the cost report of a compiled program, or its difference from a stored one",
                         description="Print OUTDIR's cost report; with --against, compare its totals with a stored report and exit 1 "
                                     "when one moved past its tolerance or disappeared.")
    rep.add_argument("outdir", metavar="OUTDIR", help="a folder written by 'snnmap compile'")
    rep.add_argument("--format", choices=("md", "json", "csv"), default="md", help="output format (default md)")
    rep.add_argument("--against", metavar="OLD_OUT", help="a stored compiled folder or report.json: print the totals that differ, "
                                                          "exit 1 past the tolerances")
    rep.add_argument("--rtol", type=_rtol, default=0.0, metavar="R", help="with --against: relative tolerance of every total "
                                                                          "(default 0: exact)")
    rep.add_argument("--tolerance", type=_tolerance, action="append", metavar="KEY=R",
                     help="with --against: relative tolerance of one total, e.g. energy_pj=0.01 (repeatable)")
    rep.set_defaults(run=cmd_report)
