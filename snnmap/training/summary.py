r"""Sweep summary: statistics per configuration, Welch's t-test, ops per frame, figures.

Per configuration (the CNN; the SNN per gain and alpha) over its cross-validation runs:
mean and sample standard deviation (``ddof=1``) of the test MSE and of the sign-error
rate (``error_rate``: wrong-sign outputs per channel-frame), the mean sign-error rate of
each channel (``error_rate_right``, ``error_rate_left``; blank for a ``runs.csv`` from
before they were recorded), the mean MSE of always driving forward on the same test
frames (``baseline_mse``), mean spurious / missed rates, mean synaptic operations per
frame (SOPs for the SNN, MACs for the CNN, FC2 excluded) and FC2's MACs per frame.
Every SNN configuration is compared with the CNN by Welch's t-test, on the test MSE and
on the sign-error rate (:func:`welch_tests`; :func:`welch_table` keeps the best alpha,
lowest mean test MSE, per gain),

.. math:: t = \frac{\bar x_1 - \bar x_2}{\sqrt{s_1^2 / n_1 + s_2^2 / n_2}}

with Welch-Satterthwaite degrees of freedom and a two-sided p
(:func:`scipy.stats.ttest_ind_from_stats`, ``equal_var=False``); a positive t means the
SNN's loss (or error rate) is higher. ``ops_ratio`` is the CNN's MACs per frame over the
SNN's SOPs per frame on the same layers.

On the chips (``runs.csv`` has one row per run and target, see :mod:`snnmap.training.deploy`),
:func:`chip_table` joins accuracy and cost per target and configuration: mean and sample
std over the folds of the float test MSE, the on-chip test MSE (the integer network's
commands on the event simulator), energy per inference (one frame) on the target and
latency; the accuracy lost on the chip (on-chip minus float mean MSE), how many runs were
bit-exact, SOPs per frame in both conventions, the energy split by term, cores and memory,
and the compute-only and memory-inclusive estimates (the CNN's MAC energy). A target that
refused the model has its one-line reason in ``reason``.

Files (atomic): ``summary.csv`` (the configuration table), ``summary_chips.csv`` (the
chip table), ``summary_claims.csv`` (the paper's claims checked, :mod:`snnmap.training.claims`),
``summary.json`` (``{"table", "welch", "welch_per_alpha", "chips", "claims"}``, lists of records),
``summary.md`` (all as Markdown), ``summary.html`` (one self-contained page: the tables
and every figure inlined, no network access needed) and the PNGs ``loss_vs_alpha.png``
(Fig. 5, float and on-chip), ``mse_vs_energy.png`` (test MSE against energy per
inference, one panel per target), ``spurious_spikes.png`` (Figs. 6-8, per alpha),
``output_traces_gain-<g>.png`` (one test sequence: the largest alpha, the best alpha and
the CNN against the labels) and ``ops_per_frame.png`` (Fig. 9).
"""

from __future__ import annotations

import io
import json
import os
import zipfile
from pathlib import Path

import numpy as np
import pandas as pd

from snnmap.atomic import atomic_write
from snnmap.errors import SnnmapError
from snnmap.folders import folder_lock
from snnmap.training.claims import check_claims
from snnmap.training.stats import best_alpha_index, mean_std, welch

_MEANS = ("spurious_rate", "missed_rate", "error_rate", "synaptic_ops_per_frame", "fc2_macs_per_frame", "elapsed_s")
_LATER_MEANS = ("error_rate_right", "error_rate_left", "baseline_mse")  # absent from older tables
TESTED = (("mse", "test_mse"), ("err", "error_rate"))  # (prefix in the Welch tables, the runs' column)


def training_runs(runs: pd.DataFrame) -> pd.DataFrame:
    """One row per training run (``runs.csv`` repeats a run once per target; a table without
    run ids is taken as one row per run)."""
    if "run_id" not in runs:
        return runs
    return runs.drop_duplicates("run_id", keep="first").reset_index(drop=True)


def summary_table(runs: pd.DataFrame) -> pd.DataFrame:
    """One row per configuration: model, gain, alpha, runs, test_mse_mean, test_mse_std, _MEANS, ops_ratio."""
    if runs.empty:
        raise SnnmapError("the results table has no finished runs to summarise; run the sweep first")
    runs = training_runs(runs)
    runs = runs.assign(gain=runs["gain"].fillna("").astype(str), alpha=runs["alpha"].astype(float).fillna(-1.0))
    grouped = runs.groupby(["model", "gain", "alpha"], sort=True)
    means = [c for c in (*_MEANS, *_LATER_MEANS) if c in runs.columns]
    table = grouped.agg(runs=("test_mse", "size"), test_mse_mean=("test_mse", "mean"), test_mse_std=("test_mse", lambda x: x.std(ddof=1)),
                        error_rate_std=("error_rate", lambda x: x.std(ddof=1)), **{c: (c, "mean") for c in means}).reset_index()
    table["alpha"] = table["alpha"].where(table["alpha"] >= 0)
    cnn = table.loc[table["model"] == "lidar-cnn", "synaptic_ops_per_frame"]
    table["ops_ratio"] = (cnn.iloc[0] / table["synaptic_ops_per_frame"]).where(table["model"] == "lidar-snn") if len(cnn) else np.nan
    order = table["model"].map({"lidar-snn": 0, "lidar-cnn": 1})
    return table.assign(_o=order).sort_values(["_o", "gain", "alpha"]).drop(columns="_o").reset_index(drop=True)


_CHIP_STATS = ("test_mse", "onchip_mse", "energy_per_frame_pj", "latency_us")
_CHIP_MEANS = ("onchip_error_rate", "onchip_error_rate_right", "onchip_error_rate_left", "sops_per_frame", "sops_weights_per_frame", "macs_per_frame", "energy_sops_per_frame_pj",
               "energy_updates_active_per_frame_pj", "energy_updates_inactive_per_frame_pj", "energy_packets_per_frame_pj",
               "energy_hops_ew_per_frame_pj", "energy_hops_ns_per_frame_pj", "energy_dense_macs_per_frame_pj",
               "energy_static_per_frame_pj", "compute_only_pj_per_frame", "memory_inclusive_pj_per_frame", "cores", "chips",
               "memory_bits")
CHIP_COLUMNS = ("target", "model", "gain", "alpha", "runs", "deployed", "bit_exact",
                *(f"{c}_{s}" for c in _CHIP_STATS for s in ("mean", "std")), "onchip_loss", *_CHIP_MEANS, "reason")


def chip_table(runs: pd.DataFrame) -> pd.DataFrame:
    """Per target and configuration (see the module doc): :data:`CHIP_COLUMNS`. Pending rows
    (not yet deployed) count in ``runs`` but not in ``deployed``; empty without target rows."""
    if "target" not in runs or not (runs["target"].astype(str) != "").any():
        return pd.DataFrame(columns=list(CHIP_COLUMNS))
    runs = runs[runs["target"].astype(str) != ""]
    runs = runs.assign(gain=runs["gain"].fillna("").astype(str), alpha=runs["alpha"].astype(float).fillna(-1.0))
    for column in (*_CHIP_STATS, *_CHIP_MEANS, "bit_exact"):
        runs[column] = pd.to_numeric(runs[column], errors="coerce") if column in runs else np.nan
    rows = []
    for (target, model, gain, alpha), group in runs.groupby(["target", "model", "gain", "alpha"], sort=False):
        done = group[group["status"] != "pending"]
        row = {"target": target, "model": model, "gain": gain, "alpha": alpha if alpha >= 0 else np.nan, "runs": len(group),
               "deployed": int(done["status"].isin(["ok", "mismatch"]).sum()), "bit_exact": int((done["bit_exact"] == 1).sum())}
        for column in _CHIP_STATS:
            values = done[column].dropna() if column != "test_mse" else group[column].dropna()
            row[f"{column}_mean"] = values.mean() if len(values) else np.nan
            row[f"{column}_std"] = values.std(ddof=1) if len(values) > 1 else np.nan
        row["onchip_loss"] = row["onchip_mse_mean"] - done.loc[done["onchip_mse"].notna(), "test_mse"].mean() if done["onchip_mse"].notna().any() else np.nan
        row.update({c: done[c].mean() for c in _CHIP_MEANS})
        reasons = done.loc[done["status"].isin(["refused", "mismatch"]), "reason"].astype(str)
        row["reason"] = reasons.iloc[0] if len(reasons) else ""
        rows.append(row)
    table = pd.DataFrame(rows, columns=list(CHIP_COLUMNS))
    order = table["model"].map({"lidar-snn": 0, "lidar-cnn": 1})
    table = table.assign(_o=order, _t=table["target"].map({t: i for i, t in enumerate(dict.fromkeys(runs["target"]))}))
    return table.sort_values(["_t", "_o", "gain", "alpha"]).drop(columns=["_o", "_t"]).reset_index(drop=True)


def welch_tests(table: pd.DataFrame) -> pd.DataFrame:
    """Every SNN configuration against the CNN, on the test MSE and on the sign-error rate.

    One row per (gain, alpha): ``best`` (the gain's best alpha, :func:`best_alpha_index`), ``snn_n`` and,
    per metric prefix of :data:`TESTED` (``mse``, ``err``), ``<p>_snn_mean``, ``<p>_snn_std``
    and, with a CNN in ``table``, ``cnn_n``, ``<p>_cnn_mean``, ``<p>_cnn_std``, ``<p>_t``, ``<p>_p``.
    """
    cnn = table[table["model"] == "lidar-cnn"]
    rows = []
    for gain, snn in table[table["model"] == "lidar-snn"].groupby("gain", sort=True):
        best = best_alpha_index(snn)
        for index, config in snn.iterrows():
            row = {"gain": gain, "alpha": config["alpha"], "best": index == best, "snn_n": int(config["runs"])}
            for prefix, column in TESTED:
                mean, std = mean_std(config, column)
                row.update({f"{prefix}_snn_mean": mean, f"{prefix}_snn_std": std})
                if len(cnn):
                    c = cnn.iloc[0]
                    cnn_mean, cnn_std = mean_std(c, column)
                    t, p = welch(mean, std, int(config["runs"]), cnn_mean, cnn_std, int(c["runs"]))
                    row.update({"cnn_n": int(c["runs"]), f"{prefix}_cnn_mean": cnn_mean, f"{prefix}_cnn_std": cnn_std, f"{prefix}_t": t, f"{prefix}_p": p})
            rows.append(row)
    return pd.DataFrame(rows)


def welch_table(table: pd.DataFrame) -> pd.DataFrame:
    """Per gain: the best alpha against the CNN, test MSE (``snn_mean``, ``snn_std``, ``snn_n``,
    ``cnn_mean``, ``cnn_std``, ``cnn_n``, ``t``, ``p``) and sign-error rate (``err_*`` of
    :func:`welch_tests`)."""
    tests = welch_tests(table)
    if tests.empty:
        return pd.DataFrame(columns=["gain", "best_alpha", "snn_mean", "snn_std", "snn_n"])
    best = tests[tests["best"]].drop(columns="best").rename(columns={"alpha": "best_alpha", "mse_t": "t", "mse_p": "p"})
    best = best.rename(columns={c: c[len("mse_"):] for c in best.columns if c.startswith("mse_")})
    return best.reset_index(drop=True)


def write_summary(results: str | os.PathLike) -> dict[str, Path]:
    """Summarise ``results/runs.csv`` into the summary files and PNGs; returns them by name."""
    from snnmap.training.sweep import read_runs

    results = Path(results)
    if not (results / "runs.csv").is_file():
        raise SnnmapError(f"{results} has no runs.csv; point at the -o folder of 'snnmap sweep'")
    with folder_lock(results, "snnmap summarize"):
        runs = read_runs(results)
        table = summary_table(runs)
        tests, per_alpha = welch_table(table), welch_tests(table)
        chips, claims = chip_table(runs), check_claims(table)
        files = {}
        for name, frame in (("summary.csv", table), ("summary_chips.csv", chips), ("summary_claims.csv", claims)):
            text = frame.to_csv(index=False, float_format="%.6g")
            atomic_write(results / name, lambda h, text=text: h.write(text), mode="w")
        payload = {name: json.loads(frame.to_json(orient="records"))
                   for name, frame in (("table", table), ("welch", tests), ("welch_per_alpha", per_alpha), ("chips", chips), ("claims", claims))}
        atomic_write(results / "summary.json", lambda h: h.write(json.dumps(payload, indent=2) + "\n"), mode="w")
        atomic_write(results / "summary.md", lambda h: h.write(markdown(table, tests, chips, per_alpha, claims)), mode="w")
        files.update({k: results / f"summary.{k}" for k in ("csv", "json", "md")})
        files["chips_csv"] = results / "summary_chips.csv"
        files["claims_csv"] = results / "summary_claims.csv"
        files["loss_vs_alpha"] = plot_loss(table, results / "loss_vs_alpha.png", chips)
        if len(chips):
            files["mse_vs_energy"] = plot_mse_energy(chips, results / "mse_vs_energy.png")
        files["spurious_spikes"] = plot_spurious(table, results / "spurious_spikes.png")
        files["ops_per_frame"] = plot_ops(table, results / "ops_per_frame.png")
        for gain in sorted(set(runs.loc[runs["model"] == "lidar-snn", "gain"].astype(str))):
            path = plot_traces(results, training_runs(runs), table, gain, results / f"output_traces_gain-{gain}.png")
            if path is not None:
                files[f"output_traces_gain-{gain}"] = path
        from snnmap.training.html import write_page

        figures = {k: v for k, v in files.items() if v.suffix == ".png"}
        files["html"] = write_page(results / "summary.html", "snnmap sweep summary", _html_sections(table, tests, chips, per_alpha, claims), figures)
        return files


CHIP_MD_COLUMNS = ("target", "model", "gain", "alpha", "runs", "bit_exact", "test_mse_mean", "test_mse_std", "onchip_mse_mean",
                   "onchip_mse_std", "onchip_loss", "energy_per_frame_pj_mean", "energy_per_frame_pj_std", "latency_us_mean",
                   "latency_us_std", "sops_per_frame", "sops_weights_per_frame", "compute_only_pj_per_frame",
                   "memory_inclusive_pj_per_frame", "cores", "memory_bits", "reason")
CHIP_ENERGY_COLUMNS = ("target", "model", "gain", "alpha", "energy_per_frame_pj_mean", "energy_sops_per_frame_pj",
                       "energy_updates_active_per_frame_pj", "energy_updates_inactive_per_frame_pj", "energy_packets_per_frame_pj",
                       "energy_hops_ew_per_frame_pj", "energy_hops_ns_per_frame_pj", "energy_dense_macs_per_frame_pj",
                       "energy_static_per_frame_pj")
CHIP_NOTE = ("Per target and configuration, over the folds (std: sample, ddof=1): float test MSE, on-chip test MSE (the integer "
             "network on the event simulator, every test frame), onchip_loss = on-chip minus float mean MSE, runs bit-exact against "
             "the integer reference, energy per inference (one frame) on the target (pJ) and latency (us); SOPs per frame all ops and "
             "weight layers only; compute-only and memory-inclusive estimates (Horowitz 45 nm; the CNN's MAC energy).")


PER_ALPHA_TITLE = "Welch's t-test, every alpha vs CNN: test MSE and sign-error rate"
PER_ALPHA_NOTE = ("Per gain and alpha, the SNN against the CNN on the same folds: mean and sample std over the folds of the test MSE "
                  "(mse_*) and of the sign-error rate per channel-frame (err_*), Welch's t and two-sided p; best marks the gain's "
                  "lowest mean test MSE.")


CLAIMS_TITLE = "The paper's claims"
CLAIMS_NOTE = ("Each of the paper's three claims against this sweep, per gain (snnmap.training.claims): the published figure, the "
               "measured one, the rule that decides it, Welch's t and p where a test decides it, and the verdict.")


def _html_sections(table: pd.DataFrame, tests: pd.DataFrame, chips: pd.DataFrame,
                   per_alpha: pd.DataFrame | None = None, claims: pd.DataFrame | None = None) -> list[tuple[str, str, pd.DataFrame]]:
    sections = [(CLAIMS_TITLE, CLAIMS_NOTE, claims)] if claims is not None and len(claims) else []
    if len(chips):
        sections.append(("Accuracy and cost on each chip", CHIP_NOTE, chips[list(CHIP_MD_COLUMNS)]))
        sections.append(("Energy per inference by term (pJ per frame, means over folds)", "", chips[list(CHIP_ENERGY_COLUMNS)]))
    sections.append(("Configurations (float)", "Test MSE and sign-error rate over the cross-validation folds; synaptic ops per frame: "
                     "SNN SOPs, CNN MACs (FC2 excluded).", table))
    sections.append(("Welch's t-test, best alpha vs CNN", "", tests))
    if per_alpha is not None and len(per_alpha):
        sections.append((PER_ALPHA_TITLE, PER_ALPHA_NOTE, per_alpha))
    return sections


def _test_line(row: pd.Series, prefix: str, label: str) -> str:
    """``label snn mean +- std vs CNN mean +- std: t, p`` for one metric of a Welch row."""
    return (f"{label} {row[f'{prefix}_snn_mean']:.4g} +- {row[f'{prefix}_snn_std']:.3g} vs CNN {row[f'{prefix}_cnn_mean']:.4g} +- "
            f"{row[f'{prefix}_cnn_std']:.3g}: t = {row[f'{prefix}_t']:.4g}, p = {row[f'{prefix}_p']:.4g}")


def markdown(table: pd.DataFrame, tests: pd.DataFrame, chips: pd.DataFrame | None = None, per_alpha: pd.DataFrame | None = None,
             claims: pd.DataFrame | None = None) -> str:
    """The configuration table, the t-test lines, (with ``per_alpha``) the per-alpha tests,
    (with ``claims``) the paper's claims and (with ``chips``) the chip tables as Markdown."""
    lines = ["# Sweep summary", "", "Test MSE and sign-error rate over the cross-validation folds (std: sample, ddof=1); rates per output",
             "channel and frame; synaptic ops per frame: SNN SOPs, CNN MACs (FC2 excluded, its MACs listed apart).", "",
             _md(table), "", "## Welch's t-test, best alpha vs CNN", ""]
    for _, row in tests.iterrows():
        if "t" in row and pd.notna(row.get("t")):
            line = (f"- gain {row['gain']}: alpha {row['best_alpha']:g} ({row['snn_mean']:.4g} +- {row['snn_std']:.3g}, n={row['snn_n']}) "
                    f"vs CNN ({row['cnn_mean']:.4g} +- {row['cnn_std']:.3g}, n={row['cnn_n']}): t = {row['t']:.4g}, p = {row['p']:.4g}")
            lines.append(line + ("; " + _test_line(row, "err", "sign errors") if pd.notna(row.get("err_t")) else ""))
        else:
            lines.append(f"- gain {row['gain']}: best alpha {row['best_alpha']:g}; no t-test (needs the CNN and at least 2 runs each)")
    if per_alpha is not None and len(per_alpha):
        lines += ["", f"## {PER_ALPHA_TITLE}", "", PER_ALPHA_NOTE, "", _md(per_alpha)]
    if claims is not None and len(claims):
        lines += ["", f"## {CLAIMS_TITLE}", "", CLAIMS_NOTE, "", _md(claims)]
    if chips is not None and len(chips):
        lines += ["", "## Accuracy and cost on each chip", "", CHIP_NOTE, "", _md(chips[list(CHIP_MD_COLUMNS)]), "",
                  "## Energy per inference by term (pJ per frame, means over folds)", "", _md(chips[list(CHIP_ENERGY_COLUMNS)])]
    return "\n".join(lines) + "\n"


def _md(frame: pd.DataFrame) -> str:
    return frame.astype(object).where(frame.notna(), None).to_markdown(index=False, floatfmt=".4g", missingval="")


def _figure(width: float, height: float):
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    figure = Figure(figsize=(width, height), dpi=100)
    FigureCanvasAgg(figure)
    return figure


def _save(figure, path: Path) -> Path:
    buffer = io.BytesIO()
    figure.tight_layout()
    figure.savefig(buffer, format="png")
    atomic_write(path, lambda h: h.write(buffer.getvalue()))
    return path


def _cnn_band(ax, table: pd.DataFrame, column: str, std: str | None = None) -> None:
    cnn = table[table["model"] == "lidar-cnn"]
    if len(cnn):
        mean = float(cnn[column].iloc[0])
        ax.axhline(mean, color="k", lw=1, label="CNN")
        if std is not None and pd.notna(cnn[std].iloc[0]):
            s = float(cnn[std].iloc[0])
            ax.axhspan(mean - s, mean + s, color="0.8", alpha=0.6, label="CNN +- std")


def plot_loss(table: pd.DataFrame, path: Path, chips: pd.DataFrame | None = None) -> Path:
    """Test MSE against alpha per gain, deviation bars, the CNN mean +- std as a band, the
    always-forward baseline dashed (Fig. 5); with ``chips``, the on-chip MSE per target and
    gain beside each float curve (dashed, squares, shifted a little right). A network that
    cannot fire (gain 1-alpha at alpha 1) is drawn at the top edge with its value written,
    so it does not flatten the rest."""
    figure = _figure(6.0, 4.0)
    ax = figure.add_subplot()
    _cnn_band(ax, table, "test_mse_mean", "test_mse_std")
    if "baseline_mse" in table and table["baseline_mse"].notna().any():
        ax.axhline(float(table["baseline_mse"].mean()), color="tab:red", ls="--", lw=1, label="always forward")
    dead = (table["model"] == "lidar-snn") & (table["gain"] == "1-alpha") & (table["alpha"] == 1.0)
    live = table[~dead]
    top = 1.15 * float((live["test_mse_mean"] + live["test_mse_std"].fillna(0)).max()) if len(live) else None
    onchip = pd.DataFrame() if chips is None else chips[(chips["model"] == "lidar-snn") & chips["onchip_mse_mean"].notna()]
    onchip = onchip[~((onchip["gain"] == "1-alpha") & (onchip["alpha"] == 1.0))] if len(onchip) else onchip
    if len(onchip) and top is not None:
        top = max(top, 1.15 * float((onchip["onchip_mse_mean"] + onchip["onchip_mse_std"].fillna(0)).max()))
    alphas = sorted(table["alpha"].dropna().unique())
    shift = 0.06 * (min(np.diff(alphas)) if len(alphas) > 1 else 0.1)
    targets = list(dict.fromkeys(onchip["target"])) if len(onchip) else []
    for gain, snn in table[(table["model"] == "lidar-snn") & ~dead].groupby("gain"):
        line = ax.errorbar(snn["alpha"], snn["test_mse_mean"], yerr=snn["test_mse_std"].fillna(0), marker="o", capsize=3, label=f"SNN float, gain {gain}")[0]
        for i, target in enumerate(targets):
            part = onchip[(onchip["target"] == target) & (onchip["gain"] == gain)]
            if len(part):
                ax.errorbar(part["alpha"] + shift * (i + 1) / len(targets), part["onchip_mse_mean"], yerr=part["onchip_mse_std"].fillna(0),
                            marker="s", ls="--", capsize=3, color=line.get_color(), alpha=0.8 - 0.4 * i / max(len(targets), 1),
                            label=f"SNN on {target}, gain {gain}")
    for row in table[dead].itertuples():
        y = top if top is not None and row.test_mse_mean > top else row.test_mse_mean
        ax.plot([row.alpha], [y], "x", color="tab:orange", clip_on=False)
        ax.annotate(f"gain 1-alpha, alpha 1: never fires ({row.test_mse_mean:.2f})", (row.alpha, y), textcoords="offset points",
                    xytext=(-5, -12), ha="right", fontsize=7)
    if top is not None and top > 0:
        ax.set_ylim(0, top)
    ax.set_xlabel("LIF membrane decay alpha")
    ax.set_ylabel("test MSE")
    ax.set_title("Test loss against alpha (mean +- std over folds)" + (": float and on-chip" if targets else ""), fontsize=10)
    ax.legend(fontsize=7)
    return _save(figure, path)


def plot_mse_energy(chips: pd.DataFrame, path: Path) -> Path:
    """Test MSE against energy per inference, one panel per target: each alpha a point (on-chip
    MSE against on-target energy, error bars the std over folds in both) per gain, and hollow
    the same MSE at the SNN's memory-inclusive estimate; the CNN's float MSE at its compute-only
    and memory-inclusive MAC energy as the reference. A target that refused the model says why."""
    import textwrap

    targets = list(dict.fromkeys(chips["target"]))
    figure = _figure(5.5 * len(targets), 4.2)
    colours = ["tab:blue", "tab:orange", "tab:green", "tab:purple"]
    for k, target in enumerate(targets):
        ax = figure.add_subplot(1, len(targets), k + 1)
        part = chips[chips["target"] == target]
        snn = part[(part["model"] == "lidar-snn") & part["onchip_mse_mean"].notna()]
        xs = []
        for i, (gain, rows) in enumerate(snn.groupby("gain")):
            colour = colours[i % len(colours)]
            ax.errorbar(rows["energy_per_frame_pj_mean"], rows["onchip_mse_mean"], xerr=rows["energy_per_frame_pj_std"].fillna(0),
                        yerr=rows["onchip_mse_std"].fillna(0), fmt="o", color=colour, capsize=3, label=f"SNN on {target}, gain {gain}")
            ax.plot(rows["memory_inclusive_pj_per_frame"], rows["onchip_mse_mean"], "o", mfc="none", color=colour,
                    label=f"SNN memory-inclusive est., gain {gain}")
            for row in rows.itertuples():
                ax.annotate(f"a={row.alpha:g}", (row.energy_per_frame_pj_mean, row.onchip_mse_mean), textcoords="offset points",
                            xytext=(4, 4), fontsize=7)
            xs += list(rows["energy_per_frame_pj_mean"]) + list(rows["memory_inclusive_pj_per_frame"])
        cnn = part[part["model"] == "lidar-cnn"]
        if len(cnn):
            c = cnn.iloc[0]
            for x, marker, label in ((c["compute_only_pj_per_frame"], "D", "CNN compute-only (MACs)"),
                                     (c["memory_inclusive_pj_per_frame"], "s", "CNN memory-inclusive (MACs)")):
                ax.errorbar([x], [c["test_mse_mean"]], yerr=[0 if pd.isna(c["test_mse_std"]) else c["test_mse_std"]], fmt=marker,
                            color="k", mfc="none" if marker == "s" else "k", capsize=3, label=label)
                xs.append(x)
        refused = part[(part["model"] == "lidar-snn") & part["onchip_mse_mean"].isna() & (part["reason"] != "")]
        if len(snn) == 0 and len(refused):
            ax.text(0.5, 0.5, "\n".join(textwrap.wrap(f"{target} cannot take the SNN: {refused['reason'].iloc[0]}", 40)),
                    transform=ax.transAxes, ha="center", va="center", fontsize=8, color="tab:red")
        finite = [x for x in xs if pd.notna(x)]
        if finite and min(finite) > 0:
            ax.set_xscale("log")
        ax.set_xlabel("energy per inference (pJ per frame)")
        ax.set_ylabel("test MSE (SNN: on-chip; CNN: float)")
        ax.set_title(f"{target}: accuracy against energy", fontsize=10)
        if ax.get_legend_handles_labels()[0]:
            ax.legend(fontsize=6)
    return _save(figure, path)


def plot_spurious(table: pd.DataFrame, path: Path) -> Path:
    """Spurious and missed output spikes per channel and frame against alpha (Figs. 6-8)."""
    figure = _figure(6.0, 4.0)
    ax = figure.add_subplot()
    _cnn_band(ax, table, "spurious_rate")
    for gain, snn in table[table["model"] == "lidar-snn"].groupby("gain"):
        (line,) = ax.plot(snn["alpha"], snn["spurious_rate"], "o-", label=f"spurious, gain {gain}")
        ax.plot(snn["alpha"], snn["missed_rate"], "s--", color=line.get_color(), label=f"missed, gain {gain}")
    ax.set_xlabel("LIF membrane decay alpha")
    ax.set_ylabel("fraction of channel-frames (CNN: by sign)")
    ax.set_title("Output spikes that disagree with the labels", fontsize=10)
    ax.legend(fontsize=8)
    return _save(figure, path)


def plot_ops(table: pd.DataFrame, path: Path) -> Path:
    """Bars: SNN SOPs per frame per alpha and gain, the CNN's MACs per frame (log scale, Fig. 9)."""
    figure = _figure(7.0, 4.0)
    ax = figure.add_subplot()
    snn = table[table["model"] == "lidar-snn"]
    gains = sorted(snn["gain"].unique())
    alphas = sorted(snn["alpha"].unique())
    width = 0.8 / max(len(gains), 1)
    for i, gain in enumerate(gains):
        part = snn[snn["gain"] == gain].set_index("alpha").reindex(alphas)
        ax.bar(np.arange(len(alphas)) + (i - (len(gains) - 1) / 2) * width, part["synaptic_ops_per_frame"].clip(lower=1), width, label=f"SNN SOPs, gain {gain}")
    labels = [f"{a:g}" for a in alphas]
    cnn = table[table["model"] == "lidar-cnn"]
    if len(cnn):
        ax.bar([len(alphas)], [cnn["synaptic_ops_per_frame"].iloc[0]], 0.8, color="k", label="CNN MACs")
        labels.append("CNN")
    ax.set_xticks(range(len(labels)), labels)
    ax.set_yscale("log")
    ax.set_xlabel("alpha")
    fc2 = table["fc2_macs_per_frame"].dropna()
    ax.set_ylabel("ops per frame (FC2 excluded)")
    ax.set_title(f"Operations per inference; FC2 adds {fc2.iloc[0]:g} MACs in both" if len(fc2) else "Operations per inference")
    ax.legend(fontsize=8)
    return _save(figure, path)


def _read_trace(trace: Path, name: str | None, runs_csv: Path) -> tuple[str, np.ndarray, np.ndarray]:
    """(sequence name, output, label) of a trace file: ``name``, or its first sequence when None."""
    try:
        with np.load(trace, allow_pickle=False) as archive:
            if name is None:
                name = min(k[len("output_"):] for k in archive.files if k.startswith("output_"))
            return name, archive[f"output_{name}"].astype(float), archive[f"label_{name}"].astype(float)
    except (OSError, ValueError, KeyError, EOFError, zipfile.BadZipFile) as exc:
        raise SnnmapError(f"{trace}: not a readable trace file ({type(exc).__name__}); restore it, or delete its line from "
                          f"{runs_csv} and rerun 'snnmap sweep' with the same -o to redo the run") from None


def plot_traces(results: Path, runs: pd.DataFrame, table: pd.DataFrame, gain: str, path: Path) -> Path | None:
    """Outputs on the first test sequence of the lowest fold for the largest alpha, the best
    alpha and the CNN, against the label; spurious output spikes marked (Figs. 6-8)."""
    snn = table[(table["model"] == "lidar-snn") & (table["gain"] == gain)]
    if snn.empty:
        return None
    best = float(snn.loc[best_alpha_index(snn), "alpha"])
    largest = float(snn["alpha"].max())
    fold = int(runs["fold"].min())
    wanted = [(f"SNN alpha {largest:g}", "lidar-snn", largest)] if largest != best else []
    wanted += [(f"SNN alpha {best:g} (best)", "lidar-snn", best), ("CNN", "lidar-cnn", None)]
    panels = []
    for title, model, alpha in wanted:
        pick = runs[(runs["model"] == model) & (runs["fold"] == fold)]
        if model == "lidar-snn":
            pick = pick[(pick["gain"].astype(str) == gain) & np.isclose(pick["alpha"].astype(float), alpha)]
        if len(pick):
            trace = results / str(pick["trace_file"].iloc[0])
            if not trace.is_file():
                raise SnnmapError(f"{trace}: the trace file that runs.csv lists is missing; restore it, or delete its line from "
                                  f"{results / 'runs.csv'} and rerun 'snnmap sweep' with the same -o to redo the run")
            panels.append((title, trace))
    if not panels:
        return None
    figure = _figure(10.0, 2.2 * len(panels))
    name = None
    for row, (title, trace) in enumerate(panels):
        name, output, label = _read_trace(trace, name, results / "runs.csv")
        for col, channel in enumerate(("right", "left")):
            ax = figure.add_subplot(len(panels), 2, 2 * row + col + 1)
            frames = np.arange(len(label))
            ax.step(frames, label[:, col], where="post", color="k", lw=1.2, label="label")
            ax.step(frames, output[:, col], where="post", color="tab:blue", lw=0.9, alpha=0.8, label="output")
            wrong = (output[:, col] > 0) & (label[:, col] < 0)
            ax.plot(frames[wrong], output[wrong, col], "rx", ms=4, label="spurious")
            ax.set_ylim(-1.3, 1.3)
            ax.set_title(f"{title}: {channel} motor, {name}", fontsize=8)
            ax.set_ylabel("command (+1 forward, -1 back)", fontsize=7)
            if row == len(panels) - 1:
                ax.set_xlabel("frame (10 per s)", fontsize=7)
            ax.tick_params(labelsize=7)
            if row == 0 and col == 0:
                ax.legend(fontsize=6, loc="lower right")
    return _save(figure, path)
