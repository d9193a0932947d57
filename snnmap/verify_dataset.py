"""``snnmap verify OUTDIR --input DATASET``: every frame of every sequence, one sequence at a time.

Each sequence of a dataset folder runs from zero state, batch 1, on the event simulator and on
the integer reference (or a vendor simulator), and the two are compared as
:func:`snnmap.verify.compare` does; the per-sequence verdicts are summed by
:func:`snnmap.verify.combine`, whose first mismatch is that of the first differing sequence in
dataset order. Nothing is cut or dropped unless asked: ``frames`` caps the frames per sequence
(shorter sequences are verified whole) and ``sequences`` takes the first N.

Sequences are spread over ``workers`` processes (default ``os.cpu_count()``, never more than
there are sequences). Each worker loads the program once (its initializer), then reads, checks
and verifies one sequence file at a time, so memory stays at one program plus one sequence's
run per worker; the parent holds only the manifest and the verdicts. Workers ignore Ctrl-C
(the parent handles it and terminates them) and exit on their own when the parent dies.
"""

from __future__ import annotations

import multiprocessing
import os
import signal
import sys
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from snnmap.errors import SnnmapError
from snnmap.processes import check_worker, init_worker
from snnmap.comparison import Verdict, combine

_WORKER: dict[str, Any] = {}  # a worker's program, qgraph, comparison function and dataset root


@dataclass(frozen=True)
class SequenceCheck:
    """One sequence verified by :func:`check_sequences`: its verdict, the simulator's spikes of
    each network output ``{output name: [T, *shape]}`` (the chip's answer) and the totals of the
    cost report of that run (:mod:`snnmap.reports.cost`)."""

    name: str
    frames: int
    verdict: Verdict
    outputs: dict[str, np.ndarray] = field(repr=False)
    totals: dict[str, Any] = field(repr=False)


def _load(outdir: str, against: str, root: str, details: bool = False) -> None:
    """Fill ``_WORKER`` with what verifying one sequence needs (once per process)."""
    from snnmap.compilers.program import load_program
    from snnmap.compilers.qgraph import load_qgraph
    from snnmap.data.dataset import grid_size
    from snnmap.outputs import expected_run

    program = load_program(outdir)
    _WORKER.update(program=program, qgraph=load_qgraph(Path(outdir) / "qgraph"), against=against, root=root,
                   run=expected_run(against, program.target),
                   layers=[pop.name for pop in program.populations], size=grid_size(root), details=details)


def _init_worker(outdir: str, against: str, root: str, threads: int, details: bool = False) -> None:
    """A worker's set-up (after :func:`snnmap.processes.init_worker`): ignore SIGINT (the command
    ends its workers), ``threads`` torch threads, load the program."""
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    import torch

    torch.set_num_threads(threads)
    _load(outdir, against, root, details)


def _verify_sequence(task: tuple[int, dict, int | None]) -> tuple[int, str, Verdict] | tuple[int, str, SequenceCheck]:
    """``(index, manifest entry, frame cap)`` -> ``(index, sequence name, verdict)``: one sequence
    from zero state, batch 1, its first ``cap`` frames (all when None); a :class:`SequenceCheck`
    in place of the verdict in a worker loaded with ``details``."""
    from snnmap.data.dataset import load_sequence
    from snnmap.sim import simulate
    from snnmap.comparison import compare

    check_worker()
    index, entry, cap = task
    w = _WORKER
    lidar, kinematics = load_sequence(w["root"], entry, w["size"]).inputs()
    inputs = {"lidar": lidar[:cap, None], "kinematics": kinematics[:cap, None]}
    trace = simulate(w["program"], inputs)
    verdict = compare(trace, w["run"](w["qgraph"], inputs), w["layers"], w["against"])
    if not w.get("details"):
        return index, str(entry["name"]), verdict
    from snnmap.reports.cost import cost_report

    outputs = {name: trace.spikes[pop][:, 0] for name, pop in w["program"].outputs.items()}
    totals = cost_report(w["program"], trace).totals
    return index, str(entry["name"]), SequenceCheck(str(entry["name"]), verdict.steps, verdict, outputs, totals)


def plan(root: str | Path, frames: int | None = None, sequences: int | None = None,
         names: list[str] | None = None) -> list[tuple[int, dict, int | None]]:
    """The tasks of a dataset verification, ``(index, manifest entry, frame cap)``: the first
    ``sequences`` sequences (all when None; only those named in ``names`` when given, in
    dataset order), each capped at ``frames`` (whole when None).
    One-line errors for an empty dataset, a malformed frame count, or asking for more sequences
    or frames than the dataset has (naming --sequences / --frames)."""
    from snnmap.data.dataset import sequence_entries

    entries = sequence_entries(root)
    if names is not None:
        unknown = sorted(set(names) - {str(e["name"]) for e in entries})
        if unknown:
            raise SnnmapError(f"{root}: the dataset has no sequence {unknown[0]!r}; pass sequences it lists (see 'snnmap data show {root}')")
        entries = [e for e in entries if str(e["name"]) in set(names)]
    if not entries:
        raise SnnmapError(f"{root}: the dataset lists no sequences; write it again with 'snnmap data generate -o {root} --overwrite'")
    for entry in entries:
        if not isinstance(entry["frames"], int) or isinstance(entry["frames"], bool) or entry["frames"] <= 0:
            raise SnnmapError(f"{root}: sequence {entry['name']!r} lists {entry['frames']!r} frames in manifest.json, not a positive "
                              "integer; restore the file or regenerate the dataset with 'snnmap data generate -o DIR --overwrite'")
    if sequences is not None and sequences > len(entries):
        raise SnnmapError(f"{root}: holds {len(entries)} sequences, fewer than the {sequences} asked for; "
                          f"pass --sequences {len(entries)} or fewer")
    chosen = entries[:sequences]
    longest = max(e["frames"] for e in chosen)
    if frames is not None and frames > longest:
        raise SnnmapError(f"{root}: no sequence has {frames} frames (the longest has {longest}); pass --frames {longest} or fewer")
    return [(i, e, frames) for i, e in enumerate(chosen)]


def verify_dataset(outdir: str | Path, root: str | Path, *, against: str = "reference", frames: int | None = None,
                   sequences: int | None = None, workers: int | None = None, progress: bool = True) -> Verdict:
    """Verify a compiled folder on every frame of every sequence of the dataset folder ``root``
    (see the module docstring); the verdict counts the frames and sequences checked."""
    from snnmap.outputs import _existing

    _existing(outdir)
    results = _run(outdir, root, plan(root, frames, sequences), against, workers, progress, details=False)
    return combine([(name, verdict) for _, name, verdict in results], frames)


def check_sequences(outdir: str | Path, root: str | Path, names: list[str], *, against: str = "reference",
                    workers: int | None = None, progress: bool = True) -> tuple[Verdict, list[SequenceCheck]]:
    """Verify the sequences ``names`` of ``root`` whole, as :func:`verify_dataset` does, and keep
    per sequence the simulator's output spikes and its cost-report totals (for the sweep's
    on-chip accuracy and cost); returns the combined verdict and the checks in dataset order."""
    results = _run(outdir, root, plan(root, names=names), against, workers, progress, details=True)
    checks = [check for _, _, check in results]
    return combine([(c.name, c.verdict) for c in checks]), checks


def _run(outdir: str | Path, root: str | Path, tasks: list, against: str, workers: int | None, progress: bool, details: bool) -> list:
    """Run ``tasks`` (from :func:`plan`) on ``workers`` processes; results sorted by dataset order."""
    from tqdm import tqdm

    from snnmap.compilers.program import load_program
    from snnmap.inputs import LIDAR_INPUTS
    from snnmap.outputs import _existing

    outdir = _existing(outdir)
    shapes = {port.name: tuple(port.shape) for port in load_program(outdir).inputs}
    if shapes != LIDAR_INPUTS:
        raise SnnmapError(f"{root}: a dataset folder holds LIDAR frames (lidar 1x59x59, kinematics 5), this network takes {shapes}; "
                          "pass --input FILE.npz with its frames")
    count = min(workers or os.cpu_count() or 1, len(tasks))
    total = sum(min(e["frames"], cap or e["frames"]) for _, e, cap in tasks)
    tasks.sort(key=lambda t: -t[1]["frames"])  # longest first: the last sequence to finish is a short one
    results: list = []
    steps = (lambda r: r[2].frames) if details else (lambda r: r[2].steps)
    with tqdm(total=total, desc=f"verify ({count} worker{'s' if count > 1 else ''})", unit="frame", file=sys.stderr,
              disable=None if progress else True, leave=False) as bar:
        if count == 1:
            _load(str(outdir), against, str(root), details)
            try:
                for task in tasks:
                    results.append(_verify_sequence(task))
                    bar.update(steps(results[-1]))
            finally:
                _WORKER.clear()
        else:
            threads = max(1, (os.cpu_count() or 1) // count)
            context = multiprocessing.get_context("spawn")  # a fresh interpreter: no forked torch or tqdm threads
            setup = (os.getpid(), f"{__name__}:_init_worker", str(outdir), against, str(root), threads, details)
            with context.Pool(count, initializer=init_worker, initargs=setup) as pool:
                for result in pool.imap_unordered(_verify_sequence, tasks):
                    results.append(result)
                    bar.update(steps(result))
    results.sort(key=lambda r: r[0])
    return results
