"""Per-frame measured error of a live run, beside the health signals its tracker reported (issue 26).

For every frame ``t`` of a run with ``n`` frames (the rows of its ``tracking_state.csv``) and a horizon ``k``:

* ``local_error``: evo's RPE (translation part, delta 1 frame, RMSE) of the window ``t .. t+k`` after a Sim(3)
  (Umeyama) alignment of that window alone to the ground truth. Defined only when every frame of the window has
  a pose (and, for ORB-SLAM3, all in one map) and a ground-truth pose; missing otherwise. A window that would run
  past the run's last frame ``n-1`` is missing: no ground truth after the last frame is ever read (the ground
  truth is first reduced to one pose per frame of the run, ``frame_ground_truth``).
* ``lost_within``: for a frame with a pose whose next ``k`` frames exist, 1 when one of them has no pose (the
  tracker stopped returning poses: LOST, RECENTLY_LOST, a new map's initialisation), else 0; missing otherwise.

Ground truth is matched to each frame with evo (``sync.matching_time_indices``, the study's 0.01 s). The health
columns come from ``runners.trackers.health``; a column an older record lacks is NaN (missing, never imputed).
"""
from __future__ import annotations

from pathlib import Path

import numpy as np
import pandas as pd
from scipy.spatial.transform import Rotation

from analysis.core.convention import DEFAULT_CONVENTION
from runners.run_record import TRACKER_OUTPUT_DIR
from runners.trackers import TrackingState
from runners.trackers.health import COLUMNS
from runners.trackers.trajectory_writer import STATE_FILE
from runners.trajectory_io import EmptyTrajectoryError, read_tum_array

DEFAULT_HORIZON = 5
FRAME_COLUMNS: tuple[str, ...] = ("frame", "tracked", "healthy", "local_error", "lost_within")
_DTYPES = {"int": "Int64", "float": "float64", "str": "string"}


def read_health(path: str | Path) -> pd.DataFrame:
    """``tracking_state.csv`` with every column of ``health.COLUMNS`` (those the file lacks: missing)."""
    table = pd.read_csv(path, dtype={"timestamp": str, "state": str, "orbslam3_state": str})
    for name, column in COLUMNS.items():
        if name not in table:
            table[name] = pd.NA
        table[name] = table[name].astype(_DTYPES[column.dtype]) if column.dtype != "float" \
            else pd.to_numeric(table[name], errors="coerce").astype("float64")
    return table


def state_file(run_dir: str | Path) -> Path:
    """The run's ``tracking_state.csv`` (the runner keeps the tracker's files under ``tracker_output/``)."""
    run_dir = Path(run_dir)
    nested = run_dir / TRACKER_OUTPUT_DIR / STATE_FILE
    return nested if nested.is_file() else run_dir / STATE_FILE


def poses_by_frame(trajectory: str | Path | None, frame_times: np.ndarray) -> np.ndarray:
    """(n, 4, 4) camera-to-world pose of every frame (NaN where the trajectory has none); rows matched to the
    frames by time (the trackers write each frame's own timestamp)."""
    poses = np.full((len(frame_times), 4, 4), np.nan)
    if trajectory is None or not Path(trajectory).is_file():
        return poses
    try:
        rows = read_tum_array(trajectory, min_poses=1)
    except EmptyTrajectoryError:
        return poses
    return _fill(poses, rows, frame_times, 1e-6)


def _fill(poses: np.ndarray, rows: np.ndarray, frame_times: np.ndarray, max_diff: float) -> np.ndarray:
    from evo.core import sync

    if len(rows) == 0 or len(frame_times) == 0:
        return poses
    frames, matched = sync.matching_time_indices(np.asarray(frame_times, float), rows[:, 0], max_diff=max_diff)
    for f, r in zip(frames, matched):
        pose = np.eye(4)
        pose[:3, :3] = Rotation.from_quat(rows[r, 4:8]).as_matrix()
        pose[:3, 3] = rows[r, 1:4]
        poses[f] = pose
    return poses


def frame_ground_truth(gt_rows: np.ndarray, frame_times: np.ndarray,
                       max_diff: float = DEFAULT_CONVENTION.max_diff) -> np.ndarray:
    """(n, 4, 4) ground-truth pose of each of the run's ``n`` frames (NaN: no ground truth within ``max_diff``).

    This is the only place ground truth enters: one pose per frame of the run, so a window can never reach
    ground truth after the run's last frame."""
    return _fill(np.full((len(frame_times), 4, 4), np.nan), np.asarray(gt_rows, float), frame_times, max_diff)


def _inverse(poses: np.ndarray) -> np.ndarray:
    out = np.zeros_like(poses)
    rotation_t = np.transpose(poses[:, :3, :3], (0, 2, 1))
    out[:, :3, :3] = rotation_t
    out[:, :3, 3] = -np.einsum("nij,nj->ni", rotation_t, poses[:, :3, 3])
    out[:, 3, 3] = 1.0
    return out


def window_error(est: np.ndarray, gt: np.ndarray, times: np.ndarray | None = None) -> float:
    """RPE (translation part, delta 1 frame, RMSE) of one window after a Sim(3) alignment of the window alone.

    The alignment is evo's Umeyama (``evo.core.geometry.umeyama_alignment``, what ``PoseTrajectory3D.align``
    with ``correct_scale`` calls); the RPE is evo's definition, ||trans((Q_i^-1 Q_i+1)^-1 (P_i^-1 P_i+1))||,
    computed on the arrays: relative poses do not see the alignment's rotation and translation, only its scale,
    and ``align`` formats every matrix for its debug log (most of its cost). tests/test_trust.py checks the value
    against ``evo.core.metrics.RPE`` on aligned ``PoseTrajectory3D`` windows."""
    from evo.core.geometry import GeometryException, umeyama_alignment

    try:
        _, _, scale = umeyama_alignment(est[:, :3, 3].T, gt[:, :3, 3].T, with_scale=True)
    except GeometryException:  # a degenerate window (no motion): no scale to align
        return float("nan")
    scaled = est.copy()
    scaled[:, :3, 3] *= scale
    rel_est = _inverse(scaled[:-1]) @ scaled[1:]
    rel_gt = _inverse(gt[:-1]) @ gt[1:]
    errors = np.linalg.norm((_inverse(rel_gt) @ rel_est)[:, :3, 3], axis=1)
    return float(np.sqrt(np.mean(errors ** 2)))


def local_errors(est: np.ndarray, gt: np.ndarray, times: np.ndarray, horizon: int = DEFAULT_HORIZON,
                 segment: np.ndarray | None = None) -> np.ndarray:
    """``window_error`` of ``t .. t+horizon`` for every frame t (NaN when the window is incomplete, leaves one
    ``segment`` -- ORB-SLAM3's map --, or runs past the last frame ``len(est) - 1``)."""
    if horizon < 2:
        raise ValueError(f"local error: the horizon must be at least 2 frames (3 poses to align), got {horizon}")
    n = len(est)
    out = np.full(n, np.nan)
    complete = np.isfinite(est).all(axis=(1, 2)) & np.isfinite(gt).all(axis=(1, 2))
    for t in range(n - horizon):
        window = slice(t, t + horizon + 1)
        if not complete[window].all():
            continue
        if segment is not None and len(set(segment[window].tolist())) != 1:
            continue
        out[t] = window_error(est[window], gt[window])
    return out


def lost_within(tracked: np.ndarray, horizon: int = DEFAULT_HORIZON) -> np.ndarray:
    """1.0 when frame t has a pose and one of frames t+1 .. t+horizon has none, 0.0 when all have one; NaN for a
    frame without a pose or whose next ``horizon`` frames are not all in the run."""
    tracked = np.asarray(tracked, bool)
    n = len(tracked)
    out = np.full(n, np.nan)
    for t in range(n - horizon):
        if tracked[t]:
            out[t] = float(not tracked[t + 1:t + horizon + 1].all())
    return out


def run_frames(run_dir: str | Path, trajectory: str | Path | None, gt_rows: np.ndarray,
               horizon: int = DEFAULT_HORIZON, max_diff: float = DEFAULT_CONVENTION.max_diff) -> pd.DataFrame:
    """The run's health columns with ``FRAME_COLUMNS`` added (one row per frame of ``tracking_state.csv``)."""
    health = read_health(state_file(run_dir))
    times = health["timestamp"].astype(float).to_numpy()
    est = poses_by_frame(trajectory, times)
    gt = frame_ground_truth(gt_rows, times, max_diff)
    segment = health["map_id"].fillna(-1).to_numpy() if health["map_id"].notna().any() else None
    tracked = np.isfinite(est).all(axis=(1, 2))
    health["tracked"] = tracked
    health["healthy"] = (health["state"] == TrackingState.OK.value).to_numpy(bool)
    health["local_error"] = local_errors(est, gt, times, horizon, segment)
    health["lost_within"] = lost_within(tracked, horizon)
    return health
