import dataclasses

import pytest
import torch

from snnmap.models import LidarCNN, LidarConfig, LidarSNN, build_model
from snnmap.nn import LIF, run_sequence


def test_default_architecture_shapes():
    config = LidarConfig()
    assert config.feature_size() == 7 and config.flat_features() == 32 * 7 * 7
    model = build_model("lidar-snn", seed=0)
    assert model.fc1.in_features == 1568 and model.fc4.in_features == 128 + 32
    assert sum(isinstance(m, LIF) for m in model.modules()) == 7


@pytest.mark.parametrize("kind", ["lidar-snn", "lidar-cnn"])
def test_forward_over_a_sequence(kind):
    model = build_model(kind, seed=1)
    lidar = (torch.rand(6, 3, 1, 59, 59) < 0.05).float()
    out = run_sequence(model, lidar, torch.randn(6, 3, 5))
    assert out.shape == (6, 3, 2)
    if kind == "lidar-snn":
        assert set(out.unique().tolist()) <= {0.0, 1.0}
        assert set(LidarSNN.command(out).unique().tolist()) <= {-1.0, 1.0}
    else:
        assert torch.equal(LidarCNN.command(out), out.clamp(-1, 1)) and isinstance(model.fc4_linear, torch.nn.Identity)


def test_the_cnn_output_is_linear_or_tanh():
    lidar, kinematics = (torch.rand(4, 1, 59, 59) < 0.05).float(), 100 * torch.randn(4, 5)
    linear = build_model("lidar-cnn", seed=1)
    tanh = build_model("lidar-cnn", LidarConfig(cnn_output="tanh"), seed=1)
    assert torch.allclose(tanh(lidar, kinematics), torch.tanh(linear(lidar, kinematics)))
    assert torch.equal(LidarCNN.command(torch.tensor([-3.0, -0.5, 0.25, 2.0])), torch.tensor([-1.0, -0.5, 0.25, 1.0]))
    with pytest.raises(ValueError, match="cnn_output"):
        LidarConfig(cnn_output="sigmoid")


def test_configurable_sizes():
    config = LidarConfig(image_size=33, channels=(4, 8), kernel_size=5, padding=2, fc1=64, fc2=16)
    model = build_model("lidar-snn", config, seed=0)
    out = run_sequence(model, torch.zeros(2, 1, 1, 33, 33), torch.zeros(2, 1, 5))
    assert out.shape == (2, 1, 2) and model.fc1.in_features == 8 * config.feature_size() ** 2


def test_seeded_init_is_reproducible_and_leaves_global_rng_alone():
    torch.manual_seed(123)
    before = torch.rand(1)
    torch.manual_seed(123)
    a = build_model("lidar-snn", seed=7)
    after = torch.rand(1)
    b = build_model("lidar-snn", seed=7)
    assert before == after
    assert all(torch.equal(x, y) for x, y in zip(a.state_dict().values(), b.state_dict().values()))
    assert not torch.equal(build_model("lidar-snn", seed=8).conv1.weight, a.conv1.weight)


@pytest.mark.parametrize("change", [{"image_size": 4}, {"fc1": 0}, {"channels": ()}, {"padding": -1}])
def test_invalid_config(change):
    with pytest.raises(ValueError):
        dataclasses.replace(LidarConfig(), **change)


def test_unknown_model_kind():
    with pytest.raises(ValueError, match="lidar-snn"):
        build_model("resnet")
