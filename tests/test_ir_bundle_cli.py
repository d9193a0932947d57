"""snnmap's own IR bundle as a model file: written by ``export -o NAME.json``, read by every command."""

import json

import pytest

from snnmap.cli import main
from snnmap.modelfile import save_model
from snnmap.models import LidarConfig, build_model

pytestmark = pytest.mark.usefixtures("one_torch_thread")


@pytest.fixture(scope="module")
def files(tmp_path_factory):
    root = tmp_path_factory.mktemp("bundle")
    save_model(build_model("lidar-snn", LidarConfig(channels=(2,), fc1=8, fc2=4, fc3=4), seed=0), root / "tiny.pt")
    assert main(["export", str(root / "tiny.pt"), "-o", str(root / "tiny.json")]) == 0
    return root


def test_export_writes_the_bundle_pair_and_every_command_reads_it(files, capsys):
    assert {p.name for p in files.iterdir()} >= {"tiny.json", "tiny.npz"}
    assert json.loads((files / "tiny.json").read_text())["format"] == "snnmap-graph"
    assert main(["inspect", str(files / "tiny.json")]) == 0
    from_pt, from_json = files / "from-pt", files / "from-json"
    for model, out in ((files / "tiny.pt", from_pt), (files / "tiny.json", from_json)):
        assert main(["compile", str(model), "--target", "generic-core", "--calibration-frames", "3", "-o", str(out)]) == 0
    assert main(["verify", str(from_json), "--frames", "3"]) == 0
    assert "bit-exact: yes" in capsys.readouterr().out
    totals = [json.loads((out / "report.json").read_text())["totals"] for out in (from_pt, from_json)]
    assert totals[0] == totals[1]
    assert main(["export", str(files / "tiny.json"), "-o", str(files / "again.nir")]) == 0
    assert main(["export", str(files / "tiny.json"), "-o", str(files / "tiny.json")]) == 0  # its own kind of file: replaced


def test_a_bundle_is_checked_on_load_and_a_foreign_json_is_not_replaced(files, tmp_path, capsys):
    document = json.loads((files / "tiny.json").read_text())
    document["nodes"][1]["params"]["alpha"] = 0.5 if "alpha" in document["nodes"][1]["params"] else None
    (tmp_path / "edited.json").write_text(json.dumps(document))
    (tmp_path / "edited.npz").write_bytes((files / "tiny.npz").read_bytes())
    assert main(["inspect", str(tmp_path / "edited.json")]) == 2
    assert "does not match its checksum" in capsys.readouterr().err
    (tmp_path / "settings.json").write_text('{"theme": "dark"}')
    assert main(["export", str(files / "tiny.pt"), "-o", str(tmp_path / "settings.json")]) == 2
    assert "settings.json exists and is not a snnmap IR bundle" in capsys.readouterr().err
    assert (tmp_path / "settings.json").read_text() == '{"theme": "dark"}'
