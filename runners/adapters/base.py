"""The tracker adapter interface: build the command line, read the trajectory, classify the outcome."""
from __future__ import annotations

import re
import shutil
import subprocess
from abc import ABC, abstractmethod
from dataclasses import dataclass, field
from enum import Enum
from pathlib import Path
from typing import Any, Mapping

import numpy as np

from runners.errors import SetupError  # noqa: F401 (re-exported: where adapters have always taken it)
from runners.process_runner import ProcessResult
from runners.run_record import TimestampSource, map_to_frame_times, read_raw_trajectory
from runners.sequence_io import Sequence
from runners.vocabulary import RunnerStatus


class AdapterKind(str, Enum):
    """Which adapter runs a tracker; the values are the config strings."""

    ORBSLAM2 = "orbslam2"
    DPVO = "dpvo"
    DROID_SLAM = "droid_slam"
    VSLAMLAB = "vslamlab"
    EMBEDDED = "embedded"
    ORBSLAM3 = "orbslam3"          # ORB-SLAM3 monocular through pyorbslam3 (runners.adapters.orbslam3)


@dataclass(frozen=True)
class TrackerSpec:
    """A tracker as the sweep knows it: its ``tracker=`` name, its adapter and the adapter's options."""

    name: str
    kind: AdapterKind
    options: Mapping[str, Any] = field(default_factory=dict)

    def __post_init__(self) -> None:
        object.__setattr__(self, "kind", AdapterKind(self.kind))
        object.__setattr__(self, "options", dict(self.options))

    def __hash__(self) -> int:
        return hash((self.name, self.kind))


@dataclass
class PreparedRun:
    """An exact command line plus where its trajectory will appear and how it names frames."""

    command: list[str]
    cwd: Path
    raw_trajectory: Path
    timestamp_source: TimestampSource
    frame_times: np.ndarray            # time of each frame the tracker was given, in its own index order
    env: dict[str, str] | None = None
    parameters: dict[str, Any] = field(default_factory=dict)
    keep_files: list[Path] = field(default_factory=list)  # extra tracker outputs copied into the record


# Failure signatures seen in real tracker logs (the authors' archive holds examples of each kind).
_OOM_PATTERNS = (r"CUDA out of memory", r"torch\.(cuda\.)?OutOfMemoryError", r"std::bad_alloc",
                 r"\bMemoryError\b", r"Cannot allocate memory", r"CUBLAS_STATUS_ALLOC_FAILED")
_EXCEPTION_LINE = re.compile(r"^(?:[A-Za-z_][\w.]*)(?:Error|Exception|Interrupt)\b.*$", re.MULTILINE)
_CPP_TERMINATE = re.compile(r"terminate called after throwing an instance of '([^']+)'(?:\s*\n\s*what\(\):\s*(.*))?")
_SEGFAULT = re.compile(r"Segmentation fault|SIGSEGV|core dumped", re.IGNORECASE)


def parse_common_log(text: str) -> dict[str, Any]:
    """Diagnostics every tracker log can show: tracebacks, C++ exceptions, segfaults, out-of-memory."""
    exceptions = _EXCEPTION_LINE.findall(text)
    terminate = _CPP_TERMINATE.search(text)
    return {
        "python_tracebacks": text.count("Traceback (most recent call last)"),
        "last_exception": exceptions[-1].strip() if exceptions else None,
        "cpp_exception": (f"{terminate.group(1)}: {(terminate.group(2) or '').strip()}".rstrip(": ")
                          if terminate else None),
        "segfault": bool(_SEGFAULT.search(text)),
        "out_of_memory": any(re.search(pattern, text) for pattern in _OOM_PATTERNS),
    }


def require_file(path: str | Path | None, what: str, option: str) -> Path:
    """The path of a required tracker file, or ``SetupError`` naming the option to set."""
    if path is None or str(path) == "":
        raise SetupError(f"{what} is not configured: set the tracker option {option!r}")
    resolved = Path(path).expanduser()
    if not resolved.exists():
        raise SetupError(f"{what} not found at {resolved} (tracker option {option!r})")
    return resolved.resolve()


def require_executable(name_or_path: str, what: str, option: str) -> str:
    """An executable given by path or found on PATH, else ``SetupError``."""
    candidate = Path(name_or_path).expanduser()
    if candidate.is_absolute() or "/" in name_or_path:
        if not candidate.is_file():
            raise SetupError(f"{what} not found at {candidate} (tracker option {option!r})")
        return str(candidate.resolve())
    found = shutil.which(name_or_path)
    if found is None:
        raise SetupError(f"{what} {name_or_path!r} is not on PATH (tracker option {option!r})")
    return found


def git_commit_of(path: str | Path) -> str | None:
    """The git commit of the checkout holding ``path``, if it is one (the tracker version)."""
    folder = Path(path)
    folder = folder if folder.is_dir() else folder.parent
    try:
        out = subprocess.run(["git", "-C", str(folder), "rev-parse", "HEAD"], capture_output=True, text=True,
                             timeout=10)
    except (OSError, subprocess.SubprocessError):
        return None
    return out.stdout.strip() if out.returncode == 0 and out.stdout.strip() else None


class TrackerAdapter(ABC):
    """One upstream tracker: how to call it on a sequence and how to read what it returns."""

    kind: AdapterKind

    def __init__(self, spec: TrackerSpec) -> None:
        self.spec = spec
        self.options: dict[str, Any] = dict(spec.options)

    @abstractmethod
    def check_installation(self) -> None:
        """Raise ``SetupError`` if the program, its weights or vocabulary are not where the options say."""

    @abstractmethod
    def prepare(self, sequence: Sequence, work_dir: Path, seed: int) -> PreparedRun:
        """Write the tracker's input files into ``work_dir`` and return the exact command line."""

    # The option naming a path inside the tracker's git checkout (its commit is the version), if any.
    checkout_option: str | None = None
    # Every option name this adapter reads (``version`` is everyone's): any other name is refused, listing these.
    accepted_options: tuple[str, ...] = ("version",)
    # Whether a ``python -m module`` command of this adapter may run as a fork of a warm worker
    # (``runners.process_runner.InProcessEntry``); external programs always start fresh.
    warm_start: bool = False
    # Whether the same input and seed give the same trajectory bytes: only then is an identical repeat no new
    # attempt (analysis.live.repeats); a multi-threaded system (ORB-SLAM3) or an unknown program is not.
    deterministic: bool = False

    def warm_modules(self) -> tuple[str, ...]:
        """Modules a warm worker imports once before its first run (none: nothing to warm)."""
        return ()

    def version(self) -> str | None:
        """The tracker's version or commit (option ``version`` wins over a detected git commit)."""
        if self.options.get("version"):
            return str(self.options["version"])
        path = self.options.get(self.checkout_option) if self.checkout_option else None
        return git_commit_of(path) if path and Path(path).exists() else None

    def parse_log(self, text: str) -> dict[str, Any]:
        """Diagnostics from the combined stdout + stderr; adapters add their tracker's own signals."""
        return parse_common_log(text)

    def ended_normally(self, diagnostics: dict[str, Any]) -> bool:
        """Whether the log shows the tracker reached its normal end (used when it then crashed on exit)."""
        return False

    def read_trajectory(self, prepared: PreparedRun) -> np.ndarray | None:
        """The (N, 8) TUM poses stamped with the sequence's own frame times; None if no file was written."""
        if not prepared.raw_trajectory.is_file():
            return None
        raw = read_raw_trajectory(prepared.raw_trajectory)
        if raw.shape[0] == 0:
            return raw
        poses = raw.copy()
        poses[:, 0] = map_to_frame_times(raw[:, 0], prepared.frame_times, prepared.timestamp_source,
                                         origin=str(prepared.raw_trajectory))
        return poses


def classify(result: ProcessResult | None, diagnostics: dict[str, Any], poses: np.ndarray | None,
             trajectory_error: str | None, ended_normally: bool) -> tuple[RunnerStatus, str]:
    """Status and message of a finished process from its exit, its log and its trajectory.

    ``result`` is None when only recorded outputs exist (an imported archive run, exit code unknown).
    """
    n_poses = 0 if poses is None else int(poses.shape[0])
    detail = diagnostics.get("cpp_exception") or diagnostics.get("last_exception")
    if result is not None and result.timed_out:
        return RunnerStatus.TIMEOUT, f"killed after the wall-clock limit ({result.wall_time_s:.1f} s)"
    if result is not None and result.memory_exceeded:
        return RunnerStatus.KILLED_MEMORY, f"killed at the memory limit (peak {result.peak_rss_bytes / 2**20:.0f} MiB)"
    exit_code = None if result is None else result.exit_code
    failed = result is not None and (result.exit_code != 0 or result.signal is not None)
    if failed and diagnostics.get("out_of_memory"):
        return RunnerStatus.KILLED_MEMORY, f"out of memory: {detail or 'allocation failure in the log'}"
    if trajectory_error is not None:
        return RunnerStatus.CRASH, f"unusable trajectory: {trajectory_error}"
    if failed:
        how = f"signal {result.signal}" if result.signal is not None else f"exit code {exit_code}"
        if n_poses > 0 and ended_normally:
            return RunnerStatus.OK, f"{n_poses} poses; the tracker finished, then ended with {how} on shutdown"
        kept = f"; it left a trajectory of {n_poses} poses" if n_poses else ""
        return RunnerStatus.CRASH, f"tracker ended with {how}" + (f" ({detail})" if detail else "") + kept
    if result is None and n_poses == 0 and (diagnostics.get("cpp_exception") or diagnostics.get("segfault")):
        return RunnerStatus.CRASH, f"no trajectory; the log shows a crash ({detail or 'segmentation fault'})"
    if result is None and n_poses == 0 and diagnostics.get("out_of_memory"):
        return RunnerStatus.KILLED_MEMORY, "no trajectory; the log shows an out-of-memory error"
    if n_poses == 0:
        return RunnerStatus.EMPTY, "the tracker ended normally but returned no pose" + (
            "" if poses is not None else " (no trajectory file)")
    return RunnerStatus.OK, f"{n_poses} poses"
