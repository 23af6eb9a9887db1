"""Run status from evidence: MISSING, CRASH (with the log line), KILLED, EMPTY, INPUT_MISSING, and validity."""
from __future__ import annotations

import pytest

from analysis.archive.archive_layout import DesignCell, ExpLogRow, Group, Method, RunLocation, locate_runs
from analysis.archive.run_status import RunStatus, execution_verdict, failure_lines, validity

CELL = DesignCell(Group.KITTI_3D, Method.ORB, "00", "fog", 1, "fog_00_1")
RUN_DIR = "VSLAM-LAB-Evaluation/exp_t/KITTI_3D_CORRUPTED/fog_00_1"


def log_row(status="completed", success=True, comments="", time_s=500.0):
    return ExpLogRow("VSLAM-LAB-Evaluation/exp_t/vslamlab_exp_log.csv", "exp_t", Method.ORB, "kitti_3d_corrupted",
                     "fog_00_1", status, success, time_s, 1.0, 0.0, comments, 2)


def make_run(tmp_path, *, trajectory: str | None = None, stdout: str = "trajectory saved!\n"):
    run = tmp_path / RUN_DIR
    run.mkdir(parents=True)
    (run / "system_output_00000.txt").write_text(stdout)
    if trajectory is not None:
        (run / "00000_KeyFrameTrajectory.txt").write_text(trajectory)
    return run


def test_never_executed_is_missing(tmp_path):
    verdict = execution_verdict(RunLocation(CELL, exp_log=log_row(status="", success=None)), tmp_path)
    assert verdict.status is RunStatus.MISSING and "empty STATUS" in verdict.message
    verdict = execution_verdict(RunLocation(CELL), tmp_path)
    assert verdict.status is RunStatus.MISSING


def test_crash_message_is_the_log_line(tmp_path):
    make_run(tmp_path, stdout="Images in the sequence: 4541\n\nEGL init failed\n"
                              "terminate called after throwing an instance of 'std::length_error'\n"
                              "  what():  cannot create std::vector larger than max_size()\n")
    loc = RunLocation(CELL, run_dir=RUN_DIR, exp_log=log_row(success=False, time_s=10.0))
    verdict = execution_verdict(loc, tmp_path)
    assert verdict.status is RunStatus.CRASH
    assert "terminate called after throwing an instance of 'std::length_error'" in verdict.message
    assert "cannot create std::vector larger than max_size()" in verdict.message


def test_crash_without_log_from_stdout_only(tmp_path):
    make_run(tmp_path, stdout="loading\nSegmentation fault (core dumped)\n")
    verdict = execution_verdict(RunLocation(CELL, run_dir=RUN_DIR), tmp_path)
    assert verdict.status is RunStatus.CRASH and "Segmentation fault" in verdict.message


def test_memory_kill_is_killed(tmp_path):
    comment = "Filling swap memory  12.6 GB / 14.9 GB > 80.00 %. Process killed."
    loc = RunLocation(CELL, run_dir=None, exp_log=log_row(success=False, comments=comment))
    verdict = execution_verdict(loc, tmp_path)
    assert verdict.status is RunStatus.KILLED and comment in verdict.message
    assert "not in the archive" in verdict.message


def test_empty_trajectory_is_empty(tmp_path):
    make_run(tmp_path, trajectory="")
    verdict = execution_verdict(RunLocation(CELL, run_dir=RUN_DIR, exp_log=log_row()), tmp_path)
    assert verdict.status is RunStatus.EMPTY and "0 bytes" in verdict.message


def test_absent_trajectory_after_success_is_input_missing(tmp_path):
    make_run(tmp_path)
    verdict = execution_verdict(RunLocation(CELL, run_dir=RUN_DIR, exp_log=log_row()), tmp_path)
    assert verdict.status is RunStatus.INPUT_MISSING
    assert f"{RUN_DIR}/00000_KeyFrameTrajectory.txt: expected file absent" in verdict.message
    verdict = execution_verdict(RunLocation(CELL, run_dir="VSLAM-LAB-Evaluation/nowhere"), tmp_path)
    assert verdict.status is RunStatus.INPUT_MISSING and "absent" in verdict.message


def test_good_run_is_left_for_evaluation(tmp_path):
    make_run(tmp_path, trajectory="0 0 0 0 0 0 0 1\n")
    assert execution_verdict(RunLocation(CELL, run_dir=RUN_DIR, exp_log=log_row()), tmp_path).status is None


def test_validity_keeps_missing_missing():
    assert validity(RunStatus.OK) is True
    for status in (RunStatus.EMPTY, RunStatus.CRASH, RunStatus.KILLED, RunStatus.UNASSOCIABLE):
        assert validity(status) is False
    for status in (RunStatus.MISSING, RunStatus.MALFORMED, RunStatus.INPUT_MISSING, RunStatus.CHECKSUM_MISMATCH):
        assert validity(status) is None


def test_failure_lines_empty_for_clean_stdout(tmp_path):
    path = tmp_path / "out.txt"
    path.write_text("Saving keyframe trajectory\ntrajectory saved!\n")
    assert failure_lines(path) == ""
    assert failure_lines(tmp_path / "absent.txt") == ""


@pytest.fixture(scope="module")
def archive_root(shared):
    """The verified, extracted authors' archive (from ``shared``'s tarball)."""
    from analysis.archive.archive_source import open_archive
    return open_archive(progress=False)


def test_real_archive_crash_and_kill_evidence(archive_root):
    located = locate_runs(archive_root)
    verdict = execution_verdict(located["kitti_3d/orb/low_light_00_2"], archive_root)
    assert verdict.status is RunStatus.CRASH and "std::length_error" in verdict.message
    verdict = execution_verdict(located["kitti_2d/orb/00_snow_s1"], archive_root)
    assert verdict.status is RunStatus.EMPTY
    verdict = execution_verdict(located["kitti_2d/droid/00_motion_blur_s5"], archive_root)
    assert verdict.status is RunStatus.MISSING
    assert execution_verdict(located["kitti_clean/droid/05"], archive_root).status is None
