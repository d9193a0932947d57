"""The cross-validated alpha sweep: every (gain, alpha, fold) SNN and the CNN on the same folds.

Results folder (the driver is its only writer; every file is written atomically)::

    sweep.json            {"format": "snnmap-sweep", "version": 1, "data": {"path", "manifest_sha256"},
                           "folds", "split_seed", "settings": {epochs, window, batch, lr, seed, init_rate, loss}}
    runs.csv              one row per finished run and target (RUN_COLUMNS, the deployment's
                          TARGET_COLUMNS, then ops_<layer> per layer), rewritten after each
                          run or deployment finishes
    models/<run_id>.pt    the trained model (snnmap model file; metrics in its metadata)
    compiled/<run_id>/<target>/   the SNN compiled onto each target (``snnmap compile``'s folder)
    traces/<run_id>.npz   test outputs per test sequence: output_<name> [T, 2] (SNN int8
                          commands, CNN float32) and label_<name> int8 [T, 2]
    summary.{md,csv,json} and *.png   from :func:`snnmap.training.summary.write_summary`

While a sweep writes the folder it holds its lock (:func:`snnmap.folders.folder_lock`): a
second sweep or summary into the same folder is refused. A run counts as trained when ``runs.csv`` has a row for it; its rows are written after the
model and trace files, one per target with status ``pending``. Each target is then deployed
(:mod:`snnmap.training.deploy`: compiled on the training folds' frames, verified bit-exactly
on every test frame, the on-chip MSE and the cost per frame recorded) and its row replaced
by the finished one; the CNN's rows get its MAC energy. So a sweep interrupted at any point
(Ctrl-C, kill -9) resumes by training only the runs without a row and deploying only the
(run, target) pairs whose row is missing or pending: a finished compile is never redone, and
targets may be added to a finished folder (``runs.csv`` files from before targets existed
are deployed the same way). Deployments run in the driver process, one at a time, after
each run is saved. Re-running into a folder with other data or other training settings is
refused; new alphas, gains or targets may be added to an existing folder (the CNN runs are
shared).

Executors: ``local`` with ``workers=1`` trains in this process; ``workers>1`` uses a
:class:`concurrent.futures.ProcessPoolExecutor` (spawned processes, torch threads split
between them). Workers die with the driver, even when it is killed with SIGKILL
(``PR_SET_PDEATHSIG`` on Linux, and a thread in each worker that exits when its parent
changes); an interrupted driver (Ctrl-C, SIGTERM) stops its workers, saves every run that
had already finished and then raises :class:`KeyboardInterrupt`; a save is never cut in
half by an interrupt. ``ray`` submits each run as a Ray task (``num_cpus=1``) to the cluster at
``address`` or to a new local Ray of its own (``address="local"``: never a cluster it was not given) with ``num_cpus=workers`` (default: all cores) and
no dashboard (an ``address`` that does not answer within :data:`RAY_CONNECT_TIMEOUT_S`
is an error); the data travel through the object store and the trained models come back
to the driver, so the cluster needs snnmap installed but no shared file system.
"""

from __future__ import annotations

import contextlib
import io
import json
import math
import os
import signal
import socket
import threading
from collections.abc import Generator, Iterator
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from snnmap.atomic import atomic_write
from snnmap.errors import SnnmapError
from snnmap.folders import LOCK, folder_lock
from snnmap.nn import GAINS
from snnmap.processes import check_worker, init_worker
from snnmap.training import train as _train
from snnmap.training.data import TrainingData, load_training_data
from snnmap.training.deploy import TARGET_COLUMNS, Deployment, deploy_cnn, deploy_snn, target_dirname
from snnmap.training.train import RunResult, RunSpec, TrainSettings

FORMAT = "snnmap-sweep"
VERSION = 1
MAX_ALPHAS = 1_000  # a grid finer than this is a typo in the step, not a plan
MAX_RUNS = 10_000  # each run trains for minutes: more is a cluster-month
EXECUTORS = ("local", "ray")
RAY_CONNECT_TIMEOUT_S = 5.0  # how long a Ray --address may take to accept a connection
RUN_COLUMNS = (
    "run_id", "model", "gain", "alpha", "fold", "folds", "test_mse", "train_loss", "error_rate", "spurious_rate",
    "missed_rate", "test_frames", "synaptic_ops_per_frame", "fc2_macs_per_frame", "elapsed_s", "device",
    "model_file", "trace_file",
)
# written since RUN_COLUMNS, so optional when reading (an older table lacks them: its summary leaves them blank)
LATER_RUN_COLUMNS = ("baseline_mse", "error_rate_right", "error_rate_left")


@dataclass(frozen=True)
class SweepPlan:
    """What to run: SNNs for every gain x alpha, the CNN (optional), each on every fold."""

    alphas: tuple[float, ...]
    gains: tuple[str, ...] = ("1-alpha",)
    folds: int = 5
    split_seed: int = 0
    cnn: bool = True

    def __post_init__(self) -> None:
        bad = [a for a in self.alphas if not 0.0 <= a <= 1.0]
        if not self.alphas or bad:
            raise SnnmapError(f"alphas must be a non-empty list of numbers in [0, 1]{f', not {bad[0]}' if bad else ''}")
        wrong = [g for g in self.gains if g not in GAINS]
        if not self.gains or wrong:
            raise SnnmapError(f"gain must be one of {', '.join(GAINS)}{f', not {wrong[0]!r}' if wrong else ''}")
        if not 1 <= self.folds <= MAX_RUNS:
            raise SnnmapError(f"folds must be a whole number in 1..{MAX_RUNS:,}, not {self.folds}")
        count = self.folds * (len(set(self.alphas)) * len(set(self.gains)) + self.cnn)
        if count > MAX_RUNS:
            raise SnnmapError(f"the sweep has {count:,} runs ({len(self.alphas):,} alphas x {len(self.gains)} gains x {self.folds} folds"
                              f"{', plus the CNN' if self.cnn else ''}), over the limit of {MAX_RUNS:,}; sweep fewer alphas or folds")

    def runs(self) -> list[RunSpec]:
        """Fold-major, so that an interrupted sweep holds complete comparisons for its first folds."""
        out = []
        for fold in range(self.folds):
            if self.cnn:
                out.append(RunSpec("lidar-cnn", fold, self.folds, split_seed=self.split_seed))
            out.extend(RunSpec("lidar-snn", fold, self.folds, a, g, self.split_seed) for g in self.gains for a in self.alphas)
        return out


DEFAULT_TARGETS = ("generic-core",)


def run_row(result: RunResult, model_file: str, trace_file: str) -> dict:
    """The training columns of a finished run's ``runs.csv`` rows (no target columns)."""
    ev, spec = result.evaluation, result.spec
    synaptic = sum(v["per_frame"] for k, v in ev.ops.items() if k != "fc2")
    row = {
        "run_id": spec.run_id, "model": spec.model, "gain": spec.gain or "", "alpha": spec.alpha, "fold": spec.fold,
        "folds": spec.folds, "test_mse": ev.mse, "train_loss": result.metadata["train_loss"][-1],
        "error_rate": ev.error_rate, "error_rate_right": ev.channel_error_rates[0], "error_rate_left": ev.channel_error_rates[1],
        "spurious_rate": ev.spurious_rate, "missed_rate": ev.missed_rate,
        "test_frames": ev.frames, "baseline_mse": ev.baseline_mse, "synaptic_ops_per_frame": synaptic, "fc2_macs_per_frame": ev.ops["fc2"]["per_frame"],
        "elapsed_s": result.metadata["elapsed_s"], "device": result.metadata["settings"]["device"],
        "model_file": model_file, "trace_file": trace_file,
    }
    row.update({f"ops_{k}": v["per_frame"] for k, v in ev.ops.items()})
    return row


def read_runs(results: str | os.PathLike):
    """``runs.csv`` as a DataFrame (empty with RUN_COLUMNS when there is none)."""
    import pandas as pd

    path = Path(results) / "runs.csv"
    if not path.is_file():
        return pd.DataFrame(columns=list(RUN_COLUMNS))
    _check_lines(path)
    try:
        blank = {c: [""] for c in ("alpha", *NUMERIC_TARGET_COLUMNS)}
        table = pd.read_csv(path, dtype={"gain": str}, keep_default_na=False, na_values=blank)
    except (ValueError, pd.errors.ParserError) as exc:
        raise SnnmapError(f"{path} is not a readable runs table ({type(exc).__name__}); restore it or start a new results folder") from None
    missing = [c for c in RUN_COLUMNS if c not in table.columns]
    if missing:
        raise SnnmapError(f"{path} lacks the columns {', '.join(missing)}; it was not written by snnmap sweep")
    _check_numbers(path, table)
    for column in LATER_RUN_COLUMNS:
        table[column] = pd.to_numeric(table[column], errors="coerce") if column in table else np.nan
    for column in ("target", "status", "reason", "compiled_dir"):
        table[column] = table[column].astype(str) if column in table else ""  # a table from before targets has none
    return table


NUMERIC_TARGET_COLUMNS = tuple(c for c in TARGET_COLUMNS if c not in ("target", "status", "reason", "compiled_dir"))
NUMERIC_COLUMNS = ("alpha", "fold", "folds", "test_mse", "train_loss", "error_rate", "spurious_rate", "missed_rate", "test_frames",
                   "synaptic_ops_per_frame", "fc2_macs_per_frame", "elapsed_s")


def _check_lines(path: Path) -> None:
    """Refuse a table cut short or spliced from others: every line ends and has the header's number of fields."""
    import csv

    try:
        text = path.read_text(encoding="utf-8")
    except UnicodeDecodeError:
        raise SnnmapError(f"{path} is not UTF-8 text; it was not written by snnmap sweep: restore it or start a new results folder") from None
    fix = "restore the file, or delete that line and rerun 'snnmap sweep' with the same -o to redo the run"
    if text and not text.endswith("\n"):
        raise SnnmapError(f"{path}: line {text.count(chr(10)) + 1} is cut short (the file does not end with a line break); {fix}")
    reader = csv.reader(io.StringIO(text))
    width = len(next(reader, []))
    for row in reader:
        if len(row) != width:
            raise SnnmapError(f"{path}: line {reader.line_num} has {len(row)} fields where the header has {width} "
                              f"(truncated, or from another table); {fix}")


def _check_numbers(path: Path, table) -> None:
    """Refuse a truncated or garbled table: every numeric cell a number (alpha may be empty: the CNN has none)."""
    import pandas as pd

    for column in NUMERIC_COLUMNS:
        values = pd.to_numeric(table[column], errors="coerce")
        bad = values.isna() & (table[column].notna() if column == "alpha" else True)
        if bad.any():
            row = int(bad.to_numpy().nonzero()[0][0])
            raise SnnmapError(f"{path}: line {row + 2} has {column} = {table[column].iloc[row]!r}, not a number (truncated or garbled); "
                              "restore the file, or delete that line and rerun 'snnmap sweep' with the same -o to redo the run")


def _write_runs(results: Path, rows: list[dict]) -> None:
    import pandas as pd

    table = pd.DataFrame(rows)
    first = list(RUN_COLUMNS) + list(LATER_RUN_COLUMNS) + list(TARGET_COLUMNS)
    ordered = first + sorted(c for c in table.columns if c not in first)
    text = table.reindex(columns=ordered).to_csv(index=False, float_format="%.9g")
    atomic_write(results / "runs.csv", lambda h: h.write(text), mode="w")


def _check_config(results: Path, config: dict) -> None:
    path = results / "sweep.json"
    if path.is_file():
        try:
            old = json.loads(path.read_text())
        except (json.JSONDecodeError, UnicodeDecodeError):
            raise SnnmapError(f"{path} is not valid JSON; restore it or use a new results folder") from None
        if not isinstance(old, dict) or old.get("format") != FORMAT:
            raise SnnmapError(f"{path} is not an snnmap sweep file; use a new results folder")
        for key, label in (("data", "data folder (manifest checksum)"), ("folds", "--folds"), ("split_seed", "--split-seed"), ("settings", "training settings")):
            mine, theirs = config[key], old.get(key)
            if key == "data":
                mine, theirs = mine["manifest_sha256"], (theirs or {}).get("manifest_sha256")
            if key == "settings" and isinstance(theirs, dict) and "loss" not in theirs:
                theirs = {**theirs, "loss": "spikes"}  # written before --loss existed, when the SNN trained on spikes
            if mine != theirs:
                detail = "" if key == "data" else f": folder has {theirs}, this run {mine}"
                raise SnnmapError(f"{results} holds a sweep with another {label}{detail}; rerun with the same settings to resume or choose a new -o folder")
        return
    if results.exists() and not results.is_dir():
        raise SnnmapError(f"{results} is a file; -o needs a results folder")
    if results.is_dir() and any(p.name != LOCK for p in results.iterdir()):
        raise SnnmapError(f"{results} is not empty and holds no sweep.json; choose a new or empty results folder")
    atomic_write(path, lambda h: h.write(json.dumps(config, indent=2) + "\n"), mode="w")


def _save_result(results: Path, result: RunResult) -> tuple[str, str]:
    from snnmap.modelfile import save_model

    run_id = result.spec.run_id
    model_file, trace_file = f"models/{run_id}.pt", f"traces/{run_id}.npz"
    save_model(result.model, results / model_file, result.metadata)
    arrays = {}
    for name, output in result.evaluation.outputs.items():
        arrays[f"output_{name}"], arrays[f"label_{name}"] = output, result.evaluation.labels[name]
    buffer = io.BytesIO()
    np.savez_compressed(buffer, **arrays)
    atomic_write(results / trace_file, lambda h: h.write(buffer.getvalue()))
    return model_file, trace_file


def run_sweep(
    data_dir: str | os.PathLike,
    results: str | os.PathLike,
    plan: SweepPlan,
    settings: TrainSettings = TrainSettings(),
    executor: str = "local",
    workers: int | None = None,
    address: str | None = None,
    progress: bool = True,
    threads: int | None = None,
    targets: tuple[str, ...] = DEFAULT_TARGETS,
    calibration_frames: int = 32,
) -> list[dict]:
    """Train every run of ``plan`` that ``results/runs.csv`` lacks and deploy every (run, target)
    pair whose row is missing or pending; returns all rows (old and new, one per run and target).

    Each finished run and each finished deployment is saved and written to ``runs.csv`` at once.
    Does not summarise. ``threads`` sets torch's CPU threads per run (default: all cores
    in-process, the cores split between local workers, 1 per Ray task). ``targets`` are
    built-in names or ``.toml`` files (none: train only, one row per run with an empty
    target; a later call with targets deploys them); ``calibration_frames`` cuts each
    training sequence for the compiler's calibration.
    """
    from tqdm.auto import tqdm

    from snnmap.hw_models import load_target

    if executor not in EXECUTORS:
        raise SnnmapError(f"executor must be one of {', '.join(EXECUTORS)}, not {executor!r}")
    if workers is not None and workers < 1:
        raise SnnmapError(f"workers must be a positive integer, not {workers}")
    if len(set(targets)) != len(targets):
        raise SnnmapError(f"--targets names a target twice ({','.join(targets)}); name each once")
    if calibration_frames < 1:
        raise SnnmapError(f"calibration frames must be a positive integer, not {calibration_frames}")
    for target in targets:
        load_target(target)  # an unknown name or a bad file is an error before any training
    data = load_training_data(data_dir)
    if plan.folds > len(data):
        raise SnnmapError(f"cannot split {len(data)} sequences into {plan.folds} folds; use --folds {len(data)} or fewer")
    results = Path(results)
    if results.exists() and not results.is_dir():
        raise SnnmapError(f"{results} is a file; -o needs a results folder")
    config = {
        "format": FORMAT, "version": VERSION, "data": {"path": data.root, "manifest_sha256": data.checksum},
        "folds": plan.folds, "split_seed": plan.split_seed, "settings": settings.key(),
    }
    with folder_lock(results, "snnmap sweep"):
        _check_config(results, config)
        rows = _pending_rows(read_runs(results).to_dict("records"), targets)
        trained = {r["run_id"] for r in rows}
        todo = [spec for spec in plan.runs() if spec.run_id not in trained]
        if any(s.model == "lidar-snn" and s.alpha == 1.0 and s.gain == "1-alpha" for s in todo):
            import warnings

            warnings.warn("alpha 1 with gain 1-alpha has zero input gain: that SNN never fires and always outputs -1; use --gain 1 for the integrate-and-fire limit", stacklevel=2)
        if executor == "ray" and address:
            _check_reachable(address)  # before the progress bar, so that the error is the only line
        planned = {spec.run_id for spec in plan.runs()}
        backlog = [r for r in rows if r["status"] == "pending" and r["run_id"] in planned]
        bar = tqdm(total=len(todo), desc="sweep runs", unit="run", disable=not progress)
        deploys = tqdm(total=len(backlog) + len(todo) * len(targets), desc="deployments", unit="compile", disable=not progress)

        def deploy(pending: list[dict]) -> None:
            for row in pending:
                deployment = _deploy(results, data, row, calibration_frames, settings.seed)
                with _deferred_interrupts() as deferred:
                    row.update(deployment.row())
                    _write_runs(results, rows)
                    deploys.set_postfix(last=f"{row['run_id']} on {row['target']}: {deployment.status}")
                    deploys.update()
                if deferred:
                    raise KeyboardInterrupt

        try:
            deploy(backlog)
        except BaseException:
            bar.close()
            deploys.close()
            raise
        stream = {"local": _local, "ray": _ray}[executor](data, todo, settings, workers, address, progress, threads)
        try:
            result, interrupted = next(stream, None), False
            while result is not None:
                with _deferred_interrupts() as deferred:
                    model_file, trace_file = _save_result(results, result)
                    base = run_row(result, model_file, trace_file)
                    fresh = [{**base, **Deployment(target, "pending").row()} for target in targets]
                    rows.extend(fresh or [{**base, **Deployment("", "pending").row(), "status": ""}])
                    _write_runs(results, rows)
                    bar.set_postfix(last=f"{result.spec.run_id} mse {result.evaluation.mse:.4f}")
                    bar.update()
                if not deferred and not interrupted:
                    try:
                        deploy(fresh)
                    except KeyboardInterrupt:
                        deferred = [signal.SIGINT]
                if deferred and not interrupted:
                    interrupted = True  # arrived during the save or a compile: the runner hands over what else has finished, then stops
                    result = _thrown(stream)
                else:
                    result = next(stream, None)
        finally:
            stream.close()
            bar.close()
            deploys.close()
        return rows


def _pending_rows(rows: list[dict], targets: tuple[str, ...]) -> list[dict]:
    """``rows`` with a pending row for every trained run and requested target that has none;
    the target-less rows (a run trained without targets, or a table from before targets)
    become those pending rows, and stay as they are when no target is requested."""
    blank = Deployment("", "pending").row()
    done = {(r["run_id"], r["target"]) for r in rows if r["target"]}
    out, seen = [], set()
    for row in rows:
        if row["target"] or not targets:
            out.append(row)
        if row["run_id"] in seen:
            continue
        seen.add(row["run_id"])
        base = {k: v for k, v in row.items() if k not in blank}
        out.extend({**base, **blank, "target": t} for t in targets if (row["run_id"], t) not in done)
    return out


def _deploy(results: Path, data: TrainingData, row: dict, calibration_frames: int, seed: int) -> Deployment:
    """The deployment of one pending row: the CNN's MAC energy, or the SNN compiled and verified."""
    target = row["target"]
    if row["model"] == "lidar-cnn":
        return deploy_cnn(target, float(row["synaptic_ops_per_frame"]) + float(row["fc2_macs_per_frame"]))
    from snnmap.modelfile import load_model

    model_file = results / str(row["model_file"])
    metadata = load_model(model_file).metadata
    compiled = f"compiled/{row['run_id']}/{target_dirname(target)}"
    return deploy_snn(model_file, data, list(metadata["train_sequences"]), list(metadata["test_sequences"]), target,
                      results / compiled, calibration_frames=calibration_frames, seed=seed, compiled_dir=compiled)


def _thrown(stream: Generator) -> RunResult | None:
    """Throw KeyboardInterrupt into ``stream`` at its yield; return what it yields next (a run
    that had already finished), or let the interrupt through when it has nothing left."""
    try:
        return stream.throw(KeyboardInterrupt())
    except StopIteration:
        raise KeyboardInterrupt from None


@contextlib.contextmanager
def _deferred_interrupts() -> Iterator[list[int]]:
    """Hold SIGINT and SIGTERM while the block runs (in the main thread only); the list gets
    the signals that arrived, for the caller to act on afterwards. Ignored signals stay ignored."""
    received: list[int] = []
    if threading.current_thread() is not threading.main_thread():
        yield received
        return
    previous = {}
    for signum in (signal.SIGINT, signal.SIGTERM):
        if signal.getsignal(signum) not in (signal.SIG_IGN, None):
            previous[signum] = signal.signal(signum, lambda number, frame: received.append(number))
    try:
        yield received
    finally:
        for signum, handler in previous.items():
            signal.signal(signum, handler)


def _one(data: TrainingData, spec: RunSpec, settings: TrainSettings, progress: bool = False, threads: int | None = None) -> RunResult:
    if threads:
        import torch

        torch.set_num_threads(threads)
    return _train.train_run(data, spec, settings, progress=progress)


def _local(data: TrainingData, todo: list[RunSpec], settings: TrainSettings, workers: int | None, address: str | None, progress: bool, threads: int | None) -> Iterator[RunResult]:
    if address:
        raise SnnmapError("--address needs --executor ray")
    if (workers or 1) == 1:
        for spec in todo:
            yield _one(data, spec, settings, progress, threads)
        return
    import multiprocessing
    from concurrent.futures import FIRST_COMPLETED, ProcessPoolExecutor, wait

    threads = threads or max(1, (os.cpu_count() or 1) // workers)
    pool = ProcessPoolExecutor(workers, mp_context=multiprocessing.get_context("spawn"), initializer=init_worker,
                               initargs=(os.getpid(), f"{__name__}:_init_worker", data.root, threads))
    ready: list = []
    try:
        pending = {pool.submit(_worker_run, spec, settings) for spec in todo}
        while pending or ready:
            if not ready:
                finished, pending = wait(pending, return_when=FIRST_COMPLETED)
                ready.extend(finished)
            yield ready.pop(0).result()
    except KeyboardInterrupt:
        _stop_workers(pool)
        # a finished run is never lost: hand over every run whose result came back, then stop
        for future in ready + [f for f in pending if f.done() and not f.cancelled() and f.exception() is None]:
            yield future.result()
        raise
    except BaseException:
        _stop_workers(pool)
        raise
    pool.shutdown()


def _stop_workers(pool) -> None:
    """Cancel the runs not started and end the worker processes now (their runs are lost)."""
    processes = list((getattr(pool, "_processes", None) or {}).values())
    manager = getattr(pool, "_executor_manager_thread", None)
    pool.shutdown(wait=False, cancel_futures=True)
    for process in processes:
        with contextlib.suppress(OSError, ValueError, AttributeError):
            process.terminate()
    for process in processes:
        with contextlib.suppress(OSError, ValueError, AttributeError, AssertionError):
            process.join(5)
    if manager is not None:
        manager.join(5)  # it closes the pool's queues (and their semaphores) once it sees the workers gone


_WORKER_DATA: TrainingData | None = None


def _init_worker(root: str, threads: int) -> None:
    """A worker's set-up (after :func:`snnmap.processes.init_worker`, which ties it to the sweep)."""
    import torch

    global _WORKER_DATA
    from tqdm.std import tqdm

    # tqdm's default lock is a named multiprocessing semaphore; a worker that is ended
    # (interrupt, or its driver killed) would leak it, and Python's resource tracker warns
    tqdm.set_lock(threading.RLock())
    torch.set_num_threads(threads)
    _WORKER_DATA = load_training_data(root)


def _worker_run(spec: RunSpec, settings: TrainSettings) -> RunResult:
    check_worker()
    return _one(_WORKER_DATA, spec, settings)


def _ray(data: TrainingData, todo: list[RunSpec], settings: TrainSettings, workers: int | None, address: str | None, progress: bool, threads: int | None) -> Iterator[RunResult]:
    try:
        import ray
    except ImportError:
        raise SnnmapError("--executor ray needs Ray; install it with: pip install 'snnmap[ray]' (or pip install ray)") from None
    os.environ.setdefault("RAY_USAGE_STATS_ENABLED", "0")
    started = not ray.is_initialized()
    if started:
        try:
            if address:
                ray.init(address=address, logging_level="ERROR", log_to_driver=False)
            else:
                # "local": always a new instance of its own, never a cluster a file of an earlier `ray start` names
                ray.init(address="local", num_cpus=workers or os.cpu_count(), include_dashboard=False, logging_level="ERROR",
                         log_to_driver=False)
        except (ConnectionError, RuntimeError, ValueError) as exc:
            raise SnnmapError(f"cannot start or reach Ray{f' at {address}' if address else ''}: {str(exc).strip().splitlines()[0] if str(exc).strip() else type(exc).__name__}") from None
    try:
        task = ray.remote(num_cpus=1, max_retries=0)(_one)
        shared = ray.put(data)
        limit = workers or len(todo) or 1
        queue, pending = list(todo), []
        while queue or pending:
            while queue and len(pending) < limit:
                pending.append(task.remote(shared, queue.pop(0), settings, False, threads or 1))
            finished, pending = ray.wait(pending, num_returns=1)
            yield ray.get(finished[0])
    finally:
        if started:
            ray.shutdown()


def _check_reachable(address: str, timeout: float = RAY_CONNECT_TIMEOUT_S) -> None:
    """Refuse a Ray ``host:port`` (or ``ray://host:port``) that does not accept a TCP connection
    within ``timeout`` seconds: ray.init itself retries such an address for many minutes.
    Other forms (``auto``, ``local``) are left to Ray."""
    hostport = address.split("://", 1)[1] if "://" in address else address
    host, _, port = hostport.rpartition(":")
    if not host or not port.isdigit():
        return
    try:
        socket.create_connection((host.strip("[]"), int(port)), timeout=timeout).close()
    except OSError as exc:
        reason = f"no answer within {timeout:g} s" if isinstance(exc, TimeoutError) else (exc.strerror or type(exc).__name__).lower()
        raise SnnmapError(f"cannot reach Ray at {address} ({reason}); start the cluster there ('ray start --head'), "
                          "fix --address, or leave --address out to start a local Ray") from None


def parse_alphas(text: str) -> tuple[float, ...]:
    """``"0.1,0.2,...,1.0"`` -> floats; ``a:b:step`` gives the inclusive range; at most
    :data:`MAX_ALPHAS` values, each a finite number."""
    try:
        if ":" in text:
            start, stop, step = (float(x) for x in text.split(":"))
            count = (stop - start) / step + 1
            if not (math.isfinite(count) and count >= 1):
                raise ValueError
            if count > MAX_ALPHAS:
                raise SnnmapError(f"--alphas {text} gives {count:,.0f} alphas, over the limit of {MAX_ALPHAS:,}; use a coarser step")
            alphas = tuple(round(start + i * step, 10) for i in range(round(count)))
        else:
            alphas = tuple(float(x) for x in text.split(",") if x.strip())
        if not all(math.isfinite(a) for a in alphas):
            raise ValueError
    except (ValueError, ZeroDivisionError, OverflowError):
        raise SnnmapError(f"--alphas must be comma-separated numbers (0.1,0.2) or start:stop:step, not {text!r}") from None
    if len(alphas) > MAX_ALPHAS:
        raise SnnmapError(f"--alphas lists {len(alphas):,} alphas, over the limit of {MAX_ALPHAS:,}; sweep fewer")
    return alphas
