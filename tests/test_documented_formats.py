"""Every sequence format as the README documents it, written from the shared heads, then tracked and evaluated.

Each layout (VSLAM-LAB, VSLAM-LAB old, raw KITTI, raw TUM) with and without depth and ground truth, and both
calibration forms (VSLAM-LAB YAML, OpenCV ``%YAML:1.0``) with each optional field present and absent. Each folder
is run by the real runner (``runners.adapters.runner.run_tracker``, flow_vo on its frames) and, where it has
ground truth, evaluated by ``analysis.live.live_records.load_live_runs``: a documented format is never refused,
never a SETUP_ERROR, and always yields an evaluated run.
"""
from __future__ import annotations

import shutil
from pathlib import Path

import numpy as np
import pytest
from strict_inputs_helpers import KITTI, README_VSLAMLAB_YAML, TUM, kitti_copy, opencv_yaml, tum_copy

from runners.adapters.base import TrackerSpec
from runners.adapters.runner import RunLimits, run_tracker
from runners.preflight import open_sequence
from runners.run_paths import RunKey
from runners.sequence_io import SequenceLayout, load_sequence
from runners.vocabulary import RunnerStatus

N_FRAMES = 12
VSLAMLAB_MINIMAL = """cameras:
  - {cam_name: rgb_0, focal_length: [517.306408, 516.469215], principal_point: [318.643040, 255.313989]}
"""
CALIBRATIONS = {
    "vslamlab_full": README_VSLAMLAB_YAML,
    "vslamlab_minimal": VSLAMLAB_MINIMAL,
    "opencv_full": opencv_yaml(k1=0.262383, k2=-0.953104, p1=-0.005358, p2=0.002628, k3=1.163314, width=640,
                               height=480),
    "opencv_k1_k2": opencv_yaml(k1=0.262383, k2=-0.953104),
    "opencv_minimal": opencv_yaml(),
}


def _tum_source(shared: Path):
    return load_sequence(shared / "sequences" / TUM).head(N_FRAMES)


def _groundtruth_csv(source, path: Path) -> None:
    rows = np.loadtxt(source.groundtruth_path, comments="#")
    lines = ["ts (ns),tx (m),ty (m),tz (m),qx,qy,qz,qw"]
    lines += [",".join([str(int(round(r[0] * 1e9)))] + [repr(float(v)) for v in r[1:]]) for r in rows]
    path.write_text("\n".join(lines) + "\n")


def vslamlab(shared: Path, root: Path, calibration: str, depth: bool, groundtruth: bool) -> Path:
    """rgb_0/ + rgb.csv + calibration.yaml (+ depth_0/ and its columns, + groundtruth.csv)."""
    source = _tum_source(shared)
    (root / "rgb_0").mkdir(parents=True)
    header = "ts_rgb_0 (ns),path_rgb_0" + (",ts_depth_0 (ns),path_depth_0" if depth else "")
    lines = [header]
    for index, (frame, stamp) in enumerate(zip(source.frame_paths, source.timestamps)):
        ns = int(round(stamp * 1e9))
        shutil.copyfile(frame, root / "rgb_0" / f"{index:06d}.png")
        row = f"{ns},rgb_0/{index:06d}.png"
        if depth:
            (root / "depth_0").mkdir(exist_ok=True)
            shutil.copyfile(source.depth_paths[index], root / "depth_0" / f"{index:06d}.png")
            row += f",{ns},depth_0/{index:06d}.png"
        lines.append(row)
    (root / "rgb.csv").write_text("\n".join(lines) + "\n")
    (root / "calibration.yaml").write_text(calibration)
    if groundtruth:
        _groundtruth_csv(source, root / "groundtruth.csv")
    return root


def vslamlab_old(shared: Path, root: Path, calibration: str, depth: bool, groundtruth: bool) -> Path:
    """rgb/ + rgb.txt + calibration.yaml (+ depth.txt, + groundtruth.txt)."""
    tum_copy(shared, root, N_FRAMES)
    shutil.rmtree(root / "intrinsics_from_ORB_SLAM2")
    (root / "calibration.yaml").write_text(calibration)
    _drop(root, depth, groundtruth)
    return root


def raw_tum(shared: Path, root: Path, camera: str, depth: bool, groundtruth: bool) -> Path:
    """rgb/ + rgb.txt (+ depth.txt, groundtruth.txt); the camera from intrinsics*/*.yaml or the folder name."""
    tum_copy(shared, root, N_FRAMES)
    if camera == "folder name":
        shutil.rmtree(root / "intrinsics_from_ORB_SLAM2")
    _drop(root, depth, groundtruth)
    return root


def raw_kitti(shared: Path, root: Path, groundtruth: bool) -> Path:
    """image_0/ + times.txt + calib.txt (+ poses/NN.txt)."""
    kitti_copy(shared, root, N_FRAMES)
    if not groundtruth:
        shutil.rmtree(root / "poses")
    return root


def _drop(root: Path, depth: bool, groundtruth: bool) -> None:
    if not depth:
        (root / "depth.txt").unlink()
        shutil.rmtree(root / "depth")
    if not groundtruth:
        (root / "groundtruth.txt").unlink()


CASES = {
    **{f"vslamlab-{name}-depth{d}-gt{g}": (vslamlab, (CALIBRATIONS[name], d, g), SequenceLayout.VSLAMLAB)
       for name in CALIBRATIONS for d, g in ((True, True), (False, False))},
    "vslamlab-vslamlab_full-depthFalse-gtTrue": (vslamlab, (README_VSLAMLAB_YAML, False, True), SequenceLayout.VSLAMLAB),
    **{f"old-{name}-depth{d}-gt{g}": (vslamlab_old, (CALIBRATIONS[name], d, g), SequenceLayout.VSLAMLAB_OLD)
       for name in CALIBRATIONS for d, g in ((True, True), (False, False))},
    **{f"tum-{camera}-depth{d}-gt{g}": (raw_tum, (camera, d, g), SequenceLayout.TUM)
       for camera in ("intrinsics file", "folder name") for d, g in ((True, True), (False, True), (False, False))},
    **{f"kitti-gt{g}": (raw_kitti, (g,), SequenceLayout.KITTI) for g in (True, False)},
}


@pytest.mark.parametrize("case", list(CASES))
def test_a_documented_format_is_tracked_and_evaluated(shared, tmp_path, case):
    from analysis.live.live_records import ground_truth_of, load_live_runs

    build, arguments, layout = CASES[case]
    name = "rgbd_dataset_freiburg1_xyz" if build is not raw_kitti else KITTI  # a name the TUM camera rule knows
    root = build(shared, tmp_path / name, *arguments)
    sequence = open_sequence(root)
    assert sequence.layout == layout.value and len(sequence) == N_FRAMES
    has_depth = sequence.depth_paths is not None
    assert has_depth == ("depthTrue" in case), case
    if has_depth:
        assert np.isfinite(sequence.read_depth(0)).any()
    key = RunKey("seq", "none", 0, "flow_vo", 0)
    record = run_tracker(root, TrackerSpec("flow_vo", "embedded", {"threads": 1}), key, tmp_path / "runs",
                         limits=RunLimits(timeout_s=300))  # a fresh interpreter: a fork of the test process
    # would copy the locks of whatever threads earlier tests left running in it (tqdm's monitor, pools) and hang
    assert record.status is RunnerStatus.OK, record.message
    if sequence.groundtruth_path is None:
        assert "gtFalse" in case
        with pytest.raises(FileNotFoundError, match="no ground truth"):
            ground_truth_of("seq", root)
        return
    table = load_live_runs(tmp_path / "runs", {"seq": ground_truth_of("seq", root)}, workers=1, cache=False,
                           progress=False)
    assert table["status"].tolist() == ["OK"], table[["status", "status_message"]].to_dict("records")
    assert np.isfinite(table["ape_rmse"].iloc[0])
