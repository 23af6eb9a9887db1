"""Time-supported coverage of a run: tracked share of the sequence's duration and its longest gaps.

Pose counts mix keyframe density, input subsampling and tracking loss (the paper's caveat), so coverage
here is measured on the time axis instead: the share of the sequence's duration ``[t_start, t_end]``
between the first and the last returned pose, and the longest interval without a pose, both as seconds
and as a share of the duration. A keyframe-only exporter shows its keyframe spacing as gaps; compare
``longest_gap_frames`` with the tracker's keyframe policy before reading a gap as tracking loss.

An attempted run that returned nothing has coverage 0 and an untracked span equal to the whole
duration (a measurement, not an imputation); configurations never run have no row at all.
"""
from __future__ import annotations

from dataclasses import asdict, dataclass
from typing import Iterable

import numpy as np
import pandas as pd

COVERAGE_COLUMNS: tuple[str, ...] = (
    "seq_t_start", "seq_t_end", "seq_duration_s", "n_pose_times", "time_t_first", "time_t_last",
    "time_coverage", "longest_gap_s", "longest_gap_share", "longest_gap_frames", "head_gap_s", "tail_gap_s",
    "longest_untracked_s", "longest_untracked_share",
)


@dataclass(frozen=True)
class TimeCoverage:
    """Time-axis coverage of one trajectory against its sequence's frame times."""

    seq_t_start: float
    seq_t_end: float
    seq_duration_s: float
    n_pose_times: int
    time_t_first: float
    time_t_last: float
    time_coverage: float
    longest_gap_s: float
    longest_gap_share: float
    longest_gap_frames: float
    head_gap_s: float
    tail_gap_s: float
    longest_untracked_s: float
    longest_untracked_share: float

    def as_dict(self) -> dict[str, float | int]:
        return asdict(self)


def _as_sorted_times(values: Iterable[float], what: str) -> np.ndarray:
    array = np.asarray(list(values) if not isinstance(values, np.ndarray) else values, dtype=np.float64).ravel()
    if array.size and not np.all(np.isfinite(array)):
        raise ValueError(f"time_coverage: {what} hold NaN or infinite values")
    return np.unique(array)


def time_coverage(pose_times: Iterable[float], frame_times: Iterable[float]) -> TimeCoverage:
    """Coverage of ``pose_times`` (s) over the span of the sequence's ``frame_times`` (s).

    Pose times outside the sequence's span are clipped to it (a tracker cannot cover time that the
    sequence does not have). ``longest_gap_*`` is the longest interval between consecutive poses (NaN
    with fewer than two poses); ``head_gap_s`` / ``tail_gap_s`` are the untracked spans before the first
    and after the last pose; ``longest_untracked_*`` is the largest of all three.
    """
    frames = _as_sorted_times(frame_times, "frame times")
    if frames.size < 2:
        raise ValueError(f"time_coverage: a sequence needs at least two frame times, got {frames.size}")
    start, end = float(frames[0]), float(frames[-1])
    duration = end - start
    frame_period = float(np.median(np.diff(frames)))
    poses = np.clip(_as_sorted_times(pose_times, "pose times"), start, end)
    poses = np.unique(poses)
    if poses.size == 0:
        return TimeCoverage(start, end, duration, 0, np.nan, np.nan, 0.0, np.nan, np.nan, np.nan,
                            duration, duration, duration, 1.0)
    first, last = float(poses[0]), float(poses[-1])
    head, tail = first - start, end - last
    longest_gap = float(np.max(np.diff(poses))) if poses.size >= 2 else np.nan
    untracked = max(head, tail, 0.0 if np.isnan(longest_gap) else longest_gap)
    return TimeCoverage(
        seq_t_start=start, seq_t_end=end, seq_duration_s=duration, n_pose_times=int(poses.size),
        time_t_first=first, time_t_last=last, time_coverage=(last - first) / duration,
        longest_gap_s=longest_gap, longest_gap_share=longest_gap / duration,
        longest_gap_frames=longest_gap / frame_period, head_gap_s=head, tail_gap_s=tail,
        longest_untracked_s=untracked, longest_untracked_share=untracked / duration,
    )


def coverage_frame(runs: pd.DataFrame, pose_times: dict[str, np.ndarray],
                   frame_times: dict[str, np.ndarray], *, run_id_col: str = "run_id",
                   sequence_col: str = "sequence") -> pd.DataFrame:
    """One coverage row per run of ``runs`` (indexed like it), columns ``COVERAGE_COLUMNS``.

    ``pose_times[run_id]`` are the run's pose stamps (absent or empty: the run returned nothing);
    ``frame_times[sequence]`` are that sequence's frame stamps. A run whose sequence has no frame
    times is an error naming the run, never a silent NaN.
    """
    rows = []
    for _, run in runs.iterrows():
        sequence = run[sequence_col]
        if sequence not in frame_times:
            raise KeyError(f"coverage_frame: no frame times for sequence {sequence!r} (run {run[run_id_col]})")
        stamps = pose_times.get(run[run_id_col], np.empty(0))
        rows.append(time_coverage(stamps, frame_times[sequence]).as_dict())
    return pd.DataFrame(rows, index=runs.index, columns=list(COVERAGE_COLUMNS))


def coverage_summary(table: pd.DataFrame, by: tuple[str, ...] = ("branch", "method")) -> pd.DataFrame:
    """Median and minimum time coverage and median longest gap per group (runs with a coverage row)."""
    missing = [c for c in (*by, "time_coverage", "longest_untracked_share") if c not in table.columns]
    if missing:
        raise ValueError(f"coverage_summary: table lacks column(s) {missing}")
    rows = table[table["time_coverage"].notna()]
    grouped = rows.groupby(list(by), observed=True)
    return pd.DataFrame({
        "n_runs": grouped.size(),
        "median_time_coverage": grouped["time_coverage"].median(),
        "min_time_coverage": grouped["time_coverage"].min(),
        "share_full_coverage": grouped["time_coverage"].apply(lambda v: float((v >= 0.999).mean())),
        "median_longest_untracked_share": grouped["longest_untracked_share"].median(),
    }).reset_index()
