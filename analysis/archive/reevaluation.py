"""The audit's corrected re-evaluation (frame-index association) and distance-based RPE, fast and cached.

Why a module of its own: ``analysis.archive.audit.reevaluate`` computes the same record through evo's trajectory
objects, which spend ~0.6 s per KITTI run converting quaternions and forming one 4x4 product per pose pair
in Python (profile in ``benchmarks/bench_reevaluation.py``). Here the same evo definitions run on stacked
``(n, 4, 4)`` arrays: RPE pairs from evo's ``metrics.id_pairs_from_delta`` (distance pairs: its
``filter_pairs_by_path`` vectorised), evo's nearest-time association and Umeyama equations vectorised
(evo loops over poses in Python), the per-pair algebra batched. ``tests/test_reevaluation.py`` checks each
piece and the records against evo's own objects (equal to 1e-9 m).

Records are content-addressed like the standard evaluation's (``analysis.core.record_cache``): the key holds
the estimate, frame list and ground truth sha256, the evaluation convention, the distance-RPE delta and
this code's hash, so a changed convention never reuses a record.
"""
from __future__ import annotations

import os
from concurrent.futures import as_completed
from pathlib import Path
from typing import Any, Callable

import numpy as np
import pandas as pd
from evo.core import geometry, metrics
from evo.core.filters import FilterException
from evo.core.geometry import GeometryException

from analysis.archive.archive_layout import FRAME_LIST_NAME, TRAJECTORY_NAME
from analysis.archive.frame_index import (
    KITTI_BRANCHES,
    REEVALUATED_STATUSES,
    archive_path,
    ground_truth_arrays,
    map_poses_to_frames,
    read_frame_index,
)
from analysis.core import record_cache
from analysis.core.convention import EVO_UNIT, Alignment, EvaluationConvention, convention_from
from analysis.core.degeneracy import MIN_POSES_PER_THIRD, ape_ratio, local_drift_pct, no_information_ape, path_length
from analysis.core.pose_arrays import matching_time_indices, se3_from_tum, umeyama_alignment  # noqa: F401 (re-exported)
from runners.atomic_io import sha256_bytes, sha256_file
from runners.code_version import source_code_version
from runners.config import cache_dir
from runners.progress import tqdm
from runners.trajectory_io import TrajectoryFormatError, overflowing_row, read_tum_array
from runners.worker_pool import inheriting_context, worker_pool

SCHEMA = "failure-or-drift/audit-reevaluation/4"  # 4: path length and local drift per association
MEMO_SCHEMA = "failure-or-drift/audit-reevaluation-by-association/1"
MIN_ASSOCIATED = 3
RPE_PATH_REL_TOL = 0.1  # evo's default relative tolerance for distance-based pairs


def code_version() -> str:
    """Hash of the modules that compute a record (and evo's version): part of every key."""
    import evo
    return source_code_version(Path(__file__).resolve().parents[2], (
        "analysis/archive/reevaluation.py", "analysis/core/convention.py", "runners/trajectory_io.py",
        "analysis/archive/audit.py", "analysis/core/degeneracy.py", "analysis/archive/frame_index.py"),
        f"evo={evo.__version__}")


def _inverse(poses: np.ndarray) -> np.ndarray:
    out = np.zeros_like(poses)
    rt = np.swapaxes(poses[:, :3, :3], 1, 2)
    out[:, :3, :3] = rt
    out[:, :3, 3] = -(rt @ poses[:, :3, 3, np.newaxis])[:, :, 0]
    out[:, 3, 3] = 1.0
    return out


def _left(transform: np.ndarray, poses: np.ndarray) -> np.ndarray:
    return transform @ poses  # broadcast over the stack (batched BLAS)


def _umeyama(est: np.ndarray, ref: np.ndarray, with_scale: bool) -> tuple[np.ndarray, float]:
    r, t, c = umeyama_alignment(est[:, :3, 3].T, ref[:, :3, 3].T, with_scale)
    transform = np.eye(4)
    transform[:3, :3], transform[:3, 3] = r, t
    scaled = est.copy()
    scaled[:, :3, 3] *= c  # evo: scale(c), then transform(se3(r, t))
    return _left(transform, scaled), float(c)


def _align_sim3(est: np.ndarray, ref: np.ndarray) -> tuple[np.ndarray, float]:
    return _umeyama(est, ref, True)


def _align_se3(est: np.ndarray, ref: np.ndarray) -> tuple[np.ndarray, float]:
    return _umeyama(est, ref, False)[0], 1.0


def _align_origin(est: np.ndarray, ref: np.ndarray) -> tuple[np.ndarray, float]:
    return _left(ref[0] @ _inverse(est[:1])[0], est), 1.0  # evo align_origin


def _align_none(est: np.ndarray, ref: np.ndarray) -> tuple[np.ndarray, float]:
    return est, 1.0


ARRAY_ALIGNERS: dict[Alignment, Callable[[np.ndarray, np.ndarray], tuple[np.ndarray, float]]] = {
    Alignment.SIM3: _align_sim3, Alignment.SE3: _align_se3, Alignment.ORIGIN: _align_origin,
    Alignment.NONE: _align_none,
}


def _rmse(values: np.ndarray) -> float:
    return float(np.sqrt(np.mean(np.power(values, 2))))


def pairs_by_path_all(positions: np.ndarray, delta: float, tol: float) -> np.ndarray:
    """evo's ``filters.filter_pairs_by_path(all_pairs=True)`` in one vectorised pass (same pairs).

    For each i, evo takes the first j > i minimising |(d_j - d_i) - delta| over the accumulated path d and
    keeps it when within ``tol``. d is non-decreasing, so the minimiser is next to where d_i + delta would
    be inserted; the few neighbours are compared with evo's own arithmetic, ties to the smaller index, and a
    run of equal distances resolves to its first index as ``np.argmin`` does.
    """
    d = geometry.accumulated_distances(positions)
    n = d.size
    i = np.arange(n - 1)
    k = np.searchsorted(d, d[i] + delta, side="left")
    cand = np.clip(k[:, None] + np.arange(-2, 2)[None, :], i[:, None] + 1, n - 1)
    err = np.abs((d[cand] - d[i][:, None]) - delta)
    best = cand[i, np.argmin(err, axis=1)]
    best = np.maximum(np.searchsorted(d, d[best], side="left"), i + 1)  # first of a run of equal distances
    keep = np.abs((d[best] - d[i]) - delta) <= tol
    return np.stack([i[keep], best[keep]], axis=1)


def pairs_by_index(n: int, delta: int, all_pairs: bool) -> np.ndarray:
    """evo's ``filters.filter_pairs_by_index`` as an array (consecutive pairs ``delta`` apart, or all)."""
    if all_pairs:
        i = np.arange(max(n - delta, 0))
        return np.stack([i, i + delta], axis=1)
    ids = np.arange(0, n, delta)
    return np.stack([ids[:-1], ids[1:]], axis=1)


def _pairs(est: np.ndarray, delta: float, unit: metrics.Unit, all_pairs: bool) -> np.ndarray:
    if unit is metrics.Unit.frames:
        pairs = pairs_by_index(len(est), int(delta), all_pairs)
        if len(pairs) == 0:
            raise FilterException(f"delta = {delta} ({unit.value}) produced an empty index list")
        return pairs
    if unit is metrics.Unit.meters and all_pairs:
        pairs = pairs_by_path_all(est[:, :3, 3], delta, delta * RPE_PATH_REL_TOL)
        if len(pairs) == 0:
            raise FilterException(f"delta = {delta} ({unit.value}) produced an empty index list")
        return pairs
    return np.asarray(metrics.id_pairs_from_delta(list(est), delta, unit, RPE_PATH_REL_TOL, all_pairs=all_pairs))


def rpe_translation_rmse(ref: np.ndarray, est: np.ndarray, delta: float, unit: metrics.Unit,
                         all_pairs: bool, *, pairs_from_reference: bool = False) -> float:
    """evo's translation-part RPE RMSE on stacked poses (pairs chosen on the estimate, as evo's default, or on
    the reference as evo's ``pairs_from_reference``)."""
    pairs = _pairs(ref if pairs_from_reference else est, delta, unit, all_pairs)
    i, j = pairs[:, 0], pairs[:, 1]
    q_rel = _inverse(ref[i]) @ ref[j]
    p_rel = _inverse(est[i]) @ est[j]
    # translation of q_rel^-1 p_rel = R_q^T (t_p - t_q)
    err = (np.swapaxes(q_rel[:, :3, :3], 1, 2) @ (p_rel[:, :3, 3] - q_rel[:, :3, 3])[:, :, np.newaxis])[:, :, 0]
    return _rmse(np.linalg.norm(err, axis=1))


def _third_scale(ref: np.ndarray, est: np.ndarray, ids: np.ndarray) -> float:
    """Sim(3) scale of ``est``'s poses ``ids`` onto ``ref``'s (evo Umeyama), NaN where undefined."""
    if len(ids) < MIN_POSES_PER_THIRD:
        return float("nan")
    try:
        with np.errstate(all="ignore"):
            _, _, scale = umeyama_alignment(est[ids, :3, 3].T, ref[ids, :3, 3].T, True)
    except (GeometryException, np.linalg.LinAlgError, ValueError):
        return float("nan")
    return float(scale) if np.isfinite(scale) and scale > 0 else float("nan")


def degeneracy_of_arrays(ref: np.ndarray, est: np.ndarray, ape_rmse: float) -> dict[str, float]:
    """The degenerate-estimate measures of ``analysis.core.degeneracy`` for one associated pair of pose arrays."""
    n, third = len(ref), len(ref) // 3
    first, last = _third_scale(ref, est, np.arange(third)), _third_scale(ref, est, np.arange(n - third, n))
    noinfo = no_information_ape(ref[:, :3, 3])
    with np.errstate(all="ignore"):
        drift = first / last if np.isfinite(first) and np.isfinite(last) else float("nan")
    return {"ape_noinfo": noinfo, "ape_ratio": ape_ratio(ape_rmse, noinfo), "scale_first": first,
            "scale_last": last, "scale_drift": float(drift), "path_length_m": path_length(ref[:, :3, 3])}


def _local_drift(ref: np.ndarray, aligned: np.ndarray, length_m: float) -> float:
    def rpe_at(delta: float) -> float:
        try:
            return rpe_translation_rmse(ref, aligned, delta, metrics.Unit.meters, False, pairs_from_reference=True)
        except (FilterException, metrics.MetricsException):
            return float("nan")
    return local_drift_pct(rpe_at, length_m)


def associated_metrics(ref: np.ndarray, est: np.ndarray, convention: EvaluationConvention,
                       rpe_delta_m: float) -> dict[str, Any]:
    """Alignment, translation APE RMSE, RPE under ``convention`` and RPE over all pairs ``rpe_delta_m`` apart."""
    out: dict[str, Any] = {"ape_rmse": np.nan, "rpe_rmse": np.nan, "rpe_m_rmse": np.nan, "n_assoc": int(len(ref)),
                           "associable": False, "error": None}
    if len(ref) < MIN_ASSOCIATED:
        out["error"] = f"only {len(ref)} associated pose(s)"
        return out
    try:
        aligned, scale = ARRAY_ALIGNERS[convention.alignment](est, ref)
    except GeometryException as exc:
        out["error"] = f"{convention.alignment.value} alignment failed: {exc}"
        return out
    if overflowing_row(aligned[:, :3, 3]) is not None or not np.isfinite(scale) or scale <= 0:
        out["error"] = (f"{convention.alignment.value} alignment of {len(ref)} associated pose(s) is degenerate "
                        f"(scale {float(scale):.6g}, or non-finite / overflowing aligned positions)")
        return out
    out["ape_rmse"] = _rmse(np.linalg.norm(aligned[:, :3, 3] - ref[:, :3, 3], axis=1))
    out.update(degeneracy_of_arrays(ref, est, out["ape_rmse"]))
    out["local_drift_pct"] = _local_drift(ref, aligned, out["path_length_m"])
    try:
        out["rpe_rmse"] = rpe_translation_rmse(ref, aligned, convention.evo_delta, EVO_UNIT[convention.rpe_unit],
                                               convention.rpe_all_pairs)
    except (FilterException, metrics.MetricsException) as exc:
        out["rpe_error"] = str(exc)
    out["associable"] = True
    try:
        out["rpe_m_rmse"] = rpe_translation_rmse(ref, aligned, rpe_delta_m, metrics.Unit.meters, True)
    except (FilterException, metrics.MetricsException) as exc:  # associated path shorter than rpe_delta_m
        out["rpe_m_error"] = str(exc)
    return out


def _time_pairs(gt_stamps: np.ndarray, est_stamps: np.ndarray, max_diff: float) -> tuple[np.ndarray, np.ndarray]:
    """(gt ids, est ids) of evo's nearest-time association (``sync.associate_trajectories``' order)."""
    if len(est_stamps) < len(gt_stamps):
        est_ids, gt_ids = matching_time_indices(est_stamps, gt_stamps, max_diff)
    else:
        gt_ids, est_ids = matching_time_indices(gt_stamps, est_stamps, max_diff)
    return np.asarray(gt_ids, dtype=int), np.asarray(est_ids, dtype=int)


def _by_frame_index(est: np.ndarray, frames: pd.DataFrame, gt: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(ground-truth rows, estimate rows) of the frame-index association: one pose per frame, the first."""
    frame_of, mapped = map_poses_to_frames(est[:, 0], frames)
    keep = mapped & (frame_of < len(gt))
    _, first = np.unique(frame_of[keep], return_index=True)
    return frame_of[keep][first], np.nonzero(keep)[0][first]


def aligned_by_frame_index(est: np.ndarray, frames: pd.DataFrame, gt: np.ndarray,
                           convention: EvaluationConvention | dict | None = None) -> np.ndarray | None:
    """The estimate's positions associated by frame index and aligned as the re-evaluation aligns them
    (for drawing: ``analysis.core.trajectory_figures``); None when fewer than three poses associate."""
    gt_ids, est_ids = _by_frame_index(est, frames, gt)
    if len(gt_ids) < MIN_ASSOCIATED:
        return None
    try:
        aligned, _ = ARRAY_ALIGNERS[convention_from(convention).alignment](se3_from_tum(est[est_ids]),
                                                                           se3_from_tum(gt[gt_ids]))
    except GeometryException:
        return None
    return aligned[:, :3, 3]


def reevaluate_arrays(est: np.ndarray, frames: pd.DataFrame, gt: np.ndarray, gt_se3: np.ndarray,
                      convention: EvaluationConvention, rpe_delta_m: float) -> dict[str, Any]:
    """One run's record: frame-index (``index_*``) and time (``time_*``) association, same metrics."""
    est_se3 = se3_from_tum(est)
    out: dict[str, Any] = {"n_est": int(len(est)), "n_frames": int(len(frames)), "n_gt": int(len(gt))}
    frame_of, mapped = map_poses_to_frames(est[:, 0], frames)
    out["n_unmapped"] = int((~(mapped & (frame_of < len(gt)))).sum())
    index_gt, index_est = _by_frame_index(est, frames, gt)  # one pose per frame
    variants = {"index": (index_gt, est_se3[index_est])}
    gt_ids, est_ids = _time_pairs(gt[:, 0], est[:, 0], convention.max_diff)
    if len(gt_ids):
        variants["time"] = (gt_ids, est_se3[est_ids])
    else:
        out["time_error"] = f"no pose associates within {convention.max_diff} s"
        out.update(time_ape_rmse=np.nan, time_rpe_rmse=np.nan, time_rpe_m_rmse=np.nan, time_n_assoc=0,
                   time_coverage=0.0, time_associable=False)
    for prefix, (ref_ids, cand) in variants.items():
        result = associated_metrics(gt_se3[ref_ids], cand, convention, rpe_delta_m)
        if len(ref_ids):  # the associated span: the null it is compared with (analysis.core.null_model)
            result.update(t_first=float(gt[ref_ids.min(), 0]), t_last=float(gt[ref_ids.max(), 0]))
        out.update({f"{prefix}_{key}": value for key, value in result.items()})
        out[f"{prefix}_coverage"] = result["n_assoc"] / len(gt) if len(gt) else np.nan
    return out


_WORKER: dict[str, Any] = {}


def _init_worker(gts: dict[str, np.ndarray], convention: dict, rpe_delta_m: float,
                 memo: tuple[str, str] | None = None) -> None:
    _WORKER.clear()
    _WORKER.update(gts={k: (v, se3_from_tum(v)) for k, v in gts.items()}, convention=convention_from(convention),
                   rpe_delta_m=rpe_delta_m, memo=memo)


def association_key(est: np.ndarray, frames: pd.DataFrame, gt: np.ndarray, convention: EvaluationConvention,
                    rpe_delta_m: float, version: str) -> str:
    """The key of a record by what decides it. The tolerance enters only through the pairs it makes (the
    frame-index half never uses it): under another tolerance that pairs the same poses, the record is the same.
    With no pair at all the tolerance stays in the key (the record's message names it)."""
    gt_ids, est_ids = _time_pairs(gt[:, 0], est[:, 0], convention.max_diff)
    return record_cache.content_key({
        "est": sha256_bytes(np.ascontiguousarray(est).tobytes()), "gt": sha256_bytes(np.ascontiguousarray(gt).tobytes()),
        "frames": sha256_bytes(pd.util.hash_pandas_object(frames, index=True).values.tobytes()),
        "pairs": sha256_bytes(gt_ids.tobytes() + est_ids.tobytes()) if len(gt_ids) else {"none": convention.max_diff},
        "convention": convention.without_tolerance(), "rpe_delta_m": float(rpe_delta_m), "code": version})


def _evaluate_one(seq: str, est_path: str, frames_path: str, run_id: str = "run") -> dict[str, Any]:
    gt, gt_se3 = _WORKER["gts"][seq]
    convention, rpe_delta_m = _WORKER["convention"], _WORKER["rpe_delta_m"]
    try:
        est, frames = read_tum_array(est_path), read_frame_index(frames_path)
        if _WORKER.get("memo") is None:
            return reevaluate_arrays(est, frames, gt, gt_se3, convention, rpe_delta_m)
        folder, version = _WORKER["memo"]
        key = association_key(est, frames, gt, convention, rpe_delta_m, version)
        path = record_cache.record_file(folder, run_id, key)
        stored = record_cache.read_record(path, key, MEMO_SCHEMA)
        if stored is not None:
            return stored["result"]
        result = reevaluate_arrays(est, frames, gt, gt_se3, convention, rpe_delta_m)
        record_cache.write_record(path, {"schema": MEMO_SCHEMA, "key": key, "result": result})
        return result
    except (TrajectoryFormatError, ValueError) as exc:
        return {"error": f"{est_path}: {exc}"}


def chosen_runs(table: pd.DataFrame) -> pd.DataFrame:
    """KITTI runs with a trajectory (statuses OK / UNASSOCIABLE): the ones re-evaluated."""
    return table[table["branch"].isin(KITTI_BRANCHES) & table["status"].isin(REEVALUATED_STATUSES)
                 & table["run_dir"].notna()]


def reevaluation_cache_dir() -> Path:
    return cache_dir() / "audit"


def reevaluate_table(table: pd.DataFrame, archive_root: str | os.PathLike, ground_truths: dict[str, Any],
                     rpe_delta_m: float = 100.0, cache: bool = True, cache_root: str | os.PathLike | None = None,
                     progress: bool = True, workers: int = 1,
                     convention: EvaluationConvention | dict | None = None) -> pd.DataFrame:
    """Re-evaluate every KITTI run with a trajectory; one content-addressed JSON record per run.

    A record is reused when its key (sha256 of estimate, frame list and ground truth, convention,
    ``rpe_delta_m``, code version) matches, so an interrupted pass resumes and a warm pass reads only.
    """
    convention = convention_from(convention)
    root = Path(archive_root)
    gts = ground_truth_arrays(ground_truths)
    folder = Path(cache_root) if cache_root is not None else reevaluation_cache_dir()
    version = code_version()
    gt_sha = {seq: sha256_bytes(arr.tobytes()) for seq, arr in gts.items()}
    chosen = chosen_runs(table)
    records: dict[str, dict] = {}
    todo: list[tuple[str, str, str, str, str, Path]] = []
    for run in chosen.reindex(columns=["run_id", "sequence", "run_dir", "est_path"]).itertuples(index=False):
        seq, run_id = str(run.sequence), str(run.run_id)
        est_path = archive_path(root, run.est_path) or archive_path(root, run.run_dir) / TRAJECTORY_NAME
        frames_path = archive_path(root, run.run_dir) / FRAME_LIST_NAME
        if seq not in gts or not frames_path.is_file() or not est_path.is_file():
            continue
        key = record_cache.content_key({"est": sha256_file(est_path), "frames": sha256_file(frames_path),
                                        "gt": gt_sha[seq], "convention": convention.as_dict(),
                                        "rpe_delta_m": float(rpe_delta_m), "code": version})
        path = record_cache.record_file(folder, run_id, key)
        cached = record_cache.read_record(path, key, SCHEMA) if cache else None
        if cached is not None:
            records[run_id] = cached
        else:
            todo.append((run_id, seq, str(est_path), str(frames_path), key, path))
    _compute(todo, gts, convention, rpe_delta_m, records, cache, progress, workers)
    order = [str(r) for r in chosen["run_id"] if str(r) in records]
    return pd.DataFrame([{"run_id": r, **dict(sorted(records[r]["result"].items()))} for r in order])


def _compute(todo: list, gts: dict[str, np.ndarray], convention: EvaluationConvention, rpe_delta_m: float,
             records: dict[str, dict], cache: bool, progress: bool, workers: int) -> None:
    """Evaluate the uncached runs (in ``workers`` processes), writing each record atomically as it finishes."""
    if not todo:
        return
    needed = {item[1] for item in todo}
    memo = (str(Path(todo[0][5]).parent / record_cache.ASSOCIATION_MEMO_DIR), code_version()) if cache else None
    initargs = ({k: v for k, v in gts.items() if k in needed}, convention.as_dict(), float(rpe_delta_m), memo)
    bar = tqdm(total=len(todo), desc="re-evaluating by frame index", unit="run", disable=not progress)

    def finish(item: tuple, result: dict) -> None:
        run_id, _, est_path, frames_path, key, path = item
        record = {"schema": SCHEMA, "key": key, "run_id": run_id, "est_path": est_path, "frames_path": frames_path,
                  "convention": convention.as_dict(), "rpe_delta_m": float(rpe_delta_m), "result": result}
        if cache:
            record_cache.write_record(path, record)
        records[run_id] = record
        bar.update()

    try:
        if workers <= 1 or len(todo) <= 1:
            _init_worker(*initargs)
            for item in todo:
                finish(item, _evaluate_one(item[1], item[2], item[3], item[0]))
        else:
            todo = sorted(todo, key=lambda item: -os.path.getsize(item[2]))  # heaviest first
            with worker_pool(workers, mp_context=inheriting_context(), initializer=_init_worker, initargs=initargs) as pool:
                futures = {pool.submit(_evaluate_one, item[1], item[2], item[3], item[0]): item for item in todo}
                for future in as_completed(futures):
                    finish(futures[future], future.result())
    finally:
        bar.close()
