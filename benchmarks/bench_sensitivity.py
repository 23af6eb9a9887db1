"""Benchmark: one more point of the audit's sensitivity grid (another association tolerance), cold, with and
without the results of the tolerance already evaluated.

Usage: ``.venv/bin/python benchmarks/bench_sensitivity.py [--workers 2] [--tolerances 0.01 0.05]``.

A grid point is the archive evaluated (time association, evo) and re-evaluated by frame index under one
convention. Its results are keyed by the poses each association pairs (``analysis.core.evaluate.association_key``,
``analysis.archive.reevaluation.association_key``) and the nulls without the tolerance where it cannot matter, so a
second tolerance recomputes only the runs whose pairs change. Both sides are measured in this run, each into its
own empty cache:

* baseline: the second tolerance alone (nothing evaluated before it: every run computed);
* reuse: the first tolerance, then the second (timed), which reads back what the first paired the same way.

The two second-tolerance tables are compared value by value before the times are printed, and the number of runs
whose association changed is reported.
"""
from __future__ import annotations

import argparse
import os
import tempfile
import time
from pathlib import Path

os.environ.setdefault("MPLBACKEND", "Agg")

import pandas as pd  # noqa: E402

from analysis.archive.archive_layout import locate_runs  # noqa: E402
from analysis.archive.archive_source import open_archive  # noqa: E402
from analysis.archive.audit import reevaluate_table  # noqa: E402
from analysis.archive.ground_truth import load_ground_truths  # noqa: E402
from analysis.archive.run_table import build_run_table  # noqa: E402
from analysis.core.convention import convention_from  # noqa: E402
from runners.config import resolve_inputs  # noqa: E402


def grid_point(root: Path, poses, truths, max_diff: float, workers: int) -> tuple[float, pd.DataFrame, pd.DataFrame]:
    """Seconds, run table and frame-index re-evaluation of one tolerance (into the current ``FOD_CACHE``)."""
    convention = convention_from(max_diff=max_diff)
    started = time.perf_counter()
    table = build_run_table(root, poses, workers=workers, progress=False, convention=convention)
    again = reevaluate_table(table, root, truths, workers=workers, progress=False, convention=convention)
    return time.perf_counter() - started, table, again


def in_cache(folder: str, run, *args):
    previous = os.environ.get("FOD_CACHE")
    os.environ["FOD_CACHE"] = folder
    try:
        return run(*args)
    finally:
        if previous is None:
            os.environ.pop("FOD_CACHE", None)
        else:
            os.environ["FOD_CACHE"] = previous


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--workers", type=int, default=2)
    parser.add_argument("--tolerances", type=float, nargs=2, default=(0.01, 0.05), metavar=("FIRST", "SECOND"))
    args = parser.parse_args()
    first, second = args.tolerances
    root, poses = open_archive(progress=False), resolve_inputs().kitti_poses
    truths = load_ground_truths(root, poses, locate_runs(root))
    with tempfile.TemporaryDirectory() as alone, tempfile.TemporaryDirectory() as reuse:
        base_s, base_table, base_again = in_cache(alone, grid_point, root, poses, truths, second, args.workers)
        first_s, first_table, _ = in_cache(reuse, grid_point, root, poses, truths, first, args.workers)
        reuse_s, table, again = in_cache(reuse, grid_point, root, poses, truths, second, args.workers)
    pd.testing.assert_frame_equal(table, base_table)
    pd.testing.assert_frame_equal(again, base_again)
    changed = int((first_table.set_index("run_id")["n_assoc"].reindex(table["run_id"]).values
                   != table["n_assoc"].values).sum())
    print(f"archive: {len(table)} runs; association count changed for {changed} runs between {first} s and {second} s")
    print(f"tolerance {first} s first (fills the cache): {first_s:.1f} s")
    print(f"tolerance {second} s, nothing evaluated before (baseline): {base_s:.1f} s")
    print(f"tolerance {second} s after {first} s (reuse): {reuse_s:.1f} s -> {base_s / reuse_s:.2f}x faster; "
          f"tables identical")


if __name__ == "__main__":
    main()
