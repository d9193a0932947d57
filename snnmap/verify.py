"""Bit-exactness: the event simulator's Trace against the integer reference, neuron by neuron."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from snnmap.reference import IntegerRun
from snnmap.sim.engine import Trace


@dataclass(frozen=True)
class Mismatch:
    """The first difference: timestep (or "final" for membranes), sample, layer, neuron index."""

    timestep: int | str
    sample: int
    layer: str
    neuron: tuple[int, ...]
    what: str
    simulator: int
    reference: int


@dataclass(frozen=True)
class Verdict:
    exact: bool
    steps: int
    batch: int
    neurons: int  # neuron-steps compared (neurons x steps x batch)
    spikes: int  # spikes emitted by the reference
    mismatch: Mismatch | None
    against: str = "reference"  # what the simulator was compared with: snnmap's integer reference or a vendor simulator

    def line(self) -> str:
        head = f"bit-exact: {'yes' if self.exact else 'no'} ({self.spikes:,} spikes and {self.neurons:,} neuron-steps compared over {self.steps} timesteps x {self.batch} samples)"
        if self.mismatch is None:
            return head
        m = self.mismatch
        where = {"spike": f"timestep {m.timestep}", "readout": f"timestep {m.timestep} readout membrane"}.get(m.what, f"final {m.what}")
        return f"{head}\nfirst mismatch: {where}, sample {m.sample}, layer {m.layer}, neuron {m.neuron}: simulator {m.simulator}, {self.against} {m.reference}"


def compare(trace: Trace, reference: IntegerRun, layers: list[str], against: str = "reference") -> Verdict:
    """Compare spikes (and readout membranes) at every step, then final membranes and CUBA
    currents; report the earliest difference (earliest timestep, then layer order, then neuron)."""
    first: Mismatch | None = None
    steps, batch = next(iter(reference.spikes.values())).shape[:2]
    for layer in layers:
        readout = layer in reference.readout
        ours, theirs = (trace.readout[layer], reference.readout[layer]) if readout else (trace.spikes[layer], reference.spikes[layer])
        differ = np.argwhere(ours != theirs)
        if differ.size and (first is None or not isinstance(first.timestep, int) or differ[0][0] < first.timestep):
            t, b, *neuron = (int(i) for i in differ[0])
            first = Mismatch(t, b, layer, tuple(neuron), "readout" if readout else "spike", int(ours[(t, b, *neuron)]), int(theirs[(t, b, *neuron)]))
    finals = [("membrane", trace.membrane, reference.membrane), ("current", trace.current, reference.current)]
    for what, ours_final, theirs_final in finals:
        for layer in layers:
            if first is not None or layer not in theirs_final:
                continue
            differ = np.argwhere(ours_final[layer] != theirs_final[layer])
            if differ.size:
                b, *neuron = (int(i) for i in differ[0])
                first = Mismatch("final", b, layer, tuple(neuron), what, int(ours_final[layer][(b, *neuron)]), int(theirs_final[layer][(b, *neuron)]))
    neurons = sum(reference.spikes[layer][0, 0].size for layer in layers) * steps * batch
    spikes = int(sum(int(reference.spikes[layer].sum()) for layer in layers))
    return Verdict(first is None, steps, batch, neurons, spikes, first, against)
