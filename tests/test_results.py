"""The committed sweep results regenerate their summary tables with today's code."""

import shutil
from pathlib import Path

import pytest

from snnmap.training.summary import write_summary

ROOT = Path(__file__).resolve().parents[1]
FOLDERS = sorted(p.parent for p in (ROOT / "results").glob("*/runs.csv"))
TABLES = ("summary.csv", "summary_chips.csv", "summary_claims.csv", "summary.md", "summary.json")


def test_the_repository_has_committed_results():
    assert FOLDERS, "results/*/runs.csv: the committed full-scale sweep is missing"


@pytest.mark.parametrize("folder", FOLDERS, ids=[f.name for f in FOLDERS])
def test_summarize_regenerates_the_committed_summary(folder, tmp_path):
    copy = tmp_path / folder.name
    copy.mkdir()
    shutil.copy(folder / "runs.csv", copy / "runs.csv")
    shutil.copytree(folder / "traces", copy / "traces")
    files = write_summary(copy)
    for name in TABLES:
        assert (copy / name).read_text() == (folder / name).read_text(), f"{folder / name} is stale: run snnmap summarize {folder.relative_to(ROOT)}"
    for path in files.values():
        assert (folder / path.name).is_file(), f"{folder / path.name} is missing: run snnmap summarize {folder.relative_to(ROOT)}"
