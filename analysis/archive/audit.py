"""Coverage and timestamp audit of the archived runs, and their re-evaluation by frame index."""
from __future__ import annotations

import os
from concurrent.futures import as_completed
from enum import Enum
from pathlib import Path
from typing import Any, Mapping

import numpy as np
import pandas as pd
from evo.core import metrics, sync
from evo.core.filters import FilterException
from evo.core.geometry import GeometryException
from evo.core.trajectory import PoseTrajectory3D

from analysis.archive.archive_layout import FRAME_LIST_NAME, TRAJECTORY_NAME
from analysis.archive.frame_index import (  # noqa: F401 (re-exported)
    FRAME_MAP_TOL_S,
    KITTI_BRANCHES,
    REEVALUATED_STATUSES,
    archive_path,
    ground_truth_arrays,
    map_poses_to_frames,
    read_frame_index,
)
from analysis.core.convention import DEFAULT_CONVENTION, EvaluationConvention, rpe_metric
from analysis.core.degeneracy import DEGENERACY_COLUMNS, with_verdicts
from analysis.core.null_model import NULL_COLUMNS, attach_nulls
from runners.progress import tqdm
from runners.trajectory_io import TrajectoryFormatError, read_tum_array, trajectory_from_array
from runners.worker_pool import inheriting_context, worker_pool

MAX_DIFF_S = DEFAULT_CONVENTION.max_diff  # the paper's association window (analysis.core.convention)
STAMP_MATCH_TOL_S = 1e-6   # frame stamps 'equal' the ground truth's within this


class StampCause(str, Enum):
    """What the frame timestamps given to a tracker are, relative to the ground truth's."""

    MATCH = "stamps_match_ground_truth"
    RESYNTHESIZED = "resynthesized_constant_step"
    OFFSET = "constant_offset"
    OTHER = "other_mismatch"


def audit_frame_stamps(frames: pd.DataFrame, gt_stamps: np.ndarray, max_diff: float = MAX_DIFF_S) -> dict[str, Any]:
    """Compare the stamps a tracker was given with the ground truth's stamps of the same frames."""
    gt_stamps = np.asarray(gt_stamps, dtype=float)
    index = frames["frame"].to_numpy()
    if (index < 0).any() or (index >= len(gt_stamps)).any():
        raise ValueError(f"frame numbers {index.min()}..{index.max()} outside the ground truth's 0..{len(gt_stamps) - 1}")
    given = frames["stamp"].to_numpy()
    own = gt_stamps[index]
    offset = given - own
    steps = np.diff(given)
    frame_steps = sorted(set(np.diff(index).tolist())) if len(index) > 1 else []
    # Nearest-time association (what evo does): how many frames land on the right ground-truth pose?
    nearest = np.clip(np.searchsorted(gt_stamps, given), 1, len(gt_stamps) - 1)
    left_closer = np.abs(given - gt_stamps[nearest - 1]) <= np.abs(gt_stamps[nearest] - given)
    nearest = np.where(left_closer, nearest - 1, nearest)
    matched = np.abs(gt_stamps[nearest] - given) <= max_diff
    if np.abs(offset).max() <= STAMP_MATCH_TOL_S:
        cause = StampCause.MATCH
    elif len(steps) and np.ptp(steps) < 1e-6 and np.ptp(np.diff(own)) > 1e-6:
        cause = StampCause.RESYNTHESIZED
    elif np.ptp(offset) <= STAMP_MATCH_TOL_S:
        cause = StampCause.OFFSET
    else:
        cause = StampCause.OTHER
    return {
        "n_frames": int(len(frames)), "n_gt": int(len(gt_stamps)),
        "first_frame": int(index[0]), "last_frame": int(index[-1]),
        "frame_steps": ",".join(str(s) for s in frame_steps),
        "subsampled": bool(any(s > 1 for s in frame_steps)),
        "truncated": bool(index[-1] + 1 < len(gt_stamps) or index[0] > 0),
        "given_step_s": float(np.median(steps)) if len(steps) else np.nan,
        "given_step_ptp_s": float(np.ptp(steps)) if len(steps) else np.nan,
        "gt_step_mean_s": float(np.mean(np.diff(own))) if len(own) > 1 else np.nan,
        "offset_first_s": float(offset[0]), "offset_last_s": float(offset[-1]),
        "offset_max_abs_s": float(np.abs(offset).max()),
        "n_within_own_frame": int((np.abs(offset) <= max_diff).sum()),
        "n_nearest_matched": int(matched.sum()),
        "n_nearest_wrong_frame": int((matched & (nearest != index)).sum()),
        "cause": cause.value,
    }


def index_associated(est: np.ndarray, frames: pd.DataFrame, gt: np.ndarray) -> tuple[PoseTrajectory3D, PoseTrajectory3D, int]:
    """Estimate and ground truth paired by frame number; both carry the ground truth's stamps.

    ``est`` and ``gt`` are ``(n, 8)`` TUM arrays; returns (gt_assoc, est_assoc, number of unmapped poses).
    """
    frame_of, mapped = map_poses_to_frames(est[:, 0], frames)
    keep = mapped & (frame_of < len(gt))
    frame_of, est_kept = frame_of[keep], est[keep]
    _, first = np.unique(frame_of, return_index=True)  # one pose per frame
    frame_of, est_kept = frame_of[first], est_kept[first]
    gt_rows = gt[frame_of]
    est_rows = est_kept.copy()
    est_rows[:, 0] = gt_rows[:, 0]
    return (trajectory_from_array(gt_rows, "ground truth"), trajectory_from_array(est_rows, "estimate"),
            int((~keep).sum()))


def _metrics(ref: PoseTrajectory3D, est: PoseTrajectory3D, rpe_delta_m: float) -> dict[str, Any]:
    """The archive's convention on already associated trajectories: Sim(3) alignment, translation RMSE of
    APE, RPE over consecutive pairs (delta 1 frame) and RPE over all pairs ``rpe_delta_m`` metres apart."""
    out: dict[str, Any] = {"ape_rmse": np.nan, "rpe_rmse": np.nan, "rpe_m_rmse": np.nan, "n_assoc": int(ref.num_poses),
                           "associable": False, "error": None}
    if ref.num_poses < 3:
        out["error"] = f"only {ref.num_poses} associated pose(s)"
        return out
    try:
        est.align(ref, correct_scale=True)
    except GeometryException as exc:
        out["error"] = f"Sim(3) alignment failed: {exc}"
        return out
    ape = metrics.APE(metrics.PoseRelation.translation_part)
    ape.process_data((ref, est))
    rpe = rpe_metric(DEFAULT_CONVENTION)  # consecutive pairs, delta 1 frame
    rpe.process_data((ref, est))
    out.update(ape_rmse=float(ape.get_statistic(metrics.StatisticsType.rmse)),
               rpe_rmse=float(rpe.get_statistic(metrics.StatisticsType.rmse)), associable=True)
    try:
        rpe_m = metrics.RPE(metrics.PoseRelation.translation_part, delta=rpe_delta_m, delta_unit=metrics.Unit.meters,
                            all_pairs=True)
        rpe_m.process_data((ref, est))
        out["rpe_m_rmse"] = float(rpe_m.get_statistic(metrics.StatisticsType.rmse))
    except (FilterException, metrics.MetricsException) as exc:  # associated path shorter than rpe_delta_m
        out["rpe_m_error"] = str(exc)
    return out


def reevaluate(est_path: str | os.PathLike, frames_path: str | os.PathLike, gt: np.ndarray,
               rpe_delta_m: float = 100.0) -> dict[str, Any]:
    """Re-evaluate one run with frame-index association, beside the as-archived time association.

    Both use Sim(3) alignment and translation RMSE; RPE both frame-based (delta 1) and distance-based
    (``rpe_delta_m`` metres, all pairs). Returns a flat dict (``index_*`` and ``time_*`` keys).
    """
    est = read_tum_array(est_path)
    frames = read_frame_index(frames_path)
    out: dict[str, Any] = {"n_est": int(len(est)), "n_frames": int(len(frames)), "n_gt": int(len(gt))}
    gt_idx, est_idx, unmapped = index_associated(est, frames, gt)
    out["n_unmapped"] = unmapped
    variants = {"index": (gt_idx, est_idx)}
    try:
        variants["time"] = sync.associate_trajectories(trajectory_from_array(gt), trajectory_from_array(est),
                                                       max_diff=MAX_DIFF_S)
    except sync.SyncException as exc:
        out["time_error"] = f"no pose associates within {MAX_DIFF_S} s: {exc}"
        out.update(time_ape_rmse=np.nan, time_rpe_rmse=np.nan, time_rpe_m_rmse=np.nan, time_n_assoc=0,
                   time_coverage=0.0, time_associable=False)
    for prefix, (ref, cand) in variants.items():
        result = _metrics(ref, cand, rpe_delta_m)
        out.update({f"{prefix}_{key}": value for key, value in result.items()})
        out[f"{prefix}_coverage"] = result["n_assoc"] / len(gt) if len(gt) else np.nan
    return out


def stamp_audit(table: pd.DataFrame, archive_root: str | os.PathLike, ground_truths: dict[str, Any],
                progress: bool = True) -> pd.DataFrame:
    """Per KITTI run with a frame list: the timestamp audit beside the run table's coverage."""
    root = Path(archive_root)
    gts = ground_truth_arrays(ground_truths)
    rows = []
    kitti = table[table["branch"].isin(KITTI_BRANCHES) & table["run_dir"].notna()]
    for _, run in tqdm(kitti.iterrows(), total=len(kitti), desc="auditing frame stamps", disable=not progress):
        frames_path = archive_path(root, run["run_dir"]) / FRAME_LIST_NAME
        seq = str(run["sequence"])
        if seq not in gts or not frames_path.is_file():
            continue
        record = audit_frame_stamps(read_frame_index(frames_path), gts[seq][:, 0])
        rows.append({k: run.get(k) for k in ("run_id", "group", "branch", "method", "sequence", "condition",
                                              "severity", "status", "n_est", "n_assoc", "coverage",
                                              "time_span_s", "archived_coverage_pct")} | record)
    return pd.DataFrame(rows)


def coverage_summary(audit: pd.DataFrame) -> pd.DataFrame:
    """Per group and method: runs, coverage range, frame-stamp cause counts, truncated and subsampled runs."""
    grouped = audit.groupby(["group", "method"], observed=True)
    return pd.DataFrame({
        "runs": grouped.size(),
        "archived_coverage_pct_min": grouped["archived_coverage_pct"].min(),
        "archived_coverage_pct_max": grouped["archived_coverage_pct"].max(),
        "coverage_min": grouped["coverage"].min(),
        "coverage_max": grouped["coverage"].max(),
        "time_span_s_min": grouped["time_span_s"].min(),
        "time_span_s_max": grouped["time_span_s"].max(),
        "stamps_match": grouped["cause"].apply(lambda c: int((c == StampCause.MATCH.value).sum())),
        "resynthesized": grouped["cause"].apply(lambda c: int((c == StampCause.RESYNTHESIZED.value).sum())),
        "given_step_s": grouped["given_step_s"].median(),
        "gt_step_mean_s": grouped["gt_step_mean_s"].median(),
        "offset_last_max_s": grouped["offset_max_abs_s"].max(),
        "truncated": grouped["truncated"].sum().astype(int),
        "subsampled": grouped["subsampled"].sum().astype(int),
    }).reset_index()


def _reevaluate_safely(est_path: str, frames_path: str, gt: np.ndarray, rpe_delta_m: float) -> dict[str, Any]:
    try:
        return reevaluate(est_path, frames_path, gt, rpe_delta_m)
    except (TrajectoryFormatError, ValueError) as exc:
        return {"error": f"{est_path}: {exc}"}


def reevaluate_table(table: pd.DataFrame, archive_root: str | os.PathLike, ground_truths: dict[str, Any],
                     rpe_delta_m: float = 100.0, cache: bool = True, cache_root: str | os.PathLike | None = None,
                     progress: bool = True, workers: int = 1,
                     convention: EvaluationConvention | dict | None = None) -> pd.DataFrame:
    """Re-evaluate every KITTI run with a trajectory (statuses OK / UNASSOCIABLE) under ``convention``.

    Computed by ``analysis.archive.reevaluation`` (evo's association, alignment and pair selection on stacked
    poses; equal to :func:`reevaluate` to 1e-9) with one content-addressed record per run, keyed on the
    inputs' sha256, the convention, ``rpe_delta_m`` and the code version.
    """
    from analysis.archive import reevaluation
    return reevaluation.reevaluate_table(table, archive_root, ground_truths, rpe_delta_m=rpe_delta_m, cache=cache,
                                         cache_root=cache_root, progress=progress, workers=workers,
                                         convention=convention)


def reevaluate_table_uncached(table: pd.DataFrame, archive_root: str | os.PathLike, ground_truths: dict[str, Any],
                              rpe_delta_m: float = 100.0, workers: int = 1) -> pd.DataFrame:
    """The previous path: :func:`reevaluate` (evo trajectory objects) on every run, nothing cached.

    Kept as the reference the fast path is tested against and the baseline of bench_reevaluation.
    """
    root = Path(archive_root)
    gts = ground_truth_arrays(ground_truths)
    chosen = table[table["branch"].isin(KITTI_BRANCHES) & table["status"].isin(REEVALUATED_STATUSES)
                   & table["run_dir"].notna()]
    items = []
    for _, run in chosen.iterrows():
        seq = str(run["sequence"])
        est_path = archive_path(root, run.get("est_path")) or archive_path(root, run["run_dir"]) / TRAJECTORY_NAME
        frames_path = archive_path(root, run["run_dir"]) / FRAME_LIST_NAME
        if seq in gts and frames_path.is_file() and est_path.is_file():
            items.append((str(run["run_id"]), str(est_path), str(frames_path), gts[seq]))
    results: dict[str, dict] = {}
    if workers <= 1:
        for run_id, est_path, frames_path, gt in items:
            results[run_id] = _reevaluate_safely(est_path, frames_path, gt, rpe_delta_m)
    else:
        with worker_pool(workers, mp_context=inheriting_context()) as pool:
            futures = {pool.submit(_reevaluate_safely, e, f, g, rpe_delta_m): r for r, e, f, g in items}
            for future in as_completed(futures):
                results[futures[future]] = future.result()
    return pd.DataFrame([{"run_id": r, **dict(sorted(results[r].items()))} for r, *_ in items])


def corrected_run_table(table: pd.DataFrame, reevaluated: pd.DataFrame,
                        ground_truths: Mapping[str, Any] | None = None, convention: Any = None) -> pd.DataFrame:
    """The run table with re-evaluated KITTI runs' metrics (frame-index association) in ape_rmse / rpe_rmse.

    The degenerate-estimate measures (``analysis.core.degeneracy``) are replaced by their frame-index values too,
    and so is the associated span; with ``ground_truths`` (sequence -> ``GroundTruth``) each run's null is
    recomputed for its new span and the verdicts are judged again (``analysis.core.null_model``).
    The as-published values stay in ``ape_rmse_time`` / ``rpe_rmse_time``; a run that now associates becomes
    valid (status OK); rows not re-evaluated (4Seasons, runs without trajectory, MISSING) are unchanged.
    """
    out = table.copy()
    out["ape_rmse_time"] = out["ape_rmse"]
    out["rpe_rmse_time"] = out["rpe_rmse"]
    out["association"] = "time"
    if reevaluated.empty:
        return out
    re_idx = reevaluated.set_index("run_id")
    associable = re_idx["index_associable"] if "index_associable" in re_idx else pd.Series(dtype=object)
    hit = out["run_id"].map(associable).eq(True)
    ids = out.loc[hit, "run_id"]
    out.loc[hit, "ape_rmse"] = ids.map(re_idx["index_ape_rmse"]).to_numpy()
    out.loc[hit, "rpe_rmse"] = ids.map(re_idx["index_rpe_rmse"]).to_numpy()
    out.loc[hit, "n_assoc"] = ids.map(re_idx["index_n_assoc"]).to_numpy()
    out.loc[hit, "coverage"] = ids.map(re_idx["index_coverage"]).to_numpy()
    for column in (*DEGENERACY_COLUMNS, "t_first", "t_last"):  # the measures under the frame-index association
        values = ids.map(re_idx[f"index_{column}"]).to_numpy() if f"index_{column}" in re_idx else np.nan
        out.loc[hit, column] = values  # a measure the re-evaluation did not compute stays missing
    out.loc[hit, "association"] = "frame_index"
    newly = hit & (out["status"] != "OK")
    out.loc[newly, "status_message"] = "associable by frame index (not by time): " + out.loc[newly, "status"].astype(str)
    out.loc[newly, "status"] = "OK"
    out.loc[hit, "valid"] = True
    if ground_truths is None:  # a null for the old span would judge the new one: missing instead, never stale
        out.loc[hit, list(NULL_COLUMNS)] = np.nan
    else:
        arrays = {seq: gt.data for seq, gt in ground_truths.items() if getattr(gt, "data", None) is not None}
        out = attach_nulls(out, arrays, convention)
    return with_verdicts(out)


def rpe_comparison(table: pd.DataFrame, reevaluated: pd.DataFrame) -> pd.DataFrame:
    """Per branch and method: median frame-based RPE (delta 1 frame) beside median distance-based RPE."""
    merged = table[["run_id", "branch", "method"]].merge(reevaluated, on="run_id", how="inner")
    merged = merged[merged["index_associable"].eq(True)]
    grouped = merged.groupby(["branch", "method"], observed=True)
    return pd.DataFrame({
        "runs": grouped.size(),
        "median_poses": grouped["index_n_assoc"].median(),
        "rpe_1frame_median": grouped["index_rpe_rmse"].median(),
        "rpe_distance_median": grouped["index_rpe_m_rmse"].median(),
    }).reset_index()


def stamp_findings(audit: pd.DataFrame) -> list[str]:
    """Sentences stating, per group and method, what the frame-stamp audit found (generated from the values)."""
    resynthesized = audit["cause"] == StampCause.RESYNTHESIZED.value
    sentences = [f"Across {len(audit)} KITTI runs with a frame list, {int(audit['subsampled'].sum())} skip frames "
                 f"(subsampled input), {int(audit['truncated'].sum())} are truncated, and "
                 f"{int(resynthesized.sum())} were given timestamps that differ from the ground truth's "
                 f"(groups: {', '.join(sorted(set(audit.loc[resynthesized, 'group']))) or 'none'})."]
    for (group, method), rows in audit.groupby(["group", "method"], observed=True, sort=True):
        resynth = rows[rows["cause"] == StampCause.RESYNTHESIZED.value]
        match = rows[rows["cause"] == StampCause.MATCH.value]
        if len(resynth):
            sentences.append(
                f"{group}/{method}: {len(resynth)} of {len(rows)} runs were given re-synthesized timestamps with a "
                f"constant step of {resynth['given_step_s'].median():.5f} s instead of the ground truth's KITTI "
                f"times (mean step {resynth['gt_step_mean_s'].median():.5f} s); the offset to the same frame's "
                f"ground-truth stamp grows to {resynth['offset_max_abs_s'].max():.3f} s, so only "
                f"{int(resynth['n_within_own_frame'].median())} frames lie within {MAX_DIFF_S} s of their own "
                f"ground-truth pose, and " + _association_clause(method, resynth))
        if len(match):
            sentences.append(f"{group}/{method}: {len(match)} of {len(rows)} runs were given the ground truth's own "
                             f"timestamps (max deviation {match['offset_max_abs_s'].max():.1e} s).")
        other = rows[~rows["cause"].isin([StampCause.RESYNTHESIZED.value, StampCause.MATCH.value])]
        if len(other):
            sentences.append(f"{group}/{method}: {len(other)} runs have other stamp mismatches "
                             f"({', '.join(sorted(set(other['cause'])))}).")
        for r in rows[rows["truncated"].astype(bool)].itertuples():
            sentences.append(f"{group}/{method}: {r.condition} s{r.severity} was given frames {r.first_frame}-"
                             f"{r.last_frame} only ({r.n_frames} of {r.n_gt}): the input sequence is truncated.")
        if rows["subsampled"].astype(bool).any():
            sentences.append(f"{group}/{method}: {int(rows['subsampled'].sum())} runs skip frames (subsampled input).")
    return sentences


# Trackers that export one pose per keyframe: the frame-list counts (the same for every tracker given the
# same frames) are not their association counts.
KEYFRAME_EXPORTERS = frozenset({"orb"})


def _association_clause(method: str, runs: pd.DataFrame) -> str:
    """How many poses nearest-time association paired, in the terms that are true for this tracker."""
    if method in KEYFRAME_EXPORTERS:
        assoc = pd.to_numeric(runs["n_assoc"], errors="coerce").dropna()
        poses = pd.to_numeric(runs["n_est"], errors="coerce").dropna()
        if assoc.empty:
            return "no exported pose associates by time."
        return (f"nearest-time association pairs {int(assoc.min())}-{int(assoc.max())} of its "
                f"{int(poses.min())}-{int(poses.max())} exported keyframe poses.")
    return (f"nearest-time association pairs {int(runs['n_nearest_matched'].min())}-"
            f"{int(runs['n_nearest_matched'].max())} frames, {int(runs['n_nearest_wrong_frame'].min())}-"
            f"{int(runs['n_nearest_wrong_frame'].max())} of them with the wrong frame's pose.")


def reevaluation_summary(table: pd.DataFrame, reevaluated: pd.DataFrame) -> pd.DataFrame:
    """Per group and method: runs re-evaluated, runs whose APE changes, median APE and coverage both ways."""
    merged = table[["run_id", "group", "method"]].merge(reevaluated, on="run_id", how="inner")
    merged["ape_changed"] = ~np.isclose(merged["index_ape_rmse"], merged["time_ape_rmse"], rtol=0, atol=1e-9,
                                        equal_nan=True)
    grouped = merged.groupby(["group", "method"], observed=True)
    return pd.DataFrame({
        "runs": grouped.size(),
        "ape_changed": grouped["ape_changed"].sum().astype(int),
        "time_associable": grouped["time_associable"].sum().astype(int),
        "index_associable": grouped["index_associable"].sum().astype(int),
        "time_coverage_median": grouped["time_coverage"].median(),
        "index_coverage_median": grouped["index_coverage"].median(),
        "time_ape_median": grouped["time_ape_rmse"].median(),
        "index_ape_median": grouped["index_ape_rmse"].median(),
        "time_rpe_median": grouped["time_rpe_rmse"].median(),
        "index_rpe_median": grouped["index_rpe_rmse"].median(),
    }).reset_index()


def rpe_findings(comparison: pd.DataFrame, rpe_delta_m: float) -> list[str]:
    """Sentences contrasting frame-based and distance-based RPE per branch (generated from ``rpe_comparison``)."""
    sentences = []
    for branch, rows in comparison.groupby("branch", sort=False):
        by = rows.set_index("method")
        if "orb" not in by.index:
            continue
        learned = [m for m in ("dpvo", "droid") if m in by.index]
        frame_text = ", ".join(f"{m} {by.loc[m, 'rpe_1frame_median']:.2f} m" for m in ["orb"] + learned)
        dist_text = ", ".join(f"{m} {by.loc[m, 'rpe_distance_median']:.2f} m" for m in ["orb"] + learned)
        poses = ", ".join(f"{m} {int(by.loc[m, 'median_poses'])}" for m in ["orb"] + learned)
        sentences.append(f"{branch}: median RPE with delta 1 frame is {frame_text}, but consecutive poses are "
                         f"keyframes for ORB-SLAM2 and frames for the learned methods (median poses: {poses}); "
                         f"over all pose pairs {rpe_delta_m:g} m apart the medians are {dist_text}.")
    return sentences


def ladder_comparison(paired_published: pd.DataFrame, paired_corrected: pd.DataFrame) -> pd.DataFrame:
    """The proxy-ladder margins (``statistics.proxy_ladder``) as published and after the correction."""
    from analysis.archive.statistics import proxy_ladder
    before = proxy_ladder(paired_published).rename(columns={"margin": "margin_as_published", "n": "n_as_published"})
    after = proxy_ladder(paired_corrected).rename(columns={"margin": "margin_corrected", "n": "n_corrected"})
    out = before.merge(after, on=["real_condition", "rung", "condition"], how="left")
    out["sign_kept"] = np.sign(out["margin_as_published"]) == np.sign(out["margin_corrected"])
    return out


def real_condition_coverage(table: pd.DataFrame) -> pd.DataFrame:
    """4Seasons runs: pose counts, association coverage and time span (their frame lists are not audited by
    index: only neighborhood 2 has ground truth here, the others carry archived metrics only)."""
    rows = table[table["branch"] == "real"]
    columns = ["run_id", "method", "condition", "status", "metric_source", "n_est", "n_gt", "n_assoc", "coverage",
               "archived_coverage_pct", "time_span_s"]
    return rows[[c for c in columns if c in rows.columns]].reset_index(drop=True)
