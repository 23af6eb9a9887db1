"""Run one command as a subprocess under a wall-clock and memory limit; capture logs, wall time, peak memory."""
from __future__ import annotations

import ctypes
import os
import resource
import signal
import subprocess
import sys
import time
from dataclasses import dataclass
from enum import Enum
from pathlib import Path
from typing import Mapping, Sequence

import psutil

from runners.run_record import utc_now

_PR_SET_PDEATHSIG = 1


class MemoryLimitMode(str, Enum):
    """How the memory limit is enforced."""

    RSS_POLL = "rss_poll"    # poll the resident memory of the whole process tree; kill the tree above the limit
    RLIMIT_AS = "rlimit_as"  # also cap the address space (breaks CUDA programs, which reserve huge virtual memory)


@dataclass
class ProcessResult:
    """What happened to one subprocess."""

    command: list[str]
    exit_code: int | None
    signal: int | None
    timed_out: bool
    memory_exceeded: bool
    wall_time_s: float
    peak_rss_bytes: int
    started_at: str
    finished_at: str
    stdout_path: Path
    stderr_path: Path
    launch_error: str | None = None

    @property
    def killed_by_runner(self) -> bool:
        return self.timed_out or self.memory_exceeded


def _make_preexec(memory_limit_bytes: int | None, mode: MemoryLimitMode):
    def preexec() -> None:
        if sys.platform.startswith("linux"):
            try:  # the tracker dies with the worker that started it (no orphans after a kill -9 of the sweep)
                ctypes.CDLL("libc.so.6", use_errno=True).prctl(_PR_SET_PDEATHSIG, signal.SIGKILL)
            except OSError:
                pass
        if memory_limit_bytes and mode is MemoryLimitMode.RLIMIT_AS:
            resource.setrlimit(resource.RLIMIT_AS, (memory_limit_bytes, memory_limit_bytes))
    return preexec


def _tree(root: psutil.Process) -> list[psutil.Process]:
    try:
        return [root, *root.children(recursive=True)]
    except psutil.Error:
        return []


def _tree_rss(processes: list[psutil.Process]) -> int:
    total = 0
    for process in processes:
        try:
            total += process.memory_info().rss
        except psutil.Error:
            continue
    return total


def _kill_tree(pid: int, processes: list[psutil.Process], grace_s: float) -> None:
    """SIGTERM the session and every known descendant, then SIGKILL what is left after ``grace_s``."""
    for sig in (signal.SIGTERM, signal.SIGKILL):
        try:
            os.killpg(pid, sig)
        except (ProcessLookupError, PermissionError):
            pass
        for process in processes:
            try:
                process.send_signal(sig)
            except psutil.Error:
                pass
        if sig is signal.SIGTERM:
            deadline = time.monotonic() + grace_s
            while time.monotonic() < deadline:
                if not any(_alive(process) for process in processes):
                    return
                time.sleep(0.05)


def _alive(process: psutil.Process) -> bool:
    try:
        return process.is_running() and process.status() != psutil.STATUS_ZOMBIE
    except psutil.Error:
        return False


def run_process(command: Sequence[str], *, stdout_path: str | Path, stderr_path: str | Path,
                cwd: str | Path | None = None, env: Mapping[str, str] | None = None,
                timeout_s: float | None = None, memory_limit_bytes: int | None = None,
                memory_mode: MemoryLimitMode = MemoryLimitMode.RSS_POLL, poll_interval_s: float = 0.05,
                kill_grace_s: float = 2.0) -> ProcessResult:
    """Run ``command`` (no shell) in its own session with stdout/stderr going to files.

    The process tree is killed at ``timeout_s`` seconds of wall time (``timed_out``) or when the summed RSS of
    the tree exceeds ``memory_limit_bytes`` (``memory_exceeded``). Peak memory is the larger of the polled tree
    RSS and the kernel's ``ru_maxrss`` of the reaped child. A command that cannot be started (absent binary,
    no permission) gives ``launch_error`` and no exit code.
    """
    command = [str(part) for part in command]
    stdout_path, stderr_path = Path(stdout_path), Path(stderr_path)
    stdout_path.parent.mkdir(parents=True, exist_ok=True)
    stderr_path.parent.mkdir(parents=True, exist_ok=True)
    started_at, start = utc_now(), time.monotonic()
    with open(stdout_path, "wb") as out, open(stderr_path, "wb") as err:
        try:
            popen = subprocess.Popen(command, stdout=out, stderr=err, stdin=subprocess.DEVNULL, cwd=cwd,
                                     env=dict(env) if env is not None else None, start_new_session=True,
                                     preexec_fn=_make_preexec(memory_limit_bytes, memory_mode))
        except (OSError, subprocess.SubprocessError) as error:
            return ProcessResult(command, None, None, False, False, 0.0, 0, started_at, utc_now(), stdout_path,
                                 stderr_path, launch_error=f"cannot start {command[0]!r}: {error}")
        pid = popen.pid
        try:
            root = psutil.Process(pid)
        except psutil.Error:
            root = None
        peak, timed_out, memory_exceeded, status, rusage = 0, False, False, None, None
        known: list[psutil.Process] = []
        while True:
            waited, status, rusage = os.wait4(pid, os.WNOHANG)
            if waited == pid:
                break
            if root is not None:
                known = _tree(root) or known
                peak = max(peak, _tree_rss(known))
            elapsed = time.monotonic() - start
            if timeout_s is not None and elapsed > timeout_s:
                timed_out = True
            elif memory_limit_bytes is not None and peak > memory_limit_bytes:
                memory_exceeded = True
            if timed_out or memory_exceeded:
                _kill_tree(pid, known, kill_grace_s)
                _, status, rusage = os.wait4(pid, 0)
                break
            time.sleep(poll_interval_s)
        popen.returncode = os.waitstatus_to_exitcode(status)
        if known:  # grandchildren left behind by a tracker that exited: do not let them run on
            leftovers = [p for p in known[1:] if _alive(p)]
            if leftovers:
                _kill_tree(pid, leftovers, 0.2)
    wall = time.monotonic() - start
    peak = max(peak, int(rusage.ru_maxrss) * 1024 if rusage is not None else 0)
    exit_code = popen.returncode if popen.returncode >= 0 else None
    signal_number = -popen.returncode if popen.returncode < 0 else None
    return ProcessResult(command, exit_code, signal_number, timed_out, memory_exceeded, wall, peak, started_at,
                         utc_now(), stdout_path, stderr_path)
