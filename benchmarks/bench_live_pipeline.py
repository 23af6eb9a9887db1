"""Benchmark: the live pipeline's end-to-end throughput (corrupt -> track -> evaluate), new vs legacy, in one run.

Usage: ``.venv/bin/python benchmarks/bench_live_pipeline.py [--workers 2] [--repeats 1] [--orbslam3]``.
Both sides run the same plan (the procedural courtyard at 192x144, 60 frames, a handful of families of every
branch at severities 1/3/5, flow_vo + sparse_vo, seeds 0 and 1) from an empty study folder that holds only
the rendered base sequence (rendered once before timing: it is the pipeline's input, not its work):

* ``legacy``: ``launcher="fresh", pipeline="phased"``: a new interpreter per run, corruption, then tracking;
* ``warm``: ``launcher="warm", pipeline="phased"``: forks of warm workers, same phases;
* ``new``: ``launcher="warm", pipeline="streamed"``: warm, and tracking a variant as soon as it is generated.

Throughput is tracked frames (runs x frames given to each run, from the run records) per second of wall time
of ``analysis.live.live_results.run_and_evaluate``. The sides alternate (legacy, warm, new, legacy, ...), so on a
shared machine every side runs under the same load; the best of ``--repeats`` is kept. The script also
checks that all sides produced the same run statuses and trajectory bytes and prints the ratio, plus the CPU
seconds each side used (this process and all its descendants), which a shared machine's load hardly moves.
"""
from __future__ import annotations

import argparse
import os
import sys
import time
from pathlib import Path

os.environ.setdefault("MPLBACKEND", "Agg")
sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

# Only light imports at module level: forkserver workers re-import this file as __mp_main__.
FAMILIES = (("image_space", "gaussian_noise"), ("image_space", "motion_blur"), ("image_space", "contrast"),
            ("geometry_aware", "fog"), ("geometry_aware", "low_light"), ("compound", "rain+contrast"))
SIDES = {"legacy": {"launcher": "fresh", "pipeline": "phased"},
         "warm": {"launcher": "warm", "pipeline": "phased"},
         "new": {"launcher": "warm", "pipeline": "streamed"}}


def _plan(args, side: str):
    from runners.live_study import LivePlan

    trackers = tuple(args.trackers) + (("orbslam3",) if args.orbslam3 else ())
    return LivePlan(scene={"width": args.width, "height": args.height, "n_frames": args.frames, "seed": 0},
                    families=FAMILIES[:args.families], severities=tuple(args.severities), seeds=tuple(args.seeds),
                    trackers=trackers, workers=args.workers, timeout_s=300, **SIDES[side])


def _outcome(study_root: Path) -> dict[str, tuple]:
    """Per run id: (status, sha256 of the trajectory) read back from the run records."""
    from runners.atomic_io import sha256_file
    from runners.run_paths import iter_complete_runs
    from runners.run_record import TRAJECTORY_FILE, load_run_record

    out = {}
    for key, folder in iter_complete_runs(study_root / "runs" / "per_frame"):
        record = load_run_record(folder)
        trajectory = folder / TRAJECTORY_FILE
        out[key.run_id] = (record.status.value, sha256_file(trajectory) if trajectory.is_file() else None,
                           int((record.inputs or {}).get("n_frames") or 0))
    return out


def _tracking_loop_s(study_root: Path) -> tuple[float, float]:
    """(wall, CPU) seconds the trackers spent in their own frame loops, summed over runs (``tracker_info.json``):
    the work both sides share, which no launcher or pipeline removes. CPU is the floor: wall time also counts
    the time a loop waited for a core that another run held."""
    import json

    wall = cpu = 0.0
    for info in (study_root / "runs" / "per_frame").rglob("tracker_output/tracker_info.json"):
        data = json.loads(info.read_text(encoding="utf-8"))
        wall += float(data.get("wall_time_s") or 0.0)
        cpu += float(data.get("cpu_time_s", 0.0))  # never wall time in its place: the ceiling would be too low
    return wall, cpu


def _cpu_seconds() -> float:
    """CPU seconds used so far by this process and every finished descendant: its own children (the evaluation
    pool) and, through the forkserver's cumulative children times, the pool workers with the runs they reaped.
    Unlike wall time it hardly depends on what else the (shared) machine is doing."""
    import resource
    from multiprocessing import forkserver

    total = sum(getattr(resource.getrusage(who), field) for who in (resource.RUSAGE_SELF, resource.RUSAGE_CHILDREN)
                for field in ("ru_utime", "ru_stime"))
    pid = getattr(forkserver._forkserver, "_forkserver_pid", None)
    if pid:
        try:
            fields = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
            total += sum(int(v) for v in fields[11:15]) / os.sysconf("SC_CLK_TCK")  # utime stime cutime cstime
        except (OSError, IndexError, ValueError):
            pass
    return total


def _one(args, side: str, base: Path, root: Path) -> dict:
    import shutil

    from analysis.live.live_results import run_and_evaluate
    from runners.live_study import study_paths

    plan = _plan(args, side)
    paths = study_paths(plan, root)
    shutil.copytree(base, paths.sequence_root / plan.sequence)
    cpu, started = _cpu_seconds(), time.perf_counter()
    result = run_and_evaluate(plan, root, progress=False)
    wall = time.perf_counter() - started
    cpu = _cpu_seconds() - cpu
    outcome = _outcome(paths.root)
    frames = sum(n for _, _, n in outcome.values())
    loop_s, loop_cpu_s = _tracking_loop_s(paths.root)
    return {"side": side, "wall_s": wall, "cpu_s": cpu, "loop_s": loop_s, "loop_cpu_s": loop_cpu_s,
            "runs": len(outcome), "frames": frames, "fps": frames / wall,
            "timings": {k: round(v, 1) for k, v in result["timings"].items()}, "outcome": outcome,
            "table_rows": len(result["table"])}


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--workers", type=int, default=2)
    parser.add_argument("--repeats", type=int, default=1, help="alternating rounds; the best of each side is kept")
    parser.add_argument("--frames", type=int, default=60)
    parser.add_argument("--width", type=int, default=192)
    parser.add_argument("--height", type=int, default=144)
    parser.add_argument("--families", type=int, default=len(FAMILIES), help=f"first N of {len(FAMILIES)} families")
    parser.add_argument("--severities", type=int, nargs="+", default=[1, 3, 5])
    parser.add_argument("--seeds", type=int, nargs="+", default=[0, 1])
    parser.add_argument("--trackers", nargs="+", default=["flow_vo", "sparse_vo"])
    parser.add_argument("--orbslam3", action="store_true", help="add ORB-SLAM3 (needs pyorbslam3 and a vocabulary)")
    parser.add_argument("--sides", nargs="+", default=list(SIDES), choices=list(SIDES))
    parser.add_argument("--root", default=None, help="scratch folder (default: a temporary one, deleted)")
    args = parser.parse_args(argv)

    import tempfile

    from runners.live_study import prepare_base_sequence, study_paths

    with tempfile.TemporaryDirectory(prefix="bench-live-", dir=args.root) as scratch:
        scratch = Path(scratch)
        plan = _plan(args, "legacy")
        base = prepare_base_sequence(plan, study_paths(plan, scratch / "base"), progress=False)
        print(f"grid: {plan.study_id}, {len(plan.families)} families x severities {list(plan.severities)}, "
              f"trackers {list(plan.trackers)}, seeds {list(plan.seeds)}, workers {args.workers}, "
              f"cpus {os.cpu_count()}", flush=True)
        best: dict[str, dict] = {}
        for round_ in range(args.repeats):
            for side in args.sides:
                result = _one(args, side, base, scratch / f"{side}-{round_}")
                print(f"  round {round_} {side:>6}: {result['runs']} runs, {result['frames']} frames in "
                      f"{result['wall_s']:.1f} s = {result['fps']:.1f} frames/s, {result['cpu_s']:.0f} CPU s "
                      f"({1000 * result['cpu_s'] / result['frames']:.0f} CPU ms/frame; trackers' own frame loops "
                      f"{result['loop_s']:.0f} s wall, {result['loop_cpu_s']:.0f} s CPU)  {result['timings']}",
                      flush=True)
                if side not in best or result["fps"] > best[side]["fps"]:
                    best[side] = result
    outcomes = {side: result["outcome"] for side, result in best.items()}
    reference = next(iter(outcomes.values()))
    identical = all(outcome == reference for outcome in outcomes.values())
    print(f"same run ids, statuses and trajectory bytes on every side: {identical}")
    for side, result in best.items():
        print(f"{side:>6}: {result['fps']:.1f} tracked frames/s ({result['wall_s']:.1f} s wall, "
              f"{result['cpu_s']:.0f} CPU s)")
    if "legacy" in best:
        for side in best:
            if side != "legacy":
                print(f"ratio {side} / legacy: {best[side]['fps'] / best['legacy']['fps']:.2f}x throughput "
                      f"(wall), {best['legacy']['cpu_s'] / best[side]['cpu_s']:.2f}x less CPU")
    # The trackers' own CPU is shared work: even a pipeline with no other cost at all, every worker busy, needs
    # that CPU over the workers; this is the most any launcher or pipeline could give.
    cores = max(1, min(args.workers, os.cpu_count() or 1))
    loops_cpu = min(result["loop_cpu_s"] for result in best.values())
    if "legacy" in best and loops_cpu > 0:  # no run got as far as its frame loop: no ceiling to state
        print(f"ceiling: the trackers' own frame loops are {loops_cpu:.0f} CPU s, {loops_cpu / best['legacy']['cpu_s']:.0%} "
              f"of the legacy side's CPU; with nothing else to do the same runs need >= {loops_cpu / cores:.1f} s "
              f"wall on {cores} cores: at most {best['legacy']['wall_s'] * cores / loops_cpu:.2f}x the legacy "
              f"throughput without faster trackers")
    return 0 if identical else 1


if __name__ == "__main__":
    raise SystemExit(main())
