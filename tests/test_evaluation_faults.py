"""Evaluation and message faults (issue 14, items 10-12): overflowing positions are never scored, messages
show plain numbers and the committed record's paths, and a full disk names the file it could not write."""
from __future__ import annotations

import errno
import os
import shutil

import numpy as np
import pytest
from fake_trackers import EMBEDDED_FAKE, write_kitti_sequence, write_script

import runners.atomic_io as atomic_io
from analysis.archive.run_status import RunStatus
from analysis.core.evaluate import EvalTask, evaluate_pair, evaluate_runs
from runners.adapters import TrackerSpec
from runners.adapters.runner import run_tracker
from runners.atomic_io import WriteError, atomic_write_bytes, atomic_write_json, sha256_file
from runners.errors import ProjectError
from runners.run_paths import RunKey, iter_complete_runs, run_dir
from runners.sweep import NOT_RECORDED, ExecutorKind, Variant, build_grid, run_sweep
from runners.trajectory_io import TrajectoryFormatError, read_tum_array, trajectory_from_array


def _poses(n: int = 60, noise: float = 0.016, seed: int = 0) -> tuple[np.ndarray, np.ndarray]:
    t = np.arange(n) * 0.1
    gt = np.zeros((n, 8))
    gt[:, 0], gt[:, 1], gt[:, 2], gt[:, 7] = t, t, np.sin(t), 1.0
    est = gt.copy()
    est[:, 1:4] += np.random.default_rng(seed).normal(0.0, noise, (n, 3))
    return gt, est


def _write(path, poses) -> str:
    path.write_text("".join(" ".join(repr(float(v)) for v in row) + "\n" for row in poses))
    return str(path)


# ------------------------------------------------------------------------------ item 10: overflow
@pytest.mark.parametrize("value", [1e300, -1e300, 1e200])
def test_overflowing_positions_are_malformed_input_never_scored(tmp_path, value):
    gt, est = _poses()
    est[30, 1] = value
    path = _write(tmp_path / "est.tum", est)
    with pytest.raises(TrajectoryFormatError, match="line 31: pose value too large"):
        read_tum_array(path)
    task = EvalTask("run", path, sha256_file(path), "gt", "fp")
    record = evaluate_runs([task], {"gt": gt}, workers=1, cache=False, progress=False)["run"]
    assert record["outcome"] == RunStatus.MALFORMED and "too large" in record["message"]


def test_a_degenerate_or_overflowing_alignment_is_not_scored():
    gt, est = _poses()
    clean = evaluate_pair(trajectory_from_array(gt), trajectory_from_array(est))
    assert clean["associable"] and clean["ape_rmse"] < 0.05  # the true error is about the noise, 0.016 * sqrt(3)
    est[30, 1] = 1e300  # past the reader's check (built directly): the alignment must refuse it
    result = evaluate_pair(trajectory_from_array(gt), trajectory_from_array(est))
    assert not result["associable"] and "degenerate" in result["error"] and np.isnan(result["ape_rmse"])


# ------------------------------------------------------------------------------ item 11: messages
def test_messages_show_plain_numbers(tmp_path):
    gt, _ = _poses(5)
    gt[3, 0] = gt[2, 0]
    with pytest.raises(TrajectoryFormatError) as info:
        read_tum_array(_write(tmp_path / "dup.tum", gt))
    assert "duplicate timestamp 0.2 after 0.2" in str(info.value) and "np." not in str(info.value)


def test_run_messages_point_at_the_run_record_not_the_staging_folder(tmp_path):
    script = write_script(tmp_path / "fake.py", EMBEDDED_FAKE)
    seq = write_kitti_sequence(tmp_path / "seq", n_frames=4)
    key = RunKey("tiny", tracker="fake")
    record = run_tracker(seq, TrackerSpec("fake", "embedded", {"script": str(script), "config": {"mode": "bad_times"}}),
                         key, tmp_path / "runs")
    final = run_dir(tmp_path / "runs", key)
    assert record.message.startswith(f"unusable trajectory: {final}/tracker_output/trajectory.tum: ")
    assert ".tmp-" not in record.message and (final / "tracker_output" / "trajectory.tum").is_file()


# ------------------------------------------------------------------------------ item 12: ENOSPC
def _enospc(*args, **kwargs):
    raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC))  # as write/fsync/sendfile raise it: no file name


@pytest.mark.parametrize("call", ["fsync", "replace"])
def test_a_full_disk_names_the_file(tmp_path, monkeypatch, call):
    monkeypatch.setattr(atomic_io.os, call, _enospc)
    target = tmp_path / "deep" / "record.json"
    with pytest.raises(OSError) as info:
        atomic_write_json(target, {"a": 1})
    assert info.value.errno == errno.ENOSPC and str(target) in str(info.value)
    assert isinstance(info.value, WriteError) and isinstance(info.value, ProjectError)
    assert not target.exists() and list(target.parent.iterdir()) == []  # no temp file left behind


def test_errors_that_name_their_file_are_passed_on_unchanged(tmp_path):
    target = tmp_path / "a_folder"
    (target / "inside").mkdir(parents=True)  # os.replace onto a non-empty folder: an error with both names
    with pytest.raises(OSError) as info:
        atomic_write_bytes(target, b"x")
    assert not isinstance(info.value, WriteError) and str(target) in str(info.value)


def test_a_full_disk_during_a_sweep_leaves_the_run_absent_with_the_path_in_the_message(tmp_path, monkeypatch):
    script = write_script(tmp_path / "fake.py", EMBEDDED_FAKE)
    seq = write_kitti_sequence(tmp_path / "seq", n_frames=4)
    grid = build_grid([Variant(seq, "tiny")], [TrackerSpec("fake", "embedded", {"script": str(script)})], [0])
    monkeypatch.setattr(shutil, "copyfile", _enospc)  # copying the tracker's outputs into the record
    table = run_sweep(grid, tmp_path / "runs", executor=ExecutorKind.SERIAL, progress=False)
    row = table.iloc[0]
    assert row["status"] == NOT_RECORDED and "No space left on device" in row["message"]
    assert "tracker_output/trajectory.tum" in row["message"]
    assert list(iter_complete_runs(tmp_path / "runs")) == [] and list((tmp_path / "runs").rglob(".*")) == []
    monkeypatch.undo()
    again = run_sweep(grid, tmp_path / "runs", executor=ExecutorKind.SERIAL, progress=False)
    assert list(again["status"]) == ["OK"] and list(again["action"]) == ["ran"]
