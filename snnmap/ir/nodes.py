"""IR node types: typed, frozen, one per operation; per-sample shapes (no batch axis).

Names and parameters follow NIR (https://neuroir.org) where NIR has the node:
Conv2d, SumPool2d, AvgPool2d, Flatten, Input and Output match NIR's fields; ``Linear``
carries an optional bias and so stands for both NIR ``Linear`` and ``Affine``; ``LIF``
is the discrete-time neuron of the paper rather than NIR's continuous-time one.
MaxPool2d, Concat, ReLU and Tanh have no NIR counterpart.

Per-timestep semantics, with ``x`` the node's input at step k:

- Conv2d, Linear: ``y = W * x + b`` (2-D cross-correlation as in ``torch.nn.Conv2d``).
- MaxPool2d / SumPool2d / AvgPool2d: max / sum / mean over each window (zero padding).
- Flatten: merge axes ``start_dim..end_dim`` of the per-sample shape.
- Concat: join the inputs along ``axis`` in port order.
- LIF: ``i = alpha_syn*i + x; v = alpha*v + gain*i; s = v >= v_threshold;
  v = v*(1-s) + v_reset*s``. With ``alpha_syn = 0`` (the default) ``i = x``: the paper's
  neuron; otherwise a current-based (CUBA) LIF whose synaptic current ``i`` (never reset)
  decays by ``alpha_syn`` per step, as NIR's CubaLIF. A LIF with ``currents = C > 1``
  has C synaptic currents, each with its own decay (``alpha_syn`` of shape [C]): the edges
  into port k feed current k, ``i_k = alpha_syn[k]*i_k + x_k; v = alpha*v + gain*sum_k i_k``
  (Xylo's two synapses per neuron; no NIR node has it).
- LI: the same without spikes, ``i = alpha_syn*i + x; v = alpha*v + gain*i``; its output is
  ``v`` (a readout, as NIR's LI, I and CubaLI); it may only feed an Output.
- ReLU, Tanh: elementwise (the CNN twin).

A node with several incoming edges on the same port receives their sum (NIR's fan-in).
A recurrent edge (``Edge.delay = 1``, into a LIF) adds its source's value of the previous
step (at the first step, the source on zero input: a weight layer's bias, as snnTorch's
RLeaky computes it), so a graph may have cycles as long as each passes such an edge.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field
from typing import ClassVar

import numpy as np

Shape = tuple[int, ...]


def _pair(value) -> tuple[int, int]:
    return (int(value), int(value)) if np.isscalar(value) else tuple(int(v) for v in value)


@dataclass(frozen=True, eq=False)
class Node:
    """Base class; ``__eq__`` compares array fields by value."""

    op: ClassVar[str]
    ports: ClassVar[int] = 1  # how many distinct input ports (0 for Input, -1 for variadic)

    def __eq__(self, other: object) -> bool:
        if type(self) is not type(other):
            return NotImplemented
        return all(_field_equal(getattr(self, f.name), getattr(other, f.name)) for f in dataclasses.fields(self))

    __hash__ = None  # type: ignore[assignment]

    def arrays(self) -> dict[str, np.ndarray]:
        """Array-valued fields (weights, neuron parameters)."""
        return {f.name: v for f in dataclasses.fields(self) if isinstance(v := getattr(self, f.name), np.ndarray)}

    def params(self) -> dict:
        """Scalar and tuple fields, JSON-ready."""
        out = {}
        for f in dataclasses.fields(self):
            value = getattr(self, f.name)
            if not isinstance(value, np.ndarray) and value is not None:
                out[f.name] = list(value) if isinstance(value, tuple) else value
        return out


def _field_equal(a, b) -> bool:
    if isinstance(a, np.ndarray) or isinstance(b, np.ndarray):
        return isinstance(a, np.ndarray) and isinstance(b, np.ndarray) and a.dtype == b.dtype and np.array_equal(a, b)
    return a == b


@dataclass(frozen=True, eq=False)
class Input(Node):
    op: ClassVar[str] = "Input"
    ports: ClassVar[int] = 0
    shape: Shape

    def __post_init__(self) -> None:
        object.__setattr__(self, "shape", tuple(int(s) for s in self.shape))


@dataclass(frozen=True, eq=False)
class Output(Node):
    op: ClassVar[str] = "Output"


@dataclass(frozen=True, eq=False)
class Conv2d(Node):
    """``weight`` [C_out, C_in/groups, kH, kW]; ``bias`` [C_out] or None. ``crop`` (not in NIR;
    only the fold pass sets it): the conv reads the top-left ``crop`` rows and columns of its
    input, as if the rest were not there (a folded pool's windows leave the rest out)."""

    op: ClassVar[str] = "Conv2d"
    weight: np.ndarray
    bias: np.ndarray | None = None
    stride: tuple[int, int] = (1, 1)
    padding: tuple[int, int] = (0, 0)
    dilation: tuple[int, int] = (1, 1)
    groups: int = 1
    crop: tuple[int, int] | None = None

    def __post_init__(self) -> None:
        for name in ("stride", "padding", "dilation"):
            object.__setattr__(self, name, _pair(getattr(self, name)))
        if self.crop is not None:
            object.__setattr__(self, "crop", _pair(self.crop))


@dataclass(frozen=True, eq=False)
class Linear(Node):
    """``weight`` [out, in]; ``bias`` [out] or None (NIR Affine when present)."""

    op: ClassVar[str] = "Linear"
    weight: np.ndarray
    bias: np.ndarray | None = None


@dataclass(frozen=True, eq=False)
class _Pool2d(Node):
    kernel_size: tuple[int, int]
    stride: tuple[int, int] | None = None
    padding: tuple[int, int] = (0, 0)

    def __post_init__(self) -> None:
        object.__setattr__(self, "kernel_size", _pair(self.kernel_size))
        object.__setattr__(self, "stride", self.kernel_size if self.stride is None else _pair(self.stride))
        object.__setattr__(self, "padding", _pair(self.padding))


@dataclass(frozen=True, eq=False)
class MaxPool2d(_Pool2d):
    op: ClassVar[str] = "MaxPool2d"


@dataclass(frozen=True, eq=False)
class SumPool2d(_Pool2d):
    op: ClassVar[str] = "SumPool2d"


@dataclass(frozen=True, eq=False)
class AvgPool2d(_Pool2d):
    """Mean over the window; with ``count_include_pad`` zero padding counts in the divisor."""

    op: ClassVar[str] = "AvgPool2d"
    count_include_pad: bool = True


@dataclass(frozen=True, eq=False)
class Flatten(Node):
    """Axes are per-sample: ``start_dim=0`` flattens everything (torch's ``start_dim=1``)."""

    op: ClassVar[str] = "Flatten"
    start_dim: int = 0
    end_dim: int = -1


@dataclass(frozen=True, eq=False)
class Concat(Node):
    op: ClassVar[str] = "Concat"
    ports: ClassVar[int] = -1
    axis: int = 0


@dataclass(frozen=True, eq=False)
class LIF(Node):
    """Discrete leaky integrate-and-fire; arrays are scalars or broadcast to the layer shape.

    ``gain_mode`` records how ``gain`` was derived ("1-alpha", "1" or "custom");
    ``alpha_syn`` is the synaptic current's decay (0: no current state); with ``currents``
    C > 1 it has shape [C], one decay per current, and port k feeds current k.
    """

    op: ClassVar[str] = "LIF"
    alpha: np.ndarray
    gain: np.ndarray
    v_threshold: np.ndarray
    v_reset: np.ndarray = field(default_factory=lambda: np.zeros((), np.float32))
    gain_mode: str = "custom"
    alpha_syn: np.ndarray = field(default_factory=lambda: np.zeros((), np.float32))
    currents: int = 1


@dataclass(frozen=True, eq=False)
class LI(Node):
    """Leaky integrator readout: a LIF without threshold whose output is its membrane."""

    op: ClassVar[str] = "LI"
    alpha: np.ndarray
    gain: np.ndarray
    alpha_syn: np.ndarray = field(default_factory=lambda: np.zeros((), np.float32))


@dataclass(frozen=True, eq=False)
class ReLU(Node):
    op: ClassVar[str] = "ReLU"


@dataclass(frozen=True, eq=False)
class Tanh(Node):
    op: ClassVar[str] = "Tanh"


NODE_TYPES: dict[str, type[Node]] = {
    cls.op: cls for cls in (Input, Output, Conv2d, Linear, MaxPool2d, SumPool2d, AvgPool2d, Flatten, Concat, LIF, LI, ReLU, Tanh)
}
