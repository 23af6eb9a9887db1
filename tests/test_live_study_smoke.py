"""The live-study page on a tiny grid: execute the notebook, then recompute its numbers from the run records."""
from __future__ import annotations

import json
import os
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

os.environ.setdefault("MPLBACKEND", "Agg")

from runners.config import PROJECT_ROOT  # noqa: E402

pytestmark = pytest.mark.slow  # real trackers, the whole archive or process kills: outside the fast loop

NOTEBOOK = PROJECT_ROOT / "notebooks" / "live_study.ipynb"
BRANCH_OF = {"none": "clean", "gaussian_noise": "image_space", "fog": "geometry_aware"}
TRACKERS = ("sparse_vo", "flow_vo")
PARAMETERS = {
    "scene": {"width": 160, "height": 120, "n_frames": 20, "seed": 0},
    "families": [["image_space", "gaussian_noise"], ["geometry_aware", "fog"]],
    "severities": [1, 4], "seeds": [0, 1], "trackers": list(TRACKERS), "workers": 2, "timeout_s": 120,
    "n_boot": 200,
}


@pytest.fixture(scope="module")
def executed(tmp_path_factory):
    import papermill

    root = tmp_path_factory.mktemp("live_smoke")
    parameters = {**PARAMETERS, "live_root": str(root / "live"), "figures_dir": str(root / "figures")}
    papermill.execute_notebook(str(NOTEBOOK), str(root / "live_study.executed.ipynb"), parameters=parameters,
                               kernel_name="python3", cwd=str(PROJECT_ROOT), progress_bar=False)
    return root


def _plan(root: Path):
    from runners.live_study import LivePlan

    return LivePlan.from_parameters(sequence="synthetic_courtyard", scene=PARAMETERS["scene"],
                                    families=PARAMETERS["families"], severities=tuple(PARAMETERS["severities"]),
                                    seeds=tuple(PARAMETERS["seeds"]), trackers=TRACKERS, workers=2, timeout_s=120)


def _ground_truth(sequence_dir: Path):
    from evo.core.trajectory import PoseTrajectory3D

    data = np.loadtxt(sequence_dir / "groundtruth.csv", delimiter=",", skiprows=1)
    return PoseTrajectory3D(data[:, 1:4], np.roll(data[:, 4:8], 1, axis=1), data[:, 0] / 1e9)


def _independent_records(root: Path, temporal: str = "per_frame") -> pd.DataFrame:
    """Every run record evaluated here with evo directly (not through the project's evaluation code)."""
    from evo.core import metrics, sync
    from evo.core.geometry import GeometryException
    from evo.tools import file_interface

    study = next((root / "live").iterdir())
    gt = _ground_truth(study / "sequence" / "synthetic_courtyard")
    duration = gt.timestamps[-1] - gt.timestamps[0]
    rows = []
    for record_path in sorted((study / "runs" / temporal).rglob("run.json")):
        record = json.loads(record_path.read_text())
        key = record["key"]
        trajectory = record_path.parent / "trajectory.tum"
        ape, coverage = np.nan, 0.0
        if record["status"] == "OK" and trajectory.is_file() and trajectory.stat().st_size:
            est = file_interface.read_tum_trajectory_file(str(trajectory))
            coverage = (est.timestamps[-1] - est.timestamps[0]) / duration
            if est.num_poses >= 3:
                try:  # no association or a degenerate (e.g. motionless) estimate: not evaluable, APE stays NaN
                    gt_sync, est_sync = sync.associate_trajectories(gt, est, max_diff=0.01)
                    est_sync.align(gt_sync, correct_scale=True)
                except (sync.SyncException, GeometryException):
                    gt_sync = None
                if gt_sync is not None:
                    metric = metrics.APE(metrics.PoseRelation.translation_part)
                    metric.process_data((gt_sync, est_sync))
                    ape = metric.get_statistic(metrics.StatisticsType.rmse)
        rows.append({"branch": BRANCH_OF[key["corruption"]], "condition": key["corruption"],
                     "severity": key["severity"], "tracker": key["tracker"], "seed": key["seed"],
                     "valid": bool(np.isfinite(ape)), "ape": ape, "time_coverage": coverage,
                     "tracker_ran": record["status"] != "SETUP_ERROR"})
    return pd.DataFrame(rows)


def _page_table(root: Path, name: str) -> pd.DataFrame:
    return pd.read_csv(root / "figures" / f"tbl-live-synthetic-{name}.csv")


def test_every_planned_run_has_a_record(executed):
    records = _independent_records(executed)
    plan = _plan(executed)
    assert len(records) == len(plan.conditions()) * len(TRACKERS) * len(plan.seeds) == 20
    assert records["tracker_ran"].all()
    assert records[records["condition"] == "none"]["valid"].any(), "the clean sequence must be trackable"


def test_valid_rates_recomputed_from_records(executed):
    records = _independent_records(executed)
    expected = records.groupby(["branch", "tracker"]).agg(n_valid=("valid", "sum"), n_attempts=("valid", "size"))
    page = _page_table(executed, "rates").set_index(["branch", "method"])
    assert sorted(page.index) == sorted(expected.index)
    for index, row in expected.iterrows():
        assert (page.loc[index, "n_valid"], page.loc[index, "n_attempts"]) == (row["n_valid"], row["n_attempts"])


def test_paired_delta_and_wins_recomputed_from_records(executed):
    records = _independent_records(executed)
    expected = _paired_from_records(records)
    expected.loc[expected["condition"] == "none", ["condition"]] = "clean"
    assert len(expected) > 0, "no setting has a valid run of both trackers: nothing to compare"
    page = _page_table(executed, "delta")
    page["severity"] = page["severity"].fillna(0).astype(int)
    merged = expected.merge(page, on=["branch", "condition", "severity"], how="outer", indicator=True)
    assert (merged["_merge"] == "both").all(), merged[merged["_merge"] != "both"]
    assert np.allclose(merged["delta_x"], merged["delta_y"], rtol=1e-9, atol=1e-12)
    assert (merged["delta_ci_low"] <= merged["delta_y"] + 1e-12).all()
    assert (merged["delta_y"] <= merged["delta_ci_high"] + 1e-12).all()
    wins = _page_table(executed, "wins").set_index("branch")
    for branch, group in expected.groupby("branch"):
        assert wins.loc[branch, "n_paired"] == len(group)
        assert wins.loc[branch, "wins_a"] == int((group["delta"] < 0).sum())
        assert wins.loc[branch, "wins_b"] == int((group["delta"] > 0).sum())


def test_time_coverage_recomputed_from_records(executed):
    records = _independent_records(executed)
    expected = records.groupby(["branch", "tracker"])["time_coverage"].median()
    page = _page_table(executed, "coverage").set_index(["branch", "method"])["median_time_coverage"]
    for index, value in expected.items():
        assert page.loc[index] == pytest.approx(value, abs=1e-9)


def test_figures_have_provenance(executed):
    for name in ("failure", "selection", "correlations", "coverage"):
        stem = executed / "figures" / f"fig-live-synthetic-{name}"
        assert stem.with_suffix(".png").stat().st_size > 1000 and stem.with_suffix(".svg").is_file()
        sidecar = json.loads(stem.with_suffix(".json").read_text())
        assert sidecar["notebook"].endswith("live_study.ipynb") and len(sidecar["inputs"]) >= 20


def test_rerun_resumes_without_new_work(executed):
    from analysis.live.live_results import run_and_evaluate

    before = pd.read_csv(next((executed / "live").iterdir()) / "run_table_per_frame.csv")
    again = run_and_evaluate(_plan(executed), executed / "live", progress=False)
    assert set(again["sweep"]["action"]) == {"skipped"}
    assert set(again["variants"]["status"]) == {"reused"}
    after = again["table"]
    assert list(after["run_id"]) == list(before["run_id"])
    assert np.allclose(after["ape_rmse"].to_numpy(float), before["ape_rmse"].to_numpy(float), equal_nan=True)


def _paired_from_records(records: pd.DataFrame) -> pd.DataFrame:
    means = records[records["valid"]].groupby(["branch", "condition", "severity", "tracker"])["ape"].mean().unstack()
    paired = means.dropna(subset=[t for t in TRACKERS if t in means])
    return (paired["sparse_vo"] - paired["flow_vo"]).rename("delta").reset_index()


@pytest.fixture(scope="module")
def coherence(executed):
    import papermill

    parameters = {**PARAMETERS, "live_root": str(executed / "live"), "figures_dir": str(executed / "figures")}
    papermill.execute_notebook(str(PROJECT_ROOT / "notebooks" / "live_coherence.ipynb"),
                               str(executed / "live_coherence.executed.ipynb"), parameters=parameters,
                               kernel_name="python3", cwd=str(PROJECT_ROOT), progress_bar=False)
    return executed


def test_coherence_page_recomputed_from_records(coherence):
    study = next((coherence / "live").iterdir())
    fixed_records = sorted((study / "runs" / "fixed").rglob("run.json"))
    assert len(fixed_records) == 2 * 2 * 2 * 2  # families x severities x seeds x trackers; clean not repeated
    assert all(json.loads(p.read_text())["key"]["corruption"] != "none" for p in fixed_records)
    page = pd.read_csv(coherence / "figures" / "tbl-live-synthetic-coherence.csv")
    assert len(page) == 4 and set(page["condition"]) == {"gaussian_noise", "fog"}
    for temporal, column in (("per_frame", "delta_per_frame"), ("fixed", "delta_coherent")):
        records = _independent_records(coherence, temporal)
        expected = _paired_from_records(records)
        merged = page.merge(expected, on=["branch", "condition", "severity"], how="left")
        have = merged[column].notna()
        assert (have == merged["delta"].notna()).all(), temporal
        assert np.allclose(merged.loc[have, column], merged.loc[have, "delta"], rtol=1e-9, atol=1e-12)
    both = page["delta_per_frame"].notna() & page["delta_coherent"].notna()
    flipped = np.sign(page["delta_per_frame"]) != np.sign(page["delta_coherent"])
    assert (page["winner_changes"] == (both & flipped)).all()
    assert (coherence / "figures" / "fig-live-synthetic-coherence.png").is_file()


@pytest.mark.parametrize("name, n_frames, layout, has_depth", [("kitti_07_head160", 6, "kitti", False),
                                                               ("tum_fr1_xyz_head90", 6, "tum", True)])
def test_shared_sequence_heads_become_study_inputs(shared, tmp_path, name, n_frames, layout, has_depth):
    from analysis.live.live_records import ground_truth_of
    from runners.live_study import LivePlan, plan_variants, prepare_base_sequence, probe_stochastic, study_paths
    from runners.sequence_io import load_sequence

    plan = LivePlan(sequence=name, n_frames=n_frames, families=(("image_space", "gaussian_noise"),
                                                                ("geometry_aware", "flash")), severities=(2,))
    paths = study_paths(plan, tmp_path)
    base = prepare_base_sequence(plan, paths, shared / "sequences", progress=False)
    sequence = load_sequence(base)
    assert (len(sequence), sequence.layout, sequence.depth_paths is not None) == (n_frames, layout, has_depth)
    truth = ground_truth_of(name, base)
    assert truth.data[0, 0] >= sequence.timestamps[0] - 0.01 and truth.data[-1, 0] <= sequence.timestamps[-1] + 0.01
    stochastic = probe_stochastic(plan, base, paths)
    assert stochastic == {("image_space", "gaussian_noise"): True, ("geometry_aware", "flash"): False}
    variants = plan_variants(plan, base, paths, stochastic)
    assert [len(v.seeds) for v in variants] == [3, 1, 1, 1, 3]  # clean, noise x 3 repeats, flash once
