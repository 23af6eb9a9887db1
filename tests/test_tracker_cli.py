"""The trackers' command line: the three output files, exit codes, errors, determinism under a seed."""
from __future__ import annotations

import csv
import json
import subprocess
import sys

import numpy as np
import pytest
from evo.tools import file_interface

from runners.sequence_io import load_sequence
from runners.trackers import TrackerName, TrackingState
from runners.trackers.failure_inputs import write_sequence_with_failure_tail
from runners.trackers.flow_vo import main as flow_main
from runners.trackers.sparse_vo import SparseVOConfig
from runners.trackers.sparse_vo import main as sparse_main
from runners.trackers.tracker_cli import ConfigError, load_config
from runners.trackers.trajectory_writer import INFO_FILE, STATE_COLUMNS, STATE_FILE, TRAJECTORY_FILE

KITTI = "sequences/kitti_07_head160"
TUM = "sequences/tum_fr1_xyz_head90"
MAINS = {TrackerName.SPARSE_VO: sparse_main, TrackerName.FLOW_VO: flow_main}


def read_states(path):
    with open(path, newline="") as handle:
        return list(csv.DictReader(handle))


@pytest.mark.parametrize("tracker", list(TrackerName))
def test_subprocess_writes_the_three_files_with_sequence_timestamps(shared, tmp_path, tracker):
    out = tmp_path / "out"
    proc = subprocess.run([sys.executable, "-m", f"runners.trackers.{tracker.value}", "--sequence",
                           str(shared / TUM), "--out", str(out), "--max-frames", "25", "--seed", "3"],
                          capture_output=True, text=True, timeout=300)
    assert proc.returncode == 0, proc.stderr
    sequence = load_sequence(shared / TUM).head(25)
    trajectory = file_interface.read_tum_trajectory_file(str(out / TRAJECTORY_FILE))
    assert set(trajectory.timestamps).issubset({float(t) for t in sequence.timestamps})
    states = read_states(out / STATE_FILE)
    assert tuple(states[0].keys()) == STATE_COLUMNS
    assert [float(s["timestamp"]) for s in states] == [float(t) for t in sequence.timestamps]
    assert {s["state"] for s in states} <= {s.value for s in TrackingState}
    n_with_pose = sum(s["state"] in ("OK", "RELOC", "MOTION_MODEL") for s in states)
    assert trajectory.num_poses == n_with_pose
    info = json.loads((out / INFO_FILE).read_text())
    assert info["name"] == tracker.value and info["seed"] == 3 and info["n_frames"] == 25
    assert info["version"] and isinstance(info["params"], dict) and info["params"]
    # the loop's CPU seconds (the pipeline benchmark's floor): spent, and on one cv2 thread at most its wall time
    assert 0 < info["cpu_time_s"] <= info["wall_time_s"] * max(1, info["cv2_threads"]) + 0.05
    if tracker == TrackerName.FLOW_VO:
        assert trajectory.num_poses == 25


@pytest.mark.parametrize("tracker", list(TrackerName))
def test_same_seed_gives_identical_outputs(shared, tmp_path, tracker):
    outputs = []
    for run in range(2):
        out = tmp_path / f"run{run}"
        assert MAINS[tracker](["--sequence", str(shared / KITTI), "--out", str(out), "--max-frames", "20",
                               "--seed", "7"]) == 0
        outputs.append(((out / TRAJECTORY_FILE).read_bytes(), (out / STATE_FILE).read_bytes()))
    assert outputs[0] == outputs[1]
    assert len(outputs[0][0].splitlines()) == 20


def test_lost_tracking_is_a_result_with_exit_code_zero(shared, tmp_path):
    seq = write_sequence_with_failure_tail(shared / KITTI, tmp_path / "seq", n_real=25, n_failure=8)
    out = tmp_path / "out"
    assert sparse_main(["--sequence", str(seq), "--out", str(out)]) == 0
    states = read_states(out / STATE_FILE)
    assert [s["state"] for s in states[25:]] == ["LOST"] * 8
    trajectory = np.loadtxt(out / TRAJECTORY_FILE)
    assert trajectory[:, 0].max() < float(states[25]["timestamp"])


@pytest.mark.parametrize("tracker", list(TrackerName))
def test_missing_sequence_is_a_clear_error(tmp_path, capsys, tracker):
    missing = tmp_path / "no_such_sequence"
    assert MAINS[tracker](["--sequence", str(missing), "--out", str(tmp_path / "out")]) == 2
    err = capsys.readouterr().err
    assert str(missing) in err and "does not exist" in err
    assert not (tmp_path / "out").exists()


def test_config_overrides_are_checked(tmp_path):
    assert load_config(SparseVOConfig, '{"n_features": 1000}').n_features == 1000
    path = tmp_path / "cfg.json"
    path.write_text('{"match_ratio": 1}')
    assert load_config(SparseVOConfig, str(path)).match_ratio == 1.0
    with pytest.raises(ConfigError, match="unknown parameter"):
        load_config(SparseVOConfig, '{"n_feature": 1000}')
    with pytest.raises(ConfigError, match="must be int"):
        load_config(SparseVOConfig, '{"n_features": "many"}')
    with pytest.raises(ConfigError, match="not valid JSON"):
        load_config(SparseVOConfig, "{oops")


def test_bad_config_exits_two_with_message(shared, tmp_path, capsys):
    assert flow_main(["--sequence", str(shared / KITTI), "--out", str(tmp_path / "o"),
                      "--config", '{"bogus": 1}']) == 2
    assert "bogus" in capsys.readouterr().err


@pytest.mark.parametrize("layout", ["vslamlab", "vslamlab_old", "kitti"])
@pytest.mark.parametrize("tracker", list(TrackerName))
def test_every_sequence_layout_runs_to_completion(tmp_path, layout, tracker):
    from synthetic_sequence import write_synthetic_sequence

    seq = write_synthetic_sequence(tmp_path / "seq", layout, n_frames=6, width=160, height=120)
    out = tmp_path / "out"
    assert MAINS[tracker](["--sequence", str(seq), "--out", str(out), "--seed", "0"]) == 0
    states = read_states(out / STATE_FILE)
    stamps = load_sequence(seq).timestamps
    assert [float(s["timestamp"]) for s in states] == [float(t) for t in stamps]
    assert json.loads((out / INFO_FILE).read_text())["n_frames"] == 6
