"""PNG figures and the summary table."""

import numpy as np
import pytest

from snnmap.data import CONFIGURATIONS, Dataset, simulate_sequence, summarize

pytest.importorskip("matplotlib")
from snnmap.data.plots import plot_spike_frames, plot_trajectories

PNG = b"\x89PNG\r\n\x1a\n"


@pytest.fixture(scope="module")
def dataset():
    return Dataset(sequences=tuple(simulate_sequence(i, seed=2) for i in range(7)))


def test_plots_write_non_empty_pngs(dataset, tmp_path):
    frames = plot_spike_frames(dataset[0], tmp_path / "figs" / "frames.png")
    tracks = plot_trajectories(dataset, tmp_path / "tracks.png")
    for path in (frames, tracks):
        data = path.read_bytes()
        assert data.startswith(PNG) and len(data) > 5000
    assert sorted(p.name for p in (tmp_path / "figs").iterdir()) == ["frames.png"]  # no temporary left


def test_trajectories_say_what_each_line_is(dataset, tmp_path, monkeypatch):
    import snnmap.data.plots as plots

    figures = []
    save = plots._save
    monkeypatch.setattr(plots, "_save", lambda figure, path: (figures.append(figure), save(figure, path))[1])
    plot_trajectories(dataset, tmp_path / "tracks.png")
    for ax in figures[0].axes:
        labels = [t.get_text() for t in ax.get_legend().get_texts()]
        assert {"walls", "start", "goal"} <= set(labels) and any(name.startswith("seq") for name in labels), labels
        assert ax.get_xlabel() == "x (m)" and ax.get_ylabel() == "y (m)"


def test_summary_has_one_row_per_sequence(dataset):
    table = summarize(dataset)
    assert list(table.columns) == [
        "name",
        "configuration",
        "frames",
        "duration_s",
        "path_length_m",
        "forward",
        "left",
        "right",
        "reverse",
        "mean_spikes",
    ]
    assert len(table) == 7 and set(table.configuration) == set(CONFIGURATIONS)
    assert (table[["forward", "left", "right", "reverse"]].sum(axis=1) == table.frames).all()
    assert np.allclose(table.duration_s, table.frames / 10.0)
    assert (table.path_length_m.between(2.5, 6.0)).all() and (table.mean_spikes > 50).all()
