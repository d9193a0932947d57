"""snnmap's public Python API: compile, verify, report, and helpers for regression tests.

Everything here is re-exported by ``import snnmap`` (imported on first use, so that
``import snnmap`` stays light) and is the stable surface: names and keyword arguments are
only ever added. The command line is a thin layer over the same calls.

* :func:`compile` lowers a model (an ``nn.Module``, a float IR :class:`~snnmap.ir.Graph`, or
  a ``.pt`` / ``.nir`` path) onto a target, calibrated on ``calibration``, and returns a
  :class:`CompiledModel` (written to ``output`` as ``snnmap compile -o`` writes it, when given).
* :func:`verify` runs a compiled model on the event simulator and on the PyTorch integer
  reference (or XyloSim) and returns a :class:`~snnmap.comparison.Verdict`.
* :func:`report` is the cost report (:class:`~snnmap.reports.cost.CostReport`) of a compiled
  model: the stored one, or a fresh one on ``inputs``.
* :func:`assert_bit_exact`, :func:`diff_reports` and :func:`assert_report_matches` are for a
  user's own tests: fail with the first mismatching neuron, or with a readable table of the
  report totals that moved past their tolerances.

Inputs (``calibration`` and ``inputs``) are any of: ``None`` (32 seeded generated frames),
an ``int`` N (N generated frames), a mapping ``{input name: array [T, B, ...] or [T, ...]}``,
a frames ``.npz`` path, or a dataset folder (compile: its sequences cut to one length;
verify: every frame of every sequence, one at a time). Generated frames are sized from the
network's inputs (:func:`snnmap.inputs.generated_inputs`): Bernoulli spikes at rate 0.1 per
step on a spike input, standard normal values on a dense one (an input is dense where the
model declares it so, else spikes), and the simulated LIDAR drives for a network with the
LidarSNN's two inputs. Error messages name the argument (``calibration=``, ``inputs=``).
"""

from __future__ import annotations

import math
import os
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any, Union

import numpy as np

from snnmap.errors import SnnmapError

if TYPE_CHECKING:  # imported for the annotations only: torch and pandas load on first use
    import pandas as pd
    from torch import nn

    from snnmap.compilers.program import Program
    from snnmap.compilers.qgraph import QGraph
    from snnmap.ir.graph import Graph
    from snnmap.reports.cost import CostReport
    from snnmap.comparison import Verdict

Inputs = Union[None, int, Mapping[str, "np.ndarray"], str, "os.PathLike[str]"]
ReportLike = Union["CompiledModel", "CostReport", Mapping[str, Any], str, "os.PathLike[str]"]

DEFAULT_TARGET = "generic-core"


@dataclass(frozen=True, eq=False)
class CompiledModel:
    """A model compiled for one target: the :class:`~snnmap.compilers.program.Program` the chip
    runs, the integer network the reference runs (``qgraph``), the cost report on the
    evaluation frames, the float-versus-quantized table, and ``outdir`` when it was written."""

    program: Program
    qgraph: QGraph
    report: CostReport
    quantization: pd.DataFrame
    outdir: Path | None = None

    @property
    def target(self) -> str:
        """The target's name."""
        return self.program.target.name


def _is_module(value: Any) -> bool:
    from torch import nn

    return isinstance(value, nn.Module)


def _graph(model_or_path: Any, trust_pickle: bool = False, input_shapes: Mapping[str, tuple[int, ...]] | None = None) -> Graph:
    from snnmap.ir.graph import Graph

    if input_shapes is not None and not _is_module(model_or_path):
        raise SnnmapError("input_shapes= applies to an nn.Module, whose forward arguments it sizes; a graph or model file "
                          "records its own input shapes, so drop input_shapes=")
    if isinstance(model_or_path, Graph):
        return model_or_path
    if isinstance(model_or_path, (str, os.PathLike)):
        from snnmap.frontends import load_graph

        return load_graph(model_or_path, trust_pickle=trust_pickle)
    from torch import nn

    if isinstance(model_or_path, nn.Module):
        from snnmap.frontends import from_torch

        return from_torch(model_or_path, input_shapes)
    raise SnnmapError(f"compile takes an nn.Module, a snnmap Graph or a model file path (.pt or .nir), not {type(model_or_path).__name__}")


def _inputs(spec: Inputs, shapes: Mapping[str, tuple[int, ...]], encodings: Mapping[str, str], batch: int, seed: int,
            what: str) -> dict[str, np.ndarray]:
    """Resolve one of the input forms of the module doc to ``{name: [T, B, ...] float32}``;
    ``encodings`` ("spikes" or "dense" per input) shape generated frames, ``what`` is the
    argument's name in the messages."""
    from snnmap.inputs import DEFAULT_FRAMES, checked_arrays, generated_inputs, read_inputs

    if spec is None:
        return generated_inputs(shapes, DEFAULT_FRAMES, batch, seed, encodings)
    if isinstance(spec, bool) or (isinstance(spec, int) and spec < 1):
        raise SnnmapError(f"{what}= as a frame count must be a positive integer, not {spec!r}")
    if isinstance(spec, int):
        return generated_inputs(shapes, spec, batch, seed, encodings)
    if isinstance(spec, (str, os.PathLike)):
        return read_inputs(spec, shapes, path_flag=f"{what}=")
    if isinstance(spec, Mapping):
        return checked_arrays(spec, shapes, what)
    raise SnnmapError(f"{what}= must be None, a frame count, a mapping of arrays, a frames .npz or a dataset folder, not {type(spec).__name__}")


def compile(model_or_path: nn.Module | Graph | str | os.PathLike[str], target: str | os.PathLike[str] = DEFAULT_TARGET,
            calibration: Inputs = None, *, evaluation: Inputs = None, output: str | os.PathLike[str] | None = None,
            seed: int = 0, trust_pickle: bool = False, progress: bool = False, objective: str = "energy",
            input_shapes: Mapping[str, tuple[int, ...]] | None = None) -> CompiledModel:
    """Compile ``model_or_path`` for ``target`` (a built-in name or a ``.toml`` file), partitioned
    for ``objective`` ("energy", "cores" or "latency", as ``snnmap compile --objective``).
    ``input_shapes`` sizes an ``nn.Module``'s forward arguments, ``{name: per-sample shape}``
    (default: the module's ``input_shapes`` attribute).

    Calibrates the quantizer on ``calibration`` (default: 32 generated frames x 4 samples,
    sized from the model's inputs as the module doc says) and builds the cost report on
    ``evaluation`` (default: the calibration frames when they were given, else 32 other
    generated frames, seed + 1). With ``output``, writes the folder ``snnmap compile
    -o`` writes (``verify`` and ``report`` take it). Bad input is a one-line
    :class:`~snnmap.errors.SnnmapError` (a target that cannot take the model says why)."""
    from snnmap.compilers.pipeline import compile_graph
    from snnmap.hw_models import load_target
    from snnmap.inputs import graph_encodings
    from snnmap.reports.cost import cost_report
    from snnmap.sim import simulate

    graph = _graph(model_or_path, trust_pickle, input_shapes)
    shapes = {name: graph.nodes[name].shape for name in graph.input_names}
    encodings = graph_encodings(graph)
    frames = _inputs(calibration, shapes, encodings, 4, seed, "calibration")
    shown = _inputs(evaluation, shapes, encodings, 1, seed + 1, "evaluation") if evaluation is not None or calibration is None else frames
    if output is not None:
        from snnmap.compilers.program import load_program
        from snnmap.compilers.qgraph import load_qgraph
        from snnmap.outputs import compile_to_dir

        report = compile_to_dir(graph, str(target), frames, shown, output, seed=seed, progress=progress, objective=objective)
        import pandas as pd

        outdir = Path(output)
        return CompiledModel(load_program(outdir), load_qgraph(outdir / "qgraph"), report, pd.read_csv(outdir / "quantization.csv"), outdir)
    compiled = compile_graph(graph, load_target(target), frames, seed=seed, progress=progress, objective=objective)
    report = cost_report(compiled.program, simulate(compiled.program, shown), inputs=shown)
    return CompiledModel(compiled.program, compiled.qgraph, report, compiled.quantization, None)


def _compiled(compiled_or_dir: CompiledModel | str | os.PathLike[str]) -> tuple[Program, QGraph, Path | None]:
    if isinstance(compiled_or_dir, CompiledModel):
        return compiled_or_dir.program, compiled_or_dir.qgraph, compiled_or_dir.outdir
    from snnmap.compilers.program import load_program
    from snnmap.compilers.qgraph import load_qgraph
    from snnmap.outputs import _existing

    outdir = _existing(compiled_or_dir)
    return load_program(outdir), load_qgraph(outdir / "qgraph"), outdir


def verify(compiled_or_dir: CompiledModel | str | os.PathLike[str], inputs: Inputs = None, *, against: str = "reference",
           seed: int = 0, workers: int | None = None, progress: bool = False) -> Verdict:
    """Run the compiled model on the event simulator and on ``against`` (``"reference"``: the
    PyTorch integer reference; else a simulator the compiled target offers, ``"xylosim"`` (SynSense's
    XyloSim) for xylo-audio2, ``"sinabs"`` (sinabs' model of Speck) for speck; another name is a
    one-line SnnmapError listing the target's) on ``inputs`` (default 32 generated frames, sized from the program's inputs as the
    module doc says) and compare every spike, readout and final state. A dataset folder is
    verified one sequence at a time from zero state on ``workers`` processes (a compiled
    folder is needed for that). ``verdict.exact`` says whether they agree; ``verdict.line()``
    says what was compared and the first difference."""
    from snnmap.outputs import expected_run
    from snnmap.sim import simulate
    from snnmap.comparison import compare

    program, qgraph, outdir = _compiled(compiled_or_dir)
    run = expected_run(against, program.target)
    if isinstance(inputs, (str, os.PathLike)) and Path(inputs).is_dir():
        if outdir is None:
            raise SnnmapError("verifying a dataset folder needs a compiled folder; compile with output=OUTDIR and pass that")
        from snnmap.verify_dataset import verify_dataset

        return verify_dataset(outdir, inputs, against=against, workers=workers, progress=progress)
    frames = _inputs(inputs, {p.name: tuple(p.shape) for p in program.inputs}, {p.name: p.encoding for p in program.inputs}, 1, seed, "inputs")
    return compare(simulate(program, frames), run(qgraph, frames), [p.name for p in program.populations], against)


def report(compiled_or_dir: CompiledModel | str | os.PathLike[str], inputs: Inputs = None, *, seed: int = 0) -> CostReport:
    """The cost report of a compiled model: without ``inputs`` the stored one (the compile's, or
    a folder's ``report.json``); with ``inputs`` a fresh one from simulating them."""
    from snnmap.reports.cost import cost_report
    from snnmap.sim import simulate

    if inputs is None:
        if isinstance(compiled_or_dir, CompiledModel):
            return compiled_or_dir.report
        from snnmap.outputs import _existing

        return report_from_json(_existing(compiled_or_dir) / "report.json")
    program, _, _ = _compiled(compiled_or_dir)
    frames = _inputs(inputs, {p.name: tuple(p.shape) for p in program.inputs}, {p.name: p.encoding for p in program.inputs}, 1, seed, "inputs")
    return cost_report(program, simulate(program, frames))


def report_from_json(document_or_path: Mapping[str, Any] | str | os.PathLike[str]) -> CostReport:
    """A :class:`~snnmap.reports.cost.CostReport` from ``report.json`` (a folder, the file, or its parsed document)."""
    import pandas as pd

    from snnmap.reports.cost import WAVE_COLUMNS, CostReport, load_report

    document = document_or_path if isinstance(document_or_path, Mapping) else load_report(document_or_path)
    waves = pd.DataFrame(document.get("waves") or [], columns=WAVE_COLUMNS)  # reports written before the waves table have none
    return CostReport(dict(document["model"]), dict(document["target"]), dict(document["totals"]), pd.DataFrame(document["layers"]),
                      pd.DataFrame(document["cores"]), pd.DataFrame(document["comparison"]), dict(document["sources"]), waves)


def assert_bit_exact(compiled_or_dir: CompiledModel | str | os.PathLike[str], inputs: Inputs = None, **options: Any) -> Verdict:
    """:func:`verify`, raising ``AssertionError`` with the verdict's lines (the first differing
    timestep, layer and neuron and both values) unless the two runs agree; returns the verdict."""
    verdict = verify(compiled_or_dir, inputs, **options)
    if not verdict.exact:
        raise AssertionError(verdict.line())
    return verdict


@dataclass(frozen=True, eq=False)
class ReportDiff:
    """The totals of two cost reports side by side: ``table`` has one row per totals key
    (``key, old, new, change, relative, tolerance, status``; status ``same``, ``within``,
    ``changed`` past the tolerance, ``added`` (only in the new report: allowed, the schema
    only adds keys) or ``removed``). ``ok`` when nothing is changed or removed."""

    table: pd.DataFrame

    @property
    def ok(self) -> bool:
        return not self.table["status"].isin(["changed", "removed"]).any()

    @property
    def failures(self) -> pd.DataFrame:
        """The rows past their tolerance (changed or removed)."""
        return self.table[self.table["status"].isin(["changed", "removed"])].reset_index(drop=True)

    def text(self) -> str:
        """A readable diff: one summary line, then the keys that moved (a Markdown table; the
        failures first), with units."""
        from snnmap.reports.cost import totals_schema

        counts = self.table["status"].value_counts()
        head = (f"report totals: {len(self.table)} compared, {counts.get('same', 0)} same, {counts.get('within', 0)} within tolerance, "
                f"{counts.get('changed', 0)} changed past tolerance, {counts.get('removed', 0)} removed, {counts.get('added', 0)} added")
        moved = self.table[self.table["status"] != "same"].copy()
        if moved.empty:
            return head
        units = totals_schema()
        moved.insert(1, "unit", [units.get(k, ("", ""))[0] for k in moved["key"]])
        moved["_o"] = moved["status"].map({"changed": 0, "removed": 1, "within": 2, "added": 3})
        moved = moved.sort_values(["_o", "key"]).drop(columns="_o")
        shown = moved.astype(object).map(_cell)
        return head + "\n\n" + shown.to_markdown(index=False, disable_numparse=True)


def _cell(value: Any) -> str:
    if value is None or (isinstance(value, float) and math.isnan(value)):
        return ""
    if isinstance(value, float):
        return f"{value:.6g}"
    return str(value)


def _totals(report_like: ReportLike) -> dict[str, Any]:
    from snnmap.reports.cost import WAVE_COLUMNS, CostReport, load_report

    if isinstance(report_like, CompiledModel):
        return dict(report_like.report.totals)
    if isinstance(report_like, CostReport):
        return dict(report_like.totals)
    if isinstance(report_like, Mapping):
        return dict(report_like.get("totals", report_like))
    return dict(load_report(report_like)["totals"])


def diff_reports(new: ReportLike, old: ReportLike, tolerances: Mapping[str, float] | None = None, *, rtol: float = 0.0) -> ReportDiff:
    """Compare the totals of ``new`` with the stored ``old`` (a :class:`CompiledModel`, a
    :class:`~snnmap.reports.cost.CostReport`, a ``report.json`` document, a compiled folder or
    the file). A number passes when ``|new - old| <= tol * |old|`` with ``tol`` its entry in
    ``tolerances`` (relative; a key missing there takes ``rtol``, default 0: exact); anything
    else (names, None) must be equal. Keys in ``tolerances`` that no report has are an error."""
    import pandas as pd

    tolerances = dict(tolerances or {})
    a, b = _totals(old), _totals(new)
    unknown = sorted(set(tolerances) - set(a) - set(b))
    if unknown:
        raise SnnmapError(f"no report total is called {unknown[0]!r}; tolerances name totals keys such as energy_pj or latency_us")
    for key, tol in [("rtol", rtol), *tolerances.items()]:
        if not (isinstance(tol, (int, float)) and math.isfinite(tol) and tol >= 0):
            raise SnnmapError(f"the tolerance of {key} must be a number >= 0 (relative, 0.01 = 1 %), not {tol!r}")
    rows = []
    for key in [*a, *(k for k in b if k not in a)]:
        tol = float(tolerances.get(key, rtol))
        old_value, new_value = a.get(key), b.get(key)
        row = {"key": key, "old": old_value, "new": new_value, "change": None, "relative": None, "tolerance": tol}
        if key not in b:
            row["status"] = "removed"
        elif key not in a:
            row["status"] = "added"
        elif _number(old_value) and _number(new_value):
            change = float(new_value) - float(old_value)
            row["change"] = change
            row["relative"] = change / abs(float(old_value)) if old_value else (0.0 if change == 0 else math.inf)
            row["status"] = "same" if change == 0 else ("within" if abs(change) <= tol * abs(float(old_value)) else "changed")
        else:
            row["status"] = "same" if old_value == new_value else "changed"
        rows.append(row)
    return ReportDiff(pd.DataFrame(rows, columns=["key", "old", "new", "change", "relative", "tolerance", "status"]))


def _number(value: Any) -> bool:
    return isinstance(value, (int, float, np.integer, np.floating)) and not isinstance(value, bool) and math.isfinite(float(value))


def assert_report_matches(new: ReportLike, old: ReportLike, tolerances: Mapping[str, float] | None = None, *, rtol: float = 0.0) -> ReportDiff:
    """:func:`diff_reports`, raising ``AssertionError`` with its readable diff when a total moved
    past its tolerance or disappeared; returns the diff."""
    diff = diff_reports(new, old, tolerances, rtol=rtol)
    if not diff.ok:
        raise AssertionError(diff.text())
    return diff


__all__ = ["CompiledModel", "Inputs", "ReportDiff", "assert_bit_exact", "assert_report_matches", "compile", "diff_reports",
           "report", "report_from_json", "verify"]
