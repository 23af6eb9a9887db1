"""The run table: full archive build (statuses, evo vs archived metrics, cache) and every bad-input status."""
from __future__ import annotations

import json

import numpy as np
import pandas as pd
import pytest

from analysis.archive.run_status import RunStatus
from analysis.archive.run_table import (
    COLUMNS,
    archived_agreement,
    build_run_table,
    load_run_table,
    odd_rows,
    status_counts,
)
from analysis.core import evaluate
from runners.atomic_io import sha256_file

# ---------------------------------------------------------------- the real archive


@pytest.fixture(scope="module")
def archive_root(shared):
    """The verified, extracted authors' archive (from ``shared``'s tarball)."""
    from analysis.archive.archive_source import open_archive
    return open_archive(progress=False)


@pytest.fixture(scope="module")
def built(archive_root, shared, tmp_path_factory):
    cache = tmp_path_factory.mktemp("cache")
    with pytest.MonkeyPatch.context() as mp:
        mp.setenv("FOD_CACHE", str(cache))
        table = build_run_table(archive_root, shared / "kitti_odometry_poses", workers=2, progress=False)
        yield table, cache, mp


@pytest.mark.slow
def test_one_row_per_design_cell_with_schema(built):
    table, _, _ = built
    assert len(table) == 390 and table["run_id"].is_unique
    assert list(table.columns) == COLUMNS
    assert str(table["severity"].dtype) == "Int64" and str(table["valid"].dtype) == "boolean"
    assert set(table["status"]) <= {s.value for s in RunStatus}
    assert set(table["metric_source"]) <= {"recomputed", "archived", "none"}


@pytest.mark.slow
def test_status_counts_follow_the_archive_evidence(built):
    counts = status_counts(built[0]).fillna(0).astype(int)
    expect = {("kitti_3d", "orb"): {"OK": 15, "EMPTY": 8, "CRASH": 12},
              ("kitti_2d", "orb"): {"OK": 37, "EMPTY": 25, "UNASSOCIABLE": 1, "MISSING": 2},
              ("kitti_2d", "dpvo"): {"OK": 43, "MISSING": 22},
              ("kitti_3d", "droid"): {"OK": 33, "MISSING": 2},
              ("kitti_clean", "dpvo"): {"OK": 11}, ("fourseasons", "orb"): {"OK": 4}}
    for key, statuses in expect.items():
        row = counts.loc[key]
        assert row[row > 0].to_dict() == statuses, key


@pytest.mark.slow
def test_recomputed_metrics_equal_archived_summary(built):
    table = built[0]
    agreement = archived_agreement(table)
    recomputed = table["metric_source"] == "recomputed"
    assert agreement["n_compared"].sum() == recomputed.sum() == 302  # every recomputed run has an archived value
    assert agreement["max_ape_abs_diff"].max() < 1e-10
    assert agreement["max_rpe_abs_diff"].max() < 1e-10
    assert agreement["max_coverage_pct_abs_diff"].max() < 1e-9


@pytest.mark.slow
def test_statuses_agree_with_the_authors_evaluation(built):
    table = built[0]
    assert set(table.loc[table["archived_status"] == "FAIL_EMPTY", "status"]) == {"EMPTY"}
    assert set(table.loc[table["archived_status"].fillna("").str.startswith("FAIL_SYNC"), "status"]) \
        == {"UNASSOCIABLE"}
    unassociable = table.set_index("run_id").loc["kitti_2d/orb/00_gaussian_noise_s1"]
    assert unassociable["status"] == "UNASSOCIABLE" and "deviate up to 0.4434 s" in unassociable["status_message"]
    archived = table[table["metric_source"] == "archived"]
    assert sorted(archived["sequence"].unique()) == ["neighborhood_3_train", "neighborhood_4_train",
                                                     "neighborhood_6_train"]
    assert (archived["ape_rmse"] == archived["archived_ape"]).all() and archived["valid"].all()


@pytest.mark.slow
def test_missing_stays_missing(built):
    table = built[0]
    missing = table[table["status"] == "MISSING"]
    assert len(missing) == 28
    assert missing["valid"].isna().all() and missing["ape_rmse"].isna().all()
    assert (missing["status_message"].str.startswith("never executed")).all()
    failures = table[table["status"].isin(["EMPTY", "CRASH", "UNASSOCIABLE"])]
    assert (~failures["valid"]).all()


@pytest.mark.slow
def test_crash_rows_quote_the_log_line(built):
    crash = built[0].set_index("run_id").loc["kitti_3d/orb/iso_noise_00_3"]
    assert crash["status"] == "CRASH" and "std::length_error" in crash["status_message"]


@pytest.mark.slow
def test_source_files_carry_manifest_sha256(built, shared):
    manifest = pd.read_csv(shared / "archive" / "MANIFEST.tsv", sep="\t").set_index("path")["sha256"]
    row = built[0].set_index("run_id").loc["kitti_3d/dpvo/fog_00_2"]
    files = json.loads(row["source_files"])
    roles = {f["role"] for f in files}
    assert {"trajectory", "run_stdout", "exp_log", "consolidation_manifest", "ground_truth"} <= roles
    for f in files:
        if f["path"] in manifest.index:
            assert manifest[f["path"]] == f["sha256"]
    assert row["est_path"] == f"{row['run_dir']}/00000_KeyFrameTrajectory.txt"


@pytest.mark.slow
def test_low_coverage_of_image_space_runs_is_explained_by_frame_times(built):
    table = built[0]
    dense_2d = table[(table["group"] == "kitti_2d") & (table["method"] != "orb") & (table["status"] == "OK")]
    assert (dense_2d["coverage"] < 0.25).all()
    # Frame times drift up to ~0.44 s from KITTI's; where the frame count differs, no by-index comparison.
    comparable = dense_2d["n_frames"] == 4541
    assert comparable.sum() >= 100 and (dense_2d.loc[comparable, "frame_times_max_dev_s"] > 0.4).all()
    assert dense_2d.loc[~comparable, "frame_times_max_dev_s"].isna().all()
    dense_3d = table[(table["group"] == "kitti_3d") & (table["method"] != "orb") & (table["status"] == "OK")]
    assert (dense_3d["coverage"] == 1.0).all() and (dense_3d["frame_times_max_dev_s"] < 1e-9).all()


@pytest.mark.slow
def test_warm_rebuild_recomputes_nothing_and_cached_csv_round_trips(built, archive_root, shared, monkeypatch):
    table, cache, _ = built

    def fail(*args, **kwargs):
        raise AssertionError("recomputed a cached evaluation")
    monkeypatch.setattr(evaluate, "_evaluate_task", fail)
    monkeypatch.setenv("FOD_CACHE", str(cache))
    again = build_run_table(archive_root, shared / "kitti_odometry_poses", workers=2, progress=False)
    pd.testing.assert_frame_equal(again, table)
    pd.testing.assert_frame_equal(load_run_table(), table)
    assert len(odd_rows(table)) == (table["metric_source"] != "recomputed").sum()


# ---------------------------------------------------------------- bad input on a generated archive

EXP = "VSLAM-LAB-Evaluation/exp_fake"
RUNS = f"{EXP}/KITTI_3D_CORRUPTED"
PREFIX = "/cluster/ma_abthomas-thomas_thesis/"
GOOD_STDOUT = "Saving keyframe trajectory\ntrajectory saved!\n"


def _tum(data):
    return "".join(" ".join(f"{v:.9f}" for v in row) + "\n" for row in data)


def _fake_archive(root):
    """A tiny archive: KITTI 00 ground truth and kitti_3d/dpvo runs, each broken in one way."""
    n = 80
    t = np.round(np.arange(n) * 0.1, 6)
    gt = np.column_stack([t, np.cos(t) * 10, np.sin(t) * 10, 0.1 * t, np.zeros((n, 3)), np.ones(n)])
    gt_path = root / RUNS / "far_focus_00_1/vslamlab_evaluation/00000_gt.tum"
    gt_path.parent.mkdir(parents=True)
    gt_path.write_text("ts tx ty tz qx qy qz qw\n" + _tum(gt))
    est = gt.copy()
    est[:, 1:4] = est[:, 1:4] * 0.5 + np.random.default_rng(0).normal(0, 0.01, (n, 3))
    lines = _tum(est).splitlines()
    trajectories = {
        "fog_00_1": _tum(est),
        "fog_00_2": "# comment is fine\nt x y z qx qy qz qw\n" + "\n".join(lines) + "\n",
        "fog_00_3": "\n".join(lines[:5] + ["0.5 nan 0 0 0 0 0 1"] + lines[6:]) + "\n",
        "fog_00_4": "\n".join(lines[:3] + [" ".join(lines[3].split()[:7])] + lines[4:]) + "\n",
        "fog_00_5": "\n".join(lines[:10] + [lines[12], lines[11]] + lines[13:]) + "\n",
        "rain_00_1": "\n".join(lines[:10] + [lines[9]] + lines[10:]) + "\n",
        "rain_00_2": "\n".join(lines[:2]) + "\n",
        "rain_00_3": "",
        "flash_00_1": _tum(est),
        "flash_00_2": _tum(est),
        "flash_00_3": _tum(np.column_stack([est[:, 0] + 1000.0, est[:, 1:]])),
    }
    for name, text in trajectories.items():
        run = root / RUNS / name
        run.mkdir(parents=True, exist_ok=True)
        (run / "00000_KeyFrameTrajectory.txt").write_text(text)
        (run / "system_output_00000.txt").write_text(GOOD_STDOUT)
    crashed = root / RUNS / "rain_00_4"
    crashed.mkdir()
    (crashed / "system_output_00000.txt").write_text("loading vocabulary\nSegmentation fault (core dumped)\n")
    log = ["method_name,dataset_name,sequence_name,exp_it,STATUS,SUCCESS,TIME,RAM,SWAP,GPU,COMMENTS,EVALUATION"]
    for name in trajectories:
        log.append(f"dpvo,kitti_3d_corrupted,{name},0,completed,True,100.0,1.0,0.0,5.0,nan,none")
    log.append("dpvo,kitti_3d_corrupted,rain_00_4,0,completed,False,3.0,0.1,0.0,0.0,nan,none")
    log.append("dpvo,kitti_3d_corrupted,rain_00_5,0,completed,False,900.0,18.0,12.6,0.0,"
               "Filling swap memory  12.6 GB / 14.9 GB > 80.00 %. Process killed.,none")
    log.append("dpvo,kitti_3d_corrupted,flash_00_4,0,nan,nan,0.0,0.0,0.0,0.0,nan,none")
    (root / EXP / "vslamlab_exp_log.csv").write_text("\n".join(log) + "\n")
    manifest = root / "Results_Consolidated/kitti_3d/dpvo/manifest.txt"
    manifest.parent.mkdir(parents=True)
    entries = []
    for name in [*trajectories, "rain_00_4"]:
        status = "MISSING" if name == "rain_00_4" else ("EMPTY" if name == "rain_00_3" else "OK")
        src = f"{PREFIX}{RUNS}/{name}/00000_KeyFrameTrajectory.txt"
        link = "" if status == "MISSING" else f" -> {PREFIX}Results_Consolidated/kitti_3d/dpvo/raw/{name} (symlinked)"
        entries.append(f"[{status}] {name} :: {src}{link}")
    manifest.write_text("\n".join(entries) + "\n")
    files = sorted(p for p in root.rglob("*") if p.is_file())
    table = pd.DataFrame({"path": [p.relative_to(root).as_posix() for p in files],
                          "sha256": [sha256_file(p) for p in files]})
    # Damage after the manifest was taken: one file changed, one listed file deleted.
    with open(root / RUNS / "flash_00_1/00000_KeyFrameTrajectory.txt", "a") as handle:
        handle.write(lines[-1].replace(lines[-1].split()[0], "99.0", 1) + "\n")
    (root / RUNS / "flash_00_2/00000_KeyFrameTrajectory.txt").unlink()
    return table


@pytest.fixture(scope="module")
def bad_table(tmp_path_factory):
    root = tmp_path_factory.mktemp("fake_archive")
    manifest = _fake_archive(root)
    cache = tmp_path_factory.mktemp("fake_cache")
    with pytest.MonkeyPatch.context() as mp:
        mp.setenv("FOD_CACHE", str(cache))
        table = build_run_table(root, kitti_poses=None, workers=1, manifest=manifest, progress=False)
    return table.set_index("run_id")


@pytest.mark.parametrize("cell, status, fragments", [
    ("fog_00_1", "OK", []),
    ("fog_00_2", "MALFORMED", ["fog_00_2/00000_KeyFrameTrajectory.txt", "line 2", "non-numeric"]),
    ("fog_00_3", "MALFORMED", ["fog_00_3/00000_KeyFrameTrajectory.txt", "line 6", "NaN or inf"]),
    ("fog_00_4", "MALFORMED", ["line 4", "7 columns, expected 8"]),
    ("fog_00_5", "MALFORMED", ["line 12", "non-monotonic"]),
    ("rain_00_1", "MALFORMED", ["line 11", "duplicate timestamp"]),
    ("rain_00_2", "MALFORMED", ["only 2 pose(s)"]),
    ("rain_00_3", "EMPTY", ["0 bytes"]),
    ("rain_00_4", "CRASH", ["Segmentation fault (core dumped)"]),
    ("rain_00_5", "KILLED", ["Process killed", "not in the archive"]),
    ("flash_00_1", "CHECKSUM_MISMATCH", ["flash_00_1/00000_KeyFrameTrajectory.txt", "differs from the archive"]),
    ("flash_00_2", "INPUT_MISSING", ["flash_00_2/00000_KeyFrameTrajectory.txt", "expected file absent"]),
    ("flash_00_3", "UNASSOCIABLE", ["flash_00_3/00000_KeyFrameTrajectory.txt", "no pose associates"]),
    ("flash_00_4", "MISSING", ["never executed", "empty STATUS"]),
])
def test_each_bad_input_is_a_row_status_with_a_message(bad_table, cell, status, fragments):
    row = bad_table.loc[f"kitti_3d/dpvo/{cell}"]
    assert row["status"] == status, row["status_message"]
    for fragment in fragments:
        assert fragment in row["status_message"]


def test_bad_inputs_never_drop_rows_or_crash_the_table(bad_table):
    assert len(bad_table) == 390
    ok = bad_table.loc["kitti_3d/dpvo/fog_00_1"]
    assert ok["metric_source"] == "recomputed" and 0 < ok["ape_rmse"] < 0.1 and ok["n_assoc"] == 80
    assert bad_table.loc["kitti_3d/dpvo/fog_00_2", "valid"] is pd.NA
    # No KITTI pose folder: clean KITTI 01-10 cells were never run here, so they are MISSING, not failures.
    assert (bad_table.loc[bad_table["group"] == "kitti_clean", "status"] == "MISSING").all()


def test_unreadable_logs_summaries_and_ground_truth_become_row_messages(tmp_path, monkeypatch):
    _fake_archive(tmp_path)
    (tmp_path / EXP / "vslamlab_exp_log.csv").write_bytes(b"\xff\xfe not a csv")
    summary = tmp_path / "Results_Consolidated/kitti_3d/dpvo/summary.csv"
    summary.write_text("group,method\nkitti_3d,dpvo\n")
    gt = tmp_path / RUNS / "far_focus_00_1/vslamlab_evaluation/00000_gt.tum"
    lines = gt.read_text().splitlines()
    gt.write_text("\n".join(lines[:3] + ["0.25 inf 0 0 0 0 0 1"] + lines[4:]) + "\n")
    monkeypatch.setenv("FOD_CACHE", str(tmp_path / "cache"))
    table = build_run_table(tmp_path, kitti_poses=None, workers=1, progress=False,
                            manifest=pd.DataFrame({"path": [], "sha256": []})).set_index("run_id")
    assert len(table) == 390
    row = table.loc["kitti_3d/dpvo/fog_00_1"]
    assert row["status"] == "MALFORMED"
    assert "ground truth unreadable" in row["status_message"] and "00000_gt.tum" in row["status_message"]
    assert "line 4: NaN or inf" in row["status_message"]
    assert "unreadable experiment log" in row["evidence_notes"]
    assert "unreadable archived summary" in row["evidence_notes"] and "lacks columns" in row["evidence_notes"]
    assert table.loc["kitti_3d/dpvo/rain_00_4", "status"] == "CRASH"  # the stdout still says why
    assert table.loc["kitti_3d/dpvo/rain_00_3", "status"] == "EMPTY"
    assert odd_rows(table.reset_index())["evidence_notes"].str.len().gt(0).any()
