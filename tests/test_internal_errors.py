"""An internal error is not a user error: it shows its traceback, asks for a report, exits 70."""

import pytest

from snnmap.cli import INTERNAL_ERROR, main
from snnmap.compilers import pipeline
from snnmap.errors import InternalError, SnnmapError
from snnmap.modelfile import save_model
from snnmap.models import LidarConfig, build_model


@pytest.fixture
def tiny(tmp_path):
    path = tmp_path / "tiny.pt"
    save_model(build_model("lidar-snn", LidarConfig(channels=(2,), fc1=8, fc2=4, fc3=4), seed=0), path)
    return path


def test_a_failing_pass_is_an_internal_error_with_its_traceback(tiny, tmp_path, monkeypatch, capsys):
    def broken(*args, **kwargs):
        raise ValueError("an inconsistent placement")

    monkeypatch.setattr(pipeline, "place", broken)
    code = main(["compile", str(tiny), "--target", "generic-core", "--calibration-frames", "2", "-o", str(tmp_path / "out")])
    err = capsys.readouterr().err
    assert code == INTERNAL_ERROR == 70
    assert "Traceback (most recent call last)" in err and "PassError: pass 'place' failed after" in err and "an inconsistent placement" in err
    assert err.rstrip().splitlines()[-1].startswith("snnmap: internal error (a bug in snnmap")
    assert not (tmp_path / "out").exists()


def test_an_unexpected_exception_anywhere_is_an_internal_error(monkeypatch, capsys):
    monkeypatch.setattr("snnmap.hw_models.list_targets", lambda: 1 / 0)
    assert main(["targets"]) == INTERNAL_ERROR
    err = capsys.readouterr().err
    assert "ZeroDivisionError" in err and "please report it" in err


def test_the_two_error_kinds_are_apart():
    assert issubclass(pipeline.PassError, InternalError) and not issubclass(pipeline.PassError, SnnmapError)
    assert not issubclass(InternalError, SnnmapError)
