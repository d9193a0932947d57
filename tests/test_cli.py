"""The CLI through its real entry point (the installed ``snnmap`` script) and in-process."""

import json
import subprocess
import sys
from pathlib import Path

import pytest
import torch

from snnmap import __version__
from snnmap.cli import main


def snnmap_cli(*args, cwd=None):
    script = Path(sys.executable).with_name("snnmap")
    command = [str(script)] if script.exists() else [sys.executable, "-m", "snnmap"]
    return subprocess.run([*command, *map(str, args)], capture_output=True, text=True, cwd=cwd, timeout=120)


def test_new_then_inspect_json_through_the_console_script(tmp_path):
    made = snnmap_cli("new", "lidar-snn", "--alpha", "0.6", "-o", tmp_path / "m.pt")
    assert made.returncode == 0, made.stderr
    shown = snnmap_cli("inspect", tmp_path / "m.pt", "--json")
    assert shown.returncode == 0, shown.stderr
    report = json.loads(shown.stdout)
    assert report["alpha"] == 0.6 and report["gain"] == "1-alpha" and report["model"] == "lidar-snn"
    layers = {row["layer"]: row for row in report["layers"]}
    assert layers["conv1"]["output_shape"] == "8x59x59" and layers["fc4_lif"]["neurons"] == 2
    assert report["totals"]["neurons"] == sum(row["neurons"] for row in report["layers"])


def test_version_and_help():
    assert snnmap_cli("--version").stdout.strip() == f"snnmap {__version__}"
    help_text = snnmap_cli("--help").stdout
    assert "new" in help_text and "inspect" in help_text


def test_inspect_table(tmp_path, capsys):
    assert main(["new", "lidar-cnn", "--seed", "3", "-o", str(tmp_path / "c.pt")]) == 0
    assert main(["inspect", str(tmp_path / "c.pt")]) == 0
    out = capsys.readouterr().out
    assert "| conv1 " in out and "ReLU" in out and "Tanh" not in out and "totals: neurons" in out  # the CNN's output is linear


def test_inspect_says_what_it_counts_in_one_number_format(tmp_path, capsys):
    """No 'nan' for layers without a leak, thousands separators, and the neuron count that compile reports too."""
    assert main(["new", "lidar-snn", "--alpha", "0.9", "-o", str(tmp_path / "s.pt")]) == 0
    capsys.readouterr()
    assert main(["inspect", str(tmp_path / "s.pt")]) == 0
    out = capsys.readouterr().out
    assert "nan" not in out and "0.8999" not in out and "| conv1_lif  | LIF       | 8x59x59       | 8x59x59        |    27,848 |" in out
    assert "neurons 47,770 (LIF and LI; on hardware each max pool adds its OR neurons, 11,432, so 'snnmap compile' counts 59,202)" in out


def test_new_is_seeded(tmp_path):
    for name in ("a", "b"):
        main(["new", "lidar-snn", "--seed", "4", "--gain", "1", "-o", str(tmp_path / f"{name}.pt")])
    a, b = (torch.load(tmp_path / f"{n}.pt", weights_only=True) for n in "ab")
    assert a["gain"] == "1" and all(torch.equal(a["state_dict"][k], b["state_dict"][k]) for k in a["state_dict"])


@pytest.mark.parametrize("args, message", [
    (["inspect", "missing.pt"], "no such file"),
    (["inspect", "junk.pt"], "not a PyTorch model file"),
    (["inspect", "pickled.pt"], "--trust-pickle"),
    (["new", "lidar-cnn", "--alpha", "0.5", "-o", "x.pt"], "apply to lidar-snn only"),
])
def test_errors_are_one_line_with_exit_code_2(tmp_path, args, message):
    (tmp_path / "junk.pt").write_text("not a model")
    torch.save(torch.nn.Linear(2, 2), tmp_path / "pickled.pt")
    result = snnmap_cli(*args, cwd=tmp_path)
    assert result.returncode == 2
    assert message in result.stderr and "Traceback" not in result.stderr
    assert len(result.stderr.strip().splitlines()) == 1
    assert not (tmp_path / "x.pt").exists()


def test_bad_arguments_exit_2(tmp_path):
    result = snnmap_cli("new", "lidar-snn", "--alpha", "1.5", "-o", tmp_path / "m.pt")
    assert result.returncode == 2 and "alpha must lie in [0, 1]" in result.stderr
    assert snnmap_cli("new", "resnet", "-o", tmp_path / "m.pt").returncode == 2


def test_trusted_pickle_inspects_with_a_warning(tmp_path):
    from snnmap.models import build_model

    torch.save(build_model("lidar-snn", seed=0), tmp_path / "whole.pt")
    result = snnmap_cli("inspect", tmp_path / "whole.pt", "--trust-pickle", "--json")
    assert result.returncode == 0, result.stderr
    assert "warning" in result.stderr and json.loads(result.stdout)["model"] == "lidar-snn"
