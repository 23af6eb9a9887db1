"""Bad input is not a tracker failure: the full frame check gives SETUP_ERROR; a diverged tracker's CRASH stays CRASH."""
from __future__ import annotations

import cv2
import numpy as np
import pandas as pd
import pytest
from synthetic_sequence import write_synthetic_sequence
from test_live_records import SEQ, _commit, _similar_copy

from runners.adapters.base import TrackerSpec
from runners.adapters.runner import RunLimits, run_tracker
from runners.atomic_io import atomic_write_text
from runners.preflight import preflight
from runners.run_paths import RunKey
from runners.sequence_io import SequenceError, SequenceLayout, load_sequence
from runners.vocabulary import RunnerStatus


def _sequence(tmp_path, name="seq"):
    return write_synthetic_sequence(tmp_path / name, SequenceLayout.VSLAMLAB, n_frames=6, width=96, height=64)


def truncate(root, index=3):
    frame = load_sequence(root).frame_paths[index]
    frame.write_bytes(frame.read_bytes()[: len(frame.read_bytes()) // 2])
    return frame


def resize(root, index=2):
    frame = load_sequence(root).frame_paths[index]
    image = cv2.imread(str(frame), cv2.IMREAD_UNCHANGED)
    cv2.imwrite(str(frame), cv2.resize(image, (80, 60)))
    return frame


def unreadable(root, index=4):
    frame = load_sequence(root).frame_paths[index]
    data = bytearray(frame.read_bytes())
    data[40:80] = b"\x00" * 40  # keeps the signature and IEND, breaks the image data
    frame.write_bytes(bytes(data))
    return frame


def nan_focal(root):
    calibration = root / "calibration.yaml"
    text = calibration.read_text()
    import re

    atomic_write_text(calibration, re.sub(r"focal_length: \[[^,]+,", "focal_length: [.nan,", text))
    assert ".nan" in calibration.read_text()
    return calibration


BREAKS = {"truncated frame": truncate, "different-size frame": resize, "undecodable frame": unreadable,
          "NaN intrinsics": nan_focal}


@pytest.mark.parametrize("problem", list(BREAKS))
def test_bad_input_is_a_setup_error_not_a_tracker_failure(tmp_path, problem):
    root = _sequence(tmp_path)
    culprit = BREAKS[problem](root)
    with pytest.raises(SequenceError, match=str(culprit.name)):  # a PreflightError, or the loader's own refusal
        preflight(load_sequence(root))
    record = run_tracker(root, TrackerSpec("flow_vo", "embedded", {"threads": 1}), RunKey("seq", "none", 0, "flow_vo", 0),
                         tmp_path / "runs", limits=RunLimits(timeout_s=120))
    assert record.status is RunnerStatus.SETUP_ERROR, (record.status, record.message)
    assert culprit.name in record.message and not record.status.tracker_ran


def test_good_input_passes_and_runs(tmp_path):
    root = _sequence(tmp_path)
    assert preflight(load_sequence(root)) is not None
    record = run_tracker(root, TrackerSpec("flow_vo", "embedded", {"threads": 1}), RunKey("seq", "none", 0, "flow_vo", 0),
                         tmp_path / "runs", limits=RunLimits(timeout_s=120))
    assert record.status is RunnerStatus.OK, record.message
    import json

    from runners.run_paths import run_dir

    recorded = json.loads((run_dir(tmp_path / "runs", RunKey("seq", "none", 0, "flow_vo", 0)) / "run.json").read_text())
    assert recorded["inputs"]["layout"] == "vslamlab" and recorded["inputs"]["camera_source"] == "calibration.yaml"
    assert recorded["inputs"]["intrinsics"]["fx"] == pytest.approx(0.8 * 96)


@pytest.mark.parametrize("bad_line", ["nan 0 0 0 0 0 0 1", "0.5 1 2 3 0 0 0"])
def test_a_diverged_trackers_crash_stays_a_crash(tmp_path, bad_line):
    """A NaN or 7-column trajectory: the runner says CRASH; the table keeps it (a failure), not MALFORMED."""
    from analysis.live.live_records import ground_truth_of, load_live_runs
    from runners.run_record import TRACKER_OUTPUT_DIR
    from runners.synthetic_scene import SceneConfig, write_sequence

    config = SceneConfig(width=64, height=48, n_frames=10, n_boxes=4, supersample=1, seed=1)
    truth = ground_truth_of(SEQ, write_sequence(tmp_path / SEQ, config, progress=False))
    key = RunKey(SEQ, "fog", 3, "flow_vo", 0)
    _commit(tmp_path / "runs", key, RunnerStatus.CRASH)
    from runners.run_paths import run_dir

    atomic_write_text(run_dir(tmp_path / "runs", key) / TRACKER_OUTPUT_DIR / "trajectory.tum",
                      f"0.0 0 0 0 0 0 0 1\n{bad_line}\n")
    row = load_live_runs(tmp_path / "runs", {SEQ: truth}, cache=False, progress=False).iloc[0]
    assert row["status"] == "CRASH" and not bool(row["valid"]) and row["verdict"] == "failed"
    # an OK run with such a file is still MALFORMED (no verdict): the runner's word decides
    ok_key = RunKey(SEQ, "fog", 3, "sparse_vo", 0)
    _commit(tmp_path / "runs2", ok_key, RunnerStatus.OK, _similar_copy(truth.data, 1.0))
    path = run_dir(tmp_path / "runs2", ok_key) / "trajectory.tum"
    path.write_text(path.read_text() + f"{bad_line}\n")
    row = load_live_runs(tmp_path / "runs2", {SEQ: truth}, cache=False, progress=False).iloc[0]
    assert row["status"] == "MALFORMED" and pd.isna(row["valid"])


def test_image_space_variant_ignores_a_missing_depth_file(tmp_path):
    from runners.corruptions.generate import generate_variant

    root = write_synthetic_sequence(tmp_path / "tum", SequenceLayout.TUM, n_frames=4, with_depth=True)
    sequence = load_sequence(root)
    sequence.depth_paths[2].unlink()
    result = generate_variant(sequence, "contrast", 3, tmp_path / "contrast", progress=False)
    copy = load_sequence(result.out_dir)
    assert len(copy) == 4 and copy.depth_paths is None
    assert not np.array_equal(copy.read_frame(0), sequence.read_frame(0))
