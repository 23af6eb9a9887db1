"""The one reader of TUM trajectories (``t tx ty tz qx qy qz qw``) and frame lists; every problem names file and line.

Two entry points over one parse: ``read_tum_array`` is the strict reader for evaluation (what evo's
``file_interface.read_tum_trajectory_file`` parses, plus checks that make a bad estimate an error, not a
number); ``read_tum_rows`` is the tolerant one for files as trackers and datasets write them (commas or
spaces, one column-name line, empty allowed): tracker outputs, ORB-SLAM3's keyframes, sequence ground truth.
Both sides use it, so it lives in ``runners/`` (which never imports ``analysis/``).
"""
from __future__ import annotations

from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from runners.errors import ProjectError

if TYPE_CHECKING:  # evo is imported where a trajectory object is built: trackers read rows without it
    from evo.core.trajectory import PoseTrajectory3D

TUM_COLUMNS = ("t", "tx", "ty", "tz", "qx", "qy", "qz", "qw")
MIN_POSES = 3


class TrajectoryFormatError(ProjectError, ValueError):
    """A trajectory or frame list is malformed; ``path``, ``problem`` (and ``line`` when known) say where and what."""

    def __init__(self, path: str | Path, problem: str, *, line: int | None = None):
        self.path = str(path)
        self.problem = problem
        self.line = line
        super().__init__(f"{path}:{line}: {problem}" if line is not None else f"{path}: {problem}")


class EmptyTrajectoryError(TrajectoryFormatError):
    """The file has no poses (0 bytes or only blank/comment lines): the run returned nothing."""


def _is_number(token: str) -> bool:
    try:
        float(token)
    except ValueError:
        return False
    return True


def _data_lines(path: Path) -> list[tuple[int, str]]:
    try:
        text = path.read_text(encoding="utf-8-sig")
    except UnicodeDecodeError as exc:
        raise TrajectoryFormatError(path, f"not UTF-8 text ({exc.reason} at byte {exc.start})") from exc
    stripped = (line.strip() for line in text.splitlines())
    return [(no, line) for no, line in enumerate(stripped, start=1) if line and line[0] != "#"]


def read_tum_array(path: str | Path, *, header: tuple[str, ...] | None = None,
                   min_poses: int = MIN_POSES) -> np.ndarray:
    """Read a TUM file (``t tx ty tz qx qy qz qw``) into an ``(n, 8)`` float64 array, validating it.

    ``header``: the exact tokens of an uncommented first line the file is known to carry (it is skipped);
    any other non-numeric line is an error. Raises ``FileNotFoundError`` when absent,
    ``EmptyTrajectoryError`` when it holds no poses and ``TrajectoryFormatError`` for a header line,
    a wrong column count, NaN/inf, non-increasing or duplicate timestamps, or fewer than ``min_poses`` poses.
    """
    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"{path}: trajectory file does not exist")
    lines = _data_lines(path)
    if header is not None and lines:
        no, first = lines[0]
        if tuple(first.split()) != tuple(header):
            raise TrajectoryFormatError(path, f"line {no}: expected header {' '.join(header)!r}, found {first[:80]!r}")
        lines = lines[1:]
    if not lines:
        raise EmptyTrajectoryError(path, "no poses (empty file): the run returned nothing")
    rows: list[list[str]] = []
    for no, line in lines:
        tokens = line.split()
        if len(tokens) != len(TUM_COLUMNS):
            kind = "header line" if not _is_number(tokens[0]) else "line"
            raise TrajectoryFormatError(path, f"{kind} {no}: {len(tokens)} columns, expected "
                                              f"{len(TUM_COLUMNS)} ({' '.join(TUM_COLUMNS)}): {line[:80]!r}")
        rows.append(tokens)
    try:
        data = np.array(rows).astype(float)  # the same parse as evo's read_tum_trajectory_file
    except ValueError:
        for (no, line), tokens in zip(lines, rows):
            if not all(_is_number(t) for t in tokens):
                kind = "header line" if no == lines[0][0] else "line"
                raise TrajectoryFormatError(path, f"{kind} {no}: non-numeric value: {line[:80]!r}") from None
        raise
    finite = np.isfinite(data)
    if not finite.all():
        bad = int(np.argwhere(~finite.all(axis=1))[0][0])
        raise TrajectoryFormatError(path, f"line {lines[bad][0]}: NaN or inf value: {lines[bad][1][:80]!r}")
    bad = overflowing_row(data[:, 1:])
    if bad is not None:
        raise TrajectoryFormatError(path, f"line {lines[bad][0]}: pose value too large to evaluate (its squares "
                                          f"overflow float64): {lines[bad][1][:80]!r}")
    stamps = data[:, 0]
    steps = np.diff(stamps)
    if (steps <= 0).any():
        bad = int(np.argwhere(steps <= 0)[0][0]) + 1
        kind = "duplicate" if steps[bad - 1] == 0 else "non-monotonic (decreasing)"
        raise TrajectoryFormatError(path, f"line {lines[bad][0]}: {kind} timestamp {float(stamps[bad])!r} after "
                                          f"{float(stamps[bad - 1])!r}")
    quat_norm = np.linalg.norm(data[:, 4:8], axis=1)
    if (quat_norm < 1e-9).any():
        bad = int(np.argwhere(quat_norm < 1e-9)[0][0])
        raise TrajectoryFormatError(path, f"line {lines[bad][0]}: zero quaternion")
    if len(data) < min_poses:
        raise TrajectoryFormatError(path, f"only {len(data)} pose(s), at least {min_poses} needed to evaluate")
    return data


def overflowing_row(positions: np.ndarray) -> int | None:
    """Index of the first row that is not finite or so large that the sum of squares over all rows (as
    alignment and RMSE compute it) overflows float64, else None.

    Finite but huge values (1e300) pass an isfinite check, yet Umeyama alignment squares them: the result
    is inf/NaN or, worse, a finite but meaningless APE. Checked on the input and on the aligned estimate.
    """
    positions = np.asarray(positions, dtype=np.float64).reshape(len(positions), -1)
    with np.errstate(over="ignore", invalid="ignore"):
        row_squares = np.sum(np.square(positions), axis=1) * max(len(positions), 1)
    bad = ~np.isfinite(row_squares) | ~np.isfinite(positions).all(axis=1)
    return int(np.argmax(bad)) if bad.any() else None


def read_tum_rows(path: str | Path) -> np.ndarray:
    """``(n, 8)`` float64 rows of a TUM-layout file as written by trackers and datasets; no poses: ``(0, 8)``.

    ``#`` comments and blank lines are skipped, commas count as spaces (a VSLAM-LAB ``groundtruth.csv``), and
    one line of column names before the first pose (``ts tx ty ...``) is skipped. Raises
    ``TrajectoryFormatError`` (with ``line``) for a line that is not 8 numbers, and for NaN or inf values.
    Nothing else is judged here: whether the rows can be evaluated is ``read_tum_array``'s question.
    """
    path = Path(path)
    lines = _data_lines(path)
    first = lines[0][1].replace(",", " ").split() if lines else []
    if first and not _is_number(first[0]):
        lines = lines[1:]  # a header line such as 'ts tx ty tz qx qy qz qw' (the archive's ground truth)
    rows: list[list[float]] = []
    for no, line in lines:
        fields = line.replace(",", " ").split()
        if len(fields) != len(TUM_COLUMNS):
            raise TrajectoryFormatError(path, f"expected 8 numbers (t tx ty tz qx qy qz qw), got {len(fields)}",
                                        line=no)
        try:
            rows.append([float(value) for value in fields])
        except ValueError as error:
            raise TrajectoryFormatError(path, f"not a number ({error})", line=no) from error
    array = np.asarray(rows, dtype=np.float64).reshape(-1, len(TUM_COLUMNS))
    if not np.isfinite(array).all():
        raise TrajectoryFormatError(path, "trajectory holds NaN or infinite values")
    return array


def trajectory_from_array(data: np.ndarray, name: str | None = None) -> PoseTrajectory3D:
    """An ``(n, 8)`` TUM array as an evo trajectory (quaternion reordered to w-first, as evo's reader does)."""
    from evo.core.trajectory import PoseTrajectory3D

    traj = PoseTrajectory3D(data[:, 1:4], np.roll(data[:, 4:8], 1, axis=1), data[:, 0])
    if name:
        traj.name = name
    return traj


def read_tum_trajectory(path: str | Path, *, header: tuple[str, ...] | None = None,
                        min_poses: int = MIN_POSES) -> PoseTrajectory3D:
    """Validated TUM trajectory as an evo ``PoseTrajectory3D`` (see ``read_tum_array`` for the checks)."""
    return trajectory_from_array(read_tum_array(path, header=header, min_poses=min_poses), name=Path(path).name)


def _fast_frame_stamps(path: Path) -> np.ndarray | None:
    """Timestamps of a plain two-column frame list in one vectorised pass, else None (use the slow path)."""
    text = path.read_text(encoding="utf-8-sig", errors="replace")
    if "#" in text:
        return None
    tokens = text.split()
    n_lines = sum(1 for line in text.splitlines() if line.strip())
    if n_lines == 0 or len(tokens) != 2 * n_lines:
        return None
    try:
        return np.array(tokens[0::2]).astype(float)
    except ValueError:
        return None


def read_frame_list(path: str | Path) -> np.ndarray:
    """Timestamps of a ``rgb_exp.txt`` frame list (``t image_path`` per line), validated, as float64."""
    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"{path}: frame list does not exist")
    stamps = _fast_frame_stamps(path)
    if stamps is None:  # comments, odd column counts or bad numbers: check line by line for the message
        lines = _data_lines(path)
        if not lines:
            raise EmptyTrajectoryError(path, "frame list has no frames")
        for no, line in lines:
            parts = line.split()
            if len(parts) != 2 or not _is_number(parts[0]):
                raise TrajectoryFormatError(path, f"line {no}: expected 'timestamp image_path': {line[:80]!r}")
        stamps = np.array([line.split()[0] for _, line in lines]).astype(float)
    if not np.isfinite(stamps).all():
        raise TrajectoryFormatError(path, "NaN or inf timestamp")
    if (np.diff(stamps) <= 0).any():
        bad = int(np.argwhere(np.diff(stamps) <= 0)[0][0]) + 1
        line_no = _data_lines(path)[bad][0]
        raise TrajectoryFormatError(path, f"line {line_no}: timestamps not strictly increasing")
    return stamps
