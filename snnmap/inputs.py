"""Input frames for compile, verify and demo: generated, from a frames file, or a dataset.

Inputs are ``{input name: [T, B, *shape]}``. A *frames file* is an ``.npz`` with one
array per model input, shaped ``[T, B, *shape]`` or ``[T, *shape]`` (batch 1). A *dataset
folder* is what ``snnmap data generate`` writes (or real recordings converted to it).
``compile`` calibrates on all its sequences cut to one common length, one sequence per batch
entry; ``verify`` checks every frame of every sequence, one sequence at a time
(:mod:`snnmap.verify_dataset`).

*Generated frames* (:func:`generated_inputs`) are seeded and sized from the network's
declared inputs: the simulated drives of :mod:`snnmap.data` for a network with exactly the
inputs ``LIDAR_INPUTS``, else spikes at ``SPIKE_RATE`` on each spike input and normal values
(``DENSE_MEAN``, ``DENSE_STD``) on each dense one.

Frame counts: generated frames number ``DEFAULT_FRAMES`` (32) unless the caller asks for
another count; a frames file is used whole unless a count was given, and then it must hold
at least that many. Messages name the caller's own words for the path and the count
(``--input`` and ``--frames`` on the command line, ``calibration=`` or ``inputs=`` in the
Python API).
"""

from __future__ import annotations

import zipfile
from collections.abc import Mapping
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from snnmap.errors import SnnmapError

if TYPE_CHECKING:
    from snnmap.compilers.qgraph import Encoding
    from snnmap.ir.graph import Graph

LIDAR_INPUTS = {"lidar": (1, 59, 59), "kinematics": (5,)}
DEFAULT_FRAMES = 32  # generated frames for compile's calibration and verify, and compile's cut of a dataset
SPIKE_RATE = 0.1
"""Probability that a generated spike input's channel fires at one step. Sparse, as event
inputs are, yet each channel fires about 3 times in 32 steps, so that calibration sees every
input synapse carry events (a channel stays silent over 32 steps x 4 samples with
probability 0.9**128, about 1e-6)."""
DENSE_MEAN, DENSE_STD = 0.0, 1.0
"""The normal law of generated dense (real-valued) inputs: standard normal, as the
standardised features (mean 0, variance 1) a network is usually trained on; signed, so that
both signs of the input weights carry current. The quantizer scales a dense input to the
peak |x| of the calibration frames (about 3.5 std over a few thousand values); a later value
beyond it is clipped, alike on the simulator and the reference."""


def graph_encodings(graph: Graph) -> dict[str, Encoding]:
    """Each input's encoding ("spikes" or "dense") as compile decides it on generated frames.

    This is :func:`snnmap.compilers.pipeline.input_encodings`, compile's own rule: the
    encoding the model declares (``graph.metadata["input_encodings"]``), else the one its
    calibration values show. Generated frames of an undeclared input are spikes, so the rule
    is asked about all-zero frames (events): an undeclared input is "spikes", as lowering's
    default. A compiled program records the outcome in its ``InputPort.encoding``."""
    from snnmap.compilers.pipeline import input_encodings

    return input_encodings(graph, {name: np.zeros((1, 1, *graph.nodes[name].shape), np.float32) for name in graph.input_names})


def _lidar_drives(shapes: Mapping[str, tuple[int, ...]]) -> bool:
    """Whether generated frames are the simulated LIDAR drives: the network takes exactly ``LIDAR_INPUTS``."""
    return {name: tuple(shape) for name, shape in shapes.items()} == LIDAR_INPUTS


def generated_inputs(shapes: Mapping[str, tuple[int, ...]], frames: int, batch: int, seed: int,
                     encodings: Mapping[str, Encoding]) -> dict[str, np.ndarray]:
    """Seeded generated frames ``{name: float32 [frames, batch, *shape]}`` for inputs ``shapes``.

    A network with exactly ``LIDAR_INPUTS`` gets ``batch`` simulated LIDAR drives
    (:func:`snnmap.data.sample_inputs`). Any other gets, independently per value, drawn from
    ``numpy.random.default_rng(seed)`` one input after another in the order of ``shapes``:

    * a spike input (``encodings[name] == "spikes"``): x ~ Bernoulli(``SPIKE_RATE``), one
      event or none per channel and step, E[x] = ``SPIKE_RATE``;
    * a dense input: x ~ Normal(mean ``DENSE_MEAN``, standard deviation ``DENSE_STD``).

    The same arguments give the same arrays."""
    if _lidar_drives(shapes):
        from snnmap.data import sample_inputs

        lidar, kinematics = sample_inputs(frames, batch, seed)
        return {"lidar": lidar, "kinematics": kinematics}
    rng = np.random.default_rng(seed)
    out = {}
    for name, shape in shapes.items():
        size = (frames, batch, *shape)
        values = rng.random(size) < SPIKE_RATE if encodings[name] == "spikes" else rng.normal(DENSE_MEAN, DENSE_STD, size)
        out[name] = values.astype(np.float32)
    return out


def generated_note(shapes: Mapping[str, tuple[int, ...]], frames: int, batch: int, seed: int,
                   encodings: Mapping[str, Encoding]) -> str | None:
    """What :func:`generated_inputs` gives for these arguments, in words for a one-line note:
    ``32 generated frames x 4 samples, seed 0: input 'x' (16,) Bernoulli spikes at rate 0.1 per
    step``. None for the simulated LIDAR drives, which run without a note as they always have."""
    if _lidar_drives(shapes):
        return None
    laws = {"spikes": f"Bernoulli spikes at rate {SPIKE_RATE:g} per step", "dense": f"normal values (mean {DENSE_MEAN:g}, std {DENSE_STD:g})"}
    samples = f" x {batch} samples" if batch > 1 else ""
    each = ", ".join(f"input {name!r} {tuple(shape)} {laws[encodings[name]]}" for name, shape in shapes.items())
    return f"{frames} generated frames{samples}, seed {seed}: {each}"


FORMATS = "a frames .npz (one array per model input, from numpy.savez) or a dataset folder (snnmap data generate)"
NPZ_MAGIC = b"PK"  # an .npz is a zip archive
NPY_MAGIC = b"\x93NUMPY"


def read_inputs(path: str | Path, shapes: Mapping[str, tuple[int, ...]], frames: int | None = None,
                frames_flag: str = "frames=", path_flag: str = "inputs=") -> dict[str, np.ndarray]:
    """Inputs from a frames file or a dataset folder, checked against the network's input shapes.

    ``frames`` None: a frames file whole, a dataset's sequences cut to min(DEFAULT_FRAMES, shortest).
    ``frames`` N: the first N frames, an error naming ``frames_flag`` when there are fewer.
    ``path_flag`` names what gave ``path`` (``--input`` on the command line, ``calibration=`` in the API)."""
    path = Path(path)
    if path.is_dir():
        values = _from_dataset(path, frames, frames_flag)
    elif path.is_file():
        values = _from_frames_file(path, path_flag)
    else:
        raise SnnmapError(f"{path}: no such file or folder; {path_flag} takes {FORMATS}")
    out = checked_arrays(values, shapes, str(path))
    out = out if frames is None else {name: value[:frames] for name, value in out.items()}
    steps = {v.shape[:2] for v in out.values()}
    if frames is not None and next(iter(steps))[0] < frames:
        held = next(iter(steps))[0]
        raise SnnmapError(f"{path}: holds {held} frames, fewer than the {frames} asked for; pass {_given(frames_flag, held)} or fewer")
    return out


def _given(flag: str, value: int) -> str:
    """``flag`` given ``value`` as its caller writes it: ``--frames 3`` or ``frames=3``."""
    return f"{flag}{value}" if flag.endswith("=") else f"{flag} {value}"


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


def _from_frames_file(path: Path, path_flag: str) -> dict[str, np.ndarray]:
    with open(path, "rb") as handle:
        head = handle.read(len(NPY_MAGIC))
    if head.startswith(NPY_MAGIC):
        raise SnnmapError(f"{path}: a single .npy array, not a frames .npz; {path_flag} takes {FORMATS}")
    if not head.startswith(NPZ_MAGIC):
        raise SnnmapError(f"{path}: not a frames .npz (not a zip archive); {path_flag} takes {FORMATS}")
    try:
        with np.load(path, allow_pickle=False) as npz:
            return {key: npz[key] for key in npz.files}
    except (ValueError, OSError, EOFError, zipfile.BadZipFile) as exc:
        reason = "it holds Python objects, not plain arrays" if "pickle" in str(exc) else f"truncated or damaged: {type(exc).__name__}"
        raise SnnmapError(f"{path}: not a readable frames .npz ({reason}); {path_flag} takes {FORMATS}") from None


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
            raise SnnmapError(f"{path}: no sequence has {length} frames (the longest has {longest}); pass {_given(frames_flag, longest)} or fewer")
        raise SnnmapError(f"{path}: the shortest of its {len(sequences)} sequences has {shortest} frames, fewer than the {length} "
                          f"asked for (every sequence is cut to one length); pass {_given(frames_flag, shortest)} or fewer")
    return {"lidar": np.stack([s[0][:length] for s in sequences], axis=1), "kinematics": np.stack([s[1][:length] for s in sequences], axis=1)}
