"""Issue 23 at the sweep and the evaluation: a bad variant is its own SETUP_ERROR, a run's identity decides resume,
unknown options and mislabelled variants are refused, one run never breaks the evaluation, outputs are checked.

Inputs are built from the shared heads (a few frames copied into tmp_path); the tracker is the project's fake
embedded tracker (``tests/fake_trackers.py``), so the sweep machinery is what is tested.
"""
from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
from fake_trackers import EMBEDDED_FAKE, write_script
from strict_inputs_helpers import (
    README_VSLAMLAB_YAML,
    kitti_copy,
    rewrite_rgb_txt,
    rgb_txt_rows,
    tum_copy,
    vslamlab_layout,
)

from runners.adapters.base import TrackerSpec
from runners.adapters.registry import make_adapter
from runners.run_identity import OWNED_ROOT_SUPERSEDES
from runners.run_paths import run_dir
from runners.sweep import ExecutorKind, SweepSpec, Variant, build_grid, main, run_sweep
from runners.validation import ParameterError
from runners.vocabulary import RunnerStatus, SweepOutcome


@pytest.fixture
def fake(tmp_path):
    return write_script(tmp_path / "fake.py", EMBEDDED_FAKE)


def _spec(fake, variants, options=None, **extra) -> dict:
    return {"variants": variants, "trackers": [{"name": "fake", "kind": "embedded",
                                                "options": {"script": str(fake), **(options or {})}}],
            "seeds": [0], "executor": "serial", **extra}


def _write_spec(tmp_path, data, name="spec.json"):
    path = tmp_path / name
    path.write_text(json.dumps(data))
    return str(path)


# ----------------------------------------------------------------------------------------------- case 1
def _cameras_mapping(shared, root):
    return vslamlab_layout(shared, root, README_VSLAMLAB_YAML.replace("cameras:\n  - {", "cameras:\n  rgb_0: {")
                           .replace("\n     ", " "))


def _csv_row_without_path(shared, root):
    folder = vslamlab_layout(shared, root)
    with open(folder / "rgb.csv", "a") as handle:
        handle.write("1305031102475318000\n")
    return folder


def _absolute_paths(shared, root):
    folder = tum_copy(shared, root)
    rewrite_rgb_txt(folder, [f"{r.split()[0]} {folder / r.split()[1]}" for r in rgb_txt_rows(folder)])
    return folder


BAD_FOLDERS = {"cameras mapping": (_cameras_mapping, "calibration.yaml"),
               "csv row without path": (_csv_row_without_path, "rgb.csv: line"),
               "absolute frame paths": (_absolute_paths, "rgb.txt: line")}


@pytest.mark.parametrize("executor", ["serial", "local"])
@pytest.mark.parametrize("problem", list(BAD_FOLDERS))
def test_one_bad_folder_is_its_variants_setup_error_and_the_others_run(shared, tmp_path, fake, problem, executor):
    good = kitti_copy(shared, tmp_path / "good")
    build, named = BAD_FOLDERS[problem]
    bad = build(shared, tmp_path / "bad")
    grid = build_grid([Variant(good, "good"), Variant(bad, "bad")], [TrackerSpec("fake", "embedded",
                                                                               {"script": str(fake)})], [0])
    table = run_sweep(grid, tmp_path / "runs", executor=executor, workers=1, progress=False).set_index("seq")
    assert table.loc["good", "status"] == RunnerStatus.OK.value
    assert table.loc["bad", "status"] == RunnerStatus.SETUP_ERROR.value and named in table.loc["bad", "message"]


def _record_as_another_version(runs_root, version: str) -> None:
    """Make the one record under ``runs_root`` look written by another tracker version (both places it is kept)."""
    path = next(Path(runs_root).rglob("run.json"))
    record = json.loads(path.read_text())
    record["identity"]["tracker_version"] = version
    record["tracker"]["version"] = version
    path.write_text(json.dumps(record))


def test_a_record_of_another_tracker_version_is_refused_unless_the_caller_supersedes_it(shared, tmp_path, fake):
    """Issue 25: a tracker's new version must not reuse the old version's record (never mixed), and a study that
    owns its runs (the live pages, ``runners.run_identity.OWNED_ROOT_SUPERSEDES``) re-runs and replaces it instead of
    leaving the run missing after a re-build; another option change is still refused there."""
    seq = kitti_copy(shared, tmp_path / "seq")
    tracker = TrackerSpec("fake", "embedded", {"script": str(fake)})
    grid = build_grid([Variant(seq, "k")], [tracker], [0])
    runs = tmp_path / "runs"
    assert run_sweep(grid, runs, executor="serial", progress=False)["status"].tolist() == [RunnerStatus.OK.value]
    _record_as_another_version(runs, "0.0.1")
    refused = run_sweep(grid, runs, executor="serial", progress=False)
    assert refused["status"].tolist() == [SweepOutcome.IDENTITY_CHANGED.value]
    assert "tracker_version" in refused["message"].iloc[0]
    rerun = run_sweep(grid, runs, executor="serial", progress=False, supersede=OWNED_ROOT_SUPERSEDES)
    assert rerun["status"].tolist() == [RunnerStatus.OK.value]
    record = json.loads(next(runs.rglob("run.json")).read_text())
    assert record["identity"]["tracker_version"] == make_adapter(tracker).version() != "0.0.1"  # the new one
    _record_as_another_version(runs, "0.0.1")
    other = build_grid([Variant(seq, "k")], [TrackerSpec("fake", "embedded", {"script": str(fake), "max_frames": 3})],
                       [0])
    assert run_sweep(other, runs, executor="serial", progress=False, supersede=OWNED_ROOT_SUPERSEDES)[
        "status"].tolist() == [SweepOutcome.IDENTITY_CHANGED.value]  # version and an option: still refused


# ----------------------------------------------------------------------------------------------- case 2
@pytest.mark.parametrize("first, second, named", [
    ({"max_frames": 3}, {}, "options"),
    ({"config": {"mode": "ok"}}, {"config": {"mode": "ok", "sleep_s": 0}}, "options"),
])
def test_a_changed_tracker_option_never_reuses_the_old_record(shared, tmp_path, fake, capsys, first, second, named):
    seq = kitti_copy(shared, tmp_path / "seq")
    variants = [{"path": str(seq), "seq": "k"}]
    runs = str(tmp_path / "runs")
    assert main([_write_spec(tmp_path, _spec(fake, variants, first), "a.json"), "--runs-root", runs,
                 "--no-progress"]) == 0
    record = json.loads(next((tmp_path / "runs").rglob("run.json")).read_text())
    assert record["identity"]["options"] == {"script": str(fake), **first} and len(record["identity"]["sha256"]) == 64
    capsys.readouterr()
    assert main([_write_spec(tmp_path, _spec(fake, variants, second), "b.json"), "--runs-root", runs,
                 "--no-progress"]) == 1
    out, err = capsys.readouterr()
    assert json.loads(out)["status_counts"] == {SweepOutcome.IDENTITY_CHANGED.value: 1}
    assert SweepOutcome.IDENTITY_CHANGED.value in err and named in err and "another identity" in err
    assert json.loads(next((tmp_path / "runs").rglob("run.json")).read_text()) == record  # kept, untouched


def test_same_spec_resumes_and_a_timeout_record_reruns_under_a_new_limit(shared, tmp_path, fake):
    seq = kitti_copy(shared, tmp_path / "seq")
    spec = SweepSpec.from_dict(_spec(fake, [{"path": str(seq), "seq": "k"}], {"config": {"sleep_s": 3}},
                                     timeout_s=1))
    first = run_sweep(spec.grid(), tmp_path / "runs", executor="serial", limits=spec.limits, progress=False)
    assert first["status"].tolist() == [RunnerStatus.TIMEOUT.value]
    again = run_sweep(spec.grid(), tmp_path / "runs", executor="serial", limits=spec.limits, progress=False)
    assert again["action"].tolist() == ["skipped"]
    longer = SweepSpec.from_dict(_spec(fake, [{"path": str(seq), "seq": "k"}], {"config": {"sleep_s": 3}},
                                       timeout_s=60))
    rerun = run_sweep(longer.grid(), tmp_path / "runs", executor="serial", limits=longer.limits, progress=False)
    assert rerun["action"].tolist() == ["ran"] and rerun["status"].tolist() == [RunnerStatus.OK.value]


def test_an_unknown_option_name_is_refused_listing_the_accepted_ones(tmp_path, fake):
    with pytest.raises(ParameterError, match=r"unknown key\(s\) 'max_frame'") as error:
        SweepSpec.from_dict(_spec(fake, [{"path": str(tmp_path), "seq": "k"}], {"max_frame": 3}))
    assert "max_frames" in str(error.value) and "config" in str(error.value)


# ----------------------------------------------------------------------------------------------- case 6
def test_a_mislabelled_variant_is_refused_and_the_right_label_runs(shared, tmp_path, fake):
    from runners.corruptions.generate import generate_variant
    from runners.sequence_io import load_sequence

    source = load_sequence(kitti_copy(shared, tmp_path / "seq"))
    folder = generate_variant(source, "gaussian_noise", 3, tmp_path / "noise3", progress=False).out_dir
    trackers = [TrackerSpec("fake", "embedded", {"script": str(fake)})]
    grid = build_grid([Variant(folder, "k", "motion_blur", 5), Variant(folder, "k", "gaussian_noise", 3)], trackers,
                      [0])
    table = run_sweep(grid, tmp_path / "runs", executor="serial", progress=False).set_index("corruption")
    assert table.loc["motion_blur", "status"] == RunnerStatus.SETUP_ERROR.value
    assert "manifest.json" in table.loc["motion_blur", "message"] and "gaussian_noise" in table.loc["motion_blur",
                                                                                                   "message"]
    assert table.loc["gaussian_noise", "status"] == RunnerStatus.OK.value


# ----------------------------------------------------------------------------------------------- case 7
def test_one_unevaluable_run_never_breaks_the_evaluation_of_the_others(shared, tmp_path):
    from test_live_records import _commit, _similar_copy

    from analysis.live.live_records import ground_truth_of, load_live_runs
    from runners.run_paths import RunKey

    good, single = kitti_copy(shared, tmp_path / "good", 20), kitti_copy(shared, tmp_path / "single", 1)
    truths = {"good": ground_truth_of("good", good), "single": ground_truth_of("single", single)}
    runs = tmp_path / "runs"
    _commit(runs, RunKey("good", "none", 0, "t", 0), RunnerStatus.OK, _similar_copy(truths["good"].data, 0.5))
    one = truths["single"].data
    step = np.array([1e-3, 0, 0, 0, 0, 0, 0, 0])
    _commit(runs, RunKey("single", "none", 0, "t", 0), RunnerStatus.OK, np.vstack([one, one + step, one + 2 * step]))
    _commit(runs, RunKey("good", "none", 0, "broken", 0), RunnerStatus.OK, _similar_copy(truths["good"].data, 0.5))
    (run_dir(runs, RunKey("good", "none", 0, "broken", 0)) / "run.json").write_text("{not json")
    everything = load_live_runs(runs, truths, workers=1, cache=False, progress=False)
    broken = everything.set_index("method").loc["broken"]
    assert broken["status"] == "UNEVALUABLE" and "not valid JSON" in broken["status_message"]
    table = everything[everything["method"] == "t"].set_index("sequence")
    assert table.loc["good", "status"] == "OK" and np.isfinite(table.loc["good", "ape_rmse"])
    assert table.loc["single", "status"] == "UNEVALUABLE"
    assert "seq=single" in table.loc["single", "status_message"] and "two frame times" in table.loc["single",
                                                                                                   "status_message"]


# ---------------------------------------------------------------------------------------------- case 10
def test_a_runs_root_that_is_a_file_is_refused_before_any_run(shared, tmp_path, fake, capsys):
    seq = kitti_copy(shared, tmp_path / "seq")
    blocker = tmp_path / "runs_is_a_file"
    blocker.write_text("x")
    assert main([_write_spec(tmp_path, _spec(fake, [{"path": str(seq), "seq": "k"}])), "--runs-root", str(blocker),
                 "--no-progress"]) == 2
    err = capsys.readouterr().err
    assert "runs root" in err and str(blocker) in err


def test_a_sweep_with_unrecorded_runs_says_why_and_exits_nonzero(shared, tmp_path, fake, capsys, monkeypatch):
    import runners.sweep as sweep

    def broken(*args, **kwargs):
        raise OSError(28, "No space left on device")

    monkeypatch.setattr(sweep, "run_tracker", broken)
    seq = kitti_copy(shared, tmp_path / "seq")
    assert main([_write_spec(tmp_path, _spec(fake, [{"path": str(seq), "seq": "k"}])), "--runs-root",
                 str(tmp_path / "runs"), "--no-progress"]) == 1
    err = capsys.readouterr().err
    assert SweepOutcome.NOT_RECORDED.value in err and "No space left on device" in err


# ---------------------------------------------------------------------------------------------- case 11
@pytest.mark.parametrize("change, named", [
    (lambda d, seq: d["trackers"].append(dict(d["trackers"][0])), "tracker names must be unique"),
    (lambda d, seq: d["variants"].append({"path": str(seq) + "_other", "seq": "k"}), "given twice with different"),
    (lambda d, seq: d.update(executor="dask"), "dask_address"),
])
def test_spec_errors_are_named_with_exit_2_not_tracebacks(shared, tmp_path, fake, capsys, change, named):
    seq = kitti_copy(shared, tmp_path / "seq")
    data = _spec(fake, [{"path": str(seq), "seq": "k"}])
    change(data, seq)
    assert main([_write_spec(tmp_path, data), "--runs-root", str(tmp_path / "runs"), "--no-progress"]) == 2
    assert named in capsys.readouterr().err


def test_workers_0_on_the_command_line_is_refused(tmp_path, fake):
    with pytest.raises(SystemExit) as exit_:
        main([_write_spec(tmp_path, _spec(fake, [])), "--workers", "0"])
    assert exit_.value.code == 2


def test_a_bad_calib_txt_is_named_in_the_sweep(shared, tmp_path, fake):
    seq = kitti_copy(shared, tmp_path / "seq")
    (seq / "calib.txt").write_text((seq / "calib.txt").read_text().replace("e+02", "e+0x", 1))
    table = run_sweep(build_grid([Variant(seq, "k")], [TrackerSpec("fake", "embedded", {"script": str(fake)})], [0]),
                      tmp_path / "runs", executor=ExecutorKind.SERIAL, progress=False)
    assert table["status"].tolist() == ["SETUP_ERROR"] and "calib.txt: line 1" in table["message"][0]
    assert not (run_dir(tmp_path / "runs", build_grid([Variant(seq, "k")], [TrackerSpec(
        "fake", "embedded", {"script": str(fake)})], [0])[0].key) / "trajectory.tum").exists()


def test_refused_run_ids_are_what_an_evaluation_of_the_new_spec_leaves_out(shared, tmp_path, fake):
    """The live study evaluates only its grid's run ids minus these (``runners.live_study``, ``live_results``)."""
    from runners.adapters.runner import RunLimits
    from runners.sweep import plan, refused_run_ids

    seq = kitti_copy(shared, tmp_path / "seq")
    old = build_grid([Variant(seq, "k")], [TrackerSpec("fake", "embedded", {"script": str(fake)})], [0])
    run_sweep(old, tmp_path / "runs", executor="serial", progress=False)
    assert refused_run_ids(plan(old, tmp_path / "runs", True, None, RunLimits())[1]) == set()
    bumped = build_grid([Variant(seq, "k")], [TrackerSpec("fake", "embedded", {"script": str(fake),
                                                                               "version": "2"})], [0])
    _, finished = plan(bumped, tmp_path / "runs", True, None, RunLimits())
    assert refused_run_ids(finished) == {bumped[0].key.run_id}
    assert "tracker_version" in finished[0]["message"]
