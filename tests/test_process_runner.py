"""Subprocess runner: exit codes, wall-clock timeout, memory limit, logs, peak memory, launch errors."""
from __future__ import annotations

import sys
import time

import psutil

from runners.process_runner import MemoryLimitMode, run_process


def _run(tmp_path, code: str, **kwargs):
    return run_process([sys.executable, "-c", code], stdout_path=tmp_path / "out.txt",
                       stderr_path=tmp_path / "err.txt", **kwargs)


def test_exit_code_and_logs_captured(tmp_path):
    result = _run(tmp_path, "import sys; print('to stdout'); print('to stderr', file=sys.stderr); sys.exit(3)")
    assert result.exit_code == 3 and result.signal is None and not result.killed_by_runner
    assert (tmp_path / "out.txt").read_text() == "to stdout\n"
    assert (tmp_path / "err.txt").read_text() == "to stderr\n"
    assert result.wall_time_s > 0 and result.peak_rss_bytes > 1_000_000


def test_timeout_kills_the_whole_tree(tmp_path):
    code = ("import subprocess, sys, time; "
            "child = subprocess.Popen([sys.executable, '-c', 'import time; time.sleep(60)']); "
            "print(child.pid, flush=True); time.sleep(60)")
    started = time.monotonic()
    result = _run(tmp_path, code, timeout_s=1.0)
    assert result.timed_out and result.exit_code is None and result.signal is not None
    assert time.monotonic() - started < 10
    child_pid = int((tmp_path / "out.txt").read_text().split()[0])
    time.sleep(0.2)
    assert not psutil.pid_exists(child_pid) or psutil.Process(child_pid).status() == psutil.STATUS_ZOMBIE


def test_memory_limit_by_rss_polling(tmp_path):
    code = "import time; blocks = []\nwhile True:\n    blocks.append(b'x' * (20 * 2**20)); time.sleep(0.01)"
    result = _run(tmp_path, code, memory_limit_bytes=150 * 2**20, timeout_s=30)
    assert result.memory_exceeded and not result.timed_out
    assert result.peak_rss_bytes > 150 * 2**20


def test_memory_limit_by_rlimit_as_makes_allocation_fail(tmp_path):
    code = "x = b'x' * (600 * 2**20)"
    result = _run(tmp_path, code, memory_limit_bytes=300 * 2**20, memory_mode=MemoryLimitMode.RLIMIT_AS,
                  timeout_s=30)
    assert result.exit_code == 1 and "MemoryError" in (tmp_path / "err.txt").read_text()


def test_absent_binary_is_a_launch_error(tmp_path):
    result = run_process([str(tmp_path / "no_such_tracker")], stdout_path=tmp_path / "o", stderr_path=tmp_path / "e")
    assert result.exit_code is None and "cannot start" in result.launch_error


def test_a_popen_in_another_thread_does_not_reap_our_child(tmp_path):
    """Every new Popen reaps the children of Popen objects dropped while running; a run's child must stay its
    own until run_process reaps it (Dask runs sweeps in threads: this was NOT_RECORDED, 'No child processes')."""
    import subprocess
    import threading

    results = {}
    runner = threading.Thread(target=lambda: results.update(r=run_process(
        [sys.executable, "-c", "pass"], stdout_path=tmp_path / "o", stderr_path=tmp_path / "e", timeout_s=30)))
    runner.start()
    while runner.is_alive():  # each start-up reaps every dropped Popen's exited child, as another thread's would
        subprocess.Popen(["true"]).wait()
    runner.join(30)
    assert results["r"].exit_code == 0 and results["r"].launch_error is None
