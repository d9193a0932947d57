"""What ``snnmap compile`` writes and what ``verify`` and ``report`` read back.

An output folder holds ``program.json`` + ``program.npz`` (the Program),
``qgraph.json`` + ``qgraph.npz`` (for the integer reference), ``graph.json`` +
``graph.npz`` (the float IR), ``quantization.md`` / ``.csv`` and the cost report
(``report.json``, ``report.md``, ``layers.csv``, ``cores.csv``, ``totals.csv``). It is
built in a temporary folder and renamed into place, so a failed compile leaves
nothing half-written and an earlier folder intact; it replaces only a compiled folder that
holds nothing but what snnmap wrote (:mod:`snnmap.folders`).
"""

from __future__ import annotations

import json
from collections.abc import Callable, Mapping
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from snnmap.atomic import atomic_write
from snnmap.errors import SnnmapError
from snnmap.folders import check_output_folder, staged_folder
from snnmap.ir.graph import Graph
from snnmap.ir.serialize import save_graph

if TYPE_CHECKING:
    from snnmap.hw_models.target import Target


_FIX = "choose a new or empty -o OUTDIR"


def compile_to_dir(graph: Graph, target_name: str, calibration: Mapping[str, np.ndarray], evaluation: Mapping[str, np.ndarray],
                   outdir: str | Path, *, seed: int = 0, progress: bool = True, objective: str = "energy"):
    """Compile (partitioning for ``objective``), simulate ``evaluation`` for the cost report, and write the output folder; return the report."""
    from snnmap.compilers.pipeline import compile_graph
    from snnmap.compilers.program import save_program
    from snnmap.compilers.qgraph import save_qgraph
    from snnmap.hw_models import load_target
    from snnmap.reports.cost import cost_report, write_report
    from snnmap.sim import simulate

    check_output_folder(outdir, "compiled", fix=_FIX)  # before the compile, not after it
    target = load_target(target_name)
    compiled = compile_graph(graph, target, calibration, seed=seed, progress=progress, objective=objective)
    trace = simulate(compiled.program, evaluation)
    report = cost_report(compiled.program, trace, inputs=evaluation)
    with staged_folder(outdir, "compiled", fix=_FIX) as staging:
        save_program(compiled.program, staging)
        save_qgraph(compiled.qgraph, staging / "qgraph")
        save_graph(graph, staging / "graph")
        table = compiled.quantization
        atomic_write(staging / "quantization.csv", lambda h: table.to_csv(h, index=False), mode="w")
        text = "# Float versus quantized (calibration inputs)\n\n" + silence_note(table, set(compiled.qgraph.outputs.values())) + table.to_markdown(index=False, floatfmt=".4g") + "\n"
        atomic_write(staging / "quantization.md", lambda h: h.write(text), mode="w")
        write_report(report, staging)
    return report


def silence_note(table, outputs: set[str]) -> str:
    """The warning paragraph that opens ``quantization.md`` when layers are silent (no float
    or quantized spike on any calibration frame, the table's ``silent`` column), else ""."""
    silent = [str(n) for n in table.loc[table["silent"].astype(bool), "population"]] if "silent" in table else []
    if not silent:
        return ""
    dead = [n for n in silent if n in outputs]
    head = (f"the network is (nearly) silent: its output {', '.join(dead)} never fires on the calibration frames, "
            "so the spike agreement of 1 and command MSE of 0 below mean nothing. " if dead else "")
    return (f"> **Warning:** {head}Silent layers (no spike on any calibration frame, float or quantized): {', '.join(silent)}. "
            "Train the model, or calibrate on inputs that make it fire (recorded frames of its task).\n\n")


def expected_run(against: str, target: Target) -> Callable:
    """What ``verify --against`` compares the simulator with: ``run(qgraph, inputs) -> IntegerRun``,
    "reference" (snnmap's integer reference) or a simulator of the chip ``target`` names
    (:mod:`snnmap.chips.registry`); a one-line SnnmapError naming both where ``target`` offers
    none by that name."""
    from snnmap.chips.registry import simulator

    return simulator(target, against)


def check_against(outdir: str | Path, against: str) -> None:
    """Refuse ``against`` with :func:`expected_run`'s one line unless the target embedded in the
    compiled folder ``outdir`` offers it."""
    from snnmap.compilers.program import load_program

    expected_run(against, load_program(_existing(outdir)).target)


def verify_dir(outdir: str | Path, make_inputs: Callable[[dict], dict], against: str = "reference"):
    """Run a compiled folder's program on the event simulator and on ``against`` (snnmap's
    integer reference, or a simulator of the folder's target such as XyloSim) with ``make_inputs(input shapes)``."""
    from snnmap.compilers.program import load_program
    from snnmap.compilers.qgraph import load_qgraph
    from snnmap.sim import simulate
    from snnmap.comparison import compare

    outdir = _existing(outdir)
    program = load_program(outdir)
    run = expected_run(against, program.target)
    qgraph = load_qgraph(outdir / "qgraph")
    inputs = make_inputs({port.name: port.shape for port in program.inputs})
    expected = run(qgraph, inputs)
    return compare(simulate(program, inputs), expected, [pop.name for pop in program.populations], against)


def render_report(outdir: str | Path, fmt: str) -> str:
    """The stored cost report as Markdown, JSON or CSV (the layers table), every format
    rendered from the checksummed ``report.json``."""
    from snnmap.api import report_from_json
    from snnmap.reports.cost import load_report

    document = load_report(_existing(outdir))
    if fmt == "json":
        return json.dumps(document, indent=2)
    report = report_from_json(document)
    return (report.layers.to_csv(index=False) if fmt == "csv" else report.to_markdown()).rstrip("\n")


def _existing(outdir: str | Path) -> Path:
    outdir = Path(outdir)
    if not (outdir / "program.json").is_file():
        raise SnnmapError(f"{outdir}: not a compiled folder (no program.json); run 'snnmap compile MODEL --target TARGET -o {outdir}' first")
    return outdir


SUMMARY_TOTALS = (("neurons", "neurons"), ("synapses", "synapses"), ("cores", "cores"), ("chips", "chips"),
                  ("sops_per_step", "SOPs per frame"),
                  ("sops_weights_per_step", "SOPs per frame, weight layers only (no pool ops, as NeuroBench)"),
                  ("macs_per_step", "CNN twin MACs per frame"), ("sops_weights_over_macs", "SOPs / MACs, weight layers only"),
                  ("memory_bits", "memory (bits)"), ("energy_per_step_pj", "energy per frame (pJ)"),
                  ("latency_us", "latency per frame (us)"))
SUMMARY_LAYERS = ["layer", "neurons", "synapses", "cores", "sops_per_step", "cnn_macs_per_step", "energy_pj"]


def number(value) -> str:
    """One format for every figure a person reads: whole numbers with thousands separators
    (59,202; 2,236,776), others to four significant digits (374.6, 0.2375), large ones rounded (1,701,110)."""
    value = float(value)
    if value.is_integer() or abs(value) >= 1000:
        return f"{round(value):,}"
    return f"{value:.4g}"


def compile_summary(report) -> str:
    """The short table ``snnmap compile`` prints: headline totals and one row per layer."""
    t = report.totals
    alpha = "" if t["alpha"] is None else f"alpha {t['alpha']:g}, "
    head = f"{t['model'] or 'model'} on {t['target']}: {alpha}gain {t['gain']}, {t['frames']:,} frames simulated\n\n"
    totals = "\n".join(f"| {label} | {number(t[key])} |" for key, label in SUMMARY_TOTALS if t[key] is not None)
    layers = report.layers[SUMMARY_LAYERS].copy()
    numeric = [c for c in SUMMARY_LAYERS if c != "layer"]
    layers[numeric] = layers[numeric].map(lambda v: "" if v is None or v != v else number(v))
    return f"{head}| total | value |\n|:--|--:|\n{totals}\n\n{layers.to_markdown(index=False, colalign=('left',) + ('right',) * len(numeric), disable_numparse=True)}"
