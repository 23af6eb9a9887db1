"""The live study's trajectories drawn (evo's plotting), and its verdicts shown against the sequence's null.

Each run's estimate is associated with the ground truth by time and aligned as the run table evaluated it
(``analysis.core.trajectory_figures.aligned_by_time``). Per tracker: its clean run and its worst valid run per
corrupted branch (highest APE ratio), so a reader sees the range from the best case to the worst that still
counted as valid. A branch where the tracker has no valid run gets an explicit "no trajectory" panel.
"""
from __future__ import annotations

import numpy as np
import pandas as pd
from matplotlib.figure import Figure

from analysis.core.degeneracy import INFORMATIVE, VALID_VERDICTS, VERDICT_COLUMN
from analysis.core.null_model import null_models
from analysis.core.trajectory_figures import VERDICT_COLOR, Estimate, Panel, aligned_by_time, small_multiples
from analysis.core.verdict_figures import figure_null, verdict_exemplars
from analysis.live.live_records import LiveGroundTruth
from runners.trajectory_io import TrajectoryFormatError, read_tum_array
from runners.vocabulary import SYNTHETIC_BRANCHES, Branch

_BRANCHES = (Branch.CLEAN.value, *(b.value for b in SYNTHETIC_BRANCHES))


def run_positions(run: pd.Series, gt: LiveGroundTruth) -> np.ndarray | None:
    """A live run's aligned positions (None: no evaluable trajectory)."""
    path, valid = run.get("est_path"), run.get("valid")
    if not isinstance(path, str) or valid is None or pd.isna(valid) or not bool(valid):
        return None
    try:
        return aligned_by_time(gt.data, read_tum_array(path))
    except (TrajectoryFormatError, FileNotFoundError):
        return None


def _label(run: pd.Series) -> str:
    severity = "" if pd.isna(run.get("severity")) else f" s{int(run['severity'])}"
    return f"{run['condition']}{severity}, seed {run['seed']}"


def _panel(run: pd.Series | None, gt: LiveGroundTruth, title: str, tracker: str) -> Panel:
    if run is None:
        return Panel(title, gt.data[:, 1:4], (Estimate(tracker, None, "tab:gray", "no valid run"),))
    verdict = run.get(VERDICT_COLUMN)
    color = VERDICT_COLOR.get(verdict, "tab:blue") if isinstance(verdict, str) else "tab:blue"
    ratio = run.get("ape_ratio", np.nan)
    subtitle = _label(run) + (f"\nAPE ratio {ratio:.2f}, {verdict}" if np.isfinite(ratio) else f"\n{run['status']}")
    return Panel(title, gt.data[:, 1:4], (Estimate(tracker, run_positions(run, gt), color, str(run["status"])),),
                 subtitle)


def tracker_panels(table: pd.DataFrame, gt: LiveGroundTruth) -> list[Panel]:
    """Per tracker: its clean run (lowest seed) and its worst valid run of every corrupted branch it ran."""
    panels = []
    for tracker, runs in table.groupby("method", sort=True):
        for branch in _BRANCHES:
            cell = runs[runs["branch"] == branch]
            if cell.empty:
                continue
            valid = cell[cell["valid"].astype("boolean").fillna(False).astype(bool)]
            if branch == Branch.CLEAN.value:
                pick = (valid if not valid.empty else cell).sort_values("seed").iloc[0]
                panels.append(_panel(pick, gt, f"{tracker}: clean", tracker))
            else:
                pick = valid.loc[valid["ape_ratio"].idxmax()] if valid["ape_ratio"].notna().any() else None
                panels.append(_panel(pick, gt, f"{tracker}: worst valid {branch.replace('_', '-')}", tracker))
    return panels


def figure_tracker_trajectories(table: pd.DataFrame, gt: LiveGroundTruth) -> Figure:
    return small_multiples(tracker_panels(table, gt), ncols=4, panel_size=3.0,
                           suptitle=f"{gt.sequence}: each tracker's clean run and its worst valid run per branch")


def figure_live_null(table: pd.DataFrame, gt: LiveGroundTruth) -> Figure:
    nulls = null_models({gt.sequence: gt.data})
    markers = {m: s for m, s in zip(sorted(set(table["method"])), "osD^v")}
    return figure_null(table, nulls, markers, title=f"{gt.sequence}: each run's APE ratio against the sequence's null")


def null_findings(table: pd.DataFrame, gt: LiveGroundTruth) -> str:
    """What this sequence's null asks of a run, and how many valid runs meet it (from the data)."""
    model = null_models({gt.sequence: gt.data}).get(gt.sequence)
    if model is None:
        return f"{gt.sequence}: too few ground-truth poses for a null."
    valid = table[table[VERDICT_COLUMN].isin(VALID_VERDICTS)]
    informative = int(valid[VERDICT_COLUMN].isin(INFORMATIVE).sum())
    return (f"On this sequence ({model.n_poses} ground-truth poses), estimates without information about the route "
            f"reach an APE ratio of {model.quantile(0.01):.3f} at their 1st percentile (straight line "
            f"{model.trivial.get('straight_line', np.nan):.3f}): a run has to score below that to show it knows the "
            f"route. {informative} of {len(valid)} valid runs do.")


def figure_live_verdicts(table: pd.DataFrame, gt: LiveGroundTruth) -> Figure:
    return verdict_exemplars(table, lambda run: gt.data[:, 1:4], lambda run: run_positions(run, gt), _label_run)


def _label_run(run: pd.Series) -> str:
    return f"{run['method']}, {_label(run)}"
