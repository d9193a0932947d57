"""The paper's claims checked against a configuration table (snnmap.training.claims)."""

from __future__ import annotations

import numpy as np
import pandas as pd
import pytest
from scipy import stats

from snnmap.training.claims import CLAIM_COLUMNS, check_claims
from snnmap.training.stats import difference_interval


def table(snn: dict[float, tuple[float, float]], cnn: tuple[float, float] | None = (0.091, 0.034), runs: int = 5,
          errors: dict[float, tuple[float, float]] | None = None, cnn_errors: tuple[float, float] = (0.0235, 0.008)) -> pd.DataFrame:
    """A summary_table-shaped frame: gain 1, the SNN at each alpha (mean, std of the test MSE)
    and the CNN; sign-error rates a quarter of the SNN's MSE unless given."""
    rows = [{"model": "lidar-snn", "gain": "1", "alpha": a, "runs": runs, "test_mse_mean": m, "test_mse_std": s,
             "error_rate": (errors or {}).get(a, (m / 4, s / 4))[0], "error_rate_std": (errors or {}).get(a, (m / 4, s / 4))[1]}
            for a, (m, s) in snn.items()]
    if cnn is not None:
        rows.append({"model": "lidar-cnn", "gain": "", "alpha": np.nan, "runs": runs, "test_mse_mean": cnn[0], "test_mse_std": cnn[1],
                     "error_rate": cnn_errors[0], "error_rate_std": cnn_errors[1]})
    return pd.DataFrame(rows)


def verdicts(frame: pd.DataFrame) -> list[str]:
    return list(frame["holds"])


def test_the_papers_own_figures_satisfy_every_claim_and_reproduce_its_welch_test():
    claims = check_claims(table({0.2: (0.16, 0.03), 0.6: (0.09, 0.035), 1.0: (0.2, 0.05)}, errors={0.6: (0.0225, 0.004)}))
    assert list(claims.columns) == list(CLAIM_COLUMNS) and verdicts(claims) == ["yes"] * 5
    on_par = claims.iloc[3]
    assert on_par["p"] == pytest.approx(0.9646, abs=5e-5) and abs(on_par["t"]) == pytest.approx(0.046, abs=5e-4)
    assert claims.iloc[1]["p"] == pytest.approx(1.0) and "x2.22" in claims.iloc[2]["measured"]


def test_a_flat_curve_and_a_better_cnn_fail_the_claims():
    claims = check_claims(table({0.2: (0.30, 0.01), 0.6: (0.36, 0.01), 1.0: (0.34, 0.01)}, cnn=(0.1, 0.01), cnn_errors=(0.01, 0.001)))
    assert verdicts(claims) == ["no"] * 5
    assert claims.iloc[0]["p"] < 0.05 and "alpha 0.6: 0.36" in claims.iloc[0]["measured"]


def test_an_optimum_elsewhere_that_alpha_0_6_cannot_be_told_from_is_unresolved():
    claims = check_claims(table({0.2: (0.10, 0.04), 0.6: (0.11, 0.04), 1.0: (0.3, 0.05)}))
    assert verdicts(claims)[:3] == ["unresolved", "yes", "yes"] and claims.iloc[0]["p"] > 0.05
    assert "the lowest alpha swept" in claims.iloc[0]["measured"]


def test_claims_the_sweep_cannot_decide_are_not_measured():
    claims = check_claims(table({0.4: (0.2, 0.02), 0.6: (0.1, 0.02)}, cnn=None))
    assert verdicts(claims) == ["yes", "yes", "not measured", "not measured", "not measured"]
    assert "alpha 1 not in the sweep" in claims.iloc[2]["measured"] and "no CNN" in claims.iloc[3]["measured"]
    one_fold = check_claims(table({0.6: (0.1, np.nan), 1.0: (0.3, np.nan)}, runs=1))
    assert verdicts(one_fold) == ["yes", "not measured", "yes", "not measured", "not measured"]
    assert not one_fold["measured"].str.contains("nan").any()
    assert check_claims(table({}, cnn=(0.1, 0.01))).empty


def test_integrate_and_fire_as_the_best_alpha_fails_claim_two():
    claims = check_claims(table({0.6: (0.2, 0.02), 1.0: (0.1, 0.02)}))
    assert claims.iloc[2]["holds"] == "no" and "best alpha" in claims.iloc[2]["measured"]
    assert claims.iloc[0]["holds"] == "no" and claims.iloc[0]["p"] < 0.05


def test_difference_interval_is_scipys_welch_interval():
    rng = np.random.default_rng(3)
    a, b = rng.normal(0.1, 0.03, 5), rng.normal(0.14, 0.01, 7)
    expected = stats.ttest_ind(a, b, equal_var=False).confidence_interval(0.95)
    got = difference_interval(a.mean(), a.std(ddof=1), 5, b.mean(), b.std(ddof=1), 7)
    assert got == pytest.approx((expected.low, expected.high), rel=1e-9)
    assert all(np.isnan(difference_interval(0.1, 0.0, 1, 0.2, 0.1, 5)))


def test_an_alpha_run_on_fewer_folds_is_never_the_best():
    """While a grid is extended, a new alpha with one fold does not displace the fully run ones."""
    frame = table({0.2: (0.13, 0.03), 0.6: (0.2, 0.01), 1.0: (0.37, 0.02)})
    partial = table({0.3: (0.10, np.nan)}, cnn=None, runs=1)
    claims = check_claims(pd.concat([frame, partial], ignore_index=True))
    assert "best alpha 0.2" in claims.iloc[0]["measured"] and "(n=5)" in claims.iloc[0]["measured"]
    assert verdicts(claims)[0] == "no"
