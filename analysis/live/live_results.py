"""The live study's evaluated results: run the producer (``runners.live_study``), then evaluate its records.

Evaluation is the consumer's job, so it lives here and not in ``runners/`` (which never imports
``analysis``): ``runners.live_study.run_live_study`` corrupts and tracks, this module turns the run records
into the run-table schema with evo (``analysis.live.live_records``) and saves the table beside the study.
"""
from __future__ import annotations

import io
import time
from pathlib import Path
from typing import Any

import pandas as pd

from analysis.live.live_records import ground_truth_of, load_live_runs
from runners.atomic_io import atomic_write_bytes
from runners.live_study import (
    LIVE_ROOT,
    LivePlan,
    build_live_grid,
    cached_probe,
    plan_variants,
    run_live_study,
    study_limits,
    study_paths,
)
from runners.sweep import plan as plan_entries
from runners.sweep import refused_run_ids

# The coherence pages' name for their own run tables in the study folder they share with the live-study page.
COHERENCE_PAGE = "coherence"


def evaluate_live_study(plan: LivePlan, live_root: str | Path | None = LIVE_ROOT, *, workers: int | None = None,
                        progress: bool = True, cache_root: str | Path | None = None,
                        run_ids: set[str] | None = None, page: str = "") -> pd.DataFrame:
    """Evaluate the study's finished runs (those of ``run_ids`` if given) into the run-table schema; save as CSV.

    Records of other plans sharing the folder (e.g. more seeds run earlier) are left out when ``run_ids``
    is given; a planned run without a record has no row (missing, not failed). ``page``: whose table
    (``runners.live_study.StudyPaths``; "" is the live-study page's, the one other pages read).
    """
    paths = study_paths(plan, live_root, page)
    base = paths.sequence_root / plan.sequence
    truths = {plan.sequence: ground_truth_of(plan.sequence, base)}
    table = load_live_runs(paths.runs, truths, temporal=plan.temporal, workers=workers, progress=progress,
                           cache_root=cache_root if cache_root is not None else paths.root / "evaluation",
                           run_ids=run_ids)
    buffer = io.StringIO()
    table.to_csv(buffer, index=False)
    atomic_write_bytes(paths.run_table, buffer.getvalue().encode())
    return table


def run_and_evaluate(plan: LivePlan, live_root: str | Path | None = LIVE_ROOT, *,
                     sequences_dir: str | Path | None = None, progress: bool = True,
                     page: str = "") -> dict[str, Any]:
    """Corrupt -> track (resuming) -> evaluate; the producer's result with ``table`` and ``evaluate_s`` added."""
    result = run_live_study(plan, live_root, sequences_dir=sequences_dir, progress=progress, page=page)
    step = time.perf_counter()
    result["table"] = evaluate_live_study(plan, live_root, workers=plan.workers, progress=progress,
                                          run_ids=result["run_ids"], page=page)
    result["timings"]["evaluate_s"] = time.perf_counter() - step
    result["timings"]["total_s"] += result["timings"]["evaluate_s"]
    return result


def live_study_results(plan: LivePlan, live_root: str | Path | None = LIVE_ROOT, *, execute: bool = True,
                       sequences_dir: str | Path | None = None, progress: bool = True,
                       page: str = "") -> dict[str, Any]:
    """``run_and_evaluate`` (``execute``), or only re-evaluate the study's existing run records (no new work).

    A page other than the live study that evaluates a grid in the same study folder names itself (``page``), so
    its table is written beside the live-study page's instead of over it."""
    if execute:
        return run_and_evaluate(plan, live_root, sequences_dir=sequences_dir, progress=progress, page=page)
    started = time.perf_counter()
    paths = study_paths(plan, live_root, page)
    base = paths.sequence_root / plan.sequence
    variants = plan_variants(plan, base, paths, cached_probe(plan, base, paths))
    grid = build_live_grid(plan, variants)
    _, finished = plan_entries(grid, paths.runs, True, None, study_limits(plan))  # another identity's: left out
    run_ids = {entry.key.run_id for entry in grid} - refused_run_ids(finished)
    table = evaluate_live_study(plan, live_root, workers=plan.workers, progress=progress, run_ids=run_ids, page=page)
    return {"paths": paths, "table": table, "timings": {"evaluate_s": time.perf_counter() - started}}
