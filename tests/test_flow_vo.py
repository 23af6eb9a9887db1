"""Flow VO on the shared real sequences: a pose for every frame, bounded drift, MOTION_MODEL on garbage."""
from __future__ import annotations

import cv2
import numpy as np
import pytest
from test_sparse_vo import ape_percent

from runners.sequence_io import load_sequence
from runners.trackers import TrackingState
from runners.trackers.failure_inputs import FailureFrames, write_sequence_with_failure_tail
from runners.trackers.flow_vo import FlowVO, FlowVOConfig
from runners.trackers.tracker_cli import run_tracker

KITTI = "sequences/kitti_07_head160"
TUM = "sequences/tum_fr1_xyz_head90"


def test_kitti_prefix_pose_for_every_frame_with_bounded_drift(shared):
    cv2.setNumThreads(1)
    sequence = load_sequence(shared / KITTI).head(60)
    records, info = run_tracker(FlowVO, FlowVOConfig(), sequence, seed=0)
    assert [r.frame_index for r in records] == list(range(60))
    assert all(r.pose_wc is not None and np.all(np.isfinite(r.pose_wc)) for r in records)
    assert sum(r.state == TrackingState.OK for r in records) >= 50
    ape, length = ape_percent(records, sequence)
    assert length > 20.0
    assert 100.0 * ape / length < 5.0, f"APE {ape:.3f} m over {length:.1f} m"
    assert info["n_poses"] == 60


def test_tum_head_keeps_the_sequence_timestamps(shared):
    sequence = load_sequence(shared / TUM).head(30)
    records, _ = run_tracker(FlowVO, FlowVOConfig(), sequence, seed=0)
    assert [r.timestamp for r in records] == [float(t) for t in sequence.timestamps]
    assert all(r.pose_wc is not None for r in records)
    ape, length = ape_percent(records, sequence)
    assert np.isfinite(ape) and length > 0.05


@pytest.mark.parametrize("kind", [FailureFrames.NOISE, FailureFrames.BLACK])
def test_never_stops_on_garbage_frames(shared, tmp_path, kind):
    path = write_sequence_with_failure_tail(shared / KITTI, tmp_path / "seq", n_real=15, n_failure=6, kind=kind)
    records, _ = run_tracker(FlowVO, FlowVOConfig(), load_sequence(path), seed=0)
    assert len(records) == 21
    assert all(r.pose_wc is not None and np.all(np.isfinite(r.pose_wc)) for r in records)
    garbage = records[15:]
    assert all(r.state == TrackingState.MOTION_MODEL for r in garbage)
    assert all(r.state == TrackingState.OK for r in records[1:15])
    # the motion model keeps the camera moving: the silent drift the paper contrasts with failure
    last_real, last = records[14].pose_wc[:3, 3], records[-1].pose_wc[:3, 3]
    assert np.linalg.norm(last - last_real) > 0.0


def test_frozen_image_gives_motion_model_poses(shared):
    sequence = load_sequence(shared / KITTI)
    gray = sequence.read_frame(0)
    from runners.trackers.tracker_cli import camera_from_sequence
    tracker = FlowVO(camera_from_sequence(sequence), FlowVOConfig(), seed=0)
    for index in range(5):
        tracker.process(index, 0.1 * index, gray)
    records = tracker.records()
    assert all(r.pose_wc is not None for r in records)
    assert [r.state for r in records[1:]] == [TrackingState.MOTION_MODEL] * 4
    assert np.allclose(records[-1].pose_wc, np.eye(4))  # no motion measured, none invented
