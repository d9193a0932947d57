"""Checksums over both halves of every bundle in a compiled folder, and the warning for a silent network."""

import json
import shutil
from pathlib import Path

import pytest

from snnmap.cli import main
from snnmap.compilers.program import load_program
from snnmap.compilers.qgraph import load_qgraph
from snnmap.errors import SnnmapError
from snnmap.ir.serialize import load_graph
from snnmap.modelfile import save_model
from snnmap.models import LidarConfig, build_model

pytestmark = pytest.mark.usefixtures("one_torch_thread")

LOADERS = {"program": lambda d: load_program(d), "qgraph": lambda d: load_qgraph(d / "qgraph"), "graph": lambda d: load_graph(d / "graph")}
CHECKSUMS = ("json_sha256", "npz_sha256")


@pytest.fixture(scope="module")
def compiled(tmp_path_factory) -> Path:
    root = tmp_path_factory.mktemp("integrity")
    save_model(build_model("lidar-snn", LidarConfig(channels=(2,), fc1=8, fc2=4, fc3=4), seed=0), root / "tiny.pt")
    assert main(["compile", str(root / "tiny.pt"), "--target", "generic-core", "--calibration-frames", "2", "-o", str(root / "out")]) == 0
    return root / "out"


def _same_content(original: dict, text: str) -> bool:
    """Whether ``text`` parses to ``original``'s values (a flip that renames a checksum key or
    changes only the case of an exponent loses nothing)."""
    try:
        parsed = json.loads(text)
    except (ValueError, UnicodeDecodeError):
        return False
    if not isinstance(parsed, dict) or len(parsed) != len(original) or parsed.get("npz_sha256") != original["npz_sha256"]:
        return False
    renamed = set(parsed) - set(original)  # at most json_sha256 under another name, which leaves it unchecked, as an older file
    strip = lambda d: {k: v for k, v in d.items() if k not in CHECKSUMS and k not in renamed}  # noqa: E731
    keys_ok = not renamed or (len(renamed) == 1 and "json_sha256" not in parsed)
    return keys_ok and strip(parsed) == strip(original)


@pytest.mark.parametrize("bundle", LOADERS)
def test_a_flipped_bit_in_either_half_of_a_bundle_is_refused(compiled, tmp_path, bundle):
    load = LOADERS[bundle]
    load(compiled)
    for suffix, stride in ((".json", 7), (".npz", 89)):
        name = f"{bundle}{suffix}"
        original = (compiled / name).read_bytes()
        document = json.loads((compiled / f"{bundle}.json").read_text())
        assert "json_sha256" in document
        copy = tmp_path / f"{bundle}{suffix}-flips"
        shutil.copytree(compiled, copy)
        refused = 0
        for offset in range(0, len(original), stride):
            flipped = bytearray(original)
            flipped[offset] ^= 0x08
            (copy / name).write_bytes(bytes(flipped))
            if suffix == ".json" and _same_content(document, flipped.decode("latin-1")):
                continue
            with pytest.raises(SnnmapError) as info:
                load(copy)
            assert "\n" not in str(info.value), (name, offset)
            refused += 1
        assert refused > 0.9 * len(range(0, len(original), stride)), name


@pytest.mark.parametrize("bundle", LOADERS)
def test_a_current_document_without_its_own_checksum_is_refused(compiled, tmp_path, bundle):
    shutil.copytree(compiled, tmp_path / "c")
    path = tmp_path / "c" / f"{bundle}.json"
    document = json.loads(path.read_text())
    del document["json_sha256"]
    path.write_text(json.dumps(document))
    with pytest.raises(SnnmapError, match="its content has no checksum"):
        LOADERS[bundle](tmp_path / "c")


@pytest.mark.parametrize("edit", [
    pytest.param(lambda d: d["populations"][1].update(decay=d["populations"][1]["decay"] + 1), id="decay"),
    pytest.param(lambda d: d["target"]["energy"].update(synaptic_op_pj=1.0), id="synaptic_op_pj"),
])
def test_an_edited_program_json_is_an_error_not_a_mismatch(compiled, tmp_path, capsys, edit):
    shutil.copytree(compiled, tmp_path / "c")
    path = tmp_path / "c" / "program.json"
    document = json.loads(path.read_text())
    edit(document)
    path.write_text(json.dumps(document, indent=1))
    assert main(["verify", str(tmp_path / "c"), "--frames", "2"]) == 2
    err = capsys.readouterr().err
    assert err.startswith("snnmap: error: ") and "program.json: its content does not match its checksum" in err and err.count("\n") == 1 and "snnmap compile" in err


OLDER_VERSIONS = {"program": 2, "qgraph": 1, "graph": 1}  # the last versions written before json_sha256


def test_an_older_document_without_its_own_checksum_loads_unchecked(compiled, tmp_path):
    """Folders from before json_sha256 (program.json versions 1 and 2 both exist without it) still load."""
    shutil.copytree(compiled, tmp_path / "c")
    for bundle in LOADERS:
        path = tmp_path / "c" / f"{bundle}.json"
        document = json.loads(path.read_text())
        del document["json_sha256"]
        document["version"] = OLDER_VERSIONS[bundle]
        path.write_text(json.dumps(document))
    program = load_program(tmp_path / "c")
    assert program.neurons == load_program(compiled).neurons
    load_qgraph(tmp_path / "c" / "qgraph")
    load_graph(tmp_path / "c" / "graph")


def test_a_silent_network_is_a_loud_warning_and_heads_quantization_md(tmp_path):
    """An untrained lidar-snn fires only in its input layers: the compile succeeds, but says so."""
    from test_cli import snnmap_cli

    assert snnmap_cli("new", "lidar-snn", "-o", tmp_path / "model.pt").returncode == 0
    result = snnmap_cli("compile", tmp_path / "model.pt", "--target", "generic-core", "--calibration-frames", "8", "-o", tmp_path / "out")
    assert result.returncode == 0, result.stderr
    warnings = [line for line in result.stderr.splitlines() if line.startswith("snnmap: warning: ")]
    silent = [line for line in warnings if "silent" in line]
    assert len(silent) == 1 and "its output fc4_lif never fires" in silent[0] and "fc1_lif, fc4_lif" in silent[0], result.stderr
    assert "Traceback" not in result.stderr
    lines = (tmp_path / "out" / "quantization.md").read_text().splitlines()
    assert lines[0].startswith("# ") and lines[2].startswith("> **Warning:** the network is (nearly) silent") and "fc4_lif" in lines[2]
    table = __import__("pandas").read_csv(tmp_path / "out" / "quantization.csv")
    assert table.set_index("population").loc["fc4_lif", "silent"] and not table.set_index("population").loc["conv1_lif", "silent"]


def test_a_network_that_fires_gets_no_silence_warning(tmp_path, capsys):
    from conftest import spiking_snn

    save_model(spiking_snn(gain="1"), tmp_path / "model.pt")
    assert main(["compile", str(tmp_path / "model.pt"), "--target", "generic-core", "--calibration-frames", "8", "-o", str(tmp_path / "out")]) == 0
    assert "silent" not in capsys.readouterr().err
    text = (tmp_path / "out" / "quantization.md").read_text()
    assert "Warning" not in text and "| silent" in text
