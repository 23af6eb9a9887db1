"""Pose arithmetic on stacked arrays with evo's equations: the audit's re-evaluation and the null estimates
(``analysis.core.null_model``) evaluate thousands of trajectories, where evo's per-pose Python loops dominate.
Each function is tested equal to its evo counterpart (``tests/test_reevaluation.py``)."""
from __future__ import annotations

import numpy as np
from evo.core import sync
from evo.core.geometry import GeometryException
from scipy.spatial.transform import Rotation


def se3_from_tum(data: np.ndarray) -> np.ndarray:
    """``(n, 8)`` TUM rows (t x y z qx qy qz qw) as stacked ``(n, 4, 4)`` SE(3) matrices (unit quaternions)."""
    out = np.zeros((len(data), 4, 4))
    out[:, :3, :3] = Rotation.from_quat(data[:, 4:8]).as_matrix()
    out[:, :3, 3] = data[:, 1:4]
    out[:, 3, 3] = 1.0
    return out


def umeyama_alignment(x: np.ndarray, y: np.ndarray, with_scale: bool, *,
                      check_rank: bool = True) -> tuple[np.ndarray, np.ndarray, float]:
    """evo's ``geometry.umeyama_alignment`` (same equations, same degeneracy check) with the covariance as
    one matrix product instead of evo's Python loop of outer products (its cost on 4541 poses).

    ``check_rank`` False: skip evo's rank check. A collinear point set (the null's straight line) still has a
    least-squares optimum: its rotation about the line is free, its error is not."""
    m, n = x.shape
    mean_x, mean_y = x.mean(axis=1), y.mean(axis=1)
    sigma_x = 1.0 / n * (np.linalg.norm(x - mean_x[:, np.newaxis]) ** 2)
    cov_xy = np.multiply(1.0 / n, (y - mean_y[:, np.newaxis]) @ (x - mean_x[:, np.newaxis]).T)
    u, d, v = np.linalg.svd(cov_xy)
    if check_rank and np.count_nonzero(d > np.finfo(d.dtype).eps) < m - 1:
        raise GeometryException("Degenerate covariance rank, Umeyama alignment is not possible")
    s = np.eye(m)
    if np.linalg.det(u) * np.linalg.det(v) < 0.0:
        s[m - 1, m - 1] = -1
    r = u.dot(s).dot(v)
    c = 1 / sigma_x * np.trace(np.diag(d).dot(s)) if with_scale else 1.0
    return r, mean_y - np.multiply(c, r.dot(mean_x)), float(c)


def matching_time_indices(stamps_1: np.ndarray, stamps_2: np.ndarray, max_diff: float) -> tuple[np.ndarray, np.ndarray]:
    """evo's ``sync.matching_time_indices`` (sorted ``stamps_2``) in one vectorised pass, same arithmetic and
    tie rules; unsorted stamps go to evo's own function."""
    stamps_1, stamps_2 = np.asarray(stamps_1, dtype=float), np.asarray(stamps_2, dtype=float)
    if len(stamps_2) == 0 or not np.all(np.diff(stamps_2) >= 0):
        ids_1, ids_2 = sync.matching_time_indices(stamps_1, stamps_2, max_diff)
        return np.asarray(ids_1, dtype=int), np.asarray(ids_2, dtype=int)
    inside = ~((stamps_1 < stamps_2[0] - max_diff) | (stamps_1 > stamps_2[-1] + max_diff))
    index = np.minimum(np.searchsorted(stamps_2, stamps_1, side="right"), len(stamps_2) - 1)
    diff_ub = stamps_2[index] - stamps_1
    diff_lb = np.where(index > 0, stamps_1 - stamps_2[np.maximum(index - 1, 0)], np.inf)
    upper = (diff_ub <= max_diff) & (diff_ub < diff_lb)
    lower = ~upper & (diff_lb <= max_diff) & (diff_lb <= diff_ub)
    keep = inside & (upper | lower)
    return np.nonzero(keep)[0], np.where(upper, index, index - 1)[keep]
