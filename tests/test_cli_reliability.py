"""User-facing failure modes of the CLI, each through the real entry point: one-line errors,
Ctrl-C, closed pipes, argument ranges, output folders and their temporaries."""

import os
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest
import torch

from snnmap.cli import main
from snnmap.models import MAX_LAYER_ELEMENTS
from test_cli import snnmap_cli


def one_line_error(result: subprocess.CompletedProcess, message: str) -> None:
    assert result.returncode == 2, (result.stdout, result.stderr)
    assert result.stderr.startswith("snnmap: error: ") and result.stderr.count("\n") == 1, result.stderr
    assert message in result.stderr and "Traceback" not in result.stderr


@pytest.fixture(scope="module")
def model_file(tmp_path_factory) -> Path:
    path = tmp_path_factory.mktemp("models") / "m.pt"
    assert main(["new", "lidar-snn", "-o", str(path)]) == 0
    return path


def tampered(model_file: Path, tmp_path: Path, change) -> Path:
    record = torch.load(model_file, weights_only=True)
    del record["sha256"]  # as a version-1 file from before the checksums, so that the check under test is reached
    record["version"] = 1
    change(record)
    torch.save(record, tmp_path / "bad.pt")
    return tmp_path / "bad.pt"


@pytest.mark.parametrize("command", ["inspect", "compile"])
def test_a_config_with_huge_layers_is_refused_before_allocating(model_file, tmp_path, command):
    bad = tampered(model_file, tmp_path, lambda r: r["architecture"]["config"].update(fc1=10**12))
    extra = ["--target", "generic-core", "-o", str(tmp_path / "out")] if command == "compile" else []
    result = snnmap_cli(command, bad, *extra)
    one_line_error(result, f"layer fc1 would have 1,568,000,000,000,000 weights, over the limit of {MAX_LAYER_ELEMENTS:,} per layer")
    assert not (tmp_path / "out").exists()


@pytest.mark.parametrize("change, message", [
    (lambda r: r["architecture"]["config"].update(image_size=10**7), "layer lidar would have 100,000,000,000,000 neurons"),
    (lambda r: r["architecture"]["config"].update(padding=10**6), "layer conv1 would have"),
    (lambda r: r["architecture"]["config"].update(fc1=True), "fc1 must be positive integers"),
    (lambda r: r.update(metadata=[1, 2]), "the model's metadata is a list, not a table"),
    (lambda r: r.update(metadata="notes"), "the model's metadata is a str, not a table"),
])
def test_bad_model_configs_are_one_line_errors(model_file, tmp_path, capsys, change, message):
    assert main(["inspect", str(tampered(model_file, tmp_path, change))]) == 2
    err = capsys.readouterr().err
    assert err.startswith("snnmap: error: ") and message in err and err.count("\n") == 1


@pytest.mark.parametrize("args", [
    ["compile", "MODEL", "--target", "generic-core", "--seed", "-1"],
    ["verify", "OUT", "--seed", "-1"],
    ["data", "generate", "-o", "d", "--seed", "-1"],
    ["new", "lidar-snn", "-o", "m.pt", "--seed", str(2**70)],
    ["train", "--data", "d", "--model", "lidar-snn", "-o", "m.pt", "--split-seed", "4294967296"],
])
def test_seeds_out_of_range_are_argument_errors(tmp_path, args):
    args = [str(tmp_path / "m.pt") if a == "MODEL" else str(tmp_path) if a == "OUT" else a for a in args]
    result = snnmap_cli(*args, cwd=tmp_path)
    one_line_error(result, "a seed must be an integer in 0..4294967295")
    assert not list(tmp_path.iterdir())


def test_the_largest_seed_is_accepted(tmp_path, capsys):
    assert main(["new", "lidar-cnn", "--seed", str(2**32 - 1), "-o", str(tmp_path / "m.pt")]) == 0
    assert "seed 4294967295" in capsys.readouterr().out


def test_argparse_errors_are_one_line_and_name_the_help(tmp_path):
    result = snnmap_cli("new", "resnet", "-o", "m.pt", cwd=tmp_path)
    one_line_error(result, "invalid choice: 'resnet'")
    assert result.stderr.rstrip().endswith("see 'snnmap new --help'")


@pytest.mark.parametrize("command", ["inspect", "data"])
def test_a_closed_pipe_exits_quietly_with_141(model_file, tmp_path, command):
    if command == "data":
        assert main(["data", "generate", "-o", str(tmp_path / "d"), "--sequences", "1"]) == 0
    args = ["inspect", str(model_file)] if command == "inspect" else ["data", "show", str(tmp_path / "d")]
    script = Path(sys.executable).with_name("snnmap")
    process = subprocess.Popen([str(script), *args], stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    process.stdout.close()  # the reader is gone before snnmap writes a byte, as `| head -0` would be
    err = process.stderr.read()
    assert process.wait(timeout=120) == 141 and err == ""


def test_version_does_not_import_torch():
    code = "import sys; from snnmap.cli import main; main(['--version']); print('torch' in sys.modules)"
    result = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=60)
    assert result.stdout.split() == ["snnmap", "0.1.0", "False"], result.stderr


def test_ctrl_c_while_torch_imports_is_an_interrupt_not_a_traceback(model_file):
    """The KeyboardInterrupt is raised by the import of torch itself, so it is deterministic."""
    code = ("import sys\n"
            "class Stop:\n"
            "    def find_spec(self, name, path=None, target=None):\n"
            "        if name == 'torch':\n"
            "            raise KeyboardInterrupt\n"
            "sys.meta_path.insert(0, Stop())\n"
            "from snnmap.cli import main\n"
            f"sys.exit(main(['inspect', {str(model_file)!r}]))\n")
    result = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=60)
    assert (result.returncode, result.stderr) == (130, "snnmap: interrupted\n")


def _wait_for_torch(process: subprocess.Popen) -> None:
    """Return once the process has started loading torch's shared library (so snnmap's main runs)."""
    maps = Path(f"/proc/{process.pid}/maps")
    deadline = time.monotonic() + 60
    while "libtorch" not in maps.read_text():
        assert process.poll() is None and time.monotonic() < deadline
        time.sleep(0.005)


@pytest.mark.skipif(not Path("/proc/self/maps").exists(), reason="needs /proc to see when torch loads")
@pytest.mark.parametrize("delay", [0.0, 0.3, 1.0])
def test_sigint_during_compile_exits_130_with_one_line(model_file, tmp_path, delay):
    """SIGINT as torch starts to load, and a little later (torch import, then compiling). The child
    starts with SIGINT at its default: run in the background, a shell hands it down ignored, and
    snnmap keeps an inherited ignore (as nohup expects)."""
    script = Path(sys.executable).with_name("snnmap")
    args = ["compile", str(model_file), "--target", "generic-core", "--calibration-frames", "400", "-o", str(tmp_path / "out")]  # long
    process = subprocess.Popen([str(script), *args], stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, cwd=tmp_path,
                               preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_DFL))
    _wait_for_torch(process)
    time.sleep(delay)
    process.send_signal(signal.SIGINT)
    _, err = process.communicate(timeout=120)
    assert (process.returncode, err) == (130, "snnmap: interrupted\n")
    assert not list(tmp_path.iterdir())


@pytest.fixture(scope="module")
def tiny_model(tmp_path_factory) -> Path:
    """A LidarSNN with the paper's inputs but one conv stage and narrow layers: compiles in well under a second."""
    from snnmap.modelfile import save_model
    from snnmap.models import LidarConfig, build_model

    path = tmp_path_factory.mktemp("tiny") / "tiny.pt"
    save_model(build_model("lidar-snn", LidarConfig(channels=(2,), fc1=8, fc2=4, fc3=4), seed=0), path)
    return path


@pytest.fixture(scope="module")
def tiny_compiled(tiny_model) -> Path:
    out = tiny_model.parent / "compiled"
    assert main(["compile", str(tiny_model), "--target", "generic-core", "--calibration-frames", "4", "-o", str(out)]) == 0
    return out


@pytest.fixture(scope="module")
def dataset_dir(tmp_path_factory) -> Path:
    out = tmp_path_factory.mktemp("data") / "d"
    assert main(["data", "generate", "-o", str(out), "--sequences", "1", "--seed", "1"]) == 0
    return out


def run_main(args: list, capsys) -> tuple[int, str]:
    capsys.readouterr()
    code = main([str(a) for a in args])
    return code, capsys.readouterr().err


def test_export_to_an_existing_folder_is_a_one_line_error(tiny_model, tmp_path, capsys):
    (tmp_path / "taken").mkdir()
    code, err = run_main(["export", tiny_model, "-o", tmp_path / "taken"], capsys)
    assert code == 2 and err == f"snnmap: error: {tmp_path / 'taken'} is a directory; pass a file name such as model.nir to -o\n"
    assert list((tmp_path / "taken").iterdir()) == [] and list(tmp_path.iterdir()) == [tmp_path / "taken"]


def test_data_show_into_an_existing_file_is_a_one_line_error(dataset_dir, tmp_path, capsys):
    (tmp_path / "taken").write_text("keep me")
    code, err = run_main(["data", "show", dataset_dir, "-o", tmp_path / "taken"], capsys)
    assert code == 2 and err == f"snnmap: error: {tmp_path / 'taken'} exists and is not a folder; choose a new or empty -o PNGDIR\n"
    assert (tmp_path / "taken").read_text() == "keep me"


@pytest.mark.parametrize("command", ["compile", "verify"])
def test_input_given_a_plain_npy_names_the_accepted_formats(tiny_model, tiny_compiled, tmp_path, capsys, command):
    import numpy as np

    np.save(tmp_path / "frames.npy", np.zeros((4, 5), np.float32))
    args = ["compile", tiny_model, "--target", "generic-core", "-o", tmp_path / "out"] if command == "compile" else ["verify", tiny_compiled]
    code, err = run_main([*args, "--input", tmp_path / "frames.npy"], capsys)
    assert code == 2 and err.count("\n") == 1
    assert "a single .npy array, not a frames .npz; --input takes a frames .npz" in err and "or a dataset folder" in err
    assert not (tmp_path / "out").exists()


def test_a_text_file_as_input_is_not_called_pickled(tiny_compiled, tmp_path, capsys):
    (tmp_path / "frames.npz").write_text("lidar,kinematics\n1,2\n")
    code, err = run_main(["verify", tiny_compiled, "--input", tmp_path / "frames.npz"], capsys)
    assert code == 2 and "not a frames .npz (not a zip archive); --input takes" in err
    assert "pickle" not in err and "allow_pickle" not in err


@pytest.mark.parametrize("command, flag", [("verify", "--frames"), ("compile", "--calibration-frames")])
def test_too_few_frames_names_the_option_to_change(tiny_model, tiny_compiled, tmp_path, capsys, command, flag):
    import numpy as np
    from snnmap.data import sample_inputs

    lidar, kinematics = sample_inputs(3, 1, seed=0)
    np.savez(tmp_path / "f.npz", lidar=lidar[:, 0], kinematics=kinematics[:, 0])
    args = ["verify", tiny_compiled] if command == "verify" else ["compile", tiny_model, "--target", "generic-core", "-o", tmp_path / "o"]
    code, err = run_main([*args, "--input", tmp_path / "f.npz", flag, "7"], capsys)
    assert code == 2 and err.endswith(f"holds 3 frames, fewer than the 7 asked for; pass {flag} 3 or fewer\n")


def test_too_few_frames_in_a_dataset_names_the_option(tiny_compiled, dataset_dir, capsys):
    code, err = run_main(["verify", tiny_compiled, "--input", dataset_dir, "--frames", "100000"], capsys)
    assert code == 2 and "no sequence has 100000 frames (the longest has " in err and "pass --frames " in err


def test_data_show_on_a_manifest_without_sequences(dataset_dir, tmp_path, capsys):
    import json

    manifest = json.loads((dataset_dir / "manifest.json").read_text())
    (tmp_path / "empty").mkdir()
    (tmp_path / "empty" / "manifest.json").write_text(json.dumps({**manifest, "sequences": []}))
    code, err = run_main(["data", "show", tmp_path / "empty"], capsys)
    assert code == 2 and err == (f"snnmap: error: {tmp_path / 'empty'}: the dataset lists no sequences; "
                                 f"write it again with 'snnmap data generate -o {tmp_path / 'empty'} --overwrite'\n")


def runs_table(rows: int = 4) -> str:
    from snnmap.training.sweep import RUN_COLUMNS

    lines = [",".join(RUN_COLUMNS)]
    for i in range(rows):
        cnn = i % 2 == 0
        values = {"run_id": f"run{i}", "model": "lidar-cnn" if cnn else "lidar-snn", "gain": "" if cnn else "1", "alpha": "" if cnn else "0.6",
                  "fold": i // 2, "folds": 2, "test_mse": 0.1 + i / 10, "train_loss": 0.2, "error_rate": 0.1, "spurious_rate": 0.05,
                  "missed_rate": 0.05, "test_frames": 10, "synaptic_ops_per_frame": 100, "fc2_macs_per_frame": 5, "elapsed_s": 1.0,
                  "device": "cpu", "model_file": f"models/run{i}.pt", "trace_file": f"traces/run{i}.npz"}
        lines.append(",".join(str(values[c]) for c in RUN_COLUMNS))
    return "\n".join(lines) + "\n"


@pytest.mark.parametrize("damage, message", [
    (lambda text: text[:-40], "runs.csv: line 5 is cut short (the file does not end with a line break)"),
    (lambda text: text[:-40] + "\n", "runs.csv: line 5 has 14 fields where the header has 18 (truncated, or from another table)"),
    (lambda text: text.replace(",0.2,", ",0.2x,", 1), "runs.csv: line 2 has train_loss = '0.2x', not a number"),
    (lambda text: text.replace(",0.6,", ",six,", 1), "runs.csv: line 3 has alpha = 'six', not a number"),
])
def test_summarize_a_truncated_or_garbled_runs_csv(tmp_path, capsys, damage, message):
    (tmp_path / "runs.csv").write_text(damage(runs_table()))
    code, err = run_main(["summarize", tmp_path], capsys)
    assert code == 2 and err.startswith(f"snnmap: error: {tmp_path}/") and message in err and err.count("\n") == 1
    assert sorted(p.name for p in tmp_path.iterdir()) == ["runs.csv"]


def test_summarize_names_a_missing_trace_file(tmp_path, capsys):
    (tmp_path / "runs.csv").write_text(runs_table())
    code, err = run_main(["summarize", tmp_path], capsys)
    assert code == 2 and f"{tmp_path / 'traces' / 'run1.npz'}: the trace file that runs.csv lists is missing" in err


def test_a_target_without_routing_memory_is_refused_at_load(tiny_model, tmp_path, capsys):
    import re
    from importlib import resources

    text = resources.files("snnmap.hw_models.targets").joinpath("generic-core.toml").read_text()
    zero, count = re.subn(r"(?m)^routing_memory_bits = \d+", "routing_memory_bits = 0", text)
    assert count == 1
    (tmp_path / "zero.toml").write_text(zero)
    code, err = run_main(["compile", tiny_model, "--target", tmp_path / "zero.toml", "-o", tmp_path / "out"], capsys)
    assert code == 2 and "zero.toml: core.routing_memory_bits = 0 is out of range; use an integer in 1.." in err
    assert "neurons per core" not in err and not (tmp_path / "out").exists()


def test_output_folders_respect_the_umask(tiny_model, tmp_path, capsys):
    previous = os.umask(0o027)
    try:
        assert main(["compile", str(tiny_model), "--target", "generic-core", "--calibration-frames", "2", "-o", str(tmp_path / "out")]) == 0
    finally:
        os.umask(previous)
    assert (tmp_path / "out").stat().st_mode & 0o777 == 0o750
    assert (tmp_path / "out" / "program.json").stat().st_mode & 0o777 == 0o640


def test_the_next_compile_removes_what_a_killed_compile_left(tiny_model, tmp_path):
    """SIGKILL in the middle of writing the output folder, then compile again to the same folder."""
    code = ("import os, signal, sys\n"
            "import snnmap.outputs\n"
            "snnmap.outputs.atomic_write = lambda *a, **k: os.kill(os.getpid(), signal.SIGKILL)\n"
            "from snnmap.cli import main\n"
            "sys.exit(main(sys.argv[1:]))\n")
    args = ["compile", str(tiny_model), "--target", "generic-core", "--calibration-frames", "2", "-o", "out"]
    killed = subprocess.run([sys.executable, "-c", code, *args], capture_output=True, text=True, cwd=tmp_path, timeout=120)
    assert killed.returncode == -signal.SIGKILL
    [left] = list(tmp_path.iterdir())
    assert left.name.startswith(".out.") and left.name.endswith(".tmp") and (left / "program.json").is_file()
    live = tmp_path / f".out.{os.getppid()}-0123abcd.tmp"  # pytest's parent: alive, so its temporaries stay
    live.mkdir()
    other = tmp_path / ".other.999999999-0123abcd.tmp"  # another destination's: not ours to remove
    other.mkdir()
    result = snnmap_cli(*args, cwd=tmp_path)
    assert result.returncode == 0, result.stderr
    assert sorted(p.name for p in tmp_path.iterdir()) == sorted([live.name, other.name, "out"])
    assert (tmp_path / "out" / "program.json").is_file()


def test_messages_name_cli_commands_not_python(tiny_compiled, dataset_dir, tmp_path, capsys):
    """Each of these used to advise a Python function or argument."""

    (tmp_path / "d").mkdir()
    (tmp_path / "d" / "keep").write_text("x")
    code, err = run_main(["data", "generate", "-o", tmp_path / "d", "--sequences", "1"], capsys)
    assert code == 2 and err.endswith("was not written by 'snnmap data generate' (it holds keep); choose a new or empty -o DIR\n")

    code, err = run_main(["data", "show", tmp_path / "nowhere"], capsys)
    assert code == 2 and err.endswith(f"does not exist; create one with 'snnmap data generate -o {tmp_path / 'nowhere'}'\n")

    shutil.copytree(dataset_dir, tmp_path / "broken")
    next((tmp_path / "broken").glob("*.npz")).unlink()
    code, err = run_main(["data", "show", tmp_path / "broken"], capsys)
    assert code == 2 and err.endswith("restore the file or regenerate the dataset with 'snnmap data generate -o DIR --overwrite'\n")

    shutil.copytree(tiny_compiled, tmp_path / "compiled")
    (tmp_path / "compiled" / "report.json").unlink()
    code, err = run_main(["report", tmp_path / "compiled"], capsys)
    assert code == 2 and err.endswith("pass a folder written by 'snnmap compile -o OUTDIR'\n")


def test_a_pickled_module_without_input_shapes_says_what_to_set(tmp_path, capsys):
    torch.save(torch.nn.Sequential(torch.nn.Linear(2, 2)), tmp_path / "seq.pt")
    code, err = run_main(["inspect", tmp_path / "seq.pt", "--trust-pickle"], capsys)
    assert code == 2 and err.splitlines()[-1] == (
        "snnmap: error: no shape for input 'input': the module records no input shapes; set its input_shapes attribute to "
        "{'input': per-sample shape} before saving it (or, in Python, pass that as input_shapes= to snnmap.compile)")


def test_data_show_on_a_file_says_it_is_a_file(tmp_path, capsys):
    (tmp_path / "d.npz").write_bytes(b"PK")
    code, err = run_main(["data", "show", tmp_path / "d.npz"], capsys)
    assert code == 2 and "does not exist" not in err
    assert err == f"snnmap: error: {tmp_path / 'd.npz'} is a file, not a dataset folder; pass the folder that 'snnmap data generate -o DIR' wrote\n"


@pytest.mark.parametrize("command", ["inspect", "compile"])
def test_a_folder_named_nir_is_not_called_missing(tmp_path, capsys, command):
    (tmp_path / "x.nir").mkdir()
    extra = ["--target", "generic-core", "-o", tmp_path / "out"] if command == "compile" else []
    code, err = run_main([command, tmp_path / "x.nir", *extra], capsys)
    assert code == 2 and "no such file" not in err
    assert err == f"snnmap: error: {tmp_path / 'x.nir'}: is a directory, not a NIR file; pass the path of a .nir file (write one with 'snnmap export')\n"


def test_compiled_arrays_holding_objects_are_not_called_pickled(tiny_compiled, tmp_path, capsys):
    import hashlib
    import io
    import json

    import numpy as np

    shutil.copytree(tiny_compiled, tmp_path / "c")
    buffer = io.BytesIO()
    np.savez(buffer, x=np.array([{}], dtype=object))
    (tmp_path / "c" / "program.npz").write_bytes(buffer.getvalue())
    document = json.loads((tmp_path / "c" / "program.json").read_text())
    document["npz_sha256"] = hashlib.sha256(buffer.getvalue()).hexdigest()
    del document["json_sha256"]  # as an older folder, whose json has no checksum of its own
    document["version"] = 2
    (tmp_path / "c" / "program.json").write_text(json.dumps(document))
    code, err = run_main(["verify", tmp_path / "c"], capsys)
    assert code == 2 and err.endswith("program.npz: cannot read arrays (it holds Python objects, not plain arrays); the file is damaged, write it again\n")
