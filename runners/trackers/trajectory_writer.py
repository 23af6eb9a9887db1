"""Per-frame tracker records and their files: TUM trajectory, tracking_state.csv, tracker_info.json."""
from __future__ import annotations

import csv
import io
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Iterable

import numpy as np
from scipy.spatial.transform import Rotation

from runners.atomic_io import atomic_write_json, atomic_write_text
from runners.trackers import TrackingState
from runners.trackers.health import EMBEDDED_LAYOUT, format_count, format_ratio

TRAJECTORY_FILE = "trajectory.tum"
STATE_FILE = "tracking_state.csv"
INFO_FILE = "tracker_info.json"
STATE_COLUMNS = EMBEDDED_LAYOUT  # defined (with every column's meaning) in runners.trackers.health


@dataclass
class FrameRecord:
    """What a tracker reports for one input frame; ``pose_wc`` (4x4 camera-to-world) is None if untracked.

    The last three fields are the health ratios of ``runners.trackers.health`` (None / NaN: not measured)."""

    frame_index: int
    timestamp: float
    state: TrackingState
    n_inliers: int
    n_map_points: int
    is_keyframe: bool
    pose_wc: np.ndarray | None
    n_correspondences: int | None = None
    inlier_ratio: float | None = None
    fb_survival: float | None = None


def format_timestamp(timestamp: float) -> str:
    """The shortest text that reads back as exactly the same float64 (the sequence's own time)."""
    return repr(float(timestamp))


def tum_text(records: Iterable[FrameRecord]) -> str:
    """TUM lines ``t tx ty tz qx qy qz qw`` for every record with a pose, in frame order."""
    lines = []
    for record in records:
        if record.pose_wc is None:
            continue
        position = record.pose_wc[:3, 3]
        qx, qy, qz, qw = Rotation.from_matrix(record.pose_wc[:3, :3]).as_quat()
        values = " ".join(f"{v:.9f}" for v in (*position, qx, qy, qz, qw))
        lines.append(f"{format_timestamp(record.timestamp)} {values}")
    return "\n".join(lines) + ("\n" if lines else "")


def state_csv_text(records: Iterable[FrameRecord]) -> str:
    buffer = io.StringIO()
    writer = csv.writer(buffer, lineterminator="\n")
    writer.writerow(STATE_COLUMNS)
    for r in records:
        writer.writerow([r.frame_index, format_timestamp(r.timestamp), TrackingState(r.state).value,
                         int(r.n_inliers), int(r.n_map_points), int(bool(r.is_keyframe)),
                         format_count(r.n_correspondences), format_ratio(r.inlier_ratio),
                         format_ratio(r.fb_survival)])
    return buffer.getvalue()


def write_tracker_outputs(out_dir: Path, records: list[FrameRecord], info: dict[str, Any]) -> dict[str, Path]:
    """Atomically write the three output files; returns their paths by role."""
    out_dir = Path(out_dir)
    paths = {"trajectory": out_dir / TRAJECTORY_FILE, "tracking_state": out_dir / STATE_FILE,
             "tracker_info": out_dir / INFO_FILE}
    atomic_write_text(paths["trajectory"], tum_text(records))
    atomic_write_text(paths["tracking_state"], state_csv_text(records))
    atomic_write_json(paths["tracker_info"], info)
    return paths


def records_to_trajectory(records: Iterable[FrameRecord]):
    """The records with a pose as an evo ``PoseTrajectory3D`` (camera-to-world, frame timestamps)."""
    from evo.core.trajectory import PoseTrajectory3D

    tracked = [r for r in records if r.pose_wc is not None]
    if not tracked:
        raise ValueError("no record has a pose: the trajectory is empty")
    quat_xyzw = Rotation.from_matrix(np.array([r.pose_wc[:3, :3] for r in tracked])).as_quat()
    return PoseTrajectory3D(positions_xyz=np.array([r.pose_wc[:3, 3] for r in tracked]),
                            orientations_quat_wxyz=np.roll(quat_xyzw, 1, axis=1),
                            timestamps=np.array([r.timestamp for r in tracked], dtype=np.float64))


def state_counts(records: Iterable[FrameRecord]) -> dict[str, int]:
    counts: dict[str, int] = {}
    for r in records:
        key = TrackingState(r.state).value
        counts[key] = counts.get(key, 0) + 1
    return counts
