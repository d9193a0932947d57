"""The plain-text real-recording format: round trip and one-line errors."""

import dataclasses
import shutil

import numpy as np
import pytest

from snnmap.data import load_dataset, read_real_dataset, read_real_sequence, save_dataset, simulate_sequence, write_real_sequence
from snnmap.errors import SnnmapError

KEYS = ("spikes", "states", "commands", "scan_angles", "scan_distances", "scan_quality", "scan_lengths")


@pytest.fixture(scope="module")
def sequence():
    return simulate_sequence(1, seed=9)


@pytest.fixture(scope="module")
def short(sequence):
    cut = {f.name: getattr(sequence, f.name)[:6] for f in dataclasses.fields(sequence) if isinstance(getattr(sequence, f.name), np.ndarray)}
    return dataclasses.replace(sequence, **cut)


@pytest.fixture
def recording(short, tmp_path):
    return write_real_sequence(short, tmp_path / "rec")


def test_round_trip_is_exact(sequence, tmp_path):
    folder = write_real_sequence(sequence, tmp_path / "run1")
    assert sorted(p.name for p in folder.iterdir()) == [".snnmap.json", "commands.csv", "meta.json", "scans", "states.csv"]
    assert len(list((folder / "scans").iterdir())) == sequence.frames
    back = read_real_sequence(folder)
    assert (back.name, back.configuration, back.truth) == (sequence.name, sequence.configuration, None)
    for key in KEYS:
        assert np.array_equal(getattr(back, key), getattr(sequence, key)), key
    assert np.allclose(back.times, sequence.times, atol=1e-6)


def test_folder_of_recordings_converts_to_a_dataset(short, tmp_path):
    write_real_sequence(short, tmp_path / "real" / "b")
    write_real_sequence(dataclasses.replace(short, name="first"), tmp_path / "real" / "a")
    shutil.rmtree(tmp_path / "real" / "a" / "scans" / "00003.csv", ignore_errors=True)
    (tmp_path / "real" / "a" / "scans" / "00003.csv").write_text("angle_deg,distance_mm,quality\n")  # an empty scan
    (tmp_path / "real" / "notes").mkdir()
    dataset = read_real_dataset(tmp_path / "real")
    assert [s.name for s in dataset] == ["first", short.name] and dataset.source == "real" and dataset.fps == 10.0
    assert dataset[0].scan_lengths[3] == 0 and dataset[0].spikes[3].sum() == 0
    loaded = load_dataset(save_dataset(dataset, tmp_path / "converted"))
    assert loaded.source == "real" and np.array_equal(loaded[1].spikes, short.spikes)
    assert read_real_dataset(tmp_path / "real" / "b")[0].frames == 6


def _replace_line(path, number, text):
    lines = path.read_text().splitlines()
    lines[number] = text
    path.write_text("\n".join(lines) + "\n")


BAD = {
    "no folder": (lambda r: shutil.rmtree(r), "does not exist"),
    "missing commands": (lambda r: (r / "commands.csv").unlink(), "commands.csv is missing"),
    "missing states": (lambda r: (r / "states.csv").unlink(), "states.csv is missing"),
    "missing column": (lambda r: _replace_line(r / "states.csv", 0, "t,x,y,vx,vy,heading"), "lacks column(s) theta"),
    "not a number": (lambda r: _replace_line(r / "states.csv", 2, "0.1,abc,1,0,0,0"), "line 3: x = 'abc' is not a number"),
    "field count": (lambda r: _replace_line(r / "commands.csv", 2, "0.1,1"), "line 3 has 2 fields"),
    "bad command": (lambda r: _replace_line(r / "commands.csv", 2, "0.100000,0,1"), "is not +1/-1"),
    "time order": (lambda r: _replace_line(r / "commands.csv", 3, "0.000000,1,1"), "not strictly increasing"),
    "time mismatch": (lambda r: _replace_line(r / "states.csv", 2, "0.5,1,1,0,0,0"), "differs from commands.csv"),
    "row mismatch": (lambda r: _replace_line(r / "states.csv", 6, "# dropped"), "has 5 rows but commands.csv has 6"),
    "nan state": (lambda r: _replace_line(r / "states.csv", 2, "0.1,nan,1,0,0,0"), "NaN or infinite"),
    "no scans folder": (lambda r: shutil.rmtree(r / "scans"), "no scans/ folder"),
    "missing scan": (lambda r: (r / "scans" / "00002.csv").rename(r / "scans" / "00009.csv"), "no scan for frame 2"),
    "scan count": (lambda r: (r / "scans" / "00002.csv").unlink(), "has 5 scan files"),
    "bad scan name": (lambda r: (r / "scans" / "00002.csv").rename(r / "scans" / "frame2.csv"), "not named by its frame number"),
    "bad angle": (lambda r: _replace_line(r / "scans" / "00001.csv", 1, "400,1000,47"), "angle_deg 400.0 is outside 0..360"),
    "bad distance": (lambda r: _replace_line(r / "scans" / "00001.csv", 1, "10,-5,47"), "distance_mm -5.0 is negative"),
    "bad quality": (lambda r: _replace_line(r / "scans" / "00001.csv", 1, "10,5,300"), "quality 300.0 is not an integer"),
    "broken meta": (lambda r: (r / "meta.json").write_text("{"), "meta.json is not valid JSON"),
}


@pytest.mark.parametrize("case", sorted(BAD))
def test_bad_recordings_give_one_line_errors(recording, case):
    damage, message = BAD[case]
    damage(recording)
    with pytest.raises(SnnmapError) as info:
        read_real_sequence(recording)
    assert message in str(info.value) and "\n" not in str(info.value)


def test_empty_root_and_existing_output(short, tmp_path, recording):
    with pytest.raises(SnnmapError, match="no recordings found"):
        read_real_dataset(tmp_path / "nothing")
    with pytest.raises(SnnmapError, match="already holds a recording folder"):
        write_real_sequence(short, recording)
    assert write_real_sequence(short, recording, overwrite=True) == recording


def test_duplicate_names_cannot_be_saved(short, tmp_path):
    write_real_sequence(short, tmp_path / "real" / "a")
    write_real_sequence(short, tmp_path / "real" / "b")  # same name in meta.json
    with pytest.raises(SnnmapError, match="repeated or not a plain file name"):
        save_dataset(read_real_dataset(tmp_path / "real"), tmp_path / "out")
    assert not (tmp_path / "out").exists()
