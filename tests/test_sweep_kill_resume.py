"""A sweep killed with SIGKILL mid-way resumes: no finished run lost or duplicated, no partial run taken."""
from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from collections import Counter

import pytest
from fake_trackers import EMBEDDED_FAKE, write_kitti_sequence, write_script

from runners.run_paths import RUN_RECORD_FILE, iter_complete_runs
from runners.run_record import load_run_record, read_raw_trajectory
from runners.vocabulary import RunnerStatus

pytestmark = pytest.mark.slow  # real trackers, the whole archive or process kills: outside the fast loop

N_SEEDS = 6


def _start(spec_path, runs_root) -> subprocess.Popen:
    return subprocess.Popen([sys.executable, "-m", "runners.sweep", str(spec_path), "--runs-root", str(runs_root),
                             "--no-progress"], stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                            start_new_session=True)


def _complete_records(runs_root) -> dict[str, bytes]:
    return {key.run_id: (folder / RUN_RECORD_FILE).read_bytes() for key, folder in iter_complete_runs(runs_root)}


def _kill_when(runs_root, process: subprocess.Popen, at_least: int, deadline_s: float = 60.0) -> None:
    deadline = time.monotonic() + deadline_s
    while len(_complete_records(runs_root)) < at_least and time.monotonic() < deadline:
        assert process.poll() is None, process.stderr.read().decode()
        time.sleep(0.02)
    os.killpg(process.pid, signal.SIGKILL)  # the sweep, its pool workers and their trackers, all at once
    process.wait()


def test_sigkill_mid_sweep_then_resume_runs_each_exactly_once(tmp_path):
    seq_a = write_kitti_sequence(tmp_path / "a", n_frames=5)
    seq_b = write_kitti_sequence(tmp_path / "b", n_frames=5)
    script = write_script(tmp_path / "fake.py", EMBEDDED_FAKE)
    log = tmp_path / "invocations.txt"
    runs_root = tmp_path / "runs"
    spec = {"variants": [{"path": str(seq_a), "seq": "a"}, {"path": str(seq_b), "seq": "b", "corruption": "fog",
                                                             "severity": 2}],
            "trackers": [{"name": "fake", "kind": "embedded",
                          "options": {"script": str(script), "config": {"sleep_s": 0.25, "invocation_log": str(log)}}}],
            "seeds": list(range(N_SEEDS)), "executor": "local", "workers": 2, "timeout_s": 60}
    spec_path = tmp_path / "spec.json"
    spec_path.write_text(json.dumps(spec))
    total = 2 * N_SEEDS

    first = _start(spec_path, runs_root)
    _kill_when(runs_root, first, at_least=2)
    after_first_kill = _complete_records(runs_root)
    assert 2 <= len(after_first_kill) < total

    second = _start(spec_path, runs_root)  # killed again while resuming
    _kill_when(runs_root, second, at_least=len(after_first_kill) + 2)
    after_second_kill = _complete_records(runs_root)
    for run_id, data in after_first_kill.items():
        assert after_second_kill[run_id] == data  # finished runs were skipped, not redone

    third = _start(spec_path, runs_root)
    out, err = third.communicate(timeout=120)
    assert third.returncode == 0, err.decode()
    summary = json.loads(out.decode().strip().splitlines()[-1])
    assert summary["runs"] == total and summary["status_counts"] == {"OK": total}

    final = _complete_records(runs_root)
    assert len(final) == total
    for run_id, data in after_second_kill.items():
        assert final[run_id] == data
    for key, folder in iter_complete_runs(runs_root):
        record = load_run_record(folder)
        assert record.status is RunnerStatus.OK and record.key == key
        assert read_raw_trajectory(folder / "trajectory.tum").shape == (5, 8)
        assert sorted(p.name for p in folder.iterdir()) == ["run.json", "stderr.txt", "stdout.txt", "tracker_output",
                                                            "trajectory.tum"]
    assert [p for p in runs_root.rglob(".*")] == []  # interrupted staging folders were cleaned up
    starts = Counter(log.read_text().splitlines())

    def started(run_id: str) -> int:
        seq, seed = run_id.split("/")[0].split("=")[1], run_id.split("seed=")[1]
        return starts[f"{seq} {seed}"]

    for run_id in final:  # a run is started again only if a kill interrupted it (at most once per kill)
        expected_max = 1 if run_id in after_first_kill else 2 if run_id in after_second_kill else 3
        assert 1 <= started(run_id) <= expected_max, run_id
    assert sum(starts.values()) <= total + 2 * 2  # at most `workers` runs in flight per kill
