"""Benchmark the embedded trackers on the shared sequences: APE (m, % of distance), frames/s on one core."""
from __future__ import annotations

import os

for _var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS", "NUMEXPR_NUM_THREADS"):
    os.environ[_var] = "1"
os.environ.setdefault("MPLBACKEND", "Agg")

import argparse  # noqa: E402
import dataclasses  # noqa: E402
import platform  # noqa: E402
import time  # noqa: E402
from pathlib import Path  # noqa: E402

import cv2  # noqa: E402
from evo.core import sync  # noqa: E402

from analysis.core.evaluate import evaluate_pair  # noqa: E402
from runners.atomic_io import atomic_write_json  # noqa: E402
from runners.config import resolve_inputs  # noqa: E402
from runners.sequence_io import load_sequence  # noqa: E402
from runners.trackers.bundle_adjustment import BundleSolver  # noqa: E402
from runners.trackers.flow_vo import FlowVO, FlowVOConfig  # noqa: E402
from runners.trackers.sparse_vo import SparseVO, SparseVOConfig  # noqa: E402
from runners.trackers.tracker_cli import run_tracker  # noqa: E402
from runners.trackers.trajectory_writer import records_to_trajectory, state_counts  # noqa: E402

SEQUENCES = ("kitti_07_head160", "tum_fr1_xyz_head90")
DESCRIPTION = """Every number is measured in this run. The baseline is the sparse VO with its bundle adjustment
solved by scipy.optimize.least_squares (trf + lsmr) instead of the Schur-complement LM; the ratio is printed.
Frames/s counts everything per frame (PNG decode included); CPU frames/s uses the process CPU time, which is
what one core delivers when the machine is shared. OMP/OpenBLAS/MKL threads and cv2 threads are set to 1."""
SPARSE_FPS_GOAL = 15.0
SPARSE_APE_GOAL_PCT = 2.0


def evaluate(records, sequence) -> dict[str, float]:
    """analysis.core.evaluate.evaluate_pair (evo: max_diff 0.01 s, Sim(3), APE translation RMSE) and the length of
    the associated ground-truth path (the distance travelled over the tracked frames)."""
    nan = float("nan")
    if sum(r.pose_wc is not None for r in records) < 3:
        return {"ape_m": nan, "distance_m": nan, "ape_pct": nan, "n_matched": 0}
    estimate = records_to_trajectory(records)
    groundtruth = sequence.groundtruth()
    result = evaluate_pair(groundtruth, estimate, max_diff=0.01)
    gt, _ = sync.associate_trajectories(groundtruth, estimate, max_diff=0.01)
    rmse = float(result["ape_rmse"])
    return {"ape_m": rmse, "distance_m": float(gt.path_length), "ape_pct": 100.0 * rmse / gt.path_length,
            "n_matched": int(result["n_assoc"])}


def measure(label: str, factory, config, sequence, seed: int = 0) -> dict:
    wall0, cpu0 = time.perf_counter(), time.process_time()
    records, info = run_tracker(factory, config, sequence, seed=seed)
    wall, cpu = time.perf_counter() - wall0, time.process_time() - cpu0
    row = {"tracker": label, "sequence": sequence.name, "n_frames": len(sequence),
           "n_poses": info["n_poses"], "states": state_counts(records),
           "fps_wall": len(sequence) / wall, "fps_cpu": len(sequence) / cpu,
           "n_keyframes": sum(r.is_keyframe for r in records)}
    row.update(evaluate(records, sequence))
    return row


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__, epilog=DESCRIPTION)
    parser.add_argument("--sequences", default=None, help="folder holding the shared sequences")
    parser.add_argument("--max-frames", type=int, default=None, help="use only the first N frames")
    parser.add_argument("--no-baseline", action="store_true", help="skip the scipy least_squares baseline")
    parser.add_argument("--json", default=None, help="also write the rows to this JSON file")
    parser.add_argument("--seeds", type=int, nargs="+", default=None,
                        help="instead: APE of each tracker under these seeds (seeded RANSAC) against the unseeded "
                             "baseline (OpenCV's fixed draws, seeded_ransac=false), measured in this run")
    args = parser.parse_args(argv)
    cv2.setNumThreads(1)
    root = Path(args.sequences) if args.sequences else resolve_inputs().sequences
    if root is None or not root.is_dir():
        parser.error("no sequences folder: pass --sequences or set FOD_SHARED / FOD_SEQUENCES")
    if args.seeds:
        return seed_comparison(root, args.seeds, args.max_frames)
    rows = []
    for name in SEQUENCES:
        sequence = load_sequence(root / name)
        if args.max_frames:
            sequence = sequence.head(args.max_frames)
        rows.append(measure("sparse_vo", SparseVO, SparseVOConfig(), sequence))
        if not args.no_baseline:
            baseline = dataclasses.replace(SparseVOConfig(), ba_solver=BundleSolver.SCIPY_TRF.value)
            rows.append(measure("sparse_vo[ba=scipy_trf]", SparseVO, baseline, sequence))
        rows.append(measure("flow_vo", FlowVO, FlowVOConfig(), sequence))
    print(f"host: {platform.node()} {platform.processor() or platform.machine()}, cpu_count {os.cpu_count()}, "
          f"load average {os.getloadavg()[0]:.1f} (shared machine: wall-clock frames/s vary; see CPU frames/s)")
    header = f"{'tracker':<24}{'sequence':<22}{'poses':>9}{'APE m':>9}{'APE %':>8}{'dist m':>8}" \
             f"{'fps':>7}{'cpu fps':>9}  states"
    print(header)
    for r in rows:
        print(f"{r['tracker']:<24}{r['sequence']:<22}{r['n_poses']:>4}/{r['n_frames']:<4}{r['ape_m']:>9.3f}"
              f"{r['ape_pct']:>8.2f}{r['distance_m']:>8.1f}{r['fps_wall']:>7.1f}{r['fps_cpu']:>9.1f}  {r['states']}")
    for name in SEQUENCES:
        by = {r["tracker"]: r for r in rows if r["sequence"].startswith(name.split("_head")[0])}
        fast, slow = by.get("sparse_vo"), by.get("sparse_vo[ba=scipy_trf]")
        if fast and slow:
            print(f"{name}: sparse_vo Schur-LM BA vs scipy least_squares BA: {fast['fps_cpu'] / slow['fps_cpu']:.2f}x "
                  f"CPU frames/s ({fast['fps_cpu']:.1f} vs {slow['fps_cpu']:.1f}), "
                  f"APE {fast['ape_pct']:.2f} % vs {slow['ape_pct']:.2f} %")
    kitti = next((r for r in rows if r["tracker"] == "sparse_vo" and r["sequence"].startswith("kitti")), None)
    if kitti:
        print(f"goals (KITTI 07 head, sparse_vo): APE {kitti['ape_pct']:.2f} % (goal < {SPARSE_APE_GOAL_PCT} %): "
              f"{'met' if kitti['ape_pct'] < SPARSE_APE_GOAL_PCT else 'NOT met'}; CPU frames/s {kitti['fps_cpu']:.1f}, "
              f"wall {kitti['fps_wall']:.1f} (goal >= {SPARSE_FPS_GOAL}): "
              f"{'met' if kitti['fps_cpu'] >= SPARSE_FPS_GOAL else 'NOT met'} on CPU time")
    if args.json:
        atomic_write_json(args.json, {"rows": rows, "cv2_threads": cv2.getNumThreads(),
                                      "load_average_1min": os.getloadavg()[0]})
    return 0


CORRUPTED = (("gaussian_noise", 1), ("gaussian_noise", 5), ("motion_blur", 3), ("contrast", 1))


def _courtyard(folder: Path) -> list:
    """The live study's default scene (runners.synthetic_scene, 192x144, 60 frames) rendered into ``folder``, and
    a few of its image-space variants (``CORRUPTED``: what the live grid's runs mostly track)."""
    from runners.corruptions.generate import VariantSpec, generate_variants
    from runners.synthetic_scene import SceneConfig, write_sequence

    clean = write_sequence(folder / "clean", SceneConfig(width=192, height=144, n_frames=60, seed=0), progress=False)
    specs = [VariantSpec(family, severity, folder / f"{family}_{severity}", "image_space")
             for family, severity in CORRUPTED]
    generate_variants(clean, specs, progress=False)
    return [load_sequence(clean)] + [load_sequence(spec.out_dir) for spec in specs]


def seed_comparison(root: Path, seeds: list[int], max_frames: int | None) -> int:
    """APE % of distance with seeded RANSAC (one run per seed) vs the unseeded baseline, per tracker and sequence."""
    import numpy as np

    print(f"{'tracker':<12}{'sequence':<22}{'baseline APE %':>15}{'seeded median':>15}{'min':>8}{'max':>8}"
          f"{'ratio':>8}  distinct trajectories")
    for name in SEQUENCES:
        sequence = load_sequence(root / name)
        sequence = sequence.head(max_frames) if max_frames else sequence
        for label, factory, config_cls in (("sparse_vo", SparseVO, SparseVOConfig), ("flow_vo", FlowVO, FlowVOConfig)):
            base = measure(label, factory, dataclasses.replace(config_cls(), seeded_ransac=False), sequence)
            runs = [measure(label, factory, config_cls(), sequence, seed) for seed in seeds]
            apes = np.array([r["ape_pct"] for r in runs])
            distinct = len({round(r["ape_m"], 12) for r in runs})
            print(f"{label:<12}{name:<22}{base['ape_pct']:>15.2f}{np.median(apes):>15.2f}{apes.min():>8.2f}"
                  f"{apes.max():>8.2f}{np.median(apes) / base['ape_pct']:>8.2f}  {distinct} of {len(runs)}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
