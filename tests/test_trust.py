"""Issue 26: the signal tests give the right answer on runs built to have a known one.

Synthetic runs whose signal is built to predict the error must score AUROC near 1, an independent signal near
0.5, an anti-correlated one near 0; the AUROC agrees with scipy's Mann-Whitney U; the local-error window reads no
ground truth after the run's last frame; a column an older record lacks stays missing.
"""
from __future__ import annotations

import numpy as np
import pandas as pd
import pytest
from scipy.stats import mannwhitneyu

from analysis.live.trust import (
    CORRUPTED,
    BootstrapSpec,
    add_events_and_derived,
    auroc_table,
    reliability,
    silent_drift,
    weighted_auroc,
)
from analysis.live.trust_frames import frame_ground_truth, local_errors, lost_within, read_health, window_error
from runners.trackers.health import BASE, COLUMNS

N_FRAMES = 60


def _synthetic_frames(kind: str, n_runs: int = 8, seed: int = 0) -> pd.DataFrame:
    """Clean and corrupted runs of one tracker whose local error is drawn at random and whose inlier ratio is
    built from it: ``predictive`` (falls as the error grows), ``independent`` or ``anti`` (rises with it)."""
    rng = np.random.default_rng(seed)
    rows = []
    for run in range(n_runs):
        branch = "clean" if run < n_runs // 2 else "image_space"
        error = rng.lognormal(mean=-3 if branch == "clean" else -2.5, sigma=0.6, size=N_FRAMES)
        noise = rng.normal(0, 0.01, N_FRAMES)
        signal = {"predictive": 1 - error / error.max() + noise, "independent": rng.uniform(0, 1, N_FRAMES),
                  "anti": error / error.max() + noise}[kind]
        for frame in range(N_FRAMES):
            rows.append({"sequence": "synthetic", "method": "flow_vo", "branch": branch, "run_id": f"r{run}",
                         "frame": frame, "local_error": error[frame], "inlier_ratio": signal[frame],
                         "n_inliers": 100.0, "n_map_points": 100.0, "n_correspondences": 120.0,
                         "fb_survival": np.nan, "healthy": True, "lost_within": float(frame % 10 == 0)})
    return pd.DataFrame(rows)


def _auroc(kind: str) -> pd.Series:
    frames = add_events_and_derived(_synthetic_frames(kind))
    table = auroc_table(frames, BootstrapSpec(n_boot=200, rng_seed=1))
    return table.set_index(["branch", "event", "signal"]).loc[(CORRUPTED, "worst", "inlier_ratio")]


def test_a_signal_built_to_predict_the_error_scores_near_one():
    row = _auroc("predictive")
    assert row["auroc"] > 0.95 and row["low"] > 0.9 and row["n_runs"] == 4


def test_an_independent_signal_scores_near_one_half_with_an_interval_around_it():
    row = _auroc("independent")
    assert 0.4 < row["auroc"] < 0.6 and row["low"] < 0.5 < row["high"]


def test_an_anti_correlated_signal_scores_near_zero():
    row = _auroc("anti")
    assert row["auroc"] < 0.05 and row["high"] < 0.1


def test_a_branch_with_one_run_has_an_auroc_but_no_interval():
    """Resampling one run gives that run back every time: the interval is missing, not [x, x], and the page's
    verdict on it is not "flags"."""
    from analysis.live.trust_report import _interval, _verdict

    frames = add_events_and_derived(_synthetic_frames("predictive", n_runs=2))  # one clean run, one corrupted
    table = auroc_table(frames, BootstrapSpec(n_boot=50, rng_seed=1))
    row = table.set_index(["branch", "event", "signal"]).loc[("image_space", "worst", "inlier_ratio")]
    assert row["n_runs"] == 1 and row["auroc"] > 0.9 and np.isnan(row["low"]) and np.isnan(row["high"])
    assert "no interval" in _interval(row) and _verdict(row) == "does not reliably flag"


def test_the_worst_decile_is_the_clean_runs_top_ten_percent():
    frames = add_events_and_derived(_synthetic_frames("predictive"))
    clean = frames[frames["branch"] == "clean"]
    assert clean["worst"].mean() == pytest.approx(0.1, abs=0.01)
    assert frames[frames["branch"] != "clean"]["worst"].mean() > 0.1


def test_weighted_auroc_is_the_mann_whitney_u_over_the_pairs_and_weights_are_repeats():
    rng = np.random.default_rng(3)
    risk = rng.integers(0, 6, 200).astype(float)  # many ties
    label = (rng.uniform(size=200) < 0.3).astype(float)
    u = mannwhitneyu(risk[label == 1], risk[label == 0]).statistic
    assert weighted_auroc(risk, label)[0] == pytest.approx(u / ((label == 1).sum() * (label == 0).sum()))
    weights = rng.integers(0, 3, 200)
    repeated = np.repeat(np.arange(200), weights)
    assert weighted_auroc(risk, label, weights[None, :])[0] == pytest.approx(
        weighted_auroc(risk[repeated], label[repeated])[0])
    assert np.isnan(weighted_auroc(risk, np.zeros(200))[0])  # no event: missing, not 0.5


def _walk(n: int, seed: int = 0) -> np.ndarray:
    rng = np.random.default_rng(seed)
    poses = np.tile(np.eye(4), (n, 1, 1))
    poses[:, :3, 3] = np.cumsum(rng.normal(0, 0.1, (n, 3)) + [0.1, 0, 0], axis=0)
    return poses


def test_the_local_error_window_reads_no_ground_truth_after_the_last_frame():
    n, k = 20, 4
    times = np.arange(n) * 0.1
    truth = _walk(n + 10)
    estimate = truth[:n].copy()
    estimate[:, :3, 3] *= 3.0
    estimate[8:, :3, 3] += np.random.default_rng(1).normal(0, 0.02, (n - 8, 3))
    gt_rows = np.column_stack([np.arange(n + 10) * 0.1, truth[:, :3, 3], np.tile([0, 0, 0, 1.0], (n + 10, 1))])
    poisoned = gt_rows.copy()
    poisoned[n:, 1:4] = 1e6  # ground truth after the run's last frame: absurd on purpose
    errors = local_errors(estimate, frame_ground_truth(gt_rows[:n], times), times, k)
    assert np.array_equal(errors, local_errors(estimate, frame_ground_truth(poisoned, times), times, k),
                          equal_nan=True)
    assert np.isnan(errors[n - k:]).all() and np.isfinite(errors[:n - k]).all()
    assert np.allclose(errors[:4], 0, atol=1e-9)  # a scaled copy of the truth has no error after Sim(3)
    last = frame_ground_truth(gt_rows, times)  # only the run's frames are ever kept
    assert last.shape == (n, 4, 4)


def test_window_error_is_evo_rpe_after_the_windows_own_sim3_alignment():
    truth = _walk(6, seed=2)
    times = np.arange(6) * 0.1
    moved = truth.copy()
    moved[:, :3, 3] = 0.5 * truth[:, :3, 3] + [3, -1, 2]
    assert window_error(moved, truth, times) == pytest.approx(0, abs=1e-9)
    bent = moved.copy()
    bent[3:, 1, 3] += 0.2
    assert window_error(bent, truth, times) > 0.01


def test_a_window_with_an_untracked_frame_or_across_two_maps_is_missing():
    n = 12
    times = np.arange(n) * 0.1
    truth = _walk(n)
    estimate = truth.copy()
    estimate[6] = np.nan
    errors = local_errors(estimate, truth, times, 3)
    assert np.isnan(errors[3:7]).all() and np.isfinite(errors[:3]).all()
    segments = np.array([0] * 5 + [1] * 7)
    split = local_errors(truth, truth, times, 3, segments)
    assert np.isnan(split[2:5]).all() and np.isfinite(split[5:9]).all()


def test_lost_within_marks_the_k_frames_before_a_loss_and_never_reads_past_the_end():
    tracked = np.array([1, 1, 1, 1, 1, 0, 0, 1, 1, 1], bool)
    assert np.array_equal(lost_within(tracked, 2), [0, 0, 0, 1, 1, np.nan, np.nan, 0, np.nan, np.nan],
                          equal_nan=True)


def test_an_old_state_file_lacks_the_ratio_columns_and_reads_them_as_missing(tmp_path):
    path = tmp_path / "tracking_state.csv"
    path.write_text(",".join(BASE) + "\n0,0.0,OK,10,20,1\n1,0.1,LOST,0,20,0\n")
    table = read_health(path)
    assert set(COLUMNS) <= set(table.columns)
    assert table["inlier_ratio"].isna().all() and table["fb_survival"].isna().all()
    assert table["n_inliers"].tolist() == [10, 0]


def test_silent_drift_counts_worst_frames_the_tracker_called_ok_and_reliability_bins_the_signal():
    frames = add_events_and_derived(_synthetic_frames("predictive"))
    frames.loc[frames.index[::2], "healthy"] = False
    silent = silent_drift(frames).set_index("branch")
    worst = frames[(frames["branch"] == "image_space") & (frames["worst"] == 1)]
    assert silent.loc["image_space", "n_worst"] == len(worst)
    assert silent.loc["image_space", "n_silent"] == int(worst["healthy"].sum())
    curve = reliability(frames)
    ratio = curve[curve["signal"] == "inlier_ratio"].sort_values("bin")
    assert len(ratio) == 5 and ratio["error_q50"].is_monotonic_decreasing


def test_runs_without_the_ratio_columns_count_as_missing_for_those_signals_and_get_no_combined_value():
    frames = _synthetic_frames("predictive")
    old = frames["run_id"].isin(["r0", "r5"])  # one clean and one corrupted record written before 0.3.0
    frames.loc[old, ["inlier_ratio", "n_correspondences"]] = np.nan
    frames = add_events_and_derived(frames)
    assert frames.loc[old, "combined"].isna().all() and frames.loc[~old, "combined"].notna().all()
    table = auroc_table(frames, BootstrapSpec(n_boot=50)).set_index(["branch", "event", "signal"])
    assert table.loc[(CORRUPTED, "worst", "inlier_ratio"), "n_runs"] == 3
    assert table.loc[(CORRUPTED, "worst", "n_inliers"), "n_runs"] == 4


def test_window_error_equals_evo_rpe_on_the_sim3_aligned_trajectories():
    from evo.core import metrics
    from evo.core.trajectory import PoseTrajectory3D
    from scipy.spatial.transform import Rotation

    rng = np.random.default_rng(7)
    for trial in range(5):
        truth = _walk(7, seed=trial)
        truth[:, :3, :3] = Rotation.from_rotvec(np.cumsum(rng.normal(0, 0.05, (7, 3)), axis=0)).as_matrix()
        est = truth.copy()
        est[:, :3, :3] = Rotation.from_rotvec(rng.normal(0, 0.02, (7, 3))).as_matrix() @ truth[:, :3, :3]
        est[:, :3, 3] = 2.5 * truth[:, :3, 3] + rng.normal(0, 0.05, (7, 3))
        times = np.arange(7) * 0.1
        reference = PoseTrajectory3D(poses_se3=list(truth), timestamps=times)
        estimate = PoseTrajectory3D(poses_se3=list(est), timestamps=times)
        estimate.align(reference, correct_scale=True)
        rpe = metrics.RPE(metrics.PoseRelation.translation_part, delta=1, delta_unit=metrics.Unit.frames)
        rpe.process_data((reference, estimate))
        assert window_error(est, truth) == pytest.approx(rpe.get_statistic(metrics.StatisticsType.rmse), rel=1e-9)


def test_with_no_study_run_the_page_data_is_empty_says_so_and_still_draws(tmp_path):
    from analysis.live.trust_figures import figure_aurocs, figure_exemplars, figure_reliability
    from analysis.live.trust_report import findings_markdown, studies_table, trust_data

    study = {"sequence": "synthetic_courtyard", "scene": {"width": 96, "height": 72, "n_frames": 10, "seed": 0}}
    data = trust_data([study], tmp_path, progress=False)
    assert data.frames.empty and data.aurocs.empty and data.run_tables == []
    assert "No live study run table was found" in findings_markdown(data)
    assert studies_table([study], tmp_path)["found"].tolist() == [False]
    for figure in (figure_exemplars(data.frames, data.aurocs), figure_aurocs(data.aurocs),
                   figure_reliability(data.reliability)):
        assert "no run records were read" in figure.axes[0].texts[0].get_text()


def test_the_findings_say_how_many_runs_lack_the_ratio_columns():
    from analysis.live.trust_report import old_records_sentence

    inputs = pd.DataFrame({"sequence": ["s", "s"], "method": ["flow_vo", "flow_vo"],
                           "tracker_version": ["0.2.0", "0.3.0"], "n_runs": [3, 5], "n_with_ratios": [0, 5]})
    assert old_records_sentence(inputs).startswith("3 of the 8 runs read carry no ratio columns")
    assert old_records_sentence(inputs.iloc[1:]) == ""


def test_a_tracker_missing_on_one_sequence_gets_a_cell_that_says_so_not_an_empty_axis():
    """Two sequences, flow_vo on both, sparse_vo (in another sequence's grid only) on one: its cell on the other
    says no run was read; a cell whose runs were read but gave nothing to bin says that instead."""
    import matplotlib.pyplot as plt

    from analysis.live.trust_figures import figure_aurocs, figure_reliability

    first = _synthetic_frames("predictive")
    second = _synthetic_frames("predictive", seed=1).assign(sequence="other")
    third = _synthetic_frames("predictive", seed=2).assign(method="sparse_vo")
    frames = add_events_and_derived(pd.concat([first, second, third], ignore_index=True))
    aurocs = auroc_table(frames, BootstrapSpec(n_boot=20))
    curves = reliability(frames)
    for fig in (figure_aurocs(aurocs), figure_reliability(curves, frames)):
        cells = {ax.get_title(): [t.get_text() for t in ax.texts] for ax in fig.axes}
        assert cells["sparse_vo on other"] == ["no run of sparse_vo\nread on other"]
        assert cells["flow_vo on other"] == [] and fig.axes[0].get_legend() is not None  # the legend on a drawn cell
        plt.close(fig)
    curves = curves[~((curves["sequence"] == "synthetic") & (curves["method"] == "sparse_vo"))]
    fig = figure_reliability(curves, frames)
    cells = {ax.get_title(): [t.get_text() for t in ax.texts] for ax in fig.axes}
    assert cells["sparse_vo on synthetic"] == ["runs read, but too few frames\nwith a local error to bin"]
    plt.close(fig)
