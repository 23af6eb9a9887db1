"""Plane-sweep depth accuracy on TUM (vs Kinect depth, GT poses) against a constant-depth baseline, and its speed.

Usage: .venv/bin/python benchmarks/bench_depth.py [--step 10] [--shared ../shared]

Prints per-frame AbsRel / delta<1.25 / coverage of ``PlaneSweepDepth`` at the default quarter resolution, the same
for the oracle constant baseline (every pixel = the frame's true median depth), their ratio, and seconds per frame
at quarter and half resolution on TUM and KITTI (the baseline for the speed ratio is the half-resolution sweep).
"""
from __future__ import annotations

import argparse
import time
from pathlib import Path

import numpy as np
import pandas as pd
from tqdm import tqdm

from runners.config import shared_dir
from runners.corruptions.depth import DatasetDepth, PlaneSweepDepth, depth_errors
from runners.sequence_io import load_sequence

TUM_RANGE = dict(depth_min_m=0.3, depth_max_m=10.0)


def accuracy(sequence, frames: list[int]) -> pd.DataFrame:
    sweep, truth = PlaneSweepDepth(**TUM_RANGE), DatasetDepth()
    rows = []
    for index in tqdm(frames, desc="plane sweep vs TUM depth"):
        gt = truth.depth(sequence, index)
        started = time.perf_counter()
        estimate = sweep.depth(sequence, index)
        seconds = time.perf_counter() - started
        constant = np.full_like(gt, np.nanmedian(gt))
        rows.append({"frame": index, "method": "plane_sweep", "seconds": seconds, **depth_errors(estimate, gt)})
        rows.append({"frame": index, "method": "constant_median_oracle", "seconds": 0.0,
                     **depth_errors(np.where(np.isfinite(estimate), constant, np.nan), gt)})
    return pd.DataFrame(rows)


def speed(sequence, frames: list[int], **settings) -> dict[float, float]:
    result = {}
    for scale in (0.25, 0.5):
        sweep = PlaneSweepDepth(scale=scale, **settings)
        started = time.perf_counter()
        for index in frames:
            sweep.depth(sequence, index)
        result[scale] = (time.perf_counter() - started) / len(frames)
    return result


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--step", type=int, default=10, help="every n-th TUM frame is evaluated")
    parser.add_argument("--shared", type=Path, default=None, help="folder laid out like ../shared")
    args = parser.parse_args()
    shared = args.shared or shared_dir()
    if shared is None:
        raise SystemExit("needs ../shared (or --shared) with sequences/tum_fr1_xyz_head90 and kitti_07_head160")
    tum = load_sequence(shared / "sequences" / "tum_fr1_xyz_head90")
    kitti = load_sequence(shared / "sequences" / "kitti_07_head160")
    frames = list(range(args.step // 2, len(tum), args.step))
    table = accuracy(tum, frames)
    pd.set_option("display.width", 160)
    print(table.drop(columns=["pixels"]).round(3).to_string(index=False))
    summary = table.groupby("method")[["abs_rel", "rmse_m", "delta_1.25", "coverage"]].mean()
    print("\nmean over frames (errors on the plane sweep's valid pixels for both methods):")
    print(summary.round(3))
    ratio = summary.loc["plane_sweep", "abs_rel"] / summary.loc["constant_median_oracle", "abs_rel"]
    print(f"AbsRel ratio plane_sweep / constant-median oracle: {ratio:.3f}")
    for name, sequence, sample, settings in (("TUM", tum, frames[:3], TUM_RANGE), ("KITTI", kitti, [40, 80, 120], {})):
        timing = speed(sequence, sample, **settings)
        print(f"{name}: {timing[0.25]:.2f} s/frame at quarter resolution, {timing[0.5]:.2f} s/frame at half "
              f"(baseline); speed-up x{timing[0.5] / timing[0.25]:.2f}")


if __name__ == "__main__":
    main()
