"""The ``live_trust`` page's data: the live studies' existing run records -> per-frame table -> generated text.

Nothing is tracked here: each study's evaluated run table (``run_table_<temporal>.csv``, written by the live
study pages, ``analysis.live.live_results``) names its runs; every run the runner called OK contributes its
``tracking_state.csv`` and the tracker's own trajectory (``tracker_output/trajectory.tum``: for ORB-SLAM3 every
map, each window kept inside one map). A study whose table is absent is reported as not run (missing).
"""
from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Mapping, Sequence

import numpy as np
import pandas as pd

from analysis.live.live_records import ground_truth_of
from analysis.live.trust import (
    CORRUPTED,
    EVENTS,
    TRACKER_NAMES,
    BootstrapSpec,
    add_events_and_derived,
    auroc_table,
    reliability,
    signal_label,
    silent_drift,
    silent_per_tracker,
)
from analysis.live.trust_frames import DEFAULT_HORIZON, run_frames, state_file
from runners.live_study import LivePlan, study_paths
from runners.progress import tqdm
from runners.run_record import TRACKER_OUTPUT_DIR, TRAJECTORY_FILE, load_run_record
from runners.trackers.health import RATIOS
from runners.vocabulary import Branch, RunnerStatus

META: tuple[str, ...] = ("sequence", "method", "branch", "condition", "severity", "seed", "run_id")


@dataclass
class TrustData:
    frames: pd.DataFrame
    aurocs: pd.DataFrame
    reliability: pd.DataFrame
    silent: pd.DataFrame
    silent_totals: pd.DataFrame
    inputs: pd.DataFrame
    horizon: int
    run_tables: list[str] = field(default_factory=list)


def _trajectory(folder: Path, row: Mapping[str, Any]) -> Path | None:
    raw = folder / TRACKER_OUTPUT_DIR / TRAJECTORY_FILE
    if raw.is_file():
        return raw
    est = row.get("est_path")
    return Path(est) if isinstance(est, str) and est else None


def study_frames(study: Mapping[str, Any], live_root: str | Path | None, horizon: int,
                 progress: bool = True) -> tuple[pd.DataFrame, pd.DataFrame, str | None]:
    """(frames, one row per run read, the run table's path or None when the study has not been run)."""
    plan = LivePlan.from_parameters(**dict(study))
    paths = study_paths(plan, live_root)
    if not paths.run_table.is_file():
        return pd.DataFrame(), pd.DataFrame(), None
    table = pd.read_csv(paths.run_table)
    gt = ground_truth_of(plan.sequence, paths.sequence_root / plan.sequence)
    frames, runs = [], []
    ok = table[table["run_status"] == RunnerStatus.OK.value]
    for row in tqdm(ok.to_dict("records"), desc=f"trust {plan.sequence}", disable=not progress, leave=False):
        folder = Path(row["run_dir"])
        if not state_file(folder).is_file():
            continue
        per_frame = run_frames(folder, _trajectory(folder, row), gt.data, horizon)
        meta = {"sequence": row["sequence"], "method": row["method"], "branch": row["branch"],
                "condition": row["condition"], "severity": row["severity"], "seed": row["seed"],
                "run_id": f"{plan.study_id}/{row['run_id']}"}
        frames.append(per_frame.assign(**meta))
        version = (load_run_record(folder).tracker or {}).get("version")
        runs.append({**meta, "tracker_version": version,
                     "has_ratios": bool(per_frame[list(RATIOS)].notna().any().any())})
    return (pd.concat(frames, ignore_index=True) if frames else pd.DataFrame(),
            pd.DataFrame(runs), str(paths.run_table))


def studies_table(studies: Sequence[Mapping[str, Any]], live_root: str | Path | None = None) -> pd.DataFrame:
    """Each study the page reads: its folder and whether its run table exists (absent: not run, missing)."""
    rows = []
    for study in studies:
        plan = LivePlan.from_parameters(**dict(study))
        table = study_paths(plan, live_root).run_table
        rows.append({"sequence": plan.sequence, "study": plan.study_id, "run_table": str(table),
                     "found": table.is_file()})
    return pd.DataFrame(rows)


def inputs_table(runs: pd.DataFrame) -> pd.DataFrame:
    """Runs read per sequence x tracker x recorded tracker version, and how many carry the ratio columns."""
    if runs.empty:
        return pd.DataFrame(columns=["sequence", "method", "tracker_version", "n_runs", "n_with_ratios"])
    return (runs.assign(tracker_version=runs["tracker_version"].fillna("unrecorded"))
            .groupby(["sequence", "method", "tracker_version"])
            .agg(n_runs=("run_id", "size"), n_with_ratios=("has_ratios", "sum")).reset_index())


def trust_data(studies: Sequence[Mapping[str, Any]], live_root: str | Path | None = None, *,
               horizon: int = DEFAULT_HORIZON, spec: BootstrapSpec = BootstrapSpec(), n_bins: int = 5,
               progress: bool = True) -> TrustData:
    """Everything the page shows, from the studies' existing run records."""
    frames, runs, tables = [], [], []
    for study in studies:
        f, r, table = study_frames(study, live_root, horizon, progress)
        if table is not None:
            frames.append(f)
            runs.append(r)
            tables.append(table)
    frames_table = pd.concat(frames, ignore_index=True) if frames else pd.DataFrame()
    if frames_table.empty:
        empty = pd.DataFrame()
        return TrustData(frames_table, empty, empty, empty, empty, inputs_table(pd.DataFrame()), horizon, tables)
    frames_table = add_events_and_derived(frames_table)
    silent = silent_drift(frames_table)
    return TrustData(frames_table, auroc_table(frames_table, spec), reliability(frames_table, n_bins), silent,
                     silent_per_tracker(silent), inputs_table(pd.concat(runs, ignore_index=True)), horizon, tables)


def _interval(row: Mapping[str, Any]) -> str:
    if not np.isfinite(row["low"]):
        return f"{row['auroc']:.2f} (from one run: no interval)"
    return f"{row['auroc']:.2f} [{row['low']:.2f}, {row['high']:.2f}]"


def _verdict(row: Mapping[str, Any], obj: str = "") -> str:
    """From the interval: flags (it lies above 0.5), ranks backwards (below 0.5), does not reliably flag."""
    words = ("flags", "ranks {} backwards", "does not reliably flag") if obj else \
        ("flags", "ranks backwards", "does not reliably flag")
    word = words[0] if row["low"] > 0.5 else words[1] if row["high"] < 0.5 else words[2]
    if not obj:
        return word.replace(" {}", "")
    return word.format(obj) if "{}" in word else f"{word} {obj}"


def _branch_words(branch: str) -> str:
    return "corruption (all corrupted branches)" if branch == CORRUPTED else \
        f"{branch.replace('_', '-')} corruption" if branch != Branch.CLEAN.value else "clean input"


def signal_sentences(aurocs: pd.DataFrame, event: str = "worst", branch: str = CORRUPTED) -> list[str]:
    """Per sequence x tracker: its best and its worst signal for ``event`` under ``branch``, with intervals."""
    if aurocs.empty:
        return []
    data = aurocs[(aurocs["event"] == event) & (aurocs["branch"] == branch) & aurocs["auroc"].notna()]
    out = []
    for (sequence, method), group in data.groupby(["sequence", "method"], sort=True):
        group = group.sort_values("auroc", ascending=False)
        best, worst = group.iloc[0], group.iloc[-1]
        name = TRACKER_NAMES.get(method, method)
        text = (f"On {sequence}, {name}'s {signal_label(best['signal'])} {_verdict(best)} its "
                f"{EVENTS[event]} with AUROC {_interval(best)} under {_branch_words(branch)} "
                f"({best['n_runs']} runs, {best['n_events']} of {best['n_frames']} frames are events)")
        if worst["signal"] != best["signal"]:
            text += f"; its {signal_label(worst['signal'])} {_verdict(worst, 'them')} ({_interval(worst)})"
        out.append(text + ".")
    return out


def missing_event_sentences(aurocs: pd.DataFrame, event: str = "lost_within", branch: str = CORRUPTED) -> list[str]:
    """The trackers for which an event never happened (its AUROC is missing, not 0.5)."""
    if aurocs.empty:
        return []
    data = aurocs[(aurocs["event"] == event) & (aurocs["branch"] == branch)]
    never = data.groupby(["sequence", "method"])["n_events"].max()
    return [f"On {sequence}, no corrupted run of {TRACKER_NAMES.get(method, method)} read here stopped returning "
            f"poses after tracking, so no signal can be tested against {EVENTS[event]} (missing, not chance)."
            for (sequence, method), n in never.items() if n == 0]


def silent_sentences(totals: pd.DataFrame) -> list[str]:
    out = []
    for row in totals.sort_values(["sequence", "method"]).to_dict("records"):
        if row["n_worst"] == 0:
            continue
        out.append(f"On {row['sequence']}, {row['n_silent']} of {TRACKER_NAMES.get(row['method'], row['method'])}'s "
                   f"{row['n_worst']} worst-decile frames under corruption ({row['share_silent']:.0%}) were "
                   f"reported with state OK (silent drift), {row['n_silent_signals']} of them with the combined "
                   f"signal above its clean bottom decile too.")
    return out


def findings_markdown(data: TrustData, max_sentences: int = 4) -> str:
    """The page's opening findings: the first study's per-tracker signal sentences, then silent drift."""
    if data.frames.empty:
        return ("No live study run table was found: run the live study pages first (this page reads their run "
                "records and tracks nothing).")
    sentences = signal_sentences(data.aurocs)
    first = data.frames["sequence"].iloc[0]
    chosen = [s for s in sentences if s.startswith(f"On {first},")][:max_sentences - 1]
    totals = data.silent_totals[(data.silent_totals["sequence"] == first) & (data.silent_totals["n_worst"] > 0)]
    if len(totals):
        counts = "; ".join(f"{TRACKER_NAMES.get(r['method'], r['method'])} {r['n_silent']} of {r['n_worst']} "
                           f"({r['share_silent']:.0%})" for r in totals.to_dict("records"))
        chosen.append(f"Silent drift on {first}: of the worst-decile frames under corruption, the tracker itself "
                      f"reported state OK on {counts}.")
    old = old_records_sentence(data.inputs)
    if old:
        chosen.append(old)
    return " ".join(chosen) if chosen else "No signal could be tested (no event frame and non-event frame pair)."


def old_records_sentence(inputs: pd.DataFrame) -> str:
    """Says how many runs read lack the ratio columns (written before runners.trackers 0.3.0), if any."""
    if inputs.empty:
        return ""
    lacking = int((inputs["n_runs"] - inputs["n_with_ratios"]).sum())
    if lacking == 0:
        return ""
    return (f"{lacking} of the {int(inputs['n_runs'].sum())} runs read carry no ratio columns (written before "
            f"runners.trackers 0.3.0): their ratio signals are missing, not imputed; delete those run folders under "
            f"the live root to re-run them.")


def branch_markdown(data: TrustData) -> str:
    """Every sequence x tracker x branch sentence, as a bulleted list."""
    if data.aurocs.empty:
        return ""
    branches = sorted(set(data.aurocs["branch"]) - {CORRUPTED})
    lines = [s for b in [CORRUPTED, *branches] for s in signal_sentences(data.aurocs, "worst", b)]
    lines += signal_sentences(data.aurocs, "lost_within", CORRUPTED)
    lines += missing_event_sentences(data.aurocs)
    lines += silent_sentences(data.silent_totals)
    return "\n".join(f"- {line}" for line in lines)


def auroc_summary(aurocs: pd.DataFrame, event: str = "worst") -> pd.DataFrame:
    """The AUROC table of one event, one row per sequence x tracker x signal, a column per branch ("a [lo, hi]")."""
    if aurocs.empty:
        return aurocs
    data = aurocs[aurocs["event"] == event].copy()
    data["value"] = [_interval(r) if np.isfinite(r["auroc"]) else "missing" for r in data.to_dict("records")]
    data["signal"] = data["signal"].map(signal_label)
    return data.pivot_table(index=["sequence", "method", "signal"], columns="branch", values="value",
                            aggfunc="first").reset_index()
