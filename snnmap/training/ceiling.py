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


def operator_scores(sequences: list) -> list[Score]:
    """The operator-state predictors (full, public) and always forward on ``sequences``
    (:class:`snnmap.data.Sequence`, generated with the operator arrays)."""
    stale = [s.name for s in sequences if any(getattr(s, key) is None for key in OPERATOR_PREDICTORS)]
    if stale:
        raise SnnmapError(f"sequence {stale[0]} has no operator arrays (a dataset from an older snnmap, or real recordings); "
                          "regenerate it with 'snnmap data generate -o DIR --overwrite'")
    labels = [s.commands for s in sequences]
    scores = [score(name, [expectation(getattr(s, key)) for s in sequences], labels) for key, name in OPERATOR_PREDICTORS.items()]
    return scores + [score("always forward", [np.ones(s.commands.shape) for s in sequences], labels)]


def model_score(name: str, model: nn.Module, sequences: list) -> Score:
    """A trained model's figures on ``sequences``, run as the sweep evaluates it."""
    ev = evaluate(model, [to_series(s) for s in sequences])
    return Score(name, ev.frames, ev.mse, ev.error_rate, *ev.channel_error_rates)


def score_table(scores: Iterable[Score]) -> pd.DataFrame:
    """One row per score: predictor, frames, mse, binary_mse, error_rate, error_rate_right, error_rate_left."""
    rows = [{**asdict(s), "binary_mse": s.binary_mse} for s in scores]
    columns = ["predictor", "frames", "mse", "binary_mse", "error_rate", "error_rate_right", "error_rate_left"]
    return pd.DataFrame(rows, columns=columns)
