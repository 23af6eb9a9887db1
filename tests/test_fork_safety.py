"""A warm worker never forks a run's child while a native thread pool runs in it (runners.fork_safety).

The failure this guards against was seen in a cold build: ORB-SLAM3's vocabulary was built inside a warm worker,
OpenCV started its thread pool there, and the next run forked from that worker hung in ``cv2.setNumThreads``
until its 300 s timeout: a clean ORB-SLAM3 run recorded as TIMEOUT. Each case runs in a fresh interpreter, so
that neither the pool nor the thread setting leaks into the test process."""
from __future__ import annotations

import json
import subprocess
import sys
import textwrap
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]

# A run's module: it reports the OpenCV thread count it started with, then does what tracker_cli does first.
CHILD = textwrap.dedent('''
    import cv2, numpy as np

    def main(argv=None):
        print(f"started_with={cv2.getNumThreads()}", flush=True)
        cv2.setNumThreads(1)
        image = (np.random.default_rng(1).random((240, 320)) * 255).astype(np.uint8)
        cv2.ORB_create(500).detectAndCompute(image, None)
        print("done", flush=True)
        return 0

    if __name__ == "__main__":
        raise SystemExit(main())
''')

# The worker: OpenCV on 2 threads (a pool even on one core), the warm worker's preload, what the case says, ORB
# work as the vocabulary build does it, then one run through run_process with the fork entry.
WORKER = textwrap.dedent('''
    import json, sys
    import cv2, numpy as np
    cv2.setNumThreads(2)
    from runners import process_runner
    from runners.fork_safety import fork_is_safe
    from runners.sweep import preload

    case, folder = sys.argv[1], sys.argv[2]
    preload(("runners.trackers.tracker_cli",))  # what a warm worker does once its imports are done
    if case == "pool_after_hold":
        cv2.setNumThreads(2)  # some code in the worker lets OpenCV start its pool after all
    forked = []
    real_fork = process_runner._fork_entry
    process_runner._fork_entry = lambda *a, **k: forked.append(1) or real_fork(*a, **k)
    image = (np.random.default_rng(0).random((480, 640)) * 255).astype(np.uint8)
    for _ in range(3):
        cv2.ORB_create(2000).detectAndCompute(image, None)
    safe = fork_is_safe()
    result = process_runner.run_process(
        [sys.executable, "-m", "fod_fork_child"], stdout_path=f"{folder}/out.txt", stderr_path=f"{folder}/err.txt",
        timeout_s=60, entry=process_runner.InProcessEntry("fod_fork_child", ()))
    print(json.dumps({"safe": safe, "forked": bool(forked), "timed_out": result.timed_out,
                      "exit_code": result.exit_code, "wall_s": result.wall_time_s}))
''')


def _worker(tmp_path: Path, case: str) -> tuple[dict, str]:
    (tmp_path / "fod_fork_child.py").write_text(CHILD, encoding="utf-8")
    env = {"PATH": "/usr/bin:/bin", "PYTHONPATH": f"{tmp_path}:{ROOT}", "HOME": str(tmp_path)}
    done = subprocess.run([sys.executable, "-c", WORKER, case, str(tmp_path)], capture_output=True, text=True,
                          timeout=120, env=env, cwd=tmp_path)
    assert done.returncode == 0, done.stderr
    outcome = {**json.loads(done.stdout.strip().splitlines()[-1]), "stderr": done.stderr}
    return outcome, (tmp_path / "out.txt").read_text(encoding="utf-8")


def test_a_warm_worker_keeps_opencv_single_threaded_and_its_forked_run_finishes(tmp_path):
    outcome, out = _worker(tmp_path, "warm_worker")
    assert outcome["safe"] and outcome["forked"], outcome  # no pool started: the run was a fork
    assert "native threads appeared" not in outcome["stderr"]
    assert not outcome["timed_out"] and outcome["exit_code"] == 0, outcome
    # the child starts with the worker's own count from before the hold, as a fresh interpreter would
    assert "started_with=2" in out and "done" in out


def test_a_worker_in_which_a_native_pool_appeared_starts_the_run_fresh_instead_of_forking(tmp_path):
    outcome, out = _worker(tmp_path, "pool_after_hold")
    if outcome["safe"]:
        pytest.skip("this OpenCV started no thread pool for ORB on 2 threads: nothing to guard against here")
    assert not outcome["forked"], outcome
    assert not outcome["timed_out"] and outcome["exit_code"] == 0, outcome
    assert "done" in out
    assert "native threads appeared after its imports" in outcome["stderr"]  # said, once
