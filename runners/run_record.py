"""The run record: ``run.json`` schema, TUM trajectory stamped with frame times, atomic folder commit."""
from __future__ import annotations

import json
import os
import platform
import shutil
import socket
import sys
import threading
import uuid
from dataclasses import asdict, dataclass, field
from datetime import datetime, timezone
from enum import Enum
from pathlib import Path
from typing import Any, Sequence

import numpy as np
import psutil

from runners.atomic_io import atomic_write_json, atomic_write_text, sha256_bytes, sha256_file
from runners.code_version import git_code_version
from runners.errors import ProjectError
from runners.run_paths import RUN_RECORD_FILE, RunKey
from runners.trajectory_io import TrajectoryFormatError, read_tum_rows
from runners.vocabulary import RunnerStatus

SCHEMA = "fod.run/1"
TRAJECTORY_FILE = "trajectory.tum"
STDOUT_FILE = "stdout.txt"
STDERR_FILE = "stderr.txt"
TRACKER_OUTPUT_DIR = "tracker_output"
_TEMP_MARK = ".tmp-"
_OLD_MARK = ".old-"

# Held while a run is committed, and taken for good by a pool worker that is dying (``worker_pool``): once the
# worker has started killing its trackers because its sweep is gone, the run whose tracker it just killed must
# not be committed as that tracker's crash by the worker's main thread, racing the exit. Re-entrant, so the
# SIGTERM handler (which runs on the main thread, possibly inside a commit) can take it too.
COMMIT_LOCK = threading.RLock()


class TimestampSource(str, Enum):
    """How a tracker's raw trajectory identifies frames."""

    FRAME_TIME = "frame_time"    # seconds, rounded by the tracker: snapped to the sequence's own times
    FRAME_INDEX = "frame_index"  # 0-based index into the list of frames the tracker was given


class TrajectoryError(ProjectError, ValueError):
    """A tracker's trajectory file that cannot be read or mapped onto the sequence's frames."""


def utc_now() -> str:
    return datetime.now(timezone.utc).isoformat(timespec="milliseconds")


def host_info() -> dict[str, Any]:
    return {"hostname": socket.gethostname(), "platform": platform.platform(), "python": sys.version.split()[0],
            "cpu_count": os.cpu_count()}


def read_raw_trajectory(path: str | Path) -> np.ndarray:
    """Read a TUM-layout file (``t tx ty tz qx qy qz qw``) into an (N, 8) float64 array; '#' lines skipped.

    The parse is ``runners.trajectory_io.read_tum_rows`` (the one TUM reader); a malformed file is a
    ``TrajectoryError`` here, the type the run's callers decide on.
    """
    try:
        return read_tum_rows(path)
    except TrajectoryFormatError as error:
        raise TrajectoryError(str(error)) from error


def map_to_frame_times(raw_stamps: np.ndarray, frame_times: Sequence[float], source: TimestampSource,
                       origin: str = "trajectory") -> np.ndarray:
    """Replace a tracker's stamps by the sequence's own frame timestamps (never re-synthesised).

    ``FRAME_INDEX`` stamps must be integral indices into ``frame_times``. ``FRAME_TIME`` stamps are snapped to
    the nearest frame time; each must lie within a tolerance of half the smallest frame interval (and at most
    5 ms), else the file does not belong to this sequence and ``TrajectoryError`` is raised.
    """
    times = np.asarray(frame_times, dtype=np.float64)
    stamps = np.asarray(raw_stamps, dtype=np.float64)
    if stamps.size == 0:
        return stamps.copy()
    if source is TimestampSource.FRAME_INDEX:
        indices = np.rint(stamps)
        if np.any(np.abs(indices - stamps) > 1e-6) or np.any(indices < 0) or np.any(indices >= len(times)):
            raise TrajectoryError(f"{origin}: frame indices must be integers in [0, {len(times) - 1}]")
        return times[indices.astype(np.int64)]
    order = np.argsort(times)
    sorted_times = times[order]
    positions = np.clip(np.searchsorted(sorted_times, stamps), 1, max(len(times) - 1, 1))
    left = sorted_times[positions - 1]
    right = sorted_times[np.minimum(positions, len(times) - 1)]
    nearest = np.where(np.abs(stamps - left) <= np.abs(stamps - right), left, right)
    gaps = np.diff(sorted_times)
    tolerance = min(0.5 * float(gaps.min()) if gaps.size else 5e-3, 5e-3)
    worst = float(np.max(np.abs(nearest - stamps)))
    if worst > tolerance:
        raise TrajectoryError(
            f"{origin}: a timestamp is {worst:.6f} s from the nearest frame time (tolerance {tolerance:.6f} s); "
            "the trajectory does not belong to this sequence's frames")
    return nearest


def format_tum(poses: np.ndarray) -> str:
    """TUM text with full float64 precision (timestamps as the sequence's own values)."""
    return "".join(" ".join(repr(float(value)) for value in row) + "\n" for row in np.asarray(poses).reshape(-1, 8))


@dataclass
class RunRecord:
    """Everything ``run.json`` holds about one run."""

    key: RunKey
    tracker: dict[str, Any]
    parameters: dict[str, Any]
    status: RunnerStatus
    message: str
    inputs: dict[str, Any] = field(default_factory=dict)
    command: list[str] = field(default_factory=list)
    exit_code: int | None = None
    signal: int | None = None
    started_at: str | None = None
    finished_at: str | None = None
    wall_time_s: float | None = None
    peak_rss_bytes: int | None = None
    limits: dict[str, Any] = field(default_factory=dict)
    trajectory: dict[str, Any] | None = None
    diagnostics: dict[str, Any] = field(default_factory=dict)
    # pids of descendants still running when the tracker ended, and of any that survived the runner's kill
    stray_processes: dict[str, list[int]] = field(default_factory=dict)
    # everything that changes the result (runners.run_identity): compared on resume
    identity: dict[str, Any] = field(default_factory=dict)
    files: dict[str, str] = field(default_factory=dict)
    host: dict[str, Any] = field(default_factory=host_info)
    code: dict[str, Any] = field(default_factory=git_code_version)

    def to_json(self) -> dict[str, Any]:
        data = asdict(self)
        data["key"] = self.key.as_dict()
        data["status"] = self.status.value
        data["run_id"] = self.key.run_id
        data["schema"] = SCHEMA
        return data

    @classmethod
    def from_json(cls, data: dict[str, Any], origin: str = "run.json") -> "RunRecord":
        if data.get("schema") != SCHEMA:
            raise ValueError(f"{origin}: schema {data.get('schema')!r} is not {SCHEMA!r}")
        try:
            fields = {name: data[name] for name in cls.__dataclass_fields__ if name in data}
            fields["key"] = RunKey(**data["key"])
            fields["status"] = RunnerStatus(data["status"])
            return cls(**fields)
        except (KeyError, TypeError, ValueError) as error:
            raise ValueError(f"{origin}: not a valid run record ({error})") from error


def load_run_record(run_folder: str | Path) -> RunRecord:
    """Read and validate ``<run_folder>/run.json``; clear error naming the file when it is bad."""
    path = Path(run_folder) / RUN_RECORD_FILE
    try:
        data = json.loads(path.read_text(encoding="utf-8"))
    except FileNotFoundError as error:
        raise FileNotFoundError(f"{path}: no run record (the run is absent or was never finished)") from error
    except json.JSONDecodeError as error:
        raise ValueError(f"{path}: not valid JSON ({error})") from error
    return RunRecord.from_json(data, origin=str(path))


def new_staging_dir(final_dir: str | Path) -> Path:
    """A fresh hidden sibling of ``final_dir`` to build the record in (name holds host and pid)."""
    final_dir = Path(final_dir)
    final_dir.parent.mkdir(parents=True, exist_ok=True)
    tag = f"{socket.gethostname()}-{os.getpid()}-{uuid.uuid4().hex[:8]}"
    staging = final_dir.parent / f".{final_dir.name}{_TEMP_MARK}{tag}"
    staging.mkdir()
    return staging


def write_trajectory(staging: Path, poses: np.ndarray) -> dict[str, Any]:
    """Write ``trajectory.tum`` into the staging folder and describe it for the record."""
    text = format_tum(poses)
    atomic_write_text(staging / TRAJECTORY_FILE, text)
    stamps = np.asarray(poses).reshape(-1, 8)[:, 0]
    return {"file": TRAJECTORY_FILE, "n_poses": int(stamps.size), "sha256": sha256_bytes(text.encode("utf-8")),
            "t_first": float(stamps[0]) if stamps.size else None, "t_last": float(stamps[-1]) if stamps.size else None}


def _fsync_dir(folder: Path) -> None:
    try:
        fd = os.open(folder, os.O_RDONLY)
    except OSError:
        return
    try:
        os.fsync(fd)
    except OSError:
        pass
    finally:
        os.close(fd)


def commit_run(staging: Path, final_dir: str | Path, record: RunRecord, replace: bool = False) -> bool:
    """Hash the staged files, write ``run.json`` last, then rename the staging folder into place.

    Returns False (and discards the staging folder) when a complete record already exists and ``replace`` is
    False: a run is recorded exactly once even if two workers raced on it. With ``replace`` the old record is
    moved aside first, so the final path always holds either a complete record or nothing.
    """
    with COMMIT_LOCK:
        return _commit_locked(staging, Path(final_dir), record, replace)


def _commit_locked(staging: Path, final_dir: Path, record: RunRecord, replace: bool) -> bool:
    record.files = {
        path.relative_to(staging).as_posix(): sha256_file(path)
        for path in sorted(staging.rglob("*")) if path.is_file() and path.name != RUN_RECORD_FILE
    }
    atomic_write_json(staging / RUN_RECORD_FILE, record.to_json())
    _fsync_dir(staging)
    if (final_dir / RUN_RECORD_FILE).is_file() and not replace:
        shutil.rmtree(staging, ignore_errors=True)
        return False
    old = None
    if final_dir.exists():
        old = final_dir.parent / f".{final_dir.name}{_OLD_MARK}{uuid.uuid4().hex[:8]}"
        os.replace(final_dir, old)
    try:
        os.rename(staging, final_dir)
    except OSError:
        if (final_dir / RUN_RECORD_FILE).is_file():  # another worker committed between our check and rename
            shutil.rmtree(staging, ignore_errors=True)
            return False
        raise
    _fsync_dir(final_dir.parent)
    if old is not None:
        shutil.rmtree(old, ignore_errors=True)
    return True


def _owner_alive(name: str) -> bool:
    """Whether the process that owns a temp folder (``.<name>.tmp-<host>-<pid>-<id>``) may still be running."""
    tag = name.split(_TEMP_MARK, 1)[1] if _TEMP_MARK in name else ""
    host_and_pid = tag.rsplit("-", 1)[0]
    host, _, pid_text = host_and_pid.rpartition("-")
    if host != socket.gethostname():
        return True  # another host's (or an unrecognised) temp folder: leave it alone
    if not pid_text.isdigit():
        return False
    try:
        return psutil.Process(int(pid_text)).status() != psutil.STATUS_ZOMBIE  # a killed, unreaped owner is dead
    except psutil.NoSuchProcess:
        return False
    except psutil.Error:
        return True


def temp_prefix(stem: str) -> str:
    """Name prefix of a hidden temp folder owned by this process (``.<stem>.tmp-<host>-<pid>-``; add an id)."""
    return f".{stem}{_TEMP_MARK}{socket.gethostname()}-{os.getpid()}-"


def is_stale_temp_name(name: str) -> bool:
    """Whether a temp folder name made by ``temp_prefix``/``new_staging_dir`` belongs to a process of this
    host that is gone (killed mid-way: its folder is garbage)."""
    return _TEMP_MARK in name and not _owner_alive(name)


def remove_stale_temp_dirs(runs_root: str | Path) -> list[Path]:
    """Delete leftover staging / moved-aside folders whose owner process on this host is gone."""
    removed: list[Path] = []
    root = Path(runs_root)
    if not root.is_dir():
        return removed
    for folder in root.rglob(".*"):
        if not folder.is_dir():
            continue
        if _OLD_MARK in folder.name or is_stale_temp_name(folder.name):
            shutil.rmtree(folder, ignore_errors=True)
            removed.append(folder)
    return removed
