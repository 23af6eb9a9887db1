"""Sparse keyframe ORB VO on the shared real sequences: accuracy, explicit LOST, BA and features."""
from __future__ import annotations

import os

os.environ.setdefault("MPLBACKEND", "Agg")

import cv2
import numpy as np
import pytest
from evo.core import sync
from scipy.spatial.transform import Rotation

from analysis.core.evaluate import evaluate_pair
from runners.sequence_io import load_sequence
from runners.trackers import TrackingState
from runners.trackers.bundle_adjustment import BundleSolver, local_bundle_adjustment
from runners.trackers.failure_inputs import FailureFrames, write_sequence_with_failure_tail
from runners.trackers.features import FrameFeatures, GridOrbExtractor, match_by_projection
from runners.trackers.geometry import PinholeCamera, make_pose, transform_points
from runners.trackers.local_map import Keyframe, PointMap
from runners.trackers.sparse_vo import SparseVO, SparseVOConfig
from runners.trackers.tracker_cli import camera_from_sequence, run_tracker
from runners.trackers.trajectory_writer import records_to_trajectory

KITTI = "sequences/kitti_07_head160"


def ape_percent(records, sequence) -> tuple[float, float]:
    """Project convention (analysis.core.evaluate: evo, max_diff 0.01, Sim(3), APE translation RMSE) and the
    length of the associated ground-truth path."""
    estimate = records_to_trajectory(records)
    result = evaluate_pair(sequence.groundtruth(), estimate, max_diff=0.01)
    gt, _ = sync.associate_trajectories(sequence.groundtruth(), estimate, max_diff=0.01)
    return result["ape_rmse"], gt.path_length


@pytest.fixture(scope="module")
def kitti_run(shared):
    cv2.setNumThreads(1)
    sequence = load_sequence(shared / KITTI).head(70)
    records, info = run_tracker(SparseVO, SparseVOConfig(), sequence, seed=0)
    return sequence, records, info


def test_kitti_prefix_is_tracked_with_bounded_ape(kitti_run):
    sequence, records, info = kitti_run
    assert len(records) == len(sequence)
    states = {r.state for r in records}
    assert TrackingState.LOST not in states
    assert sum(r.pose_wc is not None for r in records) >= 0.95 * len(sequence)
    assert sum(r.is_keyframe for r in records) >= 5
    ape, length = ape_percent(records, sequence)
    assert length > 25.0  # the 70-frame prefix drives ~30 m
    assert 100.0 * ape / length < 2.0, f"APE {ape:.3f} m over {length:.1f} m"


def test_timestamps_are_the_sequence_own(kitti_run):
    sequence, records, _ = kitti_run
    assert [r.timestamp for r in records] == [float(t) for t in sequence.timestamps]


@pytest.mark.parametrize("kind", [FailureFrames.NOISE, FailureFrames.BLACK])
def test_declares_lost_when_frames_turn_to_garbage(shared, tmp_path, kind):
    path = write_sequence_with_failure_tail(shared / KITTI, tmp_path / "seq", n_real=30, n_failure=12, kind=kind)
    sequence = load_sequence(path)
    records, _ = run_tracker(SparseVO, SparseVOConfig(), sequence, seed=0)
    real, garbage = records[:30], records[30:]
    assert all(r.state == TrackingState.OK for r in real[5:])
    assert all(r.state == TrackingState.LOST for r in garbage)
    assert all(r.pose_wc is None for r in garbage)  # LOST frames get no pose: the run stops returning poses


def test_relocalises_after_a_short_gap(shared, tmp_path):
    path = write_sequence_with_failure_tail(shared / KITTI, tmp_path / "seq", n_real=30, n_failure=2, n_resume=6)
    records, _ = run_tracker(SparseVO, SparseVOConfig(), load_sequence(path), seed=0)
    states = [r.state for r in records]
    assert states[30:32] == [TrackingState.LOST] * 2
    assert TrackingState.RELOC in states[32:]
    resumed = states.index(TrackingState.RELOC)
    assert all(s == TrackingState.OK for s in states[resumed + 1:])
    assert all(r.pose_wc is not None for r in records[resumed:])


def test_grid_bucketing_spreads_features(shared):
    sequence = load_sequence(shared / KITTI)
    gray = sequence.read_frame(0)
    camera = camera_from_sequence(sequence)
    bucketed = GridOrbExtractor(n_features=800, cell_size=48).extract(gray, camera)
    plain_orb = cv2.ORB_create(nfeatures=800)
    plain = np.array([kp.pt for kp in plain_orb.detect(gray, None)])
    assert 700 <= len(bucketed) <= 800

    def occupied_cells(xy: np.ndarray) -> int:
        return len({(int(x // 48), int(y // 48)) for x, y in xy})

    assert occupied_cells(bucketed.pixels) > occupied_cells(plain)
    assert bucketed.descriptors.shape == (len(bucketed), 32)


def test_projection_matching_finds_the_right_keypoints():
    rng = np.random.default_rng(3)
    pixels = rng.uniform(0, 500, (300, 2))
    descriptors = rng.integers(0, 256, (300, 32), dtype=np.uint8)
    frame = FrameFeatures(pixels, descriptors, np.zeros(300, int))
    chosen = rng.choice(300, 100, replace=False)
    projected = pixels[chosen] + rng.normal(0, 1.0, (100, 2))
    map_desc = descriptors[chosen].copy()
    map_desc[:, 0] ^= 0b101  # two flipped bits: still the nearest descriptor
    q, t = match_by_projection(projected, map_desc, frame, radius=5.0)
    assert len(q) >= 95
    assert np.array_equal(chosen[q], t)


def _synthetic_ba_problem(seed: int = 0, point_noise: float = 0.3, pose_noise: float = 0.05):
    rng = np.random.default_rng(seed)
    camera = PinholeCamera(500.0, 500.0, 320.0, 240.0, 640, 480)
    points = np.c_[rng.uniform(-4, 4, 400), rng.uniform(-3, 3, 400), rng.uniform(6, 15, 400)]
    poses = [make_pose(Rotation.from_rotvec([0, 0.02 * k, 0]).as_matrix(), [-0.3 * k, 0, -0.2 * k])
             for k in range(5)]
    point_map = PointMap()
    noisy = points + rng.normal(0, point_noise, points.shape)
    ids = point_map.add(noisy, np.zeros((len(points), 32), np.uint8))
    keyframes = []
    for k, pose in enumerate(poses):
        px = camera.project(transform_points(pose, points)) + rng.normal(0, 0.2, (len(points), 2))
        features = FrameFeatures(px, np.zeros((len(px), 32), np.uint8), np.zeros(len(px), int))
        perturbed = pose.copy()
        if k >= 2:  # the first two are held fixed (gauge and scale), the others start perturbed
            perturbed = make_pose(Rotation.from_rotvec(rng.normal(0, pose_noise / 5, 3)).as_matrix(),
                                  rng.normal(0, pose_noise, 3)) @ pose
        kf = Keyframe(k, perturbed, features)
        kf.point_ids[:] = ids
        keyframes.append(kf)
    return camera, point_map, keyframes, poses, points


def test_bundle_adjustment_recovers_poses_and_points():
    camera, point_map, keyframes, true_poses, true_points = _synthetic_ba_problem()
    error_before = max(np.linalg.norm(kf.pose[:3, 3] - T[:3, 3]) for kf, T in zip(keyframes, true_poses))
    point_error_before = np.median(np.linalg.norm(point_map.positions[:400] - true_points, axis=1))
    report = local_bundle_adjustment(keyframes, point_map, camera, n_window=5, n_fixed=2, max_iterations=30,
                                     solver=BundleSolver.SCHUR_LM)
    assert report is not None and report.n_keyframes_fixed == 2 and report.n_keyframes_free == 3
    assert report.final_cost < 0.05 * report.initial_cost
    error_after = max(np.linalg.norm(kf.pose[:3, 3] - T[:3, 3]) for kf, T in zip(keyframes, true_poses))
    assert error_after < 0.2 * error_before
    point_error = np.median(np.linalg.norm(point_map.positions[:400] - true_points, axis=1))
    assert point_error < 0.25 * point_error_before
    assert report.n_outliers_removed < 0.05 * report.n_observations


def test_schur_lm_and_scipy_least_squares_agree_near_the_optimum():
    solutions = {}
    for solver in BundleSolver:
        camera, point_map, keyframes, _, _ = _synthetic_ba_problem(seed=1, point_noise=0.02, pose_noise=0.01)
        report = local_bundle_adjustment(keyframes, point_map, camera, n_window=5, n_fixed=2, max_iterations=50,
                                         solver=solver)
        assert report.final_cost < 0.5 * report.initial_cost
        solutions[solver] = (report.final_cost, np.array([kf.pose for kf in keyframes]))
    (cost_a, poses_a), (cost_b, poses_b) = solutions.values()
    assert abs(cost_a - cost_b) < 0.1 * max(cost_a, cost_b)
    assert np.abs(poses_a - poses_b).max() < 0.01


def test_matching_with_nothing_passing_returns_empty():
    frame = FrameFeatures(np.array([[10.0, 10.0], [50.0, 50.0]]), np.zeros((2, 32), np.uint8), np.zeros(2, int))
    far_descriptor = np.full((1, 32), 255, np.uint8)  # distance 256 > max_distance
    q, t = match_by_projection(np.array([[10.0, 11.0]]), far_descriptor, frame, radius=5.0)
    assert len(q) == 0 and len(t) == 0


def test_frozen_image_never_initialises_and_does_not_crash(shared):
    sequence = load_sequence(shared / KITTI)
    gray = sequence.read_frame(0)
    tracker = SparseVO(camera_from_sequence(sequence), SparseVOConfig(), seed=0)
    for index in range(6):
        tracker.process(index, 0.1 * index, gray)
    records = tracker.records()
    assert [r.state for r in records] == [TrackingState.INIT] * 6
    assert all(r.pose_wc is None for r in records)


def test_low_texture_frames_use_the_lower_fast_threshold(shared):
    sequence = load_sequence(shared / KITTI)
    blurred = cv2.GaussianBlur(sequence.read_frame(0), (0, 0), 6)
    camera = camera_from_sequence(sequence)
    strict = GridOrbExtractor(n_features=2000, fast_threshold=12).extract(blurred, camera)
    fallback = GridOrbExtractor(n_features=2000, fast_threshold=12, min_fast_threshold=5).extract(blurred, camera)
    assert len(fallback) > len(strict)
