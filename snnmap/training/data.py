r"""Training data: the arrays a run needs, sequence-level folds, kinematics scaling, windows.

* :class:`TrainingData` holds, per sequence, the spike images (uint8), the EKF states and
  the label commands, plus the checksum of the dataset folder's ``manifest.json`` (which
  lists every sequence file's sha256, so it identifies the data).
* :func:`split_folds` deals sequences into ``folds`` disjoint folds stratified by wall
  configuration; fold ``k`` is the test set of run ``k`` and the other folds train it, so
  no frame of a test sequence is ever trained on.
* :class:`Standardizer` is per-feature standardisation :math:`z = (k - \mu) / \sigma`
  fitted on the training frames only; :meth:`Standardizer.fold_into` rewrites the first
  kinematics layer so the trained network takes raw kinematics.
* :func:`windows` tiles each training sequence into non-overlapping windows of ``W`` frames
  from a random offset in ``[0, W)`` drawn per sequence and epoch; partial windows are dropped.
"""

from __future__ import annotations

import hashlib
import os
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import torch
from torch import nn

from snnmap.errors import SnnmapError


@dataclass(frozen=True, eq=False)
class Series:
    """One sequence: spikes uint8 ``[T, S, S]``, states float32 ``[T, 5]``, commands int8 ``[T, 2]``."""

    name: str
    configuration: str
    spikes: np.ndarray
    states: np.ndarray
    commands: np.ndarray

    @property
    def frames(self) -> int:
        return len(self.commands)


@dataclass(frozen=True, eq=False)
class TrainingData:
    """The sequences of a dataset folder and the sha256 of its manifest."""

    series: tuple[Series, ...]
    checksum: str
    root: str | None = None

    def __len__(self) -> int:
        return len(self.series)

    def names(self) -> list[str]:
        return [s.name for s in self.series]

    def select(self, names: list[str]) -> list[Series]:
        by_name = {s.name: s for s in self.series}
        return [by_name[n] for n in names]


def manifest_checksum(root: str | os.PathLike) -> str:
    """sha256 of ``root/manifest.json`` (hex)."""
    path = Path(root) / "manifest.json"
    if not path.is_file():
        raise SnnmapError(f"{root} has no manifest.json, so it is not an snnmap dataset folder; make one with 'snnmap data generate -o DIR'")
    return hashlib.sha256(path.read_bytes()).hexdigest()


def load_training_data(root: str | os.PathLike) -> TrainingData:
    """Load and validate a dataset folder (see :func:`snnmap.data.load_dataset`)."""
    from snnmap.data import load_dataset

    dataset = load_dataset(root)
    if len(dataset) < 2:
        raise SnnmapError(f"{root} holds {len(dataset)} sequence(s); training needs at least 2 (one to train, one to test)")
    return TrainingData(tuple(map(to_series, dataset)), manifest_checksum(root), str(Path(root).resolve()))


def to_series(sequence) -> Series:
    """The arrays of a :class:`snnmap.data.Sequence` that training uses."""
    return Series(sequence.name, sequence.configuration, sequence.spikes, sequence.states.astype(np.float32), sequence.commands)


def split_folds(data: TrainingData, folds: int, seed: int = 0) -> list[list[str]]:
    """Sequence names per fold, a deterministic function of the names, configurations and seed.

    Sequences are shuffled within each configuration (sorted by name first, so the order of
    the folder does not matter), then dealt round-robin into the folds, continuing the
    count across configurations: fold sizes differ by at most one and every configuration
    spreads as evenly as its count allows.
    """
    if not isinstance(folds, int) or folds < 2:
        raise SnnmapError(f"folds must be an integer >= 2, not {folds!r}")
    if folds > len(data):
        raise SnnmapError(f"cannot split {len(data)} sequences into {folds} folds; use --folds {len(data)} or fewer")
    rng = np.random.default_rng(np.random.SeedSequence([seed, folds]))
    groups: dict[str, list[str]] = {}
    for s in sorted(data.series, key=lambda s: s.name):
        groups.setdefault(s.configuration, []).append(s.name)
    out: list[list[str]] = [[] for _ in range(folds)]
    slot = 0
    for configuration in sorted(groups):
        names = groups[configuration]
        for i in rng.permutation(len(names)):
            out[slot % folds].append(names[i])
            slot += 1
    return [sorted(f) for f in out]


def train_test_names(data: TrainingData, fold: int, folds: int, seed: int = 0) -> tuple[list[str], list[str]]:
    """``(train, test)`` sequence names of cross-validation run ``fold`` (0-based)."""
    if not isinstance(fold, int) or not 0 <= fold < folds:
        raise SnnmapError(f"fold must be in 0..{folds - 1} for {folds} folds, not {fold!r}")
    parts = split_folds(data, folds, seed)
    return sorted(n for k, p in enumerate(parts) if k != fold for n in p), parts[fold]


@dataclass(frozen=True)
class Standardizer:
    """Per-feature affine map ``z = (k - mean) / std`` (std floored at 1e-6 -> 1)."""

    mean: tuple[float, ...]
    std: tuple[float, ...]

    @classmethod
    def fit(cls, series: list[Series]) -> Standardizer:
        states = np.concatenate([s.states for s in series]).astype(np.float64)
        std = states.std(axis=0)
        return cls(tuple(states.mean(axis=0).tolist()), tuple(np.where(std < 1e-6, 1.0, std).tolist()))

    def apply(self, states: torch.Tensor) -> torch.Tensor:
        mean = torch.tensor(self.mean, dtype=states.dtype, device=states.device)
        return (states - mean) / torch.tensor(self.std, dtype=states.dtype, device=states.device)

    def fold_into(self, layer: nn.Linear) -> None:
        r"""Make ``layer(k)`` equal the old ``layer(z)``: :math:`W' = W\,\mathrm{diag}(1/\sigma)`,
        :math:`b' = b - W' \mu`."""
        with torch.no_grad():
            weight = layer.weight / torch.tensor(self.std, dtype=layer.weight.dtype, device=layer.weight.device)
            shift = weight @ torch.tensor(self.mean, dtype=weight.dtype, device=weight.device)
            layer.weight.copy_(weight)
            if layer.bias is None:
                raise ValueError("folding a standardisation needs a layer with a bias")
            layer.bias.sub_(shift)

    def to_dict(self) -> dict:
        return {"mean": list(self.mean), "std": list(self.std)}


def windows(series: list[Series], window: int, rng: np.random.Generator) -> list[tuple[int, int]]:
    """``(series index, start frame)`` of every full window of one epoch, shuffled."""
    if window < 1:
        raise SnnmapError(f"window must be a positive number of frames, not {window}")
    out = []
    for i, s in enumerate(series):
        offset = int(rng.integers(window)) if s.frames > window else 0
        out.extend((i, start) for start in range(offset, s.frames - window + 1, window))
    if not out:
        raise SnnmapError(f"no training sequence has {window} frames; use a shorter --window (longest has {max(s.frames for s in series)})")
    return [out[i] for i in rng.permutation(len(out))]


def batch_tensors(series: list[Series], picks: list[tuple[int, int]], window: int, device: torch.device) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
    """lidar ``[W, B, 1, S, S]``, raw kinematics ``[W, B, 5]`` and labels ``[W, B, 2]`` (float32)."""
    spikes = np.stack([series[i].spikes[t : t + window] for i, t in picks], axis=1)
    states = np.stack([series[i].states[t : t + window] for i, t in picks], axis=1)
    labels = np.stack([series[i].commands[t : t + window] for i, t in picks], axis=1)
    lidar = torch.from_numpy(spikes).to(device).unsqueeze(2).float()
    return lidar, torch.from_numpy(states).to(device), torch.from_numpy(labels).to(device).float()
