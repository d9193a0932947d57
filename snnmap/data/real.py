"""Real rover recordings in a plain-text layout, read into the same :class:`Dataset`.

A recording (one sequence) is a folder::

    <recording>/
        commands.csv        header "t,r,l": one row per frame; t in seconds (strictly
                            increasing), r and l the right/left motor directions, +1 or -1
        states.csv          header "t,x,y,vx,vy,theta": one row per frame, the same t as
                            commands.csv (within 1 ms); metres, m/s, radians
        scans/
            00000.csv       header "angle_deg,distance_mm,quality": the scan of frame 0,
            00001.csv       one row per LIDAR sample, as the RPLIDAR SDK's ultra_simple
            ...             prints them ("theta: 12.34 Dist: 01234.50 Q: 47" becomes
                            "12.34,1234.50,47"): angle in degrees in [0, 360], clockwise
                            from the rover's heading; distance in mm, 0 = no return;
                            quality 0..255 (the SDK prints the 6-bit level, 0..63)
        meta.json           optional: {"name": "...", "configuration": "..."}

File k of scans/ (named by its zero-padded frame number, any width) belongs to row k of
both CSV files; there must be exactly one per frame, numbered 0..T-1. Columns may come in
any order and extra columns are ignored; blank lines and lines starting with ``#`` are
skipped. A folder of recordings (each subfolder holding commands.csv) reads as a dataset,
sorted by folder name. Spike images are computed from the scans (:mod:`spikes`); scans
of different lengths are padded with zeros (``scan_lengths`` holds the true lengths).
"""

from __future__ import annotations

import json
import math
import os
from pathlib import Path

import numpy as np

from snnmap.atomic import atomic_write
from snnmap.data.dataset import Dataset, Sequence, _staging
from snnmap.data.spikes import DEFAULT_GRID, SpikeGrid, spike_frames
from snnmap.errors import SnnmapError

COMMAND_COLUMNS = ("t", "r", "l")
STATE_COLUMNS = ("t", "x", "y", "vx", "vy", "theta")
SCAN_COLUMNS = ("angle_deg", "distance_mm", "quality")
_SEE = "see the layout in snnmap.data.real"


def _read_table(path: Path, columns: tuple[str, ...]) -> np.ndarray:
    """Rows of ``columns`` from a CSV file as float64 ``[rows, len(columns)]``."""
    if not path.is_file():
        raise SnnmapError(f"{path} is missing; every recording needs it ({_SEE})")
    try:
        lines = path.read_text().splitlines()
    except UnicodeDecodeError:
        raise SnnmapError(f"{path} is not a text file; write it as UTF-8 CSV ({_SEE})") from None
    numbered = [(n, line) for n, line in enumerate(lines, 1) if line.strip() and not line.lstrip().startswith("#")]
    if not numbered:
        raise SnnmapError(f"{path} is empty; its first line must be the header {','.join(columns)}")
    header = [h.strip() for h in numbered[0][1].split(",")]
    missing = [c for c in columns if c not in header]
    if missing:
        raise SnnmapError(f"{path} lacks column(s) {', '.join(missing)}; its header must name {','.join(columns)}")
    index = [header.index(c) for c in columns]
    out = np.empty((len(numbered) - 1, len(columns)))
    for row, (n, line) in enumerate(numbered[1:]):
        fields = line.split(",")
        if len(fields) != len(header):
            raise SnnmapError(f"{path} line {n} has {len(fields)} fields but the header has {len(header)}; fix that line")
        for col, i in enumerate(index):
            try:
                out[row, col] = float(fields[i])
            except ValueError:
                raise SnnmapError(f"{path} line {n}: {columns[col]} = {fields[i].strip()!r} is not a number; fix that line") from None
    return out


def _bad(path: Path, rows: np.ndarray, what: str, fix: str) -> SnnmapError:
    return SnnmapError(f"{path} row {int(rows[0]) + 1}: {what}; {fix}")


def _read_scan(path: Path) -> np.ndarray:
    scan = _read_table(path, SCAN_COLUMNS)
    a, d, q = scan.T
    if (bad := np.flatnonzero(~np.isfinite(a) | (a < 0) | (a > 360))).size:
        raise _bad(path, bad, f"angle_deg {a[bad[0]]} is outside 0..360", "write angles in degrees")
    if (bad := np.flatnonzero(~np.isfinite(d) | (d < 0))).size:
        raise _bad(path, bad, f"distance_mm {d[bad[0]]} is negative or not finite", "write 0 for no return")
    if (bad := np.flatnonzero((q < 0) | (q > 255) | (q != np.round(q)))).size:
        raise _bad(path, bad, f"quality {q[bad[0]]} is not an integer in 0..255", "write the SDK's quality level")
    return scan


def _scan_files(folder: Path, frames: int) -> list[Path]:
    scans = folder / "scans"
    if not scans.is_dir():
        raise SnnmapError(f"{folder} has no scans/ folder; write one CSV per frame there ({_SEE})")
    numbered: dict[int, Path] = {}
    for path in scans.glob("*.csv"):
        if not path.stem.isdigit():
            raise SnnmapError(f"{path} is not named by its frame number; rename it like 00000.csv ({_SEE})")
        numbered[int(path.stem)] = path
    if len(numbered) != frames:
        raise SnnmapError(f"{scans} has {len(numbered)} scan files but commands.csv has {frames} rows; write one scan per frame")
    missing = [k for k in range(frames) if k not in numbered]
    if missing:
        raise SnnmapError(f"{scans} has no scan for frame {missing[0]}; number the files 0..{frames - 1}")
    return [numbered[k] for k in range(frames)]


def read_real_sequence(folder: str | os.PathLike, grid: SpikeGrid = DEFAULT_GRID) -> Sequence:
    """Read one recording folder (layout in the module docstring) as a :class:`Sequence`."""
    folder = Path(folder)
    if not folder.is_dir():
        raise SnnmapError(f"recording folder {folder} does not exist; point at a folder holding commands.csv, states.csv and scans/")
    meta: dict = {}
    if (folder / "meta.json").is_file():
        try:
            meta = json.loads((folder / "meta.json").read_text())
        except (json.JSONDecodeError, UnicodeDecodeError) as exc:
            raise SnnmapError(f"{folder / 'meta.json'} is not valid JSON ({exc}); fix or delete it") from None
        if not isinstance(meta, dict):
            raise SnnmapError(f'{folder / "meta.json"} must hold a JSON object like {{"configuration": "..."}}')
    cpath, spath = folder / "commands.csv", folder / "states.csv"
    commands = _read_table(cpath, COMMAND_COLUMNS)
    states = _read_table(spath, STATE_COLUMNS)
    frames = len(commands)
    if frames == 0:
        raise SnnmapError(f"{cpath} has no rows; a recording needs at least one frame")
    if len(states) != frames:
        raise SnnmapError(f"{spath} has {len(states)} rows but {cpath.name} has {frames}; write one row per frame in both")
    t = commands[:, 0]
    if not np.isfinite(t).all() or (np.diff(t) <= 0).any():
        bad = np.flatnonzero(~(np.diff(t) > 0))
        raise _bad(cpath, bad + 1 if bad.size else np.array([0]), "t is not strictly increasing", "write one row per frame in time order")
    if (bad := np.flatnonzero(~(np.abs(states[:, 0] - t) <= 1e-3))).size:
        raise _bad(
            spath, bad, f"t = {states[bad[0], 0]} differs from commands.csv ({t[bad[0]]})", "write the same frame times in both files"
        )
    if (bad := np.flatnonzero(~np.isin(commands[:, 1:], (-1.0, 1.0)).all(axis=1))).size:
        raise _bad(cpath, bad, f"(r, l) = {commands[bad[0], 1:].tolist()} is not +1/-1", "write each motor direction as 1 or -1")
    if (bad := np.flatnonzero(~np.isfinite(states[:, 1:]).all(axis=1))).size:
        raise _bad(spath, bad, "a state value is NaN or infinite", "write finite numbers")
    scans = [_read_scan(p) for p in _scan_files(folder, frames)]
    lengths = np.array([len(s) for s in scans], dtype=np.int32)
    width = max(1, int(lengths.max()))
    padded = np.zeros((3, frames, width))
    for k, scan in enumerate(scans):
        padded[:, k, : len(scan)] = scan.T
    angles, distances = padded[0].astype(np.float32), padded[1].astype(np.float32)
    return Sequence(
        name=str(meta.get("name", folder.name)),
        configuration=str(meta.get("configuration", "unknown")),
        spikes=spike_frames(angles, distances, grid),
        states=states[:, 1:].astype(np.float32),
        commands=commands[:, 1:].astype(np.int8),
        times=t.astype(np.float64),
        scan_angles=angles,
        scan_distances=distances,
        scan_quality=padded[2].astype(np.uint8),
        scan_lengths=lengths,
    )


def read_real_dataset(root: str | os.PathLike, grid: SpikeGrid = DEFAULT_GRID) -> Dataset:
    """Read a recording folder, or a folder of recording folders, as an in-memory Dataset.

    Save it in the standard format with :func:`snnmap.data.save_dataset`.
    """
    root = Path(root)
    if (root / "commands.csv").is_file():
        folders = [root]
    elif root.is_dir():
        folders = sorted(p for p in root.iterdir() if (p / "commands.csv").is_file())
    else:
        folders = []
    if not folders:
        raise SnnmapError(f"no recordings found in {root}; a recording folder holds commands.csv, states.csv and scans/ ({_SEE})")
    sequences = tuple(read_real_sequence(f, grid) for f in folders)
    steps = np.concatenate([np.diff(s.times) for s in sequences])
    fps = round(1.0 / float(np.median(steps)), 3) if steps.size else 10.0
    return Dataset(sequences=sequences, source="real", fps=fps, grid={"size": grid.size, "extent": grid.extent}, root=root)


def _fmt(value: float) -> str:
    return f"{value:.9g}" if math.isfinite(value) else "nan"


def write_real_sequence(sequence: Sequence, folder: str | os.PathLike, overwrite: bool = False) -> Path:
    """Write ``sequence`` in the plain recording layout (the reader's exact inverse).

    Angles get 6 decimals and distances 2, exact for the sensor's 1/64-degree and
    1/4-mm steps, so reading it back reproduces the arrays and spike images.
    """
    out = Path(folder)
    with _staging(out, overwrite, kind="recording") as tmp:
        t = sequence.times
        cmd = "".join(f"{t[k]:.6f},{int(r)},{int(l)}\n" for k, (r, l) in enumerate(sequence.commands))
        atomic_write(tmp / "commands.csv", lambda h: h.write("t,r,l\n" + cmd), mode="w")
        rows = "".join(f"{t[k]:.6f}," + ",".join(_fmt(float(v)) for v in state) + "\n" for k, state in enumerate(sequence.states))
        atomic_write(tmp / "states.csv", lambda h: h.write("t,x,y,vx,vy,theta\n" + rows), mode="w")
        (tmp / "scans").mkdir()
        for k in range(sequence.frames):
            n = int(sequence.scan_lengths[k])
            a, d, q = sequence.scan_angles[k, :n], sequence.scan_distances[k, :n], sequence.scan_quality[k, :n]
            body = "".join(f"{float(x):.6f},{float(y):.2f},{int(z)}\n" for x, y, z in zip(a, d, q))
            atomic_write(tmp / "scans" / f"{k:05d}.csv", lambda h, b=body: h.write("angle_deg,distance_mm,quality\n" + b), mode="w")
        meta = json.dumps({"name": sequence.name, "configuration": sequence.configuration}, indent=2) + "\n"
        atomic_write(tmp / "meta.json", lambda h: h.write(meta), mode="w")
    return out
