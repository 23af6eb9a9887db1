"""No process outlives the job that started it: a killed or interrupted sweep, an exception in the runner's
wait loop, a tracker that double-forks out of its session or segfaults with a child (issue 14, items 1-3)."""
from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import psutil
import pytest
from fake_trackers import EMBEDDED_FAKE, write_kitti_sequence, write_script

import runners.process_runner as process_runner
from runners.adapters import RunLimits, TrackerSpec
from runners.adapters.runner import run_tracker
from runners.process_runner import run_process
from runners.run_paths import RunKey, run_dir
from runners.run_record import load_run_record
from runners.validation import ParameterError
from runners.vocabulary import RunnerStatus

pytestmark = pytest.mark.slow  # real trackers, the whole archive or process kills: outside the fast loop


def _alive(pid: int) -> bool:
    try:
        return psutil.Process(pid).status() != psutil.STATUS_ZOMBIE
    except psutil.NoSuchProcess:
        return False


def _wait_gone(pids, deadline_s: float) -> list[int]:
    deadline = time.monotonic() + deadline_s
    left = [pid for pid in pids if _alive(pid)]
    while left and time.monotonic() < deadline:
        time.sleep(0.1)
        left = [pid for pid in left if _alive(pid)]
    return left


def _kill_all(pids) -> None:
    for pid in pids:
        try:
            os.kill(pid, signal.SIGKILL)
        except (ProcessLookupError, PermissionError):
            pass


def _wait_for_file(path: Path, deadline_s: float = 30.0) -> str:
    deadline = time.monotonic() + deadline_s
    while time.monotonic() < deadline:
        if path.is_file() and path.read_text().strip():
            return path.read_text()
        time.sleep(0.02)
    raise AssertionError(f"{path} never appeared")


# ------------------------------------------------------------------------------------- item 1: the pool
def _as_foreground_job() -> None:
    """In the sweep's child before exec: SIGINT at its default, as a shell gives the job it runs in the foreground
    (the one a Ctrl-C reaches). A test suite started in the background (``cmd &`` in a script) inherits SIGINT
    ignored, and so would the sweep, which then never sees the interrupt this test sends."""
    signal.signal(signal.SIGINT, signal.SIG_DFL)


def _start_hanging_sweep(tmp_path: Path, workers: int = 2) -> tuple[subprocess.Popen, Path, list[psutil.Process]]:
    seq = write_kitti_sequence(tmp_path / "a", n_frames=4)
    script = write_script(tmp_path / "fake.py", EMBEDDED_FAKE)
    log = tmp_path / "invocations.txt"
    spec = {"variants": [{"path": str(seq), "seq": "a"}],
            "trackers": [{"name": "fake", "kind": "embedded",
                          "options": {"script": str(script), "config": {"mode": "hang", "invocation_log": str(log)}}}],
            "seeds": list(range(6)), "executor": "local", "workers": workers, "timeout_s": 90}
    (tmp_path / "spec.json").write_text(json.dumps(spec))
    with open(tmp_path / "sweep.err", "wb") as err:
        sweep = subprocess.Popen([sys.executable, "-m", "runners.sweep", str(tmp_path / "spec.json"), "--runs-root",
                                  str(tmp_path / "runs"), "--no-progress"], stdout=subprocess.DEVNULL, stderr=err,
                                 start_new_session=True, preexec_fn=_as_foreground_job)
    deadline = time.monotonic() + 90
    while time.monotonic() < deadline:  # every worker is inside a (hanging) tracker run
        if log.is_file() and len(log.read_text().splitlines()) >= workers:
            break
        assert sweep.poll() is None, (tmp_path / "sweep.err").read_text()
        time.sleep(0.05)
    else:
        raise AssertionError("the trackers never started")
    descendants = psutil.Process(sweep.pid).children(recursive=True)  # forkserver, resource tracker, workers, trackers
    assert len(descendants) >= 2 * workers + 1
    return sweep, log, descendants


@pytest.mark.timeout(180)
@pytest.mark.parametrize("how", ["kill-9", "ctrl-c"])
def test_a_killed_or_interrupted_local_sweep_leaves_no_process_and_starts_no_run(tmp_path, how):
    sweep, log, descendants = _start_hanging_sweep(tmp_path)
    pids = [p.pid for p in descendants]
    try:
        os.kill(sweep.pid, signal.SIGKILL if how == "kill-9" else signal.SIGINT)
        sweep.wait(timeout=30)
        left = _wait_gone(pids, 20.0)
        assert left == [], [(p, psutil.Process(p).cmdline()[:3]) for p in left if _alive(p)]
        started = len(log.read_text().splitlines())
        time.sleep(0.5)
        assert len(log.read_text().splitlines()) == started == 2  # no worker took a queued run after the kill
        assert not list((tmp_path / "runs").rglob("run.json"))  # the interrupted runs stay absent
    finally:
        _kill_all([sweep.pid, *pids])


DYING_WORKER = r'''
import sys, threading, time
from pathlib import Path
import runners.process_runner as process_runner
import runners.worker_pool as worker_pool
from runners.adapters import RunLimits, TrackerSpec
from runners.adapters.runner import run_tracker
from runners.run_paths import RunKey

seq, script, log, root = sys.argv[1:5]

def kill_then_linger():  # the dying worker is slow to exit: its main thread sees the tracker die well before
    process_runner.kill_active_processes()
    time.sleep(1.5)

def die_once_started():  # what the watchdog does when the sweep is gone
    while not (Path(log).is_file() and Path(log).read_text().strip()):
        time.sleep(0.02)
    worker_pool._exit_now(3)

worker_pool.kill_active_processes = kill_then_linger
threading.Thread(target=die_once_started, daemon=True).start()
spec = TrackerSpec("fake", "embedded", {"script": script, "config": {"mode": "hang", "invocation_log": log}})
run_tracker(Path(seq), spec, RunKey("a", tracker="fake"), Path(root), limits=RunLimits(timeout_s=60))
print("the killed run was recorded")
'''


@pytest.mark.timeout(120)
def test_a_worker_dying_with_its_sweep_never_records_the_run_it_killed(tmp_path):
    """The race behind a CI failure: the watchdog thread kills the tracker, and the worker's main thread, seeing
    its tracker end by SIGKILL, committed that run as the tracker's crash before the exit came."""
    seq = write_kitti_sequence(tmp_path / "a", n_frames=4)
    script = write_script(tmp_path / "fake.py", EMBEDDED_FAKE)
    (tmp_path / "dying.py").write_text(DYING_WORKER)
    done = subprocess.run([sys.executable, str(tmp_path / "dying.py"), str(seq), str(script),
                           str(tmp_path / "log.txt"), str(tmp_path / "runs")], capture_output=True, text=True,
                          timeout=90, start_new_session=True)
    assert done.returncode == 3, done.stdout + done.stderr
    assert not list((tmp_path / "runs").rglob("run.json"))


GENERATION = r'''
import sys
from runners.corruptions.generate import VariantSpec, generate_variants
from runners.sequence_io import load_sequence

sequence, out = sys.argv[1:3]
generate_variants(load_sequence(sequence), [VariantSpec("glass_blur", 5, out + "/glass"),
                                            VariantSpec("zoom_blur", 5, out + "/zoom")], workers=2, progress=False)
'''


@pytest.mark.timeout(180)
def test_kill_9_of_generation_leaves_no_worker(tmp_path):
    from synthetic_sequence import write_synthetic_sequence

    write_synthetic_sequence(tmp_path / "seq", "kitti", n_frames=120, width=320, height=240)
    (tmp_path / "generate.py").write_text(GENERATION)
    process = subprocess.Popen([sys.executable, str(tmp_path / "generate.py"), str(tmp_path / "seq"),
                                str(tmp_path / "out")], start_new_session=True)
    workers: list[int] = []
    try:
        deadline = time.monotonic() + 90
        while time.monotonic() < deadline and len(workers) < 2:
            assert process.poll() is None, "generation ended before its pool was seen"
            workers = [p.pid for p in psutil.Process(process.pid).children()]
            time.sleep(0.02)
        assert len(workers) >= 2
        os.kill(process.pid, signal.SIGKILL)
        process.wait(timeout=30)
        assert _wait_gone(workers, 20.0) == []
    finally:
        _kill_all([process.pid, *workers])


# ------------------------------------------------------------------------- item 2: every exit path
def _run(tmp_path, code: str, **kwargs):
    return run_process([sys.executable, "-c", code], stdout_path=tmp_path / "out.txt",
                       stderr_path=tmp_path / "err.txt", **kwargs)


@pytest.mark.parametrize("name, value", [("timeout_s", "10 minutes"), ("timeout_s", -5), ("timeout_s", 0),
                                         ("timeout_s", float("nan")), ("timeout_s", True),
                                         ("memory_limit_bytes", -1), ("memory_limit_bytes", "4GB")])
def test_invalid_limits_are_rejected_before_anything_starts(tmp_path, name, value):
    marker = tmp_path / "started"
    with pytest.raises(ParameterError, match=name) as info:
        _run(tmp_path, f"open({str(marker)!r}, 'w').close(); import time; time.sleep(30)", **{name: value})
    assert "finite number > 0" in str(info.value) and "np." not in str(info.value)
    time.sleep(0.3)
    assert not marker.exists()


@pytest.mark.parametrize("error", [KeyboardInterrupt, RuntimeError])
def test_an_exception_in_the_wait_loop_kills_the_whole_group(tmp_path, monkeypatch, error):
    code = ("import subprocess, sys, time; "
            "child = subprocess.Popen([sys.executable, '-c', 'import time; time.sleep(60)']); "
            "import os; print(os.getpid(), child.pid, flush=True); time.sleep(60)")
    real = process_runner._tree_rss

    def interrupt_once_started(processes):
        if (tmp_path / "out.txt").is_file() and (tmp_path / "out.txt").read_text().strip():
            raise error("interrupted in the wait loop")
        return real(processes)

    monkeypatch.setattr(process_runner, "_tree_rss", interrupt_once_started)
    started = time.monotonic()
    with pytest.raises(error):
        _run(tmp_path, code, timeout_s=60)
    pids = [int(p) for p in (tmp_path / "out.txt").read_text().split()]
    try:
        assert _wait_gone(pids, 5.0) == [] and time.monotonic() - started < 30
        assert process_runner._ACTIVE == {}
    finally:
        _kill_all(pids)


# ----------------------------------------------------------------- item 3: escapees and crashes
@pytest.fixture()
def tracker(tmp_path):
    script = write_script(tmp_path / "fake.py", EMBEDDED_FAKE)
    seq = write_kitti_sequence(tmp_path / "seq", n_frames=4)

    def run(mode: str):
        pid_file = tmp_path / f"{mode}.pid"
        spec = TrackerSpec("fake", "embedded", {"script": str(script), "config": {"mode": mode,
                                                                                   "pid_file": str(pid_file)}})
        record = run_tracker(seq, spec, RunKey("tiny", tracker="fake"), tmp_path / mode, limits=RunLimits(timeout_s=60))
        return record, int(pid_file.read_text())
    return run


def test_a_double_forked_setsid_escapee_is_killed_and_the_record_says_so(tracker, tmp_path):
    record, escaped = tracker("escape")
    try:
        assert _wait_gone([escaped], 3.0) == []
        assert record.status is RunnerStatus.OK
        assert record.stray_processes == {"left_running": [escaped], "survived": []}
        assert "1 process(es) the tracker left running were killed" in record.message
        stored = load_run_record(run_dir(tmp_path / "escape", RunKey("tiny", tracker="fake")))
        assert stored.stray_processes == {"left_running": [escaped], "survived": []}
    finally:
        _kill_all([escaped])


def test_a_segfault_with_a_child_left_behind_is_a_crash_record_and_the_child_dies(tracker):
    record, child = tracker("segv_with_child")
    try:
        assert _wait_gone([child], 3.0) == []
        assert record.status is RunnerStatus.CRASH and record.signal == signal.SIGSEGV
        assert record.stray_processes["survived"] == []
    finally:
        _kill_all([child])
