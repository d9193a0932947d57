"""Training runs: folds, kinematics standardisation, determinism, evaluation, ops counting, statistics."""

import dataclasses
import itertools
import math

import numpy as np
import pandas as pd
import pytest
import torch
from torch import nn

from snnmap.data import write_dataset
from snnmap.data.generate import simulate_sequence
from snnmap.errors import SnnmapError
from snnmap.models import build_model
from snnmap.training.data import (
    Standardizer,
    TrainingData,
    load_training_data,
    split_folds,
    train_test_names,
    windows,
)
from snnmap.training.ops import OpCounter, fanout
from snnmap.training.summary import summary_table, welch, welch_table, welch_tests
from snnmap.training.train import RunSpec, TrainSettings, evaluate, sign_errors, train_run


def tiny_dataset(path, sequences=8, frames=40):
    """The first ``frames`` frames of ``sequences`` simulated drives, as a dataset folder."""
    made = []
    for i in range(sequences):
        seq = simulate_sequence(i, seed=0)
        made.append(dataclasses.replace(seq, **{k: v[:frames] for k, v in seq.arrays().items()}))
    write_dataset(made, path)
    return path


@pytest.fixture(scope="module")
def data(tmp_path_factory):
    return load_training_data(tiny_dataset(tmp_path_factory.mktemp("tiny") / "data"))


TINY = TrainSettings(epochs=2, window=10, batch=4, seed=3, device="cpu")


pytestmark = pytest.mark.usefixtures("one_torch_thread")


def test_folds_are_disjoint_balanced_stratified_and_seeded(data):
    folds = split_folds(data, 4, seed=1)
    names = [n for f in folds for n in f]
    assert sorted(names) == sorted(data.names()) and len(set(names)) == len(names)
    assert max(map(len, folds)) - min(map(len, folds)) <= 1
    config = {s.name: s.configuration for s in data.series}
    for c in set(config.values()):
        counts = [sum(config[n] == c for n in f) for f in folds]
        assert max(counts) - min(counts) <= 1
    assert split_folds(data, 4, seed=1) == folds
    shuffled = TrainingData(data.series[::-1], data.checksum)
    assert split_folds(shuffled, 4, seed=1) == folds
    assert any(split_folds(data, 4, seed=s) != folds for s in range(2, 6))
    train, test = train_test_names(data, 2, 4, seed=1)
    assert test == folds[2] and not set(train) & set(test) and len(train) + len(test) == len(data)


def test_folds_of_the_paper_dataset_are_80_20():
    series = tuple(dataclasses.replace(s, name=f"seq_{i:03d}") for i, s in enumerate([_stub(i) for i in range(38)]))
    folds = split_folds(TrainingData(series, ""), 5)
    assert sorted(map(len, folds)) == [7, 7, 8, 8, 8]


def _stub(i):
    from snnmap.data import configuration_for
    from snnmap.training.data import Series

    return Series(f"s{i}", configuration_for(i), np.zeros((1, 2, 2), np.uint8), np.zeros((1, 5), np.float32), np.ones((1, 2), np.int8))


@pytest.mark.parametrize("fold, folds", [(5, 5), (-1, 5), (0, 1), (0, 99)])
def test_bad_folds_are_user_errors(data, fold, folds):
    with pytest.raises(SnnmapError):
        train_test_names(data, fold, folds)


def test_windows_tile_each_sequence_without_overlap(data):
    picks = windows(list(data.series), 10, np.random.default_rng(0))
    for i in range(len(data)):
        starts = sorted(t for j, t in picks if j == i)
        assert starts and starts[0] < 10 and all(b - a == 10 for a, b in itertools.pairwise(starts))
        assert starts[-1] + 10 <= data.series[i].frames
    with pytest.raises(SnnmapError, match="shorter --window"):
        windows(list(data.series), 1000, np.random.default_rng(0))


def test_standardisation_folds_exactly_into_fc2(data):
    scaler = Standardizer.fit(list(data.series))
    states = torch.from_numpy(np.concatenate([s.states for s in data.series]))
    z = scaler.apply(states)
    assert torch.allclose(z.mean(0), torch.zeros(5), atol=1e-4) and torch.allclose(z.std(0, unbiased=False), torch.ones(5), atol=1e-3)
    layer = nn.Linear(5, 7)
    before = layer(z)
    scaler.fold_into(layer)
    assert torch.allclose(layer(states), before, atol=1e-4)


def test_training_is_deterministic_for_a_seed_on_cpu(data):
    spec = RunSpec("lidar-snn", 1, 4, alpha=0.6, gain="1-alpha")
    a, b = (train_run(data, spec, TINY, progress=False) for _ in range(2))
    assert a.metadata["train_loss"] == b.metadata["train_loss"] and a.evaluation.mse == b.evaluation.mse
    assert all(torch.equal(x, y) for x, y in zip(a.model.state_dict().values(), b.model.state_dict().values()))
    other = train_run(data, spec, dataclasses.replace(TINY, seed=4), progress=False)
    assert not all(torch.equal(x, y) for x, y in zip(a.model.state_dict().values(), other.model.state_dict().values()))


def test_run_metadata_and_whole_sequence_evaluation(data):
    spec = RunSpec("lidar-snn", 0, 4, alpha=0.8, gain="1")
    result = train_run(data, spec, TINY, progress=False)
    m = result.metadata
    assert len(m["train_loss"]) == TINY.epochs and m["fold"] == 0 and m["folds"] == 4
    assert set(m["test_sequences"]) == set(split_folds(data, 4)[0]) and not set(m["train_sequences"]) & set(m["test_sequences"])
    assert m["data"]["manifest_sha256"] == data.checksum and m["elapsed_s"] > 0 and m["kinematics_standardisation"]["folded_into"] == "fc2"
    test = data.select(m["test_sequences"])
    again = evaluate(result.model, test)
    assert again.mse == pytest.approx(result.evaluation.mse)
    assert result.evaluation.mse == pytest.approx(4 * result.evaluation.error_rate)
    outputs, labels = (np.concatenate([d[s.name] for s in test]) for d in (result.evaluation.outputs, result.evaluation.labels))
    per_channel = ((outputs > 0) != (labels > 0)).mean(axis=0)
    assert result.evaluation.channel_error_rates == pytest.approx(tuple(per_channel))
    assert per_channel.mean() == pytest.approx(result.evaluation.error_rate)
    assert (m["test"]["error_rate_right"], m["test"]["error_rate_left"]) == pytest.approx(tuple(per_channel))
    assert result.evaluation.frames == sum(s.frames for s in test)
    negative = np.concatenate([s.commands for s in test]) < 0
    assert result.evaluation.baseline_mse == pytest.approx(4 * negative.mean()) and m["test"]["baseline_mse"] == result.evaluation.baseline_mse
    from snnmap.nn import run_sequence

    first = test[0]
    lidar = torch.from_numpy(first.spikes[:, None, None].astype(np.float32))
    alone = result.model.command(run_sequence(result.model, lidar, torch.from_numpy(first.states)[:, None]))[:, 0].detach().numpy()
    np.testing.assert_array_equal(alone, result.evaluation.outputs[first.name])


def test_initialisation_fires_hidden_layers_at_the_rate_and_outputs_at_the_label_prior(data):
    from snnmap.nn import LIF, run_sequence
    from snnmap.training.data import batch_tensors
    from snnmap.training.train import _INIT_WINDOWS, _initialise

    train = data.select(data.names()[:6])
    scaler, settings = Standardizer.fit(train), dataclasses.replace(TINY, init_rate=0.2)
    model = build_model("lidar-snn", alpha=0.6, gain="1-alpha", seed=0)
    factors = _initialise(model, train, scaler, settings, np.random.default_rng(5), torch.device("cpu"))
    assert set(factors) == {"conv1", "conv2", "conv3", "fc1", "fc2", "fc3", "fc4", "fc4_bias_shift"}
    picks = windows(train, settings.window, np.random.default_rng(5))[:_INIT_WINDOWS]
    lidar, raw, labels = batch_tensors(train, picks, settings.window, torch.device("cpu"))
    rates = {}
    for name, module in model.named_children():
        if isinstance(module, LIF):
            module.register_forward_hook(lambda _m, _i, out, name=name: rates.setdefault(name, []).append(out.mean().item()))
    with torch.no_grad():
        run_sequence(model, lidar, scaler.apply(raw))
    prior = (labels > 0).float().mean().item()
    assert prior > 0.6 and np.mean(rates.pop("fc4_lif")) == pytest.approx(prior, abs=0.05)
    assert all(np.mean(r) == pytest.approx(0.2, abs=0.05) for r in rates.values()), rates


@pytest.mark.parametrize("loss", ["membrane", "spikes"])
def test_both_snn_losses_train_and_are_recorded(data, loss):
    settings = dataclasses.replace(TINY, epochs=1, loss=loss)
    result = train_run(data, RunSpec("lidar-snn", 0, 4, alpha=0.6, gain="1"), settings, progress=False)
    assert result.metadata["settings"]["loss"] == loss and math.isfinite(result.metadata["train_loss"][0])
    assert not result.model.fc4_lif._forward_hooks
    with pytest.raises(SnnmapError, match="loss must be"):
        TrainSettings(loss="bce")


def test_cnn_run_and_spec_validation(data):
    result = train_run(data, RunSpec("lidar-cnn", 2, 4), dataclasses.replace(TINY, epochs=1), progress=False)
    assert result.metadata["alpha"] is None and math.isfinite(result.evaluation.mse) and result.evaluation.mse <= 4
    for bad in ({"model": "lidar-cnn", "alpha": 0.5}, {"model": "lidar-snn"}, {"model": "lidar-snn", "alpha": 2.0, "gain": "1"}, {"model": "mlp"}):
        with pytest.raises(SnnmapError):
            RunSpec(fold=0, folds=2, **bad)
    with pytest.raises(SnnmapError):
        TrainSettings(epochs=0)


def test_fanout_is_border_aware():
    conv = nn.Conv2d(2, 8, 3, padding=1)
    f = fanout(conv, (2, 5, 5), (8, 5, 5))
    assert f[0, 0, 0] == 4 * 8 and f[1, 0, 2] == 6 * 8 and f[0, 2, 2] == 9 * 8
    assert fanout(nn.Linear(6, 4), (6,), (4,)).sum() == 24


def test_cnn_macs_equal_the_inspect_synapses_and_snn_sops_follow_spikes():
    from snnmap.reports.layers import layer_table

    from snnmap.frontends import from_torch

    cnn = build_model("lidar-cnn", seed=0)
    synapses = layer_table(from_torch(cnn)).set_index("layer")["synapses"]
    with torch.no_grad(), OpCounter(cnn) as counter:
        cnn(torch.ones(3, 1, 59, 59), torch.randn(3, 5))
        counter.count_step(3)
    ops = counter.per_frame(dense=True)
    assert {k: round(v["per_frame"]) for k, v in ops.items()} == {k: int(synapses[k]) for k in ops}
    conv = nn.Conv2d(1, 4, 3, padding=1)
    spikes = torch.zeros(2, 1, 6, 6)
    spikes[0, 0, 0, 0] = spikes[1, 0, 3, 3] = 1
    with OpCounter(conv) as counter:
        conv(spikes)
        counter.count_step(2)
    assert counter.per_frame(dense=False)[""] == {"kind": "sop", "per_frame": (4 * 4 + 9 * 4) / 2}


def test_welch_reproduces_the_paper():
    t, p = welch(0.09, 0.035, 5, 0.091, 0.034, 5)
    assert abs(t) == pytest.approx(0.046, abs=5e-4) and p == pytest.approx(0.9646, abs=5e-4)
    assert math.isnan(welch(0.1, 0.0, 1, 0.2, 0.1, 5)[0])


def test_sign_errors_count_per_channel_and_take_zero_as_negative():
    output = np.array([[0.5, -0.2], [0.0, 0.9], [-0.3, 0.1]], np.float32)
    label = np.array([[-1, -1], [1, 1], [1, -1]], np.int8)
    spurious, missed = sign_errors(output, label)
    assert spurious.tolist() == [1, 1] and missed.tolist() == [2, 0]


MSE = {0.2: [0.3, 0.5, 0.4], 0.6: [0.10, 0.08, 0.12], "cnn": [0.11, 0.09, 0.10]}
ERRORS = {0.2: [0.08, 0.12, 0.10], 0.6: [0.025, 0.02, 0.03], "cnn": [0.05, 0.06, 0.07]}


def _runs_table() -> pd.DataFrame:
    rows = []
    for key, values in MSE.items():
        for fold, value in enumerate(values):
            snn = key != "cnn"
            rows.append({"model": "lidar-snn" if snn else "lidar-cnn", "gain": "1-alpha" if snn else "", "alpha": key if snn else np.nan, "fold": fold,
                         "test_mse": value, "spurious_rate": 0.0, "missed_rate": 0.0, "error_rate": ERRORS[key][fold],
                         "synaptic_ops_per_frame": 10.0 if snn else 1000.0, "fc2_macs_per_frame": 160.0, "elapsed_s": 1.0})
    return pd.DataFrame(rows)


def test_every_alpha_is_tested_against_the_cnn_on_mse_and_sign_errors():
    runs = _runs_table()
    tests = welch_tests(summary_table(runs))  # a table from before the per-channel columns: no crash
    assert list(tests["alpha"]) == [0.2, 0.6] and list(tests["best"]) == [False, True]
    for alpha, row in zip((0.2, 0.6), tests.itertuples()):
        assert (row.mse_t, row.mse_p) == pytest.approx(welch(np.mean(MSE[alpha]), np.std(MSE[alpha], ddof=1), 3, 0.1, 0.01, 3))
        expected = welch(np.mean(ERRORS[alpha]), np.std(ERRORS[alpha], ddof=1), 3, 0.06, 0.01, 3)
        assert (row.err_t, row.err_p) == pytest.approx(expected) and row.err_snn_std == pytest.approx(np.std(ERRORS[alpha], ddof=1))
    assert welch_table(summary_table(runs)).iloc[0]["err_p"] == pytest.approx(tests.iloc[1]["err_p"])
    table = summary_table(runs.assign(error_rate_right=runs["error_rate"] * 1.5, error_rate_left=runs["error_rate"] * 0.5))
    cnn = table[table["model"] == "lidar-cnn"].iloc[0]
    assert (cnn["error_rate_right"], cnn["error_rate_left"]) == pytest.approx((0.09, 0.03))


def test_summary_statistics_use_the_sample_std():
    table = summary_table(_runs_table())
    best = table[(table["model"] == "lidar-snn") & (table["alpha"] == 0.6)].iloc[0]
    assert best["test_mse_mean"] == pytest.approx(0.1) and best["test_mse_std"] == pytest.approx(np.std([0.10, 0.08, 0.12], ddof=1))
    assert best["ops_ratio"] == pytest.approx(100.0)
    test = welch_table(table).iloc[0]
    assert test["best_alpha"] == 0.6
    expected = welch(0.1, np.std([0.10, 0.08, 0.12], ddof=1), 3, 0.1, np.std([0.11, 0.09, 0.10], ddof=1), 3)
    assert (test["t"], test["p"]) == pytest.approx(expected)


def test_the_cnn_trains_on_its_raw_output_and_commands_the_clipped_one():
    """Past the motor range a wrong output still has a gradient; the command (and every test metric) is clipped."""
    from snnmap.training.train import _loss

    cnn = build_model("lidar-cnn", seed=0)
    output = torch.tensor([[3.0, -3.0]], requires_grad=True)
    loss = _loss(cnn, output, [], torch.tensor([[-1.0, 1.0]]), "membrane")
    loss.backward()
    assert float(loss) == 16.0 and torch.all(output.grad.abs() > 0)
    assert torch.equal(cnn.command(output.detach()), torch.tensor([[1.0, -1.0]]))
