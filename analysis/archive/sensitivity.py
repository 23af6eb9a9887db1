"""How the paper's headline counts move with the evaluation convention (the audit page's sensitivity section).

Each grid point is a full evaluation of the archive under one ``EvaluationConvention`` (time association,
as published) and the frame-index re-evaluation under the same alignment and RPE; both go through the
content-addressed caches, so a grid point is computed once and read afterwards.
"""
from __future__ import annotations

import itertools
import os
from typing import Any, Iterable

import pandas as pd

from analysis.archive import statistics as st
from analysis.core.convention import EvaluationConvention, convention_from

HEADLINE_COLUMNS: dict[str, str] = {
    "orb_valid_image_space": "ORB-SLAM2 valid, image-space",
    "orb_valid_geometry_aware": "ORB-SLAM2 valid, geometry-aware",
    "orb_valid_compound": "ORB-SLAM2 valid, compound",
    "dpvo_wins_image_space": "DPVO lower APE, image-space",
    "droid_wins_geometry_aware": "DROID-SLAM lower APE, geometry-aware",
    "droid_wins_compound": "DROID-SLAM lower APE, compound",
}
_WINNER = {"image_space": "dpvo", "geometry_aware": "droid", "compound": "droid"}


def headline_counts(table: pd.DataFrame, metric: str = "ape_rmse") -> dict[str, str]:
    """The counts the paper's abstract and result boxes rest on, as ``n/m`` strings (None when not computable)."""
    rates = st.valid_run_rate(table).set_index(["branch", "method"])
    wins = st.win_counts(st.paired_delta(table, metric)).set_index("branch")
    out: dict[str, Any] = {}
    for branch, winner in _WINNER.items():
        key = (branch, "orb")
        out[f"orb_valid_{branch}"] = (f"{int(rates.loc[key, 'n_valid'])}/{int(rates.loc[key, 'n_attempts'])}"
                                      if key in rates.index else None)
        out[f"{winner}_wins_{branch}"] = (f"{int(wins.loc[branch, f'{winner}_wins'])}/{int(wins.loc[branch, 'n_paired'])}"
                                          if branch in wins.index else None)
    return out


def convention_grid(max_diffs: Iterable[float], alignments: Iterable[str]) -> list[EvaluationConvention]:
    """Every (tolerance, alignment) combination, validated, default RPE."""
    return [convention_from(max_diff=m, alignment=a) for m, a in itertools.product(max_diffs, alignments)]


def sensitivity_table(archive_root: str | os.PathLike, kitti_poses: str | os.PathLike | None,
                      ground_truths: dict[str, Any], grid: list[EvaluationConvention], *, workers: int = 2,
                      metric: str = "ape_rmse", rpe_delta_m: float = 100.0) -> pd.DataFrame:
    """One row per convention and association (time as published / frame index): the headline counts."""
    from analysis.archive.audit import corrected_run_table, reevaluate_table
    from analysis.archive.run_table import build_run_table
    rows = []
    for convention in grid:
        table = build_run_table(archive_root, kitti_poses, workers=workers, progress=False, convention=convention)
        corrected = corrected_run_table(table, reevaluate_table(table, archive_root, ground_truths,
                                                                rpe_delta_m=rpe_delta_m, workers=workers,
                                                                progress=False, convention=convention))
        for association, frame in (("time (as published)", table), ("frame index (corrected)", corrected)):
            rows.append({"tolerance (s)": convention.max_diff, "alignment": convention.alignment.value,
                         "association": association,
                         **{HEADLINE_COLUMNS[k]: v for k, v in headline_counts(frame, metric).items()}})
    return pd.DataFrame(rows)
