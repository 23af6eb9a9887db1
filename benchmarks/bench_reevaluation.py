"""Benchmark: the audit's corrected re-evaluation (frame-index association + distance-based RPE), cold and warm.

Usage: ``.venv/bin/python benchmarks/bench_reevaluation.py [--workers 2] [--limit 0] [--profile]``.

The baseline is the previous path, ``analysis.archive.audit.reevaluate_table_uncached`` (evo trajectory objects,
one process per worker, nothing cached), measured in the same run on the same runs; the new path is
``analysis.archive.audit.reevaluate_table`` (``analysis.archive.reevaluation``) into an empty cache (cold) and again (warm).
``--limit N`` times the baseline on N runs only and extrapolates it to all of them (both printed).
``--profile`` prints where the baseline's time goes (cProfile, top functions, one worker, 20 runs).
Both results are compared value by value before the times are printed.
"""
from __future__ import annotations

import argparse
import cProfile
import os
import pstats
import tempfile
import time

os.environ.setdefault("MPLBACKEND", "Agg")

import numpy as np  # noqa: E402

from analysis.archive import audit, reevaluation  # noqa: E402
from analysis.archive.archive_layout import locate_runs  # noqa: E402
from analysis.archive.archive_source import open_archive  # noqa: E402
from analysis.archive.ground_truth import load_ground_truths  # noqa: E402
from analysis.archive.run_table import build_run_table  # noqa: E402
from runners.config import resolve_inputs  # noqa: E402


def _max_difference(old, new) -> float:
    old, new = old.set_index("run_id"), new.set_index("run_id").reindex(old["run_id"])
    worst = 0.0
    for column in old.columns:
        if old[column].dtype.kind == "f":
            both = old[column].notna() & new[column].notna()
            if (old[column].isna() != new[column].isna()).any():
                raise SystemExit(f"{column}: missing values differ between the two paths")
            if both.any():
                worst = max(worst, float(np.max(np.abs(old.loc[both, column] - new.loc[both, column]))))
    return worst


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--workers", type=int, default=2)
    parser.add_argument("--limit", type=int, default=0, help="baseline on this many runs only (0: all)")
    parser.add_argument("--profile", action="store_true")
    args = parser.parse_args()
    root = open_archive(progress=False)
    table = build_run_table(root, None, workers=args.workers, progress=False)
    truths = load_ground_truths(root, resolve_inputs().kitti_poses, locate_runs(root))
    chosen = reevaluation.chosen_runs(table)
    n_all = len(chosen)
    # a fixed random sample: the runs differ in length by branch and method, the first N are not typical
    base_rows = chosen.sample(args.limit, random_state=0) if 0 < args.limit < n_all else chosen
    if args.profile:
        profiler = cProfile.Profile()
        profiler.enable()
        audit.reevaluate_table_uncached(chosen.iloc[:20], root, truths, workers=1)
        profiler.disable()
        pstats.Stats(profiler).sort_stats("tottime").print_stats(15)
    started = time.perf_counter()
    old = audit.reevaluate_table_uncached(base_rows, root, truths, workers=args.workers)
    baseline_s = time.perf_counter() - started
    baseline_all_s = baseline_s * n_all / max(len(base_rows), 1)
    with tempfile.TemporaryDirectory() as cache:
        started = time.perf_counter()
        new = audit.reevaluate_table(table, root, truths, cache_root=cache, progress=False, workers=args.workers)
        cold_s = time.perf_counter() - started
        started = time.perf_counter()
        audit.reevaluate_table(table, root, truths, cache_root=cache, progress=False, workers=args.workers)
        warm_s = time.perf_counter() - started
    worst = _max_difference(old, new)
    load = os.getloadavg()
    print(f"runs re-evaluated: {len(new)} of {n_all}; cores: {os.cpu_count()}; workers: {args.workers}; "
          f"load average during the run: {load[0]:.1f} (1 min), {load[2]:.1f} (15 min)")
    print(f"largest difference between the two paths: {worst:.2e} m")
    print(f"baseline (uncached evo objects): {baseline_s:.1f} s on {len(base_rows)} runs"
          + (f" -> {baseline_all_s:.1f} s for all {n_all} (extrapolated)" if len(base_rows) < n_all else ""))
    print(f"new, cold cache: {cold_s:.1f} s   ratio {baseline_all_s / cold_s:.1f}x")
    print(f"new, warm cache: {warm_s:.2f} s   ratio {baseline_all_s / warm_s:.0f}x")


if __name__ == "__main__":
    main()
