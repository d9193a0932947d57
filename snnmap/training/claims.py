r"""The paper's three claims, checked against a sweep's configuration table.

The published figures (paper Sec. IV-A and IV-C, Fig. 5) are data, :class:`PaperFigures`:

1. *The optimum leak is near alpha = 0.6*, with a minimum mean test MSE of 0.09 +- 0.035
   over 5 folds. Two rows: where the measured optimum lies, and whether its MSE is
   distinguishable from the published one (Welch's test against 0.09 +- 0.035, n = 5).
2. *Integrate-and-fire (alpha = 1) degrades the test loss by more than x2*: the ratio of the
   mean test MSE at alpha = 1 to the best alpha's, with Welch's test of the two.
3. *The SNN at its best alpha is on par with the CNN* (Welch p = 0.9646 on the test MSE):
   Welch's test of the best alpha against the CNN on the test MSE, and (snnmap's addition,
   the paper gives no error rates) on the sign-error rate, each with the 95 % confidence
   interval of the difference of means,

   .. math:: \bar x_1 - \bar x_2 \pm t_{0.975,\nu} \sqrt{s_1^2/n_1 + s_2^2/n_2},
      \qquad \nu = \frac{(s_1^2/n_1 + s_2^2/n_2)^2}{\frac{(s_1^2/n_1)^2}{n_1 - 1} + \frac{(s_2^2/n_2)^2}{n_2 - 1}}.

Verdicts (``holds``): ``yes`` or ``no`` by the rule in each row's ``rule``; claim 1's
location is ``unresolved`` when the best alpha is not near 0.6 but alpha 0.6 is not
significantly worse than it, and any row whose inputs the sweep lacks (no alpha 1, no
CNN, one fold) is ``not measured``. "On par" is the paper's reading of p >= 0.05, the
absence of a detected difference; with 5 folds that is weak evidence of equality, which
is why the interval is given.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import pandas as pd

from snnmap.training.stats import best_alpha_index, difference_interval, mean_std, welch

CLAIM_COLUMNS = ("gain", "claim", "paper", "measured", "rule", "t", "p", "holds")


@dataclass(frozen=True)
class PaperFigures:
    """The published numbers the claims are checked against (mean, sample std, folds)."""

    best_alpha: float = 0.6
    near: float = 0.1  # "near 0.6": within one step of the paper's 0.1 grid
    snn_mse: tuple[float, float, int] = (0.09, 0.035, 5)
    cnn_mse: tuple[float, float, int] = (0.091, 0.034, 5)
    on_par_p: float = 0.9646
    if_degradation: float = 2.0
    significance: float = 0.05


PAPER = PaperFigures()


def _stats(row: pd.Series, metric: str) -> tuple[float, float, int]:
    return (*mean_std(row, metric), int(row["runs"]))


def _ms(stats: tuple[float, float, int], percent: bool = False) -> str:
    mean, std, n = stats
    scale, unit = (100.0, " %") if percent else (1.0, "")
    spread = f" +- {std * scale:.2g}" if math.isfinite(std) else ""
    return f"{mean * scale:.3g}{spread}{unit} (n={n})"


def _row(gain: str, claim: str, paper: str, measured: str, rule: str, t: float = math.nan, p: float = math.nan, holds: str = "not measured") -> dict:
    return {"gain": gain, "claim": claim, "paper": paper, "measured": measured, "rule": rule, "t": t, "p": p, "holds": holds}


def _gain_claims(gain: str, snn: pd.DataFrame, cnn: pd.Series | None, paper: PaperFigures) -> list[dict]:
    best = snn.loc[best_alpha_index(snn)]
    best_alpha, best_stats = float(best["alpha"]), _stats(best, "test_mse")
    enough = best_stats[2] >= 2
    at = {round(float(a), 9): row for a, row in snn.set_index("alpha", drop=False).iterrows()}
    rows = []

    claim, rule = "optimum near alpha 0.6", f"best alpha within {paper.near:g} of {paper.best_alpha:g}; else unresolved if alpha {paper.best_alpha:g} is not significantly worse"
    measured = f"best alpha {best_alpha:g}: {_ms(best_stats)}"
    location = measured + _edge(best_alpha, snn["alpha"].astype(float))
    if abs(best_alpha - paper.best_alpha) <= paper.near + 1e-9:
        rows.append(_row(gain, claim, f"alpha {paper.best_alpha:g}", location, rule, holds="yes"))
    elif round(paper.best_alpha, 9) in at and enough:
        mid = _stats(at[round(paper.best_alpha, 9)], "test_mse")
        t, p = welch(*mid, *best_stats)
        verdict = "unresolved" if p >= paper.significance else "no"
        rows.append(_row(gain, claim, f"alpha {paper.best_alpha:g}", f"{location}; alpha {paper.best_alpha:g}: {_ms(mid)}", rule, t, p, verdict))
    else:
        rows.append(_row(gain, claim, f"alpha {paper.best_alpha:g}", location, rule, holds="no" if enough else "not measured"))

    t, p = welch(*best_stats, *paper.snn_mse) if enough else (math.nan, math.nan)
    rows.append(_row(gain, "minimum test MSE", _ms(paper.snn_mse), measured, f"Welch against the published figure, p >= {paper.significance:g}",
                     t, p, _verdict(p >= paper.significance, p)))

    claim, rule = f"alpha 1 (I&F) more than x{paper.if_degradation:g} the best loss", f"MSE(alpha 1) / MSE(best) > {paper.if_degradation:g} (t, p: alpha 1 against best)"
    if 1.0 in at and best_alpha != 1.0:
        integrate = _stats(at[1.0], "test_mse")
        ratio = integrate[0] / best_stats[0]
        t, p = welch(*integrate, *best_stats) if enough else (math.nan, math.nan)
        rows.append(_row(gain, claim, f"> x{paper.if_degradation:g}", f"alpha 1: {_ms(integrate)}, x{ratio:.3g} the best", rule, t, p,
                         "yes" if ratio > paper.if_degradation else "no"))
    elif best_alpha == 1.0:
        rows.append(_row(gain, claim, f"> x{paper.if_degradation:g}", "alpha 1 is the best alpha (x1)", rule, holds="no"))
    else:
        rows.append(_row(gain, claim, f"> x{paper.if_degradation:g}", "alpha 1 not in the sweep", rule))

    for metric, label, percent, published in (("test_mse", "test MSE", False, f"{_ms(paper.cnn_mse)}, p = {paper.on_par_p:g}"),
                                              ("error_rate", "sign-error rate", True, "(not reported)")):
        claim, rule = f"best alpha on par with the CNN: {label}", f"Welch best alpha against the CNN, p >= {paper.significance:g}"
        if cnn is None:
            rows.append(_row(gain, claim, published, "no CNN in the sweep", rule))
            continue
        snn_stats, cnn_stats = _stats(best, metric), _stats(cnn, metric)
        t, p = welch(*snn_stats, *cnn_stats)
        low, high = difference_interval(*snn_stats, *cnn_stats)
        scale = 100.0 if percent else 1.0
        measured = f"SNN {_ms(snn_stats, percent)} vs CNN {_ms(cnn_stats, percent)}"
        if math.isfinite(low):
            measured += f"; difference 95 % CI [{low * scale:+.3g}, {high * scale:+.3g}]{' points' if percent else ''}"
        rows.append(_row(gain, claim, published, measured, rule, t, p, _verdict(p >= paper.significance, p)))
    return rows


def _edge(best_alpha: float, alphas: pd.Series) -> str:
    """A note when the optimum is at the end of the swept range, where the curve's minimum may lie beyond it."""
    if len(alphas) < 2:
        return ""
    if best_alpha == alphas.min():
        return " (the lowest alpha swept: the minimum may lie below it)"
    return " (the highest alpha swept)" if best_alpha == alphas.max() else ""


def _verdict(holds: bool, p: float) -> str:
    return "not measured" if math.isnan(p) else ("yes" if holds else "no")


def check_claims(table: pd.DataFrame, paper: PaperFigures = PAPER) -> pd.DataFrame:
    """One row per gain and claim (:data:`CLAIM_COLUMNS`) from a
    :func:`~snnmap.training.summary.summary_table`; empty without SNN rows."""
    cnn_rows = table[table["model"] == "lidar-cnn"]
    cnn = cnn_rows.iloc[0] if len(cnn_rows) else None
    rows = []
    for gain, snn in table[table["model"] == "lidar-snn"].groupby("gain", sort=True):
        rows += _gain_claims(str(gain), snn, cnn, paper)
    return pd.DataFrame(rows, columns=list(CLAIM_COLUMNS))
