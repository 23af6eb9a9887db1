"""Sweeps: grid building, every failure kind recorded while the sweep goes on, skip on re-run, retries."""
from __future__ import annotations

import json

import pytest
from fake_trackers import EMBEDDED_FAKE, write_kitti_sequence, write_script

from runners.adapters import RunLimits, TrackerSpec
from runners.run_paths import RunKey, iter_complete_runs, run_dir
from runners.run_record import load_run_record, read_raw_trajectory
from runners.sequence_io import load_sequence
from runners.sweep import ExecutorKind, SweepSpec, Variant, build_grid, run_sweep


@pytest.fixture()
def fake_script(tmp_path):
    return write_script(tmp_path / "fake_tracker.py", EMBEDDED_FAKE)


def _fake(name: str, script, **config) -> TrackerSpec:
    return TrackerSpec(name, "embedded", {"script": str(script), "config": config})


def test_grid_is_sorted_deduplicated_and_seeds_are_first_class(tmp_path, fake_script):
    clean = Variant(tmp_path / "a", "kitti00")
    fog = Variant(tmp_path / "b", "kitti00", "fog", 3)
    grid = build_grid([fog, clean, clean], [_fake("t1", fake_script)], [2, 0, 1, 0])
    assert [e.key.run_id for e in grid] == [
        f"seq=kitti00/corruption={c}/severity={k}/tracker=t1/seed={s}"
        for c, k in (("fog", 3), ("none", 0)) for s in (0, 1, 2)]
    with pytest.raises(ValueError, match="given twice with different folders"):
        build_grid([fog, Variant(tmp_path / "c", "kitti00", "fog", 3)], [_fake("t1", fake_script)], [0])
    with pytest.raises(ValueError, match="tracker names must be unique"):
        build_grid([clean], [_fake("t1", fake_script), _fake("t1", fake_script)], [0])


def test_every_failure_kind_is_recorded_and_the_sweep_goes_on(tmp_path, fake_script):
    seq = write_kitti_sequence(tmp_path / "seq", n_frames=5)
    broken = write_kitti_sequence(tmp_path / "broken", n_frames=5, missing=3)
    log = tmp_path / "invocations.txt"
    trackers = [
        _fake("ok", fake_script, invocation_log=str(log)),
        _fake("hang", fake_script, mode="hang"),
        _fake("crash", fake_script, mode="crash"),
        _fake("memory", fake_script, mode="memory"),
        _fake("cudaoom", fake_script, mode="cuda_oom"),
        _fake("empty", fake_script, mode="empty"),
        _fake("badtimes", fake_script, mode="bad_times"),
        TrackerSpec("absent", "embedded", {"script": str(tmp_path / "not_installed.py")}),
        TrackerSpec("nodpvo", "dpvo", {"root": str(tmp_path / "no_dpvo"), "network": "x.pth"}),
    ]
    grid = build_grid([Variant(seq, "tiny"), Variant(broken, "tiny", "fog", 1)], trackers, [0])
    limits = RunLimits(timeout_s=2.0, memory_limit_bytes=200 * 2**20)
    table = run_sweep(grid, tmp_path / "runs", executor=ExecutorKind.LOCAL, workers=2, limits=limits, progress=False)
    clean = table[table["corruption"] == "none"].set_index("tracker")
    expected = {"ok": "OK", "hang": "TIMEOUT", "crash": "CRASH", "memory": "KILLED_MEMORY",
                "cudaoom": "KILLED_MEMORY", "empty": "EMPTY", "badtimes": "CRASH", "absent": "SETUP_ERROR",
                "nodpvo": "SETUP_ERROR"}
    assert clean["status"].to_dict() == expected
    assert "RuntimeError: tracking exploded" in clean.loc["crash", "message"]
    assert "CUDA out of memory" in clean.loc["cudaoom", "message"]
    assert "does not belong" in clean.loc["badtimes", "message"]
    assert "not_installed.py" in clean.loc["absent", "message"]
    assert "DPVO checkout" in clean.loc["nodpvo", "message"]
    corrupted = table[table["corruption"] == "fog"]
    assert set(corrupted["status"]) == {"SETUP_ERROR"}  # missing frame: nothing ran, nothing imputed
    installed = corrupted[~corrupted["tracker"].isin(["absent", "nodpvo"])]
    assert installed["message"].str.contains("000003.png is missing").all()
    ok_folder = run_dir(tmp_path / "runs", RunKey("tiny", tracker="ok"))
    record = load_run_record(ok_folder)
    assert record.trajectory["n_poses"] == 5 and record.exit_code == 0 and record.peak_rss_bytes > 0
    assert read_raw_trajectory(ok_folder / "trajectory.tum")[:, 0].tolist() == load_sequence(seq).timestamps.tolist()
    hang = load_run_record(run_dir(tmp_path / "runs", RunKey("tiny", tracker="hang")))
    assert hang.wall_time_s < 10 and (run_dir(tmp_path / "runs", hang.key) / "stdout.txt").read_text().startswith(
        "fake tracker mode=hang")
    assert len(list(iter_complete_runs(tmp_path / "runs"))) == len(grid)

    again = run_sweep(grid, tmp_path / "runs", executor=ExecutorKind.SERIAL, limits=limits, progress=False)
    finished = again[again["status"] != "SETUP_ERROR"]
    assert set(finished["action"]) == {"skipped"}  # finished runs are never re-run
    assert set(again[again["status"] == "SETUP_ERROR"]["action"]) == {"ran"}  # never started: tried again
    assert log.read_text().splitlines() == ["seq 0"]


def test_setup_error_is_replaced_once_the_tracker_is_installed(tmp_path, fake_script):
    seq = write_kitti_sequence(tmp_path / "seq", n_frames=4)
    later = tmp_path / "installed_later.py"
    spec = TrackerSpec("late", "embedded", {"script": str(later)})
    grid = build_grid([Variant(seq, "tiny")], [spec], [0, 1])
    first = run_sweep(grid, tmp_path / "runs", executor=ExecutorKind.SERIAL, progress=False)
    assert set(first["status"]) == {"SETUP_ERROR"}
    later.write_text(fake_script.read_text())
    second = run_sweep(grid, tmp_path / "runs", executor=ExecutorKind.SERIAL, progress=False)
    assert set(second["status"]) == {"OK"} and set(second["action"]) == {"ran"}
    seeds = [read_raw_trajectory(run_dir(tmp_path / "runs", RunKey("tiny", tracker="late", seed=s)) / "trajectory.tum")
             for s in (0, 1)]
    assert seeds[0][1, 1] != seeds[1][1, 1]  # each seed is its own run with its own output
    hidden = [p for p in (tmp_path / "runs").rglob(".*")]
    assert hidden == []


def test_sweep_spec_from_dict_and_errors(tmp_path, fake_script):
    spec = SweepSpec.from_dict({"variants": [{"path": str(tmp_path), "seq": "s", "corruption": "fog", "severity": 2}],
                                "trackers": [{"name": "t", "kind": "embedded", "options": {"script": "x"}}],
                                "seeds": [0, 1], "timeout_s": 5, "memory_limit_mb": 100, "executor": "serial"})
    assert [e.key.run_id for e in spec.grid()] == ["seq=s/corruption=fog/severity=2/tracker=t/seed=0",
                                                   "seq=s/corruption=fog/severity=2/tracker=t/seed=1"]
    assert spec.limits.memory_limit_bytes == 100 * 2**20 and spec.executor is ExecutorKind.SERIAL
    with pytest.raises(ValueError, match="invalid sweep spec.*'kind'"):
        SweepSpec.from_dict({"variants": [], "trackers": [{"name": "t"}]})
    with pytest.raises(ValueError, match="invalid sweep spec.*nosuch"):
        SweepSpec.from_dict({"variants": [], "trackers": [{"name": "t", "kind": "nosuch"}]})
    path = tmp_path / "bad.json"
    path.write_text("{")
    with pytest.raises(ValueError, match="bad.json: cannot read sweep spec"):
        SweepSpec.from_json(path)
    path.write_text(json.dumps({"variants": [{"path": "p", "seq": "a/b"}], "trackers": []}))
    with pytest.raises(ValueError, match="not usable in a path"):
        SweepSpec.from_json(path)


def test_sweep_notebook_runs_and_resumes(tmp_path, fake_script):
    import nbformat
    import papermill

    from runners.config import PROJECT_ROOT

    sequences = tmp_path / "sequences"
    write_kitti_sequence(sequences / "tiny", n_frames=4)
    parameters = {"sequences": str(sequences), "sequence_names": ["tiny"], "seeds": [0, 1], "executor": "serial",
                  "trackers": [{"name": "fake", "kind": "embedded", "options": {"script": str(fake_script)}}],
                  "runs_root": str(tmp_path / "runs"), "timeout_s": 30}
    for attempt in range(2):
        out = tmp_path / f"executed_{attempt}.ipynb"
        papermill.execute_notebook(str(PROJECT_ROOT / "notebooks" / "sweep.ipynb"), str(out), parameters=parameters,
                                   kernel_name="python3", progress_bar=False, cwd=str(tmp_path))
        text = "".join(str(o.get("data", {}).get("text/plain", "")) for c in nbformat.read(out, 4).cells
                       if c.cell_type == "code" for o in c.get("outputs", []))
        assert ("ran" if attempt == 0 else "skipped") in text and ("skipped" if attempt == 0 else " ran") not in text
    assert len(list(iter_complete_runs(tmp_path / "runs"))) == 2


def test_runner_error_leaves_the_run_absent_and_the_sweep_goes_on(tmp_path, fake_script, monkeypatch):
    import runners.sweep as sweep

    seq = write_kitti_sequence(tmp_path / "seq", n_frames=4)
    grid = build_grid([Variant(seq, "tiny")], [_fake("fake", fake_script)], [0, 1])
    real = sweep.run_tracker

    def disk_full_for_seed_0(sequence_dir, spec, key, runs_root, **kwargs):
        if key.seed == 0:
            raise OSError(28, "No space left on device")
        return real(sequence_dir, spec, key, runs_root, **kwargs)

    monkeypatch.setattr(sweep, "run_tracker", disk_full_for_seed_0)
    table = run_sweep(grid, tmp_path / "runs", executor=ExecutorKind.SERIAL, progress=False).set_index("seed")
    assert table.loc[0, "status"] == sweep.NOT_RECORDED and "No space left" in table.loc[0, "message"]
    assert table.loc[1, "status"] == "OK"
    assert [k.seed for k, _ in iter_complete_runs(tmp_path / "runs")] == [1]
    monkeypatch.setattr(sweep, "run_tracker", real)
    again = run_sweep(grid, tmp_path / "runs", executor=ExecutorKind.SERIAL, progress=False).set_index("seed")
    assert again["action"].to_dict() == {0: "ran", 1: "skipped"} and set(again["status"]) == {"OK"}


def test_finished_run_on_a_regenerated_variant_is_stale_and_runs_again(tmp_path, fake_script):
    """A variant regenerated with other output (its manifest changed) must not keep runs made from the old one."""
    seq = write_kitti_sequence(tmp_path / "variant", n_frames=4)
    manifest = seq / "manifest.json"
    manifest.write_text(json.dumps({"parameters": {"family": "fog", "severity": 1}, "output_sha256": ["a", "b"]}))
    grid = build_grid([Variant(seq, "tiny", "fog", 1)], [_fake("ok", fake_script)], [0])
    first = run_sweep(grid, tmp_path / "runs", executor=ExecutorKind.SERIAL, progress=False)
    assert list(first["action"]) == ["ran"]
    again = run_sweep(grid, tmp_path / "runs", executor=ExecutorKind.SERIAL, progress=False)
    assert list(again["action"]) == ["skipped"]
    manifest.write_text(json.dumps({"parameters": {"family": "fog", "severity": 1, "fast_paths_version": 2},
                                    "output_sha256": ["c", "d"]}))
    third = run_sweep(grid, tmp_path / "runs", executor=ExecutorKind.SERIAL, progress=False)
    assert list(third["action"]) == ["ran"] and list(third["status"]) == ["OK"]
    record = load_run_record(run_dir(tmp_path / "runs", RunKey("tiny", "fog", 1, tracker="ok", seed=0)))
    assert record.inputs["variant_sha256"] is not None
    assert [p for p in (tmp_path / "runs").rglob(".*")] == []
