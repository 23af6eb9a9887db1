"""The per-frame health columns of ``tracking_state.csv``, defined once (issue 26).

Every tracker writes one row per input frame. The table ``COLUMNS`` (name -> ``HealthColumn``) is the only
definition of a column: its type, what it means for each tracker, and whether a larger value means the tracker
is more sure of itself (``HIGHER_IS_HEALTHIER``) -- the analysis (``analysis.live.trust``) turns each signal into a
risk score by that direction and nothing else. The file layouts are derived from the table:

* ``EMBEDDED_LAYOUT`` (sparse_vo, flow_vo): the six columns every record had since 0.1 (``BASE``), then the
  ratio columns added by runners.trackers 0.3.0 (``RATIOS``);
* ``ORBSLAM3_LAYOUT``: ``BASE``, ORB-SLAM3's own state and the map id, then ``RATIOS``.

The ratio columns come last so that a reader of an older file (written before 0.3.0) finds every column it knew
at the same place; a column a file lacks is missing (``analysis.live.trust_frames.read_health`` gives NaN), never imputed. A ratio cell is
empty when its denominator did not exist on that frame (no RANSAC ran, no corner to track): missing, not zero.
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from enum import Enum


class Direction(str, Enum):
    """How a signal's value relates to the tracker's confidence."""

    HIGHER_IS_HEALTHIER = "higher_is_healthier"
    NONE = "none"            # an identifier or a label, not a signal


@dataclass(frozen=True)
class HealthColumn:
    name: str
    dtype: str               # "int" | "float" | "str"
    direction: Direction
    label: str               # short name for figures and sentences
    meaning: str             # what it measures, per tracker


COLUMNS: dict[str, HealthColumn] = {c.name: c for c in (
    HealthColumn("frame", "int", Direction.NONE, "frame", "index of the input frame (0-based)"),
    HealthColumn("timestamp", "str", Direction.NONE, "timestamp",
                 "the frame's own time, written so that it reads back as the same float64"),
    HealthColumn("state", "str", Direction.NONE, "state",
                 "runners.trackers.TrackingState: INIT, OK, LOST, RELOC, MOTION_MODEL (ORB-SLAM3's states mapped by "
                 "runners.trackers.orbslam3_maps.ORB_TO_PROJECT_STATE)"),
    HealthColumn("n_inliers", "int", Direction.HIGHER_IS_HEALTHIER, "inlier count",
                 "sparse_vo: PnP inliers of the final pose (initialisation: triangulated points); flow_vo: "
                 "corners in front of both cameras after the essential-matrix RANSAC (recoverPose); orbslam3: "
                 "TrackResult.num_tracked_points (map points tracked in the frame)"),
    HealthColumn("n_map_points", "int", Direction.HIGHER_IS_HEALTHIER, "map points",
                 "sparse_vo: live map points; flow_vo: corners held for the next frame (survivors of the "
                 "forward-backward check plus corners detected anew); orbslam3: "
                 "TrackResult.num_tracked_points (the bindings expose no map size)"),
    HealthColumn("keyframe", "int", Direction.NONE, "keyframe", "1 when the frame became a keyframe"),
    HealthColumn("orbslam3_state", "str", Direction.NONE, "ORB-SLAM3 state",
                 "orbslam3 only: ORB-SLAM3's own eTrackingState name"),
    HealthColumn("map_id", "int", Direction.NONE, "map id",
                 "orbslam3 only: the Atlas map the frame was tracked in (-1: none), derived from the states"),
    HealthColumn("n_correspondences", "int", Direction.HIGHER_IS_HEALTHIER, "correspondences",
                 "the denominator of inlier_ratio: sparse_vo: 2D-3D matches given to the PnP RANSAC that "
                 "produced the frame's pose (initialisation: 2D-2D matches of the essential matrix); flow_vo: "
                 "corners given to the essential-matrix RANSAC; orbslam3: keypoints extracted in the frame"),
    HealthColumn("inlier_ratio", "float", Direction.HIGHER_IS_HEALTHIER, "inlier ratio",
                 "n_inliers / n_correspondences of the estimate of this frame (sparse_vo, flow_vo: also when "
                 "the estimate was then rejected, e.g. a failed relocalisation); orbslam3: tracked map points / "
                 "keypoints; empty when no estimate was attempted, and on the frame where sparse_vo loses "
                 "tracking (several searches, none kept)"),
    HealthColumn("fb_survival", "float", Direction.HIGHER_IS_HEALTHIER, "forward-backward survival",
                 "flow_vo only: share of the corners tracked from the previous frame that pass the "
                 "forward-backward check (and stay inside the image); empty for the other trackers and on "
                 "frames with no corner to track"),
)}

BASE: tuple[str, ...] = ("frame", "timestamp", "state", "n_inliers", "n_map_points", "keyframe")
ORBSLAM3_OWN: tuple[str, ...] = ("orbslam3_state", "map_id")
RATIOS: tuple[str, ...] = ("n_correspondences", "inlier_ratio", "fb_survival")
EMBEDDED_LAYOUT: tuple[str, ...] = BASE + RATIOS
ORBSLAM3_LAYOUT: tuple[str, ...] = BASE + ORBSLAM3_OWN + RATIOS
SIGNALS: tuple[str, ...] = tuple(n for n, c in COLUMNS.items() if c.direction is Direction.HIGHER_IS_HEALTHIER)
# the distinct signals each tracker reports (the other signal columns of its layout are empty on every row, and
# ORB-SLAM3's n_map_points is a copy of its n_inliers -- the bindings expose no map size -- so not a signal of its own)
SIGNALS_BY_TRACKER: dict[str, tuple[str, ...]] = {
    "sparse_vo": ("n_inliers", "n_map_points", "n_correspondences", "inlier_ratio"),
    "flow_vo": ("n_inliers", "n_map_points", "n_correspondences", "inlier_ratio", "fb_survival"),
    "orbslam3": ("n_inliers", "n_correspondences", "inlier_ratio"),
}


def ratio(numerator: int, denominator: int) -> float:
    """numerator / denominator, NaN when there is no denominator (nothing was attempted: missing, not zero)."""
    return float(numerator) / float(denominator) if denominator > 0 else math.nan


def format_ratio(value: float | None) -> str:
    """A ratio cell: 6 significant digits, empty when missing."""
    if value is None or not math.isfinite(value):
        return ""
    return f"{value:.6g}"


def format_count(value: int | None) -> str:
    """A count cell, empty when missing."""
    return "" if value is None else str(int(value))
