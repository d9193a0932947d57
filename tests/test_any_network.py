"""Compile, verify and report a network that is not the paper's, with no frames of its own:
the generated inputs are sized from its declared inputs, seeded, and said so in one line."""

import re

import numpy as np
import pytest
import torch
from torch import nn

import snnmap
from snnmap import nn as snn
from snnmap.cli import main
from snnmap.frontends import from_torch
from snnmap.frontends.nir_export import write_nir
from snnmap.inputs import DENSE_MEAN, DENSE_STD, LIDAR_INPUTS, SPIKE_RATE, generated_inputs, graph_encodings

pytest.importorskip("nir")

APPLICATION_WORDS = re.compile("lidar|paper", re.IGNORECASE)
SPIKES_OF_X = "input 'x' (16,) Bernoulli spikes at rate 0.1 per step; pass --input FILE for your own frames"


class DenseSNN(nn.Module):
    """16 inputs, fully connected to 32 LIF neurons, then to 4: seeded positive weights that spike at rate 0.1."""

    input_shapes = {"x": (16,)}

    def __init__(self):
        super().__init__()
        generator = torch.Generator().manual_seed(0)
        self.fc1, self.lif1 = nn.Linear(16, 32), snn.LIF(0.9, "1")
        self.fc2, self.lif2 = nn.Linear(32, 4), snn.LIF(0.9, "1")
        with torch.no_grad():
            self.fc1.weight.copy_(torch.rand(32, 16, generator=generator) * 0.8)
            self.fc2.weight.copy_(torch.rand(4, 32, generator=generator) * 0.5)
            self.fc1.bias.zero_()
            self.fc2.bias.zero_()

    def forward(self, x):
        return self.lif2(self.fc2(self.lif1(self.fc1(x))))


class ConvIF(nn.Module):
    """A 2-channel 16x16 input, a 3x3 convolution to 4 channels, then 8 outputs: integrate-and-fire (alpha 1, gain 1)."""

    input_shapes = {"events": (2, 16, 16)}

    def __init__(self):
        super().__init__()
        generator = torch.Generator().manual_seed(1)
        self.conv, self.lif1 = nn.Conv2d(2, 4, 3, padding=1), snn.LIF(1.0, "1")
        self.flat, self.fc, self.lif2 = nn.Flatten(), nn.Linear(4 * 16 * 16, 8), snn.LIF(1.0, "1")
        with torch.no_grad():
            self.conv.weight.copy_(torch.rand(4, 2, 3, 3, generator=generator) * 0.6)
            self.fc.weight.copy_(torch.rand(8, 4 * 16 * 16, generator=generator) * 0.02)
            self.conv.bias.zero_()
            self.fc.bias.zero_()

    def forward(self, events):
        return self.lif2(self.fc(self.flat(self.lif1(self.conv(events)))))


class DenseInput(DenseSNN):
    """:class:`DenseSNN` with its input declared real-valued."""

    input_encodings = {"x": "dense"}


@pytest.fixture(scope="module")
def nir_files(tmp_path_factory):
    folder = tmp_path_factory.mktemp("nets")
    write_nir(from_torch(DenseSNN()), folder / "dense.nir")
    write_nir(from_torch(ConvIF()), folder / "conv.nir")
    return folder


def run(capsys, *args) -> tuple[int, str, str]:
    capsys.readouterr()
    code = main([str(a) for a in args])
    out, err = capsys.readouterr()
    return code, out, err


def test_a_dense_lif_network_compiles_verifies_and_reports_on_the_command_line(nir_files, tmp_path, capsys):
    out_dir = tmp_path / "out"
    code, out, err = run(capsys, "compile", nir_files / "dense.nir", "--target", "generic-core", "-o", out_dir)
    assert code == 0, err
    notes = [line for line in err.splitlines() if "generated" in line]
    assert notes == [f"snnmap: note: calibrating on 32 generated frames x 4 samples, seed 0: {SPIKES_OF_X}"], err
    assert not APPLICATION_WORDS.search(out + err), out + err
    code, out, verify_err = run(capsys, "verify", out_dir)
    assert code == 0 and out.startswith("bit-exact: yes"), out + verify_err
    notes = [line for line in verify_err.splitlines() if "generated" in line]
    assert notes == [f"snnmap: note: verifying on 32 generated frames, seed 0: {SPIKES_OF_X}"], verify_err
    code, report, report_err = run(capsys, "report", out_dir)
    assert code == 0 and "generic-core" in report and not report_err
    assert not APPLICATION_WORDS.search(out + verify_err + report), out + verify_err + report


def test_a_dense_lif_network_through_the_python_api_with_no_inputs(nir_files, tmp_path):
    compiled = snnmap.compile(from_torch(DenseSNN()), "generic-core")
    assert [(p.name, p.shape, p.encoding) for p in compiled.program.inputs] == [("x", (16,), "spikes")]
    verdict = snnmap.verify(compiled)
    assert verdict.exact, verdict.line()
    assert snnmap.report(compiled) is compiled.report
    assert snnmap.report(compiled, 8).totals["energy_pj"] > 0
    written = snnmap.compile(nir_files / "dense.nir", "generic-core", output=tmp_path / "out")
    assert snnmap.verify(tmp_path / "out").exact
    assert snnmap.report(tmp_path / "out").totals == written.report.totals


def test_a_conv_integrate_and_fire_network_from_nir(nir_files, tmp_path, capsys):
    out_dir = tmp_path / "out"
    code, out, err = run(capsys, "compile", nir_files / "conv.nir", "--target", "generic-core", "-o", out_dir)
    assert code == 0, err
    assert ("calibrating on 32 generated frames x 4 samples, seed 0: input 'events' (2, 16, 16) Bernoulli spikes at rate 0.1 per step"
            in err)
    code, verdict, verify_err = run(capsys, "verify", out_dir)
    assert code == 0 and verdict.startswith("bit-exact: yes"), verdict + verify_err
    assert not APPLICATION_WORDS.search(out + err + verdict + verify_err)
    assert snnmap.verify(out_dir).exact
    assert snnmap.report(out_dir, 4).totals["neurons"] == 4 * 16 * 16 + 8


def test_generated_inputs_are_seeded_and_have_the_stated_statistics():
    shapes, spikes, dense = {"s": (50, 20), "d": (1000,)}, {"s": "spikes", "d": "spikes"}, {"s": "spikes", "d": "dense"}
    first = generated_inputs(shapes, 100, 2, 7, dense)
    again = generated_inputs(shapes, 100, 2, 7, dense)
    assert all(np.array_equal(first[name], again[name]) for name in shapes)
    assert not np.array_equal(first["s"], generated_inputs(shapes, 100, 2, 8, dense)["s"])
    assert {name: (v.shape, v.dtype) for name, v in first.items()} == {"s": ((100, 2, 50, 20), np.float32), "d": ((100, 2, 1000), np.float32)}
    assert set(np.unique(first["s"])) == {0.0, 1.0}
    assert abs(first["s"].mean() - SPIKE_RATE) < 0.005  # 2e5 draws: the standard error of the rate is 0.0007
    assert abs(first["d"].mean() - DENSE_MEAN) < 0.02 and abs(first["d"].std() - DENSE_STD) < 0.02  # 2e5 draws: 0.002 each
    assert set(np.unique(generated_inputs(shapes, 4, 1, 7, spikes)["d"])) <= {0.0, 1.0}


def test_an_input_the_model_declares_dense_gets_normal_values(tmp_path, capsys):
    assert graph_encodings(from_torch(DenseSNN())) == {"x": "spikes"}
    assert graph_encodings(from_torch(DenseInput())) == {"x": "dense"}
    write_nir(from_torch(DenseInput()), tmp_path / "dense-input.nir")
    code, _, err = run(capsys, "compile", tmp_path / "dense-input.nir", "--target", "generic-core", "-o", tmp_path / "out")
    assert code == 0 and "input 'x' (16,) normal values (mean 0, std 1); pass --input FILE for your own frames" in err, err
    compiled = snnmap.compile(DenseInput(), "generic-core")
    assert [p.encoding for p in compiled.program.inputs] == ["dense"]
    assert snnmap.verify(compiled).exact and snnmap.verify(tmp_path / "out").exact


def test_the_paper_network_keeps_its_simulated_drives():
    from snnmap.data import sample_inputs

    lidar, kinematics = sample_inputs(2, 1, 3)
    drives = generated_inputs(LIDAR_INPUTS, 2, 1, 3, {"lidar": "spikes", "kinematics": "dense"})
    assert np.array_equal(drives["lidar"], lidar) and np.array_equal(drives["kinematics"], kinematics)


def test_a_wrong_shaped_frames_file_is_one_line_naming_what_gave_it(nir_files, tmp_path, capsys):
    frames = tmp_path / "frames.npz"
    np.savez(frames, x=np.zeros((8, 1, 15), np.float32))
    code, _, err = run(capsys, "compile", nir_files / "dense.nir", "--target", "generic-core", "--input", frames, "-o", tmp_path / "out")
    assert code == 2 and err == f"snnmap: error: {frames}: input 'x' has shape [8, 1, 15]; expected [T, B, 16] or [T, 16]\n"
    assert not (tmp_path / "out").exists()
    with pytest.raises(snnmap.SnnmapError, match=r"input 'x' has shape \[8, 1, 15\]; expected \[T, B, 16\] or \[T, 16\]$"):
        snnmap.compile(nir_files / "dense.nir", calibration=frames)
    for call, named in [(lambda: snnmap.compile(nir_files / "dense.nir", calibration=tmp_path / "none.npz"), "calibration="),
                        (lambda: snnmap.compile(nir_files / "dense.nir", calibration=0), "calibration="),
                        (lambda: snnmap.compile(nir_files / "dense.nir", evaluation=1.5), "evaluation=")]:
        with pytest.raises(snnmap.SnnmapError) as info:
            call()
        assert named in str(info.value) and "--" not in str(info.value) and "\n" not in str(info.value)


class Unsized(nn.Module):
    """16 inputs to 4 LIF neurons, with no ``input_shapes`` attribute: the caller sizes its input."""

    def __init__(self):
        super().__init__()
        self.fc, self.lif = nn.Linear(16, 4), snn.LIF(0.9, "1")
        with torch.no_grad():
            self.fc.weight.copy_(torch.rand(4, 16, generator=torch.Generator().manual_seed(2)))

    def forward(self, x):
        return self.lif(self.fc(x))


def test_compile_takes_the_input_shapes_of_a_module_that_records_none():
    with pytest.raises(snnmap.SnnmapError, match="no shape for input 'x'"):
        snnmap.compile(Unsized(), "generic-core")
    compiled = snnmap.compile(Unsized(), "generic-core", input_shapes={"x": (16,)})
    assert snnmap.verify(compiled).exact and compiled.program.inputs[0].shape == (16,)
    with pytest.raises(snnmap.SnnmapError, match="input_shapes= applies to an nn.Module"):
        snnmap.compile(from_torch(DenseSNN()), "generic-core", input_shapes={"x": (16,)})
