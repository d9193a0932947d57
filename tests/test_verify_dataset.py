"""``snnmap verify OUT --input DATASET``: every frame of every sequence, one sequence at a time from
zero state, counted in the verdict line, spread over worker processes that die with their parent."""

import dataclasses
import os
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
import torch

from snnmap.cli import main
from snnmap.compilers.program import load_program, save_program
from snnmap.compilers.qgraph import load_qgraph
from snnmap.data import load_dataset, sample_inputs
from snnmap.reference import run_reference


@pytest.fixture(scope="module")
def compiled(tmp_path_factory) -> Path:
    """A narrow LidarSNN (the paper's inputs, one conv stage) rescaled to spike, compiled for generic-core."""
    from snnmap.modelfile import save_model
    from snnmap.models import LidarConfig, build_model, scale_to_spike

    folder = tmp_path_factory.mktemp("verify-dataset")
    model = build_model("lidar-snn", LidarConfig(channels=(2,), fc1=8, fc2=4, fc3=4), seed=0)
    lidar, kinematics = sample_inputs(16, 2, seed=0)
    scale_to_spike(model, torch.as_tensor(lidar), torch.as_tensor(kinematics))
    save_model(model, folder / "tiny.pt")
    out = folder / "out"
    assert main(["compile", str(folder / "tiny.pt"), "--target", "generic-core", "--calibration-frames", "8", "-o", str(out)]) == 0
    return out


@pytest.fixture(scope="module")
def dataset(tmp_path_factory) -> Path:
    """Three generated sequences of different lengths (213, 197 and 244 frames at seed 1)."""
    out = tmp_path_factory.mktemp("data") / "d"
    assert main(["data", "generate", "-o", str(out), "--sequences", "3", "--seed", "1"]) == 0
    return out


def expected(compiled: Path, dataset: Path, cap: int | None = None) -> tuple[int, int, int]:
    """(frames, reference spikes, neuron-steps), each sequence run alone from zero state, batch 1."""
    qgraph, program = load_qgraph(compiled / "qgraph"), load_program(compiled)
    neurons = sum(pop.size for pop in program.populations)
    frames = spikes = 0
    for seq in load_dataset(dataset):
        lidar, kinematics = seq.inputs()
        run = run_reference(qgraph, {"lidar": lidar[:cap, None], "kinematics": kinematics[:cap, None]})
        frames += len(lidar[:cap])
        spikes += sum(int(s.sum()) for s in run.spikes.values())
    return frames, spikes, neurons * frames


def verdict_line(args: list, capsys) -> tuple[int, str]:
    capsys.readouterr()
    code = main([str(a) for a in args])
    return code, capsys.readouterr().out.strip()


def test_every_frame_of_every_sequence_is_verified_and_counted(compiled, dataset, capsys):
    lengths = [seq.frames for seq in load_dataset(dataset)]
    assert len(set(lengths)) == 3  # unequal lengths: a common cut would drop frames
    frames, spikes, neuron_steps = expected(compiled, dataset)
    assert frames == sum(lengths) and spikes > 0
    code, line = verdict_line(["verify", compiled, "--input", dataset, "--workers", "1"], capsys)
    assert code == 0
    assert line == f"bit-exact: yes ({spikes:,} spikes and {neuron_steps:,} neuron-steps compared over {frames:,} frames in 3 sequences)"


def test_frames_caps_each_sequence_and_keeps_the_shorter_ones(compiled, dataset, capsys):
    """200 frames: the 197-frame sequence is verified whole, not dropped."""
    frames, spikes, neuron_steps = expected(compiled, dataset, cap=200)
    assert frames == 197 + 200 + 200
    code, line = verdict_line(["verify", compiled, "--input", dataset, "--frames", "200", "--workers", "1"], capsys)
    assert code == 0
    assert line.endswith(f"({spikes:,} spikes and {neuron_steps:,} neuron-steps compared over 597 frames in 3 sequences, at most 200 frames each)")


def test_sequences_takes_the_first_n(compiled, dataset, capsys):
    code, line = verdict_line(["verify", compiled, "--input", dataset, "--sequences", "2", "--frames", "20", "--workers", "1"], capsys)
    assert code == 0 and "over 40 frames in 2 sequences, at most 20 frames each)" in line


def test_worker_processes_give_the_same_verdict(compiled, dataset, capsys):
    _, one = verdict_line(["verify", compiled, "--input", dataset, "--workers", "1", "--frames", "60"], capsys)
    _, two = verdict_line(["verify", compiled, "--input", dataset, "--workers", "2", "--frames", "60"], capsys)
    assert one == two and one.startswith("bit-exact: yes (") and "180 frames in 3 sequences" in one


def test_a_mismatch_names_the_first_sequence_that_differs(compiled, dataset, tmp_path, capsys):
    broken = tmp_path / "broken"
    shutil.copytree(compiled, broken)
    program = load_program(compiled)
    save_program(dataclasses.replace(program, threshold=np.ones_like(program.threshold)), broken)
    code, out = verdict_line(["verify", broken, "--input", dataset, "--frames", "10", "--workers", "2"], capsys)
    first = load_dataset(dataset)[0].name
    assert code == 1
    head, mismatch = out.splitlines()
    assert head.startswith("bit-exact: no (") and head.endswith("over 30 frames in 3 sequences, at most 10 frames each); 3 of 3 sequences differ")
    assert mismatch.startswith(f"first mismatch: sequence {first}, timestep ") and ": simulator 1, reference 0" in mismatch


def test_the_combined_verdict_names_the_first_sequence_that_differs_in_dataset_order():
    from snnmap.comparison import Mismatch, Verdict, combine

    ok = Verdict(True, 5, 1, 50, 7, None)
    bad = lambda t: Verdict(False, 4, 1, 40, 3, Mismatch(t, 0, "fc", (1,), "spike", 1, 0))  # noqa: E731
    verdict = combine([("a", ok), ("b", bad(3)), ("c", bad(0))])
    assert (verdict.exact, verdict.steps, verdict.neurons, verdict.spikes, verdict.sequences, verdict.differing) == (False, 13, 130, 13, 3, 2)
    assert verdict.line().splitlines() == [
        "bit-exact: no (13 spikes and 130 neuron-steps compared over 13 frames in 3 sequences); 2 of 3 sequences differ",
        "first mismatch: sequence b, timestep 3, layer fc, neuron (1,): simulator 1, reference 0"]


@pytest.mark.parametrize("args, message", [
    (["--sequences", "4"], "holds 3 sequences, fewer than the 4 asked for; pass --sequences 3 or fewer"),
    (["--frames", "245"], "no sequence has 245 frames (the longest has 244); pass --frames 244 or fewer"),
])
def test_asking_for_more_than_the_dataset_holds_is_a_one_line_error(compiled, dataset, capsys, args, message):
    assert main(["verify", str(compiled), "--input", str(dataset), *args]) == 2
    err = capsys.readouterr().err
    assert err.startswith("snnmap: error: ") and err.count("\n") == 1 and message in err


@pytest.mark.parametrize("flag", ["--sequences", "--workers"])
def test_dataset_options_without_a_dataset_are_a_one_line_error(compiled, capsys, flag):
    assert main(["verify", str(compiled), flag, "2"]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and f"a dataset folder; pass --input DATASET_DIR, or drop {flag}" in err


def test_a_corrupt_sequence_file_is_a_one_line_error_from_a_worker(compiled, dataset, tmp_path, capsys):
    shutil.copytree(dataset, tmp_path / "d")
    path = next((tmp_path / "d").glob("*.npz"))
    path.write_bytes(path.read_bytes()[:-10])
    assert main(["verify", str(compiled), "--input", str(tmp_path / "d"), "--frames", "5", "--workers", "2"]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and f"sequence file {path.name} is corrupt" in err


def test_a_frames_file_shorter_than_the_default_is_used_whole(compiled, tmp_path, capsys):
    """compile and verify agree: a 20-frame file (fewer than the default 32) is used whole by both."""
    lidar, kinematics = sample_inputs(20, 1, seed=4)
    np.savez(tmp_path / "short.npz", lidar=lidar, kinematics=kinematics)
    code, out = verdict_line(["compile", compiled.parent / "tiny.pt", "--target", "generic-core", "--input", tmp_path / "short.npz",
                              "-o", tmp_path / "out"], capsys)
    assert code == 0 and "20 frames simulated" in out
    code, line = verdict_line(["verify", compiled, "--input", tmp_path / "short.npz"], capsys)
    assert code == 0 and "over 20 timesteps x 1 sample" in line
    code, line = verdict_line(["verify", compiled], capsys)
    assert code == 0 and "over 32 timesteps x 1 sample" in line


def _children(pid: int) -> list[int]:
    found = []
    for entry in Path("/proc").iterdir():
        if entry.name.isdigit():
            try:
                stat = (entry / "stat").read_text()
            except OSError:
                continue
            if int(stat.rsplit(")", 1)[1].split()[1]) == pid:
                found.append(int(entry.name))
    return found


def _cmdline(pid: int) -> bytes:
    try:
        return Path(f"/proc/{pid}/cmdline").read_bytes()
    except OSError:
        return b""


def _alive(pid: int) -> bool:
    try:
        return Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()[0] != "Z"
    except OSError:
        return False


@pytest.mark.skipif(not Path("/proc/self/stat").exists(), reason="reads the process table from /proc")
def test_workers_exit_when_verify_is_killed(compiled, tmp_path):
    assert main(["data", "generate", "-o", str(tmp_path / "many"), "--sequences", "30", "--seed", "2"]) == 0
    proc = subprocess.Popen([sys.executable, "-m", "snnmap", "verify", str(compiled), "--input", str(tmp_path / "many"), "--workers", "2"],
                            stdout=subprocess.DEVNULL, stderr=subprocess.PIPE)
    try:
        deadline = time.monotonic() + 120
        while len(workers := [c for c in _children(proc.pid) if b"spawn_main" in _cmdline(c)]) < 2:
            assert proc.poll() is None and time.monotonic() < deadline, "verify ended before its workers started"
            time.sleep(0.1)
        time.sleep(1.0)  # initialising or verifying: either way they must end with the parent
        assert proc.poll() is None, "verify finished before it could be killed; give it more work"
        os.kill(proc.pid, signal.SIGKILL)
        proc.wait()
        killed = time.monotonic()
        while any(_alive(w) for w in workers) and time.monotonic() < killed + 15:
            time.sleep(0.05)
        assert not any(_alive(w) for w in workers)
        assert time.monotonic() - killed < 2, "the workers outlived their parent (they only noticed when they had a result to send)"
        err = proc.stderr.read().decode()
        assert "Traceback" not in err, err  # quietly: not a BrokenPipeError when a worker sends its next result
    finally:
        proc.kill()
        proc.wait()
        proc.stderr.close()


def test_compile_on_a_dataset_cuts_every_sequence_and_drops_none(compiled, dataset, tmp_path, capsys):
    """Calibration stacks the sequences at one length: past the shortest (197) it is an error, not a silent drop."""
    code = main(["compile", str(compiled.parent / "tiny.pt"), "--target", "generic-core", "--input", str(dataset),
                 "--calibration-frames", "200", "-o", str(tmp_path / "out")])
    err = capsys.readouterr().err
    assert code == 2 and err.count("\n") == 1 and not (tmp_path / "out").exists()
    assert "the shortest of its 3 sequences has 197 frames, fewer than the 200 asked for" in err and "pass --calibration-frames 197 or fewer" in err


def test_a_worker_whose_setup_fails_reports_it_in_its_first_task(tmp_path):
    """A pool restarts a worker whose initializer raised, forever; snnmap's workers keep the error
    and raise it in their first task, so the command ends with it instead of hanging."""
    import multiprocessing

    from snnmap.errors import SnnmapError
    from snnmap.processes import init_worker
    from snnmap.verify_dataset import _verify_sequence

    setup = (os.getpid(), "snnmap.verify_dataset:_init_worker", str(tmp_path / "missing"), "reference", str(tmp_path), 1)
    with multiprocessing.get_context("spawn").Pool(1, initializer=init_worker, initargs=setup) as pool:
        with pytest.raises(SnnmapError, match="missing"):
            pool.apply(_verify_sequence, ((0, {}, None),))
