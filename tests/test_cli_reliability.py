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


@pytest.mark.parametrize("delay", [0.1, 0.4, 1.5])
def test_sigint_during_compile_exits_130_with_one_line(model_file, tmp_path, delay):
    script = Path(sys.executable).with_name("snnmap")
    process = subprocess.Popen([str(script), "compile", str(model_file), "--target", "generic-core", "-o", str(tmp_path / "out")],
                               stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, cwd=tmp_path)
    time.sleep(delay)
    process.send_signal(signal.SIGINT)
    _, err = process.communicate(timeout=120)
    assert (process.returncode, err) == (130, "snnmap: interrupted\n")
    assert not list(tmp_path.iterdir())
