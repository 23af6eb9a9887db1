"""Inputs page: archive files re-verified, runs per group x method x archived status, ground truth per group."""
from __future__ import annotations

import shutil

import nbformat
import pandas as pd
import pytest

from analysis.archive import inputs_summary
from analysis.archive.archive_layout import design_grid, locate_runs
from analysis.archive.archive_source import archive_files, open_archive
from runners.atomic_io import sha256_file
from runners.config import PROJECT_ROOT

pytestmark = pytest.mark.slow  # real trackers, the whole archive or process kills: outside the fast loop


@pytest.fixture(scope="module")
def archive(shared):
    tarball = shared / "archive" / "master_thesis_vslamlab_robustness-697c33d.tar.xz"
    root = open_archive(tarball, download=False, progress=False)
    return tarball, root, archive_files(), locate_runs(root)


def test_every_listed_file_verifies_and_totals_add_up(archive):
    _, root, files, _ = archive
    checked = inputs_summary.verify_files(root, files)
    assert len(checked) == len(files) and checked[["present", "size_ok", "sha256_ok"]].all().all()
    summary = inputs_summary.verification_summary(checked)
    total = summary.loc["all files"]
    assert total["files"] == len(files) and total["bytes"] == files["bytes"].sum() == summary["bytes"].iloc[:-1].sum()
    assert summary.loc["trajectory", "files"] == 350 and summary.loc["exp_log", "files"] == 25


def test_tampered_and_missing_files_are_flagged(archive, tmp_path):
    _, root, files, _ = archive
    sample = files[files["role"] == "exp_log"].head(3).reset_index(drop=True)
    for rel in sample["path"]:
        (tmp_path / rel).parent.mkdir(parents=True, exist_ok=True)
        shutil.copyfile(root / rel, tmp_path / rel)
    (tmp_path / sample["path"][0]).write_bytes((tmp_path / sample["path"][0]).read_bytes() + b"x")
    (tmp_path / sample["path"][1]).unlink()
    checked = inputs_summary.verify_files(tmp_path, sample).set_index("path")
    assert list(checked["sha256_ok"]) == [False, False, True]
    assert list(checked["size_ok"]) == [False, False, True] and list(checked["present"]) == [True, False, True]
    with pytest.raises(ValueError, match="sha256"):
        inputs_summary.verify_files(tmp_path, sample.drop(columns=["sha256"]))


def test_run_inventory_covers_the_design_grid_and_agrees_with_the_files(archive):
    _, root, _, locations = archive
    inventory = inputs_summary.run_inventory(root, locations)
    assert len(inventory) == len(design_grid()) == inventory["run_id"].nunique()
    by_status = inputs_summary.runs_by_status(inventory, "consolidation_status")
    assert by_status.loc[("total", ""), "total"] == len(inventory)
    per_group = inventory.groupby(["group", "method"]).size()
    for (group, method), count in per_group.items():
        assert by_status.loc[(group, method), "total"] == count
    # two independent sources agree: a manifest [EMPTY] entry is a 0-byte trajectory in the archive
    empty = inventory[inventory["consolidation_status"] == "EMPTY"]
    assert len(empty) > 0 and (empty["trajectory_bytes"] == 0).all()
    ok = inventory[inventory["consolidation_status"] == "OK"]
    assert (ok["trajectory_bytes"] > 0).all()
    # a configuration without evidence stays "(no entry)", never a failure status
    assert set(inventory["exp_log_status"]) <= {inputs_summary.NO_ENTRY, "not run (STATUS empty)",
                                                "completed, SUCCESS True", "completed, SUCCESS False",
                                                "completed, SUCCESS empty"}
    counts = inputs_summary.run_folder_counts(inventory)
    assert counts.loc[("total", ""), "configurations"] == len(inventory)
    assert counts.loc[("total", ""), "run_folders"] == inventory["run_folder_in_archive"].sum()
    with pytest.raises(KeyError, match="no column"):
        inputs_summary.runs_by_status(inventory, "colour")


def test_ground_truth_per_group(archive, shared):
    _, root, _, locations = archive
    truths = inputs_summary.ground_truth_table(root, shared / "kitti_odometry_poses", locations).set_index("sequence")
    assert truths.loc["00", "source"] == "archive_tum" and truths.loc["00", "available"]
    assert truths.loc["00", "poses"] == 4541
    kitti = truths.loc[[f"{i:02d}" for i in range(1, 11)]]
    assert (kitti["source"] == "kitti_odometry_poses").all() and kitti["available"].all()
    assert truths.loc["neighborhood_2_train", "source"] == "ape_results_zip"
    assert truths.loc["neighborhood_2_train", "available"]
    for sequence in ("neighborhood_3_train", "neighborhood_4_train", "neighborhood_6_train"):
        assert truths.loc[sequence, "source"] == "none" and not truths.loc[sequence, "available"]
        assert pd.isna(truths.loc[sequence, "poses"])
    without_poses = inputs_summary.ground_truth_table(root, None, locations).set_index("sequence")
    assert not without_poses.loc["05", "available"] and "kitti_poses" in without_poses.loc["05", "note"]
    by_group = inputs_summary.ground_truth_by_group(inputs_summary.run_inventory(root, locations),
                                                    truths.reset_index())
    assert by_group.loc[("fourseasons", "orb"), "with_ground_truth"] == 1
    assert by_group.loc[("kitti_2d", "dpvo"), "without_ground_truth"] == 0


def test_archive_source_check(archive):
    tarball, root, _, _ = archive
    from runners.config import ARCHIVE_TARBALL_SHA256
    row = inputs_summary.archive_source_check(tarball, ARCHIVE_TARBALL_SHA256).iloc[0]
    assert row["kind"] == "tarball" and row["sha256"] == sha256_file(tarball) and row["matches_pin"]
    assert inputs_summary.archive_source_check(root, ARCHIVE_TARBALL_SHA256).iloc[0]["kind"] == "extracted tree"


def test_inputs_notebook_executes_and_renders_html_tables(archive, shared, tmp_path):
    import papermill
    tarball = archive[0]
    executed = tmp_path / "inputs.ipynb"
    papermill.execute_notebook(str(PROJECT_ROOT / "notebooks" / "inputs.ipynb"), str(executed),
                               parameters={"archive": str(tarball), "kitti_poses": str(shared / "kitti_odometry_poses"),
                                           "figures_dir": str(tmp_path / "figures")},
                               kernel_name="python3", cwd=str(PROJECT_ROOT / "notebooks"), progress_bar=False)
    nb = nbformat.read(executed, as_version=4)
    assert nb.cells[0].cell_type == "markdown" and nb.cells[0].source.startswith("# ")
    assert "parameters" in nb.cells[1].metadata.get("tags", [])
    html_tables = [o for c in nb.cells if c.cell_type == "code" for o in c.get("outputs", [])
                   if "<table" in o.get("data", {}).get("text/html", "")]
    assert len(html_tables) >= 6
    saved = sorted(p.name for p in (tmp_path / "figures").glob("tbl-inputs-*.json"))
    assert saved == ["tbl-inputs-consolidation-status.json", "tbl-inputs-exp-log-status.json",
                     "tbl-inputs-ground-truth.json", "tbl-inputs-verified.json"]
