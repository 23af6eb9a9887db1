"""sparse_vo 0.6.0: optical flow between keyframes, epipolar-guided triangulation matching, the component-major
bundle adjustment. Each test would fail on a silently wrong answer: a shift recovered wrongly, a decoy matched off
its epipolar line, distorted flow positions fed to PnP, frames extracted that the flow should have placed."""
from __future__ import annotations

import os

os.environ.setdefault("MPLBACKEND", "Agg")

import cv2
import numpy as np
import pytest
from test_sparse_vo import KITTI, _synthetic_ba_problem, ape_percent

from runners.sequence_io import load_sequence
from runners.trackers import TrackingState, kernels
from runners.trackers.bundle_adjustment import _Problem, _solve_schur_lm
from runners.trackers.features import match_along_epipolar
from runners.trackers.geometry import PinholeCamera, fundamental_matrix, make_pose, transform_points
from runners.trackers.optical_flow import FlowParams, checked_flow
from runners.trackers.sparse_vo import SparseVO, SparseVOConfig
from runners.trackers.tracker_cli import camera_from_sequence

TUM = "sequences/tum_fr1_xyz_head90"
LK = FlowParams(window=11, levels=2, iterations=10, max_forward_backward_px=1.0)


def _texture(seed: int, shape=(240, 320)) -> np.ndarray:
    rng = np.random.default_rng(seed)
    return cv2.GaussianBlur(rng.integers(0, 256, shape).astype(np.uint8), (0, 0), 2.0)


def test_checked_flow_recovers_a_known_shift_and_drops_points_that_leave_the_image():
    previous = _texture(0)
    shift = np.array([3.3, -1.7])
    current = cv2.warpAffine(previous, np.float32([[1, 0, shift[0]], [0, 1, shift[1]]]), previous.shape[::-1],
                             flags=cv2.INTER_LINEAR, borderMode=cv2.BORDER_REFLECT)
    xs, ys = np.meshgrid(np.arange(20, 300, 20), np.arange(20, 220, 20))
    start = np.c_[xs.ravel(), ys.ravel()].astype(np.float32)
    start = np.r_[start, [[318.5, 100.0]]]  # moves to x = 321.8: outside a 320-wide image
    moved = checked_flow(previous, current, start, start, LK)
    inside = moved[:-1]
    assert np.isfinite(inside).all()
    error = np.linalg.norm(inside - (start[:-1] + shift), axis=1)
    assert np.median(error) < 0.05 and error.max() < 0.25  # sub-pixel, against a 3.7 px shift
    assert np.isnan(moved[-1]).all()


def test_checked_flow_rejects_tracks_into_an_unrelated_image():
    previous, unrelated = _texture(0), _texture(1)
    xs, ys = np.meshgrid(np.arange(20, 300, 10), np.arange(20, 220, 10))
    start = np.c_[xs.ravel(), ys.ravel()].astype(np.float32)
    moved = checked_flow(previous, unrelated, start, start, LK)
    assert np.isnan(moved[:, 0]).mean() > 0.9  # the forward-backward check drops what followed noise


def test_epipolar_matching_finds_the_true_pairs_and_ignores_a_decoy_off_the_line():
    rng = np.random.default_rng(5)
    camera = PinholeCamera(400.0, 400.0, 320.0, 240.0, 640, 480)
    points = np.c_[rng.uniform(-3, 3, 300), rng.uniform(-2, 2, 300), rng.uniform(5, 12, 300)]
    pose_a, pose_b = np.eye(4), make_pose(cv2.Rodrigues(np.array([0.0, 0.05, 0.0]))[0], [-0.5, 0.0, -0.1])
    px_a = camera.project(transform_points(pose_a, points))
    px_b = camera.project(transform_points(pose_b, points))
    descriptors = rng.integers(0, 256, (300, 32), dtype=np.uint8)
    order = rng.permutation(300)  # b's keypoints in another order
    desc_b, pts_b = descriptors[order].copy(), px_b[order].copy()
    # a decoy in b: keypoint a0's exact descriptor, 40 px off a0's epipolar line
    line = np.r_[px_a[0], 1.0] @ fundamental_matrix(pose_a, pose_b, camera).T
    normal = line[:2] / np.linalg.norm(line[:2])
    desc_b = np.r_[desc_b, descriptors[:1]]
    pts_b = np.r_[pts_b, [px_b[0] + 40.0 * normal]]
    qa, qb = match_along_epipolar(descriptors, desc_b, px_a, pts_b, fundamental_matrix(pose_a, pose_b, camera),
                                  np.full(len(pts_b), 2.0), 64, 0.8)
    matched = dict(zip(qa.tolist(), qb.tolist()))
    assert len(matched) >= 290
    assert all(order[b] == a for a, b in matched.items() if b < 300)
    assert 300 not in matched.values()  # the decoy's descriptor is perfect, but it is off the line


def test_closed_form_3x3_inverse_matches_lapack_on_damped_normal_blocks():
    rng = np.random.default_rng(2)
    J = rng.normal(size=(500, 4, 3))
    blocks = np.einsum("nki,nkj->nij", J, J) + 1e-3 * np.eye(3)       # symmetric positive definite, like V
    inverse = np.empty_like(blocks)
    for block, out in zip(blocks, inverse):
        kernels._inverse_3x3(block, out)
    assert np.allclose(inverse, np.linalg.inv(blocks), rtol=1e-9, atol=1e-12)


def test_bundle_adjustment_does_not_depend_on_the_order_of_observations():
    camera, point_map, keyframes, _, _ = _synthetic_ba_problem(seed=4)
    problem = _build_problem(camera, point_map, keyframes, np.arange)
    shuffled = _build_problem(camera, point_map, keyframes, lambda n: np.random.default_rng(0).permutation(n))
    poses_a, points_a, _, cost_a, _ = _solve_schur_lm(problem, 10)
    poses_b, points_b, _, cost_b, _ = _solve_schur_lm(shuffled, 10)
    assert abs(cost_a - cost_b) <= 1e-9 * cost_a
    assert np.allclose(poses_a, poses_b, atol=1e-9) and np.allclose(points_a, points_b, atol=1e-8)


def _build_problem(camera, point_map, keyframes, order_of) -> _Problem:
    """The window of ``_synthetic_ba_problem`` (3 free, 2 fixed keyframes) with its observations in a given order."""
    slots = keyframes[2:] + keyframes[:2]
    obs_kf = np.concatenate([np.full(len(kf.point_ids), s) for s, kf in enumerate(slots)])
    obs_point = np.concatenate([kf.point_ids for kf in slots])
    obs_px = np.concatenate([kf.features.pixels for kf in slots])
    order = order_of(len(obs_kf))
    return _Problem(np.array([kf.pose for kf in slots]), 3, point_map.positions[:400].copy(), obs_kf[order],
                    obs_point[order], obs_px[order], np.ones(len(order)), camera)


class _CountingExtractor:
    """Wraps a tracker's extractor to record which frames it extracted ORB features on."""

    def __init__(self, tracker: SparseVO):
        self.frames: list[int] = []
        self._extract, self._tracker = tracker.extractor.extract, tracker
        tracker.extractor.extract = self

    def __call__(self, gray, camera):
        self.frames.append(len(self._tracker._records))
        return self._extract(gray, camera)


def _run(sequence, config: SparseVOConfig) -> tuple[list, list[int]]:
    cv2.setNumThreads(1)
    tracker = SparseVO(camera_from_sequence(sequence), config, seed=0)
    counter = _CountingExtractor(tracker)
    for index in range(len(sequence)):
        tracker.process(index, float(sequence.timestamps[index]), sequence.read_frame(index, "gray"))
    return tracker.records(), counter.frames


@pytest.fixture(scope="module")
def kitti_flow(shared):
    sequence = load_sequence(shared / KITTI).head(70)
    return sequence, _run(sequence, SparseVOConfig()), _run(sequence, SparseVOConfig(flow_tracking=False))


def test_frames_between_keyframes_are_placed_by_flow_without_orb_extraction(kitti_flow):
    sequence, (records, extracted), (_, extracted_without_flow) = kitti_flow
    assert extracted_without_flow == list(range(len(sequence)))  # 0.5.0's path: every frame extracted
    flow_frames = sorted(set(range(len(sequence))) - set(extracted))
    assert len(flow_frames) >= 0.4 * len(sequence)
    assert all(records[i].state == TrackingState.OK and not records[i].is_keyframe for i in flow_frames)
    assert all(records[i].pose_wc is not None for i in flow_frames)
    assert all(records[i].is_keyframe for i in range(len(sequence)) if records[i].is_keyframe and i in extracted)


def test_flow_tracking_keeps_the_kitti_accuracy_of_descriptor_tracking(kitti_flow):
    sequence, (records, _), (records_without_flow, _) = kitti_flow
    assert TrackingState.LOST not in {r.state for r in records}
    ape, length = ape_percent(records, sequence)
    ape_without_flow, _ = ape_percent(records_without_flow, sequence)
    assert 100.0 * ape / length < 2.0, f"APE {ape:.3f} m over {length:.1f} m"
    assert ape < 1.5 * ape_without_flow, f"flow {ape:.3f} m against descriptors only {ape_without_flow:.3f} m"


def test_flow_on_a_distorted_camera_is_undistorted_before_pnp(shared):
    """TUM fr1 has strong radial distortion: flow follows the distorted image positions, PnP needs ideal ones.
    Feeding the raw flow positions to PnP would bend every flow frame's pose against its keyframes'."""
    sequence = load_sequence(shared / TUM).head(60)
    camera = camera_from_sequence(sequence)
    assert camera.has_distortion
    (records, extracted), (records_without_flow, _) = (_run(sequence, SparseVOConfig()),
                                                      _run(sequence, SparseVOConfig(flow_tracking=False)))
    assert len(extracted) < 0.6 * len(sequence)
    ape, _ = ape_percent(records, sequence)
    ape_without_flow, _ = ape_percent(records_without_flow, sequence)
    assert ape < 1.5 * ape_without_flow, f"flow {ape:.4f} m against descriptors only {ape_without_flow:.4f} m"


def test_a_frame_of_another_size_goes_to_descriptor_tracking_instead_of_crashing_the_flow(shared):
    sequence = load_sequence(shared / KITTI).head(24)
    tracker = SparseVO(camera_from_sequence(sequence), SparseVOConfig(), seed=0)
    for index in range(len(sequence) - 1):
        tracker.process(index, float(sequence.timestamps[index]), sequence.read_frame(index, "gray"))
    assert tracker._flow is not None  # the next frame would be placed by flow
    smaller = cv2.resize(sequence.read_frame(len(sequence) - 1, "gray"), None, fx=0.5, fy=0.5)
    record = tracker.process(len(sequence) - 1, float(sequence.timestamps[-1]), smaller)
    assert record.state in set(TrackingState)  # handled by the descriptor path, whatever it concludes
