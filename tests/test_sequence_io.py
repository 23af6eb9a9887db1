"""Tests for runners.sequence_io: layout detection, frames, depth, ground truth, writing, bad input."""
from __future__ import annotations

import shutil

import numpy as np
import pytest
from synthetic_sequence import write_synthetic_sequence

from runners.sequence_io import (
    SequenceError,
    SequenceLayout,
    load_sequence,
    read_image,
    write_sequence_layout,
)


def test_kitti_head_uses_only_rows_for_existing_frames(shared):
    seq = load_sequence(shared / "sequences" / "kitti_07_head160")
    assert seq.layout == SequenceLayout.KITTI and len(seq) == 160
    assert (seq.intrinsics.fx, seq.intrinsics.cx, seq.intrinsics.cy) == (707.0912, 601.8873, 183.1104)
    assert (seq.intrinsics.width, seq.intrinsics.height) == (1226, 370)
    assert seq.timestamps.dtype == np.float64 and len(seq.timestamps) == 160
    assert seq.timestamps[1] == pytest.approx(0.1038752)
    gray, rgb = seq.read_frame(0), seq.read_frame(0, "rgb")
    assert gray.shape == (370, 1226) and gray.dtype == np.uint8
    assert rgb.shape == (370, 1226, 3) and (rgb[..., 0] == gray).all() and (rgb[..., 2] == gray).all()
    gt = seq.groundtruth()
    assert gt.num_poses == 160
    np.testing.assert_allclose(gt.timestamps, seq.timestamps)
    assert np.linalg.norm(gt.positions_xyz[-1] - gt.positions_xyz[0]) > 10.0
    assert seq.read_depth(0) is None


def test_tum_depth_association_and_groundtruth(shared):
    seq = load_sequence(shared / "sequences" / "tum_fr1_xyz_head90")
    assert seq.layout == SequenceLayout.TUM and len(seq) == 90
    assert seq.intrinsics.fx == pytest.approx(517.306408) and seq.intrinsics.distortion[0] == pytest.approx(0.262383)
    # rgb 1305031102.175304 pairs with depth 1305031102.160407 (nearest), as in TUM's associations file.
    assert seq.depth_paths[0].name == "1305031102.160407.png"
    depth = seq.read_depth(0)
    assert depth.dtype == np.float32 and depth.shape == (480, 640)
    assert 0.3 < np.nanmedian(depth) < 5.0 and np.isnan(depth).any()
    gt = seq.groundtruth()
    assert gt.num_poses == 3000 and gt.timestamps[0] == pytest.approx(1305031098.6659)


@pytest.mark.parametrize("layout", list(SequenceLayout))
def test_synthetic_roundtrip_keeps_layout(tmp_path, layout):
    source = load_sequence(write_synthetic_sequence(tmp_path / "src", layout, n_frames=6,
                                                    with_depth=layout != SequenceLayout.KITTI))
    assert source.layout == layout and len(source) == 6
    frames = [255 - source.read_frame(i, "rgb") for i in range(len(source))]
    copy = load_sequence(write_sequence_layout(source, tmp_path / "out", frames))
    assert copy.layout == layout and len(copy) == 6
    assert copy.intrinsics == source.intrinsics
    np.testing.assert_allclose(copy.timestamps, source.timestamps, atol=1e-6)
    assert (copy.read_frame(4, "rgb") == frames[4]).all()
    assert copy.groundtruth().num_poses == source.groundtruth().num_poses
    if source.depth_paths is not None:
        np.testing.assert_array_equal(copy.read_depth(2), source.read_depth(2))


def test_head_of_sequence_copy(tmp_path):
    source = load_sequence(write_synthetic_sequence(tmp_path / "src", "kitti", n_frames=8))
    head = source.head(3)
    copy = load_sequence(write_sequence_layout(head, tmp_path / "out", head.iter_frames()))
    assert len(copy) == 3 and copy.groundtruth().num_poses == 3


def test_truncated_png_is_refused(tmp_path):
    root = write_synthetic_sequence(tmp_path / "seq", "kitti", n_frames=4)
    frame = root / "image_0" / "000002.png"
    data = frame.read_bytes()
    frame.write_bytes(data[: len(data) // 2])
    seq = load_sequence(root)
    with pytest.raises(SequenceError, match=r"000002\.png.*truncated"):
        seq.read_frame(2)
    frame.write_bytes(b"")
    with pytest.raises(SequenceError, match=r"000002\.png.*empty"):
        seq.read_frame(2)


def test_missing_frame_and_garbage_are_refused(tmp_path):
    root = write_synthetic_sequence(tmp_path / "seq", "tum", n_frames=4)
    seq = load_sequence(root)
    seq.frame_paths[1].unlink()
    with pytest.raises(SequenceError, match="missing"):
        seq.read_frame(1)
    bad = tmp_path / "bad.png"
    bad.write_bytes(b"not an image at all")
    with pytest.raises(SequenceError, match="bad.png"):
        read_image(bad)


def test_kitti_with_too_few_timestamps_or_bad_calib(tmp_path):
    root = write_synthetic_sequence(tmp_path / "seq", "kitti", n_frames=4)
    (root / "times.txt").write_text("0.0\n0.1\n")
    with pytest.raises(SequenceError, match="times.txt.*2 timestamps, but frame 000003.png"):
        load_sequence(root)
    root2 = write_synthetic_sequence(tmp_path / "seq2", "kitti", n_frames=2)
    (root2 / "calib.txt").write_text("P1: 1 2 3\n")
    with pytest.raises(SequenceError, match="calib.txt"):
        load_sequence(root2)


def test_unknown_folder_is_refused(tmp_path):
    with pytest.raises(SequenceError, match="not a known sequence layout"):
        load_sequence(tmp_path)
    with pytest.raises(SequenceError, match="does not exist"):
        load_sequence(tmp_path / "nope")


def test_tum_copy_of_shared_head(shared, tmp_path):
    source = load_sequence(shared / "sequences" / "tum_fr1_xyz_head90").head(3)
    copy = load_sequence(write_sequence_layout(source, tmp_path / "tum", source.iter_frames("rgb")))
    assert copy.layout == SequenceLayout.TUM and len(copy) == 3
    assert copy.intrinsics == source.intrinsics
    np.testing.assert_array_equal(copy.read_depth(1), source.read_depth(1))
    shutil.rmtree(tmp_path / "tum")


def test_kitti_frame_gap_keeps_each_frame_time_and_pose(shared, tmp_path):
    """A frame missing from image_0 must not shift the timestamps or poses of the frames after it."""
    import shutil

    from runners.sequence_io import load_sequence

    src = shared / "sequences" / "kitti_07_head160"
    dst = tmp_path / "kitti_gap"
    (dst / "image_0").mkdir(parents=True)
    for name in ("times.txt", "calib.txt"):
        shutil.copy(src / name, dst / name)
    shutil.copytree(src / "poses", dst / "poses")
    for i in (0, 1, 3, 4):
        shutil.copy(src / "image_0" / f"{i:06d}.png", dst / "image_0" / f"{i:06d}.png")
    full = load_sequence(src)
    gap = load_sequence(dst)
    assert list(gap.timestamps) == [full.timestamps[i] for i in (0, 1, 3, 4)]
    gt_full, gt_gap = full.groundtruth(), gap.groundtruth()
    assert (gt_gap.positions_xyz[2] == gt_full.positions_xyz[3]).all()
