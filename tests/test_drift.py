"""Drift against distance travelled (analysis.live.drift) on generated trajectories: the growth is recovered, the
monocular scale is corrected, runs without a trajectory stay absent."""
from __future__ import annotations

import numpy as np
import pandas as pd
import pytest
from scipy.spatial.transform import Rotation

from analysis.live.drift import (
    ALIGN_SHARE,
    NO_TRAJECTORY,
    drift_applies,
    drift_curves,
    drift_findings,
    drift_summary,
    figure_drift,
    per_tracker_condition,
    run_drift,
)
from analysis.live.live_records import LiveGroundTruth
from runners.synthetic_scene import Route, SceneConfig, camera_poses
from runners.vocabulary import CLEAN_CONDITION

SLOPE = 0.03  # 3 cm of error per metre travelled after the alignment part


def _rows(poses: np.ndarray, times: np.ndarray) -> np.ndarray:
    quats = Rotation.from_matrix(poses[:, :3, :3]).as_quat()
    return np.column_stack([times, poses[:, :3, 3], quats])


@pytest.fixture(scope="module")
def route():
    """The long figure-eight's ground truth (no rendering: poses only), as TUM rows."""
    config = SceneConfig(n_frames=400, route=Route.FIGURE_EIGHT.value)
    return _rows(camera_poses(config), config.timestamps())


def _drifting(gt: np.ndarray, slope: float, scale: float = 1.0) -> np.ndarray:
    """The truth, exact over the first ALIGN_SHARE of the route, then off vertically by slope x (distance beyond
    it), in a frame scaled by ``scale`` and shifted (a monocular estimate's unknown scale and origin)."""
    steps = np.linalg.norm(np.diff(gt[:, 1:4], axis=0), axis=1)
    distance = np.concatenate([[0.0], np.cumsum(steps)])       # arc length, independent of evo
    start = ALIGN_SHARE * distance[-1]
    est = gt.copy()
    est[:, 2] += slope * np.clip(distance - start, 0.0, None)
    est[:, 1:4] = scale * est[:, 1:4] + np.array([3.0, -1.0, 2.0])
    return est


def test_error_growing_linearly_with_distance_gives_its_slope_and_scale_does_not_matter(route):
    for scale in (1.0, 0.37):
        curve = run_drift(route, _drifting(route, SLOPE, scale))
        assert curve is not None and curve["in_alignment"].iloc[0] and not curve["in_alignment"].iloc[-1]
        assert curve["error_m"][curve["in_alignment"]].max() < 1e-6        # aligned exactly where it started
        after = curve[~curve["in_alignment"]]
        slope = np.polyfit(after["distance_m"], after["error_m"], 1)[0]
        assert slope == pytest.approx(SLOPE, rel=1e-3)
        steps = np.linalg.norm(np.diff(route[:, 1:4], axis=0), axis=1)
        assert curve["distance_m"].iloc[-1] == pytest.approx(steps.sum(), rel=1e-9)


def test_summary_keeps_absent_runs_absent_and_measures_the_rest(route, tmp_path):
    est = tmp_path / "est.tum"
    np.savetxt(est, _drifting(route, SLOPE, 2.0), fmt="%.9f")
    base = {"branch": "clean", "condition": CLEAN_CONDITION, "severity": np.nan}
    table = pd.DataFrame([
        {**base, "run_id": "ok", "method": "flow_vo", "seed": 0, "status": "ok", "valid": True, "est_path": str(est)},
        {**base, "run_id": "failed", "method": "flow_vo", "seed": 1, "status": "crash", "valid": False,
         "est_path": np.nan},
        {**base, "run_id": "gone", "method": "orbslam3", "seed": 0, "status": "ok", "valid": True,
         "est_path": str(tmp_path / "deleted.tum")},
    ])
    gt = LiveGroundTruth("figure_eight", route, route[:, 0], "gt", "fp")
    curves = drift_curves(table, gt)
    assert set(curves["run_id"]) == {"ok"}
    summary = drift_summary(table, curves).set_index("run_id")
    assert list(summary.index) == ["ok", "failed", "gone"]                 # every run keeps its row
    assert summary.loc["ok", "drift_pct"] == pytest.approx(100 * SLOPE, rel=1e-3)
    assert summary.loc["ok", "peak_error_m"] == pytest.approx(summary.loc["ok", "end_error_m"])  # it only grows
    for absent in ("failed", "gone"):
        assert summary.loc[absent, "drift"] == NO_TRAJECTORY
        assert summary.loc[absent, ["tracked_m", "end_error_m", "peak_error_m", "drift_pct"]].isna().all()  # never imputed
    medians = per_tracker_condition(drift_summary(table, curves)).set_index("method")
    assert medians.loc["orbslam3", "runs measured"] == "0 of 1" and np.isnan(medians.loc["orbslam3", "drift_pct"])
    text = drift_findings(drift_summary(table, curves), gt)
    assert f"{100 * SLOPE:.1f} %" in text and "1 of 1 runs absent" in text
    figure_drift(curves, drift_summary(table, curves), gt)


def test_drift_is_drawn_only_on_a_sequence_long_enough(route):
    assert drift_applies(LiveGroundTruth("long", route, route[:, 0], "gt", "fp"))
    assert not drift_applies(LiveGroundTruth("head", route[:40], route[:40, 0], "gt", "fp"))


def test_an_estimate_that_never_overlaps_the_ground_truth_has_no_curve(route):
    late = route.copy()
    late[:, 0] += 1000.0
    assert run_drift(route, late) is None


def test_an_estimate_without_drift_on_a_route_that_starts_straight_shows_no_growth():
    """30 m straight, a quarter turn, 30 m straight: the estimate is the truth in another frame and scale with 1 cm
    noise, so whatever it shows as error is the alignment's. Aligned on the straight first 10 % alone, the roll about
    the road is free and the noise sets it, swinging the second leg off by metres; the alignment must grow until the
    route turns."""
    from analysis.live.drift import well_posed_count

    rng = np.random.default_rng(0)
    leg = np.linspace(0.0, 30.0, 150)
    arc = np.linspace(0.0, np.pi / 2, 40)
    xyz = np.concatenate([np.c_[leg, np.zeros(150), np.zeros(150)],
                          np.c_[30 + 8 * np.sin(arc), 8 - 8 * np.cos(arc), np.zeros(40)],
                          np.c_[np.full(150, 38.0), 8 + leg, np.zeros(150)]])
    times = np.arange(len(xyz)) / 10.0
    gt = np.column_stack([times, xyz, np.tile([0.0, 0.0, 0.0, 1.0], (len(xyz), 1))])
    est = gt.copy()
    rotation = Rotation.from_rotvec([0.3, -0.2, 1.0])
    est[:, 1:4] = 0.5 * rotation.apply(xyz + rng.normal(0, 0.01, xyz.shape)) + np.array([1.0, 2.0, 3.0])
    assert well_posed_count(xyz, 10) > 150                      # the straight start alone is not enough
    curve = run_drift(gt, est)
    assert curve is not None
    assert curve["error_m"].max() < 0.1, curve["error_m"].max()
