"""The float interpreter (reading only the IR) against the torch modules it was traced from."""

import numpy as np
import pytest
import torch
from hypothesis import given, settings
from hypothesis import strategies as st
from torch import nn

from conftest import examples, lidar_like, spiking_snn
from snnmap import SnnmapError
from snnmap import nn as snn
from snnmap.frontends import from_torch
from snnmap.interpreter import run_graph
from snnmap.models import build_model


def torch_spikes(model, lidar, kinematics):
    """Every LIF layer's output over time from the torch module, via forward hooks."""
    recorded = {}
    hooks = [m.register_forward_hook(lambda _m, _a, out, name=name: recorded.setdefault(name, []).append(out))
             for name, m in model.named_modules() if isinstance(m, snn.LIF)]
    with torch.no_grad():
        output = snn.run_sequence(model, lidar, kinematics)
    for h in hooks:
        h.remove()
    return output.numpy(), {name: torch.stack(v).numpy() for name, v in recorded.items()}


@pytest.mark.parametrize("gain", ["1-alpha", "1"])
@pytest.mark.parametrize("alpha", [0.3, 0.6, 1.0])
def test_lidar_snn_spikes_match_torch_exactly(alpha, gain, lidar_batch):
    model = spiking_snn(alpha, gain, seed=1, inputs=lidar_batch)
    graph = from_torch(model)
    lifs = graph.of_type(type(graph.nodes["fc4_lif"]))
    for batch in (1, 4):
        lidar, kinematics = lidar_batch[0][:, :batch], lidar_batch[1][:, :batch]
        expected_out, expected = torch_spikes(model, lidar, kinematics)
        trace = run_graph(graph, {"lidar": lidar, "kinematics": kinematics}, record=lifs)
        assert lidar.shape[0] >= 20
        np.testing.assert_array_equal(trace.outputs["output"], expected_out)
        for name in lifs:
            np.testing.assert_array_equal(trace.recorded[name], expected[name], err_msg=name)
            if not (gain == "1-alpha" and alpha == 1.0):  # zero gain: nothing can fire
                assert expected[name].any(), f"{name} never spikes, the test would prove little"


def test_cnn_twin_matches_torch_exactly():
    model = build_model("lidar-cnn", seed=2)
    lidar, kinematics = lidar_like(5, 3, seed=4)
    with torch.no_grad():
        expected = snn.run_sequence(model, lidar, kinematics).numpy()
    out = run_graph(from_torch(model), {"lidar": lidar, "kinematics": kinematics}).outputs["output"]
    np.testing.assert_array_equal(out, expected)


def test_input_shape_errors():
    graph = from_torch(build_model("lidar-snn", seed=0))
    with pytest.raises(SnnmapError, match="do not match the graph's inputs"):
        run_graph(graph, {"lidar": np.zeros((2, 1, 1, 59, 59), np.float32)})
    with pytest.raises(SnnmapError, match=r"expected \[T, B, 5\]"):
        run_graph(graph, {"lidar": np.zeros((2, 1, 1, 59, 59), np.float32), "kinematics": np.zeros((2, 1, 4), np.float32)})


@settings(max_examples=examples(40), deadline=None)
@given(data=st.data(), seed=st.integers(0, 2**16), scale=st.sampled_from([1.0, 3.0, 10.0]))
def test_random_networks_match_torch_exactly(data, seed, scale):
    channels, size = data.draw(st.integers(1, 3)), data.draw(st.integers(5, 10))
    torch.manual_seed(seed)
    model = data.draw(_network(channels, size))
    with torch.no_grad():
        for p in model.parameters():
            p.mul_(scale)
    x = (torch.rand(12, 2, channels, size, size) < 0.4).float()
    with torch.no_grad():
        expected = snn.run_sequence(model, x).numpy()
    graph = from_torch(model, {"input": (channels, size, size)})
    np.testing.assert_array_equal(run_graph(graph, {"input": x}).outputs["output"], expected)


def _network(channels: int, size: int):
    @st.composite
    def build(draw):
        layers: list[nn.Module] = []
        c, s = channels, size

        def lif():
            return snn.LIF(draw(st.sampled_from([0.0, 0.25, 0.5, 0.9, 1.0])), draw(st.sampled_from(["1", "1-alpha"])), draw(st.sampled_from([0.5, 1.0])))

        for _ in range(draw(st.integers(0, 2))):
            out, kernel, stride = draw(st.integers(1, 4)), draw(st.sampled_from([1, 3])), draw(st.integers(1, 2))
            layers += [nn.Conv2d(c, out, kernel, stride=stride, padding=kernel // 2, bias=draw(st.booleans())), lif()]
            c, s = out, (s - 1) // stride + 1
            if s >= 2 and draw(st.booleans()):
                layers.append(nn.MaxPool2d(2) if draw(st.booleans()) else nn.AvgPool2d(2))
                s //= 2
        layers.append(nn.Flatten())
        features = c * s * s
        for _ in range(draw(st.integers(1, 2))):
            out = draw(st.integers(1, 6))
            layers += [nn.Linear(features, out), lif()]
            features = out
        return nn.Sequential(*layers)

    return build()
