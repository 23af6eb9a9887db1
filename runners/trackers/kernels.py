"""Compiled loops of ``sparse_vo``'s keyframe work (numba, cached on disk next to this module).

Issue 25 measured where ``sparse_vo``'s time goes once OpenCV does what it can (``benchmarks/bench_sparse_vo_profile.py``):
the bundle adjustment and the epipolar matching of new points were numpy expressions over a few thousand
observations, each pass building whole temporaries (an N_a x N_b line-distance matrix, component-major Jacobian
slabs) whose allocation and re-reading cost more than the arithmetic. Here the bundle adjustment is loops that
touch each observation once, and the matching tests only the keypoints whose angle around the epipole allows a
match. They compute the same quantities as the numpy forms they replaced; only the summation order (and float64
instead of float32 line distances) differs, so the trajectories differ in their last bits (a new
``TRACKERS_VERSION``).

``cache=True`` writes the compiled code into ``__pycache__`` on first use (a few seconds, once per machine, numba
version and change of this file); later processes load it. No loop runs in parallel: a run stays on one core, as
the live study's worker pool expects.
"""
from __future__ import annotations

import numpy as np
from numba import njit, types
from numba.extending import intrinsic


@intrinsic
def _popcount64(typingctx, word):
    """The set bits of a 64-bit word: LLVM's ctpop (one instruction where the CPU has it)."""
    signature = types.uint64(types.uint64)

    def codegen(context, builder, sig, args):
        return builder.ctpop(args[0])

    return signature, codegen


EPIPOLE_NEAR_PX = 12.0  # keypoints b this close to the epipole are candidates of every line
_MAX_WINDOW_SIN = 0.5   # a wider angular window than 30 degrees saves little: every pair of the ring is tested


@njit(cache=True)
def _rings(xs, ys, band_b, words_b, ex, ey, reach):
    """Keypoints b in rings around the epipole (radius ``EPIPOLE_NEAR_PX`` x 1, 2, 4, ...; the innermost holds the
    nearer ones), each ring sorted by the angle (mod pi) of its rays and stored twice (the second copy's angles + pi,
    so a window across 0 is one range). A line can reach a keypoint of a ring only within asin(reach / inner radius)
    of its own angle; a ring whose window would be wide is tested whole.

    Returns the rings' bounds in the stored arrays, their windows (radians; >= pi: the whole ring, once) and the
    stored keypoints: original index, angle, x, y, band, descriptor words (contiguous, in the order tested)."""
    n = xs.shape[0]
    theta = np.empty(n)
    ring = np.empty(n, np.int64)
    n_rings = 1
    for j in range(n):
        dx, dy = xs[j] - ex, ys[j] - ey
        r, k, edge = np.sqrt(dx * dx + dy * dy), 0, EPIPOLE_NEAR_PX
        while r >= edge and k < 60:  # (an infinite r stops at the outermost ring)
            k, edge = k + 1, edge * 2.0
        ring[j], n_rings = k, max(n_rings, k + 1)
        theta[j] = np.arctan2(dy, dx) % np.pi
    windows = np.empty(n_rings)
    for k in range(n_rings):
        sin_window = reach / (EPIPOLE_NEAR_PX * 2.0 ** (k - 1)) * (1.0 + 1e-9) if k > 0 else 1.0
        windows[k] = np.arcsin(sin_window) + 1e-9 if sin_window < _MAX_WINDOW_SIN else 2.0 * np.pi
    order = np.argsort(ring * 4.0 + theta)  # by ring, then angle (theta < pi < 4)
    bounds = np.zeros(n_rings + 1, np.int64)
    for k in range(n_rings):
        bounds[k + 1] = bounds[k] + 2 * np.sum(ring == k)
    index = np.empty(2 * n, np.int64)
    at = 0
    for k in range(n_rings):
        size = (bounds[k + 1] - bounds[k]) // 2
        for copy in range(2):
            index[at + copy * size:at + (copy + 1) * size] = order[bounds[k] // 2:bounds[k] // 2 + size]
        at += 2 * size
    angles = theta[index]
    for k in range(n_rings):
        size = (bounds[k + 1] - bounds[k]) // 2
        angles[bounds[k] + size:bounds[k + 1]] += np.pi
    words = np.empty((2 * n, 4), np.uint64)
    for m in range(2 * n):
        words[m] = words_b[index[m]]
    return bounds, windows, index, angles, xs[index], ys[index], band_b[index], words


@njit(cache=True)
def _hamming(a0, a1, a2, a3, words, m):
    return np.int64(_popcount64(a0 ^ words[m, 0]) + _popcount64(a1 ^ words[m, 1])
                    + _popcount64(a2 ^ words[m, 2]) + _popcount64(a3 ^ words[m, 3]))


@njit(cache=True)
def epipolar_best(words_a, words_b, lines, px_b, band_b, epipole, max_distance, ratio):
    """Per keypoint a: the keypoint b nearest in descriptor among those within ``band_b[b]`` px of a's epipolar
    line ``lines[a]`` (normalised), kept if it passes ``max_distance`` and Lowe's ratio against the next candidate;
    a tie for the best is no match. Returns (a, b, distance) of the kept pairs, a ascending.

    Every epipolar line passes through the epipole ``epipole`` (homogeneous, image b): a keypoint at distance r from
    it lies within d of a line only if its ray's angle is within asin((d + e) / r) of the line's (e: how far the
    computed lines miss the epipole). So only the keypoints in that angular window of each ring around the epipole
    (binary search in the ring's sorted angles; the window narrows as the rings widen) are tested, with the same
    test as every pair would be: the result is that of the brute force, which is what runs when the epipole is at
    infinity. The best and second best do not depend on the order the candidates come in."""
    n_a, n_b = words_a.shape[0], words_b.shape[0]
    out_a = np.empty(n_a, np.int64)
    out_b = np.empty(n_a, np.int64)
    out_d = np.empty(n_a, np.int64)
    n_out = 0
    if n_b == 0:
        return out_a[:0], out_b[:0], out_d[:0]
    big = np.iinfo(np.int64).max
    xs, ys = np.ascontiguousarray(px_b[:, 0]), np.ascontiguousarray(px_b[:, 1])
    if abs(epipole[2]) > 1e-9 * (abs(epipole[0]) + abs(epipole[1])):
        ex, ey = epipole[0] / epipole[2], epipole[1] / epipole[2]
        miss = 0.0
        for i in range(n_a):
            miss = max(miss, abs(lines[i, 0] * ex + lines[i, 1] * ey + lines[i, 2]))
        bounds, windows, index, angles, sx, sy, sband, swords = _rings(xs, ys, band_b, words_b, ex, ey,
                                                                     band_b.max() + miss)
    else:  # at infinity: one ring of every keypoint, tested whole
        bounds, windows = np.array([0, 2 * n_b]), np.array([2.0 * np.pi])
        index = np.concatenate((np.arange(n_b), np.arange(n_b)))
        angles, sx, sy, sband = np.zeros(2 * n_b), xs[index], ys[index], band_b[index]
        swords = np.empty((2 * n_b, 4), np.uint64)
        for m in range(2 * n_b):
            swords[m] = words_b[index[m]]
    for i in range(n_a):
        la, lb, lc = lines[i, 0], lines[i, 1], lines[i, 2]
        a0, a1, a2, a3 = words_a[i, 0], words_a[i, 1], words_a[i, 2], words_a[i, 3]
        direction = np.arctan2(la, -lb) % np.pi   # the line's direction, mod pi
        best, second, best_j = big, big, -1
        for k in range(windows.shape[0]):
            lo, hi = bounds[k], bounds[k + 1]
            if windows[k] >= np.pi:
                first, last = lo, lo + (hi - lo) // 2
            else:
                low = direction - windows[k]
                if low < 0.0:
                    low += np.pi
                first = lo + np.searchsorted(angles[lo:hi], low)
                last = lo + np.searchsorted(angles[lo:hi], low + 2.0 * windows[k])
            for m in range(first, last):
                if abs(la * sx[m] + lb * sy[m] + lc) >= sband[m]:
                    continue
                d, j = _hamming(a0, a1, a2, a3, swords, m), index[m]
                if d < best or (d == best and j < best_j):
                    second, best, best_j = best, d, j
                elif d < second:
                    second = d
        if best_j >= 0 and best <= max_distance and best < ratio * second:
            out_a[n_out], out_b[n_out], out_d[n_out] = i, best_j, best
            n_out += 1
    return out_a[:n_out], out_b[:n_out], out_d[:n_out]


@njit(cache=True, inline="always")
def _in_camera(poses, k, points, j):
    """Point ``j`` in keyframe ``k``'s camera frame (x, y, z)."""
    return (poses[k, 0, 0] * points[j, 0] + poses[k, 0, 1] * points[j, 1] + poses[k, 0, 2] * points[j, 2] + poses[k, 0, 3],
            poses[k, 1, 0] * points[j, 0] + poses[k, 1, 1] * points[j, 1] + poses[k, 1, 2] * points[j, 2] + poses[k, 1, 3],
            poses[k, 2, 0] * points[j, 0] + poses[k, 2, 1] * points[j, 1] + poses[k, 2, 2] * points[j, 2] + poses[k, 2, 3])


@njit(cache=True)
def reprojection(poses, points, obs_kf, obs_point, obs_px, inv_sigma, intrinsics):
    """Whitened reprojection residuals (n_obs,2) and camera-frame depths (n_obs,) of every observation."""
    fx, fy, cx, cy = intrinsics[0], intrinsics[1], intrinsics[2], intrinsics[3]
    n = obs_kf.shape[0]
    residual = np.empty((n, 2))
    depth = np.empty(n)
    for o in range(n):
        k, j = obs_kf[o], obs_point[o]
        x, y, z = _in_camera(poses, k, points, j)
        depth[o] = z
        z = max(z, 1e-6)
        residual[o, 0] = (fx * x / z + cx - obs_px[o, 0]) * inv_sigma[o]
        residual[o, 1] = (fy * y / z + cy - obs_px[o, 1]) * inv_sigma[o]
    return residual, depth


@njit(cache=True)
def huber_cost(residual, huber):
    """Huber cost of whitened 2-D residuals: sum of rho(|e|^2)/2."""
    total = 0.0
    for o in range(residual.shape[0]):
        norm = np.sqrt(residual[o, 0] ** 2 + residual[o, 1] ** 2)
        total += norm * norm if norm <= huber else 2.0 * huber * norm - huber * huber
    return 0.5 * total


@njit(cache=True)
def normal_equations(poses, points, obs_kf, obs_point, inv_sigma, residual, intrinsics, n_free, huber):
    """The Gauss-Newton system with IRLS Huber weights, observation by observation: pose blocks H (n_free,6,6) and
    gradients g_p (n_free,6), point blocks V (n_points,3,3) and gradients g_l (n_points,3), and each free
    observation's pose-point block W (n_obs,6,3) (zero for observations of fixed keyframes). Pose increments are
    left-multiplied (rotation, translation)."""
    fx, fy = intrinsics[0], intrinsics[1]
    n_obs, n_points = obs_kf.shape[0], points.shape[0]
    H = np.zeros((n_free, 6, 6))
    g_p = np.zeros((n_free, 6))
    V = np.zeros((n_points, 3, 3))
    g_l = np.zeros((n_points, 3))
    W = np.zeros((n_obs, 6, 3))
    ju, jv, lu, lv = np.empty(6), np.empty(6), np.empty(3), np.empty(3)
    for o in range(n_obs):
        k, j = obs_kf[o], obs_point[o]
        X, Y, Z = _in_camera(poses, k, points, j)
        z = max(Z, 1e-6)
        a, b = inv_sigma[o] * fx / z, inv_sigma[o] * fy / z
        cu, cv = -a * X / z, -b * Y / z
        ru, rv = residual[o, 0], residual[o, 1]
        norm = np.sqrt(ru * ru + rv * rv)
        w = 1.0 if norm <= huber else huber / max(norm, 1e-12)
        for c in range(3):
            lu[c] = poses[k, 0, c] * a + poses[k, 2, c] * cu
            lv[c] = poses[k, 1, c] * b + poses[k, 2, c] * cv
        for r in range(3):
            g_l[j, r] += w * (lu[r] * ru + lv[r] * rv)
            for c in range(r, 3):  # the upper triangle; mirrored after the loop (the same products either way)
                V[j, r, c] += w * (lu[r] * lu[c] + lv[r] * lv[c])
        if k >= n_free:
            continue
        ju[0], ju[1], ju[2], ju[3], ju[4], ju[5] = cu * Y, a * Z - cu * X, -a * Y, a, 0.0, cu
        jv[0], jv[1], jv[2], jv[3], jv[4], jv[5] = cv * Y - b * Z, -cv * X, b * X, 0.0, b, cv
        for r in range(6):
            g_p[k, r] += w * (ju[r] * ru + jv[r] * rv)
            for c in range(r, 6):
                H[k, r, c] += w * (ju[r] * ju[c] + jv[r] * jv[c])
            for c in range(3):
                W[o, r, c] = w * (ju[r] * lu[c] + jv[r] * lv[c])
    for j in range(n_points):
        for r in range(3):
            for c in range(r):
                V[j, r, c] = V[j, c, r]
    for k in range(n_free):
        for r in range(6):
            for c in range(r):
                H[k, r, c] = H[k, c, r]
    return H, g_p, V, g_l, W


@njit(cache=True)
def _inverse_3x3(m, out):
    a, b, c = m[0, 0], m[0, 1], m[0, 2]
    d, e, f = m[1, 0], m[1, 1], m[1, 2]
    g, h, i = m[2, 0], m[2, 1], m[2, 2]
    out[0, 0], out[0, 1], out[0, 2] = e * i - f * h, c * h - b * i, b * f - c * e
    out[1, 0], out[1, 1], out[1, 2] = f * g - d * i, a * i - c * g, c * d - a * f
    out[2, 0], out[2, 1], out[2, 2] = d * h - e * g, b * g - a * h, a * e - b * d
    det = a * out[0, 0] + b * out[1, 0] + c * out[2, 0]
    for r in range(3):
        for s in range(3):
            out[r, s] /= det


@njit(cache=True)
def reduced_system(H, g_p, V, g_l, W, obs_kf, point_obs, point_start, lam):
    """The damped reduced camera system S delta_pose = -rhs after eliminating the point blocks (Schur
    complement), and the damped point blocks' inverses for the back-substitution. ``point_obs`` lists the free
    observations grouped by point (``point_start``: CSR offsets); only pairs of observations of one point fill S."""
    n_free, n_points = H.shape[0], V.shape[0]
    S = np.zeros((6 * n_free, 6 * n_free))
    rhs = np.empty(6 * n_free)
    for k in range(n_free):
        for r in range(6):
            rhs[6 * k + r] = g_p[k, r]
            for c in range(6):
                S[6 * k + r, 6 * k + c] = H[k, r, c]
            S[6 * k + r, 6 * k + r] += lam * H[k, r, r] + 1e-9
    V_inv = np.empty((n_points, 3, 3))
    damped = np.empty((3, 3))
    Y = np.empty((6, 3))
    for j in range(n_points):
        for r in range(3):
            for c in range(3):
                damped[r, c] = V[j, r, c]
            damped[r, r] += lam * V[j, r, r] + 1e-9
        _inverse_3x3(damped, V_inv[j])
        for p in range(point_start[j], point_start[j + 1]):
            o1 = point_obs[p]
            k1 = obs_kf[o1]
            for r in range(6):
                for c in range(3):
                    Y[r, c] = W[o1, r, 0] * V_inv[j, 0, c] + W[o1, r, 1] * V_inv[j, 1, c] + W[o1, r, 2] * V_inv[j, 2, c]
                rhs[6 * k1 + r] -= Y[r, 0] * g_l[j, 0] + Y[r, 1] * g_l[j, 1] + Y[r, 2] * g_l[j, 2]
            # the upper triangle: within a point the observations are ordered by keyframe, so k2 >= k1; the
            # blocks above the diagonal are mirrored below, and two observations in one keyframe add both orders
            for q in range(p, point_start[j + 1]):
                o2 = point_obs[q]
                k2 = obs_kf[o2]
                for r in range(6):
                    for c in range(6):
                        v = Y[r, 0] * W[o2, c, 0] + Y[r, 1] * W[o2, c, 1] + Y[r, 2] * W[o2, c, 2]
                        S[6 * k1 + r, 6 * k2 + c] -= v
                        if k2 == k1 and q != p:
                            S[6 * k1 + c, 6 * k1 + r] -= v
    for k1 in range(n_free):
        for k2 in range(k1 + 1, n_free):
            for r in range(6):
                for c in range(6):
                    S[6 * k2 + c, 6 * k1 + r] = S[6 * k1 + r, 6 * k2 + c]
    return S, rhs, V_inv


@njit(cache=True)
def point_steps(delta_pose, g_l, W, V_inv, obs_kf, point_obs, point_start):
    """The point increments given the pose increments (n_free,6): -V^-1 (g_l + sum of W^T delta_pose)."""
    n_points = g_l.shape[0]
    out = np.empty((n_points, 3))
    back = np.empty(3)
    for j in range(n_points):
        for c in range(3):
            back[c] = g_l[j, c]
        for p in range(point_start[j], point_start[j + 1]):
            o = point_obs[p]
            k = obs_kf[o]
            for c in range(3):
                for r in range(6):
                    back[c] += W[o, r, c] * delta_pose[k, r]
        for r in range(3):
            out[j, r] = -(V_inv[j, r, 0] * back[0] + V_inv[j, r, 1] * back[1] + V_inv[j, r, 2] * back[2])
    return out
