"""sparse_vo 0.7.0: windowed matching in the initialisation, at most ``flow_max_points`` followed by the flow, and the
sort and Hamming shortcuts of the matchers. Each test would fail on a silently wrong answer: a shortcut that reorders
ties or miscounts bits, a subset that moves the points' layout, a search window that does not follow the keypoints,
a keyframe rule that compares a capped count against the whole map."""
from __future__ import annotations

import os

os.environ.setdefault("MPLBACKEND", "Agg")

import numpy as np
from test_sparse_vo import KITTI, ape_percent
from test_sparse_vo_flow import _run

from runners.sequence_io import load_sequence
from runners.trackers.features import (
    FrameFeatures,
    _stable_order,
    hamming_pairs,
    hamming_rows,
    stratified_subset,
)
from runners.trackers.geometry import PinholeCamera
from runners.trackers.sparse_vo import SparseVO, SparseVOConfig


def test_the_sort_shortcut_is_lexsorts_stable_order_ties_included():
    rng = np.random.default_rng(3)
    for n in (1, 7, 500, 50_000):
        primary, secondary = rng.integers(0, 40, n), rng.integers(0, 6, n)  # many equal (primary, secondary) pairs
        assert np.array_equal(_stable_order(primary, secondary), np.lexsort((secondary, primary)))
    huge = np.array([2 ** 62, 3, 3, 0])  # a key past int64: the lexsort fallback
    assert np.array_equal(_stable_order(huge, np.array([1, 2, 1, 0])), np.lexsort((np.array([1, 2, 1, 0]), huge)))


def test_hamming_of_gathered_pairs_counts_the_same_bits_as_row_by_row():
    rng = np.random.default_rng(4)
    a = rng.integers(0, 256, (300, 64), dtype=np.uint8)[:, ::2]  # not contiguous: 32 bytes every other one
    b = rng.integers(0, 256, (200, 32), dtype=np.uint8)
    ia, ib = rng.integers(0, 300, 5000), rng.integers(0, 200, 5000)
    expected = np.unpackbits(np.bitwise_xor(a[ia], b[ib]), axis=1).sum(axis=1)
    assert np.array_equal(hamming_pairs(a, b, ia, ib), expected)
    assert np.array_equal(hamming_rows(a[ia], b[ib]), expected)


def test_the_flow_subset_keeps_the_points_layout_over_the_image():
    rng = np.random.default_rng(5)
    xy = np.r_[np.c_[rng.uniform(0, 160, 800), rng.uniform(0, 240, 800)],
               np.c_[rng.uniform(160, 320, 200), rng.uniform(0, 240, 200)]]
    score = rng.uniform(0, 1, len(xy))
    keep = stratified_subset(xy, score, 100, 40.0, 320, 240)
    assert np.array_equal(keep, np.unique(keep))
    assert 85 <= len(keep) <= 130
    left = np.mean(xy[keep, 0] < 160)
    assert 0.7 <= left <= 0.9, f"{left:.2f} of the subset on the left, where 0.80 of the points are"
    cells = (xy[:, 1] // 40) * 8 + xy[:, 0] // 40
    assert set(cells[keep]) == set(cells)  # every occupied cell keeps at least one point
    for cell in np.unique(cells):  # and the best-scoring of each
        members = np.flatnonzero(cells == cell)
        assert members[np.argmax(score[members])] in keep


def _features(pixels: np.ndarray, descriptors: np.ndarray) -> FrameFeatures:
    return FrameFeatures(pixels.astype(np.float64), descriptors, np.zeros(len(pixels), int))


def test_the_initial_search_window_follows_each_keypoint_from_frame_to_frame():
    """Between the reference and a later frame a keypoint moves farther than the window; between consecutive frames
    it does not. Searched around where it was matched last, it is found; around where it started, it is not."""
    rng = np.random.default_rng(6)
    camera = PinholeCamera(500.0, 500.0, 320.0, 240.0, 640, 480)
    config = SparseVOConfig(init_window=0.1)  # 80 px on a 640x480 image
    start = np.c_[rng.uniform(20, 500, 300), rng.uniform(20, 460, 300)]
    descriptors = rng.integers(0, 256, (300, 32), dtype=np.uint8)
    ref = _features(start, descriptors)
    step = np.array([55.0, 0.0])  # per frame: inside the window; two frames: 110 px, outside it
    frame_1, frame_2 = _features(start + step, descriptors), _features(start + 2 * step, descriptors)
    followed = SparseVO(camera, config, seed=0)
    for frame in (frame_1, frame_2):
        qi, ti = followed._init_matches(0, ref, frame)
        assert len(qi) >= 0.95 * len(start) and np.array_equal(qi, ti)  # the same keypoint, found again
    jumped = SparseVO(camera, config, seed=0)  # straight to the second frame: searched around the start
    qi, _ = jumped._init_matches(0, ref, frame_2)
    assert len(qi) < 0.05 * len(start)
    assert len(SparseVO(camera, SparseVOConfig(init_window=0.0), seed=0)._init_matches(0, ref, frame_2)[0]) \
        >= 0.95 * len(start)  # brute force (0.6.0) has no window


def test_a_capped_flow_still_times_keyframes_by_the_whole_map(shared):
    """With 60 followed points out of a keyframe's few hundred, comparing the inliers with 80 % of the keyframe's
    points would make every frame a keyframe; counted for the whole map, the keyframes come as often as uncapped."""
    sequence = load_sequence(shared / KITTI).head(70)
    (capped, extracted_capped), (uncapped, _) = (_run(sequence, SparseVOConfig(flow_max_points=60)),
                                                 _run(sequence, SparseVOConfig(flow_max_points=0)))
    n_capped, n_uncapped = sum(r.is_keyframe for r in capped), sum(r.is_keyframe for r in uncapped)
    assert abs(n_capped - n_uncapped) <= 0.3 * n_uncapped, f"{n_capped} keyframes capped, {n_uncapped} uncapped"
    assert len(extracted_capped) < 0.6 * len(sequence)
    ape, length = ape_percent(capped, sequence)
    ape_uncapped, _ = ape_percent(uncapped, sequence)
    assert 100.0 * ape / length < 2.0 and ape < 1.5 * ape_uncapped, f"{ape:.3f} m capped, {ape_uncapped:.3f} m not"
