"""The paper's networks (Fig. 4, Sec. III-B): LidarSNN and its CNN twin LidarCNN.

Both take one timestep of a ``[B, 1, S, S]`` LIDAR spike image and a ``[B, 5]``
kinematics vector (x, y, vx, vy, theta) and return two motor values ``[B, 2]``:

    image -> 3 x (Conv2d -> LIF|ReLU -> MaxPool2d 2x2) -> Flatten -> FC1 -> LIF|ReLU --+
    kinematics -> FC2 -> LIF|ReLU -> FC3 -> LIF|ReLU (32) ------------------------------+-> Concat
    Concat -> FC4 -> LIF (SNN) | linear (CNN) -> 2 outputs

The SNN's output spikes s in {0, 1} are motor commands 2s - 1 (:meth:`command`); the
CNN's command is its output clipped to the motors' range [-1, 1]. Sizes the paper leaves open are fields of
:class:`LidarConfig` with the defaults documented in the README.

The CNN's output layer (``LidarConfig.cnn_output``; the paper does not say) is linear:
an MSE regression onto commands that are ~90 % "+1" per channel drives a tanh output into
saturation on some training folds, where its gradient vanishes and the CNN stays at the
label prior for good (measured: 2 of 5 folds at 90 epochs, every seed, outputs +1 on every
frame); a linear output has no such trap, and its training loss is taken before the clip
to [-1, 1], so an output past the range still has a gradient. ``"tanh"`` keeps the earlier twin, and model
files from before the field existed load as tanh.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass

import torch
from torch import Tensor, nn

from snnmap.nn import LIF, Gain, gain_value

CNN_OUTPUTS = {"linear": nn.Identity, "tanh": nn.Tanh}  # the CNN's output layer (LidarConfig.cnn_output)
MAX_LAYER_ELEMENTS = 2**28  # weights or neurons per layer: 1 GiB of float32, over 1,000 times the paper's largest layer


@dataclass(frozen=True)
class LidarConfig:
    """Layer sizes of the paper's networks; the paper fixes only the image, 5 kinematics,
    the 32-wide FC3 and the 2 outputs."""

    image_size: int = 59
    channels: tuple[int, ...] = (8, 16, 32)
    kernel_size: int = 3
    padding: int = 1
    pool: int = 2
    fc1: int = 128
    kinematics: int = 5
    fc2: int = 32
    fc3: int = 32
    outputs: int = 2
    bias: bool = True
    cnn_output: str = "linear"

    def __post_init__(self) -> None:
        object.__setattr__(self, "channels", tuple(int(c) for c in self.channels))
        positive = {f.name: getattr(self, f.name) for f in dataclasses.fields(self) if f.name not in ("padding", "bias", "channels", "cnn_output")}
        bad = [name for name, value in positive.items() if not (type(value) is int and value > 0)]
        if bad or not self.channels or min(self.channels) <= 0 or type(self.padding) is not int or self.padding < 0:
            raise ValueError(f"invalid LidarConfig: {', '.join(bad) or 'channels/padding'} must be positive integers")
        if self.cnn_output not in CNN_OUTPUTS:
            raise ValueError(f"invalid LidarConfig: cnn_output must be one of {', '.join(CNN_OUTPUTS)}, not {self.cnn_output!r}")
        if self.feature_size() <= 0:
            raise ValueError(f"image_size {self.image_size} is too small for {len(self.channels)} conv+pool stages")
        for layer, what, count in self.layer_sizes():
            if count > MAX_LAYER_ELEMENTS:
                raise ValueError(f"layer {layer} would have {count:,} {what}, over the limit of {MAX_LAYER_ELEMENTS:,} per layer")

    def feature_size(self) -> int:
        """Side length of the feature map after the last pooling stage."""
        side = self.image_size
        for _ in self.channels:
            side = (side + 2 * self.padding - self.kernel_size + 1) // self.pool
        return side

    def layer_sizes(self) -> list[tuple[str, str, int]]:
        """(layer, "weights" | "neurons", count) for every layer, from the sizes alone (nothing is allocated)."""
        sizes = [("lidar", "neurons", self.image_size**2)]
        side, channels = self.image_size, 1
        for i, out in enumerate(self.channels, start=1):
            conv = side + 2 * self.padding - self.kernel_size + 1
            sizes += [(f"conv{i}", "weights", channels * out * self.kernel_size**2), (f"conv{i}", "neurons", out * max(conv, 0) ** 2)]
            side, channels = conv // self.pool, out
        widths = (("fc1", self.flat_features(), self.fc1), ("fc2", self.kinematics, self.fc2), ("fc3", self.fc2, self.fc3),
                  ("fc4", self.fc1 + self.fc3, self.outputs))
        return sizes + [(name, "weights", inputs * outputs) for name, inputs, outputs in widths]

    def flat_features(self) -> int:
        return self.channels[-1] * self.feature_size() ** 2

    def to_dict(self) -> dict:
        return {**dataclasses.asdict(self), "channels": list(self.channels)}


class _LidarNet(nn.Module):
    """The shared topology; subclasses choose the activation after each layer."""

    kind: str

    def __init__(self, config: LidarConfig):
        super().__init__()
        self.config = config
        self.metadata: dict = {}
        c = config
        in_channels = 1
        for i, out_channels in enumerate(c.channels, start=1):
            self.add_module(f"conv{i}", nn.Conv2d(in_channels, out_channels, c.kernel_size, padding=c.padding, bias=c.bias))
            self.add_module(f"conv{i}_{self.activation_name}", self.activation(out_channels))
            self.add_module(f"pool{i}", nn.MaxPool2d(c.pool))
            in_channels = out_channels
        self.flatten = nn.Flatten()
        self.fc1 = nn.Linear(c.flat_features(), c.fc1, bias=c.bias)
        self.add_module(f"fc1_{self.activation_name}", self.activation(c.fc1))
        self.fc2 = nn.Linear(c.kinematics, c.fc2, bias=c.bias)
        self.add_module(f"fc2_{self.activation_name}", self.activation(c.fc2))
        self.fc3 = nn.Linear(c.fc2, c.fc3, bias=c.bias)
        self.add_module(f"fc3_{self.activation_name}", self.activation(c.fc3))
        self.fc4 = nn.Linear(c.fc1 + c.fc3, c.outputs, bias=c.bias)
        self.add_module(f"fc4_{self.output_name}", self.output_activation(c.outputs))

    activation_name: str
    output_name: str

    def activation(self, size: int) -> nn.Module:
        raise NotImplementedError

    def output_activation(self, size: int) -> nn.Module:
        raise NotImplementedError

    input_encodings = {"lidar": "spikes", "kinematics": "dense"}

    @property
    def input_shapes(self) -> dict[str, tuple[int, ...]]:
        """Per-sample input shapes (no batch dimension), keyed by forward argument."""
        return {"lidar": (1, self.config.image_size, self.config.image_size), "kinematics": (self.config.kinematics,)}

    def forward(self, lidar: Tensor, kinematics: Tensor) -> Tensor:
        act = self.activation_name
        x = lidar
        for i in range(1, len(self.config.channels) + 1):
            x = getattr(self, f"pool{i}")(getattr(self, f"conv{i}_{act}")(getattr(self, f"conv{i}")(x)))
        x = getattr(self, f"fc1_{act}")(self.fc1(self.flatten(x)))
        k = getattr(self, f"fc2_{act}")(self.fc2(kinematics))
        k = getattr(self, f"fc3_{act}")(self.fc3(k))
        fused = torch.cat([x, k], dim=1)
        return getattr(self, f"fc4_{self.output_name}")(self.fc4(fused))


class LidarSNN(_LidarNet):
    """The paper's spiking network; every activation is a LIF layer with the same alpha and gain."""

    kind = "lidar-snn"
    activation_name = "lif"
    output_name = "lif"

    def __init__(self, config: LidarConfig = LidarConfig(), alpha: float = 0.6, gain: Gain = "1-alpha"):
        gain_value(alpha, gain)
        self.alpha, self.gain = float(alpha), gain
        super().__init__(config)

    def activation(self, size: int) -> nn.Module:
        return LIF(self.alpha, self.gain)

    output_activation = activation

    @staticmethod
    def command(output: Tensor) -> Tensor:
        """Motor commands in {-1, +1} from output spikes in {0, 1}: 2s - 1."""
        return 2.0 * output - 1.0


class LidarCNN(_LidarNet):
    """The CNN twin: the same shapes with ReLU activations and a linear (or tanh) output."""

    kind = "lidar-cnn"
    activation_name = "relu"
    alpha = None
    gain = None

    @property
    def output_name(self) -> str:
        return self.config.cnn_output

    def activation(self, size: int) -> nn.Module:
        return nn.ReLU()

    def output_activation(self, size: int) -> nn.Module:
        return CNN_OUTPUTS[self.config.cnn_output]()

    @staticmethod
    def command(output: Tensor) -> Tensor:
        """The motor command: the output clipped to the motors' range [-1, 1] (for labels of
        +-1 this can only lower each squared error; training's loss sees the raw output)."""
        return output.clamp(-1.0, 1.0)


MODELS: dict[str, type[_LidarNet]] = {LidarSNN.kind: LidarSNN, LidarCNN.kind: LidarCNN}


def build_model(kind: str, config: LidarConfig = LidarConfig(), *, alpha: float = 0.6, gain: Gain = "1-alpha", seed: int | None = None) -> _LidarNet:
    """A freshly initialised model of ``kind``; with ``seed`` the weights are reproducible
    and the global torch RNG is left untouched."""
    if kind not in MODELS:
        raise ValueError(f"unknown model {kind!r}; choose one of {', '.join(MODELS)}")
    with torch.random.fork_rng(devices=[]):
        if seed is not None:
            torch.manual_seed(seed)
        if kind == LidarSNN.kind:
            return LidarSNN(config, alpha=alpha, gain=gain)
        return LidarCNN(config)


def scale_to_spike(model: _LidarNet, lidar: Tensor, kinematics: Tensor, rate: float = 0.1) -> dict[str, float]:
    """Rescale the weights and bias feeding each LIF layer, in forward order, so that the
    layer fires at about ``rate`` (spikes per neuron per step) on the given sequences.

    For untrained models that should still exercise every layer (tests, the demo).
    Returns the factor applied per layer. Each layer's input current is recorded once
    with the upstream layers already rescaled, then the factor is found by bisection
    on a LIF run over the scaled current (scaling W and b scales the current).
    """
    from snnmap.nn import LIF, run_sequence

    if not isinstance(model, LidarSNN):
        raise ValueError("scale_to_spike needs a LidarSNN")
    if model.gain == "1-alpha" and model.alpha == 1.0:
        raise ValueError("with gain 1-alpha at alpha = 1 the input gain is zero and no neuron can fire")
    factors = {}
    for name, layer in model.named_children():
        lif = getattr(model, f"{name}_lif", None)
        if not isinstance(layer, (nn.Conv2d, nn.Linear)) or not isinstance(lif, LIF):
            continue
        currents: list[Tensor] = []
        handle = lif.register_forward_pre_hook(lambda _m, args: currents.append(args[0].detach()))
        with torch.no_grad():
            run_sequence(model, lidar, kinematics)
        handle.remove()
        current = torch.stack(currents)
        low, high = -12.0, 12.0  # log2 of the factor
        for _ in range(20):
            mid = (low + high) / 2
            if _firing_rate(lif, current * 2.0**mid) < rate:
                low = mid
            else:
                high = mid
        factor = 2.0**high
        with torch.no_grad():
            layer.weight.mul_(factor)
            if layer.bias is not None:
                layer.bias.mul_(factor)
        factors[name] = factor
    return factors


def _firing_rate(lif: LIF, current: Tensor) -> float:
    from snnmap.nn import run_sequence

    with torch.no_grad():
        return run_sequence(lif, current).mean().item()
