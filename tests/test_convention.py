"""The evaluation convention: defined once, validated, changes results, and keys the evaluation cache."""
from __future__ import annotations

import numpy as np
import pytest
from evo.core.trajectory import PoseTrajectory3D

from analysis.core import evaluate
from analysis.core.convention import DEFAULT_CONVENTION, Alignment, ConventionError, RpeUnit, convention_from
from analysis.core.evaluate import EvalTask, evaluate_pair, evaluate_runs
from runners.errors import ProjectError


def _gt(n: int = 80) -> np.ndarray:
    t = np.arange(n) * 0.1
    xyz = np.stack([np.cos(t) * 10, np.sin(t) * 10, 0.1 * t], axis=1)
    return np.column_stack([t, xyz, np.zeros((n, 3)), np.ones(n)])


def _traj(arr: np.ndarray) -> PoseTrajectory3D:
    return PoseTrajectory3D(arr[:, 1:4], np.roll(arr[:, 4:8], 1, axis=1), arr[:, 0])


def test_default_is_the_archive_convention_and_the_one_place_it_is_written():
    assert DEFAULT_CONVENTION.max_diff == 0.01 and DEFAULT_CONVENTION.alignment is Alignment.SIM3
    assert DEFAULT_CONVENTION.rpe_delta == 1 and DEFAULT_CONVENTION.rpe_unit is RpeUnit.FRAMES
    assert evaluate.ARCHIVE_CONVENTION == DEFAULT_CONVENTION.as_dict()
    from analysis.archive import audit
    assert audit.MAX_DIFF_S == DEFAULT_CONVENTION.max_diff


@pytest.mark.parametrize("bad, allowed", [({"alignment": "foo"}, "'sim3', 'se3', 'origin', 'none'"),
                                          ({"rpe_unit": "seconds"}, "'frames', 'metres'"),
                                          ({"max_diff": -0.1}, "> 0"), ({"max_diff": "0.05"}, "> 0"),
                                          ({"rpe_delta": 1.5}, "whole number")])
def test_invalid_values_fail_with_the_allowed_values(bad, allowed):
    with pytest.raises(ConventionError, match="allowed values") as info:
        convention_from(**bad)
    assert allowed in str(info.value) and isinstance(info.value, ProjectError)


def test_unknown_convention_key_fails():
    with pytest.raises(ConventionError, match="accepted"):
        convention_from({"max_dif": 0.05})


def test_alignment_changes_the_result():
    gt = _gt()
    est = gt.copy()
    est[:, 1:4] = 0.5 * est[:, 1:4] + np.random.default_rng(0).normal(0, 0.05, (len(est), 3))
    by_alignment = {a.value: evaluate_pair(_traj(gt), _traj(est), alignment=a.value)["ape_rmse"] for a in Alignment}
    assert by_alignment["sim3"] < 0.2 < by_alignment["se3"]  # only Sim(3) undoes the half scale
    assert len({round(v, 9) for v in by_alignment.values()}) == 4


def test_tolerance_changes_association():
    gt = _gt()
    est = gt.copy()
    est[:, 0] += 0.03  # every estimate stamp 30 ms late
    assert not evaluate_pair(_traj(gt), _traj(est))["associable"]
    assert evaluate_pair(_traj(gt), _traj(est), max_diff=0.05)["n_assoc"] == len(gt)


def test_evaluation_cache_keys_on_the_convention(tmp_path):
    gt = _gt()
    est = gt.copy()
    est[:, 0] += 0.03
    path = tmp_path / "est.txt"
    path.write_text("\n".join(" ".join(f"{v:.9f}" for v in row) for row in est) + "\n")
    task = EvalTask("g/m/run", str(path), "sha-est", "seq", "sha-gt")
    cache = tmp_path / "cache"
    default = evaluate_runs([task], {"seq": gt}, workers=1, cache_root=cache, progress=False)
    wide = evaluate_runs([task], {"seq": gt}, workers=1, cache_root=cache, progress=False,
                         convention=convention_from(max_diff=0.05))
    assert default["g/m/run"]["outcome"] == "UNASSOCIABLE" and wide["g/m/run"]["outcome"] == "OK"
    assert wide["g/m/run"]["convention"]["max_diff"] == 0.05
    assert len(list(cache.glob("*.json"))) == 2  # one record per convention, neither reused for the other


def test_headline_counts_and_grid():
    import pandas as pd

    from analysis.archive import sensitivity
    rows = []
    for branch, sev in (("image_space", 1), ("image_space", 2), ("geometry_aware", 1), ("compound", 1)):
        for method, ape in (("dpvo", 1.0 if branch == "image_space" else 3.0), ("droid", 2.0), ("orb", 5.0)):
            rows.append({"branch": branch, "method": method, "sequence": "00", "condition": "c", "severity": sev,
                         "status": "OK", "valid": True, "ape_rmse": ape, "est_path": "x"})
    counts = sensitivity.headline_counts(pd.DataFrame(rows).astype({"valid": "boolean"}))
    assert counts["dpvo_wins_image_space"] == "2/2" and counts["droid_wins_geometry_aware"] == "1/1"
    assert counts["orb_valid_image_space"] == "2/2"
    assert len(sensitivity.convention_grid([0.01, 0.05], ["sim3", "se3"])) == 4
    with pytest.raises(ConventionError):
        sensitivity.convention_grid([0.01], ["foo"])
