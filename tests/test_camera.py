"""The camera is the sequence's own: read from its calibration or an unambiguous dataset identity, else refused."""
from __future__ import annotations

import shutil

import pytest
from synthetic_sequence import write_synthetic_sequence

from runners.adapters.staging import input_digest
from runners.corruptions.generate import generate_variant, variant_dir
from runners.sequence_io import (
    TUM_CAMERA_DEFAULTS,
    SequenceError,
    SequenceLayout,
    copy_sequence,
    load_sequence,
)
from runners.tum_camera import tum_camera_of

# TUM RGB-D official intrinsics (fx, fy, cx, cy) and distortion per camera (cvg.cit.tum.de file formats page);
# freiburg3 images are already undistorted.
TUM_OFFICIAL = {
    "freiburg1": ((517.306408, 516.469215, 318.643040, 255.313989),
                  (0.262383, -0.953104, -0.005358, 0.002628, 1.163314)),
    "freiburg2": ((520.908620, 521.007327, 325.141443, 249.701764),
                  (0.231222, -0.784899, -0.003257, -0.000105, 0.917205)),
    "freiburg3": ((535.4, 539.2, 320.1, 247.6), ()),
}


def raw_tum(tmp_path, name: str, *, with_depth: bool = False):
    """A raw TUM RGB-D folder (rgb/ + rgb.txt + groundtruth.txt) named ``name``, no intrinsics file; its frames
    are the TUM cameras' 640x480 (their official principal points lie inside only such frames)."""
    root = write_synthetic_sequence(tmp_path / name, SequenceLayout.TUM, n_frames=4, with_depth=with_depth,
                                    width=640, height=480)
    shutil.rmtree(root / "intrinsics")
    return root


def pinhole(intrinsics):
    return (intrinsics.fx, intrinsics.fy, intrinsics.cx, intrinsics.cy)


@pytest.mark.parametrize("name, camera", [
    ("rgbd_dataset_freiburg1_xyz", "freiburg1"),
    ("rgbd_dataset_freiburg2_desk", "freiburg2"),
    ("rgbd_dataset_freiburg3_long_office_household", "freiburg3"),
    ("tum_fr2_pioneer_head40", "freiburg2"),
])
def test_official_tum_folder_names_give_their_own_camera(tmp_path, name, camera):
    sequence = load_sequence(raw_tum(tmp_path, name))
    assert sequence.layout == SequenceLayout.TUM
    assert pinhole(sequence.intrinsics) == pytest.approx(TUM_OFFICIAL[camera][0])
    assert sequence.intrinsics.distortion == pytest.approx(TUM_OFFICIAL[camera][1])
    assert camera in sequence.camera_source


def test_constants_are_the_official_ones():
    for camera, (pin, dist) in TUM_OFFICIAL.items():
        fx, fy, cx, cy, *rest = TUM_CAMERA_DEFAULTS[camera]
        assert (fx, fy, cx, cy) == pytest.approx(pin) and tuple(v for v in rest if v) == pytest.approx(dist)


@pytest.mark.parametrize("name", ["my_sequence", "repeat=0", "fr1_vs_fr2_mix", "freiburg12"])
def test_unknown_or_ambiguous_camera_is_refused_with_what_to_add(tmp_path, name):
    assert tum_camera_of(name) is None
    with pytest.raises(SequenceError, match="calibration.yaml"):
        load_sequence(raw_tum(tmp_path, name))


def test_old_layout_without_calibration_is_refused_not_given_tum_defaults(tmp_path):
    """rgb/ + rgb.txt + groundtruth.txt with no calibration.yaml: the run stops, naming the file to add."""
    root = write_synthetic_sequence(tmp_path / "office_walk", SequenceLayout.VSLAMLAB_OLD, n_frames=4)
    (root / "calibration.yaml").unlink()
    with pytest.raises(SequenceError, match=r"office_walk: no camera calibration\. Add calibration\.yaml"):
        load_sequence(root)


def test_shared_tum_head_reads_its_orb_slam2_intrinsics_file(shared):
    sequence = load_sequence(shared / "sequences" / "tum_fr1_xyz_head90")
    assert sequence.camera_source == "intrinsics_from_ORB_SLAM2/Monocular_TUM1.yaml"
    assert pinhole(sequence.intrinsics) == pytest.approx(TUM_OFFICIAL["freiburg1"][0])
    assert sequence.intrinsics.distortion == pytest.approx(TUM_OFFICIAL["freiburg1"][1])


@pytest.mark.parametrize("name", ["rgbd_dataset_freiburg2_desk", "rgbd_dataset_freiburg3_long_office_household"])
def test_corrupted_copy_of_a_raw_tum_folder_keeps_its_camera(tmp_path, name):
    """The copy's folder (``.../repeat=0``) names no camera: generation writes the calibration into it."""
    source = load_sequence(raw_tum(tmp_path, name))
    out = variant_dir(tmp_path / "variants", name, "image_space", "gaussian_noise", 1)
    generate_variant(source, "gaussian_noise", 1, out, progress=False)
    copy = load_sequence(out)
    assert out.name == "repeat=0" and copy.layout == SequenceLayout.TUM
    assert copy.intrinsics == source.intrinsics
    assert copy.camera_source == "intrinsics/Monocular_camera.yaml"
    plain = load_sequence(copy_sequence(source, tmp_path / "plain_copy"))
    assert plain.intrinsics == source.intrinsics


@pytest.mark.parametrize("layout, source_file", [(SequenceLayout.VSLAMLAB, "calibration.yaml"),
                                                 (SequenceLayout.VSLAMLAB_OLD, "calibration.yaml"),
                                                 (SequenceLayout.KITTI, "calib.txt (P0)"),
                                                 (SequenceLayout.TUM, "intrinsics/Monocular_synthetic.yaml")])
def test_every_layout_reads_its_calibration_and_copies_carry_it(tmp_path, layout, source_file):
    source = load_sequence(write_synthetic_sequence(tmp_path / "seq", layout, n_frames=4))
    assert source.camera_source == source_file
    assert pinhole(source.intrinsics) == pytest.approx((0.8 * 96, 0.8 * 96, 48.0, 32.0))
    out = variant_dir(tmp_path / "variants", "seq", "image_space", "contrast", 2)
    generate_variant(source, "contrast", 2, out, progress=False)
    copy = load_sequence(out)
    assert copy.intrinsics == source.intrinsics and copy.layout == source.layout


def test_run_inputs_and_tracker_info_record_intrinsics_layout_and_source(tmp_path):
    from runners.trackers.flow_vo import FlowVO, FlowVOConfig
    from runners.trackers.tracker_cli import run_tracker

    sequence = load_sequence(raw_tum(tmp_path, "rgbd_dataset_freiburg3_walking_xyz"))
    digest = input_digest(sequence)
    assert digest["layout"] == "tum" and digest["intrinsics"]["fx"] == pytest.approx(535.4)
    assert "freiburg3" in digest["camera_source"]
    _, info = run_tracker(FlowVO, FlowVOConfig(), sequence)
    assert info["layout"] == "tum" and info["intrinsics"]["fy"] == pytest.approx(539.2)
    assert tuple(info["intrinsics"]["distortion"]) == () and "freiburg3" in info["camera_source"]
