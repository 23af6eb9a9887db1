"""The audit's fast, cached re-evaluation equals evo's object path, and its cache keys on the convention."""
from __future__ import annotations

import numpy as np
import pandas as pd
import pytest
from evo.core import filters

from analysis.archive import audit, reevaluation
from analysis.core.convention import convention_from
from runners.trajectory_io import read_tum_array

pytestmark = pytest.mark.slow  # real trackers, the whole archive or process kills: outside the fast loop

RUNS = ["kitti_2d/dpvo/00_brightness_s1", "kitti_2d/orb/00_contrast_s2", "kitti_3d/droid/rain_00_3",
        "kitti_mixed/orb/mix_fog_contrast_00_1"]


@pytest.fixture(scope="module")
def archive(shared):
    from analysis.archive.archive_source import open_archive
    return open_archive(progress=False)


@pytest.fixture(scope="module")
def kitti00(archive):
    from analysis.archive.ground_truth import kitti00_ground_truth
    return kitti00_ground_truth(archive).data


@pytest.fixture(scope="module")
def rows(archive):
    from analysis.archive.archive_layout import locate_runs
    locations = locate_runs(archive)
    out = []
    for run_id in RUNS:
        loc = locations[run_id]
        out.append({"run_id": run_id, "branch": loc.cell.branch.value, "sequence": loc.cell.sequence,
                    "run_dir": loc.run_dir, "est_path": None, "status": "OK"})
    return pd.DataFrame(out)


def test_fast_path_equals_evo_objects_on_archived_runs(archive, rows, kitti00, tmp_path):
    fast = reevaluation.reevaluate_table(rows, archive, {"00": kitti00}, cache_root=tmp_path, progress=False)
    for r in fast.itertuples():
        run_dir = archive / rows.set_index("run_id").loc[r.run_id, "run_dir"]
        ref = audit.reevaluate(run_dir / "00000_KeyFrameTrajectory.txt", run_dir / "rgb_exp.txt", kitti00)
        for key, value in ref.items():
            got = getattr(r, key)
            if isinstance(value, float) and not np.isnan(value):
                assert got == pytest.approx(value, abs=1e-9), (r.run_id, key)
            elif isinstance(value, (bool, int, np.integer)):
                assert got == value, (r.run_id, key)


def test_vectorised_path_pairs_equal_evos(archive, rows):
    est = read_tum_array(archive / rows.iloc[0]["run_dir"] / "00000_KeyFrameTrajectory.txt")
    poses = reevaluation.se3_from_tum(est)
    for delta in (100.0, 7.5, 0.3):
        expected = np.array(filters.filter_pairs_by_path(list(poses), delta, delta * 0.1, True)).reshape(-1, 2)
        np.testing.assert_array_equal(reevaluation.pairs_by_path_all(poses[:, :3, 3], delta, delta * 0.1), expected)


def test_records_are_keyed_on_the_convention(archive, rows, kitti00, tmp_path):
    one = rows.iloc[:1]
    sim3 = reevaluation.reevaluate_table(one, archive, {"00": kitti00}, cache_root=tmp_path, progress=False)
    se3 = reevaluation.reevaluate_table(one, archive, {"00": kitti00}, cache_root=tmp_path, progress=False,
                                        convention=convention_from(alignment="se3"))
    assert len(list(tmp_path.glob("*.json"))) == 2
    assert se3["index_ape_rmse"].iloc[0] != pytest.approx(sim3["index_ape_rmse"].iloc[0], rel=1e-3)
    wide = reevaluation.reevaluate_table(one, archive, {"00": kitti00}, cache_root=tmp_path, progress=False,
                                         convention=convention_from(max_diff=0.5))
    assert wide["time_n_assoc"].iloc[0] > sim3["time_n_assoc"].iloc[0]  # the time association widens
    assert wide["index_ape_rmse"].iloc[0] == pytest.approx(sim3["index_ape_rmse"].iloc[0], rel=1e-12)


def test_the_tolerance_parameter_changes_an_archived_runs_status(archive, kitti00, tmp_path):
    """The one archived ORB-SLAM2 run no pose of which is within 0.01 s associates at 0.05 s."""
    from analysis.core.evaluate import EvalTask, evaluate_runs
    from runners.atomic_io import sha256_file
    est = archive / ("VSLAM-LAB-Evaluation/exp_orb2_kitti_corrupted_seq00_corrected/KITTI_CORRUPTED/"
                     "00_gaussian_noise_s1/00000_KeyFrameTrajectory.txt")
    task = EvalTask("kitti_2d/orb/00_gaussian_noise_s1", str(est), sha256_file(est), "00", "kitti00")
    default = evaluate_runs([task], {"00": kitti00}, workers=1, cache_root=tmp_path, progress=False)
    wide = evaluate_runs([task], {"00": kitti00}, workers=1, cache_root=tmp_path, progress=False,
                         convention=convention_from(max_diff=0.05))
    assert default[task.run_id]["outcome"] == "UNASSOCIABLE" and wide[task.run_id]["outcome"] == "OK"


def test_vectorised_umeyama_and_time_matching_equal_evos(archive, rows, kitti00):
    from evo.core import geometry, sync
    est = read_tum_array(archive / rows.iloc[0]["run_dir"] / "00000_KeyFrameTrajectory.txt")
    x, y = est[:, 1:4].T, kitti00[: len(est), 1:4].T
    for with_scale in (True, False):
        ours, evos = reevaluation.umeyama_alignment(x, y, with_scale), geometry.umeyama_alignment(x, y, with_scale)
        for a, b in zip(ours, evos):
            np.testing.assert_allclose(a, b, rtol=1e-10, atol=1e-10)
    for max_diff in (0.01, 0.05, 0.5):
        for s1, s2 in ((est[:, 0], kitti00[:, 0]), (kitti00[:, 0], est[:, 0])):
            ours = reevaluation.matching_time_indices(s1, s2, max_diff)
            evos = sync.matching_time_indices(s1, s2, max_diff)
            np.testing.assert_array_equal(ours[0], evos[0])
            np.testing.assert_array_equal(ours[1], evos[1])


def test_index_pairs_equal_evos():
    for n, delta, all_pairs in ((10, 1, False), (10, 3, False), (10, 3, True), (4541, 1, False), (5, 7, True)):
        expected = np.array(filters.filter_pairs_by_index(list(range(n)), delta, all_pairs)).reshape(-1, 2)
        np.testing.assert_array_equal(reevaluation.pairs_by_index(n, delta, all_pairs).reshape(-1, 2), expected)


def test_another_tolerance_that_pairs_the_same_poses_reads_the_record_back(archive, rows, kitti00, tmp_path,
                                                                           monkeypatch):
    """The sensitivity grid re-evaluates every run under each tolerance: a run whose time association does not
    change is read back, one whose association changes is recomputed, and both equal an uncached evaluation."""
    tight = reevaluation.reevaluate_table(rows, archive, {"00": kitti00}, cache_root=tmp_path, progress=False)
    computed = []
    real = reevaluation.reevaluate_arrays
    monkeypatch.setattr(reevaluation, "reevaluate_arrays", lambda *a: computed.append(1) or real(*a))
    for max_diff in (0.011, 0.5):
        convention = convention_from(max_diff=max_diff)
        computed.clear()
        cached = reevaluation.reevaluate_table(rows, archive, {"00": kitti00}, cache_root=tmp_path, progress=False,
                                               convention=convention)
        fresh = reevaluation.reevaluate_table(rows, archive, {"00": kitti00}, cache=False, progress=False,
                                              convention=convention)
        pd.testing.assert_frame_equal(cached, fresh)
        changed = (cached["time_n_assoc"] != tight["time_n_assoc"]).sum()
        assert len(computed) == len(rows) + changed  # the uncached pass computes all; the cached one the changed
    assert changed > 0  # at 0.5 s the association widens, and those runs were recomputed
