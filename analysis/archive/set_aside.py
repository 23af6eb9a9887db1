"""The paper's conclusions with degenerate runs set aside: recomputed, never assumed (the audit page).

The per-run verdict is ``analysis.core.degeneracy``'s, calibrated against each sequence's null
(``analysis.core.null_model``): degenerate runs are set aside, drifted ones stay (they carry information about
the route, with a large error). What it does to the paper's statistics and to its
published claims (``analysis.archive.numbers``) is archive-specific (the learned pair's wins, the published
values), so it lives here, beside the claims it recomputes.
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import Mapping

import pandas as pd

from analysis.archive import numbers
from analysis.archive import statistics as st
from analysis.core.degeneracy import (
    DEFAULT_THRESHOLDS,
    FORMER_FIXED_RATIO,
    VALID_VERDICTS,
    VERDICT_COLUMN,
    VerdictThresholds,
    degenerate_summary,
    former_fixed_line,
    informative_only,
    with_verdicts,
)
from analysis.core.null_model import NullModel


@dataclass(frozen=True)
class SetAsideComparison:
    """The paper's key statistics with every valid run, and with degenerate runs set aside (``informative_only``)."""

    summary: pd.DataFrame     # degenerate_summary: per group x branch x method
    rates: pd.DataFrame       # valid-run rate vs informative-run rate per branch x method
    conditional: pd.DataFrame  # median conditional APE per branch x method, all valid vs informative only
    wins: pd.DataFrame        # paired win counts per branch, all valid vs informative only
    claims: pd.DataFrame      # every claim: published, as reproduced, informative only, verdict (numbers.survival)


AS_PUBLISHED, INFORMATIVE_ONLY = "as_published", "informative_only"


def _median_conditional(table: pd.DataFrame, metric: str) -> pd.DataFrame:
    valid = table[table["valid"].astype("boolean").fillna(False).astype(bool) & table[metric].notna()]
    grouped = valid.groupby(["branch", "method"], observed=True)[metric]
    return pd.DataFrame({"n": grouped.size(), "median": grouped.median()})


def set_aside_comparison(table: pd.DataFrame, metric: str = "ape_rmse",
                         thresholds: VerdictThresholds = DEFAULT_THRESHOLDS) -> SetAsideComparison:
    """Do the paper's conclusions change when degenerate runs are set aside? Recomputed, never assumed."""
    aside = informative_only(table, thresholds)
    keys = ["branch", "method"]
    rates = st.valid_run_rate(table).merge(st.valid_run_rate(aside)[keys + ["n_valid", "rate"]], on=keys,
                                           suffixes=("", "_informative"))
    rates = rates.rename(columns={"n_valid_informative": "n_informative", "rate_informative": "informative_rate"})
    conditional = _median_conditional(table, metric).merge(_median_conditional(aside, metric), how="left",
                                                           left_index=True, right_index=True,
                                                           suffixes=("", "_informative")).reset_index()
    wins = st.win_counts(st.paired_delta(table, metric)).merge(
        st.win_counts(st.paired_delta(aside, metric)), on="branch", how="left", suffixes=("", "_informative"))
    compared = numbers.compare_claims({AS_PUBLISHED: numbers.claims_table(numbers.reproduce_values(table, metric)),
                                       INFORMATIVE_ONLY: numbers.claims_table(numbers.reproduce_values(aside, metric))})
    return SetAsideComparison(degenerate_summary(table, thresholds=thresholds), rates, conditional, wins,
                              numbers.survival(compared, AS_PUBLISHED, INFORMATIVE_ONLY))


def verdict_change_findings(table: pd.DataFrame, nulls: Mapping[str, NullModel],
                            thresholds: VerdictThresholds = DEFAULT_THRESHOLDS) -> list[str]:
    """What the calibrated verdict changed against the former fixed line, and why, from ``table``'s verdicts."""
    judged = with_verdicts(table, thresholds)
    valid = judged[VERDICT_COLUMN].isin(VALID_VERDICTS)
    former = int(former_fixed_line(judged, thresholds).sum())
    counts = judged.loc[valid, VERDICT_COLUMN].value_counts()
    q01 = {seq: model.quantile(0.01) for seq, model in nulls.items()}
    low, high = min(q01, key=q01.get), max(q01, key=q01.get)
    return [f"With the former fixed line (APE ratio >= {FORMER_FIXED_RATIO:g}), {former} of {int(valid.sum())} valid "
            f"runs were degenerate. Judged against each sequence's own null, {counts.get('degenerate', 0)} are "
            f"degenerate, {counts.get('drifted', 0)} drifted (informative, globally off) and "
            f"{counts.get('tracked', 0)} tracked.",
            f"Why: the 1st percentile of what estimates without information score ranges from {q01[low]:.2f} "
            f"(sequence {low}) to {q01[high]:.2f} (sequence {high}); no fixed line can stand in for it."]


def set_aside_findings(comparison: SetAsideComparison) -> list[str]:
    """Sentences computed from the comparison: how many valid runs are degenerate or drifted, and which claims
    change when the degenerate ones are set aside."""
    s = comparison.summary
    sentences = [f"{int(s['n_degenerate'].sum())} of {int(s['n_valid'].sum())} valid runs are degenerate (no better "
                 f"than their sequence's null) and {int(s['n_drifted'].sum())} drifted (informative, globally off): "
                 + "; ".join(f"{r.method} {r.branch} {r.n_degenerate} degenerate, {r.n_drifted} drifted of {r.n_valid}"
                             for r in s.itertuples())]
    for r in comparison.wins.itertuples():
        kept = "no paired setting left" if pd.isna(r.n_paired_informative) else \
            f"DPVO {int(r.dpvo_wins_informative)}, DROID {int(r.droid_wins_informative)} of {int(r.n_paired_informative)}"
        sentences.append(f"{r.branch}: paired wins DPVO {r.dpvo_wins}, DROID {r.droid_wins} of {r.n_paired} "
                         f"with every valid run; informative runs only: {kept}.")
    claims = comparison.claims
    changed = claims[claims[AS_PUBLISHED] != claims[INFORMATIVE_ONLY]]
    sentences.append(f"{len(claims) - len(changed)} of {len(claims)} claims keep their reproduced value when "
                     f"degenerate runs are set aside; {int((claims['verdict'] == 'survives').sum())} still agree with "
                     f"the paper, {int((claims['verdict'] == 'does not survive').sum())} no longer do and "
                     f"{int((claims['verdict'] == 'not computable').sum())} cannot be computed (no informative pair "
                     "left).")
    sentences += [f"{r.statement}: published {r.published}, with every valid run {getattr(r, AS_PUBLISHED)}, "
                  f"informative runs only {getattr(r, INFORMATIVE_ONLY) or 'none'} ({r.verdict})."
                  for r in changed.itertuples()]
    return sentences
