"""Dataset folders: ``manifest.json`` plus one compressed ``.npz`` per sequence.

Layout of a dataset folder::

    manifest.json       {"format": "snnmap-lidar-dataset", "version": 1,
                         "source": "generated" | "real", "fps": 10,
                         "grid": {"size": 59, "extent": 3.0},
                         "generator": {...settings and seed...} | null,
                         "sequences": [{"name": "seq_000", "configuration": "straight-center",
                                        "frames": 213, "file": "seq_000.npz",
                                        "sha256": "<hex digest of the file>"}, ...]}
    seq_000.npz         arrays (T frames, N samples per scan, S = grid size):
                          spikes          uint8   [T, S, S]  0/1 spike images (bool accepted)
                          states          float32 [T, 5]     EKF (x, y, vx, vy, theta): m, m/s, rad
                          commands        int8    [T, 2]     (r, l) in {+1, -1}, applied after frame k
                          times           float64 [T]        frame time, s
                          scan_angles     float32 [T, N]     deg, clockwise from the rover's heading
                          scan_distances  float32 [T, N]     mm, 0 = no return
                          scan_quality    uint8   [T, N]     0 = no return
                          scan_lengths    int32   [T]        samples used in each row (rest padding)
                          truth           float32 [T, 5]     true state, generated data only (optional)
                          operator_pose   float32 [T, 3]     the pose the operator decided from (optional)
                          operator_p_full float32 [T, 4]     P(command) given the operator's full state,
                                                             commands (forward, left, right, reverse) (optional)
                          operator_p_public float32 [T, 4]   P(command) given its public state (optional)

Frame k holds the scan up to time t_k, the state estimate at t_k and the command the
operator pressed at t_k (in force until t_{k+1}). Archives are written deterministically
(fixed zip timestamps), so the same seed gives byte-identical files. Loading checks the
format, version, files, checksums, keys, dtypes and shapes and raises a one-line
:class:`~snnmap.errors.SnnmapError` naming the problem and the fix.
"""

from __future__ import annotations

import contextlib
import hashlib
import io
import json
import os
import re
import zipfile
from collections.abc import Iterable, Iterator
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from snnmap.atomic import atomic_write
from snnmap.errors import SnnmapError
from snnmap.folders import check_marked_file, file_sha256, staged_folder

FORMAT = "snnmap-lidar-dataset"
VERSION = 1
MANIFEST = "manifest.json"
_NAME = re.compile(r"[A-Za-z0-9_][A-Za-z0-9._-]*")
_FIX = "restore the file or regenerate the dataset with 'snnmap data generate -o DIR --overwrite'"


@dataclass(frozen=True, eq=False)
class Sequence:
    """One recording; arrays as in the module docstring (the optional ones may be None)."""

    name: str
    configuration: str
    spikes: np.ndarray
    states: np.ndarray
    commands: np.ndarray
    times: np.ndarray
    scan_angles: np.ndarray
    scan_distances: np.ndarray
    scan_quality: np.ndarray
    scan_lengths: np.ndarray
    truth: np.ndarray | None = None
    operator_pose: np.ndarray | None = None
    operator_p_full: np.ndarray | None = None
    operator_p_public: np.ndarray | None = None

    @property
    def frames(self) -> int:
        """Number of frames T."""
        return len(self.commands)

    def inputs(self) -> tuple[np.ndarray, np.ndarray]:
        """Network inputs: lidar float32 ``[T, 1, S, S]`` and kinematics float32 ``[T, 5]``."""
        return self.spikes[:, None].astype(np.float32), self.states.astype(np.float32)

    def arrays(self) -> dict[str, np.ndarray]:
        """The arrays stored in the sequence file, by key."""
        out = {key: getattr(self, key) for key, _, _ in _ARRAYS}
        out.update({key: getattr(self, key) for key in _OPTIONAL if getattr(self, key) is not None})
        return out


# key, dtype, shape (T = frames, N = samples per scan, S = grid size)
_ARRAYS: tuple[tuple[str, str, tuple[str, ...]], ...] = (
    ("spikes", "uint8", ("T", "S", "S")),
    ("states", "float32", ("T", 5)),
    ("commands", "int8", ("T", 2)),
    ("times", "float64", ("T",)),
    ("scan_angles", "float32", ("T", "N")),
    ("scan_distances", "float32", ("T", "N")),
    ("scan_quality", "uint8", ("T", "N")),
    ("scan_lengths", "int32", ("T",)),
)
# generated data only (a dataset from before the operator arrays has none of them)
_OPTIONAL = {"truth": ("float32", ("T", 5)), "operator_pose": ("float32", ("T", 3)), "operator_p_full": ("float32", ("T", 4)),
             "operator_p_public": ("float32", ("T", 4))}


@dataclass(frozen=True, eq=False)
class Dataset:
    """A list of sequences plus the manifest fields that describe them."""

    sequences: tuple[Sequence, ...]
    source: str = "generated"
    fps: float = 10.0
    grid: dict | None = None
    generator: dict | None = None
    root: Path | None = None

    def __len__(self) -> int:
        return len(self.sequences)

    def __iter__(self) -> Iterator[Sequence]:
        return iter(self.sequences)

    def __getitem__(self, key: int | str) -> Sequence:
        """A sequence by position or by name."""
        if isinstance(key, str):
            for seq in self.sequences:
                if seq.name == key:
                    return seq
            raise SnnmapError(f"dataset has no sequence named {key!r}; names are {', '.join(s.name for s in self.sequences[:5])}...")
        return self.sequences[key]

    def configurations(self) -> dict[str, int]:
        """Sequence count per configuration."""
        counts: dict[str, int] = {}
        for seq in self.sequences:
            counts[seq.configuration] = counts.get(seq.configuration, 0) + 1
        return counts


def _npz_bytes(arrays: dict[str, np.ndarray]) -> bytes:
    """A compressed .npz archive with fixed timestamps (byte-identical for equal arrays)."""
    buffer = io.BytesIO()
    with zipfile.ZipFile(buffer, "w", compression=zipfile.ZIP_DEFLATED) as archive:
        for key in sorted(arrays):
            info = zipfile.ZipInfo(f"{key}.npy", date_time=(1980, 1, 1, 0, 0, 0))
            info.compress_type = zipfile.ZIP_DEFLATED
            info.external_attr = 0o644 << 16
            member = io.BytesIO()
            np.lib.format.write_array(member, np.ascontiguousarray(arrays[key]), allow_pickle=False)
            archive.writestr(info, member.getvalue())
    return buffer.getvalue()


def _entry(seq: Sequence, data: bytes) -> dict:
    return {
        "name": seq.name,
        "configuration": seq.configuration,
        "frames": seq.frames,
        "file": f"{seq.name}.npz",
        "sha256": hashlib.sha256(data).hexdigest(),
    }


def _staging(out_dir: Path, overwrite: bool, kind: str = "dataset") -> contextlib.AbstractContextManager[Path]:
    """A temporary folder beside ``out_dir``, renamed to it when the block succeeds; only a new
    or empty folder, or (with ``overwrite``) a ``kind`` folder snnmap wrote, is replaced."""
    return staged_folder(out_dir, kind, replace=overwrite, fix="choose a new or empty -o DIR", mode=0o644)


def write_dataset(
    sequences: Iterable[Sequence],
    out_dir: str | os.PathLike,
    *,
    source: str = "generated",
    fps: float = 10.0,
    grid: dict | None = None,
    generator: dict | None = None,
    overwrite: bool = False,
) -> Path:
    """Write ``sequences`` (consumed one at a time) as a dataset folder; returns its path.

    Everything goes into a temporary folder that is renamed to ``out_dir`` at the end, so
    an interrupted run leaves no half-written dataset.
    """
    out = Path(out_dir)
    with _staging(out, overwrite) as tmp:
        entries: list[dict] = []
        for seq in sequences:
            if not _NAME.fullmatch(seq.name) or any(e["name"] == seq.name for e in entries):
                raise SnnmapError(
                    f"sequence name {seq.name!r} is repeated or not a plain file name; give each sequence a unique name of letters, digits, '.', '_' or '-'"
                )
            data = _npz_bytes(seq.arrays())
            atomic_write(tmp / f"{seq.name}.npz", lambda h, d=data: h.write(d))
            entries.append(_entry(seq, data))
        manifest = {
            "format": FORMAT,
            "version": VERSION,
            "source": source,
            "fps": fps,
            "grid": grid,
            "generator": generator,
            "sequences": entries,
        }
        text = json.dumps(manifest, indent=2, sort_keys=True) + "\n"
        atomic_write(tmp / MANIFEST, lambda h: h.write(text), mode="w")
    return out


def save_dataset(dataset: Dataset, out_dir: str | os.PathLike, overwrite: bool = False) -> Path:
    """Write an in-memory :class:`Dataset` (e.g. read from real recordings) to a folder."""
    return write_dataset(
        dataset.sequences,
        out_dir,
        source=dataset.source,
        fps=dataset.fps,
        grid=dataset.grid,
        generator=dataset.generator,
        overwrite=overwrite,
    )


def _read_manifest(root: Path) -> dict:
    if root.exists() and not root.is_dir():
        raise SnnmapError(f"{root} is a file, not a dataset folder; pass the folder that 'snnmap data generate -o DIR' wrote")
    if not root.is_dir():
        raise SnnmapError(f"dataset folder {root} does not exist; create one with 'snnmap data generate -o {root}'")
    path = root / MANIFEST
    if not path.is_file():
        raise SnnmapError(f"{root} has no {MANIFEST}, so it is not an snnmap dataset folder; pass the folder that 'snnmap data generate -o DIR' wrote")
    check_marked_file(root, MANIFEST)  # the manifest holds every sequence's checksum; the folder's marker holds its own
    try:
        manifest = json.loads(path.read_text())
    except (json.JSONDecodeError, UnicodeDecodeError) as exc:
        raise SnnmapError(f"{path} is not valid JSON ({exc}); {_FIX}") from None
    if not isinstance(manifest, dict) or manifest.get("format") != FORMAT:
        found = manifest.get("format") if isinstance(manifest, dict) else type(manifest).__name__
        raise SnnmapError(f"{path} has format {found!r}, not {FORMAT!r}; point at an snnmap LIDAR dataset folder")
    if manifest.get("version") != VERSION:
        raise SnnmapError(f"{path} is dataset version {manifest.get('version')!r} but this snnmap reads version {VERSION}; {_FIX}")
    entries = manifest.get("sequences")
    keys = {"name", "configuration", "frames", "file", "sha256"}
    if not isinstance(entries, list) or not all(isinstance(e, dict) and keys <= set(e) for e in entries):
        raise SnnmapError(f"{path} has no valid 'sequences' list (each entry needs {', '.join(sorted(keys))}); {_FIX}")
    return manifest


def _check_array(name: str, key: str, array: np.ndarray, dtype: str, shape: tuple, dims: dict[str, int]) -> None:
    if key == "spikes" and array.dtype == np.bool_:
        dtype = "bool"
    if array.dtype != np.dtype(dtype):
        raise SnnmapError(f"{name}: array {key!r} has dtype {array.dtype}, expected {dtype}; {_FIX}")
    expected = []
    for dim in shape:
        if isinstance(dim, str):
            dims.setdefault(dim, array.shape[len(expected)] if array.ndim > len(expected) else -1)
            expected.append(dims[dim])
        else:
            expected.append(dim)
    if array.shape != tuple(expected):
        spelled = ", ".join(f"{d}={dims[d]}" if isinstance(d, str) else str(d) for d in shape)
        raise SnnmapError(f"{name}: array {key!r} has shape {list(array.shape)}, expected [{spelled}]; {_FIX}")


def read_sequence_file(
    path: str | os.PathLike, name: str, configuration: str, frames: int | None = None, grid_size: int | None = None
) -> Sequence:
    """Read and validate one sequence ``.npz`` (no checksum check; see :func:`load_dataset`)."""
    path = Path(path)
    label = path.name
    try:
        with np.load(path, allow_pickle=False) as archive:
            arrays = {key: archive[key] for key in archive.files}
    except FileNotFoundError:
        raise SnnmapError(f"sequence file {label} is missing from {path.parent}; {_FIX}") from None
    except (OSError, ValueError, zipfile.BadZipFile, EOFError) as exc:
        raise SnnmapError(f"sequence file {label} is not a readable .npz archive ({type(exc).__name__}); {_FIX}") from None
    dims: dict[str, int] = {}
    if frames is not None:
        dims["T"] = frames
    if grid_size is not None:
        dims["S"] = grid_size
    for key, dtype, shape in _ARRAYS:
        if key not in arrays:
            raise SnnmapError(f"{label}: array {key!r} is missing; {_FIX}")
        _check_array(label, key, arrays[key], dtype, shape, dims)
    optional = {key: arrays.get(key) for key in _OPTIONAL}
    for key, array in optional.items():
        if array is not None:
            _check_array(label, key, array, *_OPTIONAL[key], dims)
    commands = arrays["commands"]
    if not np.isin(commands, (-1, 1)).all():
        raise SnnmapError(f"{label}: 'commands' holds values other than +1/-1; {_FIX}")
    spikes = arrays["spikes"].astype(np.uint8)
    if spikes.max(initial=0) > 1:
        raise SnnmapError(f"{label}: 'spikes' holds values other than 0/1; {_FIX}")
    if not np.isfinite(arrays["states"]).all():
        raise SnnmapError(f"{label}: 'states' holds NaN or infinite values; {_FIX}")
    lengths = arrays["scan_lengths"]
    if (lengths < 0).any() or (lengths > arrays["scan_angles"].shape[1]).any():
        raise SnnmapError(f"{label}: 'scan_lengths' exceeds the scan width {arrays['scan_angles'].shape[1]}; {_FIX}")
    return Sequence(
        name=name,
        configuration=configuration,
        spikes=spikes,
        states=arrays["states"],
        commands=commands,
        times=arrays["times"],
        scan_angles=arrays["scan_angles"],
        scan_distances=arrays["scan_distances"],
        scan_quality=arrays["scan_quality"],
        scan_lengths=lengths,
        **optional,
    )


def sequence_entries(root: str | os.PathLike) -> list[dict]:
    """The manifest's sequence entries of a dataset folder, in order (format and version checked,
    sequence files not read): each has name, configuration, frames, file and sha256."""
    return list(_read_manifest(Path(root))["sequences"])


def grid_size(root: str | os.PathLike) -> int | None:
    """The spike-image size S the manifest records (None when it records none)."""
    return (_read_manifest(Path(root)).get("grid") or {}).get("size")


def load_sequence(root: str | os.PathLike, entry: dict, size: int | None = None) -> Sequence:
    """One sequence of a dataset folder from its manifest ``entry``: file present, checksum,
    arrays validated as :func:`load_dataset` does (``size`` is the grid size S, if known)."""
    root = Path(root)
    path = root / str(entry["file"])
    if not path.is_file():
        raise SnnmapError(f"sequence file {entry['file']} listed in {MANIFEST} is missing from {root}; {_FIX}")
    if file_sha256(path) != entry["sha256"]:
        raise SnnmapError(f"sequence file {entry['file']} is corrupt (its sha256 does not match {MANIFEST}); {_FIX}")
    return read_sequence_file(path, str(entry["name"]), str(entry["configuration"]), int(entry["frames"]), size)


def load_dataset(root: str | os.PathLike) -> Dataset:
    """Load and validate a dataset folder (manifest, files, checksums, arrays)."""
    root = Path(root)
    manifest = _read_manifest(root)
    grid = manifest.get("grid") or {}
    sequences = [load_sequence(root, entry, grid.get("size")) for entry in manifest["sequences"]]
    return Dataset(
        sequences=tuple(sequences),
        source=str(manifest.get("source", "generated")),
        fps=float(manifest.get("fps", 10.0)),
        grid=manifest.get("grid"),
        generator=manifest.get("generator"),
        root=root,
    )
