"""Settings that would make ``sparse_vo`` faster, each against the 0.3.0 baseline in the same run: speed and accuracy.

Issue 25 asks for 3x the baseline's frames per CPU second at an APE median at most 10 % above the baseline's on every
sequence. ``bench_tracker_versions.py`` measures the shipped defaults; this script measures the trade-offs a reader
would try next (fewer features, fewer keyframes, fewer bundle-adjustment iterations, a smaller Lucas-Kanade window),
so that "it costs accuracy" is a number anyone can re-run rather than a sentence. A setting is only worth shipping if
it meets both bounds on every sequence, including the scenes the trackers were never tuned on: a feature budget
that holds on the tuned 640x480 scene can fail on another resolution.

Same machinery as ``bench_tracker_versions.py`` (the baseline's ``runners`` from git, ``tracker_probe.py`` per code
tree and setting, CPU seconds of the tracker alone, APE by evo, Sim(3)). The APE is over all seeds, once; the speed
is over the first ``TIMING_SEEDS`` seeds, the fastest of that first run and ``--timing-rounds`` more, each round
going through the settings in reverse order of the last: on a virtual machine whose throughput swings by tens of
percent within minutes, one run per setting measures the minute it ran in more than the setting.
"""
from __future__ import annotations

import argparse
import json
import os
import platform
import sys
import tempfile
from dataclasses import asdict
from pathlib import Path

import numpy as np
import pandas as pd

PROJECT_ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(PROJECT_ROOT))

import bench_tracker_versions as versions  # noqa: E402  (benchmarks/, the script's own folder)
from doc_tables import add_result_arguments, markdown_table, publish, write_doc_only  # noqa: E402

from runners.synthetic_scene import SceneConfig, write_sequence  # noqa: E402
from runners.trackers import TRACKERS_VERSION, TrackerName  # noqa: E402

TRACKER = TrackerName.SPARSE_VO.value
BASELINE = "0.3.0"
DEFAULTS = "defaults"
# label -> SparseVOConfig fields overridden (the defaults first: the shipped tracker, in this same run)
VARIANTS: dict[str, dict] = {
    DEFAULTS: {},
    "init_window 0 (brute-force initialisation, 0.6.0)": {"init_window": 0.0},
    "flow_max_points 0 (flow follows every point, 0.6.0)": {"flow_max_points": 0},
    "n_features 1000": {"n_features": 1000},
    "n_features 1500": {"n_features": 1500},
    "flow_keyframe_ratio 0.7": {"flow_keyframe_ratio": 0.7},
    "keyframe_max_interval 7": {"keyframe_max_interval": 7},
    "ba_max_iterations 5": {"ba_max_iterations": 5},
}
# a scene of neither the versions bench nor the tuning: another seed and resolution
EXTRA_SCENES = {"courtyard_800x600_s11 (untuned)": SceneConfig(width=800, height=600, n_frames=80, seed=11)}
TIMING_SEEDS = 3  # the seeds timed again in every round (their CPU seconds' median)
RESULT = PROJECT_ROOT / "benchmarks" / "results" / "sparse_vo_settings.json"
START_MARKER, END_MARKER = "<!-- sparse-vo-settings:start", "<!-- sparse-vo-settings:end -->"


def inputs(scratch: Path, sequences_dir: str | None) -> dict[str, Path]:
    """The versions bench's sequences (its noise gap left out: it checks failure states, not speed) and the extra
    untuned scene."""
    found = {n: p for n, p in versions.sequences(scratch, sequences_dir).items() if n != "noise_gap"}
    for name, config in EXTRA_SCENES.items():
        found[name] = write_sequence(scratch / "scenes" / name.split()[0], config, progress=False)
    return found


def summary(rows: list[versions.Row], speed: dict[tuple[str, str], float] | None = None) -> pd.DataFrame:
    """Per (setting, sequence): speed-up and APE change against the baseline of the same sequence and run.
    ``speed``: (code, sequence) -> frames per CPU second over the timing rounds (default: each row's own)."""
    table = pd.DataFrame([asdict(r) for r in rows])
    if speed is not None:
        table["fps_cpu"] = [speed[(c, s)] for c, s in zip(table["code"], table["sequence"])]
    base = table[table["code"] == BASELINE].set_index("sequence")
    out = table[table["code"] != BASELINE][["code", "sequence", "fps_cpu", "ape_median_m"]].copy()
    out = out.rename(columns={"code": "setting"})
    out["speedup"] = out["fps_cpu"] / out["sequence"].map(base["fps_cpu"])
    out["ape_change_pct"] = 100.0 * (out["ape_median_m"] / out["sequence"].map(base["ape_median_m"]) - 1.0)
    out["meets_both"] = ((out["speedup"] >= versions.SPEEDUP_GOAL)
                         & (out["ape_change_pct"] <= 100.0 * versions.APE_BOUND))
    return out.reset_index(drop=True)


def timed_fps(times: dict, seeds: list[int]) -> float:
    """Frames per CPU second: the median of the timing seeds' CPU seconds."""
    return times["n_frames"] / float(np.median([times["seeds"][str(s)] for s in seeds]))


def fastest_speeds(runs: list[tuple[str, Path, dict | None]], name: str, folder: Path, first: dict[str, dict],
                   timing_seeds: list[int], rounds: int, scratch: Path) -> dict[tuple[str, str], float]:
    """(code, sequence) -> the most frames per CPU second of the first run (its times.json, ``first``) and
    ``rounds`` more runs of the timing seeds, alternating the settings' order."""
    best = {(label, name): timed_fps(first[label], timing_seeds) for label, _, _ in runs}
    order = list(runs)
    for round_index in range(rounds):
        order.reverse()
        for label, root, config in order:
            out = versions.run_dir(scratch / f"timing_{round_index}", label, TRACKER, name)
            fps = timed_fps(versions.probe(root, TRACKER, folder, timing_seeds, out, config), timing_seeds)
            best[(label, name)] = max(best[(label, name)], fps)
    return best


def verdicts(table: pd.DataFrame) -> pd.DataFrame:
    """Per setting: the slowest sequence's speed-up, the worst APE change, and whether every sequence meets both."""
    grouped = table.groupby("setting", sort=False)
    return pd.DataFrame({"min_speedup": grouped["speedup"].min(), "max_ape_change_pct": grouped["ape_change_pct"].max(),
                         "worst_sequence": grouped.apply(lambda g: g.loc[g["ape_change_pct"].idxmax(), "sequence"],
                                                         include_groups=False),
                         "all_sequences_meet_both": grouped["meets_both"].all()}).reset_index()


def doc_block(result: dict) -> str:
    """Speed-up and APE change per setting (rows) and sequence (columns), then the per-setting verdict."""
    table = pd.DataFrame(result["summary"])
    cell = table.assign(cell=[f"{s:.2f}x, {a:+.0f} %" for s, a in zip(table["speedup"], table["ape_change_pct"])])
    wide = cell.pivot(index="setting", columns="sequence", values="cell").reindex(list(result["variants"]))
    wide = wide.reset_index()
    verdict = pd.DataFrame(result["verdicts"]).set_index("setting").reindex(list(result["variants"]))
    wide["both bounds everywhere"] = ["yes" if v else "no" for v in verdict["all_sequences_meet_both"]]
    return (f"{START_MARKER} (written by benchmarks/bench_sparse_vo_settings.py --doc from "
            f"benchmarks/results/sparse_vo_settings.json; do not edit) -->\n\n" + markdown_table(wide)
            + f"\n\nEach cell: frames per CPU second against `sparse_vo` {BASELINE} (commit "
            f"{result['baseline_commit'][:10]}) on the same sequence in the same run (seeds "
            f"{_seed_range(result['timing_seeds'])}, the fastest of {result['timing_rounds']} rounds), and the change of "
            f"the APE median (evo, Sim(3)) over seeds {_seed_range(result['seeds'])}. Goal: at least "
            f"{result['speedup_goal']:.0f}x with at most +{100 * result['ape_bound']:.0f} %. Trackers "
            f"{result['current_version']}; {result['cpu_count']} cores, {result['machine']}."
            "\n\n" + END_MARKER)


def _seed_range(seeds: list[int]) -> str:
    return f"{seeds[0]}..{seeds[-1]}" if len(seeds) > 1 else str(seeds[0])


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    versions.add_input_arguments(parser, default_seeds=10)
    parser.add_argument("--variants", nargs="+", default=list(VARIANTS), choices=list(VARIANTS), metavar="LABEL",
                        help="settings to measure (labels of VARIANTS; default all)")
    parser.add_argument("--timing-rounds", type=int, default=1,
                        help="runs of the timing seeds after the first, per setting (default 1)")
    add_result_arguments(parser, RESULT)
    args = parser.parse_args(argv)
    if write_doc_only(args, START_MARKER, END_MARKER, doc_block):
        return 0
    seeds = list(range(args.seeds))
    with tempfile.TemporaryDirectory(prefix="fod-sparse-vo-settings-") as tmp:
        scratch = Path(tmp)
        baseline_code = versions.extract_baseline(args.baseline, scratch / "baseline_code")
        rows, speed = [], {}
        timing_seeds = seeds[:TIMING_SEEDS]
        for name, folder in inputs(scratch, args.sequences).items():
            runs = [(BASELINE, baseline_code, None)] + [(v, PROJECT_ROOT, VARIANTS[v]) for v in args.variants]
            first = {}
            for label, root, config in runs:
                row = versions.measure(label, root, TRACKER, name, folder, seeds, scratch, config)
                rows.append(row)
                first[label] = json.loads((versions.run_dir(scratch, label, TRACKER, name) / "times.json").read_text())
                print(f"{name:32s} {label:52s} APE median {row.ape_median_m:.4f} m", flush=True)
            speed.update(fastest_speeds(runs, name, folder, first, timing_seeds, args.timing_rounds, scratch))
            for label, _, _ in runs:
                print(f"{name:32s} {label:52s} {speed[(label, name)]:7.1f} frames/CPU s (fastest round)", flush=True)
    table = summary(rows, speed)
    verdict = verdicts(table)
    print()
    print(verdict.to_string(index=False, float_format=lambda v: f"{v:.2f}"))
    result = {"tracker": TRACKER, "baseline_commit": args.baseline, "current_version": TRACKERS_VERSION,
              "seeds": seeds, "timing_seeds": seeds[:TIMING_SEEDS], "timing_rounds": 1 + args.timing_rounds,
              "speedup_goal": versions.SPEEDUP_GOAL, "ape_bound": versions.APE_BOUND,
              "machine": platform.platform(),
              "cpu_count": os.cpu_count(), "variants": {v: VARIANTS[v] for v in args.variants},
              "rows": [asdict(r) for r in rows], "summary": json.loads(table.to_json(orient="records")),
              "verdicts": json.loads(verdict.to_json(orient="records"))}
    publish(result, args.out, args.doc, START_MARKER, END_MARKER, doc_block)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
