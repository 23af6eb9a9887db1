"""The live_trust page on a tiny live study: it reads the study's records (tracks nothing), opens with generated
findings, saves its figures with sidecars, and its numbers are recomputed here from the run files with evo."""
from __future__ import annotations

import json
import os
from pathlib import Path

import nbformat
import numpy as np
import pandas as pd
import pytest

os.environ.setdefault("MPLBACKEND", "Agg")

from runners.config import PROJECT_ROOT  # noqa: E402

pytestmark = pytest.mark.slow  # real trackers: outside the fast loop

NOTEBOOK = PROJECT_ROOT / "notebooks" / "live_trust.ipynb"
SCENE = {"width": 160, "height": 120, "n_frames": 24, "seed": 0}
STUDY = {"sequence": "synthetic_courtyard", "scene": SCENE}
HORIZON = 4


@pytest.fixture(scope="module")
def study(tmp_path_factory):
    from analysis.live.live_results import run_and_evaluate
    from runners.live_study import LivePlan

    root = tmp_path_factory.mktemp("trust")
    plan = LivePlan.from_parameters(sequence="synthetic_courtyard", scene=SCENE,
                                    families=[["image_space", "gaussian_noise"]], severities=(2, 5), seeds=(0, 1),
                                    trackers=("sparse_vo", "flow_vo"), workers=2, timeout_s=120)
    run_and_evaluate(plan, root / "live", progress=False)
    return root


@pytest.fixture(scope="module")
def executed(study):
    import papermill

    parameters = {"studies": [STUDY, {"sequence": "tum_fr1_xyz_head90", "n_frames": 30}], "horizon": HORIZON,
                  "n_boot": 100, "live_root": str(study / "live"), "figures_dir": str(study / "figures")}
    before = {p: p.stat().st_mtime_ns for p in (study / "live").rglob("run.json")}
    papermill.execute_notebook(str(NOTEBOOK), str(study / "live_trust.ipynb"), parameters=parameters,
                               kernel_name="python3", cwd=str(PROJECT_ROOT), progress_bar=False)
    after = {p: p.stat().st_mtime_ns for p in (study / "live").rglob("run.json")}
    assert before == after  # no run was added or rewritten: the page only reads
    return study


def test_the_page_opens_with_generated_findings_before_any_table_or_figure(executed):
    nb = nbformat.read(executed / "live_trust.ipynb", as_version=4)
    outputs = [o for c in nb.cells if c.cell_type == "code" for o in c.get("outputs", [])]
    first = next(o for o in outputs if o.get("output_type") in ("display_data", "execute_result"))
    text = first["data"].get("text/markdown", "")
    assert "On synthetic_courtyard" in text and "AUROC" in text and "Silent drift" in text


def test_every_figure_and_table_has_a_sidecar_naming_the_run_tables_read(executed):
    figures = executed / "figures"
    for stem in ("fig-live-trust-exemplars", "fig-live-trust-auroc", "fig-live-trust-reliability",
                 "tbl-live-trust-auroc", "tbl-live-trust-silent"):
        sidecar = json.loads((figures / f"{stem}.json").read_text())
        assert any("run_table_per_frame.csv" in entry["path"] for entry in sidecar["inputs"])


def test_the_numbers_are_recomputed_from_the_run_files_with_evo(executed):
    """One run's local error recomputed with evo's own file reader and alignment; the AUROC table's point
    estimate recomputed from the page's frames with scipy's Mann-Whitney U."""
    from evo.core import metrics, sync
    from evo.tools import file_interface
    from scipy.stats import mannwhitneyu

    from analysis.live.trust import BootstrapSpec
    from analysis.live.trust_report import trust_data

    data = trust_data([STUDY], executed / "live", horizon=HORIZON, spec=BootstrapSpec(n_boot=100), progress=False)
    table = pd.read_csv(executed / "figures" / "tbl-live-trust-auroc.csv")
    assert set(table["method"]) == {"sparse_vo", "flow_vo"}
    frames = data.frames
    run_id = sorted(frames.loc[frames["method"] == "flow_vo", "run_id"].unique())[0]
    run = frames[frames["run_id"] == run_id].sort_values("frame")
    folder = Path(next(executed.glob("live/*/runs/per_frame"))) / run_id.split("/", 1)[1]
    est = file_interface.read_tum_trajectory_file(str(folder / "tracker_output" / "trajectory.tum"))
    gt_csv = next(executed.glob("live/*/sequence/synthetic_courtyard/groundtruth.csv"))
    rows = np.loadtxt(gt_csv, delimiter=",", skiprows=1)
    from evo.core.trajectory import PoseTrajectory3D

    gt = PoseTrajectory3D(rows[:, 1:4], np.roll(rows[:, 4:8], 1, axis=1), rows[:, 0] / 1e9)
    t = 3
    window = est.timestamps[t:t + HORIZON + 1]
    est_w = PoseTrajectory3D(poses_se3=[est.poses_se3[i] for i in range(t, t + HORIZON + 1)], timestamps=window)
    gt_w, est_w = sync.associate_trajectories(gt, est_w, max_diff=0.01)
    est_w.align(gt_w, correct_scale=True)
    rpe = metrics.RPE(metrics.PoseRelation.translation_part, delta=1, delta_unit=metrics.Unit.frames)
    rpe.process_data((gt_w, est_w))
    assert run.set_index("frame").loc[t, "local_error"] == pytest.approx(rpe.get_statistic(metrics.StatisticsType.rmse))
    assert run["local_error"].iloc[-HORIZON:].isna().all()
    # the first tracker whose corrupted frames hold both classes (which one does depends on how far the tracker's
    # corrupted error exceeds its own clean 90th percentile: flow_vo 0.4.0's clean runs are so accurate that every
    # corrupted frame of this tiny study can be an event)
    checked = 0
    for method in ("flow_vo", "sparse_vo"):
        cell = frames[(frames["method"] == method) & (frames["branch"] != "clean")].dropna(
            subset=["worst", "inlier_ratio"])
        positive, negative = cell[cell["worst"] == 1], cell[cell["worst"] == 0]
        if not (len(positive) and len(negative)):
            continue
        u = mannwhitneyu(-positive["inlier_ratio"], -negative["inlier_ratio"]).statistic
        row = data.aurocs.set_index(["sequence", "method", "branch", "event", "signal"]).loc[
            ("synthetic_courtyard", method, "corrupted", "worst", "inlier_ratio")]
        assert row["auroc"] == pytest.approx(u / (len(positive) * len(negative)))
        checked += 1
    assert checked, "no tracker's corrupted frames hold both events and non-events: nothing to recompute"


def test_a_study_that_was_never_run_is_listed_as_missing(executed):
    from analysis.live.trust_report import studies_table

    table = studies_table([STUDY, {"sequence": "tum_fr1_xyz_head90", "n_frames": 30}], executed / "live")
    assert table["found"].tolist() == [True, False]
