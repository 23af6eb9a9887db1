"""Warm workers (issue 15): a run is a fork of a worker that imported the tracker once, with the same isolation
and the same record as a fresh interpreter; the streamed live pipeline gives the phased one's records."""
from __future__ import annotations

import hashlib
import json
import re
import textwrap
from pathlib import Path

import pytest
from fake_trackers import EMBEDDED_FAKE, write_kitti_sequence

from runners.adapters import RunLimits, TrackerSpec
from runners.process_runner import InProcessEntry, run_process
from runners.run_paths import iter_complete_runs
from runners.run_record import STDOUT_FILE, TRAJECTORY_FILE, load_run_record
from runners.sweep import Launcher, Variant, build_grid, run_sweep
from runners.vocabulary import RunnerStatus

# The embedded fake as a module with main(argv): "segv" kills itself with SIGSEGV; every run prints when its
# module was imported (one value for all runs of a warm worker) and its pid (one per run).
WARM_FAKE = textwrap.dedent('''
    import json, os, signal, sys, time
    IMPORTED_AT = time.time_ns()
    SOURCE = {source!r}

    def main(argv=None):
        print(f"imported_at={{IMPORTED_AT}} pid={{os.getpid()}}", flush=True)
        config = json.loads(argv[argv.index("--config") + 1]) if "--config" in argv else {{}}
        if config.get("mode") == "segv":
            os.kill(os.getpid(), signal.SIGSEGV)
        exec(compile(SOURCE, "fake_tracker", "exec"), {{"__name__": "__main__"}})
        return 0
''')


@pytest.fixture()
def warm_module(tmp_path, monkeypatch):
    """An importable tracker module (pool workers get this process's sys.path)."""
    folder = tmp_path / "modules"
    folder.mkdir()
    (folder / "fod_warm_fake.py").write_text(WARM_FAKE.format(source=EMBEDDED_FAKE), encoding="utf-8")
    monkeypatch.syspath_prepend(str(folder))
    return "fod_warm_fake"


def _spec(name: str, module: str, **config) -> TrackerSpec:
    return TrackerSpec(name, "embedded", {"module": module, "config": config})


def test_entry_is_only_this_interpreters_module_command(tmp_path):
    import sys

    assert InProcessEntry.of_command([sys.executable, "-m", "pkg.mod", "--x", "1"]) == InProcessEntry("pkg.mod", ("--x", "1"))
    assert InProcessEntry.of_command([sys.executable, "script.py"]) is None
    assert InProcessEntry.of_command(["/usr/bin/env", "-m", "pkg"]) is None


def test_forked_entry_reports_exit_code_signal_and_output(tmp_path, warm_module):
    sequence = write_kitti_sequence(tmp_path / "s", n_frames=3)

    def run(name: str, timeout_s: float = 30.0, **config):
        argv = ("--sequence", str(sequence), "--out", str(tmp_path / name), "--config", json.dumps(config))
        return run_process(["python", "-m", warm_module, *argv], stdout_path=tmp_path / f"{name}.out",
                           stderr_path=tmp_path / f"{name}.err", timeout_s=timeout_s,
                           entry=InProcessEntry(warm_module, argv))

    ok = run("ok")
    assert (ok.exit_code, ok.signal, ok.timed_out) == (0, None, False)
    assert "fake tracker mode=ok frames=3" in (tmp_path / "ok.out").read_text()
    assert (tmp_path / "ok" / "trajectory.tum").is_file()
    crash = run("crash", mode="crash")
    assert crash.exit_code == 1 and "tracking exploded" in (tmp_path / "crash.err").read_text()
    segv = run("segv", mode="segv")
    assert (segv.exit_code, segv.signal) == (None, 11)
    hang = run("hang", timeout_s=1.0, mode="hang")
    assert hang.timed_out and hang.signal is not None and not hang.stray_processes.survived


def test_a_crash_or_timeout_in_a_warm_worker_ends_that_run_only(tmp_path, warm_module):
    sequences = [write_kitti_sequence(tmp_path / f"seq{i}", n_frames=5) for i in range(2)]
    trackers = [_spec("ok", warm_module), _spec("segv", warm_module, mode="segv"),
                _spec("hang", warm_module, mode="hang")]
    grid = build_grid([Variant(sequences[0], "a"), Variant(sequences[1], "b")], trackers, [0, 1])
    table = run_sweep(grid, tmp_path / "runs", workers=1, limits=RunLimits(timeout_s=2.0), progress=False,
                      launcher=Launcher.WARM)
    assert len(table) == 12
    assert table.groupby("tracker")["status"].unique().map(list).to_dict() == {
        "ok": ["OK"], "segv": ["CRASH"], "hang": ["TIMEOUT"]}
    records = {key.run_id: (key, load_run_record(folder), folder) for key, folder in iter_complete_runs(tmp_path / "runs")}
    assert len(records) == 12
    stamps, pids = set(), set()
    for key, record, folder in records.values():
        if key.tracker == "segv":
            assert record.signal == 11 and "signal 11" in record.message
        if key.tracker == "ok":
            assert record.exit_code == 0 and (folder / TRAJECTORY_FILE).is_file()
            assert record.command[1:3] == ["-m", warm_module]  # the record names the command line, as before
        found = re.search(r"imported_at=(\d+) pid=(\d+)", (folder / STDOUT_FILE).read_text())
        stamps.add(found.group(1))
        pids.add(found.group(2))
    assert len(stamps) == 1, "one worker imported the tracker once and ran every run, crashes included"
    assert len(pids) == 12, "every run was its own process"


def _records(study_root: Path) -> dict[str, tuple]:
    out = {}
    for key, folder in iter_complete_runs(study_root / "runs" / "per_frame"):
        record = load_run_record(folder)
        trajectory = folder / TRAJECTORY_FILE
        raw = json.loads((folder / "run.json").read_text())
        out[key.run_id] = (record.status, record.exit_code, record.signal, sorted(raw),
                           hashlib.sha256(trajectory.read_bytes()).hexdigest() if trajectory.is_file() else None,
                           record.inputs.get("variant_sha256"))
    return out


@pytest.mark.slow  # real trackers on a rendered scene, twice
def test_streamed_warm_pipeline_gives_the_phased_fresh_records(tmp_path):
    from runners.live_study import LivePlan, run_live_study

    studies = {}
    for launcher, pipeline in (("fresh", "phased"), ("warm", "streamed")):
        plan = LivePlan(scene={"width": 160, "height": 120, "n_frames": 16, "seed": 0},
                        families=(("image_space", "gaussian_noise"), ("geometry_aware", "fog")), severities=(3,),
                        seeds=(0, 1), trackers=("flow_vo", "sparse_vo"), workers=2, timeout_s=120,
                        launcher=launcher, pipeline=pipeline)
        result = run_live_study(plan, tmp_path / launcher, progress=False)
        studies[launcher] = (result, _records(result["paths"].root))
    (fresh, fresh_records), (warm, warm_records) = studies["fresh"], studies["warm"]
    assert set(fresh_records) == set(warm_records) == fresh["run_ids"] and len(fresh_records) == 12
    assert fresh_records == warm_records
    assert any(status is RunnerStatus.OK for status, *_ in warm_records.values())
    columns = ["run_id", "status", "n_poses", "action"]
    assert fresh["sweep"][columns].equals(warm["sweep"][columns])
    order = ["branch", "condition", "severity", "repeat", "status"]
    assert (fresh["variants"][order].sort_values(order, ignore_index=True)
            .equals(warm["variants"][order].sort_values(order, ignore_index=True)))
