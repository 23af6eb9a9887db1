"""Benchmark: whole-archive evaluation (cold, warm cache) vs calling evo_ape/evo_rpe per run, measured in one run.

Usage: ``.venv/bin/python benchmarks/bench_evaluation.py [--workers 2] [--limit 8]``. The baseline is what a
user of evo's command line would do: one ``evo_ape`` and one ``evo_rpe`` process per run with the same
convention (``-as --t_max_diff 0.01``; RPE translation part, delta 1 frame). It is timed on ``--limit`` runs
and extrapolated to all evaluated runs; both are printed, with the ratios.
"""
from __future__ import annotations

import argparse
import os
import re
import subprocess
import sys
import tempfile
import time
from pathlib import Path

os.environ.setdefault("MPLBACKEND", "Agg")

import numpy as np

from analysis.archive.archive_layout import locate_runs
from analysis.archive.ground_truth import load_ground_truths, write_tum
from analysis.archive.run_table import build_run_table
from runners.config import resolve_inputs

EVO_BIN = Path(sys.executable).parent
RMSE = re.compile(r"^\s*rmse\s+([-+0-9.eE]+)\s*$", re.M)


def _cli_rmse(args: list[str], env: dict) -> float:
    out = subprocess.run(args, capture_output=True, text=True, env=env, check=True).stdout
    match = RMSE.search(out)
    if match is None:
        raise RuntimeError(f"no rmse in output of {' '.join(args)}:\n{out[-500:]}")
    return float(match.group(1))


def baseline(table, root: Path, kitti_poses: Path | None, limit: int) -> tuple[float, int, float]:
    """Seconds for evo_ape + evo_rpe on ``limit`` runs, how many, and the max |CLI - table| APE/RPE difference."""
    evaluated = table[table["metric_source"] == "recomputed"]
    picked = evaluated.iloc[np.linspace(0, len(evaluated) - 1, min(limit, len(evaluated))).astype(int)]
    truths = load_ground_truths(root, kitti_poses, locate_runs(root))
    env = {**os.environ, "MPLBACKEND": "Agg"}
    worst = 0.0
    with tempfile.TemporaryDirectory() as tmp:
        gt_files = {}
        for seq in picked["sequence"].unique():  # evo's reader cannot skip 00000_gt.tum's header line
            gt_files[seq] = Path(tmp) / f"gt_{seq}.tum"
            gt_files[seq].write_bytes(write_tum(truths[seq].data))
        start = time.perf_counter()
        for row in picked.itertuples():
            gt, est = str(gt_files[row.sequence]), str(root / row.est_path)
            ape = _cli_rmse([str(EVO_BIN / "evo_ape"), "tum", gt, est, "-as", "--t_max_diff", "0.01"], env)
            rpe = _cli_rmse([str(EVO_BIN / "evo_rpe"), "tum", gt, est, "-as", "--t_max_diff", "0.01",
                             "--delta", "1", "--delta_unit", "f", "--pose_relation", "trans_part"], env)
            worst = max(worst, abs(ape - row.ape_rmse), abs(rpe - row.rpe_rmse))
        elapsed = time.perf_counter() - start
    return elapsed, len(picked), worst


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--archive", help="archive tarball or extracted tree (default: configured location)")
    parser.add_argument("--kitti-poses", help="KITTI odometry pose folder (default: configured location)")
    parser.add_argument("--workers", type=int, default=None, help="process-pool size (default: all CPUs)")
    parser.add_argument("--limit", type=int, default=8, help="runs timed for the evo command-line baseline")
    args = parser.parse_args(argv)

    from analysis.archive.archive_source import open_archive
    locations = resolve_inputs(archive=args.archive, kitti_poses=args.kitti_poses)
    root = open_archive(locations.archive, download=False, progress=False)
    with tempfile.TemporaryDirectory() as cache:
        os.environ["FOD_CACHE"] = cache  # cold means cold: no records from earlier builds
        cpu0 = os.times()
        start = time.perf_counter()
        table = build_run_table(root, locations.kitti_poses, workers=args.workers, progress=False)
        cold = time.perf_counter() - start
        cpu1 = os.times()
        start = time.perf_counter()
        build_run_table(root, locations.kitti_poses, workers=args.workers, progress=False)
        warm = time.perf_counter() - start
    n_eval = int((table["metric_source"] == "recomputed").sum())
    cpu_s = (cpu1.user + cpu1.system + cpu1.children_user + cpu1.children_system
             - cpu0.user - cpu0.system - cpu0.children_user - cpu0.children_system)
    base_s, base_n, worst = baseline(table, root, locations.kitti_poses, args.limit)
    base_all = base_s / base_n * n_eval
    load = os.getloadavg()
    print(f"machine: {os.cpu_count()} CPUs, load average {load[0]:.1f} / {load[1]:.1f} / {load[2]:.1f}")
    print(f"run table: {len(table)} rows, {n_eval} runs evaluated with evo, workers={args.workers or os.cpu_count()}")
    print(f"cold build (empty cache): {cold:8.2f} s wall, {cpu_s:.1f} s CPU (all processes)")
    print(f"warm build (cached)     : {warm:8.2f} s wall")
    print(f"baseline evo_ape+evo_rpe: {base_s:8.2f} s for {base_n} runs (measured), "
          f"{base_all:8.1f} s for {n_eval} runs (extrapolated, {base_s / base_n:.2f} s/run)")
    print(f"CLI vs table max |APE/RPE difference| on the baseline runs: {worst:.3g} m")
    print(f"ratio baseline / cold: {base_all / cold:6.1f}x   baseline / warm: {base_all / warm:6.1f}x")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
