"""Figures of the ``live_trust`` page: exemplar runs, AUROCs with run-bootstrap intervals, reliability curves."""
from __future__ import annotations

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
import pandas as pd  # noqa: E402
from matplotlib.figure import Figure  # noqa: E402

from analysis.live.trust import CORRUPTED, EVENTS, TRACKER_NAMES, signal_label  # noqa: E402
from runners.vocabulary import Branch  # noqa: E402

IDS = {"exemplars": "fig-live-trust-exemplars", "auroc": "fig-live-trust-auroc",
       "auroc_loss": "fig-live-trust-auroc-loss", "reliability": "fig-live-trust-reliability",
       "tbl_auroc": "tbl-live-trust-auroc", "tbl_auroc_loss": "tbl-live-trust-auroc-loss",
       "tbl_silent": "tbl-live-trust-silent", "tbl_inputs": "tbl-live-trust-inputs",
       "tbl_reliability": "tbl-live-trust-reliability"}
BRANCH_ORDER = [CORRUPTED, Branch.IMAGE_SPACE.value, Branch.GEOMETRY_AWARE.value, Branch.COMPOUND.value,
                Branch.CLEAN.value]


NOTHING_READ = "no run records were read (run the live study pages first: this page tracks nothing)"


def _empty_figure(message: str = NOTHING_READ) -> Figure:
    """A figure that says why it is empty (missing data is shown as missing, never drawn as zero)."""
    fig, ax = plt.subplots(figsize=(6, 1.5))
    ax.text(0.5, 0.5, message, ha="center", va="center", wrap=True)
    ax.set_axis_off()
    return fig


def _mark_empty(ax, method: str, sequence: str, reason: str = "") -> None:
    """An empty grid cell says why: a tracker with no run read on a sequence (not in that study's grid, or no
    run of it the runner called OK) is missing there, not a flat line or an axis of nothing."""
    name = TRACKER_NAMES.get(method, method)
    ax.text(0.5, 0.5, reason or f"no run of {name}\nread on {sequence}", ha="center", va="center", fontsize=9,
            color="0.35", transform=ax.transAxes)
    ax.set_title(f"{name} on {sequence}", fontsize=9)
    ax.set_xticks([])
    ax.set_yticks([])


def best_signals(aurocs: pd.DataFrame, event: str = "worst") -> dict[tuple[str, str], str]:
    """(sequence, method) -> the signal with the highest AUROC for ``event`` over the corrupted runs."""
    data = aurocs[(aurocs["event"] == event) & (aurocs["branch"] == CORRUPTED) & aurocs["auroc"].notna()]
    return {key: group.sort_values("auroc").iloc[-1]["signal"] for key, group in data.groupby(["sequence", "method"])}


def exemplar_runs(frames: pd.DataFrame) -> pd.DataFrame:
    """Per tracker, the corrupted run whose frames are split most evenly between its worst decile and the rest
    (where a signal has something to separate; ties: more silent-drift frames, then the run id)."""
    corrupted = frames[(frames["branch"] != Branch.CLEAN.value) & frames["worst"].notna()]
    if corrupted.empty:
        return pd.DataFrame()
    per_run = corrupted.assign(silent=(corrupted["worst"] == 1) & corrupted["healthy"]).groupby(
        ["method", "run_id"]).agg(n_worst=("worst", "sum"), n=("worst", "size"), silent=("silent", "sum")).reset_index()
    per_run["balance"] = np.minimum(per_run["n_worst"], per_run["n"] - per_run["n_worst"])
    return per_run.sort_values(["method", "balance", "silent", "run_id"], ascending=[True, False, False, True]).groupby(
        "method").head(1).reset_index(drop=True)


def figure_exemplars(frames: pd.DataFrame, aurocs: pd.DataFrame) -> Figure:
    """Per tracker (column): its best signal over time (top) and its local error with the worst-decile
    threshold (bottom); frames the tracker did not call OK are shaded, worst-decile frames it called OK are red."""
    chosen = exemplar_runs(frames) if not frames.empty else pd.DataFrame()
    if chosen.empty:
        return _empty_figure()
    best = best_signals(aurocs)
    n = max(len(chosen), 1)
    fig, axes = plt.subplots(2, n, figsize=(4.2 * n, 5.2), sharex="col", squeeze=False, layout="tight")
    for column, row in enumerate(chosen.to_dict("records")):
        run = frames[frames["run_id"] == row["run_id"]].sort_values("frame")
        signal = best.get((run["sequence"].iloc[0], row["method"]), "n_inliers")
        top, bottom = axes[0, column], axes[1, column]
        top.plot(run["frame"], run[signal], color="tab:blue")
        top.set_ylabel(signal_label(signal))
        bottom.plot(run["frame"], run["local_error"], color="black", marker=".", lw=1)
        bottom.axhline(run["threshold"].iloc[0], color="tab:red", ls="--", lw=1, label="clean 90th percentile")
        silent = run[(run["worst"] == 1) & run["healthy"]]
        bottom.scatter(silent["frame"], silent["local_error"], color="tab:red", zorder=3, label="silent drift")
        for ax in (top, bottom):
            for frame in run.loc[~run["healthy"], "frame"]:
                ax.axvspan(frame - 0.5, frame + 0.5, color="0.85", lw=0)
        condition = f"{run['condition'].iloc[0]} s{int(run['severity'].iloc[0])} seed {int(run['seed'].iloc[0])}"
        top.set_title(f"{TRACKER_NAMES.get(row['method'], row['method'])}\n{run['sequence'].iloc[0]}, {condition}",
                      fontsize=9)
        bottom.set_xlabel("frame")
        bottom.set_ylabel("local error (RPE, m)")
        bottom.legend(fontsize=7)
    return fig


def figure_aurocs(aurocs: pd.DataFrame, event: str = "worst") -> Figure:
    """AUROC per signal with its run-bootstrap interval; rows sequences, columns trackers, markers branches."""
    if aurocs.empty:
        return _empty_figure()
    data = aurocs[aurocs["event"] == event]
    sequences, methods = sorted(data["sequence"].unique()), sorted(data["method"].unique())
    fig, axes = plt.subplots(max(len(sequences), 1), max(len(methods), 1), squeeze=False,
                             figsize=(4.2 * max(len(methods), 1), 3.2 * max(len(sequences), 1)), layout="tight")
    branches = [b for b in BRANCH_ORDER if b in set(data["branch"])]
    legend_ax = None
    for i, sequence in enumerate(sequences):
        for j, method in enumerate(methods):
            ax = axes[i, j]
            cell = data[(data["sequence"] == sequence) & (data["method"] == method)]
            if cell.empty:  # the AUROC table has a row for every tracker and sequence of the frames read
                _mark_empty(ax, method, sequence)
                continue
            legend_ax = legend_ax if legend_ax is not None else ax
            signals = list(dict.fromkeys(cell["signal"]))
            for k, branch in enumerate(branches):
                part = cell[cell["branch"] == branch].set_index("signal").reindex(signals)
                x = np.arange(len(signals)) + (k - (len(branches) - 1) / 2) * 0.15
                ax.errorbar(x, part["auroc"], yerr=[part["auroc"] - part["low"], part["high"] - part["auroc"]],
                            fmt="o", ms=4, capsize=2, label=branch)
            ax.axhline(0.5, color="0.5", ls=":", lw=1)
            ax.set_ylim(-0.02, 1.02)
            ax.set_xticks(range(len(signals)), [signal_label(s) for s in signals], rotation=35, ha="right",
                          fontsize=7)
            ax.set_title(f"{TRACKER_NAMES.get(method, method)} on {sequence}", fontsize=9)
            ax.set_ylabel(f"AUROC: {EVENTS[event]}", fontsize=8)
    if legend_ax is not None:
        legend_ax.legend(fontsize=7, loc="lower right")
    return fig


def figure_reliability(table: pd.DataFrame, frames: pd.DataFrame | None = None) -> Figure:
    """Median (solid) and 90th-percentile (dashed) local error per signal bin (low signal -> high signal).

    ``frames`` (the page's per-frame table) tells an empty cell's two causes apart: no run read, or runs whose
    frames had too few local errors to bin."""
    read = set() if frames is None or frames.empty else set(zip(frames["sequence"], frames["method"]))
    if table.empty and not read:
        return _empty_figure()
    drawn = set(zip(table["sequence"], table["method"])) if not table.empty else set()
    sequences, methods = sorted({s for s, _ in drawn | read}), sorted({m for _, m in drawn | read})
    fig, axes = plt.subplots(max(len(sequences), 1), max(len(methods), 1), squeeze=False,
                             figsize=(4.2 * max(len(methods), 1), 3.0 * max(len(sequences), 1)), layout="tight")
    for i, sequence in enumerate(sequences):
        for j, method in enumerate(methods):
            ax = axes[i, j]
            if (sequence, method) not in drawn:
                _mark_empty(ax, method, sequence, "runs read, but too few frames\nwith a local error to bin"
                            if (sequence, method) in read else "")
                continue
            cell = table[(table["sequence"] == sequence) & (table["method"] == method)]
            for number, (signal, part) in enumerate(cell.groupby("signal", sort=True)):
                color = f"C{number}"
                ax.plot(part["bin"], part["error_q50"], color=color, marker="o", ms=3, label=signal_label(signal))
                ax.plot(part["bin"], part["error_q90"], color=color, ls="--", lw=1)
            ax.set_yscale("log")
            ax.set_xlabel("signal bin (quantiles, low -> high)", fontsize=8)
            ax.set_ylabel("local error (m)", fontsize=8)
            ax.set_title(f"{TRACKER_NAMES.get(method, method)} on {sequence}", fontsize=9)
            ax.legend(fontsize=6)
    return fig
