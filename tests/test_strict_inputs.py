"""Issue 23: bad input refused by the one loader and preflight, named (file, line or field, what is accepted).

Each test rebuilds one of the issue's cases from the shared heads (a few frames copied into tmp_path) and
fails on the code before the issue (silently dropped rows, raw tracebacks, CRASH/EMPTY/UNASSOCIABLE runs).
"""
from __future__ import annotations

import shutil

import cv2
import numpy as np
import pytest
from strict_inputs_helpers import (
    KITTI,
    README_VSLAMLAB_YAML,
    as_jpeg,
    damage_jpeg,
    kitti_copy,
    old_layout,
    opencv_yaml,
    rewrite_rgb_txt,
    rgb_txt_rows,
    tum_copy,
    vslamlab_layout,
)

from runners.adapters.base import TrackerSpec
from runners.adapters.runner import RunLimits, run_tracker
from runners.errors import SequenceError
from runners.preflight import PreflightError, open_sequence
from runners.run_paths import RunKey
from runners.sequence_io import load_sequence
from runners.vocabulary import RunnerStatus

FLOW = TrackerSpec("flow_vo", "embedded", {"threads": 1, "max_frames": 6})


def _run(root, tmp_path, spec=FLOW):
    return run_tracker(root, spec, RunKey("seq", "none", 0, spec.name, 0), tmp_path / "runs",
                       limits=RunLimits(timeout_s=300))


# ----------------------------------------------------------------------------------------------- case 3
def test_readme_opencv_form_with_only_k1_k2_tracks_ok(shared, tmp_path):
    """The README's ``%YAML:1.0`` form with only Camera.k1, k2: four coefficients (p1 = p2 = 0), tracked OK."""
    root = old_layout(shared, tmp_path / "seq", opencv_yaml(k1=0.262383, k2=-0.953104))
    sequence = load_sequence(root)
    assert sequence.intrinsics.distortion == pytest.approx((0.262383, -0.953104, 0.0, 0.0))
    record = _run(root, tmp_path)
    assert record.status is RunnerStatus.OK, record.message


@pytest.mark.parametrize("calibration, named", [
    (README_VSLAMLAB_YAML.replace("[0.262, -0.953, -0.005, 0.003, 1.163]", str([0.01] * 15)), "distortion"),
    (README_VSLAMLAB_YAML.replace("[318.6, 255.3]", "[5000, -3000]"), "cx"),
])
def test_impossible_camera_is_a_setup_error_not_a_failure(shared, tmp_path, calibration, named):
    root = vslamlab_layout(shared, tmp_path / "seq", calibration)
    with pytest.raises(SequenceError, match=named):
        load_sequence(root)
    record = _run(root, tmp_path)
    assert record.status is RunnerStatus.SETUP_ERROR and "calibration.yaml" in record.message, record.message


def test_a_two_frame_sequence_is_a_setup_error_not_unassociable(shared, tmp_path):
    root = tum_copy(shared, tmp_path / "seq", n_frames=2)
    with pytest.raises(PreflightError, match="at least 3"):
        open_sequence(root)
    record = _run(root, tmp_path)
    assert record.status is RunnerStatus.SETUP_ERROR and "2 frame(s)" in record.message


# ----------------------------------------------------------------------------------------------- case 4
def test_a_timestamp_typo_is_refused_naming_its_line(shared, tmp_path):
    root = tum_copy(shared, tmp_path / "seq")
    rows = rgb_txt_rows(root)
    stamp, name = rows[3].split()
    rows[3] = f"{stamp}l {name}"
    rewrite_rgb_txt(root, rows)
    with pytest.raises(SequenceError, match=r"rgb\.txt: line 6: .* is not a number"):
        load_sequence(root)


def test_a_byte_order_mark_keeps_the_first_frame(shared, tmp_path):
    root = tum_copy(shared, tmp_path / "seq")
    rows = rgb_txt_rows(root)
    (root / "rgb.txt").write_bytes(b"\xef\xbb\xbf" + ("\n".join(rows) + "\n").encode())
    assert len(load_sequence(root)) == len(rows)


def test_a_bad_kitti_time_row_is_refused_not_shifted(shared, tmp_path):
    root = kitti_copy(shared, tmp_path / "seq")
    lines = (root / "times.txt").read_text().splitlines()
    lines[2] = "0.2078941e"
    (root / "times.txt").write_text("\n".join(lines) + "\n")
    with pytest.raises(SequenceError, match=r"times\.txt: line 3"):
        load_sequence(root)


# ----------------------------------------------------------------------------------------------- case 5
def test_a_damaged_jpeg_with_its_end_marker_is_refused(shared, tmp_path):
    root = as_jpeg(tum_copy(shared, tmp_path / "seq", n_frames=4))
    assert open_sequence(root) is not None  # the clean JPEG copy passes
    culprit = damage_jpeg(load_sequence(root).frame_paths[2])
    with pytest.raises(PreflightError, match=rf"{culprit.name}: damaged JPEG.*flat fill"):
        open_sequence(root)
    record = _run(root, tmp_path, TrackerSpec("flow_vo", "embedded", {"threads": 1}))
    assert record.status is RunnerStatus.SETUP_ERROR and culprit.name in record.message


# ----------------------------------------------------------------------------------------------- case 8
def test_a_stray_yaml_at_a_tum_root_is_never_the_camera(shared, tmp_path):
    root = tum_copy(shared, tmp_path / "rgbd_dataset_freiburg3_mine")
    shutil.rmtree(root / "intrinsics_from_ORB_SLAM2")
    shutil.copyfile(shared / "sequences" / KITTI / "ORB_SLAM2_KITTI04-12.yaml", root / "ORB_SLAM2_KITTI04-12.yaml")
    sequence = load_sequence(root)
    assert sequence.intrinsics.fx == pytest.approx(535.4) and "freiburg3" in sequence.camera_source


# ----------------------------------------------------------------------------------------------- case 9
def _unsorted(root):
    rows = rgb_txt_rows(root)
    rows[2], rows[3] = rows[3], rows[2]
    rewrite_rgb_txt(root, rows)
    return "rgb.txt: line"


def _duplicated(root):
    rows = rgb_txt_rows(root)
    rows[3] = rows[2].split()[0] + " " + rows[3].split()[1]
    rewrite_rgb_txt(root, rows)
    return "repeats"


def _nan_time(root):
    rows = rgb_txt_rows(root)
    rows[3] = "nan " + rows[3].split()[1]
    rewrite_rgb_txt(root, rows)
    return "not finite"


def _camera(fx):
    def apply(root):
        shutil.rmtree(root / "intrinsics_from_ORB_SLAM2")
        (root / "intrinsics").mkdir()
        (root / "intrinsics" / "Monocular.yaml").write_text(opencv_yaml(fx=fx))
        return "fx is"
    return apply


def _frame(change):
    def apply(root):
        path = load_sequence(root).frame_paths[3]
        change(path)
        return path.name
    return apply


def _truncate(path):
    path.write_bytes(path.read_bytes()[:500])


def _resize(path):
    cv2.imwrite(str(path), cv2.resize(cv2.imread(str(path)), (320, 240)))


CLI_BREAKS = {"unsorted": _unsorted, "duplicated": _duplicated, "nan time": _nan_time, "fx = 0": _camera(0.0),
              "fx < 0": _camera(-517.3), "missing frame": _frame(lambda p: p.unlink()),
              "empty frame": _frame(lambda p: p.write_bytes(b"")), "resized frame": _frame(_resize),
              "truncated frame": _frame(_truncate)}


@pytest.mark.parametrize("problem", list(CLI_BREAKS))
def test_tracker_cli_refuses_what_the_sweep_refuses_before_any_work(shared, tmp_path, capsys, problem):
    from runners.trackers.flow_vo import main

    root = tum_copy(shared, tmp_path / "seq")
    named = CLI_BREAKS[problem](root)
    assert main(["--sequence", str(root), "--out", str(tmp_path / "out"), "--threads", "1"]) == 2
    err = capsys.readouterr().err
    assert named in err and "crashed" not in err and "Traceback" not in err, err
    assert not (tmp_path / "out" / "trajectory.tum").exists()


def test_orbslam3_cli_refuses_a_zero_focal_length(shared, tmp_path, capsys):
    from runners.trackers.orbslam3 import main

    root = tum_copy(shared, tmp_path / "seq")
    _camera(0.0)(root)
    assert main(["--sequence", str(root), "--out", str(tmp_path / "out")]) == 2
    assert "fx is 0.0" in capsys.readouterr().err


# ---------------------------------------------------------------------------------------------- case 10
def test_tracker_cli_refuses_an_unwritable_out_before_tracking(shared, tmp_path, capsys):
    from runners.trackers.flow_vo import main

    root = tum_copy(shared, tmp_path / "seq")
    blocker = tmp_path / "a_file"
    blocker.write_text("not a folder")
    assert main(["--sequence", str(root), "--out", str(blocker / "out"), "--threads", "1"]) == 2
    err = capsys.readouterr().err
    assert "--out" in err and str(blocker / "out") in err and "crashed" not in err, err


# ---------------------------------------------------------------------------------------------- case 11
def test_a_zero_ground_truth_quaternion_is_refused(shared, tmp_path):
    root = tum_copy(shared, tmp_path / "seq")
    lines = (root / "groundtruth.txt").read_text().splitlines()
    index = next(i for i, line in enumerate(lines) if line and not line.startswith("#"))
    lines[index + 5] = " ".join(lines[index + 5].split()[:4] + ["0", "0", "0", "0"])
    (root / "groundtruth.txt").write_text("\n".join(lines) + "\n")
    with pytest.raises(SequenceError, match=r"groundtruth\.txt: pose 6 .*quaternion norm 0"):
        load_sequence(root).groundtruth()


@pytest.mark.parametrize("calibration, named", [
    ("cameras: [5]\n", "cameras: \\[5\\]"),
    ("- {cam_name: rgb_0}\n", "top level list"),
    (README_VSLAMLAB_YAML.replace("cameras:\n  - {", "cameras:\n  rgb_0: {").replace("\n     ", " "), "cameras: {"),
    (README_VSLAMLAB_YAML.replace("image_dimension: [640, 480]", "image_dimension: 640x480"), "image_dimension"),
])
def test_malformed_vslamlab_calibration_is_named(shared, tmp_path, calibration, named):
    root = vslamlab_layout(shared, tmp_path / "seq", calibration)
    with pytest.raises(SequenceError, match=rf"calibration\.yaml: .*{named}.*accepted"):
        load_sequence(root)


def test_a_bad_calib_txt_number_is_named(shared, tmp_path):
    root = kitti_copy(shared, tmp_path / "seq")
    text = (root / "calib.txt").read_text().splitlines()
    text[0] = text[0].replace("0.000000000000e+00", "zero", 1)
    (root / "calib.txt").write_text("\n".join(text) + "\n")
    with pytest.raises(SequenceError, match=r"calib\.txt: line 1: 'zero' is not a finite number"):
        load_sequence(root)
    record = _run(root, tmp_path)
    assert record.status is RunnerStatus.SETUP_ERROR and "calib.txt" in record.message


def test_a_frame_name_with_a_space_is_read(shared, tmp_path):
    root = tum_copy(shared, tmp_path / "seq")
    rows = rgb_txt_rows(root)
    stamp, name = rows[0].split()
    (root / name).rename(root / "rgb" / "first frame.png")
    rows[0] = f"{stamp} rgb/first frame.png"
    rewrite_rgb_txt(root, rows)
    assert open_sequence(root).frame_paths[0].name == "first frame.png"


def test_absolute_frame_paths_are_refused_naming_the_line(shared, tmp_path):
    root = tum_copy(shared, tmp_path / "seq")
    rows = [f"{row.split()[0]} {root / row.split()[1]}" for row in rgb_txt_rows(root)]
    rewrite_rgb_txt(root, rows)
    with pytest.raises(SequenceError, match=r"rgb\.txt: line 3: frame path .*relative"):
        load_sequence(root)


def test_readme_vslamlab_example_in_the_old_layout_reads_its_depth_factor(shared, tmp_path):
    """The known one: the README's VSLAM-LAB example (with depth_factor) as an old-layout calibration.yaml."""
    sequence = load_sequence(old_layout(shared, tmp_path / "seq", README_VSLAMLAB_YAML))
    assert sequence.depth_scale == 5000.0 and sequence.intrinsics.fx == pytest.approx(517.3)
    assert len(sequence.intrinsics.distortion) == 5


def test_opencv_form_is_read_by_filestorage_and_its_strings_refused(shared, tmp_path):
    root = old_layout(shared, tmp_path / "seq", opencv_yaml(fx="abc"))
    with pytest.raises(SequenceError, match=r"Camera\.fx is 'abc' \(a string\); accepted: a number"):
        load_sequence(root)
    good = old_layout(shared, tmp_path / "good", opencv_yaml(k1=0.1, k2=0.01, p1=0.0, p2=0.0, k3=0.001, width=640,
                                                            height=480))
    assert load_sequence(good).intrinsics.distortion == pytest.approx((0.1, 0.01, 0.0, 0.0, 0.001))
    assert np.isfinite(load_sequence(good).intrinsics.matrix()).all()


def test_a_gray_first_frame_does_not_make_every_corrupted_copy_gray(shared, tmp_path):
    from runners.corruptions.generate import generate_variant

    root = tum_copy(shared, tmp_path / "seq", n_frames=4)
    first = load_sequence(root).frame_paths[0]
    cv2.imwrite(str(first), cv2.imread(str(first), cv2.IMREAD_GRAYSCALE))
    out = generate_variant(load_sequence(root), "contrast", 1, tmp_path / "contrast", progress=False).out_dir
    copy = load_sequence(out)
    frame = cv2.imread(str(copy.frame_paths[1]), cv2.IMREAD_UNCHANGED)
    assert frame.ndim == 3 and np.abs(frame[..., 0].astype(int) - frame[..., 2]).mean() > 1  # colour stays colour


def test_generation_refuses_more_frames_than_the_sequence_has(shared, tmp_path, capsys):
    from runners.corruptions.generate_cli import main

    root = tum_copy(shared, tmp_path / "seq", n_frames=10)
    assert main([str(root), str(tmp_path / "out"), "--families", "gaussian_noise", "--severities", "1",
                 "--n-frames", "50", "--quiet"]) == 2
    assert "at most the sequence's 10 frames" in capsys.readouterr().err
    assert not (tmp_path / "out" / "frames=50").exists()


def test_generation_refuses_the_bad_input_the_trackers_refuse(shared, tmp_path, capsys):
    from runners.corruptions.generate_cli import main

    root = tum_copy(shared, tmp_path / "seq")
    _nan_time(root)
    assert main([str(root), str(tmp_path / "out"), "--families", "gaussian_noise", "--severities", "1",
                 "--quiet"]) == 2
    assert "rgb.txt: line" in capsys.readouterr().err and not (tmp_path / "out").exists()
