"""Load the live study's run records (``runs/seq=.../run.json``) into the archive reproduction's run-table schema.

Every complete run folder becomes one row with the same columns as ``analysis.archive.run_table`` (``COLUMNS``),
evaluated with the same evo convention (``analysis.core.evaluate``: nearest-time association within 0.01 s,
Sim(3) alignment, translation RMSE of APE and of RPE at delta 1 frame), plus the live-only columns
``LIVE_COLUMNS``: seed, temporal mode, the runner's own status, resources and time-supported coverage.

Runner status -> table status: OK -> evaluated (OK / UNASSOCIABLE / EMPTY); EMPTY -> EMPTY; CRASH ->
CRASH; TIMEOUT and KILLED_MEMORY -> KILLED; SETUP_ERROR (tracker never started) -> MISSING, whose
validity stays missing. A trajectory with fewer poses than evaluation needs (``MIN_POSES``) is
UNASSOCIABLE: the tracker returned something, but nothing evaluable. An unreadable trajectory file of a
run the runner called OK is MALFORMED (no verdict, validity missing); one the runner already judged (a
NaN or 7-column trajectory of a diverged tracker: CRASH) keeps the runner's verdict. A cell never run
has no row.
"""
from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path
from typing import Mapping

import numpy as np
import pandas as pd

from analysis.archive.run_status import RunStatus, validity
from analysis.archive.run_table import COLUMNS, FLOAT_COLUMNS, INT_COLUMNS, apply_evaluation
from analysis.core.convention import DEFAULT_CONVENTION
from analysis.core.degeneracy import VERDICT_COLUMN, VERDICT_REASON_COLUMN, verdict_columns
from analysis.core.evaluate import EvalTask, evaluate_runs
from analysis.core.null_model import attach_nulls
from analysis.live.time_coverage import COVERAGE_COLUMNS, time_coverage
from runners.atomic_io import sha256_bytes, sha256_file
from runners.run_paths import RUN_RECORD_FILE, iter_complete_runs
from runners.run_record import TRACKER_OUTPUT_DIR, TRAJECTORY_FILE, load_run_record
from runners.trajectory_io import MIN_POSES, EmptyTrajectoryError, TrajectoryFormatError, read_tum_array
from runners.vocabulary import (
    CLEAN_CONDITION,
    CLEAN_CORRUPTION,
    Branch,
    RunnerStatus,
    default_branch,
)

LIVE_GROUP = "live"
LIVE_COLUMNS: tuple[str, ...] = ("seed", "temporal", "run_status", "wall_time_s", "peak_rss_bytes",
                                 "n_frames", "deterministic") + COVERAGE_COLUMNS
RUNNER_TO_TABLE: dict[RunnerStatus, RunStatus] = {
    RunnerStatus.EMPTY: RunStatus.EMPTY,
    RunnerStatus.CRASH: RunStatus.CRASH,
    RunnerStatus.TIMEOUT: RunStatus.KILLED,
    RunnerStatus.KILLED_MEMORY: RunStatus.KILLED,
    RunnerStatus.SETUP_ERROR: RunStatus.MISSING,
}


@dataclass(frozen=True)
class LiveGroundTruth:
    """Ground truth of one tracked sequence, cropped to its frames' time span, and its frame times."""

    sequence: str
    data: np.ndarray          # (n, 8) TUM rows t tx ty tz qx qy qz qw
    frame_times: np.ndarray
    path: str
    fingerprint: str


def ground_truth_of(sequence_name: str, sequence_dir: str | Path, *,
                    max_diff: float = DEFAULT_CONVENTION.max_diff) -> LiveGroundTruth:
    """Load the sequence (``runners.sequence_io``) and crop its ground truth to the frames' time span."""
    from runners.sequence_io import load_sequence

    sequence = load_sequence(sequence_dir)
    trajectory = sequence.groundtruth()
    if trajectory is None:
        raise FileNotFoundError(f"{sequence_dir}: sequence {sequence_name!r} has no ground truth to evaluate against")
    quat_xyzw = np.roll(trajectory.orientations_quat_wxyz, -1, axis=1)
    data = np.column_stack([trajectory.timestamps, trajectory.positions_xyz, quat_xyzw])
    start, end = sequence.timestamps[0] - max_diff, sequence.timestamps[-1] + max_diff
    data = data[(data[:, 0] >= start) & (data[:, 0] <= end)]
    if len(data) == 0:
        raise ValueError(f"{sequence.groundtruth_path}: no ground-truth pose within the frames' time span "
                         f"[{start:.3f}, {end:.3f}] s")
    fingerprint = sha256_bytes(np.ascontiguousarray(data).tobytes())
    return LiveGroundTruth(sequence_name, data, np.asarray(sequence.timestamps, dtype=float),
                           str(sequence.groundtruth_path), fingerprint)


def branch_and_condition(corruption: str, parameters: Mapping, branch: str = "") -> tuple[str, str]:
    """(branch, condition) of a run: the run key's ``branch``; for a key without one (folders written before run
    keys had a branch) the record's own recorded ``branch``, else ``runners.vocabulary.default_branch``."""
    if corruption == CLEAN_CORRUPTION:
        return Branch.CLEAN.value, CLEAN_CONDITION
    recorded = branch or parameters.get("branch")
    nested = parameters.get("corruption")
    if not recorded and isinstance(nested, Mapping):
        recorded = nested.get("branch")
    if recorded:
        return Branch(recorded).value, corruption
    return default_branch(corruption).value, corruption


def _pose_times(path: Path) -> np.ndarray:
    try:
        return read_tum_array(path, min_poses=1)[:, 0]
    except (FileNotFoundError, EmptyTrajectoryError):
        return np.empty(0)


def _trajectory_file(folder: Path) -> Path | None:
    """The run's committed trajectory, else the tracker's raw one (a 0-byte file for an EMPTY run), else None."""
    for candidate in (folder / TRAJECTORY_FILE, folder / TRACKER_OUTPUT_DIR / TRAJECTORY_FILE):
        if candidate.is_file():
            return candidate
    return None


def _base_row(key, folder: Path, record, runs_root: Path, temporal: str) -> dict:
    branch, condition = branch_and_condition(key.corruption, record.parameters or {}, key.branch)
    files = [{"path": f"{folder.relative_to(runs_root).as_posix()}/{name}", "sha256": digest, "role": "run_output"}
             for name, digest in sorted((record.files or {}).items())]
    files.append({"path": f"{folder.relative_to(runs_root).as_posix()}/{RUN_RECORD_FILE}",
                  "sha256": sha256_file(folder / RUN_RECORD_FILE), "role": "run_record"})
    return {
        "run_id": key.run_id, "group": LIVE_GROUP, "branch": branch, "method": key.tracker,
        "sequence": key.seq, "condition": condition,
        "severity": None if key.corruption == CLEAN_CORRUPTION else key.severity,
        "status_message": record.message or "", "metric_source": "none", "run_dir": str(folder),
        "source_files": json.dumps(files), "seed": key.seed,
        "temporal": (record.parameters or {}).get("temporal", temporal), "run_status": record.status.value,
        "wall_time_s": record.wall_time_s, "peak_rss_bytes": record.peak_rss_bytes,
        "n_frames": (record.inputs or {}).get("n_frames"),
        "deterministic": (record.tracker or {}).get("deterministic"),  # as the run's adapter declared it
    }


def load_live_runs(runs_root: str | Path, ground_truths: Mapping[str, LiveGroundTruth], *,
                   temporal: str = "per_frame", workers: int | None = None, cache: bool = True,
                   cache_root: str | Path | None = None, progress: bool = True,
                   run_ids: set[str] | None = None) -> pd.DataFrame:
    """One run-table row per complete run under ``runs_root`` (only those in ``run_ids`` if given), by run id.

    ``ground_truths`` maps each run key's ``seq`` to its ground truth; a run of an unknown sequence is
    an error naming the run. ``temporal`` labels runs whose record does not say its temporal mode.
    """
    runs_root = Path(runs_root)
    rows: dict[str, dict] = {}
    tasks: list[EvalTask] = []
    for key, folder in iter_complete_runs(runs_root):
        if run_ids is not None and key.run_id not in run_ids:
            continue
        try:
            record = load_run_record(folder)
        except (ValueError, OSError) as error:  # an unreadable run.json: this run's row says so, the rest go on
            rows[key.run_id] = _unreadable_row(key, folder, error)
            continue
        if key.seq not in ground_truths:
            raise KeyError(f"{folder / RUN_RECORD_FILE}: no ground truth given for sequence {key.seq!r}")
        gt = ground_truths[key.seq]
        row = _base_row(key, folder, record, runs_root, temporal)
        est = _trajectory_file(folder)
        malformed = None
        try:
            pose_times = _pose_times(est) if est is not None else np.empty(0)
        except TrajectoryFormatError as error:
            pose_times, malformed = np.empty(0), str(error)
        row["n_est"] = len(pose_times)
        if est is not None:
            row["est_path"] = str(est)
        committed = est is not None and est == folder / TRAJECTORY_FILE
        if malformed is not None and record.status is RunnerStatus.OK:  # a diverged tracker's CRASH stays CRASH
            row.update(status=RunStatus.MALFORMED.value, status_message=malformed)
        elif record.status is RunnerStatus.OK and committed and len(pose_times) >= MIN_POSES:
            row.update(status=None, gt_path=gt.path)
            tasks.append(EvalTask(key.run_id, str(est), sha256_file(est), key.seq, gt.fingerprint))
        elif record.status is RunnerStatus.OK and not committed:
            row.update(status=RunStatus.INPUT_MISSING.value,
                       status_message=f"{folder / TRAJECTORY_FILE}: the runner said OK but wrote no trajectory")
        elif record.status is RunnerStatus.OK and len(pose_times) == 0:
            row.update(status=RunStatus.EMPTY.value,
                       status_message=f"{est}: the runner said OK but the trajectory holds no pose")
        elif record.status is RunnerStatus.OK:
            row.update(status=RunStatus.UNASSOCIABLE.value,
                       status_message=f"{est}: {len(pose_times)} pose(s), at least {MIN_POSES} needed to evaluate")
        else:
            row["status"] = RUNNER_TO_TABLE[record.status].value
        tracked = row["status"] not in (RunStatus.MISSING.value, RunStatus.MALFORMED.value)
        try:
            coverage = time_coverage(pose_times if tracked else [], gt.frame_times).as_dict() if tracked else {}
        except ValueError as error:  # e.g. a 1-frame sequence: this run is unevaluable, the others are evaluated
            if row["status"] is None:
                tasks.pop()
            row.update(status=RunStatus.UNEVALUABLE.value, status_message=f"{folder / RUN_RECORD_FILE}: {error}")
            coverage = {}
        row.update({name: coverage.get(name, np.nan) for name in COVERAGE_COLUMNS})
        rows[key.run_id] = row
    gt_arrays = {seq: gt.data for seq, gt in ground_truths.items()}
    records = evaluate_runs(tasks, gt_arrays, workers=workers, cache=cache, cache_root=cache_root,
                            progress=progress) if tasks else {}
    for run_id, evaluation in records.items():
        apply_evaluation(rows[run_id], evaluation)
    return _to_frame(list(rows.values()), gt_arrays, cache)


def _unreadable_row(key, folder: Path, error: Exception) -> dict:
    """The row of a run whose record cannot be read: its key's fields, UNEVALUABLE, the reason."""
    branch, condition = branch_and_condition(key.corruption, {}, key.branch)
    return {"run_id": key.run_id, "group": LIVE_GROUP, "branch": branch, "method": key.tracker, "sequence": key.seq,
            "condition": condition, "severity": None if key.corruption == CLEAN_CORRUPTION else key.severity,
            "status": RunStatus.UNEVALUABLE.value, "status_message": str(error), "metric_source": "none",
            "run_dir": str(folder), "seed": key.seed}


def _to_frame(rows: list[dict], gt_arrays: Mapping[str, np.ndarray], cache: bool = True) -> pd.DataFrame:
    columns = list(COLUMNS) + [c for c in LIVE_COLUMNS if c not in COLUMNS]
    table = pd.DataFrame(rows).reindex(columns=columns)
    if table.empty:
        return table.astype({"valid": "boolean"})
    table["status_message"] = table["status_message"].fillna("")
    table["valid"] = pd.array([validity(RunStatus(s)) for s in table["status"]], dtype="boolean")
    for name in [*FLOAT_COLUMNS, *COVERAGE_COLUMNS, "wall_time_s"]:
        if name in table:
            table[name] = pd.to_numeric(table[name], errors="coerce").astype("float64")
    table["deterministic"] = table["deterministic"].astype("boolean")
    for name in [*INT_COLUMNS, "seed", "peak_rss_bytes", "n_frames"]:
        table[name] = pd.to_numeric(table[name], errors="coerce").astype("Int64")
    table = attach_nulls(table, gt_arrays, cache=cache)  # each run's null: its sequence's, over its span
    table[[VERDICT_COLUMN, VERDICT_REASON_COLUMN]] = verdict_columns(table)
    return table.sort_values("run_id").reset_index(drop=True)
