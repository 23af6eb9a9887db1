"""Validated TUM / frame-list reading: each malformation is a clear error naming file and line."""
from __future__ import annotations

import numpy as np
import pytest
from evo.tools import file_interface

from runners.trajectory_io import (
    EmptyTrajectoryError,
    TrajectoryFormatError,
    read_frame_list,
    read_tum_array,
    read_tum_rows,
    read_tum_trajectory,
)


@pytest.fixture(scope="module")
def archive_root(shared):
    """The verified, extracted authors' archive (from ``shared``'s tarball)."""
    from analysis.archive.archive_source import open_archive
    return open_archive(progress=False)


GOOD = ["0.0 0 0 0 0 0 0 1", "0.1 1 0 0 0 0 0 1", "0.2 2 0 0 0 0 0.0998 0.995"]


def write(tmp_path, lines, name="traj.txt"):
    path = tmp_path / name
    path.write_text("\n".join(lines) + ("\n" if lines else ""))
    return path


def test_reads_valid_file_like_evo(tmp_path):
    path = write(tmp_path, GOOD)
    ours = read_tum_trajectory(path)
    theirs = file_interface.read_tum_trajectory_file(str(path))
    assert np.array_equal(ours.timestamps, theirs.timestamps)
    assert np.array_equal(ours.positions_xyz, theirs.positions_xyz)
    assert np.array_equal(ours.orientations_quat_wxyz, theirs.orientations_quat_wxyz)


def test_comment_lines_are_skipped(tmp_path):
    assert read_tum_array(write(tmp_path, ["# t x y z qx qy qz qw", *GOOD])).shape == (3, 8)


@pytest.mark.parametrize("lines, fragment", [
    (["ts tx ty tz qx qy qz qw", *GOOD], "line 1: non-numeric"),
    ([GOOD[0], "0.1 nan 0 0 0 0 0 1", GOOD[2]], "line 2: NaN or inf"),
    ([GOOD[0], "0.1 inf 0 0 0 0 0 1", GOOD[2]], "line 2: NaN or inf"),
    ([GOOD[0], "0.1 1 0 0 0 0 1", GOOD[2]], "line 2: 7 columns, expected 8"),
    ([GOOD[0], GOOD[2], GOOD[1]], "line 3: non-monotonic"),
    ([GOOD[0], GOOD[1], GOOD[1].replace("1 0 0", "5 0 0", 1)], "line 3: duplicate timestamp"),
    (GOOD[:2], "only 2 pose(s), at least 3"),
    ([GOOD[0], "0.1 1 0 0 0 0 0 0", GOOD[2]], "line 2: zero quaternion"),
])
def test_malformed_files_name_file_and_problem(tmp_path, lines, fragment):
    path = write(tmp_path, lines)
    with pytest.raises(TrajectoryFormatError) as info:
        read_tum_array(path)
    assert fragment in str(info.value)
    assert str(path) in str(info.value)
    assert not isinstance(info.value, EmptyTrajectoryError)


def test_declared_header_is_skipped_and_checked(tmp_path):
    header = ("ts", "tx", "ty", "tz", "qx", "qy", "qz", "qw")
    path = write(tmp_path, [" ".join(header), *GOOD])
    assert read_tum_array(path, header=header).shape == (3, 8)
    with pytest.raises(TrajectoryFormatError, match="expected header"):
        read_tum_array(write(tmp_path, GOOD, "nohdr.txt"), header=header)


def test_empty_and_absent_files(tmp_path):
    empty = tmp_path / "empty.txt"
    empty.write_bytes(b"")
    with pytest.raises(EmptyTrajectoryError, match="no poses"):
        read_tum_array(empty)
    with pytest.raises(FileNotFoundError, match="does not exist"):
        read_tum_array(tmp_path / "absent.txt")


def test_frame_list(tmp_path):
    path = write(tmp_path, ["0.0 rgb/000000.png", "0.1037 rgb/000001.png"], "rgb_exp.txt")
    assert np.array_equal(read_frame_list(path), [0.0, 0.1037])
    with pytest.raises(TrajectoryFormatError, match="line 2"):
        read_frame_list(write(tmp_path, ["0.0 rgb/0.png", "x rgb/1.png"], "bad.txt"))
    with pytest.raises(TrajectoryFormatError, match="strictly increasing"):
        read_frame_list(write(tmp_path, ["0.1 rgb/0.png", "0.1 rgb/1.png"], "dup.txt"))


def test_real_archive_trajectory_parses_like_evo(archive_root):
    path = archive_root / "Results_File/01/00000_KeyFrameTrajectory.txt"
    ours = read_tum_trajectory(path)
    theirs = file_interface.read_tum_trajectory_file(str(path))
    assert ours.num_poses == theirs.num_poses == 1101
    assert np.array_equal(ours.positions_xyz, theirs.positions_xyz)
    assert np.array_equal(ours.orientations_quat_wxyz, theirs.orientations_quat_wxyz)


def test_the_tolerant_reader_parses_what_the_strict_one_does_and_the_files_trackers_write(tmp_path):
    strict = read_tum_array(write(tmp_path, GOOD))
    assert np.array_equal(read_tum_rows(write(tmp_path, GOOD, "a.txt")), strict)
    as_csv = write(tmp_path, ["ts (ns),tx (m),ty (m),tz (m),qx,qy,qz,qw", *(g.replace(" ", ",") for g in GOOD)],
                   "groundtruth.csv")
    assert np.array_equal(read_tum_rows(as_csv), strict)  # commas count as spaces, the column names are skipped
    assert read_tum_rows(write(tmp_path, ["# only a comment"], "empty.txt")).shape == (0, 8)


@pytest.mark.parametrize("lines, line, problem", [
    ([GOOD[0], "0.1 1 0 0 0 0 1"], 2, "expected 8 numbers"),
    ([GOOD[0], "0.1 1 0 0 0 0 x 1"], 2, "not a number"),
    ([GOOD[0], "0.1 nan 0 0 0 0 0 1"], None, "NaN or infinite"),
])
def test_the_tolerant_reader_names_file_and_line(tmp_path, lines, line, problem):
    with pytest.raises(TrajectoryFormatError, match=problem) as caught:
        read_tum_rows(write(tmp_path, lines))
    assert caught.value.line == line and caught.value.path.endswith("traj.txt")


def test_every_tum_reader_is_the_one_parse(tmp_path):
    """A tracker's output (run records), a sequence's ground truth and ORB-SLAM3's maps read the same rows."""
    from runners.run_record import TrajectoryError, read_raw_trajectory
    from runners.sequence_io import read_tum_like_trajectory

    path = write(tmp_path, ["# timestamp tx ty tz qx qy qz qw", *GOOD])
    rows = read_tum_rows(path)
    assert np.array_equal(read_raw_trajectory(path), rows)
    truth = read_tum_like_trajectory(path)
    assert np.array_equal(truth.positions_xyz, rows[:, 1:4]) and np.array_equal(truth.timestamps, rows[:, 0])
    with pytest.raises(TrajectoryError, match=r"bad.txt:2: expected 8 numbers"):
        read_raw_trajectory(write(tmp_path, [GOOD[0], "1 2 3"], "bad.txt"))
