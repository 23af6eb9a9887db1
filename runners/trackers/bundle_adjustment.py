"""Windowed bundle adjustment (Huber loss): Schur-complement LM, or scipy least_squares as the baseline."""
from __future__ import annotations

from dataclasses import dataclass
from enum import Enum
from itertools import islice

import cv2
import numpy as np
from scipy.optimize import least_squares
from scipy.sparse import coo_matrix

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
        """Group the observations by keyframe (``local_bundle_adjustment`` builds them so already); ``order`` maps
        each stored observation to its position as given."""
        self.order = np.argsort(self.obs_kf, kind="stable")
        if np.any(self.order != np.arange(len(self.order))):
            self.obs_kf, self.obs_point = self.obs_kf[self.order], self.obs_point[self.order]
            self.obs_px, self.obs_inv_sigma = self.obs_px[self.order], self.obs_inv_sigma[self.order]
        self.bounds = np.searchsorted(self.obs_kf, np.arange(len(self.poses) + 1))

    def slots(self):
        """(slot, slice of its observations) per keyframe: per-keyframe matrix products replace per-observation
        gathers of 3x3 rotations."""
        return ((k, slice(int(self.bounds[k]), int(self.bounds[k + 1]))) for k in range(len(self.poses)))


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
    """Reprojection residuals (n_obs,2) divided by each keypoint's scale sigma, and the camera-frame points."""
    cam = np.empty((len(p.obs_kf), 3))
    world = points[p.obs_point]
    for k, rows in p.slots():
        cam[rows] = world[rows] @ poses[k, :3, :3].T + poses[k, :3, 3]
    z = np.maximum(cam[:, 2], 1e-6)
    c = p.camera
    proj = np.stack([c.fx * cam[:, 0] / z + c.cx, c.fy * cam[:, 1] / z + c.cy], axis=1)
    return (proj - p.obs_px) * p.obs_inv_sigma[:, None], cam


_SYMMETRIC = ((0, 0), (0, 1), (0, 2), (1, 1), (1, 2), (2, 2))  # the stored entries of a symmetric 3x3 block


def inverse_3x3(m: np.ndarray) -> np.ndarray:
    """Inverses of N 3x3 matrices stored component-major, (3,3,N), by the adjugate: the damped point blocks are
    symmetric positive definite, and on contiguous (N,) rows the closed form costs a few vector operations."""
    a, b, c = m[0]
    d, e, f = m[1]
    g, h, i = m[2]
    adj = np.array([[e * i - f * h, c * h - b * i, b * f - c * e],
                    [f * g - d * i, a * i - c * g, c * d - a * f],
                    [d * h - e * g, b * g - a * h, a * e - b * d]])
    return adj / (a * adj[0, 0] + b * adj[1, 0] + c * adj[2, 0])


def _jacobian_rows(p: _Problem, cam: np.ndarray, poses: np.ndarray, n_free_obs: int) -> tuple[np.ndarray, ...]:
    """The two rows of each observation's whitened Jacobian, component-major: (6,n_free_obs) for the
    left-multiplied pose increment (rotation, translation) and (3,n_obs) for the point, per image axis. Products
    of these rows make the normal equations without batched small-matrix products (numpy's slowest path)."""
    c = p.camera
    X, Y, Z = np.ascontiguousarray(cam.T)
    z = np.maximum(Z, 1e-6)
    a, b = p.obs_inv_sigma * c.fx / z, p.obs_inv_sigma * c.fy / z   # d(u,v)/d(x,y)
    cu, cv = -a * X / z, -b * Y / z                                  # d(u,v)/dz
    f = slice(0, n_free_obs)
    zero = np.zeros(n_free_obs)
    # rotation part -r [cam]_x of each projection row r = (a, 0, cu) and (0, b, cv); translation part r
    pose_u = np.array([cu[f] * Y[f], a[f] * Z[f] - cu[f] * X[f], -a[f] * Y[f], a[f], zero, cu[f]])
    pose_v = np.array([cv[f] * Y[f] - b[f] * Z[f], -cv[f] * X[f], b[f] * X[f], zero, b[f], cv[f]])
    point_u, point_v = np.empty((3, len(z))), np.empty((3, len(z)))
    for k, rows in p.slots():
        R = poses[k, :3, :3]
        point_u[:, rows] = R[0][:, None] * a[rows] + R[2][:, None] * cu[rows]
        point_v[:, rows] = R[1][:, None] * b[rows] + R[2][:, None] * cv[rows]
    return pose_u, pose_v, point_u, point_v


@dataclass
class _Layout:
    """Where each observation's terms land in the component-major normal equations (fixed over the iterations):
    point blocks V as 6 symmetric entries (6,n_points), point gradients (3,n_points), and pose-point blocks W as
    (3,6 n_free,n_points) slabs, by one ``np.bincount`` each."""

    n_free_obs: int
    v_index: np.ndarray
    g_index: np.ndarray
    w_index: np.ndarray

    @classmethod
    def of(cls, p: _Problem) -> "_Layout":
        n_free, n_points, point = p.n_free, len(p.points), p.obs_point
        n_free_obs = int(p.bounds[n_free])
        kf = p.obs_kf[:n_free_obs]
        a, i = np.arange(3).reshape(3, 1, 1), np.arange(6).reshape(1, 6, 1)
        w_index = (a * 6 * n_free + 6 * kf[None, None, :] + i) * n_points + point[None, None, :n_free_obs]
        return cls(n_free_obs, (np.arange(6)[:, None] * n_points + point[None, :]).ravel(),
                   (np.arange(3)[:, None] * n_points + point[None, :]).ravel(), w_index.ravel())


def _point_blocks(layout: _Layout, n_points: int, wu: np.ndarray, u: np.ndarray, wv: np.ndarray,
                  v: np.ndarray) -> np.ndarray:
    """V = sum over a point's observations of J^T w J, as (3,3,n_points)."""
    terms = np.array([wu[r] * u[c] + wv[r] * v[c] for r, c in _SYMMETRIC])
    entries = np.bincount(layout.v_index, terms.ravel(), minlength=6 * n_points).reshape(6, n_points)
    return entries[[[0, 1, 2], [1, 3, 4], [2, 4, 5]]]


def _solve_schur_lm(p: _Problem, max_iterations: int) -> tuple[np.ndarray, np.ndarray, float, float, int]:
    """Levenberg-Marquardt with IRLS Huber weights; point blocks eliminated by the Schur complement.

    The window has at most a handful of free keyframes, so the pose-point blocks of all points form one dense
    slab per point coordinate, (6 n_free, n_points): the reduced camera system is then three matrix products
    (BLAS), and every per-point 3x3 operation runs on contiguous rows, component by component."""
    n_free, n_points = p.n_free, len(p.points)
    poses, points = p.poses.copy(), p.points.copy()
    layout = _Layout.of(p)
    n_f = layout.n_free_obs
    residual, cam = _whitened_residuals(p, poses, points)
    cost = initial = _robust_cost(residual)
    lam = 1e-3
    iterations = 0
    for iterations in range(1, max_iterations + 1):  # noqa: B007 (read after the loop)
        pose_u, pose_v, point_u, point_v = _jacobian_rows(p, cam, poses, n_f)
        norm = np.linalg.norm(residual, axis=1)
        w = np.where(norm <= HUBER_PX, 1.0, HUBER_PX / np.maximum(norm, 1e-12))
        wr_u, wr_v = residual[:, 0] * w, residual[:, 1] * w
        wpose_u, wpose_v = pose_u * w[:n_f], pose_v * w[:n_f]
        H_pp, g_p = np.zeros((n_free, 6, 6)), np.zeros((n_free, 6))
        for k, rows in islice(p.slots(), n_free):
            H_pp[k] = wpose_u[:, rows] @ pose_u[:, rows].T + wpose_v[:, rows] @ pose_v[:, rows].T
            g_p[k] = pose_u[:, rows] @ wr_u[rows] + pose_v[:, rows] @ wr_v[rows]
        V = _point_blocks(layout, n_points, point_u * w, point_u, point_v * w, point_v)
        g_l = np.bincount(layout.g_index, (point_u * wr_u + point_v * wr_v).ravel(),
                          minlength=3 * n_points).reshape(3, n_points)
        W_obs = wpose_u[None, :, :] * point_u[:, None, :n_f] + wpose_v[None, :, :] * point_v[:, None, :n_f]
        slab = np.bincount(layout.w_index, W_obs.ravel(),
                           minlength=18 * n_free * n_points).reshape(3, 6 * n_free, n_points)
        diag_V, diag_H = V[[0, 1, 2], [0, 1, 2]].copy(), np.diagonal(H_pp, axis1=1, axis2=2)
        improved = converged = False
        for _ in range(6):
            damped = V.copy()
            damped[[0, 1, 2], [0, 1, 2]] += lam * diag_V + 1e-9
            V_inv = inverse_3x3(damped)
            Y = [slab[0] * V_inv[0, a] + slab[1] * V_inv[1, a] + slab[2] * V_inv[2, a] for a in range(3)]
            S = -(Y[0] @ slab[0].T + Y[1] @ slab[1].T + Y[2] @ slab[2].T)
            for k in range(n_free):
                block = S[6 * k:6 * k + 6, 6 * k:6 * k + 6]
                block += H_pp[k]
                block[np.arange(6), np.arange(6)] += lam * diag_H[k] + 1e-9
            rhs = g_p.ravel() - (Y[0] @ g_l[0] + Y[1] @ g_l[1] + Y[2] @ g_l[2])
            try:
                delta_pose = np.linalg.solve(S, -rhs).reshape(n_free, 6)
            except np.linalg.LinAlgError:
                lam *= 10.0
                continue
            back = g_l + delta_pose.ravel() @ slab                                 # (3,n_points)
            delta_point = -(V_inv[:, 0] * back[0] + V_inv[:, 1] * back[1] + V_inv[:, 2] * back[2]).T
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
    obs_kp_all = np.concatenate(obs_kp)[problem.order]
    for slot, kf in enumerate(all_kfs):
        bad = outlier & (problem.obs_kf == slot)
        kf.point_ids[obs_kp_all[bad]] = -1
    n_views = np.bincount(problem.obs_point[~outlier], minlength=len(point_ids))
    point_map.kill(point_ids[n_views < 2], keyframes)
    return BundleAdjustmentReport(BundleSolver(solver).value, len(free), len(fixed), len(point_ids),
                                  len(problem.obs_kf), int(outlier.sum()), initial, final, n_iterations)
