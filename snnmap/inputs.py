"""Input frames for compile, verify and demo: generated, from a frames file, or a dataset.

Inputs are ``{input name: [T, B, *shape]}``. A *frames file* is an ``.npz`` with one
array per model input (``lidar``, ``kinematics`` for the paper's network), shaped
``[T, B, *shape]`` or ``[T, *shape]`` (batch 1). A *dataset folder* is what
``snnmap data generate`` writes (or real recordings converted to it). ``compile``
calibrates on all its sequences cut to one common length, one sequence per batch entry;
``verify`` checks every frame of every sequence, one sequence at a time
(:mod:`snnmap.verify_dataset`).

Frame counts: generated frames number ``DEFAULT_FRAMES`` (32) unless ``--frames`` /
``--calibration-frames`` says otherwise; a frames file is used whole unless the option was
given, and then it must hold at least that many.
"""

from __future__ import annotations

import zipfile
from collections.abc import Mapping
from pathlib import Path

import numpy as np

from snnmap.errors import SnnmapError

LIDAR_INPUTS = {"lidar": (1, 59, 59), "kinematics": (5,)}
DEFAULT_FRAMES = 32  # generated frames for compile's calibration and verify, and compile's cut of a dataset


def generated_inputs(shapes: Mapping[str, tuple[int, ...]], frames: int, batch: int, seed: int) -> dict[str, np.ndarray]:
    """Seeded simulated LIDAR drives for a network with the paper's two inputs."""
    from snnmap.data import sample_inputs

    if dict(shapes) != LIDAR_INPUTS:
        wanted = ", ".join(f"{k} {'x'.join(map(str, v))}" for k, v in LIDAR_INPUTS.items())
        raise SnnmapError(f"generated frames fit the paper's inputs ({wanted}), this network takes {dict(shapes)}; pass --input FILE with its frames")
    lidar, kinematics = sample_inputs(frames, batch, seed)
    return {"lidar": lidar, "kinematics": kinematics}


FORMATS = "a frames .npz (one array per model input, from numpy.savez) or a dataset folder (snnmap data generate)"
NPZ_MAGIC = b"PK"  # an .npz is a zip archive
NPY_MAGIC = b"\x93NUMPY"


def read_inputs(path: str | Path, shapes: Mapping[str, tuple[int, ...]], frames: int | None = None,
                frames_flag: str = "--frames") -> dict[str, np.ndarray]:
    """Inputs from a frames file or a dataset folder, checked against the network's input shapes.

    ``frames`` None: a frames file whole, a dataset's sequences cut to min(DEFAULT_FRAMES, shortest).
    ``frames`` N: the first N frames, an error naming ``frames_flag`` when there are fewer."""
    path = Path(path)
    if path.is_dir():
        values = _from_dataset(path, frames, frames_flag)
    elif path.is_file():
        values = _from_frames_file(path)
    else:
        raise SnnmapError(f"{path}: no such file or folder; --input takes {FORMATS}")
    out = checked_arrays(values, shapes, str(path))
    out = out if frames is None else {name: value[:frames] for name, value in out.items()}
    steps = {v.shape[:2] for v in out.values()}
    if frames is not None and next(iter(steps))[0] < frames:
        held = next(iter(steps))[0]
        raise SnnmapError(f"{path}: holds {held} frames, fewer than the {frames} asked for; pass {frames_flag} {held} or fewer")
    return out


def checked_arrays(values: Mapping[str, object], shapes: Mapping[str, tuple[int, ...]], where: str) -> dict[str, np.ndarray]:
    """``values`` as float32 ``[T, B, *shape]`` per network input (a ``[T, *shape]`` array gets
    B = 1), every problem a one-line SnnmapError starting with ``where``."""
    missing = set(shapes) - set(values)
    if missing:
        raise SnnmapError(f"{where}: has no array for input(s) {', '.join(sorted(missing))}; it holds {', '.join(sorted(values)) or 'nothing'}")
    out = {}
    for name, shape in shapes.items():
        try:
            value = np.asarray(values[name], np.float32)
        except (TypeError, ValueError):
            raise SnnmapError(f"{where}: input {name!r} is not numeric (a {type(values[name]).__name__}); use arrays of numbers") from None
        if value.shape[1:] == tuple(shape):
            value = value[:, None]
        if value.ndim != len(shape) + 2 or value.shape[2:] != tuple(shape):
            raise SnnmapError(f"{where}: input {name!r} has shape {list(value.shape)}; expected [T, B, {', '.join(map(str, shape))}] or [T, {', '.join(map(str, shape))}]")
        out[name] = value
    steps = {v.shape[:2] for v in out.values()}
    if len(steps) != 1:
        raise SnnmapError(f"{where}: inputs disagree on [T, B]: {sorted(steps)}")
    (frames, batch), = steps
    if frames == 0 or batch == 0:
        raise SnnmapError(f"{where}: holds {frames} frames x {batch} samples; give at least one frame of one sample")
    for name, value in out.items():
        if not np.isfinite(value).all():
            raise SnnmapError(f"{where}: input {name!r} holds non-finite values (nan or inf); give finite numbers")
    return out


def _from_frames_file(path: Path) -> dict[str, np.ndarray]:
    with open(path, "rb") as handle:
        head = handle.read(len(NPY_MAGIC))
    if head.startswith(NPY_MAGIC):
        raise SnnmapError(f"{path}: a single .npy array, not a frames .npz; --input takes {FORMATS}")
    if not head.startswith(NPZ_MAGIC):
        raise SnnmapError(f"{path}: not a frames .npz (not a zip archive); --input takes {FORMATS}")
    try:
        with np.load(path, allow_pickle=False) as npz:
            return {key: npz[key] for key in npz.files}
    except (ValueError, OSError, EOFError, zipfile.BadZipFile) as exc:
        reason = "it holds Python objects, not plain arrays" if "pickle" in str(exc) else f"truncated or damaged: {type(exc).__name__}"
        raise SnnmapError(f"{path}: not a readable frames .npz ({reason}); --input takes {FORMATS}") from None


def _from_dataset(path: Path, frames: int | None, frames_flag: str) -> dict[str, np.ndarray]:
    """Every sequence cut to one length (``frames``, default min(DEFAULT_FRAMES, shortest)),
    stacked on the batch axis; no sequence is dropped, so ``frames`` may not exceed the shortest."""
    from snnmap.data import load_dataset

    dataset = load_dataset(path)
    sequences = [seq.inputs() for seq in dataset]
    if not sequences:
        raise SnnmapError(f"{path}: the dataset lists no sequences; write it again with 'snnmap data generate -o {path} --overwrite'")
    shortest = min(lidar.shape[0] for lidar, _ in sequences)
    length = min(DEFAULT_FRAMES, shortest) if frames is None else frames
    if length > shortest:
        longest = max(s[0].shape[0] for s in sequences)
        if length > longest:
            raise SnnmapError(f"{path}: no sequence has {length} frames (the longest has {longest}); pass {frames_flag} {longest} or fewer")
        raise SnnmapError(f"{path}: the shortest of its {len(sequences)} sequences has {shortest} frames, fewer than the {length} "
                          f"asked for (every sequence is cut to one length); pass {frames_flag} {shortest} or fewer")
    return {"lidar": np.stack([s[0][:length] for s in sequences], axis=1), "kinematics": np.stack([s[1][:length] for s in sequences], axis=1)}
