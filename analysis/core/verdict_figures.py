"""What each verdict means, drawn: the null of every sequence with the runs on top, and one run per verdict.

``figure_null``: per evaluated sequence, the APE ratios of the null's random families (violins), its
deterministic estimates (markers) and every judged run's ratio coloured by its verdict, so a reader sees that
the line between informative and not moves with the sequence. ``verdict_exemplars``: one tracked, one
drifted, one degenerate and one failed run (where they exist) as top-down trajectories against the ground
truth, so a reader sees what each word means.
"""
from __future__ import annotations

from typing import Callable, Mapping

import matplotlib.pyplot as plt
import numpy as np
import pandas as pd
from matplotlib.figure import Figure
from matplotlib.lines import Line2D

from analysis.core.degeneracy import VERDICT_COLUMN, VERDICT_ORDER, VERDICT_REASON_COLUMN, RunVerdict
from analysis.core.figure_style import jitter
from analysis.core.null_model import DETERMINISTIC, RANDOM, NullModel
from analysis.core.trajectory_figures import VERDICT_COLOR, Estimate, Panel, small_multiples

_TRIVIAL_MARKER = {"straight_line": "_"}
_FAMILY_SHADE = {"shuffled_steps": "0.55", "random_walk": "0.8"}


def figure_null(table: pd.DataFrame, nulls: Mapping[str, NullModel], markers: Mapping[str, str] | None = None,
                labels: Mapping[str, str] | None = None, title: str = "") -> Figure:
    """Per sequence: the null's draws, its trivial estimates and the runs' ratios coloured by verdict."""
    sequences = [s for s in nulls if s in set(table["sequence"].astype(str))] or list(nulls)
    markers, labels = dict(markers or {}), dict(labels or {})
    fig, ax = plt.subplots(figsize=(max(6.0, 0.9 * len(sequences) + 2), 4.2), layout="constrained")
    for x, seq in enumerate(sequences):
        model = nulls[seq]
        for offset, family in zip((-0.18, 0.18), (f.value for f in RANDOM)):
            draws = np.asarray(model.draws.get(family, ()), dtype=float)
            draws = draws[np.isfinite(draws)]
            if len(draws):
                parts = ax.violinplot(draws, positions=[x + offset], widths=0.34, showextrema=False)
                for body in parts["bodies"]:
                    body.set_facecolor(_FAMILY_SHADE[family])
                    body.set_alpha(0.8)
        for name in (f.value for f in DETERMINISTIC):
            ax.scatter([x], [model.trivial.get(name, np.nan)], marker=_TRIVIAL_MARKER[name], color="black", s=60,
                       zorder=3)
        runs = table[(table["sequence"].astype(str) == seq) & table[VERDICT_COLUMN].notna()
                     & np.isfinite(pd.to_numeric(table["ape_ratio"], errors="coerce"))]
        offsets = jitter(len(runs), 0.3, seed=x)
        for (_, run), dx in zip(runs.iterrows(), offsets):
            ax.scatter([x + dx], [run["ape_ratio"]], color=VERDICT_COLOR[run[VERDICT_COLUMN]],
                       marker=markers.get(run["method"], "o"), s=22, edgecolor="black", linewidth=0.3, zorder=4)
    ax.set_xticks(range(len(sequences)), sequences, rotation=30 if len(sequences) > 8 else 0, ha="right")
    ax.set_ylabel("APE / no-information APE")
    ax.set_xlabel("evaluated sequence")
    ax.set_ylim(bottom=0)
    handles = [Line2D([], [], color=VERDICT_COLOR[v.value], marker="o", linestyle="", label=v.value)
               for v in VERDICT_ORDER if v is not RunVerdict.FAILED]
    handles += [Line2D([], [], color=_FAMILY_SHADE[f], linewidth=6, label=f"null: {f.replace('_', ' ')}")
                for f in _FAMILY_SHADE]
    handles += [Line2D([], [], color="black", marker=m, linestyle="", label=n.replace("_", " "))
                for n, m in _TRIVIAL_MARKER.items()]
    handles += [Line2D([], [], color="0.3", marker=m, linestyle="", label=labels.get(k, k)) for k, m in markers.items()
                if k in set(table["method"])]
    ax.legend(handles=handles, fontsize=7, ncol=2, loc="upper left", bbox_to_anchor=(1.0, 1.0))
    ax.set_title(title or "Each run's APE ratio against its sequence's null", fontsize=10)
    return fig


def pick_exemplars(table: pd.DataFrame) -> pd.DataFrame:
    """One run per verdict where one exists: the median APE ratio among its verdict's runs (failed: the first)."""
    rows = []
    for verdict in VERDICT_ORDER:
        runs = table[table[VERDICT_COLUMN] == verdict.value]
        if runs.empty:
            continue
        ratio = pd.to_numeric(runs["ape_ratio"], errors="coerce")
        if ratio.notna().any():
            runs = runs.loc[[(ratio - ratio.median()).abs().idxmin()]]
        rows.append(runs.iloc[0])
    return pd.DataFrame(rows).reset_index(drop=True)


def verdict_exemplars(table: pd.DataFrame, ground_truth_of: Callable[[pd.Series], np.ndarray | None],
                      positions_of: Callable[[pd.Series], np.ndarray | None],
                      label_of: Callable[[pd.Series], str] = lambda r: f"{r['method']} {r['condition']}") -> Figure:
    """Top-down trajectories of one run per verdict against its ground truth (``pick_exemplars``)."""
    panels = []
    for _, run in pick_exemplars(table).iterrows():
        gt = ground_truth_of(run)
        if gt is None:
            continue
        verdict = run[VERDICT_COLUMN]
        ratio = run.get("ape_ratio", np.nan)
        subtitle = (f"APE ratio {ratio:.2f}, null q01 {run.get('null_q01', np.nan):.2f}" if np.isfinite(ratio)
                    else str(run.get(VERDICT_REASON_COLUMN, "")))
        note = str(run.get("status", "")) if verdict == RunVerdict.FAILED.value else ""
        panels.append(Panel(f"{verdict}: {label_of(run)}", gt,
                            (Estimate(str(run["method"]), positions_of(run), VERDICT_COLOR[verdict], note),),
                            subtitle))
    return small_multiples(panels, ncols=4, suptitle="What each verdict looks like (estimate aligned as evaluated)")
