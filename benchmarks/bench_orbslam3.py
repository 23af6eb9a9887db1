"""Benchmark ORB-SLAM3 monocular (pyorbslam3) against sparse_vo and flow_vo on both shared heads, one run.

Per tracker and sequence: % of frames tracked, frames in the longest map (ORB-SLAM3 starts a new map after a
loss; maps are evaluated one by one, never aligned together), APE (cm and % of distance) of the longest map
for the per-frame and the keyframe trajectory, frames/s. ORB-SLAM3 is not deterministic: each variant runs
``--repeats`` times and the median and range are printed. Variants change one thing each: the vocabulary's
training frames (the same sequence — flattering —, the other shared sequence, procedural scenes) and the
ORB settings. The issue's goals are printed with whether they are met.
"""
from __future__ import annotations

import os

os.environ.setdefault("MPLBACKEND", "Agg")

import argparse  # noqa: E402
import json  # noqa: E402
import platform  # noqa: E402
import subprocess  # noqa: E402
import sys  # noqa: E402
import tempfile  # noqa: E402
import time  # noqa: E402
from pathlib import Path  # noqa: E402

import numpy as np  # noqa: E402
import pandas as pd  # noqa: E402

from analysis.live.live_records import ground_truth_of  # noqa: E402
from analysis.live.orbslam3_maps import run_map_summary  # noqa: E402
from runners.atomic_io import atomic_write_json  # noqa: E402
from runners.config import resolve_inputs  # noqa: E402
from runners.sequence_io import load_sequence  # noqa: E402
from runners.trackers.flow_vo import FlowVO, FlowVOConfig  # noqa: E402
from runners.trackers.orbslam3_vocabulary import built_vocabulary  # noqa: E402
from runners.trackers.sparse_vo import SparseVO, SparseVOConfig  # noqa: E402
from runners.trackers.tracker_cli import run_tracker  # noqa: E402
from runners.trackers.trajectory_writer import write_tracker_outputs  # noqa: E402

TUM, KITTI = "tum_fr1_xyz_head90", "kitti_07_head160"
OTHER = {TUM: "kitti", KITTI: "tum"}
SAME = {TUM: "tum", KITTI: "kitti"}
FEATURES = {TUM: 1000, KITTI: 1800}  # what the resolution rule gives (runners.trackers.orbslam3_settings)
# variant -> (vocabulary training set of a sequence, ORB-SLAM3 config overrides for a sequence); one change per row
VARIANTS: dict[str, tuple] = {
    "orbslam3[vocab=shared]": (lambda seq: "shared", lambda seq: {}),
    "orbslam3[vocab=same]": (lambda seq: SAME[seq], lambda seq: {}),
    "orbslam3[vocab=other]": (lambda seq: OTHER[seq], lambda seq: {}),
    "orbslam3[vocab=procedural]": (lambda seq: "procedural", lambda seq: {}),
    "orbslam3[vocab=shared;features x1.5]": (lambda seq: "shared",
                                             lambda seq: {"n_features": int(FEATURES[seq] * 1.5)}),
    "orbslam3[vocab=shared;FAST 12/5]": (lambda seq: "shared", lambda seq: {"ini_th_fast": 12, "min_th_fast": 5}),
}
GOALS = {TUM: "≥ 85 % of frames tracked and APE ≤ 1.5 cm", KITTI: "≥ 90 % of frames in one map and APE ≤ 1 % of distance"}


def goal_met(sequence: str, row: dict) -> bool:
    """The issue's goals on the medians of one variant."""
    if sequence == TUM:
        return row["tracked_pct"] >= 85.0 and row["ape_cm"] <= 1.5
    return row["longest_map_pct"] >= 90.0 and row["ape_pct"] <= 1.0


def run_orbslam3_once(sequence_dir: Path, vocabulary: Path, config: dict, out: Path) -> dict:
    command = [sys.executable, "-m", "runners.trackers.orbslam3", "--sequence", str(sequence_dir), "--out", str(out),
               "--vocabulary", str(vocabulary)]
    if config:
        command += ["--config", json.dumps(config)]
    done = subprocess.run(command, capture_output=True, text=True, timeout=900)
    if done.returncode != 0:
        raise RuntimeError(f"orbslam3 exited {done.returncode}: {done.stderr[-2000:]}")
    return json.loads((out / "tracker_info.json").read_text())


def orbslam3_row(label, name, sequence_dir, vocabulary, config, gt, repeat, work) -> dict:
    out = work / f"{label}_{name}_{repeat}".replace("[", "_").replace("]", "").replace(",", "_").replace(" ", "")
    info = run_orbslam3_once(sequence_dir, vocabulary.path, config, out)
    maps = run_map_summary(out, gt.data, info["n_frames"])
    return {"tracker": label, "sequence": name, "repeat": repeat, "n_frames": info["n_frames"],
            "tracked_pct": 100.0 * info["n_poses"] / info["n_frames"], "n_maps": maps["n_maps"],
            "longest_map_pct": 100.0 * maps["coverage"], "ape_cm": 100.0 * maps["ape_m_per_frame"],
            "ape_pct": maps["ape_pct_per_frame"], "kf_ape_cm": 100.0 * maps["ape_m_keyframes"],
            "kf_ape_pct": maps["ape_pct_keyframes"], "n_keyframes": maps["n_poses_keyframes"],
            "fps": info["frames_per_second"], "vocabulary": vocabulary.name, "vocabulary_sha256": vocabulary.sha256,
            "orb": info["orb"]}


def embedded_row(label, factory, config, sequence, gt, work) -> dict:
    started = time.perf_counter()
    records, info = run_tracker(factory, config, sequence, seed=0)
    elapsed = time.perf_counter() - started
    out = work / label
    write_tracker_outputs(out, records, info)
    from analysis.core.evaluate import evaluate_pair
    from runners.trajectory_io import read_tum_array, trajectory_from_array

    result = evaluate_pair(trajectory_from_array(gt.data), trajectory_from_array(read_tum_array(out / "trajectory.tum")))
    inside = gt.data[(gt.data[:, 0] >= result["t_first"]) & (gt.data[:, 0] <= result["t_last"]), 1:4]
    length = float(np.linalg.norm(np.diff(inside, axis=0), axis=1).sum())
    n = len(sequence)
    return {"tracker": label, "sequence": gt.sequence, "repeat": 0, "n_frames": n,
            "tracked_pct": 100.0 * info["n_poses"] / n, "n_maps": 1, "longest_map_pct": 100.0 * info["n_poses"] / n,
            "ape_cm": 100.0 * result["ape_rmse"], "ape_pct": 100.0 * result["ape_rmse"] / length,
            "kf_ape_cm": np.nan, "kf_ape_pct": np.nan, "n_keyframes": sum(r.is_keyframe for r in records),
            "fps": n / elapsed, "vocabulary": "", "vocabulary_sha256": "", "orb": {}}


def summarize(rows: pd.DataFrame) -> pd.DataFrame:
    metrics = ["tracked_pct", "longest_map_pct", "n_maps", "ape_cm", "ape_pct", "kf_ape_cm", "kf_ape_pct", "fps"]
    grouped = rows.groupby(["sequence", "tracker"], sort=False)
    table = grouped[metrics].median()
    for metric in ("longest_map_pct", "ape_cm"):
        table[f"{metric}_range"] = grouped[metric].agg(lambda s: f"{s.min():.1f}–{s.max():.1f}")
    table["repeats"] = grouped.size()
    table["one_map_repeats"] = grouped["longest_map_pct"].agg(lambda s: int((s >= 90.0).sum()))
    return table.reset_index()


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--sequences", default=None, help="folder holding the shared sequences")
    parser.add_argument("--repeats", type=int, default=3, help="ORB-SLAM3 repeats per variant (it is not deterministic)")
    parser.add_argument("--variants", default=",".join(VARIANTS), help="comma-separated ORB-SLAM3 variants")
    parser.add_argument("--json", default=None, help="also write all rows to this JSON file")
    args = parser.parse_args(argv)
    root = Path(args.sequences) if args.sequences else resolve_inputs().sequences
    if root is None or not (root / TUM).is_dir() or not (root / KITTI).is_dir():
        parser.error("needs the shared heads: pass --sequences or set FOD_SHARED / FOD_SEQUENCES")
    chosen = [v.strip() for v in args.variants.split(",") if v.strip()]
    unknown = sorted(set(chosen) - set(VARIANTS))
    if unknown:
        parser.error(f"unknown variant(s) {unknown}; known: {list(VARIANTS)}")
    rows, builds = [], {}
    with tempfile.TemporaryDirectory(prefix="bench_orbslam3_") as tmp:
        work = Path(tmp)
        for name in (TUM, KITTI):
            sequence = load_sequence(root / name)
            gt = ground_truth_of(name, root / name)
            rows.append(embedded_row("sparse_vo", SparseVO, SparseVOConfig(), sequence, gt, work / name))
            rows.append(embedded_row("flow_vo", FlowVO, FlowVOConfig(), sequence, gt, work / name))
            for label in chosen:
                training_of, config_of = VARIANTS[label]
                training, config = training_of(name), config_of(name)
                if training not in builds:
                    started = time.perf_counter()
                    builds[training] = built_vocabulary(training)
                    print(f"vocabulary {builds[training].name}: {builds[training].training['n_words']} words, "
                          f"{builds[training].training['n_frames']} training frames, ready in "
                          f"{time.perf_counter() - started:.0f} s (built in "
                          f"{builds[training].training['build_seconds']:.0f} s)", flush=True)
                for repeat in range(args.repeats):
                    rows.append(orbslam3_row(label, name, root / name, builds[training], config, gt, repeat, work))
                    r = rows[-1]
                    print(f"  {name} {label} #{repeat}: tracked {r['tracked_pct']:.0f} %, maps {r['n_maps']}, "
                          f"longest {r['longest_map_pct']:.0f} %, APE {r['ape_cm']:.2f} cm ({r['ape_pct']:.2f} %), "
                          f"{r['fps']:.1f} frames/s", flush=True)
    table = summarize(pd.DataFrame(rows))
    print(f"\nhost: {platform.node()}, cpu_count {os.cpu_count()}, load average {os.getloadavg()[0]:.1f}; "
          f"medians over repeats (ranges for longest map and APE)")
    with pd.option_context("display.width", 250, "display.max_columns", 30):
        print(table.to_string(index=False, float_format=lambda v: f"{v:.2f}"))
    print("\ngoals (issue 10), on the medians:")
    for name in (TUM, KITTI):
        for _, row in table[table["sequence"] == name].iterrows():
            if str(row["tracker"]).startswith("orbslam3"):
                print(f"  {name} {row['tracker']}: {GOALS[name]}: tracked {row['tracked_pct']:.1f} %, longest map "
                      f"{row['longest_map_pct']:.1f} %, APE {row['ape_cm']:.2f} cm = {row['ape_pct']:.2f} % -> "
                      f"{'met' if goal_met(name, row) else 'NOT met'}")
    print("\nframes/s against sparse_vo measured in this run (baseline):")
    for name in (TUM, KITTI):
        rows_of = table[table["sequence"] == name].set_index("tracker")
        base = rows_of.loc["sparse_vo", "fps"]
        for tracker, row in rows_of.iterrows():
            if str(tracker).startswith("orbslam3"):
                print(f"  {name} {tracker}: {row['fps']:.1f} frames/s = {row['fps'] / base:.2f}x sparse_vo ({base:.1f})")
    if args.json:
        atomic_write_json(args.json, {"rows": rows, "load_average_1min": os.getloadavg()[0]})
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
