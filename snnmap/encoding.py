"""Network inputs, shared by the reference and the simulator: validation and the integer
encoding of dense (real-valued) inputs."""

from __future__ import annotations

from collections.abc import Mapping

import numpy as np

from snnmap.compilers.qgraph import InputPort
from snnmap.errors import SnnmapError


def check_inputs(ports: Mapping[str, InputPort], inputs: Mapping[str, np.ndarray], max_events: int | None = 1) -> tuple[int, int]:
    """Check names, shapes ``[T, B, *shape]``, finiteness and spike inputs (0/1 when
    ``max_events`` is 1, else whole event counts >= 0, more than ``max_events`` being
    clipped by :func:`quantize_input`; None: any count); return (T, B)."""
    if set(inputs) != set(ports):
        raise SnnmapError(f"inputs {sorted(inputs)} do not match the network's inputs {sorted(ports)}")
    dims = set()
    for name, port in ports.items():
        value = np.asarray(inputs[name])
        if value.ndim != len(port.shape) + 2 or value.shape[2:] != port.shape:
            raise SnnmapError(f"input {name!r} has shape {list(value.shape)}; expected [T, B, {', '.join(map(str, port.shape))}]")
        if not np.all(np.isfinite(value)):
            raise SnnmapError(f"input {name!r} holds NaN or infinite values; clean the frames")
        if port.encoding == "spikes" and max_events == 1 and not np.isin(value, (0, 1)).all():
            raise SnnmapError(f"input {name!r} is a spike input but holds values other than 0 and 1")
        if port.encoding == "spikes" and ((value < 0) | (value != np.round(value))).any():
            raise SnnmapError(f"input {name!r} is a spike input but holds values that are not whole event counts >= 0")
        dims.add(value.shape[:2])
    if len(dims) != 1:
        raise SnnmapError(f"inputs disagree on [T, B]: {sorted(dims)}")
    return dims.pop()


def quantize_input(port: InputPort, value: np.ndarray, max_events: int = 1) -> np.ndarray:
    """Dense inputs as integers ``clip(round(x * 2**e), -(2**(bits-1)-1), 2**(bits-1)-1)``;
    spike inputs as event counts clipped at ``max_events`` per channel and step."""
    if port.encoding == "spikes":
        return np.minimum(np.asarray(value, np.int64), max_events)
    limit = 2 ** (port.bits - 1) - 1
    return np.clip(np.rint(np.asarray(value, np.float64) * 2.0**port.scale_exponent), -limit, limit).astype(np.int64)
