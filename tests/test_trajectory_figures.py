"""Top-down trajectory figures: estimates aligned as evaluated, missing ones drawn as such, the right runs picked."""
from __future__ import annotations

import numpy as np
import pandas as pd
import pytest
from scipy.spatial.transform import Rotation

from analysis.core.trajectory_figures import Estimate, Panel, aligned_by_time, small_multiples, top_down_mode
from analysis.core.verdict_figures import pick_exemplars


def rows(positions: np.ndarray) -> np.ndarray:
    return np.column_stack([np.arange(len(positions)) * 0.1, positions, np.tile([0, 0, 0, 1.0], (len(positions), 1))])


def loop(n: int = 80) -> np.ndarray:
    a = np.linspace(0, 2 * np.pi, n)
    return np.column_stack([20 * np.cos(a), 0.3 * np.sin(3 * a), 10 * np.sin(a)])  # KITTI-like: x-z ground plane


def test_a_similarity_copy_is_drawn_on_top_of_the_ground_truth():
    gt = rows(loop())
    est = gt.copy()
    est[:, 1:4] = 0.1 * Rotation.from_euler("y", 40, degrees=True).apply(gt[:, 1:4]) + 3.0
    assert aligned_by_time(gt, est) == pytest.approx(gt[:, 1:4], abs=1e-6)
    far = est.copy()
    far[:, 0] += 100.0  # nothing associates: None, never a misleading drawing
    assert aligned_by_time(gt, far) is None


def test_the_view_is_the_ground_plane():
    assert top_down_mode(loop()).value == "xz"
    assert top_down_mode(loop()[:, [0, 2, 1]]).value == "xy"


def test_a_missing_trajectory_is_an_explicit_entry_of_its_panel():
    gt = loop()
    panel = Panel("fog s3", gt, (Estimate("A", gt + 0.1, "tab:blue"), Estimate("B", None, "tab:red", "EMPTY")))
    fig = small_multiples([panel, Panel("clean", gt, (Estimate("A", gt, "tab:blue"),))])
    texts = [t.get_text() for ax in fig.axes for t in ax.texts]
    assert any("B: no trajectory (EMPTY)" in t for t in texts)
    assert len(fig.axes) == 2 and fig.axes[0].get_title().startswith("fog s3")
    labels = [t.get_text() for t in fig.legends[0].get_texts()]
    assert labels == ["ground truth", "A"]


def test_exemplars_take_one_run_per_verdict_at_its_median_ratio():
    table = pd.DataFrame({"verdict": ["tracked", "tracked", "tracked", "drifted", "failed"],
                          "ape_ratio": [0.01, 0.05, 0.10, 0.4, np.nan], "run_id": list("abcde")})
    picked = pick_exemplars(table)
    assert picked["run_id"].tolist() == ["b", "d", "e"]  # no degenerate run here: no panel invented for it


def test_live_panels_pick_the_clean_run_and_the_worst_valid_one_per_branch(tmp_path):
    from analysis.live.live_records import LiveGroundTruth
    from analysis.live.live_trajectories import tracker_panels

    gt_rows = rows(loop())
    gt = LiveGroundTruth("scene", gt_rows, gt_rows[:, 0], "gt.txt", "fp")
    paths = {}
    for name, noise in (("clean", 0.01), ("fog_good", 0.05), ("fog_bad", 1.0)):
        est = gt_rows.copy()
        est[:, 1:4] += np.random.default_rng(0).normal(0, noise, est[:, 1:4].shape)
        paths[name] = tmp_path / f"{name}.tum"
        np.savetxt(paths[name], est)
    table = pd.DataFrame({
        "method": "flow_vo", "branch": ["clean", "geometry_aware", "geometry_aware", "geometry_aware", "image_space"],
        "condition": ["clean", "fog", "fog", "fog", "snow"], "severity": [np.nan, 3, 3, 5, 3], "seed": [0, 0, 1, 0, 0],
        "valid": pd.array([True, True, True, False, False], dtype="boolean"), "status": ["OK", "OK", "OK", "CRASH", "EMPTY"],
        "ape_ratio": [0.001, 0.01, 0.2, np.nan, np.nan], "verdict": ["tracked", "tracked", "drifted", "failed", "failed"],
        "est_path": [str(paths["clean"]), str(paths["fog_good"]), str(paths["fog_bad"]), None, None]})
    panels = {p.title: p for p in tracker_panels(table, gt)}
    assert set(panels) == {"flow_vo: clean", "flow_vo: worst valid geometry-aware", "flow_vo: worst valid image-space"}
    assert "seed 1" in panels["flow_vo: worst valid geometry-aware"].subtitle  # the 0.2 run, not the 0.01 one
    assert panels["flow_vo: worst valid image-space"].estimates[0].positions is None  # no valid run: drawn as none


@pytest.mark.slow
def test_archive_family_panels_cover_every_family_with_the_three_trackers(shared):
    from analysis.archive.archive_layout import locate_runs
    from analysis.archive.archive_source import open_archive
    from analysis.archive.ground_truth import load_ground_truths
    from analysis.archive.run_table import build_run_table
    from analysis.archive.trajectory_panels import family_panels
    from runners.vocabulary import FAMILIES

    root = open_archive(progress=False)
    table = build_run_table(root, shared / "kitti_odometry_poses", workers=2, progress=False)
    truths = load_ground_truths(root, shared / "kitti_odometry_poses", locate_runs(root))
    panels = family_panels(table, root, {k: v.data for k, v in truths.items() if v.available}, severity=3)
    in_paper = {f.name for f in FAMILIES if f.in_paper}
    assert {p.title.rsplit(" s3", 1)[0].replace(" + ", "+").replace(" ", "_") for p in panels} == in_paper
    for panel in panels:
        assert [e.label for e in panel.estimates] == ["ORB-SLAM2", "DPVO", "DROID-SLAM"]
        assert all(e.positions is None or len(e.positions) >= 3 for e in panel.estimates)
    drawn = [e for p in panels for e in p.estimates if e.positions is not None]
    assert len(drawn) > 40 and max(len(e.positions) for e in drawn) > 4000  # the learned trackers: every frame
