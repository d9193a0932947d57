"""The hardware path through the CLI: targets, compile, verify, report, demo."""

import dataclasses
import json

import numpy as np
import pytest

from snnmap.cli import main
from snnmap.compilers.program import load_program, save_program
from snnmap.demo import MODEL, bundled
from test_cli import snnmap_cli


@pytest.fixture(scope="module")
def compiled_dir(tmp_path_factory):
    out = tmp_path_factory.mktemp("build") / "lidar"
    result = snnmap_cli("compile", bundled(MODEL), "--target", "generic-core", "--calibration-frames", "8", "-o", out)
    assert result.returncode == 0, result.stderr
    assert "SOPs per frame" in result.stdout and "conv1_lif" in result.stdout
    return out


def test_targets_lists_generic_core(capsys):
    assert main(["targets"]) == 0
    assert capsys.readouterr().out.startswith("generic-core: 128 cores/chip")


def test_compile_writes_program_quantization_and_report(compiled_dir):
    names = {p.name for p in compiled_dir.iterdir()}
    assert {"program.json", "program.npz", "qgraph.json", "qgraph.npz", "graph.json", "quantization.md", "report.json",
            "report.md", "layers.csv", "cores.csv", "totals.csv"} <= names
    assert [n for n in names if n.startswith(".")] == [".snnmap.json"]  # the folder marker, no temporaries
    report = json.loads((compiled_dir / "report.json").read_text())
    assert {"neurons", "synapses", "cores", "sops", "macs", "memory_bits", "energy_pj", "latency_cycles"} <= set(report["totals"])
    assert report["totals"]["alpha"] == 0.6 and report["totals"]["gain"] == "1-alpha"


def test_verify_is_bit_exact_and_reports_what_it_compared(compiled_dir, capsys):
    assert main(["verify", str(compiled_dir), "--frames", "30", "--seed", "3"]) == 0
    line = capsys.readouterr().out
    assert line.startswith("bit-exact: yes (") and "over 30 timesteps" in line


def test_verify_on_a_frames_file(compiled_dir, tmp_path, capsys):
    from snnmap.data import sample_inputs

    lidar, kinematics = sample_inputs(12, 1, seed=5)
    np.savez(tmp_path / "frames.npz", lidar=lidar[:, 0], kinematics=kinematics[:, 0])
    assert main(["verify", str(compiled_dir), "--frames", "12", "--input", str(tmp_path / "frames.npz")]) == 0
    assert "bit-exact: yes" in capsys.readouterr().out


def test_a_tampered_program_is_caught_with_the_first_mismatch(compiled_dir, tmp_path, capsys):
    program = load_program(compiled_dir)
    broken = tmp_path / "broken"
    for item in compiled_dir.iterdir():
        (broken / item.name).parent.mkdir(exist_ok=True)
        (broken / item.name).write_bytes(item.read_bytes())
    save_program(dataclasses.replace(program, threshold=np.ones_like(program.threshold)), broken)
    assert main(["verify", str(broken), "--frames", "5"]) == 1
    out = capsys.readouterr().out
    assert out.startswith("bit-exact: no") and "first mismatch: timestep 0, sample 0, layer conv1_lif" in out


@pytest.mark.parametrize("fmt, check", [
    ("json", lambda text: json.loads(text)["schema"] == "snnmap-report"),
    ("csv", lambda text: text.splitlines()[0].startswith("layer,")),
    ("md", lambda text: "conv1_lif" in text and "|" in text),
])
def test_report_formats(compiled_dir, capsys, fmt, check):
    assert main(["report", str(compiled_dir), "--format", fmt]) == 0
    assert check(capsys.readouterr().out)


@pytest.mark.parametrize("args, message", [
    (["compile", "MODEL", "--target", "tpu-9000"], "unknown target 'tpu-9000'"),
    (["compile", "missing.pt", "--target", "generic-core"], "no such file"),
    (["compile", "cnn.pt", "--target", "generic-core", "-o", "out"], "is not spiking"),
    (["verify", "."], "not a compiled folder"),
    (["report", "."], "not a compiled folder"),
    (["verify", "OUT", "--input", "missing.npz"], "no such file or folder"),
])
def test_errors_are_one_line_with_exit_code_2(tmp_path, compiled_dir, args, message):
    assert main(["new", "lidar-cnn", "-o", str(tmp_path / "cnn.pt")]) == 0
    args = [str(bundled(MODEL)) if a == "MODEL" else str(compiled_dir) if a == "OUT" else a for a in args]
    result = snnmap_cli(*args, cwd=tmp_path)
    assert result.returncode == 2, result.stdout
    assert message in result.stderr and len(result.stderr.strip().splitlines()) == 1 and "Traceback" not in result.stderr
    assert not (tmp_path / "out").exists()


def test_demo_compiles_verifies_and_reports(tmp_path, capsys):
    assert main(["demo", "-o", str(tmp_path / "demo")]) == 0
    out = capsys.readouterr().out
    assert "bit-exact: yes" in out and "SOPs per frame" in out
    assert (tmp_path / "demo" / "report.md").is_file()
    assert "e+0" not in out and "| synapses | 2,236,936 |" in out and "|          10,674 |" in out and "alpha 0.6, gain 1-alpha" in out  # one number format
