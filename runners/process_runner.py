"""Run one command as a subprocess under a wall-clock and memory limit; capture logs, wall time, peak memory."""
from __future__ import annotations

import ctypes
import importlib
import math
import os
import resource
import select
import signal
import subprocess
import sys
import time
import traceback
import uuid
from dataclasses import dataclass, field
from enum import Enum
from pathlib import Path
from typing import Mapping, Sequence

import psutil

from runners.fork_safety import fork_is_safe, refuse_fork_once, restore_in_child
from runners.run_record import utc_now
from runners.validation import ParameterError, positive_number

_PR_SET_PDEATHSIG = 1
RUN_TOKEN_VAR = "FOD_RUN_TOKEN"  # set in every tracker's environment: finds descendants that left its session


class MemoryLimitMode(str, Enum):
    """How the memory limit is enforced."""

    RSS_POLL = "rss_poll"    # poll the resident memory of the whole process tree; kill the tree above the limit
    RLIMIT_AS = "rlimit_as"  # also cap the address space (breaks CUDA programs, which reserve huge virtual memory)


@dataclass
class StrayProcesses:
    """Descendants still running when the tracker ended (or was killed), and those the kill did not end."""

    left_running: list[int] = field(default_factory=list)
    survived: list[int] = field(default_factory=list)

    def as_dict(self) -> dict[str, list[int]]:
        return {"left_running": list(self.left_running), "survived": list(self.survived)}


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
    stray_processes: StrayProcesses = field(default_factory=StrayProcesses)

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
            limit = int(memory_limit_bytes)
            resource.setrlimit(resource.RLIMIT_AS, (limit, limit))
    return preexec


@dataclass(frozen=True)
class InProcessEntry:
    """A tracker command line ``python -m <module> <argv...>`` as the module's ``main(argv) -> int``.

    Why: a fresh interpreter per run spends about a second importing cv2, numpy and scipy before the first
    frame (more than a whole flow_vo run of 60 frames). A warm pool worker imports them once and forks one
    child per run: the child is still its own process in its own session under the same limits, so a
    segfault, a timeout or a memory kill ends that run only (recorded as today), and the worker goes on.
    """

    module: str
    argv: tuple[str, ...]

    @classmethod
    def of_command(cls, command: Sequence[str]) -> "InProcessEntry | None":
        """The entry of ``[this python, -m, module, args...]``; None for any other command (another
        interpreter, a script, a native program: those always start fresh)."""
        parts = [str(part) for part in command]
        if len(parts) < 3 or parts[1] != "-m" or not _same_interpreter(parts[0]):
            return None
        return cls(parts[2], tuple(parts[3:]))


def _same_interpreter(python: str) -> bool:
    try:
        return python == sys.executable or os.path.samefile(python, sys.executable)
    except OSError:
        return False


def _child_main(entry: InProcessEntry, out_fd: int, err_fd: int, cwd, env: Mapping[str, str], preexec) -> None:
    """In the forked child: become what ``subprocess.Popen(command, start_new_session=True)`` would have
    started (own session, stdio on the run's files, its cwd and environment, default signal handling),
    run the module's ``main`` and exit with its code; never returns into the parent's code."""
    code = 1
    try:
        os.setsid()
        preexec()
        for number in (signal.SIGTERM, signal.SIGHUP, signal.SIGCHLD):
            signal.signal(number, signal.SIG_DFL)
        signal.signal(signal.SIGINT, signal.default_int_handler)
        devnull = os.open(os.devnull, os.O_RDONLY)
        for source, target in ((devnull, 0), (out_fd, 1), (err_fd, 2)):
            os.dup2(source, target)
        os.closerange(3, os.sysconf("SC_OPEN_MAX"))  # the worker's pool pipes are not the run's (Popen closes them too)
        sys.stdin = open(0, closefd=False)  # noqa: SIM115 - the child's own stdio, closed by os._exit
        sys.stdout = open(1, "w", encoding="utf-8", errors="backslashreplace", closefd=False)  # noqa: SIM115
        sys.stderr = open(2, "w", encoding="utf-8", errors="backslashreplace", buffering=1, closefd=False)  # noqa: SIM115
        if cwd is not None:
            os.chdir(cwd)
        os.environ.clear()
        os.environ.update(env)
        restore_in_child()
        _ACTIVE.clear()
        sys.argv = [entry.module, *entry.argv]
        code = importlib.import_module(entry.module).main(list(entry.argv))
    except SystemExit as stop:  # argparse's exit 2, or a main that raises SystemExit
        code = stop.code if isinstance(stop.code, int) else (0 if stop.code is None else 1)
        if not isinstance(stop.code, (int, type(None))):
            print(stop.code, file=sys.stderr)
    except BaseException:  # what the interpreter would print for an uncaught exception, then exit code 1
        traceback.print_exc()
        code = 1
    finally:
        for stream in (sys.stdout, sys.stderr):
            try:
                stream.flush()
            except (OSError, ValueError):
                pass
        os._exit(int(code or 0) & 0xFF)


def _fork_entry(entry: InProcessEntry, out_fd: int, err_fd: int, cwd, env: Mapping[str, str], preexec) -> int:
    """Fork a child running ``entry`` (see ``_child_main``); the parent gets its pid."""
    for stream in (sys.stdout, sys.stderr):  # nothing buffered here may be written twice by the child
        try:
            stream.flush()
        except (OSError, ValueError, AttributeError):
            pass
    pid = os.fork()
    if pid == 0:
        _child_main(entry, out_fd, err_fd, cwd, env, preexec)
    return pid


def _exit_waiter(pid: int) -> int | None:
    """A pidfd of the child (readable once it has exited), or None where the kernel has none: the wait loop
    then wakes when a run ends instead of up to one poll interval later (many short runs add that up)."""
    try:
        return os.pidfd_open(pid)
    except (AttributeError, OSError):
        return None


def _pause(exit_fd: int | None, seconds: float) -> None:
    if exit_fd is None:
        time.sleep(seconds)
    else:
        select.select([exit_fd], [], [], seconds)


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


def _tagged(token: str) -> list[psutil.Process]:
    """Live processes whose environment carries this run's token: every descendant, even one that left the
    session (a double fork plus ``setsid``) and was re-parented to init."""
    me = os.getpid()
    found = []
    for process in psutil.process_iter():
        if process.pid == me:
            continue
        try:
            if process.environ().get(RUN_TOKEN_VAR) == token and _alive(process):
                found.append(process)
        except psutil.Error:  # another user's process, or gone meanwhile
            continue
    return found


def _exited(pid: int) -> bool:
    """Whether the child has exited, without reaping it (its zombie keeps the process group id reserved)."""
    try:
        return os.waitid(os.P_PID, pid, os.WEXITED | os.WNOHANG | os.WNOWAIT) is not None
    except ChildProcessError:
        return True


# Process groups of the trackers this process is running now, with their tokens (for kill_active_processes).
_ACTIVE: dict[int, str] = {}


def kill_active_processes() -> None:
    """SIGKILL every tracker this process is running, with all its descendants (used by a pool worker whose
    sweep died, or that is told to stop, just before it exits)."""
    for pid, token in list(_ACTIVE.items()):
        try:
            os.killpg(pid, signal.SIGKILL)
        except (ProcessLookupError, PermissionError):
            pass
        for process in _tagged(token):
            try:
                process.kill()
            except psutil.Error:
                pass


def _end_group(pid: int, token: str, known: list[psutil.Process], grace_s: float) -> StrayProcesses:
    """Kill what is left of the tracker's group and of its tagged descendants; say what was left and survived."""
    strays = {p.pid: p for p in (*known[1:], *_tagged(token)) if p.pid != pid and _alive(p)}
    if strays or not _exited(pid):
        _kill_tree(pid, [*known[:1], *strays.values()], grace_s)
    else:
        try:  # members of the group that were never seen as descendants
            os.killpg(pid, signal.SIGKILL)
        except (ProcessLookupError, PermissionError):
            pass
    deadline = time.monotonic() + 2.0
    survivors = [p for p in strays.values() if _alive(p)]
    while survivors and time.monotonic() < deadline:
        time.sleep(0.05)
        survivors = [p for p in survivors if _alive(p)]
    return StrayProcesses(left_running=sorted(strays), survived=sorted(p.pid for p in survivors))


def _check_limits(timeout_s, memory_limit_bytes, poll_interval_s, kill_grace_s) -> None:
    """Reject a limit of the wrong type or sign before anything starts (a tracker never runs unlimited)."""
    positive_number("timeout_s", timeout_s)
    positive_number("memory_limit_bytes", memory_limit_bytes)
    positive_number("poll_interval_s", poll_interval_s, optional=False)
    if isinstance(kill_grace_s, bool) or not isinstance(kill_grace_s, (int, float)) or not 0 <= kill_grace_s < math.inf:
        raise ParameterError("kill_grace_s", "a finite number >= 0", kill_grace_s)


def run_process(command: Sequence[str], *, stdout_path: str | Path, stderr_path: str | Path,
                cwd: str | Path | None = None, env: Mapping[str, str] | None = None,
                timeout_s: float | None = None, memory_limit_bytes: int | None = None,
                memory_mode: MemoryLimitMode = MemoryLimitMode.RSS_POLL, poll_interval_s: float = 0.05,
                kill_grace_s: float = 2.0, entry: "InProcessEntry | None" = None) -> ProcessResult:
    """Run ``command`` (no shell) in its own session with stdout/stderr going to files.

    With ``entry`` (the same command as a Python module's ``main(argv)``), the process is a fork of this one
    instead of a fresh interpreter: no interpreter start, no imports (see ``InProcessEntry``); everything
    below (session, limits, kills, exit code or signal, ``ru_maxrss``) is the same. While a library's own
    threads run in this process a fork is not safe (``runners.fork_safety``): the command then starts fresh.

    The process tree is killed at ``timeout_s`` seconds of wall time (``timed_out``) or when the summed RSS of
    the tree exceeds ``memory_limit_bytes`` (``memory_exceeded``). Peak memory is the larger of the polled tree
    RSS and the kernel's ``ru_maxrss`` of the reaped child. A command that cannot be started (absent binary,
    no permission) gives ``launch_error`` and no exit code. Limits of the wrong type or sign raise
    ``ParameterError`` before anything starts.

    On every way out (normal exit, limit, an exception or Ctrl-C in the wait loop) the whole process group
    is killed, and so is every descendant that left it (found by a token in its environment);
    ``stray_processes`` says which were still running and whether any survived the kill.
    """
    _check_limits(timeout_s, memory_limit_bytes, poll_interval_s, kill_grace_s)
    if entry is not None and not fork_is_safe():
        entry = None  # a library's threads are running here: a fork could copy their locks held (fork_safety)
        refuse_fork_once()
    command = [str(part) for part in command]
    stdout_path, stderr_path = Path(stdout_path), Path(stderr_path)
    stdout_path.parent.mkdir(parents=True, exist_ok=True)
    stderr_path.parent.mkdir(parents=True, exist_ok=True)
    token = uuid.uuid4().hex
    child_env = {**(os.environ if env is None else env), RUN_TOKEN_VAR: token}
    started_at, start = utc_now(), time.monotonic()
    preexec = _make_preexec(memory_limit_bytes, memory_mode)
    with open(stdout_path, "wb") as out, open(stderr_path, "wb") as err:
        popen = None  # held until the child is reaped here: see the end of this block
        try:
            if entry is not None:
                pid = _fork_entry(entry, out.fileno(), err.fileno(), cwd, child_env, preexec)
            else:
                popen = subprocess.Popen(command, stdout=out, stderr=err, stdin=subprocess.DEVNULL, cwd=cwd,
                                         env=child_env, start_new_session=True, preexec_fn=preexec)
                pid = popen.pid
        except (OSError, subprocess.SubprocessError) as error:
            return ProcessResult(command, None, None, False, False, 0.0, 0, started_at, utc_now(), stdout_path,
                                 stderr_path, launch_error=f"cannot start {command[0]!r}: {error}")
        _ACTIVE[pid] = token
        peak, timed_out, memory_exceeded, status, rusage = 0, False, False, None, None
        known: list[psutil.Process] = []
        exit_fd = _exit_waiter(pid)
        try:
            try:
                root = psutil.Process(pid)
            except psutil.Error:
                root = None
            while not _exited(pid):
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
                    break
                _pause(exit_fd, poll_interval_s)
        finally:  # also on an exception or KeyboardInterrupt: nothing of the tracker may run on
            if exit_fd is not None:
                os.close(exit_fd)
            strays = _end_group(pid, token, known, 0.2 if not (timed_out or memory_exceeded) else kill_grace_s)
            _, status, rusage = os.wait4(pid, 0)
            returncode = os.waitstatus_to_exitcode(status)
            _ACTIVE.pop(pid, None)
            if popen is not None:
                # A Popen dropped while its child runs joins subprocess's list of children to reap, and the next
                # Popen in any thread reaps it (waitpid): this wait4 then failed with ChildProcessError when
                # runs share a process (Dask threads). Holding it and marking it reaped keeps the child ours.
                popen.returncode = returncode
    wall = time.monotonic() - start
    peak = max(peak, int(rusage.ru_maxrss) * 1024 if rusage is not None else 0)
    exit_code = returncode if returncode >= 0 else None
    signal_number = -returncode if returncode < 0 else None
    return ProcessResult(command, exit_code, signal_number, timed_out, memory_exceeded, wall, peak, started_at,
                         utc_now(), stdout_path, stderr_path, stray_processes=strays)
