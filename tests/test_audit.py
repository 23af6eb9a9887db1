"""The coverage/timestamp audit's findings, asserted from the archive, and the frame-index re-evaluation."""
from __future__ import annotations

import numpy as np
import pandas as pd
import pytest

from analysis.archive import audit
from runners.trajectory_io import TrajectoryFormatError

pytestmark = pytest.mark.slow  # real trackers, the whole archive or process kills: outside the fast loop


def _synthetic_gt(n: int = 60, seed: int = 0) -> np.ndarray:
    rng = np.random.default_rng(seed)
    stamps = np.cumsum(0.1036 + rng.uniform(-0.001, 0.001, n)) - 0.1036
    gt = np.zeros((n, 8))
    gt[:, 0] = stamps
    gt[:, 1] = np.linspace(0, 30, n)  # straight line, 0.5 m per frame
    gt[:, 2] = np.sin(np.linspace(0, 3, n)) * 5
    gt[:, 7] = 1.0
    return gt


def _write(path, lines):
    path.write_text("\n".join(lines) + "\n")
    return path


def test_frame_list_parsing_errors_name_file_and_line(tmp_path):
    bad = _write(tmp_path / "rgb_exp.txt", ["0.0 rgb/000000.png", "0.1 rgb/frame.png"])
    with pytest.raises(TrajectoryFormatError, match=r"rgb_exp.txt: line 2"):
        audit.read_frame_index(bad)


def test_resynthesized_constant_step_is_diagnosed_and_index_association_repairs_it(tmp_path):
    gt = _synthetic_gt(200)
    n = len(gt)
    given = np.arange(n) * 0.1050  # re-synthesized constant step, drifting from the true stamps
    frames = _write(tmp_path / "rgb_exp.txt", [f"{t:.7f} rgb/{i:06d}.png" for i, t in enumerate(given)])
    record = audit.audit_frame_stamps(audit.read_frame_index(frames), gt[:, 0])
    assert record["cause"] == audit.StampCause.RESYNTHESIZED.value
    assert record["offset_last_s"] == pytest.approx(given[-1] - gt[-1, 0])
    assert record["n_nearest_wrong_frame"] > 0 and record["n_within_own_frame"] < n
    # the estimate is the ground truth itself (scaled): by index it must be exact, by time it is not
    est = gt.copy()
    est[:, 0] = given
    est[:, 1:4] *= 0.5
    est_path = _write(tmp_path / "traj.txt", [" ".join(f"{v:.9f}" for v in row) for row in est])
    result = audit.reevaluate(est_path, frames, gt, rpe_delta_m=5.0)
    assert result["index_coverage"] == 1.0 and result["index_ape_rmse"] == pytest.approx(0.0, abs=1e-6)
    assert result["index_rpe_m_rmse"] == pytest.approx(0.0, abs=1e-6)
    assert result["time_n_assoc"] < n and result["time_ape_rmse"] > 1e-3


def test_matching_stamps_give_identical_time_and_index_results(tmp_path):
    gt = _synthetic_gt(seed=1)
    frames = _write(tmp_path / "rgb_exp.txt", [f"{t:.9f} rgb/{i:06d}.png" for i, t in enumerate(gt[:, 0])])
    assert audit.audit_frame_stamps(audit.read_frame_index(frames), gt[:, 0])["cause"] == audit.StampCause.MATCH.value
    rng = np.random.default_rng(2)
    est = gt[::3].copy()  # keyframes only
    est[:, 1:4] += rng.normal(0, 0.2, (len(est), 3))
    est_path = _write(tmp_path / "traj.txt", [" ".join(f"{v:.9f}" for v in row) for row in est])
    result = audit.reevaluate(est_path, frames, gt, rpe_delta_m=5.0)
    assert result["index_n_assoc"] == result["time_n_assoc"] == len(est)
    assert result["index_ape_rmse"] == pytest.approx(result["time_ape_rmse"], rel=1e-12)


@pytest.fixture(scope="module")
def archive(shared):
    from analysis.archive.archive_source import open_archive
    return open_archive(progress=False)


@pytest.fixture(scope="module")
def light_table(archive):
    """The run-table columns the audit needs, from the archive's layout (no evaluation)."""
    from analysis.archive.archive_layout import locate_runs
    from analysis.archive.run_table import read_archived_summaries
    summaries = read_archived_summaries(archive)
    rows = []
    for run_id, loc in locate_runs(archive).items():
        cell = loc.cell
        summary = summaries.get((cell.group.value, cell.method.value, cell.condition_folder)) or {}
        rows.append({"run_id": run_id, "group": cell.group.value, "branch": cell.branch.value,
                     "method": cell.method.value, "sequence": cell.sequence, "condition": cell.condition,
                     "severity": cell.severity, "run_dir": loc.run_dir, "status": summary.get("status"),
                     "archived_coverage_pct": summary.get("coverage_pct"), "n_synced": summary.get("n_synced"),
                     "gt_total": summary.get("gt_total")})
    return pd.DataFrame(rows)


@pytest.fixture(scope="module")
def kitti00(archive):
    from analysis.archive.ground_truth import kitti00_ground_truth
    return kitti00_ground_truth(archive).data


@pytest.fixture(scope="module")
def stamps(light_table, archive, kitti00):
    corrupted = light_table[light_table["sequence"] == "00"]
    return audit.stamp_audit(corrupted, archive, {"00": kitti00}, progress=False).merge(
        light_table[["run_id", "n_synced", "gt_total"]], on="run_id")


def test_low_coverage_cause_holds_for_every_image_space_run_and_no_other(stamps):
    image = stamps[stamps["group"] == "kitti_2d"]
    others = stamps[stamps["group"] != "kitti_2d"]
    assert len(image) == 43 + 63 + 63 and len(others) > 100
    assert (image["cause"] == audit.StampCause.RESYNTHESIZED.value).all()
    assert np.allclose(image["given_step_s"], 0.10375, atol=1e-9)
    assert (image["offset_max_abs_s"] > 0.4).all()
    assert (others["cause"] == audit.StampCause.MATCH.value).all()
    # DPVO/DROID export every frame: the archive's synced count is exactly the frames that nearest-time
    # association can place within 0.01 s of some ground-truth stamp, most of them on the wrong frame.
    learned = image[image["method"].isin(["dpvo", "droid"]) & image["n_synced"].notna()]
    assert len(learned) == 43 + 63
    assert (learned["n_nearest_matched"] == learned["n_synced"].astype(int)).all()
    assert (learned["n_nearest_wrong_frame"] > 0.5 * learned["n_nearest_matched"]).all()
    truncated = image[image["truncated"]]
    assert set(truncated["condition"]) == {"motion_blur"} and set(truncated["severity"]) == {3}
    assert (truncated["n_frames"] == 4198).all()
    findings = audit.stamp_findings(stamps)
    assert any("kitti_2d/dpvo: 43 of 43 runs were given re-synthesized timestamps" in s for s in findings)


def test_reevaluation_reproduces_archived_value_by_time_and_full_coverage_by_index(archive, light_table, kitti00):
    row = light_table[light_table["run_id"] == "kitti_2d/dpvo/00_brightness_s1"].iloc[0]
    run_dir = archive / row["run_dir"]
    result = audit.reevaluate(run_dir / "00000_KeyFrameTrajectory.txt", run_dir / "rgb_exp.txt", kitti00)
    from analysis.archive.run_table import read_archived_summaries
    archived = read_archived_summaries(archive)[("kitti_2d", "dpvo", "00_brightness_s1")]
    assert result["time_ape_rmse"] == pytest.approx(archived["ape_rmse"], rel=1e-12)
    assert result["time_n_assoc"] == archived["n_synced"]
    assert result["index_coverage"] == 1.0 and result["n_unmapped"] == 0
    assert result["index_ape_rmse"] > result["time_ape_rmse"] + 10.0  # the published value is optimistic


def test_corrected_table_replaces_only_reevaluated_rows():
    table = pd.DataFrame({"run_id": ["a", "b", "c"], "status": ["OK", "UNASSOCIABLE", "MISSING"],
                          "valid": pd.array([True, False, pd.NA], dtype="boolean"), "ape_rmse": [1.0, np.nan, np.nan],
                          "rpe_rmse": [0.1, np.nan, np.nan], "n_assoc": [10, 0, pd.NA], "coverage": [0.2, 0.0, np.nan],
                          "status_message": ["", "none within 0.01 s", ""]})
    re = pd.DataFrame({"run_id": ["a", "b"], "index_associable": [True, True], "index_ape_rmse": [2.0, 3.0],
                       "index_rpe_rmse": [0.2, 0.3], "index_n_assoc": [50, 40], "index_coverage": [1.0, 0.8]})
    out = audit.corrected_run_table(table, re).set_index("run_id")
    assert out.loc["a", "ape_rmse"] == 2.0 and out.loc["a", "ape_rmse_time"] == 1.0
    assert out.loc["b", "status"] == "OK" and bool(out.loc["b", "valid"])
    assert out.loc["c", "status"] == "MISSING" and pd.isna(out.loc["c", "valid"])  # never imputed


def test_reevaluate_table_writes_one_record_per_run_and_reuses_it(archive, light_table, kitti00, tmp_path, monkeypatch):
    rows = light_table[light_table["run_id"].isin(["kitti_3d/orb/fog_00_1", "kitti_mixed/orb/mix_fog_contrast_00_1"])]
    rows = rows.assign(status="OK")
    first = audit.reevaluate_table(rows, archive, {"00": kitti00}, cache_root=tmp_path, progress=False)
    assert len(first) == 2 and len(list(tmp_path.glob("*.json"))) == 2
    assert np.allclose(first["index_ape_rmse"], first["time_ape_rmse"], rtol=1e-12)  # stamps match here

    def fail(*args, **kwargs):
        raise AssertionError("a cached record was recomputed")
    from analysis.archive import reevaluation
    monkeypatch.setattr(reevaluation, "reevaluate_arrays", fail)
    again = audit.reevaluate_table(rows, archive, {"00": kitti00}, cache_root=tmp_path, progress=False)
    pd.testing.assert_frame_equal(first, again)


def test_rpe_findings_name_the_keyframe_problem():
    comparison = pd.DataFrame({"branch": ["clean"] * 3, "method": ["orb", "dpvo", "droid"], "runs": [11] * 3,
                               "median_poses": [686, 1201, 1201], "rpe_1frame_median": [0.21, 0.35, 0.43],
                               "rpe_distance_median": [7.37, 44.1, 49.5]})
    (sentence,) = audit.rpe_findings(comparison, 100.0)
    assert "orb 0.21 m, dpvo 0.35 m, droid 0.43 m" in sentence and "100 m apart" in sentence
    assert "orb 686, dpvo 1201" in sentence and "orb 7.37 m" in sentence


def test_stamp_findings_do_not_give_orb_rows_the_learned_trackers_counts():
    base = {"group": "kitti_2d", "cause": audit.StampCause.RESYNTHESIZED.value, "given_step_s": 0.10375,
            "gt_step_mean_s": 0.1036, "offset_max_abs_s": 0.44, "n_within_own_frame": 900, "n_nearest_matched": 4000,
            "n_nearest_wrong_frame": 3000, "truncated": False, "subsampled": False, "condition": "fog", "severity": 1}
    stamps = pd.DataFrame([{**base, "method": "dpvo", "n_assoc": 4000, "n_est": 4541},
                           {**base, "method": "orb", "n_assoc": 310, "n_est": 1500}])
    findings = audit.stamp_findings(stamps)
    orb = next(s for s in findings if s.startswith("kitti_2d/orb"))
    dpvo = next(s for s in findings if s.startswith("kitti_2d/dpvo"))
    assert "4000" in dpvo and "4000" not in orb and "310-310 of its 1500-1500 exported keyframe poses" in orb
