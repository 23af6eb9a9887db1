"""Degenerate estimates are named: no-information APE, APE ratio, scale drift and the tracked/degenerate/failed verdict."""
from __future__ import annotations

import numpy as np
import pandas as pd
import pytest
from evo.core.trajectory import PoseTrajectory3D
from scipy.spatial.transform import Rotation
from test_live_records import SEQ, _commit, _similar_copy  # noqa: F401 (the live-record fixtures' helpers)

from analysis.core.degeneracy import (
    DEGENERACY_COLUMNS,
    DegeneracyThresholds,
    RunVerdict,
    degenerate_summary,
    no_information_ape,
    run_verdict,
    tracked_only,
    verdicts,
)
from analysis.core.evaluate import evaluate_pair


def trajectory(positions: np.ndarray, stamps: np.ndarray | None = None) -> PoseTrajectory3D:
    stamps = np.arange(len(positions)) * 0.1 if stamps is None else stamps
    quats = np.tile([1.0, 0.0, 0.0, 0.0], (len(positions), 1))
    return PoseTrajectory3D(positions_xyz=np.asarray(positions, float), orientations_quat_wxyz=quats, timestamps=stamps)


def drive(n: int = 90) -> np.ndarray:
    """A curved drive of ~40 m (x forward, y left), z flat."""
    s = np.linspace(0, 1, n)
    return np.column_stack([40 * s, 10 * np.sin(3 * s), 0.5 * np.cos(5 * s)])


def test_no_information_ape_is_the_ape_of_a_constant_estimate():
    gt = drive()
    expected = np.sqrt(np.mean(np.sum((gt - gt.mean(axis=0)) ** 2, axis=1)))
    assert no_information_ape(gt) == pytest.approx(expected)
    # a (nearly) constant estimate: Sim(3) alignment shrinks it onto the centroid, APE -> the reference
    blob = np.random.default_rng(0).normal(0, 1e-6, gt.shape)
    result = evaluate_pair(trajectory(gt), trajectory(blob))
    assert result["ape_noinfo"] == pytest.approx(expected)
    assert result["ape_rmse"] <= expected * (1 + 1e-9) and result["ape_ratio"] > 0.99


def test_a_similarity_copy_is_tracked_with_no_scale_drift():
    gt = drive()
    est = 0.2 * Rotation.from_euler("z", 30, degrees=True).apply(gt) + 5.0
    result = evaluate_pair(trajectory(gt), trajectory(est))
    assert result["ape_ratio"] < 1e-9
    assert result["scale_first"] == pytest.approx(5.0) and result["scale_last"] == pytest.approx(5.0)
    assert result["scale_drift"] == pytest.approx(1.0)
    assert run_verdict(True, result["ape_ratio"], result["scale_drift"]) is RunVerdict.TRACKED


def test_an_estimate_whose_scale_grows_a_thousandfold_is_degenerate():
    """The issue's flow_vo case: locally the right shape, but the scale grows by ~10^3 along the way."""
    gt = drive(120)
    steps = np.diff(gt, axis=0, prepend=gt[:1])
    growth = np.logspace(0, 3, len(gt))[:, None]
    est = np.cumsum(steps * growth, axis=0)
    result = evaluate_pair(trajectory(gt), trajectory(est))
    assert result["scale_drift"] > 100
    assert run_verdict(True, result["ape_ratio"], result["scale_drift"]) is RunVerdict.DEGENERATE
    loose = DegeneracyThresholds(max_ape_ratio=1.5, max_scale_drift=1e4)
    assert run_verdict(True, result["ape_ratio"], result["scale_drift"], loose) is RunVerdict.TRACKED


def test_unassociable_pair_has_the_columns_as_nan():
    result = evaluate_pair(trajectory(drive(10)), trajectory(drive(10), np.arange(10) + 100.0))
    assert not result["associable"] and all(np.isnan(result[c]) for c in DEGENERACY_COLUMNS)


def test_verdicts_follow_validity_and_thresholds():
    table = pd.DataFrame({"valid": pd.array([True, True, True, False, None, True], dtype="boolean"),
                          "ape_ratio": [0.1, 0.92, 0.1, np.nan, np.nan, np.nan],
                          "scale_drift": [1.2, 1.0, 1e-3, np.nan, np.nan, np.nan]})
    assert verdicts(table).tolist()[:4] == ["tracked", "degenerate", "degenerate", "failed"]
    assert pd.isna(verdicts(table).iloc[4]) and pd.isna(verdicts(table).iloc[5])  # no measure: no verdict
    with pytest.raises(ValueError):
        DegeneracyThresholds(max_scale_drift=0.5)


def test_set_aside_and_summary():
    table = pd.DataFrame({"group": "g", "branch": "b", "method": ["m"] * 3, "status": ["OK", "OK", "CRASH"],
                          "valid": pd.array([True, True, False], dtype="boolean"),
                          "ape_rmse": [1.0, 9.0, np.nan], "ape_ratio": [0.1, 0.9, np.nan],
                          "scale_drift": [1.0, 1.0, np.nan]})
    summary = degenerate_summary(table).iloc[0]
    assert (summary["n_valid"], summary["n_degenerate"], summary["by_ape_ratio"]) == (2, 1, 1)
    aside = tracked_only(table)
    assert aside["valid"].tolist() == [True, False, False] and aside["status"].tolist() == table["status"].tolist()


def test_live_rows_carry_the_measures_and_the_verdict(tmp_path):
    from analysis.live.live_records import ground_truth_of, load_live_runs
    from runners.run_paths import RunKey
    from runners.synthetic_scene import SceneConfig, write_sequence
    from runners.vocabulary import RunnerStatus

    config = SceneConfig(width=64, height=48, n_frames=30, n_boxes=4, supersample=1, seed=1)
    truth = ground_truth_of(SEQ, write_sequence(tmp_path / SEQ, config, progress=False))
    good = _similar_copy(truth.data, 0.5)
    blob = good.copy()
    blob[:, 1:4] = np.random.default_rng(1).normal(0, 1e-3, blob[:, 1:4].shape)
    _commit(tmp_path / "runs", RunKey(SEQ, "none", 0, "flow_vo", 0), RunnerStatus.OK, good)
    _commit(tmp_path / "runs", RunKey(SEQ, "none", 0, "sparse_vo", 0), RunnerStatus.OK, blob)
    _commit(tmp_path / "runs", RunKey(SEQ, "fog", 3, "sparse_vo", 0), RunnerStatus.CRASH)
    table = load_live_runs(tmp_path / "runs", {SEQ: truth}, cache=False, progress=False).set_index("method")
    clean = table[table["condition"] == "clean"]
    assert clean.loc["flow_vo", "verdict"] == "tracked" and clean.loc["flow_vo", "ape_ratio"] < 1e-6
    assert clean.loc["sparse_vo", "verdict"] == "degenerate" and clean.loc["sparse_vo", "ape_ratio"] > 0.9
    assert bool(clean.loc["sparse_vo", "valid"])  # valid by the paper's rule, named degenerate beside it
    assert table[table["condition"] == "fog"]["verdict"].tolist() == ["failed"]
    assert clean["ape_noinfo"].nunique() == 1 and clean["ape_noinfo"].iloc[0] > 0


def test_verdict_counts_per_branch_and_tracker():
    from analysis.core.degeneracy import verdict_counts, verdict_findings

    table = pd.DataFrame({"branch": ["clean"] * 4, "method": ["a", "a", "a", "b"],
                          "valid": pd.array([True, True, False, None], dtype="boolean"),
                          "ape_ratio": [0.1, 0.9, np.nan, np.nan], "scale_drift": [1.0, 1.0, np.nan, np.nan]})
    counts = verdict_counts(table).set_index("method")
    assert counts.loc["a", ["tracked", "degenerate", "failed", "no verdict"]].tolist() == [1, 1, 1, 0]
    assert counts.loc["b", "no verdict"] == 1 and counts.loc["a", "median_ape_ratio"] == pytest.approx(0.5)
    assert "clean, a: 1 tracked, 1 degenerate" in verdict_findings(table)


def test_cached_records_carry_the_measures_and_are_keyed_by_the_degeneracy_code(tmp_path):
    """Records written before these measures existed have another key (code version): they are recomputed."""
    from analysis.core import evaluate
    from analysis.core.evaluate import EvalTask, evaluate_runs

    assert "analysis/core/degeneracy.py" in evaluate._EVAL_MODULES
    gt = drive(30)
    rows = np.column_stack([np.arange(30) * 0.1, 2.0 * gt, np.tile([0, 0, 0, 1.0], (30, 1))])
    est = tmp_path / "est.tum"
    np.savetxt(est, rows, fmt="%.9f")
    gt_rows = np.column_stack([np.arange(30) * 0.1, gt, np.tile([0, 0, 0, 1.0], (30, 1))])
    task = EvalTask("run", str(est), "sha", "gt", "fp")
    record = evaluate_runs([task], {"gt": gt_rows}, workers=1, cache_root=tmp_path / "cache", progress=False)["run"]
    assert all(name in record["metrics"] for name in DEGENERACY_COLUMNS)
    assert record["metrics"]["scale_drift"] == pytest.approx(1.0) and record["code_version"] == evaluate.code_version()
