"""Drift along a sequence: each run's translation error against the distance travelled on the ground truth.

The run table's APE fits one Sim(3) to the whole estimate, which spreads the error over the route: a run that
drifts steadily and one that is uniformly noisy can score the same. Here the Sim(3) (evo's
``align(..., correct_scale=True, n=...)``) is fitted only on the poses of the first ``ALIGN_SHARE`` of the route
the run covered (from its first associated pose, at least ``MIN_ALIGN_POSES``): the estimate's frame and
monocular scale are fixed where it started, so the error at every later pose is what accumulated since, and its
growth with distance is visible (the picture KITTI's benchmark and odometry papers draw; drift is a function of
distance, not of frames or time). On a route that comes back (the figure-eight) a heading error makes the
error rise and fall again as the route passes its start, so the summary gives the error at the end, its peak
and its least-squares growth per metre after the alignment part. Distance is evo's arc length (``PoseTrajectory3D.distances``) of the whole
ground truth from the sequence's first pose, so the curves of runs that started late begin where they started.

Association is the run table's (nearest time within the convention's tolerance). A run without an evaluable
trajectory (failed, never initialised, unassociable) has no curve: it is absent from the curves, its summary row
says why and carries no numbers, and nothing is imputed. ORB-SLAM3 runs are drawn as the run table evaluated
them: its longest map only (the adapter's committed trajectory; maps are never aligned together), so a run that
lost tracking and started a new map shows the stretch of that map, from where it began.
"""
from __future__ import annotations

from dataclasses import dataclass

import matplotlib.pyplot as plt
import numpy as np
import pandas as pd
from evo.core import sync
from evo.core.geometry import GeometryException
from matplotlib.figure import Figure

from analysis.core.convention import DEFAULT_CONVENTION, EvaluationConvention
from analysis.live.live_records import LiveGroundTruth
from runners.trajectory_io import TrajectoryFormatError, read_tum_array, trajectory_from_array
from runners.vocabulary import CLEAN_CONDITION

ALIGN_SHARE = 0.1        # the Sim(3) is fitted on the first 10 % of the distance a run covered
MIN_ALIGN_POSES = 10     # ... and on at least this many poses (a Sim(3) needs three non-collinear ones)
MIN_ALIGN_SPREAD = 0.1   # ... extended until the ground truth there spans two directions (2nd / 1st singular value)
MIN_DRIFT_FRAMES = 300   # a sequence of fewer frames is too short for a drift picture (the heads: 30-160)
RUN_COLUMNS = ("run_id", "method", "branch", "condition", "severity", "seed")
CURVE_COLUMNS = (*RUN_COLUMNS, "distance_m", "error_m", "in_alignment")
SUMMARY_COLUMNS = (*RUN_COLUMNS, "status", "drift", "start_m", "end_m", "tracked_m", "end_error_m", "peak_error_m",
                   "drift_pct")
NO_TRAJECTORY = "no evaluable trajectory"


def drift_applies(gt: LiveGroundTruth, min_frames: int = MIN_DRIFT_FRAMES) -> bool:
    """Whether the sequence is long enough for the drift picture (decided by its frames, not its name)."""
    return len(gt.frame_times) >= min_frames


def route_distances(gt: np.ndarray) -> np.ndarray:
    """Arc length (m) of the ground truth at each of its poses, from its first pose (evo's ``distances``)."""
    return np.asarray(trajectory_from_array(gt).distances, dtype=float)


def run_drift(gt: np.ndarray, est: np.ndarray, convention: EvaluationConvention = DEFAULT_CONVENTION,
              align_share: float = ALIGN_SHARE, min_align_poses: int = MIN_ALIGN_POSES) -> pd.DataFrame | None:
    """Distance travelled, translation error and whether the pose was in the alignment part, per associated pose
    (None: nothing associates, too few poses to align, or a degenerate alignment)."""
    try:
        gt_sync, est_sync = sync.associate_trajectories(trajectory_from_array(gt), trajectory_from_array(est),
                                                        max_diff=convention.max_diff)
    except sync.SyncException:
        return None
    distance = np.interp(gt_sync.timestamps, gt[:, 0], route_distances(gt))
    covered = distance - distance[0]
    n_align = max(int(np.searchsorted(covered, align_share * covered[-1], side="right")), min_align_poses)
    if gt_sync.num_poses < max(min_align_poses, 3) or n_align > gt_sync.num_poses:
        return None
    n_align = well_posed_count(gt_sync.positions_xyz, n_align)
    try:
        scale = est_sync.align(gt_sync, correct_scale=True, n=n_align)[2]
    except (GeometryException, np.linalg.LinAlgError):
        return None
    error = np.linalg.norm(est_sync.positions_xyz - gt_sync.positions_xyz, axis=1)
    if not np.isfinite(scale) or scale <= 0 or not np.all(np.isfinite(error)):
        return None
    return pd.DataFrame({"distance_m": distance, "error_m": error, "in_alignment": np.arange(len(error)) < n_align})


def well_posed_count(positions: np.ndarray, n_start: int, min_spread: float = MIN_ALIGN_SPREAD) -> int:
    """The fewest leading poses, at least ``n_start``, whose positions span two directions (the second singular
    value of the centred positions at least ``min_spread`` of the first), else all of them.

    Why: on collinear positions a Sim(3) cannot fix the roll about the line, so an estimate aligned on a straight
    start swings about it wherever the route turns later, and that swing would be read as drift. Measured on the
    KITTI 07 head (its first 10 %, 9 m, is straight): ORB-SLAM3's clean runs ended 12.6 m off after 90 m when aligned
    there, against a whole-route APE of 0.32 m. A route that never turns is aligned whole (no growth is shown)."""
    for n in range(n_start, len(positions) + 1):
        singular = np.linalg.svd(positions[:n] - positions[:n].mean(axis=0), compute_uv=False)
        if singular[0] > 0 and singular[1] >= min_spread * singular[0]:
            return n
    return len(positions)


def _estimate(run: pd.Series) -> np.ndarray | None:
    path, valid = run.get("est_path"), run.get("valid")
    if not isinstance(path, str) or valid is None or pd.isna(valid) or not bool(valid):
        return None
    try:
        return read_tum_array(path)
    except (TrajectoryFormatError, FileNotFoundError):
        return None


def drift_curves(table: pd.DataFrame, gt: LiveGroundTruth,
                 convention: EvaluationConvention = DEFAULT_CONVENTION) -> pd.DataFrame:
    """One row per associated pose of every run with an evaluable trajectory (runs without one are absent)."""
    parts = []
    for _, run in table.iterrows():
        est = _estimate(run)
        curve = run_drift(gt.data, est, convention) if est is not None else None
        if curve is not None:
            parts.append(curve.assign(**{c: run.get(c) for c in RUN_COLUMNS}))
    if not parts:
        return pd.DataFrame(columns=list(CURVE_COLUMNS))
    return pd.concat(parts, ignore_index=True)[list(CURVE_COLUMNS)]


def _slope(curve: pd.DataFrame) -> float:
    """Least-squares growth of the error per metre after the alignment part (NaN with fewer than 2 poses)."""
    after = curve[~curve["in_alignment"]]
    if len(after) < 2 or np.ptp(after["distance_m"]) <= 0:
        return np.nan
    return float(np.polyfit(after["distance_m"], after["error_m"], 1)[0])


def drift_summary(table: pd.DataFrame, curves: pd.DataFrame) -> pd.DataFrame:
    """One row per run of ``table``: the distance it tracked, its error at its last pose and the error's growth
    (% of distance travelled); a run without a curve keeps its row with no numbers (missing, never zero)."""
    by_run = dict(tuple(curves.groupby("run_id", sort=False))) if len(curves) else {}
    rows = []
    for _, run in table.iterrows():
        row = {c: run.get(c) for c in RUN_COLUMNS} | {"status": run.get("status")}
        curve = by_run.get(run["run_id"])
        if curve is None:
            rows.append(row | {"drift": NO_TRAJECTORY})
            continue
        rows.append(row | {"drift": "measured", "start_m": curve["distance_m"].iloc[0],
                           "end_m": curve["distance_m"].iloc[-1],
                           "tracked_m": curve["distance_m"].iloc[-1] - curve["distance_m"].iloc[0],
                           "end_error_m": curve["error_m"].iloc[-1], "peak_error_m": curve["error_m"].max(),
                           "drift_pct": 100.0 * _slope(curve)})
    return pd.DataFrame(rows, columns=list(SUMMARY_COLUMNS))


def per_tracker_condition(summary: pd.DataFrame) -> pd.DataFrame:
    """Median over seeds per tracker and condition, with how many runs were measured out of how many ran."""
    grouped = summary.groupby(["method", "condition"], sort=True)
    out = grouped[["tracked_m", "end_error_m", "peak_error_m", "drift_pct"]].median()
    out["runs measured"] = grouped["drift"].apply(lambda s: f"{int((s != NO_TRAJECTORY).sum())} of {len(s)}")
    return out.reset_index()


def _conditions(summary: pd.DataFrame) -> list[str]:
    names = sorted(set(summary["condition"].astype(str)) - {CLEAN_CONDITION})
    return ([CLEAN_CONDITION] if CLEAN_CONDITION in set(summary["condition"]) else []) + names


def figure_drift(curves: pd.DataFrame, summary: pd.DataFrame, gt: LiveGroundTruth, ncols: int = 4) -> Figure:
    """One panel per condition: error against distance travelled, one line per run (colour: tracker; dashed:
    the alignment part); a tracker with runs but no curve says so in the panel instead of drawing anything."""
    conditions = _conditions(summary)
    trackers = sorted(set(summary["method"].astype(str)))
    colours = dict(zip(trackers, plt.rcParams["axes.prop_cycle"].by_key()["color"]))
    nrows = max(1, int(np.ceil(len(conditions) / ncols)))
    fig, axes = plt.subplots(nrows, ncols, figsize=(3.4 * ncols, 2.8 * nrows), squeeze=False, sharex=True,
                             layout="constrained")
    route_m = float(route_distances(gt.data)[-1])
    for ax, condition in zip(axes.ravel(), conditions):
        notes = []
        for tracker in trackers:
            runs = summary[(summary["condition"] == condition) & (summary["method"] == tracker)]
            drawn = curves[(curves["condition"] == condition) & (curves["method"] == tracker)]
            for index, (_, curve) in enumerate(drawn.groupby("run_id", sort=True)):
                label = tracker if index == 0 else None
                ax.plot(curve["distance_m"], curve["error_m"], color=colours[tracker], lw=1.0, label=label)
                aligned = curve[curve["in_alignment"]]
                ax.plot(aligned["distance_m"], aligned["error_m"], color=colours[tracker], lw=2.0, ls=":")
            absent = int((runs["drift"] == NO_TRAJECTORY).sum())
            if absent:
                notes.append(f"{tracker}: {absent} of {len(runs)} runs absent")
        ax.set_title(condition, fontsize=9)
        ax.set_xlim(0, route_m)
        if notes:
            ax.text(0.02, 0.97, "\n".join(notes), transform=ax.transAxes, va="top", fontsize=7, color="tab:gray")
        if ax.get_legend_handles_labels()[0]:
            ax.legend(fontsize=7, loc="lower right")
    for ax in axes.ravel()[len(conditions):]:
        ax.set_visible(False)
    for ax in axes[:, 0]:
        ax.set_ylabel("translation error [m]")
    for ax in axes[-1]:
        ax.set_xlabel("distance travelled [m]")
    fig.suptitle(f"{gt.sequence}: error against distance travelled ({route_m:.0f} m route), Sim(3) fitted on the "
                 f"first {ALIGN_SHARE:.0%} of each run (dotted)", fontsize=10)
    return fig


def drift_findings(summary: pd.DataFrame, gt: LiveGroundTruth) -> str:
    """Per tracker: median end error and growth on clean and over the corrupted conditions, runs absent."""
    route_m = float(route_distances(gt.data)[-1])
    sentences = [f"Along the {route_m:.0f} m route of {gt.sequence} (Sim(3) fitted on the first {ALIGN_SHARE:.0%} "
                 "of each run's distance, error growth = least-squares slope after it):"]
    for tracker, runs in summary.groupby("method", sort=True):
        measured = runs[runs["drift"] != NO_TRAJECTORY]
        parts = []
        for label, part in (("clean", measured[measured["condition"] == CLEAN_CONDITION]),
                            ("corrupted", measured[measured["condition"] != CLEAN_CONDITION])):
            if part.empty:
                parts.append(f"no {label} run measured")
                continue
            parts.append(f"{label} {part['end_error_m'].median():.2f} m at the end (peak "
                         f"{part['peak_error_m'].median():.2f} m) after {part['tracked_m'].median():.0f} m tracked, "
                         f"growing {part['drift_pct'].median():.1f} % of distance (median of {len(part)} runs)")
        worst = measured.loc[measured["drift_pct"].idxmax()] if measured["drift_pct"].notna().any() else None
        tail = f"; fastest growth: {worst['condition']} seed {worst['seed']}, {worst['drift_pct']:.1f} %" \
            if worst is not None else ""
        sentences.append(f"**{tracker}**: " + "; ".join(parts) + tail +
                         f"; {len(runs) - len(measured)} of {len(runs)} runs absent (no evaluable trajectory).")
    return " ".join(sentences[:1]) + "\n\n" + "\n\n".join(f"- {s}" for s in sentences[1:])


def drift_ids(tag: str) -> dict[str, str]:
    """Figure and table ids of the drift section of one sequence's live page."""
    return {"drift": f"fig-live-{tag}-drift", "tbl_drift": f"tbl-live-{tag}-drift"}


@dataclass(frozen=True)
class DriftSection:
    """What the live page shows about drift: per-run curves and summary, medians, the finding and the figure
    (``figure`` None, and the finding says why, on a sequence too short for drift to mean anything)."""

    curves: pd.DataFrame
    summary: pd.DataFrame
    medians: pd.DataFrame
    findings: str
    figure: Figure | None


def drift_section(table: pd.DataFrame, gt: LiveGroundTruth, min_frames: int = MIN_DRIFT_FRAMES,
                  convention: EvaluationConvention = DEFAULT_CONVENTION) -> DriftSection:
    """The drift section of a live page; on a sequence of fewer than ``min_frames`` frames it is not drawn (the
    gate is the data, so any long sequence gets it, whatever its name)."""
    if not drift_applies(gt, min_frames):
        empty = pd.DataFrame(columns=list(SUMMARY_COLUMNS))
        return DriftSection(pd.DataFrame(columns=list(CURVE_COLUMNS)), empty, per_tracker_condition(empty),
                            f"Not drawn: {len(gt.frame_times)} frames of {gt.sequence} were tracked here, fewer "
                            f"than the {min_frames} a drift picture needs (the long live page draws it).", None)
    curves = drift_curves(table, gt, convention)
    summary = drift_summary(table, curves)
    return DriftSection(curves, summary, per_tracker_condition(summary), drift_findings(summary, gt),
                        figure_drift(curves, summary, gt))
