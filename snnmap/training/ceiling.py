r"""Predictability ceiling of generated data: how well any predictor could know the operator's keys.

Every generated sequence stores per frame the operator's distribution over the four commands
given its full state (``operator_p_full``) and given its public state (``operator_p_public``;
see :mod:`snnmap.data.operator`). From a distribution :math:`p` the best predictors of a
channel :math:`c \in \{-1, +1\}` are its expectation :math:`E[c]` (lowest MSE: it hedges)
and the sign of it (lowest sign-error rate; an output that is only ever +-1, as the SNN's
spikes, has MSE = 4 x its error rate, ``binary_mse``). Both are scored against the keys
actually pressed, on the same frames as always driving forward and as trained models
(:func:`snnmap.training.train.evaluate`).

Why ``public`` is a ceiling: the key of frame k is a function of the operator's public state
(perceived pose, plan, turn and pause so far), of the private draws it made earlier (a turn's
stop tolerance and overshoot, a pause's length) and of the draws of frame k (a pause start, a
mistaken reverse). The sensors a network sees are the true trajectory plus noise, and the
trajectory depends on those draws only through the keys already pressed, which the public
state holds; so the sensors tell nothing about the draws beyond the public state, and no
predictor from them, stateless or recurrent, beats the posterior the operator module
integrates exactly. ``full`` (every earlier draw known) is lower still: what is left there is
only frame k's own draws. The ceiling may be loose for a given network: it knows the
perceived pose (the delayed, extrapolated one) and the turn in progress, which a stateless
CNN seeing one frame can only estimate.
"""

from __future__ import annotations

from collections.abc import Iterable
from dataclasses import asdict, dataclass

import numpy as np
import pandas as pd
from torch import nn

from snnmap.data.rover import COMMANDS
from snnmap.errors import SnnmapError
from snnmap.training.data import to_series
from snnmap.training.train import evaluate, sign_errors

CHANNELS = np.array(COMMANDS, dtype=float)  # [4, 2]: (right, left) of forward, left, right, reverse
OPERATOR_PREDICTORS = {"operator_p_full": "operator, full state", "operator_p_public": "operator, public state (ceiling)"}


@dataclass(frozen=True)
class Score:
    """A predictor's test figures on a set of frames (rates per channel-frame)."""

    predictor: str
    frames: int
    mse: float
    error_rate: float
    error_rate_right: float
    error_rate_left: float

    @property
    def binary_mse(self) -> float:
        """The MSE of the same predictor with its outputs rounded to +-1 by sign."""
        return 4.0 * self.error_rate


def score(predictor: str, outputs: Iterable[np.ndarray], labels: Iterable[np.ndarray]) -> Score:
    """MSE and sign-error rates of ``outputs`` against ``labels`` (``[T, 2]`` per sequence, pooled)."""
    out, label = (np.concatenate([np.asarray(a, dtype=float) for a in arrays]) for arrays in (outputs, labels))
    spurious, missed = sign_errors(out, label)
    per_channel = (spurious + missed) / len(label)
    return Score(predictor, len(label), float(((out - label) ** 2).mean()), float(per_channel.mean()), *map(float, per_channel))


def expectation(p: np.ndarray) -> np.ndarray:
    """E[c] per channel ``[T, 2]`` of distributions ``[T, 4]`` over :data:`~snnmap.data.rover.COMMANDS`."""
    return np.asarray(p, dtype=float) @ CHANNELS


def operator_predictions(sequences: list) -> dict[str, list[np.ndarray]]:
    """E[c] ``[T, 2]`` per sequence of the operator-state predictors (full, public) and of always
    forward, by name, on ``sequences`` (:class:`snnmap.data.Sequence`, generated with the operator arrays)."""
    stale = [s.name for s in sequences if any(getattr(s, key) is None for key in OPERATOR_PREDICTORS)]
    if stale:
        raise SnnmapError(f"sequence {stale[0]} has no operator arrays (a dataset from an older snnmap, or real recordings); "
                          "regenerate it with 'snnmap data generate -o DIR --overwrite'")
    out = {name: [expectation(getattr(s, key)) for s in sequences] for key, name in OPERATOR_PREDICTORS.items()}
    return {**out, "always forward": [np.ones(s.commands.shape) for s in sequences]}


def model_predictions(model: nn.Module, sequences: list) -> list[np.ndarray]:
    """A trained model's outputs ``[T, 2]`` per sequence, run as the sweep evaluates it."""
    ev = evaluate(model, [to_series(s) for s in sequences])
    return [ev.outputs[s.name] for s in sequences]


def score_table(predictions: dict[str, list[np.ndarray]], sequences: list) -> pd.DataFrame:
    """One row per predictor: predictor, frames, mse, binary_mse, error_rate, error_rate_right, error_rate_left."""
    labels = [s.commands for s in sequences]
    rows = [{**asdict(s), "binary_mse": s.binary_mse} for s in (score(name, out, labels) for name, out in predictions.items())]
    return pd.DataFrame(rows, columns=["predictor", "frames", "mse", "binary_mse", "error_rate", "error_rate_right", "error_rate_left"])


FRAME_KINDS = ("forward held", "turn or pause held", "key changed or reverse")


def frame_kinds(commands: np.ndarray) -> np.ndarray:
    """Per frame, the index into :data:`FRAME_KINDS`: forward or a turning key held from the
    previous frame, else a change of key (a turn starting or ending, every frame of a pause;
    the first frame counts as changed) or a reverse."""
    changed = np.ones(len(commands), bool)
    changed[1:] = (commands[1:] != commands[:-1]).any(axis=1)
    forward, turning = (commands > 0).all(axis=1), commands[:, 0] != commands[:, 1]
    return np.where(changed | ~(forward | turning), 2, np.where(turning, 1, 0))


def breakdown_table(predictions: dict[str, list[np.ndarray]], sequences: list) -> pd.DataFrame:
    """Where each predictor's sign errors fall: per :data:`FRAME_KINDS`, its share of the frames
    and, per predictor, the error rate on those frames (``<name> error_rate``) and the share of
    the predictor's errors that are there (``<name> share``)."""
    kinds = np.concatenate([frame_kinds(s.commands) for s in sequences])
    labels = np.concatenate([s.commands for s in sequences]).astype(float)
    table = pd.DataFrame({"frames": list(FRAME_KINDS), "share_of_frames": [float((kinds == k).mean()) for k in range(len(FRAME_KINDS))]})
    for name, outputs in predictions.items():
        wrong = ((np.concatenate(outputs) > 0) != (labels > 0)).mean(axis=1)
        total = wrong.sum()
        table[f"{name} error_rate"] = [float(wrong[kinds == k].mean()) if (kinds == k).any() else np.nan for k in range(len(FRAME_KINDS))]
        table[f"{name} share"] = [float(wrong[kinds == k].sum() / total) if total else np.nan for k in range(len(FRAME_KINDS))]
    return table
