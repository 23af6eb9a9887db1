"""The archive's trajectories drawn: KITTI 00 per corruption family, the clean KITTI 00-10, one run per verdict.

Every estimate is drawn as the corrected evaluation sees it: KITTI runs associated with the ground truth by
frame index (``analysis.archive.reevaluation.aligned_by_frame_index``; the archived time stamps pair the
image-space runs with the wrong poses), 4Seasons by time, both aligned under the page's convention. A run
without an evaluable trajectory is an explicit "no trajectory" entry of its panel, with its status.
"""
from __future__ import annotations

from pathlib import Path
from typing import Mapping

import numpy as np
import pandas as pd
from matplotlib.figure import Figure

from analysis.archive.archive_layout import FRAME_LIST_NAME, TRAJECTORY_NAME
from analysis.archive.frame_index import KITTI_BRANCHES, archive_path, read_frame_index
from analysis.archive.paper_figures import CORRUPTED_BRANCHES, METHOD_COLOR, METHOD_LABEL, condition_label
from analysis.archive.reevaluation import aligned_by_frame_index
from analysis.core.convention import EvaluationConvention, convention_from
from analysis.core.trajectory_figures import Estimate, Panel, aligned_by_time, small_multiples
from analysis.core.verdict_figures import verdict_exemplars
from runners.trajectory_io import TrajectoryFormatError, read_tum_array

REFERENCE = "00"


def run_positions(run: pd.Series, archive_root: str | Path, gts: Mapping[str, np.ndarray],
                  convention: EvaluationConvention | dict | None = None) -> np.ndarray | None:
    """One archived run's aligned positions as the corrected evaluation associates them, None when none."""
    gt = gts.get(str(run["sequence"]))
    root = Path(archive_root)
    est_path = archive_path(root, run.get("est_path")) or (archive_path(root, run.get("run_dir")) or root) / TRAJECTORY_NAME
    if gt is None or not est_path.is_file():
        return None
    try:
        est = read_tum_array(est_path)
    except TrajectoryFormatError:
        return None
    frames = archive_path(root, run.get("run_dir"))
    if run["branch"] in KITTI_BRANCHES and frames is not None and (frames / FRAME_LIST_NAME).is_file():
        return aligned_by_frame_index(est, read_frame_index(frames / FRAME_LIST_NAME), gt, convention)
    return aligned_by_time(gt, est, convention_from(convention))


def _estimates(rows: pd.DataFrame, archive_root, gts, convention) -> tuple[Estimate, ...]:
    out = []
    for method in METHOD_LABEL:
        row = rows[rows["method"] == method]
        if row.empty:
            out.append(Estimate(METHOD_LABEL[method], None, METHOD_COLOR[method], "not in the design grid"))
            continue
        run = row.iloc[0]
        valid = run["valid"] is not pd.NA and bool(run["valid"])
        positions = run_positions(run, archive_root, gts, convention) if valid else None
        out.append(Estimate(METHOD_LABEL[method], positions, METHOD_COLOR[method],
                            "" if positions is not None else str(run["status"])))
    return tuple(out)


def family_panels(table: pd.DataFrame, archive_root: str | Path, gts: Mapping[str, np.ndarray], severity: int = 3,
                  convention: EvaluationConvention | dict | None = None) -> list[Panel]:
    """KITTI 00: one panel per corruption family at ``severity``, the three trackers against the ground truth."""
    gt = gts.get(REFERENCE)
    if gt is None:
        return []
    rows = table[table["branch"].isin(CORRUPTED_BRANCHES) & (table["sequence"].astype(str) == REFERENCE)
                 & (pd.to_numeric(table["severity"], errors="coerce") == severity)]
    panels = []
    for (branch, condition), cell in rows.groupby(["branch", "condition"], sort=True):
        panels.append(Panel(f"{condition_label(condition)} s{severity}", gt[:, 1:4],
                            _estimates(cell, archive_root, gts, convention), branch.replace("_", "-")))
    return panels


def clean_panels(table: pd.DataFrame, archive_root: str | Path, gts: Mapping[str, np.ndarray],
                 convention: EvaluationConvention | dict | None = None) -> list[Panel]:
    """The clean KITTI sequences, one panel each, the three trackers against the ground truth."""
    clean = table[(table["branch"] == "clean") & (table["group"] == "kitti_clean")]
    return [Panel(f"KITTI {seq}", gts[seq][:, 1:4], _estimates(cell, archive_root, gts, convention))
            for seq, cell in clean.groupby(clean["sequence"].astype(str), sort=True) if seq in gts]


def figure_families(table, archive_root, gts, severity: int = 3, convention=None) -> Figure:
    return small_multiples(family_panels(table, archive_root, gts, severity, convention), ncols=5, panel_size=2.8,
                           suptitle=f"KITTI 00, every corruption family at severity {severity} (frame-index "
                                    "association, Sim(3) aligned)")


def figure_clean(table, archive_root, gts, convention=None) -> Figure:
    return small_multiples(clean_panels(table, archive_root, gts, convention), ncols=4, panel_size=3.0,
                           suptitle="Clean KITTI 00-10 (frame-index association, Sim(3) aligned)")


def figure_verdicts(table, archive_root, gts, convention=None) -> Figure:
    """One archived run per verdict (``analysis.core.verdict_figures``)."""
    def ground_truth_of(run):
        gt = gts.get(str(run["sequence"]))
        return None if gt is None else gt[:, 1:4]

    return verdict_exemplars(table, ground_truth_of, lambda run: run_positions(run, archive_root, gts, convention),
                             lambda r: f"{METHOD_LABEL.get(r['method'], r['method'])}, {r['sequence']} "
                                       f"{condition_label(r['condition'])}")
