"""OpenCV's RANSAC estimators driven by the tracker's seed.

OpenCV 5's ``findEssentialMat`` and ``solvePnPRansac`` draw their minimal samples from an internal
generator that ``cv2.setRNGSeed`` does not reach: the same correspondences give the same draws, so
``--seed`` changed nothing and every repeat of a run was a byte-identical copy. Here the seed decides
which correspondences the draws hit: every call presents the correspondences in an order drawn from a
seeded ``numpy.random.Generator`` (one per tracker and frame: ``frame_rng``) and maps the result back.
No correspondence is dropped, so each call solves the same problem with other random samples; the
estimate (and so the trajectory) changes with the seed exactly as far as RANSAC's randomness reaches.
"""
from __future__ import annotations

from enum import Enum

import cv2
import numpy as np


class EssentialMethod(str, Enum):
    """The robust estimator of ``find_essential`` (values are config strings; ``ESSENTIAL_SOLVERS`` maps them).

    ``usac_magsac``: OpenCV's USAC with MAGSAC++ scoring and local optimisation. It scores a model by the
    likelihood of every residual instead of an inlier count at one threshold and refines it on its support, so
    the seed moves the estimate much less: on the KITTI 07 head flow_vo's APE over 5 seeds spread 0.19-1.14 m
    with plain RANSAC and 0.38-0.41 m with 0.4.0 (measured during issue 25;
    ``benchmarks/bench_tracker_versions.py`` records each seed's APE)."""

    RANSAC = "ransac"
    USAC_MAGSAC = "usac_magsac"
    USAC_MAGSAC_LEAN = "usac_magsac_lean"  # MAGSAC++ with 2 local-optimisation and 1 polishing iteration


LEAN_LOCAL_ITERATIONS, LEAN_POLISHER_ITERATIONS = 2, 1
_NO_DISTORTION = np.zeros(5)


def _flagged(flag: int):
    def solve(p_ref, p_cur, K, prob, threshold, max_iters):
        return cv2.findEssentialMat(p_ref, p_cur, K, flag, prob, threshold, *((max_iters,) if max_iters else ()))
    return solve


def _lean_magsac(p_ref, p_cur, K, prob, threshold, max_iters):
    """MAGSAC++ through ``cv2.UsacParams`` with fewer local-optimisation (2, OpenCV's flag: more) and polishing
    (1) iterations. Why: on flow_vo's frames the flag's estimator was a fifth to a third of the tracker's time, and
    this one costs about 40 % of it for the same inlier counts (measured on the 192x144 courtyard, issue 25)."""
    params = cv2.UsacParams()
    params.score, params.loMethod = cv2.SCORE_METHOD_MAGSAC, cv2.LOCAL_OPTIM_SIGMA
    params.loIterations, params.final_polisher_iterations = LEAN_LOCAL_ITERATIONS, LEAN_POLISHER_ITERATIONS
    params.confidence, params.threshold = prob, threshold
    if max_iters:
        params.maxIterations = max_iters
    return cv2.findEssentialMat(p_ref, p_cur, K, K, _NO_DISTORTION, _NO_DISTORTION, params)


ESSENTIAL_SOLVERS = {EssentialMethod.RANSAC: _flagged(cv2.RANSAC), EssentialMethod.USAC_MAGSAC: _flagged(cv2.USAC_MAGSAC),
                     EssentialMethod.USAC_MAGSAC_LEAN: _lean_magsac}


def frame_rng(seed: int, frame_index: int) -> np.random.Generator:
    """The generator of one frame of one run: independent streams per (seed, frame), reproducible."""
    return np.random.default_rng([int(seed), int(frame_index)])


def _order(rng: np.random.Generator | None, n: int) -> tuple[np.ndarray, np.ndarray]:
    """A seeded order of ``n`` items and its inverse; ``rng`` None keeps the callers' order (OpenCV's fixed draws,
    the trackers' behaviour before 0.2.0, kept as the benchmark's baseline: ``seeded_ransac=False``)."""
    perm = np.arange(n) if rng is None else rng.permutation(n)
    inverse = np.empty_like(perm)
    inverse[perm] = np.arange(n)
    return perm, inverse


def find_essential(rng: np.random.Generator | None, p_ref: np.ndarray, p_cur: np.ndarray, K: np.ndarray, prob: float,
                   threshold: float, max_iters: int | None = None,
                   method: EssentialMethod | str = EssentialMethod.RANSAC) -> tuple[np.ndarray | None, np.ndarray | None]:
    """``cv2.findEssentialMat`` (``method``) on a seeded order of the pairs; the inlier mask in the callers' order."""
    perm, inverse = _order(rng, len(p_ref))
    E, mask = ESSENTIAL_SOLVERS[EssentialMethod(method)](p_ref[perm], p_cur[perm], K, prob, threshold, max_iters)
    return E, None if mask is None else mask[inverse]


def solve_pnp_ransac(rng: np.random.Generator | None, world: np.ndarray, pixels: np.ndarray, K: np.ndarray,
                     **kwargs) -> tuple[bool, np.ndarray, np.ndarray, np.ndarray | None]:
    """``cv2.solvePnPRansac`` on a seeded order of the 3D-2D pairs; inlier indices in the callers' order."""
    perm, _ = _order(rng, len(world))
    extra = [kwargs.pop(k) for k in ("rvec", "tvec") if k in kwargs]
    ok, rvec, tvec, inliers = cv2.solvePnPRansac(world[perm], pixels[perm], K, None, *extra, **kwargs)
    return ok, rvec, tvec, None if inliers is None else perm[inliers.ravel()].reshape(-1, 1)
