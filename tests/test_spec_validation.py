"""Parameters checked at the door (issue 14, items 7-8): a wrong limit, seed, length, corruption label or
severity is rejected when the spec is read, with a message naming the field and what it accepts; no run is
recorded under invalid limits, and records made under such limits before are run again."""
from __future__ import annotations

import json

import pytest
from fake_trackers import EMBEDDED_FAKE, write_kitti_sequence, write_script

from runners.adapters import RunLimits
from runners.errors import ProjectError
from runners.live_study import LivePlan
from runners.run_paths import RUN_RECORD_FILE, RunKey, iter_complete_runs, run_dir
from runners.sequence_io import load_sequence
from runners.sweep import SweepSpec, main, run_sweep_spec
from runners.validation import ParameterError


def _spec(tmp_path, **changes):
    spec = {"variants": [{"path": str(tmp_path / "seq"), "seq": "s", "corruption": "fog", "severity": 2}],
            "trackers": [{"name": "t", "kind": "embedded", "options": {"script": str(tmp_path / "fake.py")}}],
            "seeds": [0, 1], "timeout_s": 30, "memory_limit_mb": 500, "executor": "serial"}
    spec.update(changes)
    return spec


BAD_FIELDS = [
    ("timeout_s", -5, "timeout_s must be a finite number > 0 or null, got -5"),
    ("timeout_s", 0, "timeout_s must be a finite number > 0"),
    ("timeout_s", "10 minutes", "timeout_s must be a finite number > 0 or null, got '10 minutes' (a string)"),
    ("timeout_s", True, "timeout_s must be a finite number > 0"),
    ("memory_limit_mb", -100, "memory_limit_mb must be a finite number > 0 or null, got -100"),
    ("memory_limit_mb", "4GB", "memory_limit_mb must be a finite number > 0"),
    ("seeds", "012", "seeds must be a non-empty list of integers >= 0, e.g. [0, 1, 2], got '012' (a string)"),
    ("seeds", [0, 1.7], "seeds item must be an integer >= 0, got 1.7"),
    ("seeds", [-1], "seeds item must be an integer >= 0, got -1"),
    ("seeds", [], "seeds must be a non-empty list"),
    ("workers", 0, "workers must be an integer >= 1 or null, got 0"),
    ("workers", 2.5, "workers must be an integer >= 1 or null, got 2.5"),
    ("executor", "cluster", "executor must be one of dask, local, serial, got 'cluster'"),
    ("timeout", 30, "sweep spec must be an object with keys among"),
]


@pytest.mark.parametrize("field, value, message", BAD_FIELDS, ids=[f"{f}={v!r}" for f, v, _ in BAD_FIELDS])
def test_a_bad_field_is_rejected_naming_it_and_what_it_accepts(tmp_path, field, value, message):
    with pytest.raises(ParameterError) as info:
        SweepSpec.from_dict(_spec(tmp_path, **{field: value}), origin="spec.json")
    assert str(info.value).startswith("spec.json: ") and message in str(info.value)
    assert isinstance(info.value, ProjectError) and isinstance(info.value, ValueError)
    assert "np." not in str(info.value)


BAD_VARIANTS = [
    ({"corruption": "sparkle"}, "variant corruption must be 'none' or a corruption family"),
    ({"severity": 7}, "variant severity must be an integer in 1..5, got 7"),
    ({"severity": 0}, "variant severity must be an integer in 1..5, got 0"),
    ({"severity": 2.5}, "variant severity must be an integer in 1..5, got 2.5"),
    ({"severity": "3"}, "variant severity must be an integer in 1..5, got '3' (a string)"),
    ({"corruption": "none", "severity": -1}, "variant severity must be an integer >= 0, got -1"),
    ({"sevrity": 2}, "variant must be an object with keys among branch, corruption, path, seq, severity, got unknown key"),
    ({"corruption": "rain", "branch": "image_space"}, "variant branch must be a branch that has 'rain'"),
    ({"corruption": "none", "severity": 0, "branch": "image_space"}, "variant branch must be 'clean' (or none)"),
    ({"branch": "sky"}, "variant branch must be one of clean, compound, geometry_aware, image_space, real"),
]


@pytest.mark.parametrize("change, message", BAD_VARIANTS, ids=[json.dumps(c) for c, _ in BAD_VARIANTS])
def test_a_bad_variant_is_rejected(tmp_path, change, message):
    spec = _spec(tmp_path)
    spec["variants"][0].update(change)
    with pytest.raises(ParameterError, match="spec.json: ") as info:
        SweepSpec.from_dict(spec, origin="spec.json")
    assert message in str(info.value)


def test_known_corruption_labels_of_every_branch_are_accepted(tmp_path):
    for label in ("fog", "gaussian_noise", "far_focus", "rain+contrast", "fog+gaussian_noise"):
        spec = _spec(tmp_path)
        spec["variants"][0]["corruption"] = label
        assert SweepSpec.from_dict(spec).variants[0].corruption == label
    assert "sparkle" in str(pytest.raises(ParameterError, SweepSpec.from_dict,
                                          {**_spec(tmp_path), "variants": [{"path": "p", "seq": "s",
                                                                            "corruption": "sparkle", "severity": 1}]})
                             .value)


def test_a_spec_sweeps_one_family_name_of_two_branches_into_two_run_folders(tmp_path):
    """fog is ImageNet-C's image-space fog and the paper's geometry-aware fog: with a branch each, one spec runs
    both, and neither run can be taken for the other; a variant without one keeps the old layout."""
    spec = _spec(tmp_path)
    base = spec["variants"][0]
    spec["variants"] = [{**base, "corruption": "fog", "severity": 3, "branch": "image_space", "path": "a"},
                        {**base, "corruption": "fog", "severity": 3, "branch": "geometry_aware", "path": "b"},
                        {**base, "corruption": "fog", "severity": 3, "path": "c"}]
    variants = SweepSpec.from_dict(spec).variants
    ids = [v.key_for("t", 0).run_id for v in variants]
    assert ids[0].startswith(f"seq={base['seq']}/branch=image_space/corruption=fog/severity=3/")
    assert ids[1].startswith(f"seq={base['seq']}/branch=geometry_aware/corruption=fog/severity=3/")
    assert "branch=" not in ids[2] and len(set(ids)) == 3


def test_the_command_line_refuses_invalid_limits_and_records_nothing(tmp_path, capsys):
    write_kitti_sequence(tmp_path / "seq", n_frames=4)
    write_script(tmp_path / "fake.py", EMBEDDED_FAKE)
    for field, value in (("timeout_s", -1), ("memory_limit_mb", -1), ("timeout_s", "10 minutes")):
        (tmp_path / "spec.json").write_text(json.dumps(_spec(tmp_path, **{field: value})))
        assert main([str(tmp_path / "spec.json"), "--runs-root", str(tmp_path / "runs"), "--no-progress"]) == 2
        assert field in capsys.readouterr().err
    assert not (tmp_path / "runs").exists() or list(iter_complete_runs(tmp_path / "runs")) == []


def test_run_limits_are_checked_where_they_are_made():
    for bad in ({"timeout_s": -1}, {"timeout_s": "10 minutes"}, {"memory_limit_bytes": 0}, {"memory_mode": "x"}):
        with pytest.raises(ParameterError):
            RunLimits(**bad)
    assert RunLimits(timeout_s=5, memory_limit_bytes=2**20).as_dict()["timeout_s"] == 5.0


def test_records_made_under_invalid_limits_are_run_again(tmp_path):
    write_kitti_sequence(tmp_path / "seq", n_frames=4)
    write_script(tmp_path / "fake.py", EMBEDDED_FAKE)
    spec = SweepSpec.from_dict(_spec(tmp_path, seeds=[0]))
    first = run_sweep_spec(spec, tmp_path / "runs", progress=False)
    assert list(first["status"]) == ["OK"]
    path = run_dir(tmp_path / "runs", RunKey("s", "fog", 2, tracker="t", seed=0)) / RUN_RECORD_FILE
    record = json.loads(path.read_text())  # what an old sweep with "timeout_s": -5 left behind
    record.update(status="TIMEOUT", limits={**record["limits"], "timeout_s": -5.0})
    path.write_text(json.dumps(record))
    again = run_sweep_spec(spec, tmp_path / "runs", progress=False)
    assert list(again["action"]) == ["ran"] and list(again["status"]) == ["OK"]
    assert json.loads(path.read_text())["limits"]["timeout_s"] == 30.0


def test_frame_counts_are_counts(tmp_path):
    from runners.corruptions.variant_plan import plan_generation

    sequence = load_sequence(write_kitti_sequence(tmp_path / "seq", n_frames=6))
    assert len(sequence.head(4)) == 4 and len(sequence.head(60)) == 6
    for bad in (-5, 1.7, "3"):
        with pytest.raises(ParameterError, match="n_frames must be an integer >= 0"):
            sequence.head(bad)
        with pytest.raises(ParameterError, match="n_frames"):
            plan_generation(str(tmp_path / "seq"), ["image_space/fog"], [1], n_frames=bad,
                            output_root=tmp_path / "out")
    assert not (tmp_path / "out").exists()


@pytest.mark.parametrize("field, value", [("seeds", "012"), ("seeds", (1.7,)), ("n_frames", -5), ("severities", (1.7,)),
                                          ("timeout_s", -1), ("memory_limit_mb", 0), ("workers", 0)])
def test_a_live_plan_checks_its_fields(field, value):
    with pytest.raises(ParameterError, match=field):
        LivePlan(**{field: value})


def test_plans_side_by_side_keeps_each_plans_own_values():
    # The coherence page compares two grids in one table; a row only one plan has (ORB-SLAM3's reduced grid)
    # must read "-" for the other, never the first plan's value, and every shared row is each plan's own.
    from runners.live_study import plan_summary, plans_side_by_side

    families = (("image_space", "gaussian_noise"), ("geometry_aware", "fog"))
    first = LivePlan(trackers=("orbslam3", "flow_vo"), families=families, seeds=(0,),
                     tracker_families={"orbslam3": ["fog"]})
    second = LivePlan(trackers=("flow_vo",), families=families[:1], seeds=(0, 1), temporal="fixed")
    table = plans_side_by_side({"per-frame": first, "coherent": second})
    assert list(table.columns) == ["per-frame", "coherent"]
    assert table.loc["orbslam3: reduced grid", "coherent"] == "-"
    for label, plan in (("per-frame", first), ("coherent", second)):
        own = plan_summary(plan)["value"]
        assert table.loc[own.index, label].tolist() == own.tolist()
    assert table.loc["temporal mode"].tolist() == ["per_frame", "fixed"]
