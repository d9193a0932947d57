import pytest
import torch
from torch import nn

from snnmap import ir
from snnmap import nn as snn
from snnmap.frontends import FrontendError, from_torch
from snnmap.models import LidarConfig, build_model


def test_paper_snn_lowers_to_the_expected_ops():
    graph = from_torch(build_model("lidar-snn", alpha=0.3, gain="1", seed=0))
    ops = [node.op for node in graph.nodes.values()]
    assert ops.count("Conv2d") == 3 and ops.count("MaxPool2d") == 3 and ops.count("Linear") == 4
    assert ops.count("LIF") == 7 and ops.count("Concat") == 1 and graph.input_names == ["lidar", "kinematics"]
    assert graph.inputs_of("cat") == [["fc1_lif"], ["fc3_lif"]]
    lif = graph.nodes["fc4_lif"]
    assert float(lif.alpha) == pytest.approx(0.3) and float(lif.gain) == 1.0 and lif.gain_mode == "1"
    assert graph.metadata == {"frontend": "torch", "model": "lidar-snn", "alpha": 0.3, "gain": "1",
                              "input_encodings": {"lidar": "spikes", "kinematics": "dense"}}


@pytest.mark.parametrize("output, tanh", [("linear", 0), ("tanh", 1)])
def test_cnn_twin_lowers_with_relu_and_its_output(output, tanh):
    graph = from_torch(build_model("lidar-cnn", LidarConfig(cnn_output=output), seed=0))
    ops = [node.op for node in graph.nodes.values()]
    assert ops.count("ReLU") == 6 and ops.count("Tanh") == tanh and "LIF" not in ops


class Functional(nn.Module):
    input_shapes = {"x": (2, 6, 6), "y": (4,)}

    def __init__(self):
        super().__init__()
        self.conv = nn.Conv2d(2, 3, 3, padding="same")
        self.drop = nn.Dropout(0.1)
        self.pool = nn.AvgPool2d(2, count_include_pad=False)
        self.fc = nn.Linear(27 + 4, 2, bias=False)
        self.lif = snn.LIF(0.5)

    def forward(self, x, y):
        h = torch.relu(self.drop(self.conv(x)))
        h = torch.flatten(self.pool(h), 1)
        return self.lif(self.fc(torch.cat((h, torch.tanh(y)), dim=-1)))


def test_functions_methods_and_pass_through_modules():
    graph = from_torch(Functional())
    assert [n.op for n in graph.nodes.values()] == ["Input", "Input", "Conv2d", "ReLU", "AvgPool2d", "Flatten", "Tanh", "Concat", "Linear", "LIF", "Output"]
    conv = graph.nodes["conv"]
    assert conv.padding == (1, 1) and graph.nodes["fc"].bias is None and graph.nodes["cat"].axis == -1
    assert graph.nodes["pool"].count_include_pad is False


class Unsupported(nn.Module):
    input_shapes = {"x": (4,)}

    def __init__(self, kind):
        super().__init__()
        self.kind = kind
        self.act = nn.Sigmoid()

    def forward(self, x):
        if self.kind == "module":
            return self.act(x)
        if self.kind == "function":
            return torch.sigmoid(x)
        if self.kind == "batch-cat":
            return torch.cat([x, x], dim=0)
        return x[:, :2]


@pytest.mark.parametrize("kind, message", [
    ("module", r"module 'act' \(Sigmoid\) is not supported; supported: LIF, Conv2d"),
    ("function", "call_function 'sigmoid'.* is not supported; supported:"),
    ("batch-cat", "batch axis"),
    ("index", r"indexing \(getitem\)"),
])
def test_unsupported_operations_are_named(kind, message):
    with pytest.raises(FrontendError, match=message) as info:
        from_torch(Unsupported(kind))
    assert "\n" not in str(info.value)


def test_missing_input_shape():
    with pytest.raises(FrontendError, match="no shape for input 'input'"):
        from_torch(nn.Sequential(nn.Linear(2, 2)))
    graph = from_torch(nn.Sequential(nn.Linear(2, 2)), {"input": (2,)})
    assert graph.shapes()["output"] == (2,)


def test_untraceable_control_flow():
    class Branchy(nn.Module):
        input_shapes = {"x": (2,)}

        def forward(self, x):
            return x if x.sum() > 0 else -x

    with pytest.raises(FrontendError, match="cannot trace"):
        from_torch(Branchy())


def test_lowering_does_not_touch_neuron_state():
    model = build_model("lidar-snn", seed=0)
    model(torch.zeros(1, 1, 59, 59), torch.zeros(1, 5))
    state = model.fc4_lif.get_state()
    from_torch(model)
    assert model.fc4_lif.get_state() is state
    assert isinstance(from_torch(model).nodes["conv1"], ir.Conv2d)
