"""PNG figures of a dataset (matplotlib's Agg canvas; no pyplot, no global backend).

* :func:`plot_spike_frames`: the first 20 spike images of a sequence as a grid, white
  spikes on black, rover heading up (like the paper's Fig. 3);
* :func:`plot_trajectories`: one panel per wall configuration with the walls, start, goal
  and every sequence's EKF track (dotted: the true track where the data has it).

Files are written atomically.
"""

from __future__ import annotations

import io
import math
import os
from pathlib import Path

from snnmap.atomic import atomic_write
from snnmap.data.arena import ARENAS
from snnmap.data.dataset import Dataset, Sequence
from snnmap.errors import SnnmapError


def _figure(width: float, height: float):
    try:
        from matplotlib.backends.backend_agg import FigureCanvasAgg
        from matplotlib.figure import Figure
    except ImportError:
        raise SnnmapError("plotting needs matplotlib; install it with `pip install matplotlib`") from None
    figure = Figure(figsize=(width, height), dpi=100)
    FigureCanvasAgg(figure)
    return figure


def _save(figure, path: str | os.PathLike) -> Path:
    buffer = io.BytesIO()
    figure.savefig(buffer, format="png")
    path = Path(path)
    atomic_write(path, lambda h: h.write(buffer.getvalue()))
    return path


def plot_spike_frames(sequence: Sequence, path: str | os.PathLike, frames: int = 20, columns: int = 5) -> Path:
    """Write the first ``frames`` spike images of ``sequence`` as a grid PNG at ``path``."""
    count = min(frames, sequence.frames)
    if count < 1:
        raise SnnmapError(f"sequence {sequence.name} has no frames to plot; pick a sequence with frames")
    rows = math.ceil(count / columns)
    figure = _figure(1.6 * columns, 1.75 * rows)
    for k in range(count):
        ax = figure.add_subplot(rows, columns, k + 1)
        ax.imshow(sequence.spikes[k], cmap="gray", vmin=0, vmax=1, interpolation="nearest")
        ax.set_title(f"frame {k}", fontsize=7)
        ax.set_xticks([])
        ax.set_yticks([])
    figure.suptitle(f"{sequence.name} ({sequence.configuration}): LIDAR spike frames, heading up", fontsize=9)
    figure.tight_layout()
    return _save(figure, path)


def plot_trajectories(dataset: Dataset, path: str | os.PathLike) -> Path:
    """Write one panel per configuration with walls and all sequences' tracks to ``path``."""
    names = sorted({s.configuration for s in dataset}, key=lambda n: (n not in ARENAS, list(ARENAS).index(n) if n in ARENAS else 0, n))
    if not names:
        raise SnnmapError("the dataset has no sequences to plot; generate or load one with sequences")
    columns = min(3, len(names))
    rows = math.ceil(len(names) / columns)
    figure = _figure(4.0 * columns, 4.0 * rows)
    for i, name in enumerate(names):
        ax = figure.add_subplot(rows, columns, i + 1)
        arena = ARENAS.get(name)
        if arena is not None:
            for ax_, ay, bx, by in arena.boundary_segments():
                ax.plot([ax_, bx], [ay, by], color="0.4", lw=1)
            for ax_, ay, bx, by in arena.wall_segments():
                ax.plot([ax_, bx], [ay, by], color="saddlebrown", lw=4, solid_capstyle="butt")
            ax.plot([], [], color="saddlebrown", lw=4, label="walls")
            ax.plot(*arena.start, "go", ms=6, label="start")
            ax.plot(*arena.goal, "r*", ms=10, label="goal")
        truth = False
        for seq in (s for s in dataset if s.configuration == name):
            (line,) = ax.plot(seq.states[:, 0], seq.states[:, 1], lw=1, label=seq.name)
            if seq.truth is not None:
                truth = True
                ax.plot(seq.truth[:, 0], seq.truth[:, 1], ":", lw=0.8, color=line.get_color())
        if truth:
            ax.plot([], [], ":", color="0.3", lw=0.8, label="true pose (dotted)")
        ax.legend(fontsize=5, loc="best", ncol=2)
        ax.set_title(name, fontsize=9)
        ax.set_aspect("equal")
        ax.set_xlabel("x (m)", fontsize=8)
        ax.set_ylabel("y (m)", fontsize=8)
        ax.tick_params(labelsize=7)
    figure.tight_layout()
    return _save(figure, path)
