"""evo evaluation: the archive's convention reproduces summary.csv; records are cached by content and code."""
from __future__ import annotations

import json

import numpy as np
import pandas as pd
import pytest
from evo.core import lie_algebra
from evo.core.trajectory import PoseTrajectory3D

from analysis.archive.archive_layout import locate_runs
from analysis.archive.ground_truth import kitti_ground_truth, load_ground_truths
from analysis.core import evaluate
from analysis.core.evaluate import EvalTask, evaluate_pair, evaluate_runs
from runners.atomic_io import sha256_file
from runners.trajectory_io import read_tum_trajectory, trajectory_from_array


def synthetic_gt(n=60, dt=0.1):
    t = np.arange(n) * dt
    xyz = np.column_stack([np.cos(t / 3) * 20, np.sin(t / 3) * 20, 0.05 * t])
    yaw = t / 3 + np.pi / 2
    quat = np.column_stack([np.cos(yaw / 2), np.zeros(n), np.zeros(n), np.sin(yaw / 2)])
    return PoseTrajectory3D(xyz, quat, t)


def sim3_copy(traj, scale=0.5, shift=0.0, noise=0.0, seed=0):
    rng = np.random.default_rng(seed)
    rot = lie_algebra.so3_exp(np.array([0.1, -0.2, 0.7]))
    transform = lie_algebra.sim3(rot, np.array([3.0, -1.0, 2.0]), scale)
    est = PoseTrajectory3D(poses_se3=[p.copy() for p in traj.poses_se3], timestamps=traj.timestamps + shift)
    est.transform(transform)
    return PoseTrajectory3D(est.positions_xyz + rng.normal(0, noise, est.positions_xyz.shape),
                            est.orientations_quat_wxyz, est.timestamps)


def test_sim3_transformed_copy_has_zero_error_and_inputs_stay_untouched():
    gt = synthetic_gt()
    est = sim3_copy(gt)
    before = est.positions_xyz.copy()
    result = evaluate_pair(gt, est)
    assert result["associable"] and result["n_assoc"] == result["n_gt"] == result["n_est"] == 60
    assert result["ape_rmse"] < 1e-9 and result["rpe_rmse"] < 1e-9
    assert result["scale"] == pytest.approx(2.0)
    assert result["coverage"] == 1.0 and result["time_span_s"] == pytest.approx(5.9)
    assert np.array_equal(est.positions_xyz, before)


def test_noise_raises_error_and_partial_association_lowers_coverage():
    gt = synthetic_gt()
    noisy = sim3_copy(gt, noise=0.05)
    result = evaluate_pair(gt, noisy)
    assert 0.05 < result["ape_rmse"] < 0.3  # noise 0.05 in est units -> ~0.1 m after scale 2
    half = PoseTrajectory3D(noisy.positions_xyz[:30], noisy.orientations_quat_wxyz[:30], noisy.timestamps[:30])
    partial = evaluate_pair(gt, half)
    assert partial["n_assoc"] == 30 and partial["coverage"] == 0.5
    assert partial["t_first"] == 0.0 and partial["t_last"] == pytest.approx(2.9)


def test_no_association_and_units():
    gt = synthetic_gt()
    shifted = sim3_copy(gt, shift=1000.0)
    result = evaluate_pair(gt, shifted)
    assert not result["associable"] and result["n_assoc"] == 0 and np.isnan(result["ape_rmse"])
    assert "0.01 s" in result["error"]
    assert evaluate_pair(gt, sim3_copy(gt, noise=0.01), rpe_delta=2.0, rpe_unit="meters")["associable"]
    with pytest.raises(ValueError, match="rpe_unit"):
        evaluate_pair(gt, gt, rpe_unit="seconds")


@pytest.fixture(scope="module")
def archive_root(shared):
    """The verified, extracted authors' archive (from ``shared``'s tarball)."""
    from analysis.archive.archive_source import open_archive
    return open_archive(progress=False)


@pytest.fixture(scope="module")
def truths(archive_root, shared):
    return load_ground_truths(archive_root, shared / "kitti_odometry_poses", locate_runs(archive_root), cache=False)


# One run per ground-truth source and trajectory kind (dense DPVO/DROID, ORB keyframes, uniform-time 2D runs).
REFERENCE_RUNS = [
    ("kitti_clean", "dpvo", "00"),  # archive gt.tum (header line), 4541 dense poses
    ("kitti_clean", "droid", "07"),  # KITTI odometry poses + clean frame times
    ("kitti_clean", "orb", "10"),  # ORB keyframes only
    ("kitti_2d", "droid", "00_jpeg_compression_s3"),  # uniform frame times: ~20 % associate
    ("kitti_3d", "orb", "fog_00_3"),
    ("kitti_mixed", "dpvo", "mix_rain_contrast_00_5"),
    ("fourseasons", "dpvo", "neighborhood_2_train"),  # ground truth inside ape_results.zip, epoch stamps
]


def test_convention_reproduces_archived_summary(archive_root, truths):
    """APE/RPE/coverage from evo with the archive convention equal summary.csv to ~1e-12 m."""
    located = locate_runs(archive_root)
    checked = 0
    for group, method, seq in REFERENCE_RUNS:
        summary = pd.read_csv(archive_root / f"Results_Consolidated/{group}/{method}/summary.csv",
                              dtype={"sequence": str})
        ref = summary.set_index("sequence").loc[seq]
        loc = located[f"{group}/{method}/{seq}"]
        gt_key = loc.cell.sequence
        gt = trajectory_from_array(truths[gt_key].data)
        est = read_tum_trajectory(archive_root / loc.run_dir / "00000_KeyFrameTrajectory.txt")
        result = evaluate_pair(gt, est, **{k: evaluate.ARCHIVE_CONVENTION[k]
                                           for k in ("max_diff", "rpe_delta", "rpe_unit", "rpe_all_pairs")})
        assert result["ape_rmse"] == pytest.approx(ref["ape_rmse"], abs=1e-12, rel=1e-13), loc.run_dir
        assert result["rpe_rmse"] == pytest.approx(ref["rpe_rmse"], abs=1e-12, rel=1e-13), loc.run_dir
        assert result["n_assoc"] == ref["n_synced"] and result["n_gt"] == ref["gt_total"]
        assert 100 * result["coverage"] == pytest.approx(ref["coverage_pct"], abs=1e-9)
        checked += 1
    assert checked == len(REFERENCE_RUNS)


def _tasks(tmp_path, truths, n=3):
    gt = truths["00"]
    data = gt.data
    rng = np.random.default_rng(1)
    tasks = []
    for i in range(n):
        est = data[::3].copy()
        est[:, 1:4] = est[:, 1:4] * 0.5 + rng.normal(0, 0.05 * (i + 1), (len(est), 3))
        path = tmp_path / f"est{i}.txt"
        np.savetxt(path, est, fmt="%.9f")
        tasks.append(EvalTask(f"g/m/run{i}", str(path), sha256_file(path), "00", gt.fingerprint))
    bad = tmp_path / "bad.txt"
    bad.write_text("ts tx ty tz qx qy qz qw\n")
    tasks.append(EvalTask("g/m/bad", str(bad), sha256_file(bad), "00", gt.fingerprint))
    return tasks


def test_records_are_cached_and_invalidated_by_content(tmp_path, truths, monkeypatch):
    tasks = _tasks(tmp_path, truths)
    arrays = {"00": truths["00"].data}
    cache_root = tmp_path / "evaluation"
    first = evaluate_runs(tasks, arrays, workers=1, cache_root=cache_root, progress=False)
    assert first["g/m/bad"]["outcome"] == "MALFORMED" and "bad.txt" in first["g/m/bad"]["message"]
    assert all(first[t.run_id]["outcome"] == "OK" for t in tasks[:3])
    assert len(list(cache_root.glob("*.json"))) == 4
    record = json.loads(next(cache_root.glob("g__m__run0--*.json")).read_text())
    assert record["inputs"]["estimate"]["sha256"] == tasks[0].est_sha256
    assert record["convention"]["max_diff"] == 0.01 and record["code_version"] == evaluate.code_version()

    def fail(*args, **kwargs):
        raise AssertionError("a cached record was recomputed")
    monkeypatch.setattr(evaluate, "_evaluate_task", fail)
    second = evaluate_runs(tasks, arrays, workers=1, cache_root=cache_root, progress=False)
    assert second == first
    monkeypatch.undo()
    # Changed estimate content -> new key -> recomputed; a half-written record is ignored.
    changed = tasks[0].__class__(**{**tasks[0].__dict__, "est_sha256": "0" * 64})
    next(cache_root.glob("g__m__run1--*.json")).write_text("{ half")
    calls = []
    real = evaluate._evaluate_task
    monkeypatch.setattr(evaluate, "_evaluate_task", lambda t, c, *memo: calls.append(t.run_id) or real(t, c, *memo))
    third = evaluate_runs([changed, *tasks[1:]], arrays, workers=1, cache_root=cache_root, progress=False)
    assert sorted(calls) == ["g/m/run0", "g/m/run1"]
    assert third["g/m/run0"]["metrics"] == first["g/m/run0"]["metrics"]


def test_another_tolerance_that_pairs_the_same_poses_reuses_the_result_and_one_that_does_not_recomputes(
        tmp_path, truths, monkeypatch):
    """The audit's sensitivity grid evaluates the archive again under each tolerance: a run whose association
    is unchanged is read back (the tolerance is not part of what decides its metrics), a run whose association
    changes is evaluated again, never served the other tolerance's numbers."""
    gt = truths["00"]
    tasks = _tasks(tmp_path, truths)[:2]
    shifted = gt.data[::3].copy()
    shifted[:, 0] += 0.03  # 30 ms late: unpaired at 0.01 s, paired at 0.05 s
    shifted[:, 1:4] *= 0.5
    path = tmp_path / "late.txt"
    np.savetxt(path, shifted, fmt="%.9f")
    tasks.append(EvalTask("g/m/late", str(path), sha256_file(path), "00", gt.fingerprint))
    arrays, cache_root = {"00": gt.data}, tmp_path / "evaluation"
    tight = evaluate_runs(tasks, arrays, workers=1, cache_root=cache_root, progress=False)
    computed = []
    real = evaluate.evaluate_associated
    monkeypatch.setattr(evaluate, "evaluate_associated", lambda *a: computed.append(1) or real(*a))
    loose = evaluate_runs(tasks, arrays, workers=1, cache_root=cache_root, progress=False,
                          convention={"max_diff": 0.05})
    assert len(computed) == 1  # only the late run's association changed
    for task in tasks[:2]:
        assert loose[task.run_id]["metrics"] == tight[task.run_id]["metrics"]
        assert loose[task.run_id]["convention"]["max_diff"] == 0.05 and loose[task.run_id]["key"] != tight[task.run_id]["key"]
    assert tight["g/m/late"]["outcome"] == "UNASSOCIABLE" and loose["g/m/late"]["outcome"] == "OK"
    fresh = evaluate_runs(tasks, arrays, workers=1, cache=False, progress=False, convention={"max_diff": 0.05})
    assert {k: v["metrics"] for k, v in fresh.items()} == {k: v["metrics"] for k, v in loose.items()}


def test_process_pool_matches_inline(tmp_path, truths):
    tasks = _tasks(tmp_path, truths)
    arrays = {"00": truths["00"].data}
    inline = evaluate_runs(tasks, arrays, workers=1, cache=False, progress=False)
    pooled = evaluate_runs(tasks, arrays, workers=2, cache=False, progress=False)
    assert {k: v.get("metrics") for k, v in inline.items()} == {k: v.get("metrics") for k, v in pooled.items()}


def test_ground_truth_sources(truths):
    assert truths["00"].available and truths["00"].data.shape == (4541, 8)  # header line skipped
    assert truths["00"].source.value == "archive_tum"
    assert truths["05"].available and truths["05"].source.value == "kitti_odometry_poses"
    assert truths["neighborhood_2_train"].path.startswith("ape_results.zip!")
    assert truths["neighborhood_2_train"].data[0, 0] > 1e9  # Unix-epoch stamps kept as float64


def test_kitti_ground_truth_rejects_disagreeing_frame_list(tmp_path, shared):
    frames = tmp_path / "rgb_exp.txt"
    frames.write_text("".join(f"{0.1 * i:.4f} rgb/{i:06d}.png\n" for i in range(10)))
    truth = kitti_ground_truth("03", shared / "kitti_odometry_poses", [frames], tmp_path, cache=False)
    assert not truth.available and "10 frames but 03.txt has 801 poses" in truth.problem
    assert str(frames) in truth.problem
    missing = kitti_ground_truth("03", tmp_path / "nowhere", [frames], tmp_path, cache=False)
    assert not missing.available and "does not exist" in missing.problem
