"""Bit-exactness: the event simulator's Trace against the integer reference, neuron by neuron."""

from __future__ import annotations

from dataclasses import dataclass, replace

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
    sequence: str | None = None  # the dataset sequence it is in (verified one sequence at a time), else None


@dataclass(frozen=True)
class Verdict:
    """What was compared and the first difference. A dataset verdict (``sequences`` set) sums
    per-sequence verdicts: ``steps`` is then the frames of all sequences and ``batch`` 1."""

    exact: bool
    steps: int
    batch: int
    neurons: int  # neuron-steps compared (neurons x steps x batch)
    spikes: int  # spikes emitted by the reference
    mismatch: Mismatch | None
    against: str = "reference"  # what the simulator was compared with: snnmap's integer reference or a vendor simulator
    sequences: int | None = None  # dataset sequences verified, each from zero state; None for a single run
    differing: int = 0  # of those, how many differ somewhere
    cap: int | None = None  # --frames: at most this many frames of each sequence were verified

    def line(self) -> str:
        """``bit-exact: yes|no (...)`` plus, on a mismatch, a ``first mismatch:`` line."""
        if self.sequences is None:
            over = f"{self.steps:,} timestep{'s' if self.steps != 1 else ''} x {self.batch:,} sample{'s' if self.batch != 1 else ''}"
        else:
            over = f"{self.steps:,} frames in {self.sequences:,} sequence{'s' if self.sequences != 1 else ''}"
            over += f", at most {self.cap:,} frames each" if self.cap is not None else ""
        head = f"bit-exact: {'yes' if self.exact else 'no'} ({self.spikes:,} spikes and {self.neurons:,} neuron-steps compared over {over})"
        if self.mismatch is None:
            return head
        if self.sequences is not None:
            head += f"; {self.differing:,} of {self.sequences:,} sequences differ"
        m = self.mismatch
        where = {"spike": f"timestep {m.timestep}", "readout": f"timestep {m.timestep} readout membrane"}.get(m.what, f"final {m.what}")
        place = f"sequence {m.sequence}, {where}" if m.sequence is not None else f"{where}, sample {m.sample}"
        return f"{head}\nfirst mismatch: {place}, layer {m.layer}, neuron {m.neuron}: simulator {m.simulator}, {self.against} {m.reference}"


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


def combine(verdicts: list[tuple[str, Verdict]], cap: int | None = None) -> Verdict:
    """One verdict for sequences verified one at a time (``(name, verdict)`` in dataset order):
    counts summed, the first mismatch that of the first sequence that differs, named."""
    if not verdicts:
        raise ValueError("no verdicts to combine")
    differing = [(name, v) for name, v in verdicts if not v.exact]
    first = None
    if differing:
        name, v = differing[0]
        first = replace(v.mismatch, sequence=name)
    return Verdict(not differing, sum(v.steps * v.batch for _, v in verdicts), 1, sum(v.neurons for _, v in verdicts),
                   sum(v.spikes for _, v in verdicts), first, verdicts[0][1].against, len(verdicts), len(differing), cap)
