"""Windowed bundle adjustment (Huber loss): Schur-complement LM, or scipy least_squares as the baseline."""
from __future__ import annotations

from dataclasses import dataclass
from enum import Enum
from itertools import islice

import cv2
import numpy as np
from scipy.optimize import least_squares
from scipy.sparse import coo_matrix, csr_matrix

from runners.trackers.geometry import PinholeCamera, make_pose
from runners.trackers.local_map import Keyframe, PointMap, points_of

CHI2_2DOF_95 = 5.991
HUBER_PX = float(np.sqrt(CHI2_2DOF_95))


class BundleSolver(str, Enum):
    """Solver of the windowed bundle adjustment (values are config strings)."""

    SCHUR_LM = "schur_lm"    # analytic Jacobians, 6x6 pose blocks after eliminating the 3x3 point blocks
    SCIPY_TRF = "scipy_trf"  # scipy.optimize.least_squares, finite differences on the sparsity pattern


@dataclass
class BundleAdjustmentReport:
    solver: str
    n_keyframes_free: int
    n_keyframes_fixed: int
    n_points: int
    n_observations: int
    n_outliers_removed: int
    initial_cost: float
    final_cost: float
    n_iterations: int


@dataclass
class _Problem:
    poses: np.ndarray        # (n_kf,4,4) T_cw, free keyframes first
    n_free: int
    points: np.ndarray       # (n_points,3)
    obs_kf: np.ndarray       # (n_obs,) slot into poses
    obs_point: np.ndarray    # (n_obs,) row into points
    obs_px: np.ndarray       # (n_obs,2)
    obs_inv_sigma: np.ndarray
    camera: PinholeCamera


def rotate(rvecs: np.ndarray, vectors: np.ndarray) -> np.ndarray:
    """Rotate each vector (N,3) by the matching rotation vector (N,3) (vectorised Rodrigues)."""
    theta = np.linalg.norm(rvecs, axis=1, keepdims=True)
    with np.errstate(invalid="ignore", divide="ignore"):
        axis = np.where(theta > 1e-12, rvecs / theta, 0.0)
    cos, sin = np.cos(theta), np.sin(theta)
    dot = np.sum(axis * vectors, axis=1, keepdims=True)
    return cos * vectors + sin * np.cross(axis, vectors) + dot * (1.0 - cos) * axis


def _robust_cost(scaled: np.ndarray) -> float:
    """Huber cost of whitened 2-D residuals (N,2): sum of rho(|e|^2)/2."""
    norm = np.linalg.norm(scaled, axis=1)
    rho = np.where(norm <= HUBER_PX, norm ** 2, 2.0 * HUBER_PX * norm - HUBER_PX ** 2)
    return 0.5 * float(np.sum(rho))


def _whitened_residuals(p: _Problem, poses: np.ndarray, points: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    R = poses[p.obs_kf, :3, :3]
    cam = np.matmul(R, points[p.obs_point][:, :, None])[:, :, 0] + poses[p.obs_kf, :3, 3]
    z = np.maximum(cam[:, 2], 1e-6)
    c = p.camera
    proj = np.stack([c.fx * cam[:, 0] / z + c.cx, c.fy * cam[:, 1] / z + c.cy], axis=1)
    return (proj - p.obs_px) * p.obs_inv_sigma[:, None], cam


def _summation(groups: np.ndarray, n_groups: int) -> csr_matrix:
    """Sparse (n_groups x n) matrix that sums rows of an (n, ...) array by group id."""
    return csr_matrix((np.ones(len(groups)), (groups, np.arange(len(groups)))), shape=(n_groups, len(groups)))


def _tmul(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Batched a^T b for stacks of small matrices. A matrix-matrix product takes the transpose made contiguous
    (the same products, without matmul's slow strided path); a matrix-vector one keeps the strided view, whose
    arithmetic differs in the last bit from the contiguous path's."""
    if b.shape[-1] > 1:
        return np.matmul(np.ascontiguousarray(a.transpose(0, 2, 1)), b)
    return np.matmul(a.transpose(0, 2, 1), b)


def _observation_pairs(point_of_obs: np.ndarray, candidates: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """All ordered pairs (i, j) of candidate observations that see the same point (including i == j)."""
    order = candidates[np.argsort(point_of_obs[candidates], kind="stable")]
    sorted_points = point_of_obs[order]
    starts = np.r_[0, np.flatnonzero(np.diff(sorted_points)) + 1] if len(order) else np.zeros(0, np.int64)
    counts = np.diff(np.r_[starts, len(order)])
    pair_i, pair_j = [np.zeros(0, np.int64)], [np.zeros(0, np.int64)]
    for n in np.unique(counts):
        group_starts = starts[counts == n]
        a, b = np.meshgrid(np.arange(n), np.arange(n), indexing="ij")
        pair_i.append(order[(group_starts[:, None] + a.ravel()[None, :]).ravel()])
        pair_j.append(order[(group_starts[:, None] + b.ravel()[None, :]).ravel()])
    return np.concatenate(pair_i), np.concatenate(pair_j)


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
    point_free = p.obs_point[free_obs]
    position = np.full(len(p.obs_kf), -1)
    position[free_obs] = np.arange(len(free_obs))
    pi, pj = position[pair_i], position[pair_j]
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
        J_proj_free = J_proj[free_obs]
        J_pose = np.concatenate([-np.matmul(J_proj_free, skew[free_obs]), J_proj_free], axis=2)
        J_point = np.matmul(J_proj, poses[p.obs_kf, :3, :3])
        norm = np.linalg.norm(residual, axis=1)
        w = np.where(norm <= HUBER_PX, 1.0, HUBER_PX / np.maximum(norm, 1e-12))
        wr = residual * w[:, None]
        J_pose_w_t = np.ascontiguousarray((J_pose * w[free_obs, None, None]).transpose(0, 2, 1))  # as _tmul's
        H_pp = (sum_by_kf @ np.matmul(J_pose_w_t, J_pose).reshape(-1, 36)).reshape(n_free, 6, 6)
        g_p = sum_by_kf @ _tmul(J_pose, wr[free_obs, :, None])[:, :, 0]
        V = (sum_by_point @ _tmul(J_point * w[:, None, None], J_point).reshape(-1, 9)).reshape(n_points, 3, 3)
        g_l = sum_by_point @ _tmul(J_point, wr[:, :, None])[:, :, 0]
        W = np.matmul(J_pose_w_t, J_point[free_obs])                                # (n_free_obs,6,3)
        W_t = np.ascontiguousarray(W.transpose(0, 2, 1))                            # (n_free_obs,3,6)
        W_t_pairs = W_t[pj]                                                         # fixed while lam varies
        improved = converged = False
        for _ in range(6):
            V_inv = np.linalg.inv(V + (lam * np.diagonal(V, axis1=1, axis2=2) + 1e-9)[:, :, None] * eye3)
            H_damped = H_pp + (lam * np.diagonal(H_pp, axis1=1, axis2=2) + 1e-9)[:, :, None] * eye6
            Y = np.matmul(W, V_inv[point_free])                                     # (n_free_obs,6,3)
            S = -(sum_by_pair @ np.matmul(Y[pi], W_t_pairs).reshape(-1, 36))
            S = S.reshape(n_free, n_free, 6, 6)
            S[np.arange(n_free), np.arange(n_free)] += H_damped
            rhs = g_p - sum_by_kf @ np.matmul(Y, g_l[point_free, :, None])[:, :, 0]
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


def _pose_params(pose: np.ndarray) -> np.ndarray:
    rvec, _ = cv2.Rodrigues(pose[:3, :3])
    return np.r_[rvec.ravel(), pose[:3, 3]]


def _params_pose(params: np.ndarray) -> np.ndarray:
    rotation, _ = cv2.Rodrigues(params[:3].reshape(3, 1))
    return make_pose(rotation, params[3:])


def _solve_scipy_trf(p: _Problem, max_iterations: int) -> tuple[np.ndarray, np.ndarray, float, float, int]:
    """scipy.optimize.least_squares (trf, lsmr) with finite differences on the Jacobian sparsity."""
    n_free, n_points, n_obs = p.n_free, len(p.points), len(p.obs_kf)
    fixed_params = np.array([_pose_params(T) for T in p.poses[n_free:]]).reshape(-1, 6)
    x0 = np.r_[np.concatenate([_pose_params(T) for T in p.poses[:n_free]]), p.points.ravel()]
    c = p.camera

    def residuals(x: np.ndarray) -> np.ndarray:
        params = np.vstack([x[: 6 * n_free].reshape(n_free, 6), fixed_params])
        pts = x[6 * n_free:].reshape(n_points, 3)
        pose = params[p.obs_kf]
        cam = rotate(pose[:, :3], pts[p.obs_point]) + pose[:, 3:]
        z = np.maximum(cam[:, 2], 1e-6)
        u = c.fx * cam[:, 0] / z + c.cx - p.obs_px[:, 0]
        v = c.fy * cam[:, 1] / z + c.cy - p.obs_px[:, 1]
        return (np.stack([u, v], axis=1) * p.obs_inv_sigma[:, None]).ravel()

    rows, cols = [], []
    obs = np.arange(n_obs)
    free = p.obs_kf < n_free
    for r in (0, 1):
        for k in range(6):
            rows.append(2 * obs[free] + r)
            cols.append(6 * p.obs_kf[free] + k)
        for k in range(3):
            rows.append(2 * obs + r)
            cols.append(6 * n_free + 3 * p.obs_point + k)
    rows_a, cols_a = np.concatenate(rows), np.concatenate(cols)
    sparsity = coo_matrix((np.ones(len(rows_a), np.int8), (rows_a, cols_a)),
                          shape=(2 * n_obs, 6 * n_free + 3 * n_points)).tocsr()
    result = least_squares(residuals, x0, jac_sparsity=sparsity, method="trf", loss="huber", f_scale=HUBER_PX,
                           x_scale="jac", max_nfev=max_iterations, xtol=1e-6, ftol=1e-5, tr_solver="lsmr")
    x = result.x
    poses = p.poses.copy()
    for k in range(n_free):
        poses[k] = _params_pose(x[6 * k: 6 * k + 6])
    initial = _robust_cost(residuals(x0).reshape(-1, 2))
    final = _robust_cost(residuals(x).reshape(-1, 2))
    return poses, x[6 * n_free:].reshape(n_points, 3), initial, final, int(result.nfev)


def local_bundle_adjustment(keyframes: list[Keyframe], point_map: PointMap, camera: PinholeCamera,
                            n_window: int = 5, n_fixed: int = 2, max_iterations: int = 10,
                            scale_factor: float = 1.2,
                            solver: BundleSolver | str = BundleSolver.SCHUR_LM) -> BundleAdjustmentReport | None:
    """Optimise the last ``n_window`` keyframe poses and the points they observe (in place).

    Up to ``n_fixed`` older keyframes observing those points are held fixed (they fix the gauge and
    the scale); with no older keyframe the oldest window keyframe(s) are held fixed instead.
    Observations whose reprojection error exceeds the 95 % chi-square bound are removed afterwards,
    and points left with fewer than two observations are deleted."""
    window = keyframes[-n_window:]
    older = keyframes[:-n_window] if len(keyframes) > n_window else []
    point_ids = points_of(window, point_map)
    if len(point_ids) < 10:
        return None
    in_window = np.zeros(point_map.size, dtype=bool)
    in_window[point_ids] = True
    fixed = list(islice((kf for kf in reversed(older) if np.any(in_window[kf.point_ids[kf.point_ids >= 0]])),
                        n_fixed))
    free = list(window)
    if len(fixed) < n_fixed:
        n_move = min(n_fixed - len(fixed), len(free) - 1)
        fixed = fixed + free[:n_move]
        free = free[n_move:]
    if not free:
        return None
    all_kfs = free + fixed
    row_of_point = np.full(point_map.size, -1, dtype=np.int64)
    row_of_point[point_ids] = np.arange(len(point_ids))
    obs_kf, obs_point, obs_kp, obs_px, obs_sigma = [], [], [], [], []
    for slot, kf in enumerate(all_kfs):
        kp = np.flatnonzero(kf.point_ids >= 0)
        kp = kp[in_window[kf.point_ids[kp]]]
        obs_kf.append(np.full(len(kp), slot))
        obs_point.append(row_of_point[kf.point_ids[kp]])
        obs_kp.append(kp)
        obs_px.append(kf.features.pixels[kp])
        obs_sigma.append(scale_factor ** kf.features.octaves[kp])
    problem = _Problem(np.array([kf.pose for kf in all_kfs]), len(free), point_map.positions[point_ids].copy(),
                       np.concatenate(obs_kf), np.concatenate(obs_point), np.concatenate(obs_px),
                       1.0 / np.concatenate(obs_sigma), camera)
    solve = _solve_schur_lm if BundleSolver(solver) == BundleSolver.SCHUR_LM else _solve_scipy_trf
    poses, points, initial, final, n_iterations = solve(problem, max_iterations)
    for slot, kf in enumerate(free):
        kf.pose = poses[slot]
    point_map.positions[point_ids] = points
    residual, cam = _whitened_residuals(problem, poses, points)
    outlier = (np.sum(residual ** 2, axis=1) > CHI2_2DOF_95) | (cam[:, 2] <= 1e-6)
    obs_kp_all = np.concatenate(obs_kp)
    for slot, kf in enumerate(all_kfs):
        bad = outlier & (problem.obs_kf == slot)
        kf.point_ids[obs_kp_all[bad]] = -1
    n_views = np.bincount(problem.obs_point[~outlier], minlength=len(point_ids))
    point_map.kill(point_ids[n_views < 2], keyframes)
    return BundleAdjustmentReport(BundleSolver(solver).value, len(free), len(fixed), len(point_ids),
                                  len(problem.obs_kf), int(outlier.sum()), initial, final, n_iterations)
