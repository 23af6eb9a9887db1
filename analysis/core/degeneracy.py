"""Failure, drift or no information: the measures of an evaluated run and its calibrated verdict.

After Sim(3) alignment no estimate scores worse than the best *constant* one: with scale 0 the aligned
estimate collapses onto the ground-truth centroid, and its APE is the RMS distance of the associated
ground truth from its centroid (``ape_noinfo``). So ``ape_ratio = ape_rmse / ape_noinfo`` is 0 for a perfect
estimate and about 1 for a constant one. What an estimate *without information about the route* scores is
lower, and depends on the route's shape and length (a straight road, a short head): that line is drawn by
the sequence's own null (``analysis.core.null_model``: the route's own steps in shuffled order, its step
lengths in random directions, a straight line, all evaluated like a run). A monocular estimate can also keep a
good shape locally while its scale runs away: ``scale_drift = scale_first / scale_last`` (Sim(3) scales fitted on the
first and on the last third of the associated poses). And a run can be locally consistent but globally off:
``local_drift_pct`` is its translational error per metre over segments of the route (KITTI's 100-800 m,
``segment_lengths``), beside its global ``ape_ratio``.

The verdict (``RunVerdict``; thresholds ``VerdictThresholds``, every one a page parameter):

- ``failed``: not valid by the paper's rule (V_r = 0).
- ``degenerate``: valid, but not clearly better than no information: more than ``null_quantile`` of the
  shuffled draws score as well (``null_share``), or a deterministic trivial estimate does
  (``null_trivial_min``), or its scale changed by ``max_scale_drift`` or more between the thirds.
- ``drifted``: valid and informative, but its global error is large: ``ape_ratio >= drift_ape_ratio``.
- ``tracked``: the rest.

A valid run whose measures or null are missing (metrics taken from the archive: no ground truth here) has no
verdict: missing stays missing.
"""
from __future__ import annotations

from dataclasses import dataclass, replace
from enum import Enum
from typing import Callable

import numpy as np
import pandas as pd

DEGENERACY_COLUMNS: tuple[str, ...] = ("ape_noinfo", "ape_ratio", "scale_first", "scale_last", "scale_drift",
                                      "path_length_m", "local_drift_pct")
VERDICT_COLUMN = "verdict"
VERDICT_REASON_COLUMN = "verdict_reason"
MIN_POSES_PER_THIRD = 3  # a Sim(3) fit needs three non-collinear points
KITTI_SEGMENTS_M: tuple[float, ...] = (100.0, 200.0, 300.0, 400.0, 500.0, 600.0, 700.0, 800.0)
SHORT_SEGMENT_FRACTIONS: tuple[float, ...] = (0.1, 0.2, 0.3, 0.4, 0.5)


class RunVerdict(str, Enum):
    """What a run tells about its tracker; the values are the strings the run tables hold."""

    TRACKED = "tracked"        # valid, informative, and globally close to the ground truth
    DRIFTED = "drifted"        # valid and informative (better than the null), but globally off
    DEGENERATE = "degenerate"  # valid by the paper's rule, but no better than an estimate without information
    FAILED = "failed"          # the tracker failed (V_r = 0)


VERDICT_ORDER: tuple[RunVerdict, ...] = (RunVerdict.TRACKED, RunVerdict.DRIFTED, RunVerdict.DEGENERATE,
                                         RunVerdict.FAILED)
INFORMATIVE: tuple[str, ...] = (RunVerdict.TRACKED.value, RunVerdict.DRIFTED.value)
VALID_VERDICTS: tuple[str, ...] = (*INFORMATIVE, RunVerdict.DEGENERATE.value)


@dataclass(frozen=True)
class VerdictThresholds:
    """Where the verdicts part, with the reason for each default.

    ``null_quantile`` 0.01: a run is informative only when at most 1 % of the shuffled no-information draws of
    its route score as well (with 200 draws: at most 2), i.e. its ratio is below the null's 1st percentile,
    and it also beats every deterministic trivial estimate. Measured on KITTI (benchmarks/null_quantiles.py): the 1st
    percentile is 0.76 on 00, 0.28 on 07 and 0.03 on the straight 04, so no fixed ratio could stand in for it.
    ``drift_ape_ratio`` 0.2: an informative run that still leaves a fifth of the no-information error (4 % of
    the route's spatial variance unexplained) is drifted: on KITTI 00-10 ORB-SLAM2's clean runs score 0.007-0.17
    where it tracks, the learned trackers' clean KITTI 00 runs 0.60-0.63 with the route's shape visibly kept.
    ``max_scale_drift`` 10: the estimate's scale differs tenfold between the first and the last third.
    A measure that is undefined (NaN) does not decide a verdict on its own.
    """

    null_quantile: float = 0.01
    drift_ape_ratio: float = 0.2
    max_scale_drift: float = 10.0

    def __post_init__(self) -> None:
        if not (0 < self.null_quantile < 0.5 and self.drift_ape_ratio > 0 and self.max_scale_drift > 1):
            raise ValueError(f"VerdictThresholds: need 0 < null_quantile < 0.5, drift_ape_ratio > 0 and "
                             f"max_scale_drift > 1, got {self}")


DEFAULT_THRESHOLDS = VerdictThresholds()
# The project's former rule, kept only so the pages can say what the calibrated verdict changed: a valid run
# was degenerate from this APE ratio on, whatever its sequence.
FORMER_FIXED_RATIO = 0.5


def former_fixed_line(table: pd.DataFrame, thresholds: VerdictThresholds = DEFAULT_THRESHOLDS) -> pd.Series:
    """Which valid runs the former fixed line (``FORMER_FIXED_RATIO``, or the scale rule) called degenerate."""
    valid = table["valid"].astype("boolean").fillna(False).astype(bool)
    ratio, drift = _column(table, "ape_ratio"), _column(table, "scale_drift")
    runaway = np.abs(np.log(drift.where(drift > 0))) >= np.log(thresholds.max_scale_drift)
    return valid & ((ratio >= FORMER_FIXED_RATIO) | runaway) & (ratio.notna() | drift.notna())


def no_information_ape(gt_positions: np.ndarray) -> float:
    """RMS distance of the (associated) ground-truth positions from their centroid: the APE of scale-0 Sim(3)."""
    positions = np.asarray(gt_positions, dtype=float)
    if len(positions) == 0:
        return float("nan")
    return float(np.sqrt(np.mean(np.sum((positions - positions.mean(axis=0)) ** 2, axis=1))))


def _sim3_scale(gt_sync, est_sync, ids: np.ndarray) -> float:
    """Sim(3) scale aligning the estimate's poses ``ids`` onto the ground truth's, NaN if undefined.

    evo's Umeyama on the positions, which is what ``PoseTrajectory3D.align(correct_scale=True)`` fits: only the
    scale is kept, so the trajectories are neither copied nor transformed (on a 4500-pose KITTI run that copy
    and transform were most of the cost)."""
    from evo.core.geometry import GeometryException, umeyama_alignment

    if len(ids) < MIN_POSES_PER_THIRD:
        return float("nan")
    try:
        with np.errstate(all="ignore"):
            _, _, scale = umeyama_alignment(est_sync.positions_xyz[ids].T, gt_sync.positions_xyz[ids].T, True)
    except (GeometryException, np.linalg.LinAlgError, ValueError):
        return float("nan")
    return float(scale) if np.isfinite(scale) and scale > 0 else float("nan")


def path_length(positions: np.ndarray) -> float:
    """Distance travelled along ``positions`` (m): evo's arc length."""
    from evo.core.geometry import arc_len

    positions = np.asarray(positions, dtype=float)
    return float(arc_len(positions)) if len(positions) > 1 else 0.0


def degeneracy_metrics(gt_sync, est_sync) -> dict[str, float]:
    """``ape_noinfo``, the thirds' Sim(3) scales and the path length of an associated pair (not modified)."""
    n = int(gt_sync.num_poses)
    third = n // 3
    first = _sim3_scale(gt_sync, est_sync, np.arange(third))
    last = _sim3_scale(gt_sync, est_sync, np.arange(n - third, n))
    with np.errstate(all="ignore"):
        drift = first / last if np.isfinite(first) and np.isfinite(last) else float("nan")
    return {"ape_noinfo": no_information_ape(gt_sync.positions_xyz), "scale_first": first, "scale_last": last,
            "scale_drift": float(drift), "path_length_m": path_length(gt_sync.positions_xyz)}


def segment_lengths(path_length_m: float) -> tuple[float, ...]:
    """The segment lengths of the local measure: KITTI's 100-800 m that fit in the route; a route shorter than
    100 m uses 10-50 % of its own length, so the measure exists on a 30-frame head too."""
    kitti = tuple(length for length in KITTI_SEGMENTS_M if length <= path_length_m)
    if kitti:
        return kitti
    return tuple(f * path_length_m for f in SHORT_SEGMENT_FRACTIONS) if path_length_m > 0 else ()


def local_drift_pct(rpe_rmse_at: Callable[[float], float], path_length_m: float) -> float:
    """Mean over ``segment_lengths`` of the translational RPE RMSE over segments of length L (pairs chosen on the
    ground truth's path, as KITTI does), per metre, in %: locally consistent runs score low even when they drift."""
    values = []
    for length in segment_lengths(path_length_m):
        with np.errstate(all="ignore"):
            error = rpe_rmse_at(length)
        if np.isfinite(error):
            values.append(100.0 * error / length)
    return float(np.mean(values)) if values else float("nan")


def ape_ratio(ape_rmse: float, ape_noinfo: float) -> float:
    """APE / no-information APE (NaN when the ground truth does not move)."""
    return float(ape_rmse / ape_noinfo) if ape_noinfo and np.isfinite(ape_noinfo) and ape_noinfo > 0 else float("nan")


def _finite(value) -> float:
    try:
        value = float(value)
    except (TypeError, ValueError):
        return float("nan")
    return value


def _degenerate_reason(ratio: float, drift: float, share: float, trivial: float,
                       thresholds: VerdictThresholds) -> str | None:
    """Why a valid run carries no information (None: it does); the first of the rules that applies."""
    if np.isfinite(drift) and drift > 0 and abs(np.log(drift)) >= np.log(thresholds.max_scale_drift):
        return f"scale changed {max(drift, 1 / drift):.3g}x between the first and last third"
    if np.isfinite(share) and share > thresholds.null_quantile:
        return f"{share:.1%} of no-information draws score as well (APE ratio {ratio:.3g})"
    if np.isfinite(trivial) and ratio >= trivial:
        return f"a trivial estimate scores as well ({trivial:.3g} against {ratio:.3g})"
    return None


def judge(valid, ratio: float, drift: float, share: float, trivial: float,
          thresholds: VerdictThresholds = DEFAULT_THRESHOLDS) -> tuple[RunVerdict | None, str]:
    """The verdict of one run and its reason, from validity (None/NA: no verdict), its measures and its null."""
    if valid is None or valid is pd.NA or (isinstance(valid, float) and np.isnan(valid)):
        return None, "no validity verdict"
    if not bool(valid):
        return RunVerdict.FAILED, "not valid (V_r = 0)"
    ratio, drift, share, trivial = map(_finite, (ratio, drift, share, trivial))
    if not np.isfinite(ratio) or not np.isfinite(share):
        return None, "no APE ratio or no null to compare it with"
    reason = _degenerate_reason(ratio, drift, share, trivial, thresholds)
    if reason is not None:
        return RunVerdict.DEGENERATE, reason
    if ratio >= thresholds.drift_ape_ratio:
        return RunVerdict.DRIFTED, f"informative, but APE ratio {ratio:.3g} >= {thresholds.drift_ape_ratio:g}"
    return RunVerdict.TRACKED, f"APE ratio {ratio:.3g} < {thresholds.drift_ape_ratio:g}"


def run_verdict(valid, ratio: float, drift: float, share: float, trivial: float,
                thresholds: VerdictThresholds = DEFAULT_THRESHOLDS) -> RunVerdict | None:
    """The verdict alone (``judge``)."""
    return judge(valid, ratio, drift, share, trivial, thresholds)[0]


def _column(table: pd.DataFrame, name: str) -> pd.Series:
    return pd.to_numeric(table[name], errors="coerce") if name in table else pd.Series(np.nan, index=table.index)


def verdict_columns(table: pd.DataFrame, thresholds: VerdictThresholds = DEFAULT_THRESHOLDS) -> pd.DataFrame:
    """``verdict`` and ``verdict_reason`` of every row (strings; verdict NA where it cannot be judged)."""
    if table.empty:
        return pd.DataFrame({VERDICT_COLUMN: pd.Series([], dtype="string"),
                             VERDICT_REASON_COLUMN: pd.Series([], dtype="string")}, index=table.index)
    judged = [judge(v, r, d, s, t, thresholds) for v, r, d, s, t in zip(
        table["valid"].astype("boolean"), _column(table, "ape_ratio"), _column(table, "scale_drift"),
        _column(table, "null_share"), _column(table, "null_trivial_min"))]
    return pd.DataFrame({VERDICT_COLUMN: pd.Series([None if v is None else v.value for v, _ in judged],
                                                   index=table.index, dtype="string"),
                         VERDICT_REASON_COLUMN: pd.Series([why for _, why in judged], index=table.index,
                                                          dtype="string")})


def verdicts(table: pd.DataFrame, thresholds: VerdictThresholds = DEFAULT_THRESHOLDS) -> pd.Series:
    """The ``verdict`` column of a run table (strings; NA where it cannot be judged)."""
    return verdict_columns(table, thresholds)[VERDICT_COLUMN]


def with_verdicts(table: pd.DataFrame, thresholds: VerdictThresholds = DEFAULT_THRESHOLDS) -> pd.DataFrame:
    """A copy of ``table`` with its ``verdict`` and ``verdict_reason`` columns (re)computed under ``thresholds``."""
    columns = verdict_columns(table, thresholds)
    return table.assign(**{name: columns[name] for name in columns.columns})


def informative_only(table: pd.DataFrame, thresholds: VerdictThresholds = DEFAULT_THRESHOLDS) -> pd.DataFrame:
    """The table with degenerate runs set aside: they stay attempts but are no longer valid (a silent failure).

    Drifted runs stay valid: they carry information about the route, only with a large error. Valid-run
    rates then count informative runs, and conditional APE, paired dAPE and win counts use them only.
    """
    judged = with_verdicts(table, thresholds)
    degenerate = judged[VERDICT_COLUMN] == RunVerdict.DEGENERATE.value
    out = judged.copy()
    out["valid"] = out["valid"].astype("boolean").mask(degenerate.fillna(False).astype(bool), False)
    return out


def verdict_counts(table: pd.DataFrame, by: tuple[str, ...] = ("branch", "method"),
                   thresholds: VerdictThresholds = DEFAULT_THRESHOLDS) -> pd.DataFrame:
    """Runs per verdict (and without one) for each group, with the median APE ratio and local drift of the
    valid runs."""
    judged = with_verdicts(table, thresholds)
    keys = [k for k in by if k in judged.columns]
    labels = judged[VERDICT_COLUMN].astype("object").where(judged[VERDICT_COLUMN].notna(), "no verdict")
    counts = pd.crosstab([judged[k] for k in keys], labels)
    order = [v.value for v in VERDICT_ORDER] + ["no verdict"]
    counts = counts.reindex(columns=order, fill_value=0)
    counts.columns.name = None
    valid = judged[judged[VERDICT_COLUMN].isin(VALID_VERDICTS)]
    grouped = valid.groupby(keys, observed=True)
    counts["median_ape_ratio"] = grouped["ape_ratio"].median().reindex(counts.index)
    if "local_drift_pct" in valid:
        counts["median_local_drift_pct"] = grouped["local_drift_pct"].median().reindex(counts.index)
    return counts.reset_index()


def degenerate_summary(table: pd.DataFrame, by: tuple[str, ...] = ("group", "branch", "method"),
                       thresholds: VerdictThresholds = DEFAULT_THRESHOLDS) -> pd.DataFrame:
    """Per group: valid runs, how many are degenerate and drifted, and the range of their APE ratio."""
    judged = with_verdicts(table, thresholds)
    valid = judged[judged[VERDICT_COLUMN].isin(VALID_VERDICTS)].copy()
    valid["_degenerate"] = valid[VERDICT_COLUMN] == RunVerdict.DEGENERATE.value
    valid["_drifted"] = valid[VERDICT_COLUMN] == RunVerdict.DRIFTED.value
    keys = [k for k in by if k in valid.columns]
    grouped = valid.groupby(keys, observed=True, dropna=False)
    out = pd.DataFrame({
        "n_valid": grouped.size(), "n_degenerate": grouped["_degenerate"].sum().astype(int),
        "n_drifted": grouped["_drifted"].sum().astype(int),
        "median_ape_ratio": grouped["ape_ratio"].median(), "max_ape_ratio": grouped["ape_ratio"].max(),
        "median_null_q01": grouped["null_q01"].median() if "null_q01" in valid else np.nan,
    })
    out["share_degenerate"] = out["n_degenerate"] / out["n_valid"]
    return out.reset_index()


RUN_COLUMNS: tuple[str, ...] = ("run_id", "group", "branch", "method", "sequence", "condition", "severity",
                                "ape_rmse", "ape_ratio", "null_q01", "null_trivial_min", "null_share",
                                "local_drift_pct", "scale_drift", VERDICT_COLUMN, VERDICT_REASON_COLUMN)


def runs_with_verdict(table: pd.DataFrame, verdict: RunVerdict, thresholds: VerdictThresholds = DEFAULT_THRESHOLDS,
                      columns: tuple[str, ...] = RUN_COLUMNS) -> pd.DataFrame:
    """The runs judged ``verdict``, worst APE ratio first."""
    judged = with_verdicts(table, thresholds)
    rows = judged[judged[VERDICT_COLUMN] == verdict.value]
    return rows[[c for c in columns if c in rows.columns]].sort_values("ape_ratio", ascending=False).reset_index(drop=True)


def verdict_definitions(thresholds: VerdictThresholds = DEFAULT_THRESHOLDS) -> str:
    """The four verdicts in one paragraph, with the page's thresholds (the pages print this, never a copy)."""
    return (f"Each evaluated run is compared with estimates that know nothing about its route, evaluated like a run on "
            f"the same ground truth (the route's steps shuffled, a random walk with its step lengths, a straight "
            f"line: its *null*). A valid run is **degenerate** when more than "
            f"{thresholds.null_quantile:.1%} of the null's random draws score as well, a trivial estimate does, or "
            f"its Sim(3) scale changes {thresholds.max_scale_drift:g}-fold between its first and last third; "
            f"**drifted** when it beats the null but its APE ratio (APE / no-information APE) is "
            f"{thresholds.drift_ape_ratio:g} or more; **tracked** otherwise. A run that is not valid is **failed**.")


def verdict_findings(table: pd.DataFrame, thresholds: VerdictThresholds = DEFAULT_THRESHOLDS) -> str:
    """Markdown bullets: per branch and tracker, how many runs got each verdict."""
    lines = [f"- {r.branch}, {r.method}: " + ", ".join(f"{getattr(r, v.value)} {v.value}" for v in VERDICT_ORDER)
             for r in verdict_counts(table, thresholds=thresholds).itertuples()]
    return "\n".join(lines) if lines else "- no run records yet"


def threshold_sensitivity(table: pd.DataFrame, null_quantiles: tuple[float, ...] = (0.001, 0.01, 0.05),
                          drift_ratios: tuple[float, ...] = (0.1, 0.2, 0.3),
                          by: tuple[str, ...] = ("branch", "method"),
                          base: VerdictThresholds = DEFAULT_THRESHOLDS) -> pd.DataFrame:
    """Degenerate and drifted runs per group (of the valid runs) under other null quantiles and drift lines.

    The verdict rests on two chosen thresholds; a reader needs to see which counts move with them.
    """
    columns: dict[str, pd.Series] = {}
    keys = None
    for quantile in null_quantiles:
        counts = verdict_counts(table, by, replace(base, null_quantile=quantile))
        valid = sum(counts[v] for v in VALID_VERDICTS)
        columns[f"degenerate, null q {quantile:g}"] = counts[RunVerdict.DEGENERATE.value].astype(str) + "/" + valid.astype(str)
        keys = counts[[k for k in by if k in counts.columns]]
    for ratio in drift_ratios:
        counts = verdict_counts(table, by, replace(base, drift_ape_ratio=ratio))
        valid = sum(counts[v] for v in VALID_VERDICTS)
        columns[f"drifted, ratio >= {ratio:g}"] = counts[RunVerdict.DRIFTED.value].astype(str) + "/" + valid.astype(str)
    return pd.concat([keys, pd.DataFrame(columns)], axis=1) if keys is not None else pd.DataFrame()
