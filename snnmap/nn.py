r"""Spiking layers for training and for tracing into the IR.

The LIF neuron of the paper, per timestep :math:`k`:

.. math::

    V[k+1] = \alpha V[k] + g\,J[k], \qquad s[k] = H(V[k+1] - \theta), \qquad
    V[k+1] \leftarrow V[k+1]\,(1 - s[k])

with threshold :math:`\theta = 1`, spike when :math:`V \ge \theta`, and reset to zero.
The gain :math:`g` is ``"1-alpha"`` (as the paper writes it) or ``"1"`` (the
integrate-and-fire limit that still fires at :math:`\alpha = 1`). The backward pass
replaces :math:`H'` by the paper's Gaussian surrogate
:math:`\sigma'(x) = e^{-2x^2}/\sqrt{2\pi}`, :math:`x = V - \theta`.

Layers are stateful across timesteps: one ``forward`` call is one timestep on a batch
``[B, ...]``; :func:`run_sequence` runs a model over sequences shaped ``[T, B, ...]``.
Max pooling on spikes is :class:`torch.nn.MaxPool2d`: on values in {0, 1} it is a
logical OR and its output stays binary.
"""

from __future__ import annotations

import math
from typing import Literal, get_args

import torch
from torch import Tensor, nn

Gain = Literal["1-alpha", "1"]
GAINS: tuple[str, ...] = get_args(Gain)

MaxPool2d = nn.MaxPool2d

_INV_SQRT_2PI = 1.0 / math.sqrt(2.0 * math.pi)


def gain_value(alpha: float, gain: str) -> float:
    """The input gain g for a leak ``alpha`` and a gain mode (``"1-alpha"`` or ``"1"``)."""
    if gain not in GAINS:
        raise ValueError(f"gain must be one of {', '.join(GAINS)}, not {gain!r}")
    return 1.0 - alpha if gain == "1-alpha" else 1.0


class GaussianSpike(torch.autograd.Function):
    """Heaviside step ``x >= 0`` forward; Gaussian surrogate ``exp(-2x^2)/sqrt(2*pi)`` backward."""

    @staticmethod
    def forward(ctx, x: Tensor) -> Tensor:
        ctx.save_for_backward(x)
        return (x >= 0).to(x.dtype)

    @staticmethod
    def backward(ctx, grad_output: Tensor) -> Tensor:
        (x,) = ctx.saved_tensors
        return grad_output * torch.exp(-2.0 * x * x) * _INV_SQRT_2PI


spike = GaussianSpike.apply


class LIF(nn.Module):
    """Leaky integrate-and-fire neurons with explicit state; one call is one timestep.

    ``alpha`` in [0, 1] is the membrane decay, ``gain`` the input gain mode. The state
    (the membrane ``V``, shaped like the input current) starts at zero after
    :meth:`reset_state` and is created lazily on the first step. After each step
    ``membrane`` holds that step's membrane before the reset (what was compared with the
    threshold), for losses on the membrane.
    """

    def __init__(self, alpha: float, gain: Gain = "1-alpha", threshold: float = 1.0):
        super().__init__()
        if not 0.0 <= alpha <= 1.0:
            raise ValueError(f"alpha must lie in [0, 1], not {alpha}")
        if threshold <= 0:
            raise ValueError(f"threshold must be positive, not {threshold}")
        self.gain_mode: Gain = gain
        self.register_buffer("alpha", torch.tensor(alpha), persistent=False)
        self.register_buffer("gain", torch.tensor(gain_value(alpha, gain)), persistent=False)
        self.register_buffer("threshold", torch.tensor(float(threshold)), persistent=False)
        self.v: Tensor | None = None
        self.membrane: Tensor | None = None

    def forward(self, current: Tensor) -> Tensor:
        v = torch.zeros_like(current) if self.v is None else self.v
        v = self.alpha * v + self.gain * current
        spikes = spike(v - self.threshold)
        self.membrane = v
        self.v = v * (1.0 - spikes.detach())
        return spikes

    def reset_state(self) -> None:
        self.v = self.membrane = None

    def get_state(self) -> Tensor | None:
        return self.v

    def set_state(self, v: Tensor | None) -> None:
        self.v = v

    def extra_repr(self) -> str:
        return f"alpha={self.alpha.item():.4g}, gain={self.gain_mode!r}, threshold={self.threshold.item():.4g}"


def reset_state(model: nn.Module) -> None:
    """Reset every LIF layer inside ``model`` to zero membrane."""
    for module in model.modules():
        if isinstance(module, LIF):
            module.reset_state()


def run_sequence(model: nn.Module, *sequences: Tensor) -> Tensor | tuple[Tensor, ...]:
    """Reset ``model``, step it over inputs shaped ``[T, B, ...]`` and stack the outputs on T."""
    lengths = {seq.shape[0] for seq in sequences}
    if len(lengths) != 1:
        raise ValueError(f"all sequences must have the same length T, got {sorted(lengths)}")
    reset_state(model)
    steps = [model(*(seq[t] for seq in sequences)) for t in range(lengths.pop())]
    if isinstance(steps[0], tuple):
        return tuple(torch.stack(parts) for parts in zip(*steps))
    return torch.stack(steps)
