"""Run records: paths, schema round trip, timestamp mapping, atomic commit, stale staging cleanup."""
from __future__ import annotations

import json
import os
import subprocess
import sys

import numpy as np
import pytest

from runners.run_paths import RunKey, is_complete, iter_complete_runs, run_dir
from runners.run_record import (
    RUN_RECORD_FILE,
    RunRecord,
    TimestampSource,
    TrajectoryError,
    commit_run,
    load_run_record,
    map_to_frame_times,
    new_staging_dir,
    read_raw_trajectory,
    remove_stale_temp_dirs,
    write_trajectory,
)
from runners.vocabulary import RunnerStatus


def _record(key: RunKey, status: RunnerStatus = RunnerStatus.OK) -> RunRecord:
    return RunRecord(key=key, tracker={"name": key.tracker, "adapter": "embedded", "version": "x"},
                     parameters={"seed": key.seed}, status=status, message="m")


def test_run_key_path_round_trip_and_validation(tmp_path):
    key = RunKey("kitti_07_head160", "fog", 3, "sparse_vo", 2)
    assert key.run_id == "seq=kitti_07_head160/corruption=fog/severity=3/tracker=sparse_vo/seed=2"
    assert RunKey.from_relative_path(key.relative_path()) == key
    assert run_dir(tmp_path, key) == tmp_path / key.relative_path()
    with pytest.raises(ValueError, match="not usable in a path"):
        RunKey("a/b", tracker="t")
    with pytest.raises(ValueError, match="clean run"):
        RunKey("s", "none", 2, "t", 0)
    with pytest.raises(ValueError, match="should be 'severity=<value>'"):
        RunKey.from_relative_path("seq=a/corruption=b/sev=1/tracker=t/seed=0")


def test_frame_time_snapping_and_index_mapping():
    times = np.array([0.0, 0.1038752, 0.2078941, 0.3116])
    snapped = map_to_frame_times(np.array([0.103875, 0.207894]), times, TimestampSource.FRAME_TIME)
    assert snapped.tolist() == [0.1038752, 0.2078941]  # the sequence's own values, not the rounded ones
    assert map_to_frame_times(np.array([0, 3.0]), times, TimestampSource.FRAME_INDEX).tolist() == [0.0, 0.3116]
    with pytest.raises(TrajectoryError, match="does not belong"):
        map_to_frame_times(np.array([0.05]), times, TimestampSource.FRAME_TIME)
    with pytest.raises(TrajectoryError, match="frame indices"):
        map_to_frame_times(np.array([4.0]), times, TimestampSource.FRAME_INDEX)
    with pytest.raises(TrajectoryError, match="frame indices"):
        map_to_frame_times(np.array([1.5]), times, TimestampSource.FRAME_INDEX)


def test_read_raw_trajectory_errors_name_the_file(tmp_path):
    good = tmp_path / "t.txt"
    good.write_text("ts tx ty tz qx qy qz qw\n0 1 2 3 0 0 0 1\n")
    assert read_raw_trajectory(good).shape == (1, 8)
    bad = tmp_path / "bad.txt"
    bad.write_text("0 1 2 3 0 0 0 1\n0.1 1 2\n")
    with pytest.raises(TrajectoryError, match=r"bad.txt:2: expected 8 numbers"):
        read_raw_trajectory(bad)
    nan = tmp_path / "nan.txt"
    nan.write_text("0 nan 2 3 0 0 0 1\n")
    with pytest.raises(TrajectoryError, match="NaN"):
        read_raw_trajectory(nan)


def test_commit_writes_run_json_last_and_round_trips(tmp_path):
    key = RunKey("s", "fog", 1, "t", 0)
    final = run_dir(tmp_path, key)
    staging = new_staging_dir(final)
    poses = np.array([[0.1038752, 1, 2, 3, 0, 0, 0, 1.0]])
    record = _record(key)
    record.trajectory = write_trajectory(staging, poses)
    (staging / "stdout.txt").write_text("hello\n")
    assert not is_complete(final)
    assert commit_run(staging, final, record)
    assert not staging.exists() and is_complete(final)
    loaded = load_run_record(final)
    assert loaded.key == key and loaded.status is RunnerStatus.OK
    assert set(loaded.files) == {"stdout.txt", "trajectory.tum"}
    assert read_raw_trajectory(final / "trajectory.tum")[0, 0] == 0.1038752  # full float64 precision kept
    assert [k for k, _ in iter_complete_runs(tmp_path)] == [key]


def test_existing_record_kept_unless_replace(tmp_path):
    key = RunKey("s", tracker="t")
    final = run_dir(tmp_path, key)
    assert commit_run(new_staging_dir(final), final, _record(key, RunnerStatus.OK))
    second = new_staging_dir(final)
    assert not commit_run(second, final, _record(key, RunnerStatus.CRASH))  # a racing duplicate is discarded
    assert not second.exists() and load_run_record(final).status is RunnerStatus.OK
    assert commit_run(new_staging_dir(final), final, _record(key, RunnerStatus.CRASH), replace=True)
    assert load_run_record(final).status is RunnerStatus.CRASH
    assert sorted(p.name for p in final.parent.iterdir()) == ["seed=0"]


def test_bad_run_json_gives_clear_error(tmp_path):
    folder = tmp_path / "r"
    folder.mkdir()
    (folder / RUN_RECORD_FILE).write_text("{not json")
    with pytest.raises(ValueError, match=r"r/run.json: not valid JSON"):
        load_run_record(folder)
    (folder / RUN_RECORD_FILE).write_text(json.dumps({"schema": "other"}))
    with pytest.raises(ValueError, match="schema"):
        load_run_record(folder)
    with pytest.raises(FileNotFoundError, match="no run record"):
        load_run_record(tmp_path / "absent")


def test_stale_staging_of_dead_process_removed_live_kept(tmp_path):
    key = RunKey("s", tracker="t")
    live = new_staging_dir(run_dir(tmp_path, key))  # owned by this (live) process
    dead_pid = subprocess.run([sys.executable, "-c", "import os; print(os.getpid())"], capture_output=True,
                              text=True, check=True).stdout.strip()
    dead = live.parent / live.name.replace(f"-{os.getpid()}-", f"-{dead_pid}-")
    dead.mkdir()
    removed = remove_stale_temp_dirs(tmp_path)
    assert removed == [dead] and live.exists()
