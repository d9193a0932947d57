import math

import pytest
import torch
from torch import nn

from snnmap import nn as snn


def test_lif_follows_the_paper_update_with_reset_to_zero():
    lif = snn.LIF(alpha=0.5, gain="1-alpha")
    currents = [torch.tensor([1.2]), torch.tensor([1.2]), torch.tensor([0.0]), torch.tensor([4.0])]
    spikes, membranes = [], []
    for j in currents:
        spikes.append(lif(j).item())
        membranes.append(lif.get_state().item())
    # V: 0.6 -> 0.9 -> 0.45 -> 0.225 + 2.0 = 2.225 >= 1 fires, resets to 0
    assert spikes == [0.0, 0.0, 0.0, 1.0]
    assert membranes == pytest.approx([0.6, 0.9, 0.45, 0.0])


def test_membrane_is_the_pre_reset_potential():
    lif = snn.LIF(alpha=0.5, gain="1")
    lif(torch.tensor([0.6, 1.5]))
    assert lif.membrane.tolist() == pytest.approx([0.6, 1.5]) and lif.get_state().tolist() == pytest.approx([0.6, 0.0])
    lif(torch.tensor([0.8, 0.2]))
    assert lif.membrane.tolist() == pytest.approx([1.1, 0.2])
    lif.reset_state()
    assert lif.membrane is None and lif.get_state() is None


def test_threshold_is_inclusive():
    lif = snn.LIF(alpha=0.0, gain="1")
    assert lif(torch.tensor([1.0, 0.999])).tolist() == [1.0, 0.0]


@pytest.mark.parametrize("alpha, gain, expected", [(0.3, "1-alpha", 0.7), (0.3, "1", 1.0), (1.0, "1-alpha", 0.0)])
def test_gain_modes(alpha, gain, expected):
    assert snn.gain_value(alpha, gain) == pytest.approx(expected)
    assert snn.LIF(alpha, gain).gain.item() == pytest.approx(expected)


def test_integrate_and_fire_with_paper_gain_never_fires():
    lif = snn.LIF(alpha=1.0, gain="1-alpha")
    out = snn.run_sequence(lif, torch.full((50, 3), 100.0))
    assert out.sum() == 0


def test_state_reset_get_set():
    lif = snn.LIF(alpha=0.9, gain="1")
    lif(torch.tensor([0.5]))
    saved = lif.get_state().clone()
    lif(torch.tensor([0.1]))
    lif.set_state(saved)
    assert lif(torch.tensor([0.0])).item() == 0 and lif.get_state().item() == pytest.approx(0.45)
    lif.reset_state()
    assert lif.get_state() is None


def test_surrogate_gradient_is_the_papers_gaussian():
    v = torch.tensor([0.2, 1.0, 1.7], requires_grad=True)
    snn.spike(v - 1.0).sum().backward()
    expected = torch.exp(-2 * (v.detach() - 1.0) ** 2) / math.sqrt(2 * math.pi)
    torch.testing.assert_close(v.grad, expected)


def test_bptt_through_conv_linear_and_pooling():
    model = nn.Sequential(nn.Conv2d(1, 4, 3, padding=1), snn.LIF(0.6), snn.MaxPool2d(2), nn.Flatten(), nn.Linear(64, 3), snn.LIF(0.6, "1"))
    x = (torch.rand(10, 2, 1, 8, 8) < 0.3).float()
    out = snn.run_sequence(model, x)
    assert out.shape == (10, 2, 3)
    assert set(out.unique().tolist()) <= {0.0, 1.0}
    (out.sum() + 0 * sum(p.sum() for p in model.parameters())).backward()
    assert model[0].weight.grad is not None and model[0].weight.grad.abs().sum() > 0


def test_max_pool_on_spikes_is_or_and_stays_binary():
    spikes = (torch.rand(3, 4, 6, 6) < 0.2).float()
    pooled = snn.MaxPool2d(2)(spikes)
    windows = spikes.unfold(2, 2, 2).unfold(3, 2, 2).amax(dim=(-1, -2))
    assert torch.equal(pooled, windows) and set(pooled.unique().tolist()) <= {0.0, 1.0}


def test_run_sequence_resets_state_between_runs():
    lif = snn.LIF(0.9, "1")
    x = torch.full((5, 1), 0.4)
    assert torch.equal(snn.run_sequence(lif, x), snn.run_sequence(lif, x))


@pytest.mark.parametrize("kwargs, message", [({"alpha": 1.5}, "alpha"), ({"alpha": 0.5, "gain": "2"}, "gain"), ({"alpha": 0.5, "threshold": 0}, "threshold")])
def test_invalid_lif_parameters(kwargs, message):
    with pytest.raises(ValueError, match=message):
        snn.LIF(**kwargs)


def test_run_sequence_rejects_unequal_lengths():
    with pytest.raises(ValueError, match="same length"):
        snn.run_sequence(nn.Identity(), torch.zeros(3, 1), torch.zeros(4, 1))
