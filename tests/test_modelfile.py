import io

import pytest
import torch
from torch import nn

import snnmap
from snnmap import SnnmapError
from snnmap.modelfile import FORMAT, VERSION
from snnmap.models import LidarConfig, build_model


@pytest.fixture
def saved(tmp_path):
    model = build_model("lidar-snn", LidarConfig(fc1=64), alpha=0.3, gain="1", seed=5)
    path = tmp_path / "m.pt"
    snnmap.save_model(model, path, metadata={"note": "x", "test_mse": 0.1})
    return model, path


def test_round_trip_keeps_weights_architecture_and_metadata(saved):
    model, path = saved
    loaded = snnmap.load_model(path)
    assert (loaded.kind, loaded.alpha, loaded.gain, loaded.config) == ("lidar-snn", 0.3, "1", LidarConfig(fc1=64))
    assert loaded.metadata == {"note": "x", "test_mse": 0.1}
    for key, value in model.state_dict().items():
        assert torch.equal(loaded.state_dict()[key], value)


def test_file_is_readable_with_weights_only(saved):
    record = torch.load(saved[1], weights_only=True)
    assert record["format"] == FORMAT and record["version"] == VERSION
    assert set(record) == {"format", "version", "architecture", "alpha", "gain", "state_dict", "metadata", "sha256"}


def test_cnn_round_trip(tmp_path):
    path = tmp_path / "cnn.pt"
    snnmap.save_model(build_model("lidar-cnn", seed=0), path)
    loaded = snnmap.load_model(path)
    assert loaded.kind == "lidar-cnn" and loaded.alpha is None


def test_a_cnn_file_from_before_cnn_output_loads_with_its_tanh(tmp_path):
    path = tmp_path / "cnn.pt"
    snnmap.save_model(build_model("lidar-cnn", seed=0), path)
    assert snnmap.load_model(path).config.cnn_output == "linear"
    record = torch.load(path, weights_only=True)
    config = {k: v for k, v in record["architecture"]["config"].items() if k != "cnn_output"}
    _rewrite(path, architecture={**record["architecture"], "config": config})
    old = snnmap.load_model(path)
    assert old.config.cnn_output == "tanh" and isinstance(old.fc4_tanh, torch.nn.Tanh)
    x = torch.zeros(1, 1, 59, 59), torch.full((1, 5), 50.0)
    assert old(*x).abs().max() <= 1.0


def _rewrite(path, **changes):
    """Edit the record as a file without checksums (older snnmap) would hold it."""
    record = torch.load(path, weights_only=True)
    del record["sha256"]
    record.update({"version": 1, **changes})
    torch.save(record, path)


def _fails(path, match, **kwargs):
    with pytest.raises(SnnmapError, match=match) as info:
        snnmap.load_model(path, **kwargs)
    assert "\n" not in str(info.value)


def test_missing_file_and_directory(tmp_path):
    _fails(tmp_path / "nope.pt", "no such file")
    _fails(tmp_path, "is a directory")


def test_truncated_file(saved):
    path = saved[1]
    path.write_bytes(path.read_bytes()[:5000])
    _fails(path, "truncated")


def test_not_a_torch_file(tmp_path):
    path = tmp_path / "notes.pt"
    path.write_text("hello")
    _fails(path, "not a PyTorch model file")


def test_torch_file_of_another_format(tmp_path):
    path = tmp_path / "tensor.pt"
    torch.save({"weights": torch.zeros(3)}, path)
    _fails(path, "not an snnmap model file")


def test_wrong_version(saved):
    _rewrite(saved[1], version=99)
    _fails(saved[1], "version 99 is not supported")


def test_shape_mismatch(saved):
    model, path = saved
    state = dict(model.state_dict())
    state["fc1.weight"] = torch.zeros(3, 3)
    _rewrite(path, state_dict=state)
    _fails(path, r"shape mismatch for fc1\.weight")


def test_missing_weights(saved):
    state = dict(saved[0].state_dict())
    del state["conv2.bias"]
    _rewrite(saved[1], state_dict=state)
    _fails(saved[1], r"conv2\.bias")


def test_missing_keys_and_unknown_architecture(saved):
    _rewrite(saved[1], architecture={"name": "resnet", "config": {}})
    _fails(saved[1], "unknown architecture 'resnet'")
    record = torch.load(saved[1], weights_only=True)
    del record["metadata"]
    torch.save(record, saved[1])
    _fails(saved[1], "lacks metadata")


def test_invalid_architecture_spec(saved):
    _rewrite(saved[1], architecture={"name": "lidar-snn", "config": {"fc1": -3}})
    _fails(saved[1], "invalid architecture spec")


def test_pickled_module_needs_trust(tmp_path):
    path = tmp_path / "pickled.pt"
    torch.save(nn.Sequential(nn.Linear(2, 2)), path)
    _fails(path, "--trust-pickle")
    with pytest.warns(UserWarning, match="runs code"):
        module = snnmap.load_model(path, trust_pickle=True)
    assert isinstance(module, nn.Sequential) and module.metadata == {}


def test_trusted_pickle_that_is_not_a_module(tmp_path):
    path = tmp_path / "obj.pt"
    torch.save({"a": {1, 2}}, path)  # a set is not allowed by weights_only
    with pytest.warns(UserWarning):
        _fails(path, "not a torch.nn.Module", trust_pickle=True)


def test_save_is_atomic_on_failure(tmp_path, monkeypatch):
    path = tmp_path / "m.pt"
    path.write_bytes(b"old")

    def explode(*args, **kwargs):
        raise RuntimeError("disk full")

    monkeypatch.setattr(torch, "save", explode)
    with pytest.raises(RuntimeError):
        snnmap.save_model(build_model("lidar-snn", seed=0), path)
    assert path.read_bytes() == b"old" and list(tmp_path.iterdir()) == [path]


def test_cannot_save_an_arbitrary_module(tmp_path):
    with pytest.raises(SnnmapError, match="only lidar-snn"):
        snnmap.save_model(nn.Linear(1, 1), tmp_path / "x.pt")
    assert not (tmp_path / "x.pt").exists()


def _flipped(path, offset):
    data = bytearray(path.read_bytes())
    data[offset] ^= 0x04
    path.write_bytes(bytes(data))


def test_a_flipped_bit_anywhere_in_the_file_is_refused(tmp_path):
    source = tmp_path / "m.pt"
    snnmap.save_model(build_model("lidar-snn", LidarConfig(channels=(2,), fc1=8, fc2=4, fc3=4), seed=0), source, metadata={"a": 1})
    original = source.read_bytes()
    # every 61st byte (pickle, zip headers, padding, weights) and each of the last 200 (central directory, end record, checksum)
    offsets = sorted(set(range(0, len(original), 61)) | set(range(len(original) - 200, len(original))))
    path = tmp_path / "flipped.pt"
    messages = set()
    for offset in offsets:
        path.write_bytes(original)
        _flipped(path, offset)
        with pytest.raises(SnnmapError) as info:
            snnmap.load_model(path)
        message = str(info.value)
        assert "\n" not in message and ("checksum" in message or "not a PyTorch model file" in message), (offset, message)
        messages.add(message.split(": ", 1)[1].split(" (")[0])
    assert any("checksum mismatch" in m for m in messages)


def test_a_version_1_file_without_checksums_still_loads(saved):
    model, path = saved
    record = torch.load(path, weights_only=True)
    del record["sha256"]
    record["version"] = 1
    torch.save(record, path)
    loaded = snnmap.load_model(path)
    assert all(torch.equal(loaded.state_dict()[k], v) for k, v in model.state_dict().items())


def test_a_current_file_without_its_checksums_is_refused(saved):
    """Edited weights with the checksum key deleted do not pass as a file from before the checksums."""
    _, path = saved
    record = torch.load(path, weights_only=True)
    record["state_dict"]["fc1.weight"][0, 0] += 1.0
    del record["sha256"]
    torch.save(record, path)
    _fails(path, "the model file has no checksum")


def test_edited_weights_are_refused_even_with_a_fresh_zip(saved):
    from snnmap.modelfile import _with_trailer

    model, path = saved
    record = torch.load(path, weights_only=True)
    record["state_dict"]["fc1.weight"][0, 0] += 1.0
    torch.save(record, path)
    _fails(path, "checksum is missing")
    buffer = io.BytesIO()
    torch.save(record, buffer)
    path.write_bytes(_with_trailer(buffer.getvalue()))  # the file checksum matches; the payload one does not
    _fails(path, "do not match the file's checksum")
