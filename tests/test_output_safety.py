"""What snnmap writes and where: never a file it did not write, no traceback when the system
says no (read-only or full file systems, a closed or full stdout, too few file handles), and
nothing half-written left behind. The file-system cases mount small tmpfs file systems, which
needs root; elsewhere they skip and say why."""

import contextlib
import json
import os
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

from snnmap.cli import main
from snnmap.modelfile import save_model
from snnmap.models import LidarConfig, build_model

TINY = LidarConfig(channels=(2,), fc1=8, fc2=4, fc3=4)


@pytest.fixture(scope="module")
def tiny(tmp_path_factory) -> Path:
    path = tmp_path_factory.mktemp("tiny") / "tiny.pt"
    save_model(build_model("lidar-snn", TINY, seed=0), path)
    return path


@pytest.fixture(scope="module")
def compiled(tiny, tmp_path_factory) -> Path:
    out = tmp_path_factory.mktemp("compiled") / "out"
    assert main(["compile", str(tiny), "--target", "generic-core", "--calibration-frames", "2", "-o", str(out)]) == 0
    return out


def _error(capsys, args: list) -> str:
    capsys.readouterr()
    try:
        code = main([str(a) for a in args])
    except SystemExit as exc:
        code = exc.code
    err = capsys.readouterr().err
    assert code == 2, err
    errors = [line for line in err.splitlines() if line.startswith("snnmap: error: ")]
    assert len(errors) == 1 and err.endswith(errors[0] + "\n") and "Traceback" not in err, err
    assert all(line.startswith("snnmap: ") for line in err.splitlines()), err  # warnings, then the error; nothing else
    return errors[0]


def _tree(folder: Path) -> dict[str, bytes | None]:
    return {str(p.relative_to(folder)): (p.read_bytes() if p.is_file() else None) for p in sorted(folder.rglob("*"))}


# --- never a file snnmap did not write ----------------------------------------------------------

def test_compile_into_a_folder_of_the_users_is_refused_and_keeps_the_file(tiny, tmp_path, capsys):
    (tmp_path / "out").mkdir()
    (tmp_path / "out" / "notes.txt").write_text("mine")
    err = _error(capsys, ["compile", tiny, "--target", "generic-core", "--calibration-frames", "2", "-o", tmp_path / "out"])
    assert "was not written by 'snnmap compile' (it holds notes.txt); choose a new or empty -o OUTDIR" in err
    assert _tree(tmp_path) == {"out": None, "out/notes.txt": b"mine"}


def test_a_compiled_folder_is_replaced_only_while_it_holds_nothing_of_the_users(compiled, tiny, tmp_path, capsys):
    out = tmp_path / "out"
    shutil.copytree(compiled, out)
    args = ["compile", tiny, "--target", "generic-core", "--calibration-frames", "2", "-o", out]
    assert main([str(a) for a in args]) == 0  # its own folder: replaced
    (out / "notes.txt").write_text("mine")
    (out / "plots").mkdir()
    before = _tree(out)
    err = _error(capsys, args)
    assert "holds files snnmap did not write (notes.txt, plots); move them out of the folder" in err
    assert _tree(out) == before


def test_a_compiled_folder_from_before_markers_is_recognised(compiled, tiny, tmp_path):
    out = tmp_path / "out"
    shutil.copytree(compiled, out)
    (out / ".snnmap.json").unlink()
    assert main(["compile", str(tiny), "--target", "generic-core", "--calibration-frames", "2", "-o", str(out)]) == 0
    assert json.loads((out / ".snnmap.json").read_text())["kind"] == "compiled"


def test_a_folder_of_another_kind_is_not_taken_for_a_compiled_one(compiled, tiny, tmp_path, capsys):
    marker = json.loads((compiled / ".snnmap.json").read_text())
    (tmp_path / "ds").mkdir()
    (tmp_path / "ds" / ".snnmap.json").write_text(json.dumps({**marker, "kind": "dataset", "files": {}}))
    err = _error(capsys, ["compile", tiny, "--target", "generic-core", "-o", tmp_path / "ds"])
    assert "is a snnmap dataset folder (written by 'snnmap data generate'), not a compiled folder" in err


def test_data_generate_overwrite_replaces_only_a_dataset(tmp_path, capsys):
    (tmp_path / "photos").mkdir()
    (tmp_path / "photos" / "cat.jpg").write_bytes(b"\xff\xd8")
    err = _error(capsys, ["data", "generate", "-o", tmp_path / "photos", "--sequences", "1", "--overwrite"])
    assert "was not written by 'snnmap data generate' (it holds cat.jpg)" in err
    assert _tree(tmp_path / "photos") == {"cat.jpg": b"\xff\xd8"}
    ds = tmp_path / "ds"
    assert main(["data", "generate", "-o", str(ds), "--sequences", "1"]) == 0
    assert main(["data", "generate", "-o", str(ds), "--sequences", "1", "--overwrite"]) == 0
    (ds / "labels.csv").write_text("mine")
    err = _error(capsys, ["data", "generate", "-o", ds, "--sequences", "1", "--overwrite"])
    assert "holds files snnmap did not write (labels.csv)" in err and (ds / "labels.csv").read_text() == "mine"


def test_data_show_writes_figures_only_into_its_own_folder(tmp_path, capsys):
    assert main(["data", "generate", "-o", str(tmp_path / "ds"), "--sequences", "1"]) == 0
    (tmp_path / "figs").mkdir()
    (tmp_path / "figs" / "trajectories.png").write_bytes(b"my own figure")
    err = _error(capsys, ["data", "show", tmp_path / "ds", "-o", tmp_path / "figs"])
    assert "figs" in err and (tmp_path / "figs" / "trajectories.png").read_bytes() == b"my own figure"
    assert main(["data", "show", str(tmp_path / "ds"), "-o", str(tmp_path / "mine")]) == 0
    assert main(["data", "show", str(tmp_path / "ds"), "-o", str(tmp_path / "mine")]) == 0  # its own folder again
    assert json.loads((tmp_path / "mine" / ".snnmap.json").read_text())["kind"] == "figures"


@pytest.mark.parametrize("command", [["new", "lidar-snn"], ["export", "TINY"]])
def test_a_file_of_the_users_is_not_replaced_by_a_model_or_nir_file(tiny, tmp_path, capsys, command):
    notes = tmp_path / "notes.txt"
    notes.write_text("mine")
    err = _error(capsys, [tiny if a == "TINY" else a for a in command] + ["-o", notes])
    assert "notes.txt exists and is not a" in err and notes.read_text() == "mine"


def test_a_model_and_a_nir_file_of_snnmaps_are_replaced(tiny, tmp_path):
    for _ in range(2):
        assert main(["new", "lidar-snn", "-o", str(tmp_path / "m.pt")]) == 0
        assert main(["export", str(tiny), "-o", str(tmp_path / "m.nir")]) == 0


# --- what the operating system refuses ----------------------------------------------------------

@contextlib.contextmanager
def _tmpfs(path: Path, options: str):
    path.mkdir()
    mounted = subprocess.run(["mount", "-t", "tmpfs", "-o", options, "tmpfs", str(path)], capture_output=True, text=True)
    if mounted.returncode != 0:
        pytest.skip(f"cannot mount a tmpfs here (needs root): {mounted.stderr.strip()}")
    try:
        yield path
    finally:
        subprocess.run(["umount", "-l", str(path)], check=True)


@pytest.fixture
def read_only(tmp_path):
    with _tmpfs(tmp_path / "ro", "ro,size=1m") as path:
        yield path


def _full(tmp_path, size: str):
    return _tmpfs(tmp_path / "full", f"size={size}")


@pytest.mark.parametrize("command", [
    ["compile", "TINY", "--target", "generic-core", "--calibration-frames", "2", "-o", "RO/out"],
    ["export", "TINY", "-o", "RO/m.nir"],
    ["new", "lidar-snn", "-o", "RO/m.pt"],
    ["data", "generate", "-o", "RO/ds", "--sequences", "1"],
    ["demo", "-o", "RO/demo"],
])
def test_a_read_only_location_is_one_line_naming_it(tiny, read_only, capsys, command):
    args = [tiny if a == "TINY" else str(a).replace("RO", str(read_only)) for a in command]
    err = _error(capsys, args)
    assert f"{read_only}/" in err and "read-only file system; choose a writable location" in err
    assert ".tmp" not in err  # the user's path, not the temporary beside it


@pytest.mark.parametrize("command, size", [
    (["compile", "TINY", "--target", "generic-core", "--calibration-frames", "2", "-o", "FULL/out"], "48k"),
    (["data", "generate", "-o", "FULL/ds", "--sequences", "1"], "64k"),
    (["new", "lidar-snn", "-o", "FULL/m.pt"], "64k"),
])
def test_a_full_disk_is_one_line_and_leaves_nothing_behind(tiny, tmp_path, capsys, command, size):
    with _full(tmp_path, size) as full:
        err = _error(capsys, [tiny if a == "TINY" else str(a).replace("FULL", str(full)) for a in command])
        assert f"{full}/" in err and "no space left on device; free some space or choose another location" in err
        assert os.listdir(full) == []


def test_a_full_stdout_and_a_closed_stdout_are_one_line_each(tiny, compiled):
    for args in (["inspect", str(tiny)], ["targets"], ["report", str(compiled)]):
        with open("/dev/full", "w") as full:
            done = subprocess.run([sys.executable, "-m", "snnmap", *args], stdout=full, stderr=subprocess.PIPE, text=True, timeout=120)
        assert done.returncode == 2 and done.stderr == ("snnmap: error: standard output: no space left on device; "
                                                        "free some space or choose another location\n"), (args, done.stderr)
    for args in (["targets"], ["report", str(compiled)]):
        done = subprocess.run(f"{sys.executable} -m snnmap {' '.join(args)} >&-", shell=True, capture_output=True, text=True, timeout=120)
        assert done.returncode == 2 and done.stderr.startswith("snnmap: error: standard output is closed"), done.stderr
        assert done.stderr.count("\n") == 1


def test_too_many_open_files_is_one_line(compiled):
    """Every file handle taken before the command runs: its first open fails with EMFILE."""
    code = ("import os, sys, resource, snnmap.cli, snnmap.outputs, snnmap.sim, snnmap.reference, snnmap.compilers.program, "
            "snnmap.compilers.qgraph, snnmap.comparison\n"
            "resource.setrlimit(resource.RLIMIT_NOFILE, (64, resource.getrlimit(resource.RLIMIT_NOFILE)[1]))\n"
            "held = []\n"
            "while True:\n"
            "    try: held.append(os.open(os.devnull, os.O_RDONLY))\n"
            "    except OSError: break\n"
            "sys.exit(snnmap.cli.main(sys.argv[1:]))")
    done = subprocess.run([sys.executable, "-c", code, "verify", str(compiled), "--frames", "2"], capture_output=True, text=True, timeout=120)
    assert done.returncode == 2 and done.stderr.count("\n") == 1, done.stderr
    assert done.stderr.startswith("snnmap: error: ") and "too many open files; raise the open-file limit (ulimit -n)" in done.stderr


def test_a_zero_batch_or_non_finite_frames_are_refused(compiled, tmp_path, capsys):
    import numpy as np

    np.savez(tmp_path / "empty.npz", lidar=np.zeros((3, 0, 1, 59, 59)), kinematics=np.zeros((3, 0, 5)))
    assert "holds 3 frames x 0 samples" in _error(capsys, ["verify", compiled, "--input", tmp_path / "empty.npz"])
    np.savez(tmp_path / "nan.npz", lidar=np.zeros((3, 1, 59, 59)), kinematics=np.full((3, 5), np.nan))
    assert "input 'kinematics' holds non-finite values" in _error(capsys, ["verify", compiled, "--input", tmp_path / "nan.npz"])


# --- files read back ----------------------------------------------------------------------------

def test_an_edited_report_json_is_refused_in_every_format(compiled, tmp_path, capsys):
    out = tmp_path / "out"
    shutil.copytree(compiled, out)
    document = json.loads((out / "report.json").read_text())
    document["totals"]["energy_pj"] *= 1.05
    (out / "report.json").write_text(json.dumps(document))
    for extra in ([], ["--format", "json"], ["--format", "csv"], ["--against", compiled]):
        assert "report.json: the report does not match its checksum" in _error(capsys, ["report", out, *extra])


def test_report_renders_every_format_from_the_checked_json(compiled, capsys):
    for fmt, stored in (("md", "report.md"), ("csv", "layers.csv")):
        assert main(["report", str(compiled), "--format", fmt]) == 0
        assert capsys.readouterr().out == (compiled / stored).read_text().rstrip("\n") + "\n"


# --- one writer per results folder --------------------------------------------------------------

def test_a_results_folder_being_written_is_refused_to_a_second_writer(tmp_path, capsys):
    from snnmap.folders import folder_lock

    assert main(["data", "generate", "-o", str(tmp_path / "ds"), "--sequences", "2"]) == 0
    results = tmp_path / "results"
    with folder_lock(results, "snnmap sweep"):
        sweep = ["sweep", "--data", tmp_path / "ds", "--alphas", "0.6", "--folds", "2", "--epochs", "1", "-o", results]
        err = _error(capsys, sweep)
        assert f"{results} is being written by another snnmap process (snnmap sweep, pid {os.getpid()})" in err
        (results / "runs.csv").write_text("run_id\n")
        assert "is being written by another snnmap process" in _error(capsys, ["summarize", results])
    assert sorted(p.name for p in results.iterdir()) == ["runs.csv"]  # released: the lock file is gone


def test_the_lock_of_a_killed_writer_is_taken_over_with_a_warning(tmp_path):
    from snnmap.folders import LOCK, folder_lock

    dead = subprocess.run([sys.executable, "-c", "import os; print(os.getpid())"], capture_output=True, text=True, check=True)
    tmp_path.joinpath(LOCK).write_text(json.dumps({"pid": int(dead.stdout), "what": "snnmap sweep"}))
    with pytest.warns(UserWarning, match=f"took over the lock of pid {int(dead.stdout)} \\(snnmap sweep\\), which no longer runs"):
        with folder_lock(tmp_path, "snnmap summarize"):
            assert json.loads(tmp_path.joinpath(LOCK).read_text())["pid"] == os.getpid()
    assert not tmp_path.joinpath(LOCK).exists()


def test_a_lock_held_by_another_process_is_named(tmp_path, capsys):
    holder = subprocess.Popen([sys.executable, "-c", "import sys, time; from snnmap.folders import folder_lock\n"
                               f"with folder_lock({str(tmp_path)!r}, 'snnmap sweep'):\n    print('held', flush=True); time.sleep(60)"],
                              stdout=subprocess.PIPE, text=True)
    try:
        assert holder.stdout.readline() == "held\n"
        (tmp_path / "runs.csv").write_text("run_id\n")
        assert f"(snnmap sweep, pid {holder.pid})" in _error(capsys, ["summarize", tmp_path])
    finally:
        holder.kill()
        holder.wait()
