"""Embedded CPU trackers: a sparse keyframe ORB VO (explicit failure) and a flow VO (silent drift)."""
from __future__ import annotations

from enum import Enum

TRACKERS_VERSION = "0.8.0"  # 0.8.0: sparse_vo's bundle adjustment and epipolar matching as compiled loops (issue 25, runners/trackers/kernels.py; same equations, other summation order); flow_vo unchanged
# 0.7.0: sparse_vo faster again and re-validated (issue 25: windowed matching in the initialisation, at most 300 points followed by the flow, a 9 px Lucas-Kanade window); flow_vo unchanged
# 0.6.0: sparse_vo faster and re-validated (issue 25: frames between keyframes placed from the map points followed by optical flow, new points matched along their epipolar lines, the bundle adjustment's Schur complement as three matrix products); flow_vo unchanged
# 0.5.0: flow_vo faster again and re-validated (issue 25: 3-level Lucas-Kanade of 5 iterations, the backward check started where the track was, top-ups at 80 % of the last, lean MAGSAC++, closed-form two-view depths); sparse_vo unchanged
# 0.4.0: flow_vo faster and re-validated (issue 25: MAGSAC++, 9 px Lucas-Kanade, corners found on a halved copy of wide frames; benchmarks/bench_tracker_versions.py); sparse_vo unchanged
# 0.3.0: tracking_state.csv gains the health ratios (runners.trackers.health); trajectories unchanged
# 0.2.0: the seed drives every RANSAC draw (runners.trackers.seeded)


class TrackerName(str, Enum):
    """Embedded tracker names (the values are the config / CLI strings)."""

    SPARSE_VO = "sparse_vo"
    FLOW_VO = "flow_vo"


class TrackingState(str, Enum):
    """Per-frame tracking state written to ``tracking_state.csv``."""

    INIT = "INIT"
    OK = "OK"
    LOST = "LOST"
    RELOC = "RELOC"
    MOTION_MODEL = "MOTION_MODEL"


__all__ = ["TRACKERS_VERSION", "TrackerName", "TrackingState"]
