"""Dataset folders: determinism, round trip, validation errors, in-memory samples."""

import json
import shutil
import time
import zipfile

import numpy as np
import pytest

from snnmap.data import CONFIGURATIONS, generate, generate_dataset, load_dataset, sample_inputs, simulate_sequence
from snnmap.data.dataset import MANIFEST, _npz_bytes
from snnmap.errors import SnnmapError


@pytest.fixture(scope="module")
def small(tmp_path_factory):
    root = tmp_path_factory.mktemp("datasets")
    return generate_dataset(root / "a", sequences=6, seed=3, progress=False)


@pytest.fixture
def copy(small, tmp_path):
    target = tmp_path / "copy"
    shutil.copytree(small.root, target)
    return target


def _files(root):
    return {p.name: p.read_bytes() for p in sorted(root.iterdir())}


def test_same_seed_gives_identical_files(small, tmp_path):
    again = generate_dataset(tmp_path / "b", sequences=6, seed=3, progress=False)
    assert _files(small.root) == _files(again.root)
    other = simulate_sequence(0, seed=4)
    assert not np.array_equal(other.commands[:50], small[0].commands[:50]) or other.frames != small[0].frames


def test_layout_balance_and_contents(small):
    names = sorted(p.name for p in small.root.iterdir())
    assert names == [".snnmap.json", MANIFEST] + [f"seq_{i:03d}.npz" for i in range(6)]  # the folder marker first
    assert small.configurations() == {name: 1 for name in CONFIGURATIONS}
    manifest = json.loads((small.root / MANIFEST).read_text())
    assert manifest["format"] == "snnmap-lidar-dataset" and manifest["version"] == 1 and manifest["fps"] == 10
    assert manifest["generator"]["seed"] == 3 and manifest["grid"] == {"size": 59, "extent": 3.0}
    for entry, seq in zip(manifest["sequences"], small):
        assert entry["frames"] == seq.frames and entry["configuration"] == seq.configuration and len(entry["sha256"]) == 64
        assert 120 <= seq.frames <= 400
        assert seq.spikes.dtype == np.uint8 and seq.spikes.shape == (seq.frames, 59, 59)
        assert seq.states.dtype == np.float32 and seq.states.shape == (seq.frames, 5)
        assert seq.commands.dtype == np.int8 and set(np.unique(seq.commands)) <= {-1, 1}
        assert seq.scan_angles.shape == seq.scan_distances.shape == seq.scan_quality.shape == (seq.frames, 363)
        assert np.allclose(np.diff(seq.times), 0.1)
        lidar, kinematics = seq.inputs()
        assert lidar.shape == (seq.frames, 1, 59, 59) and lidar.dtype == np.float32 and kinematics.dtype == np.float32
        assert 50 < seq.spikes.reshape(seq.frames, -1).sum(axis=1).mean() < 400


def test_round_trip_equals_the_simulation(small):
    direct = simulate_sequence(2, seed=3)
    loaded = small[2]
    assert small["seq_002"] is loaded
    for key, value in direct.arrays().items():
        assert np.array_equal(value, getattr(loaded, key)), key


def _corrupt_npz(root, name, change):
    path = root / name
    with np.load(path, allow_pickle=False) as archive:
        arrays = {k: archive[k] for k in archive.files}
    change(arrays)
    data = _npz_bytes(arrays)
    path.write_bytes(data)
    _rehash(root)


def _rehash(root):
    import hashlib

    (root / ".snnmap.json").unlink(missing_ok=True)  # as a folder from before the marker
    manifest = json.loads((root / MANIFEST).read_text())
    for entry in manifest["sequences"]:
        path = root / entry["file"]
        if path.exists():
            entry["sha256"] = hashlib.sha256(path.read_bytes()).hexdigest()
    (root / MANIFEST).write_text(json.dumps(manifest))


def _edit_manifest(root, change):
    """Edit the manifest as in a folder from before the folder marker, so that the check under test is reached."""
    (root / ".snnmap.json").unlink(missing_ok=True)
    manifest = json.loads((root / MANIFEST).read_text())
    change(manifest)
    (root / MANIFEST).write_text(json.dumps(manifest))


def test_an_edited_manifest_of_a_marked_dataset_is_refused(copy):
    manifest = json.loads((copy / MANIFEST).read_text())
    manifest["fps"] = 20
    (copy / MANIFEST).write_text(json.dumps(manifest))
    with pytest.raises(SnnmapError, match="manifest.json: its content does not match the checksum snnmap recorded"):
        load_dataset(copy)


BAD = {
    "missing folder": (lambda r: shutil.rmtree(r), "does not exist"),
    "missing manifest": (lambda r: (r / MANIFEST).unlink(), "no manifest.json"),
    "broken manifest": (lambda r: ((r / ".snnmap.json").unlink(), (r / MANIFEST).write_text("{not json")), "not valid JSON"),
    "edited manifest": (lambda r: (r / MANIFEST).write_text("{not json"), "does not match the checksum snnmap recorded"),
    "wrong format": (lambda r: _edit_manifest(r, lambda m: m.update(format="other")), "has format 'other'"),
    "wrong version": (lambda r: _edit_manifest(r, lambda m: m.update(version=99)), "version 99"),
    "no sequence list": (lambda r: _edit_manifest(r, lambda m: m.update(sequences=[{"name": "x"}])), "'sequences' list"),
    "missing sequence": (lambda r: (r / "seq_001.npz").unlink(), "seq_001.npz listed in manifest.json is missing"),
    "corrupt sequence": (lambda r: (r / "seq_001.npz").write_bytes(b"junk"), "corrupt"),
    "unreadable sequence": (lambda r: ((r / "seq_001.npz").write_bytes(b"junk"), _rehash(r)), "not a readable .npz"),
    "missing array": (lambda r: _corrupt_npz(r, "seq_001.npz", lambda a: a.pop("states")), "'states' is missing"),
    "wrong dtype": (
        lambda r: _corrupt_npz(r, "seq_001.npz", lambda a: a.update(commands=a["commands"].astype(np.float64))),
        "dtype float64",
    ),
    "shape mismatch": (lambda r: _corrupt_npz(r, "seq_001.npz", lambda a: a.update(states=a["states"][:, :4])), "'states' has shape"),
    "frames mismatch": (lambda r: _edit_manifest(r, lambda m: m["sequences"][1].update(frames=3)), "expected [T=3"),
    "bad commands": (lambda r: _corrupt_npz(r, "seq_001.npz", lambda a: a["commands"].__setitem__((0, 0), 0)), "other than +1/-1"),
}


@pytest.mark.parametrize("case", sorted(BAD))
def test_every_bad_dataset_gives_its_error(copy, case):
    damage, message = BAD[case]
    damage(copy)
    with pytest.raises(SnnmapError) as info:
        load_dataset(copy)
    text = str(info.value)
    assert message in text and "\n" not in text


def test_pickled_arrays_are_refused(copy):
    path = copy / "seq_000.npz"
    with zipfile.ZipFile(path, "w") as archive:
        import io

        buffer = io.BytesIO()
        np.lib.format.write_array(buffer, np.array([{"a": 1}], dtype=object), allow_pickle=True)
        archive.writestr("spikes.npy", buffer.getvalue())
    _rehash(copy)
    with pytest.raises(SnnmapError, match="not a readable .npz"):
        load_dataset(copy)


def test_output_folder_rules(small, tmp_path, monkeypatch):
    with pytest.raises(SnnmapError, match="already holds a dataset folder; .* or pass --overwrite to replace it"):
        generate_dataset(small.root, sequences=1, progress=False)
    with pytest.raises(SnnmapError, match="positive integer"):
        generate_dataset(tmp_path / "x", sequences=0, progress=False)
    real = generate.simulate_sequence

    def failing(index, seed, settings):
        if index == 1:
            raise KeyboardInterrupt
        return real(index, seed, settings)

    monkeypatch.setattr(generate, "simulate_sequence", failing)
    with pytest.raises(KeyboardInterrupt):
        generate_dataset(tmp_path / "half", sequences=3, progress=False)
    assert list(tmp_path.iterdir()) == []  # nothing half-written left behind
    monkeypatch.setattr(generate, "simulate_sequence", real)
    target = tmp_path / "over"
    target.mkdir()
    (target / "old.txt").write_text("x")
    with pytest.raises(SnnmapError, match=r"not empty and was not written by 'snnmap data generate' \(it holds old.txt\)"):
        generate_dataset(target, sequences=1, progress=False, overwrite=True)  # --overwrite replaces only a dataset
    assert (target / "old.txt").read_text() == "x"
    (target / "old.txt").unlink()
    fresh = generate_dataset(target, sequences=1, progress=False)
    assert len(generate_dataset(target, sequences=1, progress=False, overwrite=True)) == len(fresh) == 1
    assert sorted(p.name for p in tmp_path.iterdir()) == ["over"]


def test_sample_inputs_fast_and_deterministic():
    sample_inputs(2, 1, 0)  # warm imports
    start = time.perf_counter()
    lidar, kinematics = sample_inputs(20, 4, 0)
    assert time.perf_counter() - start < 1.0
    assert lidar.shape == (20, 4, 1, 59, 59) and lidar.dtype == np.float32
    assert kinematics.shape == (20, 4, 5) and kinematics.dtype == np.float32
    assert set(np.unique(lidar)) <= {0.0, 1.0} and lidar.sum(axis=(2, 3, 4)).min() > 20
    again = sample_inputs(20, 4, 0)
    assert np.array_equal(lidar, again[0]) and np.array_equal(kinematics, again[1])
    assert not np.array_equal(lidar, sample_inputs(20, 4, 1)[0])
    long, _ = sample_inputs(450, 1, 2)  # longer than any drive: the operator waits at the goal
    assert long.shape[0] == 450
    with pytest.raises(SnnmapError, match="positive integer"):
        sample_inputs(0, 4, 0)
