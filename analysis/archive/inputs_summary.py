"""What the authors' archive holds: files verified (sizes, sha256), runs per group x method x archived status, ground truth per group."""
from __future__ import annotations

from pathlib import Path

import numpy as np
import pandas as pd

from analysis.archive.archive_layout import FOURSEASONS_CONDITIONS, TRAJECTORY_NAME, Group, RunLocation, locate_runs
from analysis.archive.ground_truth import FOURSEASONS_REFERENCE, GroundTruth, load_ground_truths
from runners.atomic_io import sha256_file

NO_ENTRY = "(no entry)"  # the consolidation manifest / experiment log has no line for this configuration
REQUIRED_MANIFEST_COLUMNS = ("path", "bytes", "sha256")
# Which ground-truth sequences each group's runs are evaluated against.
GROUP_GROUND_TRUTH: dict[str, tuple[str, ...]] = {
    Group.KITTI_CLEAN.value: tuple(f"{i:02d}" for i in range(11)),
    Group.KITTI_2D.value: ("00",),
    Group.KITTI_3D.value: ("00",),
    Group.KITTI_MIXED.value: ("00",),
    Group.FOURSEASONS.value: tuple(FOURSEASONS_CONDITIONS),
}


def verify_files(root: str | Path, files: pd.DataFrame) -> pd.DataFrame:
    """Re-check every manifest file under ``root`` now: one row per file with present / size_ok / sha256_ok."""
    missing_columns = set(REQUIRED_MANIFEST_COLUMNS) - set(files.columns)
    if missing_columns:
        raise ValueError(f"archive file list lacks columns {sorted(missing_columns)}")
    root = Path(root)
    rows = []
    for record in files.itertuples(index=False):
        target = root / record.path
        present = target.is_file()
        actual_bytes = target.stat().st_size if present else None
        rows.append({"path": record.path, "role": getattr(record, "role", ""), "bytes": int(record.bytes),
                     "present": present, "size_ok": present and actual_bytes == int(record.bytes),
                     "sha256_ok": present and sha256_file(target) == record.sha256})
    return pd.DataFrame(rows)


def verification_summary(checked: pd.DataFrame) -> pd.DataFrame:
    """Files, bytes and how many passed each check, per role and in total."""
    grouped = checked.groupby("role", sort=True).agg(
        files=("path", "size"), bytes=("bytes", "sum"), present=("present", "sum"),
        size_ok=("size_ok", "sum"), sha256_ok=("sha256_ok", "sum"))
    total = pd.DataFrame([grouped.sum(numeric_only=True)], index=["all files"])
    summary = pd.concat([grouped, total]).astype("int64")
    summary.index.name = "role"
    return summary


def _trajectory_bytes(root: Path, location: RunLocation) -> int | None:
    if location.run_dir is None:
        return None
    trajectory = root / location.run_dir / TRAJECTORY_NAME
    return trajectory.stat().st_size if trajectory.is_file() else None


def run_inventory(root: str | Path, locations: dict[str, RunLocation] | None = None) -> pd.DataFrame:
    """One row per configuration of the paper's design grid: where its run is and what the archive says of it."""
    root = Path(root)
    locations = locate_runs(root) if locations is None else locations
    rows = []
    for run_id, location in locations.items():
        cell, log = location.cell, location.exp_log
        trajectory_bytes = _trajectory_bytes(root, location)
        if log is None:
            log_status = NO_ENTRY
        elif not log.executed:
            log_status = "not run (STATUS empty)"
        else:
            log_status = {True: "completed, SUCCESS True", False: "completed, SUCCESS False"}.get(
                log.success, "completed, SUCCESS empty")
        rows.append({
            "run_id": run_id, "group": cell.group.value, "method": cell.method.value, "sequence": cell.sequence,
            "condition": cell.condition, "severity": cell.severity, "run_dir": location.run_dir,
            "run_folder_in_archive": location.run_dir is not None and (root / location.run_dir).is_dir(),
            "trajectory_bytes": trajectory_bytes,
            "consolidation_status": location.consolidation_status or NO_ENTRY,
            "exp_log_status": log_status,
            "exp_log": f"{log.log_path}:{log.line_no}" if log is not None else None,
        })
    table = pd.DataFrame(rows)
    table["severity"] = table["severity"].astype("Int64")
    table["trajectory_bytes"] = table["trajectory_bytes"].astype("Int64")
    return table


def runs_by_status(inventory: pd.DataFrame, column: str) -> pd.DataFrame:
    """Count of configurations per group x method (rows) and archived status ``column`` (columns), with totals."""
    if column not in inventory.columns:
        raise KeyError(f"inventory has no column {column!r}; choose from {list(inventory.columns)}")
    table = pd.crosstab([inventory["group"], inventory["method"]], inventory[column], margins=True,
                        margins_name="total")
    table.columns.name = column
    return table


def run_folder_counts(inventory: pd.DataFrame) -> pd.DataFrame:
    """Per group x method: configurations, run folders in the archive, non-empty / empty trajectories."""
    with_folder = inventory["run_folder_in_archive"]
    bytes_ = inventory["trajectory_bytes"]
    frame = inventory.assign(
        run_folder=with_folder, trajectory_nonempty=(bytes_ > 0).fillna(False).astype(bool),
        trajectory_empty=(bytes_ == 0).fillna(False).astype(bool))
    counts = frame.groupby(["group", "method"]).agg(
        configurations=("run_id", "size"), run_folders=("run_folder", "sum"),
        nonempty_trajectories=("trajectory_nonempty", "sum"), empty_trajectories=("trajectory_empty", "sum"))
    totals = pd.DataFrame([counts.sum()], index=pd.MultiIndex.from_tuples([("total", "")], names=counts.index.names))
    return pd.concat([counts, totals]).astype("int64")


def _truth_row(sequence: str, group: str, truth: GroundTruth | None) -> dict:
    if truth is None:
        return {"group": group, "sequence": sequence, "source": "none", "available": False, "poses": np.nan,
                "path": "", "note": "no ground truth is published with the archive; only archived metrics exist"}
    return {"group": group, "sequence": sequence, "source": truth.source.value, "available": truth.available,
            "poses": len(truth.data) if truth.available else np.nan, "path": truth.path,
            "note": truth.problem}


def ground_truth_table(root: str | Path, kitti_poses: str | Path | None,
                       locations: dict[str, RunLocation] | None = None) -> pd.DataFrame:
    """One row per sequence the study evaluates on: where its ground truth comes from and whether it loaded."""
    root = Path(root)
    locations = locate_runs(root) if locations is None else locations
    truths = load_ground_truths(root, kitti_poses, locations)
    rows = []
    for sequence in GROUP_GROUND_TRUTH[Group.KITTI_CLEAN.value]:
        used_by = "kitti_clean, kitti_2d, kitti_3d, kitti_mixed" if sequence == "00" else "kitti_clean"
        rows.append(_truth_row(sequence, used_by, truths.get(sequence)))
    for sequence in GROUP_GROUND_TRUTH[Group.FOURSEASONS.value]:
        rows.append(_truth_row(sequence, Group.FOURSEASONS.value,
                               truths.get(sequence) if sequence == FOURSEASONS_REFERENCE else None))
    table = pd.DataFrame(rows)
    table["poses"] = table["poses"].astype("Int64")
    return table


def ground_truth_by_group(inventory: pd.DataFrame, truths: pd.DataFrame) -> pd.DataFrame:
    """Per group x method: configurations whose sequence has ground truth here, and those without."""
    available = {row.sequence for row in truths.itertuples() if row.available}
    has_truth = inventory["sequence"].isin(available)
    frame = inventory.assign(with_ground_truth=has_truth, without_ground_truth=~has_truth)
    return frame.groupby(["group", "method"]).agg(configurations=("run_id", "size"),
                                                  with_ground_truth=("with_ground_truth", "sum"),
                                                  without_ground_truth=("without_ground_truth", "sum")).astype("int64")


def archive_source_check(source: str | Path | None, pinned_sha256: str) -> pd.DataFrame:
    """The archive source the page used; for a tarball its sha256 against the pinned one."""
    if source is None:
        return pd.DataFrame([{"source": "(cache or download)", "kind": "", "bytes": pd.NA, "sha256": "",
                              "matches_pin": pd.NA}])
    path = Path(source)
    if path.is_file():
        digest = sha256_file(path)
        return pd.DataFrame([{"source": str(path), "kind": "tarball", "bytes": path.stat().st_size,
                              "sha256": digest, "matches_pin": digest == pinned_sha256}])
    return pd.DataFrame([{"source": str(path), "kind": "extracted tree", "bytes": pd.NA, "sha256": "",
                          "matches_pin": pd.NA}])


def page_inputs(archive_source: str | Path | None, archive_root: str | Path, manifest: str | Path,
                kitti_poses: str | Path | None = None) -> list[Path]:
    """Files/folders a table of the Inputs page is computed from (for its provenance sidecar)."""
    source = Path(archive_source) if archive_source is not None else None
    used = [Path(manifest), source if source is not None and source.is_file() else Path(archive_root)]
    return used + ([Path(kitti_poses)] if kitti_poses is not None else [])
