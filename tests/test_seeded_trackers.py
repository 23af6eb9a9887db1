"""--seed drives every random choice of the embedded trackers: two seeds differ, one seed repeats exactly."""
from __future__ import annotations

import numpy as np
import pytest

from runners.sequence_io import load_sequence
from runners.trackers.flow_vo import FlowVO, FlowVOConfig
from runners.trackers.seeded import find_essential, frame_rng
from runners.trackers.sparse_vo import SparseVO, SparseVOConfig
from runners.trackers.tracker_cli import run_tracker

TRACKERS = {"sparse_vo": (SparseVO, SparseVOConfig), "flow_vo": (FlowVO, FlowVOConfig)}


def _poses(tracker: str, sequence, seed: int) -> np.ndarray:
    cls, config = TRACKERS[tracker]
    records, _ = run_tracker(cls, config(), sequence, seed=seed)
    return np.array([r.pose_wc for r in records if r.pose_wc is not None])


@pytest.fixture(scope="module")
def tum_head(shared):
    return load_sequence(shared / "sequences" / "tum_fr1_xyz_head90").head(30)


@pytest.mark.parametrize("tracker", list(TRACKERS))
def test_two_seeds_give_different_trajectories_one_seed_the_same(tum_head, tracker):
    seed0, again, seed7 = (_poses(tracker, tum_head, s) for s in (0, 0, 7))
    assert len(seed0) > 10
    assert np.array_equal(seed0, again)
    assert seed0.shape != seed7.shape or not np.array_equal(seed0, seed7)


def test_seeded_ransac_keeps_every_correspondence_and_maps_the_mask_back():
    rng = np.random.default_rng(3)
    K = np.array([[500.0, 0, 320], [0, 500, 240], [0, 0, 1]])
    points = np.column_stack([rng.uniform(-2, 2, 200), rng.uniform(-1, 1, 200), rng.uniform(4, 8, 200)])
    ref = points[:, :2] / points[:, 2:] * 500 + [320, 240]
    moved = points - [0.3, 0.0, 0.1]
    cur = moved[:, :2] / moved[:, 2:] * 500 + [320, 240]
    cur[:20] += rng.uniform(20, 40, (20, 2))  # outliers, first in the callers' order
    masks = []
    for seed in (0, 1):
        E, mask = find_essential(frame_rng(seed, 5), ref, cur, K, 0.999, 1.0)
        assert E.shape == (3, 3) and mask.shape == (200, 1)
        assert mask[:20].sum() == 0 and mask[20:].mean() > 0.95  # the mask is in the callers' order
        masks.append(mask)
    E_again, _ = find_essential(frame_rng(0, 5), ref, cur, K, 0.999, 1.0)
    assert np.array_equal(E_again, find_essential(frame_rng(0, 5), ref, cur, K, 0.999, 1.0)[0])
