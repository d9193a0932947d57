"""A fixed corpus of bad invocations through ``snnmap.cli.main``: every one exits 2 with a single
``snnmap: error:`` line (no traceback, no Python names as the fix) and leaves the working directory
as it found it."""

import json
import re
import shutil
from importlib import resources
from pathlib import Path

import h5py
import numpy as np
import pytest
import torch

from snnmap.cli import main
from snnmap.data import sample_inputs
from snnmap.modelfile import save_model
from snnmap.models import LidarConfig, build_model

pytestmark = pytest.mark.usefixtures("one_torch_thread")

PYTHON_NAMES = ("allow_pickle", "overwrite=", "snnmap.data", "generate_dataset", "write_report", "input_shapes=", "save_model")


def _tampered_model(source: Path, path: Path, change) -> None:
    record = torch.load(source, weights_only=True)
    del record["sha256"]  # as a version-1 file from before the checksums, so that the check under test is reached
    record["version"] = 1
    change(record)
    torch.save(record, path)


def _nir_with_tau(source: Path, path: Path, tau: float) -> None:
    shutil.copy(source, path)
    with h5py.File(path, "r+") as f:
        node = next(n for n in f["node/nodes"].values() if "tau" in n)
        node["tau"][...] = np.full(node["tau"].shape, tau)


def _compiled_variant(source: Path, path: Path, change) -> None:
    shutil.copytree(source, path)
    change(path)


def _object_npz(path: Path) -> None:
    np.savez(path, lidar=np.array([{}], dtype=object))


def _target(path: Path, pattern: str, replacement: str) -> None:
    text = resources.files("snnmap.hw_models.targets").joinpath("generic-core.toml").read_text()
    changed, count = re.subn(pattern, replacement, text, flags=re.M)
    assert count == 1
    path.write_text(changed)


@pytest.fixture(scope="module")
def corpus(tmp_path_factory) -> dict[str, Path]:
    """Tiny good inputs (model, compiled folder, dataset, NIR file) and the bad files made from them."""
    b = tmp_path_factory.mktemp("corpus")
    tiny = b / "tiny.pt"
    save_model(build_model("lidar-snn", LidarConfig(channels=(2,), fc1=8, fc2=4, fc3=4), seed=0), tiny)
    save_model(build_model("lidar-cnn", LidarConfig(channels=(2,), fc1=8, fc2=4, fc3=4), seed=0), b / "cnn.pt")
    assert main(["compile", str(tiny), "--target", "generic-core", "--calibration-frames", "2", "-o", str(b / "out")]) == 0
    assert main(["data", "generate", "-o", str(b / "ds"), "--sequences", "1"]) == 0
    assert main(["export", str(tiny), "-o", str(b / "tiny.nir")]) == 0

    (b / "junk.pt").write_text("not a model")
    torch.save(torch.nn.Linear(2, 2), b / "pickled.pt")
    data = tiny.read_bytes()
    (b / "truncated.pt").write_bytes(data[: len(data) // 2])
    (b / "dir.pt").mkdir()
    _tampered_model(tiny, b / "huge.pt", lambda r: r["architecture"]["config"].update(fc1=10**12))
    _tampered_model(tiny, b / "wide-image.pt", lambda r: r["architecture"]["config"].update(image_size=10**6))
    _tampered_model(tiny, b / "metadata.pt", lambda r: r.update(metadata=[1, 2]))
    _tampered_model(tiny, b / "version.pt", lambda r: r.update(version=99))
    _tampered_model(tiny, b / "arch.pt", lambda r: r["architecture"].update(name="resnet"))
    _tampered_model(tiny, b / "weights.pt", lambda r: r.update(state_dict={}))
    _tampered_model(tiny, b / "alpha.pt", lambda r: r.update(alpha="x"))

    _target(b / "zero-routing.toml", r"^routing_memory_bits = \d+", "routing_memory_bits = 0")
    _target(b / "unknown-key.toml", r"^routing_memory_bits = ", "routing_memory_bytes = ")
    _target(b / "negative.toml", r"^neurons_per_core = \d+", "neurons_per_core = -4")
    (b / "syntax.toml").write_text("name = \n")
    (b / "latin1.toml").write_bytes("name = \"caf\xe9\"\n".encode("latin-1"))
    (b / "target-dir.toml").mkdir()

    _compiled_variant(b / "out", b / "bad-json", lambda p: (p / "program.json").write_text("{"))
    _compiled_variant(b / "out", b / "bad-checksum", lambda p: (p / "program.npz").write_bytes(b"PK\x03\x04 damaged"))
    _compiled_variant(b / "out", b / "no-qgraph", lambda p: (p / "qgraph.npz").unlink())
    _compiled_variant(b / "out", b / "no-report", lambda p: (p / "report.json").unlink())
    _compiled_variant(b / "out", b / "future", lambda p: (p / "program.json").write_text(
        json.dumps({**json.loads((p / "program.json").read_text()), "version": 99})))

    lidar, kinematics = sample_inputs(3, 1, seed=0)
    np.savez(b / "f3.npz", lidar=lidar[:, 0], kinematics=kinematics[:, 0])
    np.savez(b / "keys.npz", image=lidar[:, 0], state=kinematics[:, 0])
    np.savez(b / "shape.npz", lidar=lidar[:, 0, :, :10], kinematics=kinematics[:, 0])
    np.save(b / "frames.npy", kinematics[:, 0])
    (b / "text.npz").write_text("lidar,kinematics\n")
    _object_npz(b / "objects.npz")

    (b / "bad.nir").write_text("x")
    (b / "folder.nir").mkdir()
    _nir_with_tau(b / "tiny.nir", b / "negative-tau.nir", -1.0)
    _nir_with_tau(b / "tiny.nir", b / "nan-tau.nir", float("nan"))

    (b / "empty-ds").mkdir()
    manifest = json.loads((b / "ds" / "manifest.json").read_text())
    (b / "empty-ds" / "manifest.json").write_text(json.dumps({**manifest, "sequences": []}))
    shutil.copytree(b / "ds", b / "corrupt-ds")
    next((b / "corrupt-ds").glob("*.npz")).write_bytes(b"changed")
    (b / "a-file").write_text("x")
    (b / "runs").mkdir()
    (b / "runs" / "runs.csv").write_text("run_id,model,gain\nr0,lidar-snn")
    _more_bad_files(b, tiny)
    return {"B": b, "TINY": tiny, "OUT": b / "out", "DS": b / "ds"}


def _report_variant(source: Path, path: Path, change) -> None:
    shutil.copytree(source, path)
    document = json.loads((path / "report.json").read_text())
    change(document)
    (path / "report.json").write_text(json.dumps(document))


def _runs_table(path: Path, text: str) -> None:
    path.mkdir()
    (path / "runs.csv").write_bytes(text.encode("latin-1") if "\xe9" in text else text.encode())


def _more_bad_files(b: Path, tiny: Path) -> None:
    """The files of the reliability issue's cases: edited reports and models, damaged tables,
    frames of no sample, folders that hold a user's files."""
    record = torch.load(tiny, weights_only=True)
    record["state_dict"]["fc1.weight"][0, 0] += 1.0
    del record["sha256"]  # edited weights, the checksum key deleted: not a file from before checksums
    torch.save(record, b / "edited-v2.pt")
    _report_variant(b / "out", b / "report-edited", lambda d: d["totals"].update(energy_pj=d["totals"]["energy_pj"] * 1.05))
    _report_variant(b / "out", b / "report-unchecked", lambda d: d.pop("json_sha256"))
    _report_variant(b / "out", b / "report-future", lambda d: d.update(version=99))
    _report_variant(b / "out", b / "report-list", lambda d: d.update(totals=[1, 2]))
    shutil.copytree(b / "out", b / "marker-damaged")
    (b / "marker-damaged" / ".snnmap.json").write_text("{")
    shutil.copytree(b / "out", b / "user-file-in-out")
    (b / "user-file-in-out" / "notes.txt").write_text("mine")
    for bundle in ("program", "qgraph", "graph"):
        shutil.copytree(b / "out", b / f"{bundle}-unchecked")
        path = b / f"{bundle}-unchecked" / f"{bundle}.json"
        path.write_text(json.dumps({k: v for k, v in json.loads(path.read_text()).items() if k != "json_sha256"}))
    header = "run_id,model,gain,alpha,fold,folds,test_mse,train_loss,error_rate,spurious_rate,missed_rate,test_frames," \
             "synaptic_ops_per_frame,fc2_macs_per_frame,elapsed_s,device,model_file,trace_file"
    row = "r0,lidar-snn,1,0.6,0,2,0.1,0.2,0.1,0.05,0.05,10,100,5,1.0,cpu,models/r0.pt,traces/r0.npz"
    _runs_table(b / "runs-cut", f"{header}\n{row}\n{row[:30]}")
    _runs_table(b / "runs-short-line", f"{header}\n{row}\n{row[:30]}\n")
    _runs_table(b / "runs-long-line", f"{header}\n{row},extra\n")
    _runs_table(b / "runs-foreign", "name,score\nalice,3\n")
    latin = row.replace("cpu", "caf\xe9")
    _runs_table(b / "runs-latin1", f"{header}\n{latin}\n")
    _runs_table(b / "runs-nan", f"{header}\n{row.replace(',0.1,0.2,', ',nan-ish,0.2,')}\n")
    lidar, kinematics = sample_inputs(3, 1, seed=0)
    np.savez(b / "batch0.npz", lidar=np.zeros((3, 0, 1, 59, 59), np.float32), kinematics=np.zeros((3, 0, 5), np.float32))
    np.savez(b / "frames0.npz", lidar=np.zeros((0, 1, 59, 59), np.float32), kinematics=np.zeros((0, 5), np.float32))
    np.savez(b / "nan.npz", lidar=lidar[:, 0], kinematics=np.full((3, 5), np.nan, np.float32))
    np.savez(b / "inf.npz", lidar=np.full_like(lidar[:, 0], np.inf), kinematics=kinematics[:, 0])
    (b / "photos").mkdir()
    (b / "photos" / "cat.jpg").write_bytes(b"\xff\xd8")
    (b / "notes.txt").write_text("mine")


def _taken_dir(cwd: Path) -> None:
    (cwd / "taken").mkdir()
    (cwd / "taken" / "keep").write_text("x")


def _taken_file(cwd: Path) -> None:
    (cwd / "taken").write_text("x")


CASES = [
    # model files
    ("inspect B/missing.pt", "no such file", None),
    ("inspect B/junk.pt", "not a PyTorch model file", None),
    ("inspect B/pickled.pt", "--trust-pickle", None),
    ("inspect B/truncated.pt", "not a PyTorch model file", None),
    ("inspect B/dir.pt", "is a directory", None),
    ("inspect B/huge.pt", "layer fc1 would have 1,682,000,000,000,000 weights, over the limit of 268,435,456 per layer", None),
    ("compile B/huge.pt --target generic-core", "layer fc1 would have", None),
    ("inspect B/wide-image.pt", "layer lidar would have", None),
    ("inspect B/metadata.pt", "metadata is a list", None),
    ("inspect B/version.pt", "version 99 is not supported", None),
    ("inspect B/arch.pt", "unknown architecture 'resnet'", None),
    ("inspect B/weights.pt", "weights do not match the architecture", None),
    ("inspect B/alpha.pt", "invalid architecture spec", None),
    ("compile B/cnn.pt --target generic-core", "is not spiking", None),
    ("compile TINY --target generic-core --dt 1e-3", "apply to .nir models only", None),
    # targets
    ("compile TINY --target tpu-9000", "unknown target 'tpu-9000'", None),
    ("compile TINY --target B/missing.toml", "does not exist", None),
    ("compile TINY --target B/zero-routing.toml", "core.routing_memory_bits = 0 is out of range", None),
    ("compile TINY --target B/unknown-key.toml", "unknown key core.routing_memory_bytes", None),
    ("compile TINY --target B/negative.toml", "core.neurons_per_core = -4 is out of range", None),
    ("compile TINY --target B/syntax.toml", "invalid TOML", None),
    ("compile TINY --target B/latin1.toml", "not UTF-8", None),
    ("compile TINY --target B/target-dir.toml", "is a directory", None),
    # compiled folders
    ("verify .", "not a compiled folder", None),
    ("report B/nowhere", "not a compiled folder", None),
    ("verify B/bad-json", "not valid JSON", None),
    ("verify B/bad-checksum", "checksum differs", None),
    ("verify B/no-qgraph", "no such file", None),
    ("verify B/future", "version 99 is not supported", None),
    ("report B/no-report", "pass a folder written by 'snnmap compile -o OUTDIR'", None),
    # frame files
    ("verify OUT --input B/frames.npy", "a single .npy array, not a frames .npz", None),
    ("verify OUT --input B/text.npz", "not a zip archive", None),
    ("verify OUT --input B/objects.npz", "holds Python objects", None),
    ("verify OUT --input B/missing.npz", "no such file or folder", None),
    ("verify OUT --input B/keys.npz", "has no array for input(s) kinematics, lidar", None),
    ("verify OUT --input B/shape.npz", "input 'lidar' has shape", None),
    ("verify OUT --input B/f3.npz --frames 7", "pass --frames 3 or fewer", None),
    ("compile TINY --target generic-core --input B/f3.npz --calibration-frames 7", "pass --calibration-frames 3 or fewer", None),
    ("compile TINY --target generic-core --input B/frames.npy", "--input takes a frames .npz", None),
    ("verify OUT --input B/empty-ds", "the dataset lists no sequences", None),
    # NIR files
    ("inspect B/bad.nir", "not a readable NIR file", None),
    ("inspect B/folder.nir", "is a directory, not a NIR file", None),
    ("inspect B/missing.nir", "no such file", None),
    ("inspect B/negative-tau.nir", "node 'conv1_lif' (LIF)", None),
    ("inspect B/nan-tau.nir", "node 'conv1_lif' (LIF)", None),
    ("compile B/bad.nir --target generic-core", "not a readable NIR file", None),
    # seeds and other argument values
    ("new lidar-snn --seed -1 -o m.pt", "a seed must be an integer in 0..4294967295", None),
    (f"new lidar-snn --seed {2**70} -o m.pt", "a seed must be an integer in 0..4294967295", None),
    ("compile TINY --target generic-core --seed 4294967296", "a seed must be an integer", None),
    ("verify OUT --seed x", "a seed must be an integer", None),
    ("data generate -o d --seed -5", "a seed must be an integer", None),
    ("verify OUT --frames 0", "expected a positive integer", None),
    ("new lidar-snn --alpha 1.5 -o m.pt", "alpha must lie in [0, 1]", None),
    ("new resnet -o m.pt", "invalid choice: 'resnet'", None),
    # existing outputs
    ("export TINY -o taken", "is a directory; pass a file name such as model.nir to -o", _taken_dir),
    ("new lidar-snn -o taken", "is a directory", _taken_dir),
    ("data generate -o taken --sequences 1", "taken is not empty and was not written by 'snnmap data generate' (it holds keep); "
                                             "choose a new or empty -o DIR", _taken_dir),
    ("data show DS -o taken", "exists and is not a folder; choose a new or empty -o PNGDIR", _taken_file),
    ("compile TINY --target generic-core --calibration-frames 2 -o taken", "exists and is not a folder", _taken_file),
    # datasets and results
    ("data show B/nowhere", "does not exist", None),
    ("data show B/a-file", "is a file, not a dataset folder", None),
    ("data show B/empty-ds", "the dataset lists no sequences", None),
    ("data show B/corrupt-ds", "is corrupt", None),
    ("summarize B/runs", "runs.csv", None),
    ("summarize B/nowhere", "no runs.csv", None),
    # output locations: never a file snnmap did not write
    ("compile TINY --target generic-core --calibration-frames 2 -o B/photos", "was not written by 'snnmap compile' (it holds cat.jpg)", None),
    ("compile TINY --target generic-core --calibration-frames 2 -o B/user-file-in-out", "holds files snnmap did not write (notes.txt)", None),
    ("compile TINY --target generic-core -o DS", "is a snnmap dataset folder (written by 'snnmap data generate'), not a compiled folder", None),
    ("compile TINY --target generic-core -o B/marker-damaged", "not a readable snnmap folder marker", None),
    ("compile TINY --target generic-core -o B/notes.txt", "exists and is not a folder; choose a new or empty -o OUTDIR", None),
    ("demo -o B/photos", "was not written by 'snnmap compile' (it holds cat.jpg)", None),
    ("demo -o DS", "is a snnmap dataset folder", None),
    ("data generate -o B/photos --overwrite --sequences 1", "was not written by 'snnmap data generate' (it holds cat.jpg)", None),
    ("data generate -o OUT --overwrite --sequences 1", "is a snnmap compiled folder (written by 'snnmap compile'), not a dataset folder", None),
    ("data generate -o DS --sequences 1", "already holds a dataset folder; choose a new or empty -o DIR, or pass --overwrite to replace it", None),
    ("data generate -o B/notes.txt --sequences 1", "exists and is not a folder", None),
    ("data show DS -o B/photos", "was not written by 'snnmap data show' (it holds cat.jpg)", None),
    ("data show DS -o OUT", "is a snnmap compiled folder", None),
    ("new lidar-snn -o B/notes.txt", "notes.txt exists and is not a snnmap model file", None),
    ("new lidar-snn -o B/tiny.nir", "tiny.nir exists and is not a snnmap model file", None),
    ("export TINY -o B/notes.txt", "notes.txt exists and is not a NIR (HDF5) file", None),
    ("export TINY -o TINY", "tiny.pt exists and is not a NIR (HDF5) file", None),
    ("train --data DS --model lidar-snn -o B/notes.txt", "notes.txt exists and is not a snnmap model file", None),
    ("train --data DS --model lidar-snn -o B/photos", "is a directory; pass a file name such as model.pt to -o", None),
    # files read back: checksums
    ("inspect B/edited-v2.pt", "the model file has no checksum", None),
    ("compile B/edited-v2.pt --target generic-core", "the model file has no checksum", None),
    ("export B/edited-v2.pt -o m.nir", "the model file has no checksum", None),
    ("report B/report-edited", "report.json: the report does not match its checksum (edited or damaged)", None),
    ("report B/report-edited --format json", "the report does not match its checksum", None),
    ("report B/report-edited --format csv", "the report does not match its checksum", None),
    ("report OUT --against B/report-edited", "the report does not match its checksum", None),
    ("report B/report-edited --against OUT", "the report does not match its checksum", None),
    ("report B/report-unchecked", "the report has no checksum", None),
    ("report B/report-future", "version 99", None),
    ("report B/report-list", "the report does not match its checksum", None),
    ("verify B/program-unchecked", "program.json: its content has no checksum", None),
    ("verify B/qgraph-unchecked", "qgraph.json: its content has no checksum", None),
    # results tables
    ("summarize B/runs-cut", "runs.csv: line 3 is cut short (the file does not end with a line break)", None),
    ("summarize B/runs-short-line", "runs.csv: line 3 has 8 fields where the header has 18", None),
    ("summarize B/runs-long-line", "runs.csv: line 2 has 19 fields where the header has 18", None),
    ("summarize B/runs-foreign", "it was not written by snnmap sweep", None),
    ("summarize B/runs-latin1", "runs.csv is not UTF-8 text", None),
    ("summarize B/runs-nan", "runs.csv: line 2 has test_mse = 'nan-ish', not a number", None),
    # frames
    ("verify OUT --input B/batch0.npz", "batch0.npz: holds 3 frames x 0 samples; give at least one frame of one sample", None),
    ("verify OUT --input B/frames0.npz", "frames0.npz: holds 0 frames x 1 samples", None),
    ("verify OUT --input B/nan.npz", "input 'kinematics' holds non-finite values (nan or inf)", None),
    ("verify OUT --input B/inf.npz", "input 'lidar' holds non-finite values (nan or inf)", None),
    ("compile TINY --target generic-core --input B/batch0.npz", "holds 3 frames x 0 samples", None),
    ("compile TINY --target generic-core --input B/nan.npz", "holds non-finite values", None),
    # sweep grids
    ("sweep --data DS --alphas 0:1:1e-9 -o r", "--alphas 0:1:1e-9 gives 1,000,000,001 alphas, over the limit of 1,000; use a coarser step", None),
    ("sweep --data DS --alphas 0:1:1e-300 -o r", "over the limit of 1,000", None),
    ("sweep --data DS --alphas 0:1:0 -o r", "--alphas must be comma-separated numbers", None),
    ("sweep --data DS --alphas 0:1:-0.1 -o r", "--alphas must be comma-separated numbers", None),
    ("sweep --data DS --alphas nan -o r", "--alphas must be comma-separated numbers", None),
    ("sweep --data DS --alphas inf -o r", "--alphas must be comma-separated numbers", None),
    ("sweep --data DS --alphas 1e400 -o r", "--alphas must be comma-separated numbers", None),
    ("sweep --data DS --alphas 0:nan:0.1 -o r", "--alphas must be comma-separated numbers", None),
    ("sweep --data DS --alphas a,b -o r", "--alphas must be comma-separated numbers", None),
    ("sweep --data DS --alphas 1.5 -o r", "alphas must be a non-empty list of numbers in [0, 1]", None),
    ("sweep --data DS --alphas , -o r", "alphas must be a non-empty list of numbers in [0, 1]", None),
    ("sweep --data DS --alphas 0:1:0.002 --folds 20 -o r", "the sweep has 10,040 runs (501 alphas x 1 gains x 20 folds, plus the CNN), "
                                                         "over the limit of 10,000", None),
    ("sweep --data DS --alphas 0.1,0.2 --gain 1,1-alpha --folds 6000 -o r", "the sweep has 30,000 runs", None),
    # other argument values
    ("verify OUT --workers 0", "expected a positive integer", None),
    ("verify OUT --frames -2", "expected a positive integer", None),
    ("compile TINY --target generic-core --calibration-frames 0", "expected a positive integer", None),
    ("compile B/tiny.nir --target generic-core --dt 0", "dt must be positive", None),
    ("compile B/tiny.nir --target generic-core --dt nan", "dt must be positive", None),
    ("compile B/tiny.nir --target generic-core --dt inf", "dt must be positive", None),
    ("inspect B/tiny.nir --dt -1", "dt must be positive", None),
    ("report OUT --rtol nan", "expected a relative tolerance >= 0", None),
    ("report OUT --rtol -1", "expected a relative tolerance >= 0", None),
    ("report OUT --against OUT --tolerance energy_pj=inf", "expected KEY=RELATIVE_TOLERANCE", None),
    ("report OUT --against OUT --tolerance =0.1", "expected KEY=RELATIVE_TOLERANCE", None),
    ("new lidar-snn --alpha nan -o m.pt", "alpha must lie in [0, 1]", None),
    ("new lidar-snn --alpha inf -o m.pt", "alpha must lie in [0, 1]", None),
    ("data generate -o d --sequences 0", "expected a positive integer", None),
    ("data generate -o d --sequences 100000", "expected a positive integer up to 10,000, not 100000", None),
    ("verify OUT --frames 1000000", "expected a positive integer up to 100,000", None),
    ("verify OUT --workers 5000", "expected a positive integer up to 1,024", None),
    ("compile TINY --target generic-core --calibration-frames 200000", "up to 100,000", None),
    ("train --data DS --model lidar-snn -o m.pt --epochs 10000000", "expected a positive integer up to 1,000,000", None),
    ("sweep --data DS --alphas 0.6 --threads 0 -o r", "expected a positive integer up to 1,024, not 0", None),
]


def _listing(folder: Path) -> dict[str, bytes | None]:
    return {str(p.relative_to(folder)): (p.read_bytes() if p.is_file() else None) for p in sorted(folder.rglob("*"))}


@pytest.mark.parametrize("command, message, setup", CASES, ids=[c[0] for c in CASES])
def test_bad_invocation_is_one_clean_line(corpus, tmp_path, monkeypatch, capsys, command, message, setup):
    monkeypatch.chdir(tmp_path)
    if setup is not None:
        setup(tmp_path)
    before = _listing(tmp_path)
    args = [str(corpus["B"] / a[2:]) if a.startswith("B/") else str(corpus[a]) if a in corpus else a for a in command.split()]
    capsys.readouterr()
    try:
        code = main(args)
    except SystemExit as exc:  # argparse
        code = exc.code
    err = capsys.readouterr().err
    assert code == 2, err
    assert "Traceback" not in err and err.startswith("snnmap: error: ") and err.count("\n") == 1, err
    assert message in err, err
    assert not [name for name in PYTHON_NAMES if name in err], err
    assert _listing(tmp_path) == before


def test_the_corpus_is_large_and_its_inputs_are_otherwise_good(corpus, capsys):
    """The corpus covers at least 250 invocations (these, and the target-file and generator-setting
    corpora beside them), and the good files it is made from do work."""
    import test_generator_bounds
    import test_target_bounds

    assert len(CASES) >= 120
    assert len(CASES) + len(test_generator_bounds.CASES) + len(test_target_bounds.CASES) >= 250
    assert main(["verify", str(corpus["OUT"]), "--frames", "3", "--input", str(corpus["B"] / "f3.npz")]) == 0
    assert main(["inspect", str(corpus["B"] / "tiny.nir")]) == 0
    assert "bit-exact: yes" in capsys.readouterr().out
