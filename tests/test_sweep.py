"""The alpha sweep: results table, resumption after a kill, summary files, Ray executor."""

import dataclasses
import json
import os
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from snnmap.data import write_dataset
from snnmap.data.generate import simulate_sequence
from snnmap.errors import SnnmapError
from snnmap.modelfile import load_model
from snnmap.training import sweep as sweep_module
from snnmap.training.summary import write_summary
from snnmap.training.sweep import SweepPlan, parse_alphas, read_runs, run_sweep
from snnmap.training.train import TrainSettings

TINY = TrainSettings(epochs=1, window=10, batch=4, device="cpu")
PLAN = SweepPlan(alphas=(0.5, 1.0), gains=("1",), folds=2)


pytestmark = pytest.mark.usefixtures("one_torch_thread")


@pytest.fixture(scope="module")
def data_dir(tmp_path_factory):
    made = []
    for i in range(6):
        seq = simulate_sequence(i, seed=0)
        made.append(dataclasses.replace(seq, **{k: v[:30] for k, v in seq.arrays().items()}))
    return write_dataset(made, tmp_path_factory.mktemp("tiny") / "data")


@pytest.fixture
def counted(monkeypatch):
    calls = []
    real = sweep_module._train.train_run

    def train_run(data, spec, *args, **kwargs):
        calls.append(spec.run_id)
        return real(data, spec, *args, **kwargs)

    monkeypatch.setattr(sweep_module._train, "train_run", train_run)
    return calls


def test_sweep_writes_runs_models_traces_and_summary(data_dir, tmp_path, counted, monkeypatch):
    out = tmp_path / "results"
    rows = run_sweep(data_dir, out, PLAN, TINY, progress=False, targets=())
    ids = [r.run_id for r in PLAN.runs()]
    assert len(rows) == len(ids) == 6 and counted == ids
    runs = read_runs(out)
    assert list(runs["run_id"]) == ids and runs["test_mse"].between(0, 4).all()
    model = load_model(out / runs["model_file"][1])
    assert model.metadata["run_id"] == ids[1] and model.metadata["test_mse"] == pytest.approx(runs["test_mse"][1])
    with np.load(out / runs["trace_file"][1]) as trace:
        assert any(k.startswith("output_") for k in trace.files) and any(k.startswith("label_") for k in trace.files)
    import snnmap.training.summary as summary_module

    figures, save = [], summary_module._save
    monkeypatch.setattr(summary_module, "_save", lambda figure, path: (figures.append(figure), save(figure, path))[1])
    files = write_summary(out)
    traces = figures[-1].axes  # output traces are drawn last: every panel says what its axes are
    assert all(ax.get_ylabel().startswith("command") for ax in traces) and traces[-1].get_xlabel().startswith("frame")
    for name in ("loss_vs_alpha", "spurious_spikes", "ops_per_frame", "output_traces_gain-1"):
        assert files[name].read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    summary = pd.read_csv(out / "summary.csv", dtype={"gain": str}, keep_default_na=False)
    assert len(summary) == 3 and (summary["runs"] == 2).all()
    welch = json.loads((out / "summary.json").read_text())["welch"]
    assert welch[0]["gain"] == "1" and {"t", "p", "best_alpha", "err_t", "err_p"} <= set(welch[0])
    per_alpha = json.loads((out / "summary.json").read_text())["welch_per_alpha"]
    assert [r["alpha"] for r in per_alpha] == [0.5, 1.0] and {"mse_p", "err_p", "err_snn_mean"} <= set(per_alpha[0])
    assert "Welch" in (out / "summary.md").read_text() and "every alpha vs CNN" in (out / "summary.md").read_text()
    claims = pd.read_csv(files["claims_csv"], dtype={"gain": str})
    assert len(claims) == 5 and json.loads((out / "summary.json").read_text())["claims"][0]["claim"] == claims["claim"][0]
    assert "## The paper's claims" in (out / "summary.md").read_text() and "The paper&#x27;s claims" in files["html"].read_text()
    assert np.allclose((runs["error_rate_right"] + runs["error_rate_left"]) / 2, runs["error_rate"])
    assert summary["error_rate_right"].notna().all() and (summary["error_rate_std"] >= 0).all()
    counted.clear()
    run_sweep(data_dir, out, PLAN, TINY, progress=False, targets=())
    assert counted == []
    old = tmp_path / "old"  # a runs.csv from before the per-channel sign errors and the baseline is still summarised
    shutil.copytree(out / "traces", old / "traces")
    pd.read_csv(out / "runs.csv").drop(columns=["error_rate_right", "error_rate_left", "baseline_mse"]).to_csv(old / "runs.csv", index=False)
    write_summary(old)
    legacy = pd.read_csv(old / "summary.csv")
    assert legacy["error_rate_right"].isna().all() and legacy["error_rate"].notna().all()
    run_sweep(data_dir, out, dataclasses.replace(PLAN, gains=("1", "1-alpha"), alphas=(0.5,)), TINY, progress=False, targets=())
    assert counted == ["snn-a0.5-g1-alpha-f0", "snn-a0.5-g1-alpha-f1"]
    with pytest.raises(SnnmapError, match="another training settings"):
        run_sweep(data_dir, out, PLAN, dataclasses.replace(TINY, epochs=2), progress=False, targets=())


def test_killed_sweep_resumes_without_redoing_finished_runs(data_dir, tmp_path, counted):
    out = tmp_path / "results"
    command = [sys.executable, "-m", "snnmap", "sweep", "--data", str(data_dir), "--alphas", "0.5,1", "--gain", "1", "--folds", "2",
               "--epochs", "2", "--window", "10", "--batch", "4", "--device", "cpu", "--threads", "1", "--targets", "none", "-o", str(out)]
    process = subprocess.Popen(command, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, start_new_session=True)
    deadline = time.monotonic() + 120
    try:
        while time.monotonic() < deadline and process.poll() is None:
            if (out / "runs.csv").is_file() and len(read_runs(out)) >= 1:
                break
            time.sleep(0.02)
        os.killpg(process.pid, signal.SIGKILL)
    finally:
        process.wait()
    finished = read_runs(out)
    total = len(PLAN.runs())
    assert 1 <= len(finished) < total, "the sweep finished before it could be killed"
    stamps = {f: (out / f).stat().st_mtime_ns for f in finished["model_file"]}
    run_sweep(data_dir, out, PLAN, dataclasses.replace(TINY, epochs=2), progress=False, targets=())
    assert sorted(counted) == sorted({r.run_id for r in PLAN.runs()} - set(finished["run_id"]))
    assert {f: (out / f).stat().st_mtime_ns for f in finished["model_file"]} == stamps
    runs = read_runs(out)
    assert len(runs) == total and runs["run_id"].is_unique


def _children(pid: int) -> dict[int, str]:
    """The live child processes of ``pid`` (from /proc) and their command lines."""
    found = {}
    for stat in Path("/proc").glob("[0-9]*/stat"):
        try:
            fields = stat.read_text().rsplit(")", 1)[1].split()
            if int(fields[1]) == pid and fields[0] != "Z":
                found[int(stat.parent.name)] = (stat.parent / "cmdline").read_bytes().replace(b"\0", b" ").decode()
        except (OSError, IndexError, ValueError):
            continue
    return found


def _alive(pid: int) -> bool:
    """Whether ``pid`` runs (a zombie waiting for its new parent to reap it counts as gone)."""
    try:
        return Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()[0] != "Z"
    except (OSError, IndexError):
        return False


@pytest.mark.skipif(not Path("/proc/self/stat").is_file(), reason="reads process parents from /proc (Linux)")
@pytest.mark.parametrize("signum", [signal.SIGKILL, signal.SIGTERM], ids=["SIGKILL", "SIGTERM"])
def test_a_killed_sweep_takes_its_workers_along(data_dir, tmp_path, signum):
    out = tmp_path / "results"
    command = [sys.executable, "-m", "snnmap", "sweep", "--data", str(data_dir), "--alphas", "0.5,1", "--gain", "1", "--folds", "2",
               "--epochs", "3", "--window", "10", "--batch", "4", "--device", "cpu", "--threads", "1", "--workers", "2", "--targets", "none", "-o", str(out)]
    log = tmp_path / "stderr.txt"
    with log.open("w") as stderr:  # a file, not a pipe: workers that outlive the driver would hold a pipe open
        process = subprocess.Popen(command, stdout=subprocess.DEVNULL, stderr=stderr)
    try:
        deadline, workers = time.monotonic() + 180, {}
        while time.monotonic() < deadline and process.poll() is None:
            workers = {pid: line for pid, line in _children(process.pid).items() if "spawn_main" in line}
            if len(workers) == 2 and (out / "runs.csv").is_file() and len(read_runs(out)) >= 1:
                break
            time.sleep(0.05)
        assert process.poll() is None and len(workers) == 2, "the sweep finished, or never started two workers"
        before = len(read_runs(out))
        os.kill(process.pid, signum)
        code = process.wait(timeout=60)
    finally:
        if process.poll() is None:
            process.kill()
            process.wait()
    deadline = time.monotonic() + 5
    while time.monotonic() < deadline and any(_alive(pid) for pid in workers):
        time.sleep(0.05)
    assert not [pid for pid in workers if _alive(pid)], f"workers outlived the driver: {workers}"
    assert len(read_runs(out)) >= before
    err = log.read_text()
    if signum == signal.SIGTERM:
        assert code == 130 and err.splitlines()[-1] == "snnmap: interrupted" and "Traceback" not in err, err
        assert "finished runs are kept" in err
    else:
        assert code == -signal.SIGKILL


def test_sweep_input_errors(data_dir, tmp_path):
    (tmp_path / "busy").mkdir()
    (tmp_path / "busy" / "x").write_text("")
    with pytest.raises(SnnmapError, match="not empty"):
        run_sweep(data_dir, tmp_path / "busy", PLAN, TINY, progress=False, targets=())
    with pytest.raises(SnnmapError, match="folds"):
        run_sweep(data_dir, tmp_path / "r", dataclasses.replace(PLAN, folds=7), TINY, progress=False, targets=())
    with pytest.raises(SnnmapError, match="executor"):
        run_sweep(data_dir, tmp_path / "r", PLAN, TINY, executor="slurm", progress=False, targets=())
    for bad in ((), (1.5,)):
        with pytest.raises(SnnmapError):
            SweepPlan(alphas=bad)
    with pytest.raises(SnnmapError):
        SweepPlan(alphas=(0.5,), gains=("2",))
    assert parse_alphas("0.1:0.3:0.1") == (0.1, 0.2, 0.3) and parse_alphas("0.5, 1") == (0.5, 1.0)
    for bad in ("a,b", "0.1:1:0", "1:0.1:0.1"):
        with pytest.raises(SnnmapError):
            parse_alphas(bad)


def test_sweep_in_worker_processes(data_dir, tmp_path):
    plan = SweepPlan(alphas=(0.5,), gains=("1",), folds=2)
    rows = run_sweep(data_dir, tmp_path / "pool", plan, TINY, workers=2, threads=1, progress=False, targets=())
    assert sorted(r["run_id"] for r in rows) == sorted(r.run_id for r in plan.runs())
    assert len(read_runs(tmp_path / "pool")) == 4


def test_sweep_on_a_local_ray_instance(data_dir, tmp_path):
    pytest.importorskip("ray", reason="ray is not installed (pip install 'snnmap[ray]')")
    out = tmp_path / "ray"
    plan = SweepPlan(alphas=(0.5,), gains=("1",), folds=2, cnn=False)
    rows = run_sweep(data_dir, out, plan, TINY, executor="ray", workers=1, progress=False, targets=())
    assert sorted(r["run_id"] for r in rows) == ["snn-a0.5-g1-f0", "snn-a0.5-g1-f1"]
    runs = read_runs(out)
    assert all((out / f).is_file() for f in runs["model_file"]) and runs["test_mse"].between(0, 4).all()
    assert [r["run_id"] for r in run_sweep(data_dir, out, plan, TINY, progress=False, targets=())] == list(runs["run_id"])


def test_an_unreachable_ray_address_is_a_quick_one_line_error(data_dir, tmp_path):
    pytest.importorskip("ray", reason="ray is not installed (pip install 'snnmap[ray]')")
    start = time.monotonic()
    with pytest.raises(SnnmapError, match=r"cannot reach Ray at 127\.0\.0\.1:1 \(connection refused\); .*--address") as info:
        run_sweep(data_dir, tmp_path / "r", PLAN, TINY, executor="ray", address="127.0.0.1:1", progress=False, targets=())
    assert time.monotonic() - start < 60 and "\n" not in str(info.value)


# The reduced sweep of CI (issue 14): 2 alphas x 2 folds x 1 epoch on the smallest data the
# sweep allows (4 sequences of 12 frames), compiled onto generic-core, plus xylo-audio2,
# which refuses the network and must be a row saying why.
SMALL = TrainSettings(epochs=1, window=6, batch=4, device="cpu")
TARGETS = ("generic-core", "xylo-audio2")


@pytest.fixture(scope="module")
def small_data(tmp_path_factory):
    made = []
    for i in range(4):
        seq = simulate_sequence(i, seed=0)
        made.append(dataclasses.replace(seq, **{k: v[:12] for k, v in seq.arrays().items()}))
    return write_dataset(made, tmp_path_factory.mktemp("small") / "data")


@pytest.fixture(scope="module")
def deployed(small_data, tmp_path_factory):
    import torch

    torch.set_num_threads(1)
    out = tmp_path_factory.mktemp("deployed") / "results"
    run_sweep(small_data, out, PLAN, SMALL, progress=False, targets=TARGETS, calibration_frames=6)
    return out


def test_a_reduced_sweep_records_on_chip_accuracy_and_cost_per_target(deployed):
    runs = read_runs(deployed)
    ids = [r.run_id for r in PLAN.runs()]
    assert len(runs) == len(ids) * len(TARGETS) and set(zip(runs["run_id"], runs["target"])) == {(i, t) for i in ids for t in TARGETS}
    snn = runs[(runs["model"] == "lidar-snn") & (runs["target"] == "generic-core")]
    assert (snn["status"] == "ok").all() and (snn["bit_exact"] == 1).all() and (snn["verified_sequences"] == 2).all()
    assert (snn["verified_frames"] == snn["test_frames"]).all() and snn["onchip_mse"].between(0, 4).all()
    # the motor commands are +-1 spikes, so the MSE is 4 x the error rate, on the chip as in float
    assert np.allclose(snn["onchip_mse"], 4 * snn["onchip_error_rate"])
    assert np.allclose((snn["onchip_error_rate_right"] + snn["onchip_error_rate_left"]) / 2, snn["onchip_error_rate"])
    assert (snn["sops_per_frame"] >= snn["sops_weights_per_frame"]).all() and (snn["sops_weights_per_frame"] > 0).all()
    terms = snn[[c for c in runs.columns if c.startswith("energy_") and c.endswith("_per_frame_pj") and c != "energy_per_frame_pj"]]
    assert terms.shape[1] == 8 and np.allclose(terms.sum(axis=1), snn["energy_per_frame_pj"])
    assert (snn["latency_us"] > 0).all() and (snn["cores"] >= 1).all() and (snn["memory_bits"] > 0).all()
    assert (snn["compute_only_pj_per_frame"] < snn["memory_inclusive_pj_per_frame"]).all()
    for folder in snn["compiled_dir"]:
        assert (deployed / folder / "program.json").is_file() and json.loads((deployed / folder / "report.json").read_text())["totals"]["cores"] >= 1
    xylo = runs[(runs["model"] == "lidar-snn") & (runs["target"] == "xylo-audio2")]
    assert (xylo["status"] == "refused").all() and xylo["reason"].str.len().gt(10).all() and xylo["onchip_mse"].isna().all()
    assert not xylo["reason"].str.contains("\n").any()
    cnn = runs[runs["model"] == "lidar-cnn"]
    assert (cnn["status"] == "cnn").all() and cnn["onchip_mse"].isna().all()
    macs = cnn["synaptic_ops_per_frame"] + cnn["fc2_macs_per_frame"]
    assert np.allclose(cnn["compute_only_pj_per_frame"], macs * 4.6) and np.allclose(cnn["memory_inclusive_pj_per_frame"], macs * (4.6 + 10.0))


def test_the_reduced_sweep_summary_joins_accuracy_and_cost(deployed):
    from browser import assert_renders_cleanly

    files = write_summary(deployed)
    for name in ("loss_vs_alpha", "mse_vs_energy"):
        assert files[name].read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    chips = pd.read_csv(deployed / "summary_chips.csv", dtype={"gain": str}).fillna({"gain": "", "reason": ""})
    core = chips[(chips["target"] == "generic-core") & (chips["model"] == "lidar-snn")]
    assert list(core["alpha"]) == [0.5, 1.0] and (core["runs"] == 2).all() and (core["bit_exact"] == 2).all()
    runs = read_runs(deployed)
    for alpha, row in zip(core["alpha"], core.itertuples()):
        part = runs[(runs["target"] == "generic-core") & (runs["alpha"] == alpha)]
        close = lambda x: pytest.approx(x, rel=1e-5, abs=1e-9)  # noqa: E731  (the CSV keeps 6 digits)
        assert row.onchip_mse_mean == close(part["onchip_mse"].mean()) and row.onchip_mse_std == close(part["onchip_mse"].std(ddof=1))
        assert row.test_mse_mean == close(part["test_mse"].mean())
        assert row.energy_per_frame_pj_mean == close(part["energy_per_frame_pj"].mean())
        assert row.latency_us_std == close(part["latency_us"].std(ddof=1))
        assert row.onchip_loss == close(part["onchip_mse"].mean() - part["test_mse"].mean())
    assert (chips.loc[chips["target"] == "xylo-audio2", "reason"].str.len() > 0).sum() == 2
    payload = json.loads((deployed / "summary.json").read_text())
    assert {"table", "welch", "chips"} <= set(payload) and len(payload["chips"]) == len(chips) == 6
    # float statistics count each training run once, not once per target
    summary = pd.read_csv(deployed / "summary.csv", dtype={"gain": str}, keep_default_na=False)
    assert (summary["runs"] == 2).all()
    text = (deployed / "summary.md").read_text()
    assert "Accuracy and cost on each chip" in text and "| generic-core |" in text
    html = files["html"].read_text()
    assert html.count("data:image/png;base64,") == sum(1 for p in files.values() if p.suffix == ".png")
    assert "every alpha vs CNN" in html  # claims, chips, energy, configurations, best alpha, every alpha: six tables
    assert_renders_cleanly(files["html"], images=sum(1 for p in files.values() if p.suffix == ".png"), tables=6)


def test_a_finished_compile_is_not_redone_and_targets_can_be_added(deployed, small_data, tmp_path, monkeypatch):
    import shutil

    from snnmap.training import deploy

    calls = []
    real = deploy.deploy_snn
    monkeypatch.setattr(sweep_module, "deploy_snn", lambda *a, **k: (calls.append((a[0], a[4])), real(*a, **k))[1])
    run_sweep(small_data, deployed, PLAN, SMALL, progress=False, targets=TARGETS, calibration_frames=6)
    assert calls == []
    # a folder trained without targets, and one from before targets (no target columns), are deployed on resume
    out = tmp_path / "later"
    plan = dataclasses.replace(PLAN, alphas=(0.5,), cnn=False)
    run_sweep(small_data, out, plan, SMALL, progress=False, targets=())
    assert set(read_runs(out)["target"]) == {""}
    table = read_runs(out).drop(columns=["target", "status", "reason", "compiled_dir"])
    table.to_csv(out / "runs.csv", index=False)
    run_sweep(small_data, out, plan, SMALL, progress=False, targets=("generic-core",), calibration_frames=6)
    runs = read_runs(out)
    assert len(calls) == 2 and list(runs["status"]) == ["ok", "ok"] and list(runs["target"]) == ["generic-core"] * 2
    shutil.rmtree(out / "compiled")
    run_sweep(small_data, out, plan, SMALL, progress=False, targets=("generic-core",), calibration_frames=6)
    assert len(calls) == 2, "a deployment with a row is finished, whatever happened to its folder since"


def test_sweep_target_errors(small_data, tmp_path):
    with pytest.raises(SnnmapError, match="unknown target|no-such-chip"):
        run_sweep(small_data, tmp_path / "r", PLAN, SMALL, progress=False, targets=("no-such-chip",))
    assert not (tmp_path / "r").exists()
    with pytest.raises(SnnmapError, match="twice"):
        run_sweep(small_data, tmp_path / "r", PLAN, SMALL, progress=False, targets=("generic-core", "generic-core"))


def test_an_interrupt_during_a_compile_keeps_the_trained_run_pending(small_data, tmp_path, counted, monkeypatch):
    out = tmp_path / "r"
    plan = dataclasses.replace(PLAN, alphas=(0.5,))
    real, calls = sweep_module.deploy_snn, []

    def interrupted(*args, **kwargs):
        calls.append(args[0].name)
        raise KeyboardInterrupt

    monkeypatch.setattr(sweep_module, "deploy_snn", interrupted)
    with pytest.raises(KeyboardInterrupt):
        run_sweep(small_data, out, plan, SMALL, progress=False, targets=("generic-core",), calibration_frames=6)
    runs = read_runs(out)
    assert list(zip(runs["run_id"], runs["status"])) == [("cnn-f0", "cnn"), ("snn-a0.5-g1-f0", "pending")] and calls == ["snn-a0.5-g1-f0.pt"]
    counted.clear()
    monkeypatch.setattr(sweep_module, "deploy_snn", lambda *a, **k: (calls.append(a[0].name), real(*a, **k))[1])
    run_sweep(small_data, out, plan, SMALL, progress=False, targets=("generic-core",), calibration_frames=6)
    assert counted == ["cnn-f1", "snn-a0.5-g1-f1"], "the interrupted run was not trained again"
    assert calls[1:] == ["snn-a0.5-g1-f0.pt", "snn-a0.5-g1-f1.pt"]
    assert set(read_runs(out)["status"]) == {"cnn", "ok"}
