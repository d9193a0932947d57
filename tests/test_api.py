"""The public API as a user's regression test uses it: only ``import snnmap``.

The model is the bundled demo LidarSNN (a package data file, as a user's own model file
would be); inputs are generated frame counts or arrays."""

import dataclasses
import json
import shutil
import subprocess
import sys
from importlib.resources import files

import numpy as np
import pytest

import snnmap
from snnmap.bundle import document_sha256

pytestmark = pytest.mark.usefixtures("one_torch_thread")

MODEL = files("snnmap.demo") / "lidar-snn.pt"


@pytest.fixture(scope="module")
def compiled(tmp_path_factory):
    return snnmap.compile(str(MODEL), "generic-core", calibration=8, output=tmp_path_factory.mktemp("api") / "out")


def stamped(document: dict) -> dict:
    """``document`` with its checksum made anew: a stored report of another run, not an edited one."""
    content = {k: v for k, v in document.items() if k != "json_sha256"}
    return {**content, "json_sha256": document_sha256(content)}


def test_an_edited_stored_report_is_refused(compiled, tmp_path):
    document = json.loads((compiled.outdir / "report.json").read_text())
    document["totals"]["energy_pj"] *= 1.05
    (tmp_path / "report.json").write_text(json.dumps(document))
    with pytest.raises(snnmap.SnnmapError, match="does not match its checksum"):
        snnmap.diff_reports(compiled, tmp_path / "report.json")


def test_compile_verify_and_diff_a_report_with_the_public_api_only(compiled, tmp_path):
    assert isinstance(compiled, snnmap.CompiledModel) and compiled.target == "generic-core" and compiled.outdir.is_dir()
    verdict = snnmap.assert_bit_exact(compiled, 6)
    assert isinstance(verdict, snnmap.Verdict) and verdict.exact and verdict.steps == 6 and "bit-exact: yes" in verdict.line()
    assert snnmap.verify(compiled.outdir, 6).exact  # the written folder, as a stored artefact would be checked
    stored = tmp_path / "stored-report.json"
    shutil.copy(compiled.outdir / "report.json", stored)
    report = snnmap.report(compiled.outdir)
    assert isinstance(report, snnmap.CostReport) and report.totals == json.loads(stored.read_text())["totals"]
    assert not report.waves.empty and report.waves.to_dict("records") == json.loads(stored.read_text())["waves"]
    diff = snnmap.assert_report_matches(compiled, stored)
    assert diff.ok and set(diff.table["status"]) == {"same"} and diff.text().startswith("report totals:")

    document = json.loads(stored.read_text())
    document["totals"]["energy_pj"] *= 1.02
    document["totals"]["latency_us"] *= 0.995
    del document["totals"]["cores"]
    stored.write_text(json.dumps(stamped(document)))
    with pytest.raises(AssertionError) as failure:
        snnmap.assert_report_matches(compiled, stored, {"latency_us": 0.01})
    text = str(failure.value)
    assert "1 changed past tolerance, 0 removed, 1 added" in text and "| energy_pj" in text and "| cores" in text
    assert text.index("energy_pj") < text.index("latency_us") < text.index("cores"), "the failures come first"
    diff = snnmap.diff_reports(compiled, stored, {"energy_pj": 0.05, "latency_us": 0.01})
    assert diff.ok and diff.table.set_index("key").loc["energy_pj", "relative"] == pytest.approx(-0.02 / 1.02)
    gone = snnmap.diff_reports(stored, compiled, {"energy_pj": 0.05, "latency_us": 0.01})  # a total the new report lacks
    assert not gone.ok and list(gone.failures["key"]) == ["cores"] and list(gone.failures["status"]) == ["removed"]


def test_a_fresh_report_and_in_memory_compile(compiled):
    lidar = np.zeros((4, 1, 59, 59), np.float32)
    lidar[:, 0, 20:40, 29] = 1
    inputs = {"lidar": lidar, "kinematics": np.zeros((4, 5), np.float32)}  # [T, ...]: batch 1
    fresh = snnmap.report(compiled, inputs)
    assert fresh.totals["frames"] == 4 and fresh.totals["energy_pj"] > 0
    again = snnmap.compile(str(MODEL), "generic-core", calibration=8)
    assert again.outdir is None and again.report.totals["cores"] == compiled.report.totals["cores"]
    assert snnmap.verify(again, inputs).exact


def test_assert_bit_exact_names_the_first_mismatch(compiled):
    program = compiled.program
    broken = dataclasses.replace(compiled, program=dataclasses.replace(program, threshold=program.threshold + 1), outdir=None)
    with pytest.raises(AssertionError, match="bit-exact: no .*\nfirst mismatch: timestep"):
        snnmap.assert_bit_exact(broken, 6)


def test_api_input_errors_are_one_line(compiled, tmp_path):
    for call, message in [
        (lambda: snnmap.compile(42), "nn.Module, a snnmap Graph or a model file path"),
        (lambda: snnmap.compile(str(MODEL), "no-such-chip"), "no-such-chip"),
        (lambda: snnmap.verify(compiled, 0), "positive integer"),
        (lambda: snnmap.verify(compiled, {"lidar": np.zeros((2, 1, 59, 59))}), "kinematics"),
        (lambda: snnmap.verify(tmp_path), "not a compiled folder"),
        (lambda: snnmap.diff_reports(compiled, compiled, {"energy": 0.1}), "no report total is called 'energy'"),
        (lambda: snnmap.diff_reports(compiled, compiled, rtol=-1), "tolerance"),
    ]:
        with pytest.raises(snnmap.SnnmapError, match=message) as info:
            call()
        assert "\n" not in str(info.value)


def test_report_against_a_stored_report_on_the_command_line(compiled, tmp_path, capsys):
    from snnmap.cli import main

    old = tmp_path / "old"
    shutil.copytree(compiled.outdir, old)
    assert main(["report", str(compiled.outdir), "--against", str(old)]) == 0
    assert capsys.readouterr().out.startswith("report totals:")
    document = json.loads((old / "report.json").read_text())
    document["totals"]["energy_pj"] *= 1.1
    (old / "report.json").write_text(json.dumps(stamped(document)))
    assert main(["report", str(compiled.outdir), "--against", str(old / "report.json")]) == 1
    out = capsys.readouterr().out
    assert "1 changed past tolerance" in out and "| energy_pj " in out and "pJ" in out
    assert main(["report", str(compiled.outdir), "--against", str(old), "--tolerance", "energy_pj=0.2"]) == 0
    assert main(["report", str(compiled.outdir), "--against", str(old), "--rtol", "0.5"]) == 0
    capsys.readouterr()
    for args in (["--against", str(old), "--tolerance", "energy_pj"], ["--rtol", "0.1"], ["--against", str(tmp_path / "nowhere")]):
        try:
            code = main(["report", str(compiled.outdir), *args])
        except SystemExit as exit:  # argparse's own errors
            code = exit.code
        assert code == 2
        err = capsys.readouterr().err
        assert err.startswith("snnmap: error:") and err.count("\n") == 1


def test_import_snnmap_stays_light_and_verify_is_the_function():
    code = ("import sys, snnmap; assert 'torch' not in sys.modules; import snnmap.comparison as module; "
            "from snnmap.api import verify; assert snnmap.verify is verify and module.Verdict is snnmap.Verdict; "
            "assert {'compile', 'verify', 'report', 'assert_bit_exact', 'assert_report_matches', 'diff_reports'} <= set(snnmap.__all__)")
    subprocess.run([sys.executable, "-c", code], check=True)
