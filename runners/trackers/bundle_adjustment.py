"""Windowed bundle adjustment (Huber loss): Schur-complement LM, or scipy least_squares as the baseline."""
from __future__ import annotations

from dataclasses import dataclass
from enum import Enum
from itertools import islice

import cv2
import numpy as np
from scipy.optimize import least_squares
from scipy.sparse import coo_matrix

from runners.trackers import kernels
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

    def __post_init__(self) -> None:
        """Group the observations by keyframe (``local_bundle_adjustment`` builds them so already; the reduced
        system relies on it: a point's observations in keyframe order); ``order`` maps each stored observation to
        its position as given."""
        self.order = np.argsort(self.obs_kf, kind="stable")
        if np.any(self.order != np.arange(len(self.order))):
            self.obs_kf, self.obs_point = self.obs_kf[self.order], self.obs_point[self.order]
            self.obs_px, self.obs_inv_sigma = self.obs_px[self.order], self.obs_inv_sigma[self.order]
        self.bounds = np.searchsorted(self.obs_kf, np.arange(len(self.poses) + 1))


def rotate(rvecs: np.ndarray, vectors: np.ndarray) -> np.ndarray:
    """Rotate each vector (N,3) by the matching rotation vector (N,3) (vectorised Rodrigues)."""
    theta = np.linalg.norm(rvecs, axis=1, keepdims=True)
    with np.errstate(invalid="ignore", divide="ignore"):
        axis = np.where(theta > 1e-12, rvecs / theta, 0.0)
    cos, sin = np.cos(theta), np.sin(theta)
    dot = np.sum(axis * vectors, axis=1, keepdims=True)
    return cos * vectors + sin * np.cross(axis, vectors) + dot * (1.0 - cos) * axis


def _intrinsics(camera: PinholeCamera) -> np.ndarray:
    return np.array([camera.fx, camera.fy, camera.cx, camera.cy], dtype=np.float64)


def _whitened_residuals(p: _Problem, poses: np.ndarray, points: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Reprojection residuals (n_obs,2) divided by each keypoint's scale sigma, and the camera-frame depths."""
    return kernels.reprojection(poses, points, p.obs_kf, p.obs_point, p.obs_px, p.obs_inv_sigma,
                                _intrinsics(p.camera))


def _points_csr(p: _Problem) -> tuple[np.ndarray, np.ndarray]:
    """The free keyframes' observations grouped by point: (observation indices, CSR offsets per point). The
    reduced system pairs only observations of one point, a handful each, instead of dense pose-point slabs."""
    n_free_obs = int(p.bounds[p.n_free])
    point_obs = np.argsort(p.obs_point[:n_free_obs], kind="stable")
    start = np.searchsorted(p.obs_point[:n_free_obs][point_obs], np.arange(len(p.points) + 1))
    return point_obs.astype(np.int64), start.astype(np.int64)


def _left_update(poses: np.ndarray, delta_pose: np.ndarray) -> np.ndarray:
    new_poses = poses.copy()
    for k, delta in enumerate(delta_pose):
        rotation, _ = cv2.Rodrigues(delta[:3].reshape(3, 1))
        new_poses[k] = make_pose(rotation, delta[3:]) @ poses[k]
    return new_poses


def _solve_schur_lm(p: _Problem, max_iterations: int) -> tuple[np.ndarray, np.ndarray, float, float, int]:
    """Levenberg-Marquardt with IRLS Huber weights; point blocks eliminated by the Schur complement.

    The normal equations, the reduced camera system and the back-substitution are compiled loops over the
    observations (``runners.trackers.kernels``); this function keeps the damping schedule and the acceptance test."""
    n_free = p.n_free
    poses, points = p.poses.copy(), p.points.copy()
    intrinsics = _intrinsics(p.camera)
    point_obs, point_start = _points_csr(p)
    residual, _ = _whitened_residuals(p, poses, points)
    cost = initial = kernels.huber_cost(residual, HUBER_PX)
    lam = 1e-3
    iterations = 0
    for iterations in range(1, max_iterations + 1):  # noqa: B007 (read after the loop)
        H, g_p, V, g_l, W = kernels.normal_equations(poses, points, p.obs_kf, p.obs_point, p.obs_inv_sigma,
                                                     residual, intrinsics, n_free, HUBER_PX)
        improved = converged = False
        for _ in range(6):
            S, rhs, V_inv = kernels.reduced_system(H, g_p, V, g_l, W, p.obs_kf, point_obs, point_start, lam)
            try:
                delta_pose = np.linalg.solve(S, -rhs).reshape(n_free, 6)
            except np.linalg.LinAlgError:
                lam *= 10.0
                continue
            delta_point = kernels.point_steps(delta_pose, g_l, W, V_inv, p.obs_kf, point_obs, point_start)
            new_poses, new_points = _left_update(poses, delta_pose), points + delta_point
            new_residual, _ = _whitened_residuals(p, new_poses, new_points)
            new_cost = kernels.huber_cost(new_residual, HUBER_PX)
            if new_cost < cost:
                converged = (cost - new_cost) < 1e-6 * cost
                poses, points, residual, cost = new_poses, new_points, new_residual, new_cost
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
    initial = kernels.huber_cost(residuals(x0).reshape(-1, 2), HUBER_PX)
    final = kernels.huber_cost(residuals(x).reshape(-1, 2), HUBER_PX)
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
    residual, depth = _whitened_residuals(problem, poses, points)
    outlier = (np.sum(residual ** 2, axis=1) > CHI2_2DOF_95) | (depth <= 1e-6)
    obs_kp_all = np.concatenate(obs_kp)[problem.order]
    for slot, kf in enumerate(all_kfs):
        bad = outlier & (problem.obs_kf == slot)
        kf.point_ids[obs_kp_all[bad]] = -1
    n_views = np.bincount(problem.obs_point[~outlier], minlength=len(point_ids))
    point_map.kill(point_ids[n_views < 2], keyframes)
    return BundleAdjustmentReport(BundleSolver(solver).value, len(free), len(fixed), len(point_ids),
                                  len(problem.obs_kf), int(outlier.sum()), initial, final, n_iterations)
