"""ORB extraction with grid bucketing and Hamming-distance matching helpers (vectorised numpy + cv2)."""
from __future__ import annotations

from dataclasses import dataclass, field

import cv2
import numpy as np
from scipy.spatial import cKDTree

from runners.trackers import kernels
from runners.trackers.geometry import PinholeCamera

_POPCOUNT = np.array([bin(i).count("1") for i in range(256)], dtype=np.uint8)
_BF_HAMMING = cv2.BFMatcher(cv2.NORM_HAMMING)  # stateless for knnMatch(query, train): one for every call


@dataclass
class FrameFeatures:
    """Keypoints of one frame: ideal (undistorted) pixels, ORB descriptors, pyramid octave."""

    pixels: np.ndarray       # (N,2) float64, undistorted pixel coordinates
    descriptors: np.ndarray  # (N,32) uint8
    octaves: np.ndarray      # (N,) int
    raw: np.ndarray | None = None  # (N,2) detected (distorted) image positions; None: the same as ``pixels``
    _tree: cKDTree | None = field(default=None, init=False, repr=False, compare=False)

    def __len__(self) -> int:
        return len(self.pixels)

    @property
    def tree(self) -> cKDTree:
        """KD-tree over ``pixels``, built once per frame: tracking queries it at two radii and again
        after relocalisation, and a tree over the same points answers every query identically."""
        if self._tree is None:
            self._tree = cKDTree(self.pixels)
        return self._tree

    @property
    def image_pixels(self) -> np.ndarray:
        """Positions in the image itself (where optical flow follows a keypoint), distorted if the camera is."""
        return self.pixels if self.raw is None else self.raw

    def subset(self, index: np.ndarray) -> "FrameFeatures":
        return FrameFeatures(self.pixels[index], self.descriptors[index], self.octaves[index],
                             None if self.raw is None else self.raw[index])


def _keypoint_pixels(keypoints) -> np.ndarray:
    """(N,2) float64 positions of cv2.KeyPoints: one C call (their float32 coordinates, widened exactly, as
    ``np.array([kp.pt for kp in keypoints])`` gave them)."""
    return cv2.KeyPoint_convert(keypoints).reshape(-1, 2).astype(np.float64)


def _cell_ranks(xy: np.ndarray, score: np.ndarray, cell_size: float, width: int,
                height: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The points ordered by ``cell_size`` image cell, best score first within a cell: (order, rank of each ordered
    point within its cell, each ordered point's cell size)."""
    n_cols = max(1, int(np.ceil(width / cell_size)))
    n_rows = max(1, int(np.ceil(height / cell_size)))
    cell = (np.clip(xy[:, 1] // cell_size, 0, n_rows - 1) * n_cols
            + np.clip(xy[:, 0] // cell_size, 0, n_cols - 1)).astype(np.int64)
    order = best_first_within(cell, score)  # by cell, best first
    first = np.r_[0, np.flatnonzero(np.diff(cell[order])) + 1]
    sizes = np.diff(np.r_[first, len(order)])
    return order, np.arange(len(order)) - np.repeat(first, sizes), np.repeat(sizes, sizes)


def spread_subset(xy: np.ndarray, score: np.ndarray, n: int, cell_size: float, width: int,
                  height: int) -> np.ndarray:
    """Sorted indices of ``n`` of the points ``xy`` spread over the image: the best-scoring point of every
    ``cell_size`` cell first, then every cell's second, ... (a pose or a map rests on points all over the image, not
    on the most textured corner of it)."""
    order, rank, _ = _cell_ranks(xy, score, cell_size, width, height)
    # round-robin over cells: rank 0 of every cell first, then rank 1, ... until the budget is used
    pick_order = order[best_first_within(rank, score[order])]
    return np.sort(pick_order[:n])


def stratified_subset(xy: np.ndarray, score: np.ndarray, n: int, cell_size: float, width: int,
                      height: int) -> np.ndarray:
    """Sorted indices of about ``n`` of the points ``xy``, the same share of every ``cell_size`` cell (its
    best-scoring first, at least one per cell): the subset keeps the whole set's layout over the image, so the share of
    it that leaves the view estimates the share of the whole set that does."""
    order, rank, counts = _cell_ranks(xy, score, cell_size, width, height)
    quota = np.maximum(1, np.round(counts * (n / len(xy)))).astype(np.int64)
    return np.sort(order[rank < quota])


class GridOrbExtractor:
    """ORB keypoints spread over the image: detect many, keep the strongest per grid cell, describe."""

    def __init__(self, n_features: int = 2000, n_levels: int = 6, scale_factor: float = 1.2,
                 fast_threshold: int = 12, cell_size: int = 48, oversample: float = 2.0,
                 min_fast_threshold: int | None = None):
        self.n_features = n_features
        self.cell_size = cell_size
        self._orb = cv2.ORB_create(nfeatures=int(n_features * oversample), nlevels=n_levels,
                                   scaleFactor=scale_factor, fastThreshold=fast_threshold,
                                   edgeThreshold=19, patchSize=31)
        # low-texture fallback (as ORB-SLAM's minThFAST): retried when too few corners pass the threshold
        self._orb_low = None
        if min_fast_threshold is not None and min_fast_threshold < fast_threshold:
            self._orb_low = cv2.ORB_create(nfeatures=int(n_features * oversample), nlevels=n_levels,
                                           scaleFactor=scale_factor, fastThreshold=min_fast_threshold,
                                           edgeThreshold=19, patchSize=31)

    def _bucket(self, keypoints: list, width: int, height: int) -> list:
        if len(keypoints) <= self.n_features:
            return keypoints
        response = np.array([kp.response for kp in keypoints])
        chosen = spread_subset(_keypoint_pixels(keypoints), response, self.n_features, self.cell_size, width, height)
        return [keypoints[i] for i in chosen]

    def extract(self, gray: np.ndarray, camera: PinholeCamera) -> FrameFeatures:
        orb = self._orb
        keypoints = orb.detect(gray, None)
        if self._orb_low is not None and len(keypoints) < self.n_features // 2:
            orb = self._orb_low
            keypoints = orb.detect(gray, None)
        keypoints = self._bucket(list(keypoints), gray.shape[1], gray.shape[0])
        keypoints, descriptors = orb.compute(gray, keypoints)
        if descriptors is None or len(keypoints) == 0:
            return FrameFeatures(np.zeros((0, 2)), np.zeros((0, 32), np.uint8), np.zeros(0, int))
        raw = _keypoint_pixels(keypoints)
        octaves = np.array([kp.octave for kp in keypoints], dtype=int)
        if not camera.has_distortion:
            return FrameFeatures(raw, descriptors, octaves)
        return FrameFeatures(camera.undistort_points(raw), descriptors, octaves, raw)


def hamming_rows(desc_a: np.ndarray, desc_b: np.ndarray) -> np.ndarray:
    """Hamming distance between paired rows of two (N,32) uint8 descriptor arrays.

    The XOR is counted four 64-bit words per row (integer arithmetic: the same distances as a per-byte
    popcount table, in a quarter of the lookups)."""
    xor = np.bitwise_xor(np.ascontiguousarray(desc_a), np.ascontiguousarray(desc_b))
    if xor.ndim != 2 or xor.shape[1] != 32 or len(xor) == 0:
        return _POPCOUNT[xor].sum(axis=1, dtype=np.int32)
    return np.bitwise_count(xor.view(np.uint64)).sum(axis=1, dtype=np.int32)


def hamming_pairs(desc_a: np.ndarray, desc_b: np.ndarray, index_a: np.ndarray,
                  index_b: np.ndarray) -> np.ndarray:
    """Hamming distance between rows ``desc_a[index_a]`` and ``desc_b[index_b]`` (candidate pairs): the rows are
    gathered as four 64-bit words each, a quarter of the elements a byte gather moves."""
    a, b = np.ascontiguousarray(desc_a), np.ascontiguousarray(desc_b)
    if a.ndim != 2 or a.shape[1] != 32 or b.ndim != 2 or b.shape[1] != 32:
        return hamming_rows(a[index_a], b[index_b])
    words = np.take(a.view(np.uint64), index_a, axis=0)
    np.bitwise_xor(words, np.take(b.view(np.uint64), index_b, axis=0), out=words)
    return np.bitwise_count(words).sum(axis=1, dtype=np.int32)


def _stable_order(primary: np.ndarray, secondary: np.ndarray) -> np.ndarray:
    """``np.lexsort((secondary, primary))`` for non-negative integer keys: the same permutation (ties keep their
    input order). The input position is the key's last digit, so every key is unique and a plain (unstable, SIMD)
    sort of the keys gives the stable order, faster than a stable argsort."""
    n = len(primary)
    if n == 0:
        return np.zeros(0, dtype=np.int64)
    base = int(secondary.max()) + 1
    if int(secondary.min()) < 0 or int(primary.min()) < 0 \
            or (int(primary.max()) + 1) * base >= np.iinfo(np.int64).max // n:
        return np.lexsort((secondary, primary))
    keys = (primary.astype(np.int64) * base + secondary) * n + np.arange(n)
    return np.sort(keys) % n


_LEXSORT_BELOW = 1000  # measured: below ~1000 points lexsort is the faster of the two


def best_first_within(group: np.ndarray, score: np.ndarray) -> np.ndarray:
    """``np.lexsort((-score, group))`` (by group, the highest score first, ties in input order) for float32-exact
    scores (ORB responses, counts): ``_stable_order`` of the group and each score's order-reversing 32-bit pattern,
    the same permutation. Other scores, and lists short enough that lexsort is faster, take ``np.lexsort``."""
    narrow = score.astype(np.float32)
    if len(group) < _LEXSORT_BELOW or not np.array_equal(narrow, score):  # (NaN is never equal: lexsort)
        return np.lexsort((-score, group))
    bits = (narrow + np.float32(0.0)).view(np.uint32).astype(np.int64)  # + 0: -0.0 ties with 0.0, as in lexsort
    ascending = np.where(bits >= 1 << 31, bits ^ 0xFFFFFFFF, bits | 1 << 31)  # IEEE order as unsigned order
    return _stable_order(group, 0xFFFFFFFF - ascending)


def best_unique_pairs(query: np.ndarray, train: np.ndarray, distance: np.ndarray,
                      max_distance: int, ratio: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """From candidate (query, train, distance) triples keep, per query, the best passing the ratio
    test, then resolve train conflicts by keeping the smallest distance."""
    if len(query) == 0:
        empty = np.zeros(0, dtype=np.int64)
        return empty, empty, empty
    order = _stable_order(query, distance)
    q, t, d = query[order], train[order], distance[order]
    first = np.r_[True, q[1:] != q[:-1]]
    idx_first = np.flatnonzero(first)
    counts = np.diff(np.r_[idx_first, len(q)])
    second = np.full(len(idx_first), np.iinfo(np.int32).max, dtype=np.int64)
    has_second = counts > 1
    second[has_second] = d[idx_first[has_second] + 1]
    best_q, best_t, best_d = q[idx_first], t[idx_first], d[idx_first]
    keep = (best_d <= max_distance) & (best_d < ratio * second)
    return unique_train(best_q[keep], best_t[keep], best_d[keep])


def unique_train(best_q: np.ndarray, best_t: np.ndarray, best_d: np.ndarray) -> tuple[np.ndarray, ...]:
    """Of the (query, train, distance) matches, one per train: the smallest distance (ties: the earlier query)."""
    if len(best_q) == 0:
        return best_q, best_t, best_d
    order = _stable_order(best_t, best_d)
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
    _, neighbours = frame.tree.query(projected, k=min(max_candidates, len(frame)), distance_upper_bound=radius)
    neighbours = neighbours.reshape(len(projected), -1)
    valid = neighbours < len(frame)
    if not valid.any():
        empty = np.zeros(0, dtype=np.int64)
        return empty, empty
    query = np.nonzero(valid)[0]
    train = neighbours[valid].astype(np.int64)
    distance = hamming_pairs(map_descriptors, frame.descriptors, query, train)
    q, t, _ = best_unique_pairs(query, train, distance, max_distance, ratio)
    return q, t


def match_brute_force(desc_a: np.ndarray, desc_b: np.ndarray, max_distance: int = 64,
                      ratio: float = 0.8) -> tuple[np.ndarray, np.ndarray]:
    """Mutual-unique brute-force Hamming matching with Lowe's ratio test (cv2.BFMatcher)."""
    if len(desc_a) < 2 or len(desc_b) < 2:
        empty = np.zeros(0, dtype=np.int64)
        return empty, empty
    knn = _BF_HAMMING.knnMatch(desc_a, desc_b, k=2)
    pairs = [pair for pair in knn if len(pair) == 2]
    if not pairs:
        empty = np.zeros(0, dtype=np.int64)
        return empty, empty
    best = np.array([(b.queryIdx, b.trainIdx, b.distance, s.distance) for b, s in pairs], dtype=np.float64)
    # cv2.DMatch distances are float32, exact in float64: the same comparisons as Python floats per pair
    keep = (best[:, 2] <= max_distance) & (best[:, 2] < ratio * best[:, 3])
    best = best[keep]
    q, t, _ = best_unique_pairs(best[:, 0].astype(np.int64), best[:, 1].astype(np.int64),
                                best[:, 2].astype(np.int64), max_distance, 1.0)
    return q, t


def match_along_epipolar(desc_a: np.ndarray, desc_b: np.ndarray, px_a: np.ndarray, px_b: np.ndarray,
                         F: np.ndarray, band_b: np.ndarray, max_distance: int = 64,
                         ratio: float = 0.8) -> tuple[np.ndarray, np.ndarray]:
    """Match keypoints of two posed keyframes among the candidates near each one's epipolar line (within
    ``band_b`` px of keypoint b): one-to-one, best descriptor with Lowe's ratio against the next candidate.

    Brute force compares every pair of descriptors, but with the relative pose known only the few keypoints along
    the line can be the match (ORB-SLAM's search for triangulation): one compiled pass over the pairs compares
    descriptors only for those near the line (``kernels.epipolar_best``, the best and second best per keypoint a)."""
    if len(px_a) == 0 or len(px_b) == 0:
        empty = np.zeros(0, dtype=np.int64)
        return empty, empty
    lines = np.c_[px_a, np.ones(len(px_a))] @ F.T                                 # l_b = F x_a
    lines /= np.linalg.norm(lines[:, :2], axis=1, keepdims=True) + 1e-12
    epipole = np.linalg.svd(F)[0][:, 2]                                          # e_b^T F = 0
    q, t, d = kernels.epipolar_best(_words(desc_a), _words(desc_b), lines, np.ascontiguousarray(px_b, np.float64),
                                    np.ascontiguousarray(band_b, np.float64), epipole, max_distance, ratio)
    q, t, _ = unique_train(q, t, d)
    return q, t


def _words(descriptors: np.ndarray) -> np.ndarray:
    """(N,32) uint8 descriptors as (N,4) 64-bit words."""
    return np.ascontiguousarray(descriptors, np.uint8).view(np.uint64)
