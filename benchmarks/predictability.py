"""Predictability ceiling of generated data: the operator-state predictors, always forward and trained models.

Usage:
    python benchmarks/predictability.py [DATASET_DIR] [--fold K --folds N] [--model NAME=FILE ...]
    python benchmarks/predictability.py --settings [--sequences N] [--seed S]

The first form scores, on every frame of DATASET_DIR (or of test fold K of N, the sweep's
split), the operator's own distributions (:mod:`snnmap.training.ceiling`: full state, and
public state, the ceiling), always driving forward and each trained model file (``snnmap
train`` or a sweep's ``models/<run_id>.pt``; give the fold it was tested on), and where
their sign errors fall (forward held, turn or pause held, key changed). Without
DATASET_DIR the default dataset (``snnmap data generate``: 38 sequences, seed 0) is generated
into a temporary folder. The second form simulates N sequences (default 12) per operator
setting of :data:`VARIANTS` (operator settings, and the rover's turn rate) in memory and
tabulates how the ceiling moves. Tables are printed
as Markdown.
"""

from __future__ import annotations

import argparse
import math
import sys
import tempfile

import pandas as pd

# label -> OperatorSettings changes (snnmap.data.operator: fields of OperatorSettings or of its habits),
# plus RoverSpec changes under "rover" (snnmap.data.rover; track sets the in-place turn rate)
VARIANTS: dict[str, dict] = {
    "default": {},
    "reaction 1 frame": {"reaction_frames": (1,), "reaction_weights": (1.0,)},
    "reaction 3 frames": {"reaction_frames": (3,), "reaction_weights": (1.0,)},
    "overshoot 0": {"overshoot_prob": 0.0},
    "overshoot 0.5": {"overshoot_prob": 0.5},
    "pauses 0": {"pause_prob": 0.0},
    "pauses 0.03": {"pause_prob": 0.03},
    "stop tolerance fixed 6.5 deg": {"stop_tolerance": (math.radians(6.5), math.radians(6.5))},
    "turn trigger 10 deg": {"start_tolerance": math.radians(10.0)},
    "turn trigger 30 deg": {"start_tolerance": math.radians(30.0)},
    "no random habits": {"overshoot_prob": 0.0, "pause_prob": 0.0, "reverse_prob": 0.0, "stop_tolerance": (math.radians(6.5), math.radians(6.5))},
    "no pauses": {"pause_prob": 0.0, "initial_pause": (0,)},
    "turn rate / 3 (track 0.48 m)": {"rover": {"track": 0.48}},
    "calibrated: turn rate / 3, no pauses": {"rover": {"track": 0.48}, "pause_prob": 0.0, "initial_pause": (0,)},
}


def _markdown(table: pd.DataFrame) -> str:
    return table.to_markdown(index=False, floatfmt=".4g")


def dataset_tables(root: str, fold: int | None, folds: int, models: list[str]) -> tuple[pd.DataFrame, pd.DataFrame]:
    """The score table and the error breakdown by frame kind on ``root`` (all frames, or test
    fold ``fold`` of ``folds``)."""
    from snnmap.data import load_dataset
    from snnmap.modelfile import load_model
    from snnmap.training.ceiling import breakdown_table, model_predictions, operator_predictions, score_table
    from snnmap.training.data import load_training_data, train_test_names

    sequences = list(load_dataset(root))
    if fold is not None:
        test = set(train_test_names(load_training_data(root), fold, folds)[1])
        sequences = [s for s in sequences if s.name in test]
    predictions = operator_predictions(sequences)
    for spec in models:
        name, _, path = spec.rpartition("=")
        predictions[name or path] = model_predictions(load_model(path), sequences)
    return score_table(predictions, sequences), breakdown_table(predictions, sequences)


def _print_dataset(root: str, args: argparse.Namespace) -> None:
    scores, breakdown = dataset_tables(root, args.fold, args.folds, args.model)
    print(_markdown(scores), "", "Sign errors by frame kind:", "", _markdown(breakdown), sep="\n")


def settings_table(sequences: int, seed: int) -> pd.DataFrame:
    """Per operator setting of :data:`VARIANTS`: the ceiling and the full-state figures and
    always forward on ``sequences`` freshly simulated sequences (seed ``seed``); drives that
    do not reach the goal within ``max_frames`` are left out and counted (``unfinished``)."""
    from tqdm.auto import tqdm

    from snnmap.data.generate import GeneratorSettings, simulate_sequence
    from snnmap.data.operator import OperatorSettings
    from snnmap.data.rover import RoverSpec
    from snnmap.training.ceiling import operator_predictions, score

    rows = []
    for label, changes in tqdm(VARIANTS.items(), desc="operator settings", unit="setting"):
        changes = dict(changes)
        rover = RoverSpec(**changes.pop("rover", {}))
        settings = GeneratorSettings(rover=rover, operator=OperatorSettings().replace(**changes))
        made = []
        for index in range(sequences):
            try:
                made.append(simulate_sequence(index, seed, settings))
            except RuntimeError:  # did not reach the goal within max_frames: such a setting cannot make a dataset
                pass
        full, public, forward = (score(name, out, [s.commands for s in made]) for name, out in operator_predictions(made).items())
        turning = sum(int((s.commands[:, 0] != s.commands[:, 1]).sum()) for s in made) / public.frames
        rows.append({"setting": label, "unfinished": sequences - len(made), "frames": public.frames, "turn_frames": turning, "ceiling_mse": public.mse,
                     "ceiling_binary_mse": public.binary_mse, "ceiling_error_rate": public.error_rate,
                     "ceiling_error_right": public.error_rate_right, "ceiling_error_left": public.error_rate_left,
                     "full_state_error_rate": full.error_rate, "forward_mse": forward.mse})
    return pd.DataFrame(rows)


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("data", nargs="?", help="a dataset folder (default: generate the default dataset into a temporary folder)")
    parser.add_argument("--fold", type=int, help="score test fold K only (the sweep's split, seed 0)")
    parser.add_argument("--folds", type=int, default=5, help="folds of the split (default 5)")
    parser.add_argument("--model", action="append", default=[], metavar="[NAME=]FILE", help="a trained model file to score too (repeatable)")
    parser.add_argument("--settings", action="store_true", help="tabulate the ceiling over the operator settings of VARIANTS instead")
    parser.add_argument("--sequences", type=int, default=12, help="sequences per setting with --settings (default 12)")
    parser.add_argument("--seed", type=int, default=0, help="seed of the simulated sequences with --settings (default 0)")
    args = parser.parse_args()
    if args.settings:
        print(_markdown(settings_table(args.sequences, args.seed)))
        return 0
    if args.data:
        _print_dataset(args.data, args)
        return 0
    from snnmap.data import generate_dataset

    with tempfile.TemporaryDirectory() as tmp:
        generate_dataset(f"{tmp}/data")
        _print_dataset(f"{tmp}/data", args)
    return 0


if __name__ == "__main__":
    sys.exit(main())
