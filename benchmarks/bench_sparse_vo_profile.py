"""Where ``sparse_vo``'s CPU time goes now, and how much of it the 3x goal still asks to remove, per sequence.

Issue 25's goal is 3x the 0.3.0 baseline's frames per CPU second. Where the versions bench prints a speed-up short of
it, the next question is what is left to make faster: a part that takes less of the run than the share still to be
removed cannot reach the goal alone, however fast it becomes (Amdahl). This script measures both in the same run:
the baseline (its ``runners`` from git) and the current tracker on the versions bench's sequences (its noise gap left
out), in alternating rounds (the fastest round of each kept: the VM's speed swings within minutes), the current one
with ``tracker_probe.py --components`` timing each part of ``tracker_probe.COMPONENTS`` (exclusively: a part called
inside another counts for the outer one).

    python benchmarks/bench_sparse_vo_profile.py --doc docs/trackers.md
"""
from __future__ import annotations

import argparse
import os
import platform
import sys
import tempfile
from pathlib import Path

import numpy as np
import pandas as pd

PROJECT_ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(PROJECT_ROOT))

import bench_tracker_versions as versions  # noqa: E402  (benchmarks/, the script's own folder)
from doc_tables import add_result_arguments, markdown_table, publish, write_doc_only  # noqa: E402
from tracker_parts import COMPONENTS  # noqa: E402

from runners.trackers import TRACKERS_VERSION, TrackerName  # noqa: E402

TRACKER = TrackerName.SPARSE_VO.value
PARTS = list(COMPONENTS[TRACKER])
REST = "rest"
RESULT = PROJECT_ROOT / "benchmarks" / "results" / "sparse_vo_profile.json"
START_MARKER, END_MARKER = "<!-- sparse-vo-profile:start", "<!-- sparse-vo-profile:end -->"


def shares(times: dict) -> dict[str, float]:
    """Each part's share of the run's CPU seconds (median over seeds), and the rest that no part took."""
    per_seed = [{part: times["components_cpu_s"][s].get(part, 0.0) / total for part in PARTS}
                for s, total in times["seeds"].items()]
    out = {part: float(np.median([seed[part] for seed in per_seed])) for part in PARTS}
    out[REST] = float(np.median([1.0 - sum(seed.values()) for seed in per_seed]))
    return out


def fps(times: dict) -> float:
    return times["n_frames"] / float(np.median(list(times["seeds"].values())))


def profile_row(sequence: str, fps_baseline: float, fps_current: float, part_shares: dict[str, float],
                goal: float = versions.SPEEDUP_GOAL) -> dict:
    """One sequence: the speed-up, the share of the current CPU time the goal still asks to remove
    (1 - speed-up / goal; 0 once met), each part's share, and the parts that alone take at least that much."""
    speedup = fps_current / fps_baseline
    to_remove = max(0.0, 1.0 - speedup / goal)
    enough = [p for p in PARTS if to_remove > 0 and part_shares[p] >= to_remove]
    return {"sequence": sequence, "fps_baseline": fps_baseline, "fps_current": fps_current, "speedup": speedup,
            "share_to_remove": to_remove, "shares": part_shares, "parts_enough_alone": enough}


def fastest_rounds(folder: Path, name: str, codes: dict[str, Path], seeds: list[int], rounds: int,
                   scratch: Path) -> tuple[dict[str, float], dict]:
    """code -> the most frames per CPU second over ``rounds`` alternating rounds, and the current code's times of
    its fastest round (whose part shares the table shows)."""
    best: dict[str, float] = {}
    best_times: dict = {}
    order = list(codes.items())
    for index in range(rounds):
        for code, root in order:
            out = versions.run_dir(scratch / f"round_{index}", code, TRACKER, name)
            times = _probe(root, folder, seeds, out, components=code == "current")
            if fps(times) > best.get(code, 0.0):
                best[code] = fps(times)
                if code == "current":
                    best_times = times
        order.reverse()
    return best, best_times


def _probe(root: Path, folder: Path, seeds: list[int], out: Path, components: bool) -> dict:
    extra = ["--components"] if components else []
    return versions.probe(root, TRACKER, folder, seeds, out, extra_args=extra)


def doc_block(result: dict) -> str:
    """One row per sequence: speed-up, the share still to remove for the goal, each part's share."""
    rows = []
    for r in result["rows"]:
        row = {"sequence": r["sequence"], "speed-up": f"{r['speedup']:.2f}x",
               "to remove for 3x": f"{100 * r['share_to_remove']:.0f} %"}
        row |= {part: f"{100 * r['shares'][part]:.0f} %" for part in PARTS + [REST]}
        row["enough alone"] = ", ".join(r["parts_enough_alone"]) or ("goal met" if r["share_to_remove"] == 0
                                                                       else "none")
        rows.append(row)
    return (f"{START_MARKER} (written by benchmarks/bench_sparse_vo_profile.py --doc from "
            f"benchmarks/results/sparse_vo_profile.json; do not edit) -->\n\n" + markdown_table(pd.DataFrame(rows))
            + f"\n\nShares of `sparse_vo` {result['current_version']}'s CPU time per part (median over seeds "
            f"{result['seeds']}, the fastest of {result['rounds']} alternating rounds against 0.3.0, commit "
            f"{result['baseline_commit'][:10]}); \"to remove for 3x\": the share of today's CPU time that would have "
            f"to go for {result['speedup_goal']:.0f}x the baseline's frames per CPU second; \"enough alone\": the "
            f"parts that take at least that share (making one of them free would reach the goal; none: no single "
            f"part can). {result['cpu_count']} cores, {result['machine']}.\n\n" + END_MARKER)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    versions.add_input_arguments(parser, default_seeds=3)
    parser.add_argument("--rounds", type=int, default=2, help="alternating rounds; the fastest kept (default 2)")
    add_result_arguments(parser, RESULT)
    args = parser.parse_args(argv)
    if write_doc_only(args, START_MARKER, END_MARKER, doc_block):
        return 0
    seeds = list(range(args.seeds))
    rows = []
    with tempfile.TemporaryDirectory(prefix="fod-sparse-vo-profile-") as tmp:
        scratch = Path(tmp)
        codes = {"baseline": versions.extract_baseline(args.baseline, scratch / "baseline_code"),
                 "current": PROJECT_ROOT}
        for name, folder in versions.sequences(scratch, args.sequences).items():
            if name == "noise_gap":
                continue
            best, times = fastest_rounds(folder, name, codes, seeds, args.rounds, scratch)
            row = profile_row(name, best["baseline"], best["current"], shares(times))
            rows.append(row)
            print(f"{name:32s} {row['speedup']:.2f}x, to remove for {versions.SPEEDUP_GOAL:.0f}x: "
                  f"{100 * row['share_to_remove']:.0f} %; "
                  + ", ".join(f"{p} {100 * s:.0f} %" for p, s in row["shares"].items()), flush=True)
    result = {"tracker": TRACKER, "baseline_commit": args.baseline, "current_version": TRACKERS_VERSION,
              "seeds": seeds, "rounds": args.rounds, "speedup_goal": versions.SPEEDUP_GOAL,
              "machine": platform.platform(), "cpu_count": os.cpu_count(), "parts": PARTS, "rows": rows}
    publish(result, args.out, args.doc, START_MARKER, END_MARKER, doc_block)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
