"""The embedded trackers' hot functions as they were before the issue-15 speed-ups (commit b162e50), kept so that
``benchmarks/bench_trackers.py --code-baseline`` measures the old code and the new one in the same run.

Only benchmarks import this module. ``pre_speedup_code()`` swaps these functions into ``runners.trackers`` for the
duration of a ``with`` block; the bodies below are copied verbatim from b162e50 (features.py: Hamming distance, pair
selection, projection and brute-force matching; bundle_adjustment.py: ``_tmul`` and the Schur-complement LM;
flow_vo.py: ``FlowVO._reset_reference`` with its per-point ``cv2.circle`` mask). Outputs are byte-identical to the
current code's (tests/test_tracker_outputs_unchanged.py pins them); only the time differs.
"""
from __future__ import annotations

from contextlib import contextmanager
from typing import Iterator

import cv2
import numpy as np
from scipy.spatial import cKDTree

import runners.trackers.bundle_adjustment as _ba
import runners.trackers.features as _features
import runners.trackers.flow_vo as _flow
import runners.trackers.sparse_vo as _sparse
from runners.trackers.bundle_adjustment import (
    HUBER_PX,
    _observation_pairs,
    _Problem,
    _robust_cost,
    _summation,
    _whitened_residuals,
)
from runners.trackers.features import _POPCOUNT, FrameFeatures
from runners.trackers.geometry import make_pose


def hamming_rows(desc_a: np.ndarray, desc_b: np.ndarray) -> np.ndarray:
    """Hamming distance between paired rows of two (N,32) uint8 descriptor arrays."""
    return _POPCOUNT[np.bitwise_xor(desc_a, desc_b)].sum(axis=1, dtype=np.int32)


def best_unique_pairs(query: np.ndarray, train: np.ndarray, distance: np.ndarray,
                      max_distance: int, ratio: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """From candidate (query, train, distance) triples keep, per query, the best passing the ratio
    test, then resolve train conflicts by keeping the smallest distance."""
    if len(query) == 0:
        empty = np.zeros(0, dtype=np.int64)
        return empty, empty, empty
    order = np.lexsort((distance, query))
    q, t, d = query[order], train[order], distance[order]
    first = np.r_[True, q[1:] != q[:-1]]
    idx_first = np.flatnonzero(first)
    counts = np.diff(np.r_[idx_first, len(q)])
    second = np.full(len(idx_first), np.iinfo(np.int32).max, dtype=np.int64)
    has_second = counts > 1
    second[has_second] = d[idx_first[has_second] + 1]
    best_q, best_t, best_d = q[idx_first], t[idx_first], d[idx_first]
    keep = (best_d <= max_distance) & (best_d < ratio * second)
    best_q, best_t, best_d = best_q[keep], best_t[keep], best_d[keep]
    if len(best_q) == 0:
        return best_q, best_t, best_d
    order = np.lexsort((best_d, best_t))
    best_q, best_t, best_d = best_q[order], best_t[order], best_d[order]
    unique = np.r_[True, best_t[1:] != best_t[:-1]]
    return best_q[unique], best_t[unique], best_d[unique]


def match_by_projection(projected: np.ndarray, map_descriptors: np.ndarray, frame: FrameFeatures,
                        radius: float, max_distance: int = 64, ratio: float = 0.9,
                        max_candidates: int = 10) -> tuple[np.ndarray, np.ndarray]:
    """Match projected map points (M,2) to the ``max_candidates`` nearest frame keypoints within
    ``radius`` px by descriptor.

    Returns (map_index, keypoint_index) arrays of one-to-one matches."""
    if len(projected) == 0 or len(frame) == 0:
        empty = np.zeros(0, dtype=np.int64)
        return empty, empty
    tree = cKDTree(frame.pixels)
    _, neighbours = tree.query(projected, k=min(max_candidates, len(frame)), distance_upper_bound=radius)
    neighbours = neighbours.reshape(len(projected), -1)
    valid = neighbours < len(frame)
    if not valid.any():
        empty = np.zeros(0, dtype=np.int64)
        return empty, empty
    query = np.nonzero(valid)[0]
    train = neighbours[valid].astype(np.int64)
    distance = hamming_rows(map_descriptors[query], frame.descriptors[train])
    q, t, _ = best_unique_pairs(query, train, distance, max_distance, ratio)
    return q, t


def match_brute_force(desc_a: np.ndarray, desc_b: np.ndarray, max_distance: int = 64,
                      ratio: float = 0.8) -> tuple[np.ndarray, np.ndarray]:
    """Mutual-unique brute-force Hamming matching with Lowe's ratio test (cv2.BFMatcher)."""
    if len(desc_a) < 2 or len(desc_b) < 2:
        empty = np.zeros(0, dtype=np.int64)
        return empty, empty
    matcher = cv2.BFMatcher(cv2.NORM_HAMMING)
    knn = matcher.knnMatch(desc_a, desc_b, k=2)
    query, train, distance = [], [], []
    for pair in knn:
        if len(pair) < 2:
            continue
        best, second = pair
        if best.distance <= max_distance and best.distance < ratio * second.distance:
            query.append(best.queryIdx)
            train.append(best.trainIdx)
            distance.append(best.distance)
    q, t, _ = best_unique_pairs(np.asarray(query, dtype=np.int64), np.asarray(train, dtype=np.int64),
                                np.asarray(distance, dtype=np.int64), max_distance, 1.0)
    return q, t


def _tmul(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Batched a^T b for stacks of small matrices."""
    return np.matmul(a.transpose(0, 2, 1), b)


def _solve_schur_lm(p: _Problem, max_iterations: int) -> tuple[np.ndarray, np.ndarray, float, float, int]:
    """Levenberg-Marquardt with IRLS Huber weights; point blocks eliminated by the Schur complement."""
    n_free, n_points = p.n_free, len(p.points)
    poses, points = p.poses.copy(), p.points.copy()
    c = p.camera
    free_obs = np.flatnonzero(p.obs_kf < n_free)
    kf_free = p.obs_kf[free_obs]
    pair_i, pair_j = _observation_pairs(p.obs_point, free_obs)
    sum_by_kf = _summation(kf_free, n_free)
    sum_by_point = _summation(p.obs_point, n_points)
    sum_by_pair = _summation(p.obs_kf[pair_i] * n_free + p.obs_kf[pair_j], n_free * n_free)
    point_back = _summation(p.obs_point[free_obs], n_points)
    eye3, eye6 = np.eye(3), np.eye(6)
    residual, cam = _whitened_residuals(p, poses, points)
    cost = initial = _robust_cost(residual)
    lam = 1e-3
    iterations = 0
    for iterations in range(1, max_iterations + 1):  # noqa: B007 (read after the loop)
        z = np.maximum(cam[:, 2], 1e-6)
        s = p.obs_inv_sigma
        J_proj = np.zeros((len(z), 2, 3))
        J_proj[:, 0, 0] = s * c.fx / z
        J_proj[:, 0, 2] = -s * c.fx * cam[:, 0] / z ** 2
        J_proj[:, 1, 1] = s * c.fy / z
        J_proj[:, 1, 2] = -s * c.fy * cam[:, 1] / z ** 2
        skew = np.zeros((len(z), 3, 3))
        skew[:, 0, 1], skew[:, 0, 2], skew[:, 1, 2] = -cam[:, 2], cam[:, 1], -cam[:, 0]
        skew[:, 1, 0], skew[:, 2, 0], skew[:, 2, 1] = cam[:, 2], -cam[:, 1], cam[:, 0]
        J_pose = np.concatenate([-np.matmul(J_proj[free_obs], skew[free_obs]), J_proj[free_obs]], axis=2)
        J_point = np.matmul(J_proj, poses[p.obs_kf, :3, :3])
        norm = np.linalg.norm(residual, axis=1)
        w = np.where(norm <= HUBER_PX, 1.0, HUBER_PX / np.maximum(norm, 1e-12))
        wr = residual * w[:, None]
        H_pp = (sum_by_kf @ _tmul(J_pose * w[free_obs, None, None], J_pose).reshape(-1, 36)).reshape(n_free, 6, 6)
        g_p = sum_by_kf @ _tmul(J_pose, wr[free_obs, :, None])[:, :, 0]
        V = (sum_by_point @ _tmul(J_point * w[:, None, None], J_point).reshape(-1, 9)).reshape(n_points, 3, 3)
        g_l = sum_by_point @ _tmul(J_point, wr[:, :, None])[:, :, 0]
        W = _tmul(J_pose * w[free_obs, None, None], J_point[free_obs])              # (n_free_obs,6,3)
        position = np.full(len(p.obs_kf), -1)
        position[free_obs] = np.arange(len(free_obs))
        pi, pj = position[pair_i], position[pair_j]
        improved = converged = False
        for _ in range(6):
            V_inv = np.linalg.inv(V + (lam * np.diagonal(V, axis1=1, axis2=2) + 1e-9)[:, :, None] * eye3)
            H_damped = H_pp + (lam * np.diagonal(H_pp, axis1=1, axis2=2) + 1e-9)[:, :, None] * eye6
            Y = np.matmul(W, V_inv[p.obs_point[free_obs]])                          # (n_free_obs,6,3)
            S = -(sum_by_pair @ np.matmul(Y[pi], W[pj].transpose(0, 2, 1)).reshape(-1, 36))
            S = S.reshape(n_free, n_free, 6, 6)
            S[np.arange(n_free), np.arange(n_free)] += H_damped
            rhs = g_p - sum_by_kf @ np.matmul(Y, g_l[p.obs_point[free_obs], :, None])[:, :, 0]
            S_flat = S.transpose(0, 2, 1, 3).reshape(6 * n_free, 6 * n_free)
            try:
                delta_pose = np.linalg.solve(S_flat, -rhs.ravel()).reshape(n_free, 6)
            except np.linalg.LinAlgError:
                lam *= 10.0
                continue
            back = g_l + point_back @ np.matmul(W.transpose(0, 2, 1), delta_pose[kf_free, :, None])[:, :, 0]
            delta_point = -np.matmul(V_inv, back[:, :, None])[:, :, 0]
            new_poses = poses.copy()
            for k in range(n_free):
                rotation, _ = cv2.Rodrigues(delta_pose[k, :3].reshape(3, 1))
                new_poses[k] = make_pose(rotation, delta_pose[k, 3:]) @ poses[k]
            new_points = points + delta_point
            new_residual, new_cam = _whitened_residuals(p, new_poses, new_points)
            new_cost = _robust_cost(new_residual)
            if new_cost < cost:
                converged = (cost - new_cost) < 1e-6 * cost
                poses, points, residual, cam, cost = new_poses, new_points, new_residual, new_cam, new_cost
                lam = max(lam / 10.0, 1e-7)
                improved = True
                break
            lam *= 10.0
        if not improved or converged:
            break
    return poses, points, initial, cost, iterations


class _FlowVOBaseline:
    """Holder of the old ``FlowVO._reset_reference`` (a method: it is swapped onto the class)."""

    def _reset_reference(self, gray: np.ndarray, index: int, pose: np.ndarray, depth: np.ndarray | None) -> None:
        """Make the current frame the reference; top the corners up to ``max_corners``."""
        c = self.config
        self._ref_pose, self._ref_index = pose, index
        self._ref_pixels = self.camera.undistort_points(self._tracks.reshape(-1, 2))
        self._ref_depth = depth if depth is not None else np.full(len(self._tracks), np.nan)
        if len(self._tracks) >= c.redetect_below:
            return
        mask = np.full(gray.shape, 255, dtype=np.uint8)
        for x, y in self._tracks.reshape(-1, 2):
            cv2.circle(mask, (int(x), int(y)), c.corner_min_distance, 0, -1)
        corners = cv2.goodFeaturesToTrack(gray, c.max_corners - len(self._tracks), c.corner_quality,
                                          c.corner_min_distance, mask=mask)
        if corners is None:
            return
        corners = corners.astype(np.float32).reshape(-1, 1, 2)
        self._tracks = np.concatenate([self._tracks.reshape(-1, 1, 2), corners]).astype(np.float32)
        self._ref_pixels = np.concatenate([self._ref_pixels, self.camera.undistort_points(corners.reshape(-1, 2))])
        self._ref_depth = np.concatenate([self._ref_depth, np.full(len(corners), np.nan)])


_SWAPS = (
    (_features, "hamming_rows", hamming_rows), (_features, "best_unique_pairs", best_unique_pairs),
    (_features, "match_by_projection", match_by_projection), (_features, "match_brute_force", match_brute_force),
    (_sparse, "match_by_projection", match_by_projection), (_sparse, "match_brute_force", match_brute_force),
    (_ba, "_tmul", _tmul), (_ba, "_solve_schur_lm", _solve_schur_lm),
    (_flow.FlowVO, "_reset_reference", _FlowVOBaseline._reset_reference),
)


@contextmanager
def pre_speedup_code() -> Iterator[None]:
    """Run the trackers on the pre-speed-up functions inside the block; the current ones are restored after."""
    saved = [(owner, name, getattr(owner, name)) for owner, name, _ in _SWAPS]
    try:
        for owner, name, old in _SWAPS:
            setattr(owner, name, old)
        yield
    finally:
        for owner, name, current in saved:
            setattr(owner, name, current)
