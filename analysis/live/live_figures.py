"""Live-study statistics and figures: the paper's functions re-parameterised for the two embedded trackers.

``analysis.archive.statistics`` computes dAPE, win counts and Spearman rho for the archive's learned pair
(DPVO, DROID-SLAM). The live study pairs two other trackers, so ``paired_delta_live`` and
``severity_correlations_live`` call those same functions with tracker ``a`` in DPVO's slot and ``b``
in DROID's slot and rename the result back: dAPE = APE_a - APE_b, > 0 favours ``b``. They run on the
seed-aggregated table (``analysis.live.bootstrap.seed_aggregated_table``: conditional metrics averaged over
valid seeds); valid-run rates use the per-seed table (every seed is an attempt, crashes included).
"""
from __future__ import annotations

import os
from dataclasses import dataclass
from typing import Any, Iterable, Mapping

import matplotlib

matplotlib.use(os.environ.get("MPLBACKEND", "Agg"))
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
import pandas as pd  # noqa: E402
from matplotlib.figure import Figure  # noqa: E402

from analysis.archive import statistics as st  # noqa: E402
from analysis.archive.archive_layout import Method  # noqa: E402
from analysis.core.figure_style import BRANCH_LABEL, jitter  # noqa: E402
from analysis.live.bootstrap import (  # noqa: E402
    MIN_UNITS_FOR_INTERVAL,
    delta_intervals,
    resample_cells,
    rho_intervals,
    seed_aggregated_table,
    win_count_intervals,
)
from analysis.live.repeats import distinct_runs, distinct_seeds, mark_identical_repeats, repeat_summary  # noqa: E402
from analysis.live.time_coverage import coverage_summary  # noqa: E402
from runners.synthetic_scene import Route  # noqa: E402
from runners.vocabulary import SYNTHETIC_BRANCHES, Branch  # noqa: E402

CORRUPTED = tuple(b.value for b in SYNTHETIC_BRANCHES)
BRANCHES = (Branch.CLEAN.value, *CORRUPTED)
TICK_LABEL = {"clean": "clean", "image_space": "image-\nspace", "geometry_aware": "geometry-\naware",
              "compound": "compound"}
COLORS = ("tab:blue", "tab:orange", "tab:green", "tab:red")
MARKERS = ("o", "D", "s", "^")
SEQUENCE_TAGS = {"synthetic_courtyard": "synthetic", "kitti_07_head160": "kitti07", "tum_fr1_xyz_head90": "tumfr1"}
_SLOTS = (Method.DPVO.value, Method.DROID.value)


def figure_tag(sequence: str, scene: Mapping[str, Any] | None = None) -> str:
    """Short [a-z0-9] tag of a sequence for figure / table ids (``fig-live-<tag>-...``); a synthetic scene on a
    route other than the default adds the route (``syntheticfigureeight``), so the long page and the default
    page, both on the procedural courtyard, never write each other's figures."""
    tag = SEQUENCE_TAGS.get(sequence) or "".join(ch for ch in sequence.lower() if ch.isalnum())
    if not tag:
        raise ValueError(f"sequence {sequence!r} gives an empty figure tag")
    route = (scene or {}).get("route", Route.DRIVE.value)
    return tag if Route(route) is Route.DRIVE else tag + "".join(ch for ch in route if ch.isalnum())


def _to_slots(table: pd.DataFrame, method_a: str, method_b: str) -> pd.DataFrame:
    rows = table[table["method"].isin([method_a, method_b])].copy()
    rows["method"] = rows["method"].map({method_a: _SLOTS[0], method_b: _SLOTS[1]})
    return rows


def paired_delta_live(aggregated: pd.DataFrame, method_a: str, method_b: str,
                      metric: str = "ape_rmse") -> pd.DataFrame:
    """``statistics.paired_delta`` for (a, b): columns ape_a, ape_b (named by tracker), delta, winner."""
    branches = tuple(Branch(b) for b in BRANCHES)
    paired = st.paired_delta(_to_slots(aggregated, method_a, method_b), metric, branches=branches)
    winner = paired["winner"].map({_SLOTS[0]: method_a, _SLOTS[1]: method_b, "tie": "tie"})
    return paired.rename(columns={"ape_dpvo": f"ape_{method_a}", "ape_droid": f"ape_{method_b}"}).assign(winner=winner)


def win_counts_live(paired: pd.DataFrame, method_a: str, method_b: str) -> pd.DataFrame:
    """``statistics.win_counts`` of a ``paired_delta_live`` frame, columns ``<a>_wins`` / ``<b>_wins``."""
    back = paired.assign(winner=paired["winner"].map({method_a: _SLOTS[0], method_b: _SLOTS[1], "tie": "tie"}))
    return st.win_counts(back).rename(columns={"dpvo_wins": f"{method_a}_wins", "droid_wins": f"{method_b}_wins"})


def severity_correlations_live(aggregated: pd.DataFrame, method_a: str, method_b: str,
                               metric: str = "ape_rmse") -> pd.DataFrame:
    """``statistics.severity_correlations`` (geometry-aware vs compound curves) for both trackers."""
    rho = st.severity_correlations(_to_slots(aggregated, method_a, method_b), metric,
                                   methods=(Method.DPVO, Method.DROID))
    return rho.assign(method=rho["method"].map({_SLOTS[0]: method_a, _SLOTS[1]: method_b}))


def conditional_summary(table: pd.DataFrame) -> pd.DataFrame:
    """Median conditional APE and RPE (valid runs) per branch and tracker, with the valid-run count."""
    valid = table[table["valid"].astype("boolean").fillna(False).astype(bool)]
    grouped = valid.groupby(["branch", "method"], observed=True)
    return pd.DataFrame({"n_valid": grouped.size(), "median_ape": grouped["ape_rmse"].median(),
                         "median_rpe": grouped["rpe_rmse"].median(),
                         "max_ape": grouped["ape_rmse"].max()}).reset_index()


@dataclass
class LivePageData:
    """Every table a live page shows, computed from one per-seed run table."""

    table: pd.DataFrame
    aggregated: pd.DataFrame
    rates: pd.DataFrame
    conditional: pd.DataFrame
    paired: pd.DataFrame
    wins: pd.DataFrame
    rho: pd.DataFrame
    delta_ci: pd.DataFrame
    wins_ci: pd.DataFrame
    rho_ci: pd.DataFrame
    coverage: pd.DataFrame
    method_a: str
    method_b: str
    repeats: pd.DataFrame | None = None  # per branch x tracker: runs, byte-identical repeats, distinct runs


def live_page_data(table: pd.DataFrame, method_a: str, method_b: str, *, n_boot: int = 1000,
                   rng_seed: int = 0, ci: float = 0.95) -> LivePageData:
    """Valid rates, conditional metrics, paired dAPE + wins + rho (paper functions) and their seed CIs.

    Byte-identical repeats (``analysis.live.repeats``) are counted once (``data.table`` holds the distinct runs,
    ``data.repeats`` how many were set aside) and the bootstrap resamples only the seeds that vary.
    """
    marked = mark_identical_repeats(table)
    table = distinct_runs(marked)
    aggregated = seed_aggregated_table(table)
    paired = paired_delta_live(aggregated, method_a, method_b)
    boot = resample_cells(distinct_seeds(marked, (method_a, method_b)), (method_a, method_b), n_boot=n_boot,
                          rng_seed=rng_seed, ci=ci)
    return LivePageData(
        table=table, aggregated=aggregated, repeats=repeat_summary(marked),
        rates=st.valid_run_rate(table, st.Denominator.INCLUDING_CRASHES),
        conditional=conditional_summary(table), paired=paired, wins=win_counts_live(paired, method_a, method_b),
        rho=severity_correlations_live(aggregated, method_a, method_b),
        delta_ci=delta_intervals(boot, method_a, method_b), wins_ci=win_count_intervals(boot, method_a, method_b),
        rho_ci=rho_intervals(boot, st.GEOMETRY_TO_COMPOUND), coverage=coverage_summary(table),
        method_a=method_a, method_b=method_b)


# What a finding says where the seed bootstrap has nothing to resample (analysis.live.bootstrap).
NO_INTERVAL = (f"no interval: fewer than {MIN_UNITS_FOR_INTERVAL} distinct seeds in a setting; "
               "`--grid full` repeats each setting")


def findings_markdown(data: LivePageData) -> str:
    """The page's key numbers as markdown bullet points (every number taken from ``data``)."""
    a, b = data.method_a, data.method_b
    lines = []
    if data.repeats is not None and data.repeats["n_identical_repeats"].sum():
        lines.append(f"- {int(data.repeats['n_identical_repeats'].sum())} of {int(data.repeats['n_runs'].sum())} "
                     "runs are byte-identical repeats of another seed's run on the same input: counted once, "
                     "never resampled as independent")
    for row in data.rates.itertuples():
        lines.append(f"- {BRANCH_LABEL.get(row.branch, row.branch)}, {row.method}: valid in "
                     f"{row.n_valid} of {row.n_attempts} attempts ({row.rate:.0%})")
    for row in data.wins_ci[data.wins_ci["n_paired"] > 0].itertuples():
        interval = (f"95% seed-bootstrap interval of {b}'s wins: {row.wins_b_ci_low:.0f}-{row.wins_b_ci_high:.0f}"
                    if np.isfinite(row.wins_b_ci_low) else NO_INTERVAL)
        lines.append(f"- {BRANCH_LABEL.get(row.branch, row.branch)}: {a} lower APE in {row.wins_a} and {b} in "
                     f"{row.wins_b} of {row.n_paired} paired settings ({interval})")
    for row in data.rho_ci.itertuples():
        if np.isfinite(row.rho):
            interval = (f"interval {row.rho_ci_low:.2f} to {row.rho_ci_high:.2f}" if np.isfinite(row.rho_ci_low)
                        else NO_INTERVAL)
            lines.append(f"- {row.method}: Spearman rho({row.geometry_condition}, {row.compound_condition}) = "
                         f"{row.rho:.2f} over {row.n_severities} severities ({interval})")
    return "\n".join(lines) if lines else "- no run records yet"


# --------------------------------------------------------------------------------------------- figures
def _style(methods: Iterable[str]) -> dict[str, tuple[str, str]]:
    return {m: (COLORS[i % len(COLORS)], MARKERS[i % len(MARKERS)]) for i, m in enumerate(methods)}


def page_methods(data: LivePageData) -> list[str]:
    """Every tracker of the page, the compared pair first: the per-tracker panels draw what the tables list.

    Only the paired statistics (dAPE, wins, rho) are limited to the pair; a figure of rates or coverage that
    dropped a third tracker would contradict the table printed under it.
    """
    others = [m for m in dict.fromkeys(data.table["method"]) if m not in (data.method_a, data.method_b)]
    return [data.method_a, data.method_b, *sorted(others)]


def _offsets(n_methods: int, width: float) -> np.ndarray:
    """Centres of ``n_methods`` side-by-side groups of ``width`` each around a category's tick."""
    return (np.arange(n_methods) - (n_methods - 1) / 2) * width


def figure_failure(data: LivePageData) -> Figure:
    """Valid-run rate per branch, then conditional APE and RPE of the valid runs, per tracker."""
    methods = page_methods(data)
    style = _style(methods)
    fig, axes = plt.subplots(1, 3, figsize=(14.5, 3.8), layout="tight")
    branches = [b for b in BRANCHES if b in set(data.rates["branch"])]
    width = 0.8 / len(methods)
    offsets = _offsets(len(methods), width)
    for i, method in enumerate(methods):
        sub = data.rates[data.rates["method"] == method].set_index("branch").reindex(branches)
        x = np.arange(len(branches)) + offsets[i]
        axes[0].bar(x, sub["rate"].fillna(0), width, color=style[method][0], label=method)
        for xi, (nv, na) in zip(x, zip(sub["n_valid"], sub["n_attempts"])):
            if pd.notna(na):
                axes[0].text(xi, 1.02, f"{int(nv)}/{int(na)}", ha="center", fontsize=7, rotation=90)
    axes[0].set(xticks=range(len(branches)), xticklabels=[TICK_LABEL[b] for b in branches], ylim=(0, 1.25),
                ylabel="valid-run rate", title="(a) failure: valid runs / attempts")
    valid = data.table[data.table["valid"].astype("boolean").fillna(False).astype(bool)]
    for ax, metric, title in ((axes[1], "ape_rmse", "(b) conditional APE"), (axes[2], "rpe_rmse", "(c) conditional RPE")):
        for i, method in enumerate(methods):
            for j, branch in enumerate(branches):
                values = valid[(valid["method"] == method) & (valid["branch"] == branch)][metric].dropna()
                x = j + offsets[i] + jitter(len(values), 0.3 * width, seed=j)
                ax.scatter(x, values, s=10, alpha=0.6, color=style[method][0], marker=style[method][1],
                           label=method if j == 0 else None)
        ax.set(xticks=range(len(branches)), xticklabels=[TICK_LABEL[b] for b in branches], yscale="log",
               ylabel=f"{metric.split('_')[0].upper()} RMSE [m]", title=title)
    for ax in axes:
        ax.tick_params(axis="x", labelsize=9)
    # one legend for the three panels, beside them: inside (a) it hid the bars of the first branch
    axes[2].legend(fontsize=8, loc="upper left", bbox_to_anchor=(1.02, 1.0))
    return fig


def figure_selection(data: LivePageData) -> Figure:
    """dAPE = APE_a - APE_b per paired setting with its seed-bootstrap interval, by branch, with win counts."""
    a, b = data.method_a, data.method_b
    fig, ax = plt.subplots(figsize=(8, 4), layout="tight")
    branches = [br for br in CORRUPTED if br in set(data.delta_ci["branch"])]
    for j, branch in enumerate(branches):
        rows = data.delta_ci[data.delta_ci["branch"] == branch]
        x = j + jitter(len(rows), 0.25, seed=j)
        err = np.vstack([rows["delta"] - rows["delta_ci_low"], rows["delta_ci_high"] - rows["delta"]])
        colors = np.where(rows["delta"] > 0, COLORS[1], COLORS[0])
        ax.errorbar(x, rows["delta"], yerr=np.clip(err, 0, None), fmt="none", ecolor="0.6", elinewidth=0.8)
        ax.scatter(x, rows["delta"], c=colors, s=16, zorder=3)
    labels = []
    for branch in branches:
        w = data.wins_ci.set_index("branch").loc[branch]
        labels.append(f"{BRANCH_LABEL[branch]}\n{a} {w.wins_a}/{w.n_paired}, {b} {w.wins_b}/{w.n_paired}")
    ax.axhline(0, color="k", lw=0.8)
    ax.set(xticks=range(len(branches)), xticklabels=labels, ylabel=f"dAPE = APE({a}) - APE({b}) [m]",
           xlim=(-0.6, max(len(branches), 1) - 0.4),
           title=f"dAPE > 0 favours {b}; " + ("bars: 95% seed-bootstrap intervals"
                                             if data.delta_ci["delta_ci_low"].notna().any()
                                             else f"no intervals (fewer than {MIN_UNITS_FOR_INTERVAL} seeds)"))
    return fig


def figure_correlations(data: LivePageData) -> Figure:
    """Spearman rho between geometry-aware and compound severity curves per tracker, with intervals."""
    methods = [data.method_a, data.method_b]
    style = _style(methods)
    fig, ax = plt.subplots(figsize=(6, 3.5), layout="tight")
    pairs = list(dict.fromkeys(data.rho_ci["geometry_condition"])) if len(data.rho_ci) else []
    for i, method in enumerate(methods):
        rows = data.rho_ci[data.rho_ci["method"] == method].set_index("geometry_condition").reindex(pairs)
        x = np.arange(len(pairs)) + (i - 0.5) * 0.25
        err = np.vstack([rows["rho"] - rows["rho_ci_low"], rows["rho_ci_high"] - rows["rho"]])
        ax.errorbar(x, rows["rho"], yerr=np.clip(np.nan_to_num(err), 0, None), fmt=style[method][1],
                    color=style[method][0], label=method, capsize=3)
    ax.axhline(0, color="k", lw=0.8)
    ax.set(xticks=range(len(pairs)), xticklabels=[f"{g}\nvs {st.GEOMETRY_TO_COMPOUND[g]}" for g in pairs],
           ylim=(-1.1, 1.1), ylabel="Spearman rho", title="severity-curve agreement (descriptive)")
    ax.legend(fontsize=8)
    return fig


def figure_coverage(data: LivePageData) -> Figure:
    """Time-supported coverage and longest untracked share per run, by branch and tracker."""
    methods = page_methods(data)
    style = _style(methods)
    fig, axes = plt.subplots(1, 2, figsize=(12, 3.6), layout="tight")
    rows = data.table[data.table["time_coverage"].notna()]
    branches = [b for b in BRANCHES if b in set(rows["branch"])]
    width = 0.8 / len(methods)
    offsets = _offsets(len(methods), width)
    for ax, column, title in ((axes[0], "time_coverage", "(a) time-supported coverage"),
                              (axes[1], "longest_untracked_share", "(b) longest untracked span / duration")):
        for i, method in enumerate(methods):
            for j, branch in enumerate(branches):
                values = rows[(rows["method"] == method) & (rows["branch"] == branch)][column]
                x = j + offsets[i] + jitter(len(values), 0.3 * width, seed=j)
                ax.scatter(x, values, s=10, alpha=0.6, color=style[method][0], marker=style[method][1],
                           label=method if j == 0 else None)
        ax.set(xticks=range(len(branches)), xticklabels=[TICK_LABEL[b] for b in branches], ylim=(-0.05, 1.05),
               title=title)
    axes[1].legend(fontsize=8, loc="upper left", bbox_to_anchor=(1.02, 1.0))  # beside the panels, over no point
    return fig


# ----------------------------------------------------------------------------------- temporal coherence
def coherence_comparison(per_frame: LivePageData, coherent: LivePageData) -> pd.DataFrame:
    """Per (branch, family, severity): dAPE and validity under per-frame vs temporally coherent corruption."""
    keys = ["branch", "condition", "severity"]
    a, b = per_frame.method_a, per_frame.method_b
    columns = keys + ["delta", "delta_ci_low", "delta_ci_high"]
    # An empty table (no run, no paired setting) can come with float key columns: one key type for every merge.
    key_types = {"branch": str, "condition": str, "severity": "Int64"}
    both = coherent.table[keys].drop_duplicates().astype(key_types)
    for label, data in (("per_frame", per_frame), ("coherent", coherent)):
        deltas = data.delta_ci[columns].astype(key_types)
        both = both.merge(deltas.rename(columns={c: f"{c}_{label}" for c in columns[3:]}), on=keys, how="left")
    for label, data in (("per_frame", per_frame), ("coherent", coherent)):
        rates = (data.table.assign(valid_bool=data.table["valid"].astype("boolean").fillna(False).astype(bool))
                 .groupby(keys + ["method"], observed=True)["valid_bool"].mean().unstack("method"))
        rates = rates.reindex(columns=[a, b]).rename(columns={a: f"valid_{a}_{label}", b: f"valid_{b}_{label}"})
        rates = rates.reset_index().astype(key_types)
        both = both.merge(rates, on=keys, how="left")
    sign = lambda v: np.sign(v).where(v.notna())  # noqa: E731
    both["winner_changes"] = (sign(both["delta_per_frame"]) != sign(both["delta_coherent"])) \
        & both["delta_per_frame"].notna() & both["delta_coherent"].notna()
    return both.sort_values(keys).reset_index(drop=True)


def coherence_wins(per_frame: LivePageData, coherent: LivePageData) -> pd.DataFrame:
    """Win counts per branch, per-frame vs coherent, restricted to the families the coherent grid holds."""
    families = set(zip(coherent.table["branch"], coherent.table["condition"]))
    rows = []
    for label, data in (("per_frame", per_frame), ("coherent", coherent)):
        paired = data.paired[[(br, c) in families for br, c in zip(data.paired["branch"], data.paired["condition"])]]
        rows.append(win_counts_live(paired, data.method_a, data.method_b).assign(temporal=label))
    return pd.concat(rows, ignore_index=True)


def figure_coherence(comparison: pd.DataFrame, method_a: str, method_b: str) -> Figure:
    """(a) dAPE per-frame vs coherent per setting; (b) valid-run rate per-frame vs coherent per tracker."""
    fig, axes = plt.subplots(1, 2, figsize=(11, 4.2), layout="tight")
    for i, branch in enumerate(CORRUPTED):
        rows = comparison[(comparison["branch"] == branch) & comparison["delta_per_frame"].notna()
                          & comparison["delta_coherent"].notna()]
        axes[0].scatter(rows["delta_per_frame"], rows["delta_coherent"], s=18, color=COLORS[i],
                        marker=MARKERS[i], label=BRANCH_LABEL[branch])
    finite = comparison[["delta_per_frame", "delta_coherent"]].abs().stack()
    lim = float(finite.max()) * 1.1 if len(finite) and np.isfinite(finite.max()) and finite.max() > 0 else 1.0
    axes[0].plot([-lim, lim], [-lim, lim], color="0.6", lw=0.8)
    axes[0].axhline(0, color="k", lw=0.6)
    axes[0].axvline(0, color="k", lw=0.6)
    changed = int(comparison["winner_changes"].sum())
    n_both = int((comparison["delta_per_frame"].notna() & comparison["delta_coherent"].notna()).sum())
    axes[0].set(xlim=(-lim, lim), ylim=(-lim, lim), xlabel="dAPE, per-frame corruption [m]",
                ylabel="dAPE, temporally coherent [m]",
                title=f"(a) winner changes in {changed} of {n_both} settings")
    axes[0].legend(fontsize=8)
    for i, method in enumerate((method_a, method_b)):
        axes[1].scatter(comparison[f"valid_{method}_per_frame"], comparison[f"valid_{method}_coherent"],
                        s=18, color=COLORS[i], marker=MARKERS[i], alpha=0.7, label=method)
    axes[1].plot([0, 1], [0, 1], color="0.6", lw=0.8)
    axes[1].set(xlim=(-0.05, 1.05), ylim=(-0.05, 1.05), xlabel="valid share over seeds, per-frame",
                ylabel="valid share over seeds, coherent", title="(b) failure under both temporal modes")
    axes[1].legend(fontsize=8)
    return fig


def coherence_ids(sequence: str, coherent_mode: str) -> dict[str, str]:
    """Ids of a coherence page: the sequence's ids, with the mode in them for modes other than ``fixed`` (so pages
    for several modes never overwrite each other's figures)."""
    from runners.vocabulary import TemporalMode

    mode = TemporalMode(coherent_mode)
    tag = figure_tag(sequence)
    return live_ids(tag if mode is TemporalMode.FIXED else f"{tag}-{mode.value.replace('_', '')}")


def live_ids(tag: str) -> dict[str, str]:
    """Figure and table ids of one sequence's live pages (ids are Quarto labels and file stems)."""
    names = ("failure", "selection", "correlations", "coverage", "coherence", "null", "verdicts", "trajectories")
    ids = {name: f"fig-live-{tag}-{name}" for name in names}
    ids.update({f"tbl_{name}": f"tbl-live-{tag}-{name}" for name in
                ("rates", "conditional", "delta", "wins", "rho", "coverage", "coherence", "coherence-wins")})
    return ids


def figures_out_dir(figures_dir: str | os.PathLike | None) -> str:
    """Where figures go: the given folder, else the project's ``figures/``."""
    from runners.config import FIGURES_DIR

    return str(figures_dir) if figures_dir else str(FIGURES_DIR)


def figure_inputs(table: pd.DataFrame) -> list[str]:
    """Files behind a figure: every run record and trajectory of the table (for the provenance sidecar)."""
    paths = []
    for run_dir, est in zip(table["run_dir"], table["est_path"]):
        paths.append(os.path.join(run_dir, "run.json"))
        if isinstance(est, str) and est:
            paths.append(est)
    return paths
