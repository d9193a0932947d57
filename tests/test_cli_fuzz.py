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
    return {"B": b, "TINY": tiny, "OUT": b / "out", "DS": b / "ds"}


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
    """The corpus covers at least 40 invocations, and the good files it is made from do work."""
    assert len(CASES) >= 40
    assert main(["verify", str(corpus["OUT"]), "--frames", "3", "--input", str(corpus["B"] / "f3.npz")]) == 0
    assert main(["inspect", str(corpus["B"] / "tiny.nir")]) == 0
    assert "bit-exact: yes" in capsys.readouterr().out
