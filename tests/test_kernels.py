"""The compiled loops of ``runners.trackers.kernels`` against independent numpy references: a dense, finite-difference
bundle-adjustment system, and brute-force epipolar matching. Each would catch a silently wrong answer that the
tracker would still run on (a missed Schur term, a wrong tie rule, a transposed block)."""
from __future__ import annotations

import cv2
import numpy as np

from runners.trackers import kernels
from runners.trackers.bundle_adjustment import HUBER_PX, _intrinsics, _left_update, _points_csr, _Problem
from runners.trackers.features import _LEXSORT_BELOW, _words, best_first_within, match_along_epipolar
from runners.trackers.geometry import PinholeCamera, fundamental_matrix, make_pose, transform_points

CAMERA = PinholeCamera(450.0, 460.0, 320.0, 240.0, 640, 480)


def _problem(seed: int = 0) -> _Problem:
    """Two free and one fixed keyframe; 40 points, each seen by two or three of them, one point seen twice by the
    first keyframe, noisy pixels (some beyond the Huber bound) and per-observation scale sigmas."""
    rng = np.random.default_rng(seed)
    points = np.c_[rng.uniform(-2, 2, 40), rng.uniform(-1.5, 1.5, 40), rng.uniform(4, 9, 40)]
    poses = np.array([make_pose(cv2.Rodrigues(rng.normal(0, 0.03, 3))[0], [0.3 * k, 0.05 * k, 0.1 * k])
                      for k in range(3)])
    obs_kf, obs_point = [], []
    for k in range(3):
        seen = np.flatnonzero(rng.random(40) < 0.8) if k else np.arange(40)
        obs_kf += [k] * len(seen)
        obs_point += seen.tolist()
    obs_kf.append(0)      # point 5 observed a second time by keyframe 0
    obs_point.append(5)
    obs_kf, obs_point = np.array(obs_kf), np.array(obs_point)
    order = np.argsort(obs_kf, kind="stable")
    obs_kf, obs_point = obs_kf[order], obs_point[order]
    px = np.array([CAMERA.project(transform_points(poses[k], points[j:j + 1]))[0] for k, j in zip(obs_kf, obs_point)])
    px += rng.normal(0, 1.5, px.shape)
    px[::7] += 6.0  # beyond the Huber bound: weights below 1
    noisy = points + rng.normal(0, 0.05, points.shape)
    return _Problem(poses, 2, noisy, obs_kf, obs_point, px, 1.2 ** -rng.integers(0, 4, len(obs_kf)).astype(float),
                    CAMERA)


def _residual_vector(p: _Problem, poses: np.ndarray, points: np.ndarray) -> np.ndarray:
    residual, _ = kernels.reprojection(poses, points, p.obs_kf, p.obs_point, p.obs_px, p.obs_inv_sigma,
                                       _intrinsics(p.camera))
    return residual.ravel()


def _dense_jacobian(p: _Problem) -> np.ndarray:
    """Central differences of the whitened residuals in the left-multiplied pose increments and the points."""
    n_pose, n_points = 6 * p.n_free, len(p.points)
    J = np.zeros((2 * len(p.obs_kf), n_pose + 3 * n_points))
    eps = 1e-6
    for column in range(n_pose + 3 * n_points):
        plus, minus = [], []
        for sign, out in ((1.0, plus), (-1.0, minus)):
            step = np.zeros(n_pose + 3 * n_points)
            step[column] = sign * eps
            poses = np.r_[_left_update(p.poses[:p.n_free], step[:n_pose].reshape(-1, 6)), p.poses[p.n_free:]]
            out.append(_residual_vector(p, poses, p.points + step[n_pose:].reshape(-1, 3)))
        J[:, column] = (plus[0] - minus[0]) / (2 * eps)
    return J


def test_reduced_system_and_point_steps_match_a_dense_schur_complement():
    p = _problem()
    lam = 1e-2
    residual, _ = kernels.reprojection(p.poses, p.points, p.obs_kf, p.obs_point, p.obs_px, p.obs_inv_sigma,
                                       _intrinsics(p.camera))
    H, g_p, V, g_l, W = kernels.normal_equations(p.poses, p.points, p.obs_kf, p.obs_point, p.obs_inv_sigma,
                                                 residual, _intrinsics(p.camera), p.n_free, HUBER_PX)
    point_obs, point_start = _points_csr(p)
    S, rhs, V_inv = kernels.reduced_system(H, g_p, V, g_l, W, p.obs_kf, point_obs, point_start, lam)

    norm = np.linalg.norm(residual, axis=1)
    weight = np.repeat(np.where(norm <= HUBER_PX, 1.0, HUBER_PX / norm), 2)
    assert (weight < 1).any() and (weight == 1).any()
    J = _dense_jacobian(p)
    normal = J.T @ (weight[:, None] * J)
    gradient = J.T @ (weight * residual.ravel())
    normal[np.diag_indices_from(normal)] += lam * np.diag(normal) + 1e-9
    n = 6 * p.n_free
    A, B, C = normal[:n, :n], normal[:n, n:], normal[n:, n:]
    C_inv = np.linalg.inv(C)
    scale = np.abs(A).max()
    assert np.allclose(S, A - B @ C_inv @ B.T, rtol=1e-5, atol=1e-6 * scale)
    assert np.allclose(rhs, gradient[:n] - B @ C_inv @ gradient[n:], rtol=1e-5, atol=1e-6 * np.abs(rhs).max())

    delta_pose = np.linalg.solve(S, -rhs)
    steps = kernels.point_steps(delta_pose.reshape(-1, 6), g_l, W, V_inv, p.obs_kf, point_obs, point_start)
    expected = -C_inv @ (gradient[n:] + B.T @ delta_pose)
    assert np.allclose(steps.ravel(), expected, rtol=1e-4, atol=1e-6 * np.abs(expected).max())


def _reference_epipolar(desc_a, desc_b, lines, px_b, band_b, max_distance, ratio):
    """Per keypoint a, its candidates near the line sorted stably by distance (ties: the earlier b)."""
    kept = []
    bits = np.unpackbits(desc_a, axis=1), np.unpackbits(desc_b, axis=1)
    for i, line in enumerate(lines):
        near = np.flatnonzero(np.abs(px_b @ line[:2] + line[2]) < band_b)
        if len(near) == 0:
            continue
        distance = (bits[0][i] != bits[1][near]).sum(axis=1)
        order = np.argsort(distance, kind="stable")
        best = distance[order[0]]
        second = distance[order[1]] if len(near) > 1 else np.iinfo(np.int64).max
        if best <= max_distance and best < ratio * second:
            kept.append((i, near[order[0]], best))
    return kept


def _two_views(translation, seed: int = 3, n: int = 400):
    """Keypoints of two views of random points (b: a permutation, 10 % extra keypoints without a source), their
    descriptors with ties (equal pairs in b) and a few bits flipped, the fundamental matrix and its epipole in b."""
    rng = np.random.default_rng(seed)
    camera = PinholeCamera(500.0, 500.0, 320.0, 240.0, 640, 480)
    points = np.c_[rng.uniform(-4, 4, n), rng.uniform(-3, 3, n), rng.uniform(4, 20, n)]
    pose_b = make_pose(cv2.Rodrigues(np.array([0.01, -0.02, 0.005]))[0], translation)
    px_a = camera.project(points)
    px_b = np.r_[camera.project(transform_points(pose_b, points)), rng.uniform(0, 640, (n // 10, 2))]
    desc_b = rng.integers(0, 256, (len(px_b), 32), dtype=np.uint8)
    desc_b[1::10] = desc_b[::10]                       # pairs of equal descriptors in b: ties by distance
    desc_a = desc_b[:n].copy()
    flip = rng.integers(0, 32, (n, 3))
    desc_a[np.arange(n)[:, None], flip] ^= 0x11
    F = fundamental_matrix(np.eye(4), pose_b, camera)
    lines = np.c_[px_a, np.ones(n)] @ F.T
    lines /= np.linalg.norm(lines[:, :2], axis=1, keepdims=True)
    band = 1.96 * 1.2 ** rng.integers(0, 6, len(px_b)).astype(float)
    return desc_a, desc_b, lines, px_b, band, np.linalg.svd(F)[0][:, 2]


def _check_against_brute_force(desc_a, desc_b, lines, px_b, band, epipole):
    got = kernels.epipolar_best(_words(desc_a), _words(desc_b), lines, px_b, band, epipole, 64, 0.8)
    expected = _reference_epipolar(desc_a, desc_b, lines, px_b, band, 64, 0.8)
    assert list(zip(*(g.tolist() for g in got))) == [(int(a), int(b), int(d)) for a, b, d in expected]
    return expected


def test_epipolar_kernel_matches_brute_force_on_forward_and_sideways_motion():
    for translation in ([0.05, 0.02, -0.8], [-0.6, 0.05, 0.02], [-0.6, 0.0, 0.0]):  # epipole in view, far, ~infinite
        desc_a, desc_b, lines, px_b, band, epipole = _two_views(translation)
        expected = _check_against_brute_force(desc_a, desc_b, lines, px_b, band, epipole)
        source = np.arange(len(desc_a))
        tied = source % 10 <= 1
        assert len(expected) > 200
        assert not any(tied[a] for a, _, _ in expected if np.abs(px_b[source[a] ^ 1] @ lines[a, :2]
                                                                    + lines[a, 2]) < band[source[a] ^ 1])
    forward = _two_views([0.05, 0.02, -0.8])
    e = forward[5][:2] / forward[5][2]
    assert 0 < e[0] < 640 and 0 < e[1] < 480  # the windowed path, with keypoints near the epipole


def test_epipolar_kernel_matches_brute_force_for_lines_without_a_common_epipole():
    rng = np.random.default_rng(3)
    n_a, n_b = 120, 150
    desc_b = rng.integers(0, 256, (n_b, 32), dtype=np.uint8)
    desc_a = desc_b[rng.integers(0, n_b, n_a)].copy()
    px_b = rng.uniform(0, 640, (n_b, 2))
    lines = rng.normal(size=(n_a, 3))
    lines[:, 2] = -(lines[:, :2] * px_b[rng.integers(0, n_b, n_a)]).sum(axis=1)
    lines /= np.linalg.norm(lines[:, :2], axis=1, keepdims=True)
    band = rng.uniform(1, 5, n_b)
    for epipole in (np.array([320.0, 240.0, 1.0]), np.array([1.0, 0.0, 0.0])):  # a wrong one, one at infinity
        _check_against_brute_force(desc_a, desc_b, lines, px_b, band, epipole)


def test_epipolar_matching_keeps_one_match_per_keypoint_b():
    rng = np.random.default_rng(4)
    desc = rng.integers(0, 256, (3, 32), dtype=np.uint8)
    desc_a = np.r_[desc[:1], desc[:1], desc[1:]]      # a0 and a1 both want b0; a1 is exact, a0 one bit off
    desc_a[0, 0] ^= 1
    px = np.array([[100.0, 100.0], [300.0, 200.0], [500.0, 50.0]])
    F = np.array([[0.0, 0.0, 0.0], [0.0, 0.0, -1.0], [0.0, 1.0, 0.0]])   # pure x translation: lines y = y_a
    px_a = np.r_[px[:1], px[:1], px[1:]]
    qa, qb = match_along_epipolar(desc_a, desc, px_a, px, F, np.full(3, 2.0), 64, 0.8)
    assert dict(zip(qa.tolist(), qb.tolist())) == {1: 0, 2: 1, 3: 2}


def test_best_first_within_is_lexsorts_order_for_every_kind_of_score():
    """The keypoint bucketing's sort shortcut: the same permutation as lexsort, on both sides of its size switch, with
    tied, signed, zero-signed and infinite scores, and the fallback for scores float32 cannot hold and for NaN."""
    rng = np.random.default_rng(5)
    for trial in range(200):
        n = int(rng.integers(0, 3 * _LEXSORT_BELOW))
        group = rng.integers(0, int(rng.integers(1, 40)), n)
        score = (rng.normal(size=n).astype(np.float32).astype(np.float64), rng.integers(-3, 4, n).astype(np.float64),
                 rng.choice([0.0, -0.0, 1.5, -2.25, np.inf, -np.inf], n), rng.normal(size=n))[trial % 4]
        if n and trial % 7 == 0:
            score[rng.integers(0, n)] = np.nan
        assert np.array_equal(best_first_within(group, score), np.lexsort((-score, group))), trial
