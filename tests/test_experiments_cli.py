"""``snnmap data``, ``snnmap train``, ``snnmap sweep`` and ``snnmap summarize`` in-process."""

import pytest

from snnmap.cli import main
from snnmap.modelfile import load_model


pytestmark = pytest.mark.usefixtures("one_torch_thread")


@pytest.fixture(scope="module")
def data_dir(tmp_path_factory):
    out = tmp_path_factory.mktemp("cli") / "data"
    assert main(["data", "generate", "-o", str(out), "--sequences", "3", "--seed", "2"]) == 0
    return out


def test_data_generate_and_show(data_dir, tmp_path, capsys):
    capsys.readouterr()
    assert main(["data", "show", str(data_dir), "-o", str(tmp_path / "png")]) == 0
    out = capsys.readouterr().out
    assert "| seq_000 " in out and "3 sequences" in out
    assert (tmp_path / "png" / "spike_frames_seq_000.png").read_bytes()[:4] == b"\x89PNG"
    assert (tmp_path / "png" / "trajectories.png").read_bytes()[:4] == b"\x89PNG"


def test_train_writes_a_model_with_its_metrics(data_dir, tmp_path, capsys):
    path = tmp_path / "m.pt"
    args = ["train", "--data", str(data_dir), "--model", "lidar-snn", "--alpha", "0.7", "--gain", "1", "--epochs", "1",
            "--fold", "1", "--folds", "3", "--window", "10", "--device", "cpu", "-o", str(path)]
    assert main(args) == 0
    out = capsys.readouterr().out
    assert "test MSE" in out and ", 1 epoch in " in out
    model = load_model(path)
    m = model.metadata
    assert model.alpha == 0.7 and m["fold"] == 1 and len(m["train_loss"]) == 1 and m["test_sequences"] and m["train_sequences"]
    assert 0 <= m["test_mse"] <= 4 and len(m["data"]["manifest_sha256"]) == 64 and m["elapsed_s"] > 0


@pytest.mark.parametrize("args, message", [
    (["train", "--data", "{data}", "--model", "lidar-cnn", "--alpha", "0.5", "-o", "x.pt"], "apply to lidar-snn only"),
    (["train", "--data", "{data}", "--model", "lidar-snn", "--fold", "3", "--folds", "3", "-o", "x.pt"], "fold must be in 0..2"),
    (["train", "--data", "missing", "--model", "lidar-snn", "-o", "x.pt"], "does not exist"),
    (["sweep", "--data", "{data}", "--alphas", "0.5,x", "-o", "r"], "--alphas"),
    (["sweep", "--data", "{data}", "--alphas", "0.5", "--gain", "2", "-o", "r"], "gain must be one of"),
    (["sweep", "--data", "{data}", "--alphas", "0.5", "--folds", "4", "-o", "r"], "into 4 folds"),
    (["sweep", "--data", "{data}", "--alphas", "0.5", "--targets", "no-such-chip", "-o", "r"], "no-such-chip"),
    (["sweep", "--data", "{data}", "--alphas", "0.5", "--targets", ",", "-o", "r"], "--targets must name targets"),
    (["summarize", "nowhere"], "no runs.csv"),
])
def test_user_errors_are_one_line(data_dir, tmp_path, monkeypatch, capsys, args, message):
    monkeypatch.chdir(tmp_path)
    assert main([a.replace("{data}", str(data_dir)) for a in args]) == 2
    err = capsys.readouterr().err
    assert message in err and err.count("\n") == 1 and "Traceback" not in err


def test_sweep_cli_then_summarize(data_dir, tmp_path, capsys):
    out = tmp_path / "r"
    args = ["sweep", "--data", str(data_dir), "--alphas", "0.6", "--gain", "1", "--folds", "2", "--epochs", "1", "--window", "10",
            "--device", "cpu", "--targets", "none", "-o", str(out)]  # deployments: tests/test_sweep.py
    assert main(args) == 0
    text = capsys.readouterr().out
    assert "Welch" in text and "4 runs x no targets" in text
    assert main(["summarize", str(out)]) == 0
    assert "| lidar-cnn " in capsys.readouterr().out
