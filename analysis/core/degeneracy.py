"""Degenerate estimates: APE against the no-information reference, scale drift, and the per-run verdict.

After Sim(3) alignment no estimate scores worse than the best *constant* one: with scale 0 the aligned
estimate collapses onto the ground-truth centroid, and its APE is the RMS distance of the associated
ground truth from its centroid (``ape_noinfo``). So ``ape_ratio = ape_rmse / ape_noinfo`` is 0 for a perfect
estimate and about 1 for one that carries no information about the motion, whatever the sequence's size.
A monocular estimate can also keep a good shape locally while its scale runs away: ``scale_first`` and
``scale_last`` are the Sim(3) scales (evo's Umeyama alignment) fitted on the first and on the last third of
the associated poses, and ``scale_drift = scale_first / scale_last`` is the factor by which the estimate's
own scale grew along the run (1: none).

The verdict beside validity (``RunVerdict``): a valid run is *tracked*, or *degenerate* when
``ape_ratio >= max_ape_ratio`` or its scale changed by at least ``max_scale_drift`` (either direction);
an invalid run is *failed*; a run without a validity verdict, or a valid one without either measure (its
metrics taken from the archive: no ground truth here), has none. Thresholds are parameters
(``DegeneracyThresholds``); the defaults are documented there. This answers the paper's own question,
"failure or drift", per run.
"""
from __future__ import annotations

import copy
from dataclasses import dataclass
from enum import Enum

import numpy as np
import pandas as pd

DEGENERACY_COLUMNS: tuple[str, ...] = ("ape_noinfo", "ape_ratio", "scale_first", "scale_last", "scale_drift")
VERDICT_COLUMN = "verdict"
MIN_POSES_PER_THIRD = 3  # a Sim(3) fit needs three non-collinear points


class RunVerdict(str, Enum):
    """What a run tells about its tracker; the values are the strings the run tables hold."""

    TRACKED = "tracked"        # valid, and the estimate carries information about the motion
    DEGENERATE = "degenerate"  # valid by the paper's rule, but no better than no information, or its scale ran away
    FAILED = "failed"          # the tracker failed (V_r = 0)


@dataclass(frozen=True)
class DegeneracyThresholds:
    """When a valid run counts as degenerate.

    ``max_ape_ratio`` 0.5: the aligned estimate removes less than half of the no-information error (a useful
    estimate on KITTI 00, no-information APE ~194 m, scores a few metres: ratio ~0.03). ``max_scale_drift`` 10:
    the estimate's scale differs by a factor of ten or more between the first and the last third of the run.
    A measure that is undefined (NaN: too few poses in a third, a constant estimate) does not make a run
    degenerate on its own.
    """

    max_ape_ratio: float = 0.5
    max_scale_drift: float = 10.0

    def __post_init__(self) -> None:
        if not (self.max_ape_ratio > 0 and self.max_scale_drift > 1):
            raise ValueError(f"DegeneracyThresholds: need max_ape_ratio > 0 and max_scale_drift > 1, got {self}")


DEFAULT_THRESHOLDS = DegeneracyThresholds()


def no_information_ape(gt_positions: np.ndarray) -> float:
    """RMS distance of the (associated) ground-truth positions from their centroid: the APE of scale-0 Sim(3)."""
    positions = np.asarray(gt_positions, dtype=float)
    if len(positions) == 0:
        return float("nan")
    return float(np.sqrt(np.mean(np.sum((positions - positions.mean(axis=0)) ** 2, axis=1))))


def _sim3_scale(gt_sync, est_sync, ids: np.ndarray) -> float:
    """Sim(3) scale aligning the estimate's poses ``ids`` onto the ground truth's (evo Umeyama), NaN if undefined."""
    from evo.core.geometry import GeometryException

    if len(ids) < MIN_POSES_PER_THIRD:
        return float("nan")
    est_part, gt_part = copy.deepcopy(est_sync), copy.deepcopy(gt_sync)
    est_part.reduce_to_ids(ids)
    gt_part.reduce_to_ids(ids)
    try:
        with np.errstate(all="ignore"):
            _, _, scale = est_part.align(gt_part, correct_scale=True)
    except (GeometryException, np.linalg.LinAlgError, ValueError):
        return float("nan")
    return float(scale) if np.isfinite(scale) and scale > 0 else float("nan")


def degeneracy_metrics(gt_sync, est_sync) -> dict[str, float]:
    """``ape_noinfo`` and the thirds' Sim(3) scales of an associated pair of evo trajectories (not modified)."""
    n = int(gt_sync.num_poses)
    third = n // 3
    first = _sim3_scale(gt_sync, est_sync, np.arange(third))
    last = _sim3_scale(gt_sync, est_sync, np.arange(n - third, n))
    with np.errstate(all="ignore"):
        drift = first / last if np.isfinite(first) and np.isfinite(last) else float("nan")
    return {"ape_noinfo": no_information_ape(gt_sync.positions_xyz), "scale_first": first, "scale_last": last,
            "scale_drift": float(drift)}


def ape_ratio(ape_rmse: float, ape_noinfo: float) -> float:
    """APE / no-information APE (NaN when the ground truth does not move)."""
    return float(ape_rmse / ape_noinfo) if ape_noinfo and np.isfinite(ape_noinfo) and ape_noinfo > 0 else float("nan")


def _is_degenerate(ratio: float, drift: float, thresholds: DegeneracyThresholds) -> bool:
    too_far = np.isfinite(ratio) and ratio >= thresholds.max_ape_ratio
    runaway = np.isfinite(drift) and drift > 0 and abs(np.log(drift)) >= np.log(thresholds.max_scale_drift)
    return bool(too_far or runaway)


def run_verdict(valid, ratio: float, drift: float,
                thresholds: DegeneracyThresholds = DEFAULT_THRESHOLDS) -> RunVerdict | None:
    """The verdict of one run from its validity (None/NA: no verdict) and its two measures."""
    if valid is None or valid is pd.NA or (isinstance(valid, float) and np.isnan(valid)):
        return None
    if not bool(valid):
        return RunVerdict.FAILED
    if not (np.isfinite(ratio) or np.isfinite(drift)):
        return None  # valid, but neither measure exists (metrics taken from the archive, no ground truth here)
    return RunVerdict.DEGENERATE if _is_degenerate(ratio, drift, thresholds) else RunVerdict.TRACKED


def verdicts(table: pd.DataFrame, thresholds: DegeneracyThresholds = DEFAULT_THRESHOLDS) -> pd.Series:
    """The ``verdict`` column of a run table (strings; NA where validity is missing)."""
    if table.empty:
        return pd.Series([], dtype="string", index=table.index)
    ratio = table["ape_ratio"] if "ape_ratio" in table else pd.Series(np.nan, index=table.index)
    drift = table["scale_drift"] if "scale_drift" in table else pd.Series(np.nan, index=table.index)
    out = [run_verdict(v, float(r), float(d), thresholds)
           for v, r, d in zip(table["valid"].astype("boolean"), pd.to_numeric(ratio, errors="coerce"),
                              pd.to_numeric(drift, errors="coerce"))]
    return pd.Series([None if v is None else v.value for v in out], index=table.index, dtype="string")


def with_verdicts(table: pd.DataFrame, thresholds: DegeneracyThresholds = DEFAULT_THRESHOLDS) -> pd.DataFrame:
    """A copy of ``table`` with its ``verdict`` column (re)computed under ``thresholds``."""
    return table.assign(**{VERDICT_COLUMN: verdicts(table, thresholds)})


def degenerate_summary(table: pd.DataFrame, by: tuple[str, ...] = ("group", "branch", "method"),
                       thresholds: DegeneracyThresholds = DEFAULT_THRESHOLDS) -> pd.DataFrame:
    """Per group: valid runs, how many are degenerate (by which measure), and the range of their APE ratio."""
    judged = with_verdicts(table, thresholds)
    valid = judged[judged[VERDICT_COLUMN].isin([RunVerdict.TRACKED.value, RunVerdict.DEGENERATE.value])].copy()
    valid["_degenerate"] = valid[VERDICT_COLUMN] == RunVerdict.DEGENERATE.value
    valid["_by_ratio"] = valid["ape_ratio"] >= thresholds.max_ape_ratio
    valid["_by_scale"] = np.abs(np.log(valid["scale_drift"].where(valid["scale_drift"] > 0))) \
        >= np.log(thresholds.max_scale_drift)
    keys = [k for k in by if k in valid.columns]
    grouped = valid.groupby(keys, observed=True, dropna=False)
    out = pd.DataFrame({
        "n_valid": grouped.size(), "n_degenerate": grouped["_degenerate"].sum().astype(int),
        "by_ape_ratio": grouped["_by_ratio"].sum().astype(int), "by_scale_drift": grouped["_by_scale"].sum().astype(int),
        "median_ape_ratio": grouped["ape_ratio"].median(),
        "max_ape_ratio": grouped["ape_ratio"].max(),
    })
    out["share_degenerate"] = out["n_degenerate"] / out["n_valid"]
    return out.reset_index()


def degenerate_runs(table: pd.DataFrame, thresholds: DegeneracyThresholds = DEFAULT_THRESHOLDS,
                    columns: tuple[str, ...] = ("run_id", "group", "branch", "method", "sequence", "condition",
                                                "severity", "ape_rmse", "ape_noinfo", "ape_ratio",
                                                "scale_drift")) -> pd.DataFrame:
    """The valid runs judged degenerate, worst APE ratio first."""
    judged = with_verdicts(table, thresholds)
    rows = judged[judged[VERDICT_COLUMN] == RunVerdict.DEGENERATE.value]
    return rows[[c for c in columns if c in rows.columns]].sort_values("ape_ratio", ascending=False).reset_index(drop=True)


def tracked_only(table: pd.DataFrame, thresholds: DegeneracyThresholds = DEFAULT_THRESHOLDS) -> pd.DataFrame:
    """The table with degenerate runs set aside: they stay attempts but are no longer valid (a silent failure).

    Valid-run rates then count tracked runs, and conditional APE, paired dAPE and win counts use tracked
    runs only; every other row is unchanged.
    """
    judged = with_verdicts(table, thresholds)
    degenerate = judged[VERDICT_COLUMN] == RunVerdict.DEGENERATE.value
    out = judged.copy()
    out["valid"] = out["valid"].astype("boolean").mask(degenerate.fillna(False).astype(bool), False)
    return out


def verdict_counts(table: pd.DataFrame, by: tuple[str, ...] = ("branch", "method"),
                   thresholds: DegeneracyThresholds = DEFAULT_THRESHOLDS) -> pd.DataFrame:
    """Runs per tracked / degenerate / failed (and without a verdict) for each group, with the median APE ratio."""
    judged = with_verdicts(table, thresholds)
    keys = [k for k in by if k in judged.columns]
    labels = judged[VERDICT_COLUMN].astype("object").where(judged[VERDICT_COLUMN].notna(), "no verdict")
    counts = pd.crosstab([judged[k] for k in keys], labels)
    order = [v.value for v in RunVerdict] + ["no verdict"]
    counts = counts.reindex(columns=order, fill_value=0)
    counts.columns.name = None
    ratio = judged[judged[VERDICT_COLUMN].isin([RunVerdict.TRACKED.value, RunVerdict.DEGENERATE.value])]
    counts["median_ape_ratio"] = ratio.groupby(keys, observed=True)["ape_ratio"].median().reindex(counts.index)
    return counts.reset_index()


def verdict_findings(table: pd.DataFrame, thresholds: DegeneracyThresholds = DEFAULT_THRESHOLDS) -> str:
    """Markdown bullets: per branch and tracker, how many valid runs are tracked and how many degenerate."""
    lines = [f"- {r.branch}, {r.method}: {r.tracked} tracked, {r.degenerate} degenerate (valid by the paper's rule, "
             f"APE ratio >= {thresholds.max_ape_ratio:g} or scale drift >= {thresholds.max_scale_drift:g}x), "
             f"{r.failed} failed" for r in verdict_counts(table, thresholds=thresholds).itertuples()]
    return "\n".join(lines) if lines else "- no run records yet"


def threshold_sensitivity(table: pd.DataFrame, ape_ratios: tuple[float, ...] = (0.3, 0.5, 0.7, 0.9),
                          max_scale_drift: float = DEFAULT_THRESHOLDS.max_scale_drift,
                          by: tuple[str, ...] = ("branch", "method")) -> pd.DataFrame:
    """Degenerate share of the valid runs per group under several APE-ratio thresholds.

    The verdict rests on a chosen threshold; a reader needs to see which conclusions move with it (on
    KITTI 00 even the clean learned runs sit near a ratio of 0.5, so their corrupted runs do too).
    """
    columns = {}
    for ratio in ape_ratios:
        counts = verdict_counts(table, by, DegeneracyThresholds(max_ape_ratio=ratio, max_scale_drift=max_scale_drift))
        valid = counts[RunVerdict.TRACKED.value] + counts[RunVerdict.DEGENERATE.value]
        columns[f"degenerate at ratio >= {ratio:g}"] = (counts[RunVerdict.DEGENERATE.value].astype(str) + "/"
                                                       + valid.astype(str))
        keys = counts[[k for k in by if k in counts.columns]]
    return pd.concat([keys, pd.DataFrame(columns)], axis=1)
