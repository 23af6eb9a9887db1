"""evo evaluation of runs against ground truth (association, Sim(3) alignment, APE/RPE) with a per-run record cache."""
from __future__ import annotations

import os
from concurrent.futures import as_completed
from dataclasses import dataclass
from pathlib import Path
from typing import Any

os.environ.setdefault("MPLBACKEND", "Agg")  # evo imports matplotlib; never depend on user-global settings

import evo
import numpy as np
from evo.core import metrics, sync
from evo.core.filters import FilterException
from evo.core.geometry import GeometryException
from evo.core.trajectory import PoseTrajectory3D

from analysis.core import record_cache
from analysis.core.convention import (
    DEFAULT_CONVENTION,
    Alignment,
    EvaluationConvention,
    align_trajectory,
    convention_from,
    rpe_metric,
)
from analysis.core.degeneracy import DEGENERACY_COLUMNS, ape_ratio, degeneracy_metrics, local_drift_pct
from analysis.core.table_status import RunStatus
from runners.atomic_io import atomic_write_json, sha256_bytes
from runners.code_version import source_code_version
from runners.config import cache_dir
from runners.progress import tqdm
from runners.trajectory_io import (
    EmptyTrajectoryError,
    TrajectoryFormatError,
    overflowing_row,
    read_tum_array,
    trajectory_from_array,
)
from runners.worker_pool import inheriting_context, worker_pool

RECORD_SCHEMA = "failure-or-drift/evaluation/1"
MEMO_SCHEMA = "failure-or-drift/evaluation-by-association/1"
# The convention that reproduces the archived Results_Consolidated/*/summary.csv values (analysis.core.convention).
ARCHIVE_CONVENTION: dict[str, Any] = DEFAULT_CONVENTION.as_dict()
# paths under the project root: the modules whose source decides a record
_EVAL_MODULES = ("analysis/core/evaluate.py", "runners/trajectory_io.py", "analysis/archive/ground_truth.py",
                 "analysis/core/convention.py", "analysis/core/degeneracy.py")


def code_version() -> str:
    """Hash of the evaluation modules' source and the evo version: a change invalidates cached records."""
    return source_code_version(Path(__file__).resolve().parents[2], _EVAL_MODULES, f"evo={evo.__version__}")


def evaluate_pair(gt: PoseTrajectory3D, est: PoseTrajectory3D, *, max_diff: float = DEFAULT_CONVENTION.max_diff,
                  rpe_delta: float = DEFAULT_CONVENTION.rpe_delta, rpe_unit: str = DEFAULT_CONVENTION.rpe_unit.value,
                  rpe_all_pairs: bool = False, correct_scale: bool = True, alignment: str | None = None) -> dict:
    """Associate (nearest time, ``max_diff`` s), align (``alignment``, default Sim(3); SE(3) when not
    ``correct_scale``), and compute APE/RPE RMSE; the values are validated as an ``EvaluationConvention``.

    APE: translation-part RMSE of the aligned estimate; RPE: translation-part RMSE over pose pairs
    ``rpe_delta`` apart (``rpe_unit`` ``"frames"`` or ``"metres"``), consecutive pairs unless ``rpe_all_pairs``.
    Neither input is modified. Returns counts, coverage (associated / GT poses), the associated time span
    and ``associable`` (False with ``error`` when nothing associates or the alignment is degenerate).
    """
    if alignment is None:
        alignment = Alignment.SIM3 if correct_scale else Alignment.SE3
    convention = convention_from(max_diff=max_diff, alignment=alignment, rpe_delta=rpe_delta, rpe_unit=rpe_unit,
                                 rpe_all_pairs=rpe_all_pairs)
    associated = associate(gt, est, max_diff)
    return evaluate_associated(gt, est, associated, convention) if isinstance(associated, tuple) else associated


def _empty_result(gt: PoseTrajectory3D, est: PoseTrajectory3D) -> dict[str, Any]:
    return {"n_gt": int(gt.num_poses), "n_est": int(est.num_poses), "n_assoc": 0,
            "coverage": 0.0, "t_first": float("nan"), "t_last": float("nan"),
            "time_span_s": float("nan"), "ape_rmse": float("nan"), "rpe_rmse": float("nan"),
            "scale": float("nan"), "associable": False, "error": None,
            **dict.fromkeys(DEGENERACY_COLUMNS, float("nan"))}


def associate(gt: PoseTrajectory3D, est: PoseTrajectory3D,
              max_diff: float) -> tuple[PoseTrajectory3D, PoseTrajectory3D] | dict[str, Any]:
    """evo's nearest-time association (copies), or the unassociable result saying why."""
    try:
        return sync.associate_trajectories(gt, est, max_diff=max_diff)
    except sync.SyncException as exc:
        out = _empty_result(gt, est)
        out["error"] = f"no pose associates with ground truth within {max_diff} s ({exc})"
        return out


def evaluate_associated(gt: PoseTrajectory3D, est: PoseTrajectory3D,
                        associated: tuple[PoseTrajectory3D, PoseTrajectory3D],
                        convention: EvaluationConvention) -> dict[str, Any]:
    """``evaluate_pair``'s result from an association already made: a function of the associated poses and
    the convention's alignment and RPE, never of the tolerance that found them (see ``association_key``)."""
    out = _empty_result(gt, est)
    gt_sync, est_sync = associated
    n = int(gt_sync.num_poses)
    out.update(n_assoc=n, coverage=n / gt.num_poses if gt.num_poses else float("nan"),
               t_first=float(gt_sync.timestamps[0]), t_last=float(gt_sync.timestamps[-1]),
               time_span_s=float(gt_sync.timestamps[-1] - gt_sync.timestamps[0]))
    shape = degeneracy_metrics(gt_sync, est_sync)  # no-information APE, thirds' Sim(3) scales (on copies)
    est_aligned = est_sync  # associate_trajectories returns copies: aligning it leaves ``est`` untouched
    try:
        scale = align_trajectory(est_aligned, gt_sync, convention.alignment)
    except GeometryException as exc:
        out["error"] = f"{convention.alignment.value} alignment failed on {n} associated pose(s): {exc}"
        return out
    if overflowing_row(est_aligned.positions_xyz) is not None or not np.isfinite(scale) or scale <= 0:
        out["error"] = (f"{convention.alignment.value} alignment of {n} associated pose(s) is degenerate "
                        f"(scale {float(scale):.6g}, or non-finite / overflowing aligned positions)")
        return out
    ape = metrics.APE(metrics.PoseRelation.translation_part)
    ape.process_data((gt_sync, est_aligned))
    out["ape_rmse"] = float(ape.get_statistic(metrics.StatisticsType.rmse))
    try:
        rpe = rpe_metric(convention)
        rpe.process_data((gt_sync, est_aligned))
        out["rpe_rmse"] = float(rpe.get_statistic(metrics.StatisticsType.rmse))
    except (metrics.MetricsException, FilterException) as exc:
        out["rpe_error"] = str(exc)
    out.update(shape, ape_ratio=ape_ratio(out["ape_rmse"], shape["ape_noinfo"]), scale=float(scale), associable=True,
               local_drift_pct=local_drift_pct(lambda length: _rpe_over_path(gt_sync, est_aligned, length),
                                               shape["path_length_m"]))
    return out


def _rpe_over_path(gt_sync: PoseTrajectory3D, est_aligned: PoseTrajectory3D, length_m: float) -> float:
    """evo's translation RPE RMSE over consecutive segments of ``length_m`` metres of the ground truth's path."""
    rpe = metrics.RPE(metrics.PoseRelation.translation_part, delta=length_m, delta_unit=metrics.Unit.meters,
                      all_pairs=False, pairs_from_reference=True)
    try:
        rpe.process_data((gt_sync, est_aligned))
    except (metrics.MetricsException, FilterException):
        return float("nan")
    return float(rpe.get_statistic(metrics.StatisticsType.rmse))


@dataclass(frozen=True)
class EvalTask:
    """One run to evaluate: its estimate file (absolute path + sha256) and the ground-truth key."""

    run_id: str
    est_path: str
    est_sha256: str
    gt_key: str
    gt_fingerprint: str


def record_key(task: EvalTask, convention: dict, version: str) -> str:
    """Cache key: estimate and ground-truth content, convention and code version."""
    return record_cache.content_key({"est": task.est_sha256, "gt": task.gt_fingerprint, "convention": convention,
                                     "code": version})


def record_path(task: EvalTask, key: str, root: Path) -> Path:
    return record_cache.record_file(root, task.run_id, key)


_WORKER_GT: dict[str, PoseTrajectory3D] = {}


def _init_worker(gt_arrays: dict[str, np.ndarray]) -> None:
    os.environ.setdefault("MPLBACKEND", "Agg")
    _WORKER_GT.clear()
    for key, arr in gt_arrays.items():
        traj = trajectory_from_array(arr, name=key)
        _ = traj.poses_se3  # convert once per worker: associated copies keep the cached SE(3) matrices
        _WORKER_GT[key] = traj


def association_key(task: EvalTask, associated: tuple[PoseTrajectory3D, PoseTrajectory3D], convention: dict,
                    version: str) -> str:
    """The key of a result by what decides it: the associated poses themselves (stamps, positions and
    orientations of both sides), the estimate and ground truth they came from, the alignment and RPE, the code.
    The tolerance is left out on purpose: another tolerance that pairs the same poses (most runs of the audit's
    sensitivity grid, whose tolerances differ by tens of milliseconds on 10 Hz stamps) gets the same result."""
    arrays = [part for traj in associated
              for part in (traj.timestamps, traj.positions_xyz, traj.orientations_quat_wxyz)]
    pairs = sha256_bytes(b"".join(np.ascontiguousarray(a, dtype=float).tobytes() for a in arrays))
    return record_cache.content_key({"est": task.est_sha256, "gt": task.gt_fingerprint, "pairs": pairs,
                                     "convention": convention_from(convention).without_tolerance(), "code": version})


def _evaluate_task(task: EvalTask, convention: dict, memo: tuple[Path, str] | None = None) -> dict:
    """Load, validate and evaluate one run (runs in a worker); every problem becomes the record's outcome, a
    run-table status value (``analysis.core.table_status.RunStatus``: OK, EMPTY, MALFORMED, INPUT_MISSING, UNASSOCIABLE).
    ``memo`` (folder, code version): reuse the result of an earlier evaluation that paired the same poses."""
    try:
        est = trajectory_from_array(read_tum_array(task.est_path), name=task.run_id)
    except EmptyTrajectoryError as exc:
        return {"outcome": RunStatus.EMPTY.value, "message": str(exc)}
    except TrajectoryFormatError as exc:
        return {"outcome": RunStatus.MALFORMED.value, "message": str(exc)}
    except FileNotFoundError as exc:
        return {"outcome": RunStatus.INPUT_MISSING.value, "message": str(exc)}
    gt = _WORKER_GT[task.gt_key]
    associated = associate(gt, est, convention["max_diff"])
    if not isinstance(associated, tuple):
        result = associated
    else:
        result = _memoised(task, gt, est, associated, convention, memo)
    if not result["associable"]:
        return {"outcome": RunStatus.UNASSOCIABLE.value, "message": f"{task.est_path}: {result['error']}",
                "metrics": result}
    return {"outcome": RunStatus.OK.value, "message": "", "metrics": result}


def _memoised(task: EvalTask, gt: PoseTrajectory3D, est: PoseTrajectory3D,
              associated: tuple[PoseTrajectory3D, PoseTrajectory3D], convention: dict,
              memo: tuple[Path, str] | None) -> dict:
    if memo is None:
        return evaluate_associated(gt, est, associated, convention_from(convention))
    folder, version = memo
    key = association_key(task, associated, convention, version)
    path = record_cache.record_file(folder, task.run_id, key)
    stored = record_cache.read_record(path, key, MEMO_SCHEMA)
    if stored is not None:
        return stored["metrics"]
    result = evaluate_associated(gt, est, associated, convention_from(convention))
    record_cache.write_record(path, {"schema": MEMO_SCHEMA, "key": key, "run_id": task.run_id, "metrics": result})
    return result


def _make_record(task: EvalTask, key: str, version: str, convention: dict, body: dict) -> dict:
    return {"schema": RECORD_SCHEMA, "run_id": task.run_id, "key": key, "code_version": version,
            "evo_version": evo.__version__, "convention": convention,
            "inputs": {"estimate": {"path": task.est_path, "sha256": task.est_sha256},
                       "ground_truth": {"key": task.gt_key, "fingerprint": task.gt_fingerprint}},
            **body}


def _evaluate_and_store(task: EvalTask, key: str, path: Path, version: str, convention: dict, cache: bool) -> dict:
    """Evaluate one task and (``cache``) write its record atomically, in the worker: writes overlap compute."""
    memo = (path.parent / record_cache.ASSOCIATION_MEMO_DIR, version) if cache else None
    record = _make_record(task, key, version, convention, _evaluate_task(task, convention, memo))
    if cache:
        atomic_write_json(path, record)
    return record


def _read_cached(path: Path, key: str) -> dict | None:
    return record_cache.read_record(path, key, RECORD_SCHEMA)  # None when absent, half-written or stale


def evaluation_cache_dir() -> Path:
    """Where evaluation records live (``<cache>/evaluation``)."""
    return cache_dir() / "evaluation"


def evaluate_runs(tasks: list[EvalTask], gt_arrays: dict[str, np.ndarray], *, workers: int | None = None,
                  cache: bool = True, cache_root: str | Path | None = None,
                  convention: EvaluationConvention | dict | None = None, progress: bool = True) -> dict[str, dict]:
    """Evaluate every task (process pool of ``workers``, default all CPUs), reusing cached records.

    A record is reused only when its key (estimate sha256, ground-truth fingerprint, convention, code
    version) matches; new records are written atomically, one JSON per run, as each finishes.
    """
    convention = convention_from(convention).as_dict()  # validated; its values enter every record's key
    version = code_version()
    root = Path(cache_root) if cache_root is not None else evaluation_cache_dir()
    records: dict[str, dict] = {}
    todo: list[tuple[EvalTask, str, Path]] = []
    for task in tasks:
        key = record_key(task, convention, version)
        path = record_path(task, key, root)
        cached = _read_cached(path, key) if cache else None
        if cached is not None:
            records[task.run_id] = cached
        else:
            todo.append((task, key, path))
    if not todo:
        return records
    workers = max(1, min(workers or os.cpu_count() or 1, len(todo)))
    bar = tqdm(total=len(todo), desc="evaluating runs (evo)", unit="run", disable=not progress)

    try:
        if workers == 1:
            _init_worker(gt_arrays)
            for task, key, path in todo:
                records[task.run_id] = _evaluate_and_store(task, key, path, version, convention, cache)
                bar.update()
        else:
            # Heaviest first so the pool does not end waiting on one long run.
            todo.sort(key=lambda item: -os.path.getsize(item[0].est_path) if os.path.exists(item[0].est_path) else 0)
            with worker_pool(workers, mp_context=inheriting_context(), initializer=_init_worker,
                             initargs=(gt_arrays,)) as pool:
                futures = [pool.submit(_evaluate_and_store, task, key, path, version, convention, cache)
                           for task, key, path in todo]
                for future in as_completed(futures):
                    record = future.result()
                    records[record["run_id"]] = record
                    bar.update()
    finally:
        bar.close()
    return records
