"""Design grid, consolidation-manifest and experiment-log parsing, and run-folder location in the real archive."""
from __future__ import annotations

import collections

import pandas as pd
import pytest

from analysis.archive.archive_layout import (
    COMPOUND_FAMILIES,
    Branch,
    Group,
    Method,
    design_grid,
    locate_runs,
    parse_consolidation_manifest,
    read_exp_log,
    strip_cluster_prefix,
)

PREFIX = "/pfs/work9/workspace/scratch/ma_abthomas-thomas_thesis/"


@pytest.fixture(scope="module")
def archive_root(shared):
    """The verified, extracted authors' archive (from ``shared``'s tarball)."""
    from analysis.archive.archive_source import open_archive
    return open_archive(progress=False)


@pytest.fixture(scope="module")
def located(archive_root):
    return locate_runs(archive_root)


def test_design_grid_shape():
    cells = design_grid()
    assert len(cells) == 3 * (11 + 13 * 5 + 7 * 5 + 3 * 5 + 4) == 390
    assert len({c.run_id for c in cells}) == 390
    per_group = collections.Counter((c.group, c.method) for c in cells)
    assert per_group[(Group.KITTI_2D, Method.DPVO)] == 65
    assert per_group[(Group.KITTI_3D, Method.ORB)] == 35
    assert per_group[(Group.FOURSEASONS, Method.DROID)] == 4
    mixed = [c for c in cells if c.group is Group.KITTI_MIXED]
    assert {c.condition for c in mixed} == set(COMPOUND_FAMILIES)
    assert {c.branch for c in mixed} == {Branch.COMPOUND}
    assert "kitti_mixed/orb/mix_fog_contrast_00_3" in {c.run_id for c in mixed}
    clean = [c for c in cells if c.group is Group.KITTI_CLEAN]
    assert all(c.severity is None and c.condition == "clean" for c in clean)


def test_strip_cluster_prefix():
    assert strip_cluster_prefix(PREFIX + "Results_File/00/x.txt") == "Results_File/00/x.txt"
    assert strip_cluster_prefix("VSLAM-LAB-Evaluation/a/b") == "VSLAM-LAB-Evaluation/a/b"


def test_parse_consolidation_manifest(tmp_path):
    path = tmp_path / "manifest.txt"
    path.write_text(
        f"[OK] fog_00_1 :: {PREFIX}VSLAM-LAB-Evaluation/e1/KITTI_3D_CORRUPTED/fog_00_1/00000_KeyFrameTrajectory.txt"
        f" -> {PREFIX}Results_Consolidated/kitti_3d/dpvo/raw/fog_00_1/00000_KeyFrameTrajectory.txt (symlinked)\n"
        f"[MISSING] fog_00_2 :: {PREFIX}VSLAM-LAB-Evaluation/e1/KITTI_3D_CORRUPTED/fog_00_2/00000_KeyFrameTrajectory.txt\n"
        "\n")
    entries = parse_consolidation_manifest(path)
    assert [(e.status, e.sequence, e.link) for e in entries] == [("OK", "fog_00_1", "symlinked"),
                                                                  ("MISSING", "fog_00_2", "")]
    assert entries[0].run_dir == "VSLAM-LAB-Evaluation/e1/KITTI_3D_CORRUPTED/fog_00_1"
    path.write_text("garbage line\n")
    with pytest.raises(ValueError, match=r"manifest.txt:1: not a consolidation manifest line"):
        parse_consolidation_manifest(path)


def test_exp_log_keeps_sequence_strings_and_reads_nan_as_empty(tmp_path):
    log = tmp_path / "VSLAM-LAB-Evaluation" / "exp_x" / "vslamlab_exp_log.csv"
    log.parent.mkdir(parents=True)
    log.write_text("method_name,dataset_name,sequence_name,exp_it,STATUS,SUCCESS,TIME,RAM,SWAP,GPU,COMMENTS,EVALUATION\n"
                   "droidslam,kitti,00,0,completed,True,10.5,1.0,0.0,0.0,nan,none\n"
                   "droidslam,kitti,01,0,nan,nan,0.0,0.0,0.0,0.0,nan,none\n"
                   "orbslam2,kitti,02,0,completed,False,10.0,0.0,0.0,0.0,Process killed.,none\n")
    rows = read_exp_log(log, tmp_path)
    assert [r.sequence for r in rows] == ["00", "01", "02"]
    assert [r.executed for r in rows] == [True, False, True]
    assert [r.success for r in rows] == [True, None, False]
    assert rows[0].method is Method.DROID and rows[2].method is Method.ORB
    assert rows[0].comments == "" and rows[2].comments == "Process killed."
    assert rows[2].log_path == "VSLAM-LAB-Evaluation/exp_x/vslamlab_exp_log.csv" and rows[2].line_no == 4
    log.write_text("a,b\n1,2\n")
    with pytest.raises(ValueError, match="lacks columns"):
        read_exp_log(log, tmp_path)


def test_every_archived_trajectory_maps_to_exactly_one_cell(located, shared):
    manifest = pd.read_csv(shared / "archive" / "MANIFEST.tsv", sep="\t")
    trajectories = set(manifest.loc[manifest["role"] == "trajectory", "path"])
    used = collections.Counter(f"{loc.run_dir}/00000_KeyFrameTrajectory.txt" for loc in located.values()
                               if loc.run_dir is not None)
    assert trajectories <= set(used)
    assert all(used[t] == 1 for t in trajectories)


def test_consolidation_pick_and_alternatives(located):
    # The consolidation linked the first experiment; the second pass only saw the link already there.
    loc = located["kitti_3d/droid/near_focus_00_1"]
    assert loc.run_dir == "VSLAM-LAB-Evaluation/exp_kitti3d_droid/KITTI_3D_CORRUPTED/near_focus_00_1"
    assert any(a.get("run_dir", "").startswith("VSLAM-LAB-Evaluation/exp_kitti3d_droid_part2/")
               for a in loc.alternatives)
    # A re-run replaces the failed first attempt, which stays recorded as an alternative.
    loc = located["fourseasons/orb/neighborhood_4_train"]
    assert loc.run_dir.startswith("VSLAM-LAB-Evaluation/exp_orb2_4thseq/")
    assert loc.exp_log.experiment == "exp_orb2_4thseq" and loc.exp_log.success is True
    assert any(a.get("experiment") == "exp_orb2" and a.get("success") is False for a in loc.alternatives)
    # The swap-killed attempt of flash_00_1 is an alternative of the completed re-run.
    loc = located["kitti_3d/droid/flash_00_1"]
    assert "exp_kitti3d_droid_part4" in loc.run_dir
    assert any("Process killed" in a.get("comments", "") for a in loc.alternatives)


def test_moved_run_folders_and_never_run_cells(located):
    loc = located["kitti_2d/dpvo/00_brightness_s1"]  # DPVO runs were moved to Results_File/
    assert loc.run_dir == "Results_File/KITTI_CORRUPTED/00_brightness_s1"
    assert loc.exp_log is not None and loc.exp_log.experiment == "exp_vslamlab"
    loc = located["kitti_2d/dpvo/00_zoom_blur_s5"]
    assert loc.run_dir is None and loc.exp_log is not None and not loc.exp_log.executed
    loc = located["kitti_3d/orb/far_focus_00_1"]  # crashed: folder holds only the stdout
    assert loc.consolidation_status == "MISSING" and loc.run_dir is not None
    assert loc.exp_log.success is False
