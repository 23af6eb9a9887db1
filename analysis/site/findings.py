"""What each report page finds, in two to four sentences generated from the page's own data.

Every page opens with its title, then these sentences (``analysis.core.display.markdown``), then its key figure,
then the details. Each function takes the tables the page already computed and says what they show, with the
numbers in them: "DPVO has lower APE in 30 of 43 image-space settings", never "this page computes ...".
"""
from __future__ import annotations

from typing import Any, Iterable, Mapping

import pandas as pd

from analysis.archive.paper_figures import METHOD_LABEL
from analysis.core.display import counted, run_summary, significant
from analysis.core.figure_style import BRANCH_LABEL


def _method(name: Any) -> str:
    return METHOD_LABEL.get(str(name), str(name))  # the live trackers go by their own names


def _branch(name: Any) -> str:
    return BRANCH_LABEL.get(str(name), str(name).replace("_", "-"))


def _percent(value: float) -> str:
    return "–" if pd.isna(value) else f"{100 * value:.0f} %"


def _bytes(n: float) -> str:
    for unit, size in (("GB", 1e9), ("MB", 1e6), ("kB", 1e3)):
        if n >= size:
            return f"{significant(n / size)} {unit}"
    return f"{int(n)} bytes"


def _joined(parts: Iterable[str]) -> str:
    parts = list(parts)
    return parts[0] if len(parts) == 1 else ", ".join(parts[:-1]) + " and " + parts[-1] if parts else ""


def _total_row(table: pd.DataFrame, label: str) -> pd.Series:
    """The row labelled ``label`` in any index level (the summary tables end with a total row), else the sum."""
    for position in range(table.index.nlevels):
        mask = table.index.get_level_values(position).astype(str) == label
        if mask.any():
            return table[mask].iloc[0]
    return table.select_dtypes("number").sum()


def inputs_findings(verification: pd.DataFrame, folders: pd.DataFrame, truth_by_group: pd.DataFrame) -> str:
    """Files verified, run folders per configuration, ground truth per configuration (the inputs page)."""
    files = _total_row(verification, "all files")
    n, ok = int(files["files"]), int(min(files["present"], files["size_ok"], files["sha256_ok"]))
    checked = (f"All {n} files of the archive's file list ({_bytes(files['bytes'])}) are present on this build "
               "with the listed size and sha256." if ok == n else
               f"Only {ok} of the {n} listed files are present with the listed size and sha256; the pages that "
               "read the others say so.")
    runs = _total_row(folders, "total")
    held = (f"The archive holds {int(runs['run_folders'])} run folders for the {int(runs['configurations'])} "
            f"configurations of the paper's design grid; {int(runs['empty_trajectories'])} of them hold an empty "
            "trajectory and the configurations without a folder stay missing, never failed.")
    truth = _total_row(truth_by_group, "total")
    gt = (f"Ground truth is available here for {int(truth['with_ground_truth'])} of the "
          f"{int(truth['configurations'])} configurations; the other {int(truth['without_ground_truth'])} can only "
          "be shown with their archived metrics.")
    return " ".join([checked, held, gt])


def run_table_findings(table: pd.DataFrame, agreement: pd.DataFrame) -> str:
    """Statuses of the design grid and the agreement of the recomputed metrics with the archive (run table)."""
    per_method = table.groupby("method").size()
    grid = (f"The design grid has {len(table)} configurations ({int(per_method.iloc[0])} per method for "
            f"{_joined(_method(m) for m in per_method.index)}): {counted(table['status'].value_counts(), 'runs')}.")
    compared = int(agreement["n_compared"].sum()) if "n_compared" in agreement else None
    worst_ape, worst_rpe = agreement["max_ape_abs_diff"].max(), agreement["max_rpe_abs_diff"].max()
    check = (f"Every recomputed APE agrees with the archive's summary.csv within {worst_ape:.1g} m and every RPE "
             f"within {worst_rpe:.1g} m" + (f" over the {compared} runs compared." if compared else "."))
    coverage = table[table["status"] == "OK"].groupby("group")["coverage"].median()
    lowest = coverage.idxmin() if len(coverage) else None
    cover = (f"Association coverage is lowest for the {lowest} runs (median {_percent(coverage[lowest])} of the "
             "ground-truth poses), which is why coverage alone is no tracking-failure measure.") if lowest else ""
    return " ".join(p for p in [grid, check, cover] if p)


def _wins_sentence(wins: pd.DataFrame) -> str:
    parts = []
    for _, row in wins.iterrows():
        if row["branch"] == "clean" or not row.get("n_paired"):
            continue
        leader, count = ("DPVO", row["dpvo_wins"]) if row["dpvo_wins"] >= row["droid_wins"] else \
            ("DROID-SLAM", row["droid_wins"])
        parts.append(f"{leader} in {int(count)} of {int(row['n_paired'])} {_branch(row['branch'])} settings")
    return f"Of the paired settings where both learned trackers are valid, the lower APE goes to {_joined(parts)}." \
        if parts else ""


def statistics_findings(rates: pd.DataFrame, wins: pd.DataFrame) -> str:
    """Valid-run rates per method on image-space corruption and who wins each branch (statistics, figures)."""
    image = rates[rates["branch"] == "image_space"]
    rate = ("On image-space corruption the valid-run rate over archived attempts is "
            + _joined(f"{_percent(r['rate'])} for {_method(r['method'])}" for _, r in image.iterrows()) + ".") \
        if len(image) else ""
    lowest = rates.loc[rates["rate"].idxmin()] if len(rates) else None
    low = (f"The lowest rate is {_method(lowest['method'])}'s on {_branch(lowest['branch'])} input "
           f"({int(lowest['n_valid'])} of {int(lowest['n_attempts'])}).") if lowest is not None else ""
    return " ".join(p for p in [rate, low, _wins_sentence(wins)] if p)


def numbers_findings(claims: pd.DataFrame) -> str:
    """How many printed numbers the archive reproduces at the paper's precision, and after the correction."""
    held = claims["holds_as_published"]
    agree = int((held == True).sum())  # noqa: E712 - a three-valued column: True, False or missing
    differ = int((held == False).sum())  # noqa: E712
    undecided = len(claims) - agree - differ
    first = (f"Of the {len(claims)} numbers the paper prints, {agree} agree with the value reproduced from the "
             f"archive at the paper's precision and {differ} do not" + (f"; {undecided} cannot be decided here."
                                                                         if undecided else "."))
    verdicts = claims["verdict"].value_counts()
    second = "Their verdicts after the audit's frame-index correction: " + \
        "; ".join(f"{verdict} {int(n)}" for verdict, n in verdicts.items()) + "."
    return f"{first} {second}"


def samples_findings(pages: list[Mapping[str, Any]], comparison: pd.DataFrame | None = None) -> str:
    """Sample figures drawn, tiles missing and how the paper's samples compare with ours (corruption samples).

    ``pages`` are the page dicts ``analysis.live.corruption_samples`` draws (``missing``: tile -> reason).
    """
    missing = sum(len(page.get("missing") or {}) for page in pages)
    shown = f"{len(pages)} sample figures are drawn, with {missing} tiles missing " \
            "(each says why)."
    if comparison is None or not len(comparison):
        return shown
    if "identical_fraction" not in comparison:
        return f"{shown} The paper's own samples are not available here, so none is compared."
    ours = comparison["identical_fraction"].dropna()
    exact = int((ours >= 0.999).sum())
    compared = (f"Beside the paper's own KITTI 00 samples, {exact} of the {len(ours)} samples we can recompute "
                "are identical pixel for pixel (stochastic families cannot be: the authors' seeds are unknown); "
                f"{len(comparison) - len(ours)} need depth that a lone KITTI 00 frame does not have.")
    return f"{shown} {compared}"


def depth_findings(accuracy: pd.DataFrame, fog_trend: pd.DataFrame) -> str:
    """Plane-sweep depth accuracy on TUM against its oracle baseline, and the fog's trend with distance."""
    evaluated = accuracy["missing"].isna() if "missing" in accuracy else pd.Series(True, index=accuracy.index)
    rows = accuracy[evaluated]
    depth = (f"On {len(rows)} TUM frames the plane-sweep depth has a median AbsRel of "
             f"{significant(rows['abs_rel'].median())} (the constant-median oracle: "
             f"{significant(rows['baseline_abs_rel'].median())}) and keeps a median "
             f"{_percent(rows['coverage'].median())} of the pixels with true depth"
             + (f"; {int((~evaluated).sum())} frames stay missing." if (~evaluated).any() else "."))
    trend = []
    for source, group in fog_trend.groupby("source", sort=False):
        grows = group["verdict"].str.contains("grows").sum()
        trend.append(f"{source}: haze grows with distance at {grows} of {len(group)} severities")
    return depth + (" Fog contrast by image row, " + "; ".join(trend) + "." if trend else "")


def generation_findings(sequence: str, generation: pd.DataFrame, check: pd.DataFrame) -> str:
    """Corrupted folders written or reused, and the read-back check (corrupt sequence pages)."""
    statuses = generation["status"].value_counts() if "status" in generation else pd.Series(dtype=int)
    made = f"{counted(statuses, 'corrupted folders')} of {sequence} are on disk."
    hashed = int(check["hash_matches_manifest"].fillna(False).astype(bool).sum())
    alone = check["recomputed_alone_identical"].dropna().astype(bool)
    back = (f"{hashed} of the {len(check)} frames read back match their manifest's sha256, and "
            f"{int(alone.sum())} of the {len(alone)} frames that can be recomputed alone are identical.")
    return f"{made} {back}"


def sweep_findings(table: pd.DataFrame) -> str:
    """Runs of the sweep by status and whether they ran now or were resumed."""
    runs = f"The sweep has {run_summary(table['status'])}."
    if "action" not in table:
        return runs
    return f"{runs} {counted(table['action'].value_counts(), 'runs')} by what this execution did with them."


def coherence_findings(comparison: pd.DataFrame, coherent_mode: str, method_a: str, method_b: str) -> str:
    """How often temporal coherence changes the paired winner, and the validity shift (live coherence pages)."""
    both = comparison.dropna(subset=["delta_per_frame", "delta_coherent"])
    changed = int(comparison["winner_changes"].sum())
    first = (f"Under `{coherent_mode}` coherent corruption the tracker with the lower APE changes in {changed} of "
             f"the {len(both)} settings paired under both modes ({_method(method_a)} against {_method(method_b)}).")
    shifts = []
    for method in (method_a, method_b):
        per_frame, coherent = f"valid_{method}_per_frame", f"valid_{method}_coherent"
        if per_frame in comparison and coherent in comparison:
            shifts.append(f"{_method(method)} {_percent(comparison[per_frame].mean())} per-frame and "
                          f"{_percent(comparison[coherent].mean())} coherent")
    second = f"Mean valid share per setting: {'; '.join(shifts)}." if shifts else ""
    return " ".join(p for p in [first, second] if p)


def timing_summary(statuses: Iterable[Any], timings: Mapping[str, float]) -> str:
    """The one line a long page keeps about its work: ``52 runs (35 OK, 7 EMPTY) in 4 min 47 s``."""
    return run_summary(statuses, timings.get("total_s"))
