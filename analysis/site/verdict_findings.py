"""What the audit, the ledger and the live pages find, in two to four sentences generated from their data.

The pages whose subject is the verdict ("failure or drift?") open with these (``analysis.core.display.markdown``),
before their key figure; the companion functions for the other pages are ``analysis.site.findings``.
"""
from __future__ import annotations

import pandas as pd

from analysis.archive import statistics as st
from analysis.archive.paper_figures import METHOD_LABEL
from analysis.core.degeneracy import (
    DEFAULT_THRESHOLDS,
    INFORMATIVE,
    VALID_VERDICTS,
    VERDICT_COLUMN,
    VERDICT_ORDER,
    VerdictThresholds,
    former_fixed_line,
    with_verdicts,
)


def _wins(table: pd.DataFrame, metric: str, branch: str) -> tuple[int, int]:
    wins = st.win_counts(st.paired_delta(table, metric)).set_index("branch")
    if branch not in wins.index:
        return 0, 0
    return int(wins.loc[branch, "dpvo_wins"]), int(wins.loc[branch, "n_paired"])


def _verdict_counts(table: pd.DataFrame, thresholds: VerdictThresholds) -> dict[str, int]:
    judged = with_verdicts(table, thresholds)
    return {v.value: int((judged[VERDICT_COLUMN] == v.value).sum()) for v in VERDICT_ORDER}


def audit_findings(table: pd.DataFrame, corrected: pd.DataFrame, claims: pd.DataFrame, metric: str = "ape_rmse",
                   thresholds: VerdictThresholds = DEFAULT_THRESHOLDS) -> str:
    """The audit's headline: the image-space win count with time and with frame-index association, the claims
    that survive the correction, and the calibrated verdicts of the corrected runs."""
    won, paired = _wins(table, metric, "image_space")
    won_c, paired_c = _wins(corrected, metric, "image_space")
    survives = int((claims["verdict"] == "survives").sum()) if "verdict" in claims else 0
    counts = _verdict_counts(corrected, thresholds)
    valid = sum(counts[v] for v in VALID_VERDICTS)
    former = int(former_fixed_line(corrected, thresholds).sum())
    return " ".join([
        f"As published (poses paired with ground truth by their archived time stamps), DPVO has lower APE than "
        f"DROID-SLAM in {won} of {paired} image-space settings; once each pose is paired with the ground truth of "
        f"its own frame, in {won_c} of {paired_c}.",
        f"{survives} of {len(claims)} reproduced claims keep their verdict after that correction.",
        f"Judged against each sequence's own null, {counts['degenerate']} of the {valid} valid corrected runs carry "
        f"no information about their route and {counts['drifted']} are informative but drifted (the former fixed "
        f"line, APE ratio >= 0.5, set aside {former}).",
    ])


def live_verdict_findings(table: pd.DataFrame, thresholds: VerdictThresholds = DEFAULT_THRESHOLDS) -> str:
    """Per tracker of a live page: valid runs, and how many of them are informative (tracked or drifted)."""
    judged = with_verdicts(table, thresholds)
    parts = []
    for method, runs in judged.groupby("method", sort=True):
        valid = runs[runs[VERDICT_COLUMN].isin(VALID_VERDICTS)]
        informative = int(valid[VERDICT_COLUMN].isin(INFORMATIVE).sum())
        parts.append(f"{METHOD_LABEL.get(str(method), method)} returned a valid trajectory in {len(valid)} of "
                     f"{len(runs)} runs, {informative} of them better than the sequence's null")
    if not parts:
        return "No run has a record yet."
    return "; ".join(parts) + "."


def ledger_degenerate_findings(claims: pd.DataFrame) -> str:
    """How many claims still hold when the corrected table's degenerate runs are set aside (the ledger's column)."""
    column = claims.get("survives_degenerate")
    if column is None or (column == "not assessed").all():
        return "The degenerate-run analysis was not assessed on this build."
    counts = column.value_counts()
    return (f"With the degenerate runs of the corrected evaluation set aside (valid, but judged against their "
            f"sequence's null no better than an estimate without information about the route; drifted runs kept), "
            f"{int(counts.get('yes', 0))} of {len(claims)} claims still hold, {int(counts.get('no', 0))} no longer "
            f"do and {int(counts.get('not computable', 0))} cannot be computed.")
