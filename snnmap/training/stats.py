"""Two-sample statistics from summary figures (mean, sample std, runs): Welch's t-test and
the confidence interval of a difference of means (the maths: :mod:`snnmap.training.claims`)."""

from __future__ import annotations

import math

import pandas as pd


def welch(mean1: float, std1: float, n1: int, mean2: float, std2: float, n2: int) -> tuple[float, float]:
    """Welch's t and two-sided p from summary statistics (sample standard deviations)."""
    from scipy.stats import ttest_ind_from_stats

    if min(n1, n2) < 2 or not all(math.isfinite(x) for x in (std1, std2)) or std1 == std2 == 0:
        return math.nan, math.nan
    result = ttest_ind_from_stats(mean1, std1, n1, mean2, std2, n2, equal_var=False)
    return float(result.statistic), float(result.pvalue)


def difference_interval(mean1: float, std1: float, n1: int, mean2: float, std2: float, n2: int, level: float = 0.95) -> tuple[float, float]:
    """The Welch confidence interval of ``mean1 - mean2`` (the formula: :mod:`snnmap.training.claims`); NaN without 2 runs each."""
    from scipy.stats import t as student

    if min(n1, n2) < 2:
        return math.nan, math.nan
    a, b = std1**2 / n1, std2**2 / n2
    if a + b == 0:
        return mean1 - mean2, mean1 - mean2
    dof = (a + b) ** 2 / (a**2 / (n1 - 1) + b**2 / (n2 - 1))
    half = float(student.ppf(0.5 + level / 2, dof)) * math.sqrt(a + b)
    return mean1 - mean2 - half, mean1 - mean2 + half


def mean_std(row: pd.Series, column: str) -> tuple[float, float]:
    """(mean, sample std) of ``column`` in a :func:`snnmap.training.summary.summary_table` row."""
    mean = "error_rate" if column == "error_rate" else f"{column}_mean"
    return float(row[mean]), float(row[f"{column}_std"])


def best_alpha_index(snn: pd.DataFrame):
    """The index of the best alpha in ``snn`` (summary rows of one gain): the lowest mean test MSE
    among the alphas run on the most folds, so that an alpha run on fewer folds, while a grid is
    being extended, is shown but never chosen over fully run ones."""
    complete = snn[snn["runs"] == snn["runs"].max()]
    return complete["test_mse_mean"].idxmin()
