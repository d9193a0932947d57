"""snnmap: map spiking neural networks onto neuromorphic hardware.

The public API (see the README's "Python API")::

    import snnmap

    compiled = snnmap.compile("model.pt", "generic-core", calibration="frames.npz", output="out")
    verdict = snnmap.verify(compiled, "frames.npz")           # a Verdict: .exact, .line()
    cost = snnmap.report(compiled)                           # a CostReport: .totals, .layers, ...
    snnmap.assert_bit_exact("out", 64)                       # for a user's regression tests
    snnmap.assert_report_matches("out", "stored/report.json", {"energy_pj": 0.01})

Names are imported on first use, so that ``import snnmap`` does not import torch.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

__version__ = "0.1.0"

from snnmap.errors import SnnmapError

if TYPE_CHECKING:
    from snnmap.api import (CompiledModel, ReportDiff, assert_bit_exact, assert_report_matches, compile, diff_reports, report,
                            report_from_json, verify)
    from snnmap.modelfile import load_model, save_model
    from snnmap.reports.cost import CostReport
    from snnmap.comparison import Mismatch, Verdict

_LAZY = {
    "load_model": "snnmap.modelfile", "save_model": "snnmap.modelfile",
    "compile": "snnmap.api", "verify": "snnmap.api", "report": "snnmap.api", "report_from_json": "snnmap.api",
    "assert_bit_exact": "snnmap.api", "diff_reports": "snnmap.api", "assert_report_matches": "snnmap.api",
    "CompiledModel": "snnmap.api", "ReportDiff": "snnmap.api",
    "Verdict": "snnmap.comparison", "Mismatch": "snnmap.comparison", "CostReport": "snnmap.reports.cost",
}

__all__ = ["SnnmapError", "__version__", *sorted(_LAZY)]


def __getattr__(name: str):
    """The public names on first use (see ``_LAZY``)."""
    if name in _LAZY:
        import importlib

        return getattr(importlib.import_module(_LAZY[name]), name)
    raise AttributeError(f"module 'snnmap' has no attribute {name!r}")


def __dir__() -> list[str]:
    return sorted(set(globals()) | set(_LAZY))
