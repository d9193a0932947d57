"""``snnmap data generate|show``, ``snnmap train``, ``snnmap sweep`` and ``snnmap summarize``:
the paper's dataset, training runs and the cross-validated alpha sweep."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from snnmap.commands.args import alpha, frame_count, positive, process_count, seed, sequence_count
from snnmap.errors import SnnmapError
from snnmap.nn import GAINS


def cmd_data_generate(args: argparse.Namespace) -> int:
    from snnmap.data import GeneratorSettings, generate_dataset
    from snnmap.data.operator import OperatorSettings
    from snnmap.data.rover import RoverSpec

    settings = GeneratorSettings(rover=RoverSpec().parse(args.rover), operator=OperatorSettings().parse(args.operator))
    dataset = generate_dataset(args.output, sequences=args.sequences, seed=args.seed, overwrite=args.overwrite, settings=settings,
                               progress=sys.stderr.isatty())
    frames = sum(s.frames for s in dataset)
    changed = "".join(f", {name} {' '.join(items)}" for name, items in (("rover", args.rover), ("operator", args.operator)) if items)
    print(f"wrote {args.output}: {len(dataset)} sequences, {frames:,} frames (seed {args.seed}{changed})")
    return 0


def cmd_data_show(args: argparse.Namespace) -> int:
    from snnmap.data import load_dataset, summarize

    from snnmap.folders import adding_to_folder, check_output_folder

    fix = "choose a new or empty -o PNGDIR"
    if args.output:
        check_output_folder(args.output, "figures", fix=fix)
    dataset = load_dataset(args.data)
    if not len(dataset):
        raise SnnmapError(f"{args.data}: the dataset lists no sequences; write it again with 'snnmap data generate -o {args.data} --overwrite'")
    table = summarize(dataset)
    print(table.to_markdown(index=False, floatfmt=".3g"))
    print(f"\n{len(dataset)} sequences, {int(table['frames'].sum()):,} frames, configurations: "
          + ", ".join(f"{k} {v}" for k, v in dataset.configurations().items()))
    if args.output:
        from snnmap.data.plots import plot_spike_frames, plot_trajectories

        sequence = dataset[args.sequence] if args.sequence else dataset[0]
        with adding_to_folder(args.output, "figures", fix=fix) as out:
            frames = plot_spike_frames(sequence, out / f"spike_frames_{sequence.name}.png")
            tracks = plot_trajectories(dataset, out / "trajectories.png")
        print(f"wrote {frames} and {tracks}")
    return 0


def _settings(args: argparse.Namespace):
    from snnmap.training.train import TrainSettings

    return TrainSettings(epochs=args.epochs, window=args.window, batch=args.batch, lr=args.lr, seed=args.seed, loss=args.loss, device=args.device)


def cmd_train(args: argparse.Namespace) -> int:
    from snnmap.modelfile import check_model_output, save_model
    from snnmap.training.data import load_training_data
    from snnmap.training.train import RunSpec, train_run

    snn = args.model == "lidar-snn"
    if not snn and (args.alpha is not None or args.gain is not None):
        raise SnnmapError(f"--alpha and --gain apply to lidar-snn only; {args.model} has no leak")
    spec = RunSpec(args.model, args.fold, args.folds, (0.6 if args.alpha is None else args.alpha) if snn else None,
                   (args.gain or "1-alpha") if snn else None, args.split_seed)
    check_model_output(args.output)  # before the training, not after it
    data = load_training_data(args.data)
    if args.threads:
        import torch

        torch.set_num_threads(args.threads)
    result = train_run(data, spec, _settings(args))
    save_model(result.model, args.output, result.metadata)
    m, ev = result.metadata, result.evaluation
    leak = f" alpha {spec.alpha:g} gain {spec.gain}" if snn else ""
    print(f"wrote {args.output}: {spec.model}{leak}, fold {spec.fold}/{spec.folds}, {args.epochs} epoch{'s' if args.epochs != 1 else ''} in {m['elapsed_s']:.1f} s on {m['settings']['device']}: "
          f"train loss {m['train_loss'][-1]:.4g}, test MSE {ev.mse:.4g}, sign errors {ev.error_rate:.2%} of channel-frames "
          f"(right {ev.channel_error_rates[0]:.2%}, left {ev.channel_error_rates[1]:.2%}) over {ev.frames} frames of {len(m['test_sequences'])} sequences")
    return 0


def cmd_sweep(args: argparse.Namespace) -> int:
    from snnmap.training.summary import write_summary
    from snnmap.training.sweep import SweepPlan, parse_alphas, run_sweep

    plan = SweepPlan(parse_alphas(args.alphas), tuple(g.strip() for g in args.gain.split(",")), args.folds, args.split_seed, not args.no_cnn)
    targets = () if args.targets.strip() == "none" else tuple(t.strip() for t in args.targets.split(",") if t.strip())
    if not targets and args.targets.strip() != "none":
        raise SnnmapError(f"--targets must name targets (see 'snnmap targets') or be none, not {args.targets!r}")
    try:
        rows = run_sweep(args.data, args.output, plan, _settings(args), executor=args.executor, workers=args.workers,
                         address=args.address, threads=args.threads, targets=targets, calibration_frames=args.calibration_frames)
    except KeyboardInterrupt:
        print(f"snnmap: finished runs are kept in {args.output}/runs.csv; rerun the same command to resume", file=sys.stderr)
        raise
    files = write_summary(args.output)
    print(Path(files["md"]).read_text())
    runs = len({r["run_id"] for r in rows})
    print(f"{runs} runs x {len(targets) or 'no'} target{'s' if len(targets) != 1 else ''} in {args.output}/runs.csv ({len(rows)} rows); wrote "
          + ", ".join(p.name for p in files.values()))
    return 0


def cmd_summarize(args: argparse.Namespace) -> int:
    from snnmap.training.summary import write_summary

    files = write_summary(args.results)
    print(Path(files["md"]).read_text())
    return 0


def _learning_rate(text: str) -> float:
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a positive number, not {text!r}") from None
    if not value > 0:
        raise argparse.ArgumentTypeError(f"expected a positive number, not {value}")
    return value


def _training_options(parser: argparse.ArgumentParser) -> None:
    from snnmap.training.train import SNN_LOSSES

    parser.add_argument("--data", required=True, metavar="DIR", help="dataset folder (snnmap data generate)")
    parser.add_argument("--epochs", type=positive, default=90, help="training epochs (default 90, as the paper)")
    parser.add_argument("--window", type=positive, default=20, help="BPTT window in frames (default 20 = 2 s at 10 fps)")
    parser.add_argument("--batch", type=positive, default=16, help="windows per Adam step (default 16)")
    parser.add_argument("--lr", type=_learning_rate, default=1e-3, help="Adam learning rate (default 1e-3)")
    parser.add_argument("--seed", type=seed, default=0, help="weight initialisation and window-order seed (default 0)")
    parser.add_argument("--loss", choices=SNN_LOSSES, default="membrane",
                        help="SNN loss: MSE of tanh(V - threshold) of the output membrane (default) or of the remapped spikes 2s-1 (the paper's)")
    parser.add_argument("--split-seed", type=seed, default=0, help="seed of the sequence-level fold split (default 0)")
    parser.add_argument("--device", choices=("auto", "cpu", "cuda"), default="auto", help="auto: CUDA when available (default)")
    parser.add_argument("--threads", type=process_count, help="torch CPU threads per run (default: all cores; 1 is faster on a busy machine)")


def register(sub) -> None:
    data = sub.add_parser("data", help="generate or show a LIDAR dataset folder", description="Generate or show a LIDAR obstacle-avoidance dataset.")
    actions = data.add_subparsers(dest="action", required=True, metavar="ACTION")
    gen = actions.add_parser("generate", help="simulate drives and write a dataset folder", description="Simulate the paper's recordings and write a dataset folder.")
    gen.add_argument("-o", "--output", required=True, metavar="DIR", help="dataset folder to write (must be new or empty)")
    gen.add_argument("--sequences", type=sequence_count, default=38, help="number of drives (default 38, as the paper)")
    gen.add_argument("--seed", type=seed, default=0, help="generator seed (default 0)")
    gen.add_argument("--overwrite", action="store_true", help="replace an existing dataset folder")
    gen.add_argument("--operator", action="append", default=[], metavar="FIELD=VALUE",
                     help="change an operator-model setting (repeatable; e.g. pause_prob=0, reaction_frames=1,2 reaction_weights=0.5,0.5; "
                          "angles in radians; fields and meanings: README, snnmap.data.operator)")
    gen.add_argument("--rover", action="append", default=[], metavar="FIELD=VALUE",
                     help="change a rover setting (repeatable; SI units; e.g. track=0.48, the effective track in m, which sets the "
                          "in-place turn rate 2 x speed / track; fields: snnmap.data.rover.RoverSpec)")
    gen.set_defaults(run=cmd_data_generate)
    show = actions.add_parser("show", help="print a dataset's per-sequence table; with -o write PNG figures",
                              description="Print one row per sequence; with -o also write the first 20 spike frames of a sequence and the trajectories as PNGs.")
    show.add_argument("data", metavar="DIR", help="dataset folder")
    show.add_argument("-o", "--output", metavar="PNGDIR", help="folder for spike_frames_<seq>.png and trajectories.png")
    show.add_argument("--sequence", metavar="NAME", help="sequence for the spike frames (default: the first)")
    show.set_defaults(run=cmd_data_show)

    from snnmap.training.train import MODEL_KINDS

    train = sub.add_parser("train", help="train one model on one cross-validation fold", description="Train a model with BPTT on all folds but one and test it on that fold's whole sequences.")
    _training_options(train)
    train.add_argument("--model", required=True, choices=MODEL_KINDS)
    train.add_argument("--alpha", type=alpha, help="LIF membrane decay in [0, 1] (default 0.6)")
    train.add_argument("--gain", choices=GAINS, help="LIF input gain (default 1-alpha)")
    train.add_argument("--fold", type=int, default=0, help="test fold, 0-based (default 0)")
    train.add_argument("--folds", type=positive, default=5, help="number of folds (default 5: 80/20)")
    train.add_argument("-o", "--output", required=True, metavar="FILE", help="model file to write (.pt)")
    train.set_defaults(run=cmd_train)

    sweep = sub.add_parser("sweep", help="cross-validated alpha sweep of the SNN against the CNN (resumable)",
                           description="Train every (alpha, fold) SNN and the CNN on the same folds; resumes an interrupted sweep in the same folder.")
    _training_options(sweep)
    sweep.add_argument("--alphas", default="0.1:1.0:0.1", help="comma list or start:stop:step (default 0.1:1.0:0.1)")
    sweep.add_argument("--gain", default="1-alpha", help="LIF input gain, 1-alpha or 1, or both as 1-alpha,1 (default 1-alpha)")
    sweep.add_argument("--folds", type=positive, default=5, help="cross-validation folds (default 5)")
    sweep.add_argument("--no-cnn", action="store_true", help="skip the CNN runs")
    sweep.add_argument("--executor", choices=("local", "ray"), default="local", help="local processes (default) or Ray tasks")
    sweep.add_argument("--workers", type=process_count, help="parallel runs (local default 1 = in-process; ray: CPUs of the local Ray, default all)")
    sweep.add_argument("--address", help="Ray cluster address (default: start a local Ray)")
    sweep.add_argument("--targets", default="generic-core", metavar="TARGET[,TARGET...]",
                       help="compile every trained SNN onto these targets (built-in names, see 'snnmap targets', or .toml files), "
                            "verify it on its test fold and record on-chip MSE and cost (default generic-core; none: train only, "
                            "a later run with targets deploys the trained models)")
    sweep.add_argument("--calibration-frames", type=frame_count, default=32, metavar="N",
                       help="frames of each training sequence the compiler calibrates on (default 32)")
    sweep.add_argument("-o", "--output", required=True, metavar="RESULTS_DIR", help="results folder (created; reused to resume)")
    sweep.set_defaults(run=cmd_sweep)

    summ = sub.add_parser("summarize", help="rewrite a sweep folder's summary and figures from its runs.csv", description="Summarise the finished runs of a results folder.")
    summ.add_argument("results", metavar="RESULTS_DIR")
    summ.set_defaults(run=cmd_summarize)
