"""flow_vo 0.4.0's and 0.5.0's replacements for OpenCV calls, checked against what they replaced on generated geometry.

Each replacement was made for speed (issue 25); a silently wrong one would still give a trajectory, only a worse
one, so these tests compare with the OpenCV result or with the known truth directly.
"""
from __future__ import annotations

import cv2
import numpy as np
import pytest

from runners.trackers.flow_vo import FlowVO, FlowVOConfig
from runners.trackers.geometry import (
    PinholeCamera,
    _ray_depths,
    essential_motion,
    make_pose,
    parallax_degrees,
    transform_points,
    triangulate,
    two_view_depths,
)
from runners.trackers.seeded import ESSENTIAL_SOLVERS, EssentialMethod, find_essential, frame_rng

CAMERA = PinholeCamera(450.0, 450.0, 320.0, 240.0, 640, 480, ())


def _project(pose: np.ndarray, points: np.ndarray) -> np.ndarray:
    return CAMERA.project(transform_points(pose, points))


def _scene(seed: int, rotvec, translation) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    rng = np.random.default_rng(seed)
    points = rng.uniform([-4, -3, 3], [4, 3, 15], (300, 3))
    rotation, _ = cv2.Rodrigues(np.asarray(rotvec, float).reshape(3, 1))
    motion = make_pose(rotation, translation)
    return motion, _project(np.eye(4), points) + rng.normal(0, 0.3, (300, 2)), \
        _project(motion, points) + rng.normal(0, 0.3, (300, 2))


@pytest.mark.parametrize("seed, rotvec, translation", [
    (0, [0.01, 0.04, 0.0], [0.2, 0.0, 0.9]),     # forward, as on KITTI
    (1, [0.03, -0.02, 0.01], [-0.5, 0.1, 0.1]),  # sideways, as on TUM
    (2, [0.0, 0.1, 0.0], [0.1, 0.0, -0.6]),      # backwards while turning
])
def test_essential_motion_picks_the_motion_recover_pose_picks_and_the_true_one(seed, rotvec, translation):
    motion, pixels_a, pixels_b = _scene(seed, rotvec, translation)
    E, mask = cv2.findEssentialMat(pixels_a, pixels_b, CAMERA.K, cv2.RANSAC, 0.999, 1.0)
    R, t = essential_motion(E, CAMERA, pixels_a, pixels_b, mask.ravel() > 0)
    _, R_cv, t_cv, _ = cv2.recoverPose(E, pixels_a, pixels_b, CAMERA.K, mask=mask.copy())
    assert np.allclose(R, R_cv, atol=1e-9) and np.allclose(t, t_cv.ravel(), atol=1e-9)
    true_t = motion[:3, 3] / np.linalg.norm(motion[:3, 3])
    assert np.degrees(np.arccos(np.clip(true_t @ t, -1, 1))) < 5.0
    assert np.degrees(np.linalg.norm(cv2.Rodrigues(R @ motion[:3, :3].T)[0])) < 1.0


def test_ray_depths_are_the_depths_in_both_cameras():
    motion, pixels_a, pixels_b = _scene(3, [0.02, 0.05, 0.01], [0.3, 0.01, 0.05])
    rng = np.random.default_rng(3)
    points = rng.uniform([-4, -3, 3], [4, 3, 15], (300, 3))  # the same points as _scene draws first
    rays_a = np.c_[_project(np.eye(4), points), np.ones(300)] @ np.linalg.inv(CAMERA.K).T
    rays_b = np.c_[_project(motion, points), np.ones(300)] @ np.linalg.inv(CAMERA.K).T
    depths = _ray_depths(motion[:3, :3], motion[:3, 3], rays_a, rays_b)
    assert np.allclose(depths[:, 0], points[:, 2], rtol=1e-9)
    assert np.allclose(depths[:, 1], transform_points(motion, points)[:, 2], rtol=1e-9)


def test_two_view_depths_match_the_dlt_triangulation_and_the_true_parallax():
    """0.5.0 replaced flow_vo's DLT triangulation (and the rays and parallax around it) by the closed-form two-ray
    least squares: on noisy correspondences the two agree to well below the noise, and both match the truth."""
    motion, pixels_a, pixels_b = _scene(5, [0.02, -0.03, 0.01], [0.4, 0.05, 0.3])
    points_true = np.random.default_rng(5).uniform([-4, -3, 3], [4, 3, 15], (300, 3))
    depth_a, depth_b, parallax = two_view_depths(motion[:3, :3], motion[:3, 3], CAMERA, pixels_a, pixels_b)
    points_dlt = triangulate(np.eye(4), motion, CAMERA, pixels_a, pixels_b)
    assert np.median(np.abs(depth_a - points_dlt[:, 2]) / points_dlt[:, 2]) < 1e-3
    assert np.median(np.abs(depth_b - transform_points(motion, points_dlt)[:, 2]) / points_dlt[:, 2]) < 1e-3
    assert np.median(np.abs(depth_a - points_true[:, 2]) / points_true[:, 2]) < 0.02
    centre_b = -motion[:3, :3].T @ motion[:3, 3]
    assert np.median(np.abs(parallax - parallax_degrees(np.zeros(3), centre_b, points_true))) < 0.05


@pytest.mark.parametrize("method", list(EssentialMethod))
def test_every_essential_method_is_solved_reproducibly_per_seed_and_rejects_outliers(method):
    assert set(ESSENTIAL_SOLVERS) == set(EssentialMethod)
    motion, pixels_a, pixels_b = _scene(4, [0.01, 0.03, 0.0], [0.3, 0.0, 0.8])
    pixels_b[::7] += np.random.default_rng(4).uniform(-40, 40, pixels_b[::7].shape)  # outliers: a real choice
    results = {seed: find_essential(frame_rng(seed, 1), pixels_a, pixels_b, CAMERA.K, 0.999, 0.5, 300, method)
               for seed in (0, 1, 2)}
    masks = {seed: mask.ravel() for seed, (_, mask) in results.items()}
    again = find_essential(frame_rng(0, 1), pixels_a, pixels_b, CAMERA.K, 0.999, 0.5, 300, method)
    assert np.array_equal(again[1].ravel(), masks[0])                   # reproducible per seed
    assert masks[0][::7].mean() < 0.2                                   # the outliers are rejected
    R, t = essential_motion(results[0][0], CAMERA, pixels_a, pixels_b, masks[0] > 0)
    true_t = motion[:3, 3] / np.linalg.norm(motion[:3, 3])
    assert np.degrees(np.arccos(np.clip(true_t @ t, -1, 1))) < 5.0     # and the motion is the true one


@pytest.mark.parametrize("detect_halve_at, bound_px", [(2000, 0.5), (700, 1.0)])
def test_corners_of_a_wide_frame_are_found_on_a_halved_copy_at_their_full_resolution_place(detect_halve_at, bound_px):
    """A checkerboard 1280 px wide (crossings at k*40 - 0.5 in pixel-centre coordinates): at full resolution every
    corner is within half a pixel of a crossing, on the halved copy within half of its pixel (1 px), so the
    coordinates were mapped back to the full frame and not merely doubled."""
    square = 40
    ys, xs = np.mgrid[0:400, 0:1280]
    board = (((xs // square) + (ys // square)) % 2 * 200 + 28).astype(np.uint8)
    board = cv2.GaussianBlur(board, (3, 3), 0.8)
    wide = PinholeCamera(600.0, 600.0, 640.0, 200.0, 1280, 400, ())
    tracker = FlowVO(wide, FlowVOConfig(detect_halve_at=detect_halve_at), seed=0)
    corners = tracker._detect(board, 200).reshape(-1, 2)
    assert len(corners) > 50
    crossing = np.round((corners + 0.5) / square) * square - 0.5
    assert np.abs(corners - crossing).max() <= bound_px + 1e-6
