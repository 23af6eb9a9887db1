"""The embedded trackers of this checkout against a baseline version from git, measured in the same run.

Issue 25 allowed the trackers to change, versioned and re-validated: each must be at least ``SPEEDUP_GOAL`` times
faster per CPU second with an APE median over the seeds at most ``APE_BOUND`` above the baseline's on every
sequence, and keep its explicit-failure behaviour on the noise gap. This script is the evidence. It extracts the
baseline's ``runners`` package (``git archive BASELINE_COMMIT runners``), then runs ``benchmarks/tracker_probe.py``
once with each code tree first on ``PYTHONPATH``, on the same sequences and seeds, alternating baseline and current
per sequence so both see the same machine load. Every APE is computed here, with the current evaluation
(``analysis.core.evaluate.evaluate_pair``: evo, 0.01 s association, Sim(3), translation RMSE), for both versions.

Sequences: the shared KITTI 07 and TUM fr1_xyz heads (where present), the live study's procedural courtyard
(192x144, 60 frames, scene seed 0) the trackers were tuned on, and one they were not tuned on (640x480, 80 frames,
scene seed 7); the failure behaviour on the courtyard with noise frames in the middle
(``runners.trackers.failure_inputs``).
"""
from __future__ import annotations

import argparse
import json
import os
import platform
import subprocess
import sys
import tempfile
from dataclasses import asdict, dataclass
from pathlib import Path

import numpy as np
import pandas as pd

PROJECT_ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(PROJECT_ROOT))

from doc_tables import add_result_arguments, markdown_table, publish, write_doc_only  # noqa: E402  (benchmarks/, the script's own folder)

from analysis.core.evaluate import evaluate_pair  # noqa: E402
from runners.config import resolve_inputs  # noqa: E402
from runners.errors import ProjectError  # noqa: E402
from runners.sequence_io import load_sequence  # noqa: E402
from runners.synthetic_scene import SceneConfig, write_sequence  # noqa: E402
from runners.trackers import TRACKERS_VERSION, TrackerName, TrackingState  # noqa: E402
from runners.trackers.failure_inputs import write_sequence_with_failure_tail  # noqa: E402
from runners.trajectory_io import TrajectoryFormatError, read_tum_trajectory  # noqa: E402

BASELINE_COMMIT = "bcf7db95838e0b28eb3bff67d6ce2e5ce7629ee8"  # runners.trackers 0.3.0, before issue 25
SPEEDUP_GOAL = 3.0
APE_BOUND = 0.10  # the new APE median may exceed the baseline's by at most 10 %
SHARED = ("kitti_07_head160", "tum_fr1_xyz_head90")
SCENES = {"courtyard_192x144_s0": SceneConfig(width=192, height=144, n_frames=60, seed=0),
          "courtyard_640x480_s7 (untuned)": SceneConfig(width=640, height=480, n_frames=80, seed=7)}
NOISE_GAP = dict(n_real=20, n_failure=10, n_resume=20)
# the explicit-failure behaviour each tracker must keep on the noise gap: states that must appear
FAILURE_STATES = {TrackerName.SPARSE_VO.value: (TrackingState.LOST.value, TrackingState.RELOC.value),
                  TrackerName.FLOW_VO.value: (TrackingState.MOTION_MODEL.value,)}
ROUND_COLUMNS = ("speedup_round_min", "speedup_round_median", "speedup_round_max")
RESULT = PROJECT_ROOT / "benchmarks" / "results" / "tracker_versions.json"
START_MARKER, END_MARKER = "<!-- tracker-versions:start", "<!-- tracker-versions:end -->"
DOC_COLUMNS = {"tracker": "tracker", "sequence": "sequence", "fps_baseline": "0.3.0 frames/CPU s",
               "fps_current": "now frames/CPU s", "speedup": "speed-up", "rounds": "per round", "ape_baseline_m": "0.3.0 APE median m",
               "ape_current_m": "now APE median m", "ape_change_pct": "APE change %", "states_current": "states now"}


class BaselineError(ProjectError, RuntimeError):
    """The baseline trackers cannot be extracted (not a git checkout, or the commit is missing)."""


class MergeError(ProjectError, ValueError):
    """An earlier result given to ``--merge`` measured other code, seeds or baseline."""


@dataclass
class Row:
    tracker: str
    sequence: str
    code: str            # baseline | current
    version: str
    n_frames: int
    fps_cpu: float       # frames per CPU second of the tracker (median over seeds; frames decoded beforehand)
    fps_cpu_with_decode: float
    ape_median_m: float  # over the seeds; NaN seeds (fewer than 3 poses) are left out and counted
    apes_m: list         # each seed's APE (NaN: no estimate), the spread the seed causes
    n_seeds: int
    n_without_estimate: int
    states: str          # union of the states seen (the noise gap's failure check)
    extract_share: float = float("nan")  # median over seeds of the feature extractor's share of the CPU time


def extract_baseline(commit: str, into: Path) -> Path:
    """``runners`` of ``commit`` under ``into`` (the only package the trackers import)."""
    archive = subprocess.run(["git", "-C", str(PROJECT_ROOT), "archive", commit, "runners"], capture_output=True)
    if archive.returncode != 0:
        raise BaselineError(f"git archive {commit} runners in {PROJECT_ROOT} failed: "
                            f"{archive.stderr.decode(errors='replace').strip()} (the benchmark needs a git clone "
                            f"with the project's history)")
    into.mkdir(parents=True, exist_ok=True)
    subprocess.run(["tar", "-x", "-C", str(into)], input=archive.stdout, check=True)
    return into


def probe(code_root: Path, tracker: str, sequence: Path, seeds: list[int], out: Path,
          config: dict | None = None, extra_args: tuple[str, ...] | list[str] = ()) -> dict:
    """Run the probe with ``code_root``'s runners (``config``: fields of the tracker's config to override;
    ``extra_args``: more probe options, e.g. ``--components``); its times.json."""
    env = dict(os.environ, PYTHONPATH=str(code_root), MPLBACKEND="Agg")
    command = [sys.executable, str(PROJECT_ROOT / "benchmarks" / "tracker_probe.py"), "--tracker", tracker,
               "--sequence", str(sequence), "--out", str(out), "--seeds", *map(str, seeds)]
    if config:
        command += ["--config", json.dumps(config)]
    command += list(extra_args)
    subprocess.run(command, env=env, check=True, cwd=str(code_root))
    return json.loads((out / "times.json").read_text(encoding="utf-8"))


def ape(sequence, run_dir: Path) -> float:
    try:
        trajectory = read_tum_trajectory(run_dir / "trajectory.tum", min_poses=3)
    except TrajectoryFormatError:  # no (or too few) poses: the run has no estimate, left out of the median
        return float("nan")
    return float(evaluate_pair(sequence.groundtruth(), trajectory, max_diff=0.01)["ape_rmse"])


def states_seen(run_dirs: list[Path]) -> str:
    seen: set[str] = set()
    for run_dir in run_dirs:
        seen |= set(pd.read_csv(run_dir / "tracking_state.csv")["state"].astype(str))
    return "+".join(sorted(seen))


def run_dir(scratch: Path, code: str, tracker: str, name: str) -> Path:
    """Where ``measure`` writes one (code, tracker, sequence): its seeds' outputs and times.json."""
    return scratch / "".join(ch if ch.isalnum() else "_" for ch in code) / tracker / name.replace(" ", "_")


def measure(code: str, root: Path, tracker: str, name: str, folder: Path, seeds: list[int], scratch: Path,
            config: dict | None = None) -> Row:
    """One (code, tracker, sequence) over the seeds; ``code`` labels the row (and names its scratch folder)."""
    out = run_dir(scratch, code, tracker, name)
    times = probe(root, tracker, folder, seeds, out, config)
    sequence = load_sequence(folder)
    runs = [out / f"seed={s}" for s in seeds]
    apes = np.array([ape(sequence, r) for r in runs])
    cpu = float(np.median(list(times["seeds"].values())))
    n = times["n_frames"]
    extract = times.get("extract_cpu_s", {})
    share = float(np.median([extract[s] / times["seeds"][s] for s in extract])) if extract else float("nan")
    return Row(tracker, name, code, times["version"], n, n / cpu, n / (cpu + times["decode_cpu_s"]),
               float(np.nanmedian(apes)) if np.isfinite(apes).any() else float("nan"), apes.tolist(), len(seeds),
               int(np.isnan(apes).sum()), states_seen(runs), share)


def add_input_arguments(parser: argparse.ArgumentParser, default_seeds: int) -> None:
    """The options every bench against the baseline trackers takes: which baseline, how many seeds, which inputs."""
    parser.add_argument("--baseline", default=BASELINE_COMMIT, help="git commit of the baseline trackers")
    parser.add_argument("--seeds", type=int, default=default_seeds,
                        help=f"seeds 0..N-1 per sequence (default {default_seeds})")
    parser.add_argument("--sequences", default=None, help="folder holding the shared sequences")


def sequences(scratch: Path, sequences_dir: str | None) -> dict[str, Path]:
    root = resolve_inputs(sequences=sequences_dir).sequences
    found = {n: root / n for n in SHARED if root is not None and (root / n).is_dir()}
    for name, config in SCENES.items():
        found[name] = write_sequence(scratch / "scenes" / name.split()[0], config, progress=False)
    found["noise_gap"] = write_sequence_with_failure_tail(found["courtyard_192x144_s0"], scratch / "noise_gap",
                                                          **NOISE_GAP)
    return found


def summary(rows: list[Row]) -> pd.DataFrame:
    table = pd.DataFrame([asdict(r) for r in rows])
    wide = table.pivot_table(index=["tracker", "sequence"], columns="code",
                             values=["fps_cpu", "fps_cpu_with_decode", "ape_median_m"], aggfunc="first")
    out = pd.DataFrame({"fps_baseline": wide["fps_cpu"]["baseline"], "fps_current": wide["fps_cpu"]["current"]})
    out["speedup"] = out["fps_current"] / out["fps_baseline"]
    out["speedup_with_decode"] = wide["fps_cpu_with_decode"]["current"] / wide["fps_cpu_with_decode"]["baseline"]
    out["ape_baseline_m"] = wide["ape_median_m"]["baseline"]
    out["ape_current_m"] = wide["ape_median_m"]["current"]
    out["ape_change_pct"] = 100.0 * (out["ape_current_m"] / out["ape_baseline_m"] - 1.0)
    out["ape_within_bound"] = out["ape_change_pct"] <= 100.0 * APE_BOUND
    states = table.pivot_table(index=["tracker", "sequence"], columns="code", values="states", aggfunc="first")
    out["states_baseline"], out["states_current"] = states["baseline"], states["current"]
    share = table[table["code"] == "current"].set_index(["tracker", "sequence"])["extract_share"]
    out["extract_share_current"] = share.reindex(out.index)
    return out.reset_index()


def with_round_spread(table: pd.DataFrame, rows: list[Row]) -> pd.DataFrame:
    """``table`` with the speed-up of each round (current over the baseline measured just before it) as its least,
    median and greatest: the swing of the machine around the fastest-of-rounds speed-up. Rounds pair in the order
    they were measured (merged results' rows in theirs)."""
    measured: dict[tuple[str, str, str], list[float]] = {}
    for row in rows:
        measured.setdefault((row.tracker, row.sequence, row.code), []).append(row.fps_cpu)
    spread = {}
    for tracker, sequence in zip(table["tracker"], table["sequence"]):
        pairs = zip(measured.get((tracker, sequence, "baseline"), []), measured.get((tracker, sequence, "current"), []))
        ratios = [current / baseline for baseline, current in pairs]
        spread[tracker, sequence] = ((min(ratios), float(np.median(ratios)), max(ratios)) if ratios
                                     else (np.nan, np.nan, np.nan))
    keys = list(zip(table["tracker"], table["sequence"]))
    out = table.copy()
    for i, column in enumerate(ROUND_COLUMNS):
        out[column] = [spread[k][i] for k in keys]
    return out


def fastest(rows: list[Row]) -> list[Row]:
    """One row per (tracker, sequence, code): the round with the most frames per CPU second."""
    best: dict[tuple[str, str, str], Row] = {}
    for row in rows:
        key = (row.tracker, row.sequence, row.code)
        if key not in best or row.fps_cpu > best[key].fps_cpu:
            best[key] = row
    return list(best.values())


def merged_rows(results: list[dict], baseline: str, seeds: list[int], trackers: list[str]) -> list[Row]:
    """The rows of earlier results, refused unless they measured the same code (trackers version, baseline commit,
    seeds): rounds of other code are not rounds of this measurement."""
    rows = []
    for result in results:
        same = (result["current_version"], result["baseline_commit"], result["seeds"]) == (TRACKERS_VERSION, baseline,
                                                                                             seeds)
        if not same:
            raise MergeError(f"cannot merge a result of trackers {result['current_version']}, baseline "
                             f"{result['baseline_commit'][:10]}, seeds {result['seeds']} into a run of "
                             f"{TRACKERS_VERSION}, {baseline[:10]}, {seeds}")
        rows += [Row(**r) for r in result["rows"] if r["tracker"] in trackers]
    return rows


def failure_kept(table: pd.DataFrame) -> dict[str, bool]:
    gap = table[table["sequence"] == "noise_gap"]
    return {t: all(s in str(states).split("+") for s in FAILURE_STATES[t])
            for t, states in zip(gap["tracker"], gap["states_current"])}


def doc_block(result: dict) -> str:
    """The result's summary as the docs' table, with where it came from."""
    table = pd.DataFrame(result["summary"])
    low, high = (table[c] if c in table else pd.Series(np.nan, index=table.index) for c in ROUND_COLUMNS[::2])
    table["rounds"] = [f"{lo:.2f}x to {hi:.2f}x" if np.isfinite(lo) else "" for lo, hi in zip(low, high)]
    table = table[list(DOC_COLUMNS)].rename(columns=DOC_COLUMNS)
    return (f"{START_MARKER} (written by benchmarks/bench_tracker_versions.py --doc from "
            f"benchmarks/results/tracker_versions.json; do not edit) -->\n\n" + markdown_table(table, decimals=3)
            + f"\n\nBaseline: commit {result['baseline_commit'][:10]} (runners.trackers 0.3.0); now: "
            f"{result['current_version']}; seeds {result['seeds']}; {result['cpu_count']} cores, {result['machine']}. "
            f"Frames per CPU second of the tracker alone (frames decoded first), the fastest of "
            f"{result.get('rounds', 1)} alternating rounds (per round: the current over the baseline measured just before "
            f"it, least to greatest, the machine's swing around that estimate); APE: evo, Sim(3), median over the seeds. "
            f"Explicit-failure states kept on the noise gap: {_kept_text(result['failure_states_kept'])}."
            + _ceiling_text(pd.DataFrame(result["summary"])) + "\n\n" + END_MARKER)


def _ceiling_text(table: pd.DataFrame) -> str:
    """Per sequence, the extractor's share of a tracker's CPU time and the speed-up ceiling it sets (Amdahl)."""
    if "extract_share_current" not in table:
        return ""
    rows = table.dropna(subset=["extract_share_current"])
    return "".join(
        f" `{tracker}`'s feature extraction, share of its CPU time (and the most any other change can speed it up): "
        + ", ".join(f"{r.sequence} {100 * r.extract_share_current:.0f} % ({1 / r.extract_share_current:.1f}x)"
                    for r in group.itertuples()) + "."
        for tracker, group in rows.groupby("tracker"))


def _kept_text(kept: dict[str, bool]) -> str:
    """``flow_vo`` yes, ``sparse_vo`` yes: a reader's sentence, not a Python dict."""
    return ", ".join(f"`{tracker}` ({', '.join(FAILURE_STATES[tracker])}) {'yes' if ok else 'NO'}"
                     for tracker, ok in sorted(kept.items()))


def measure_rounds(args: argparse.Namespace, seeds: list[int]) -> list[Row]:
    """Every tracker and sequence, baseline and current in turn, ``args.rounds`` times."""
    with tempfile.TemporaryDirectory(prefix="fod-tracker-versions-") as tmp:
        scratch = Path(tmp)
        codes = {"baseline": extract_baseline(args.baseline, scratch / "baseline_code"), "current": PROJECT_ROOT}
        inputs = sequences(scratch, args.sequences)
        rows = []
        for tracker in args.trackers:
            for name, folder in inputs.items():
                for code, root in list(codes.items()) * args.rounds:  # baseline, current, baseline, ...
                    r = measure(code, root, tracker, name, folder, seeds, scratch)
                    rows.append(r)
                    print(f"{tracker:9s} {name:32s} {code:8s} {r.version:6s} {r.fps_cpu:7.1f} frames/CPU s  "
                          f"APE median {r.ape_median_m:.4f} m  states {r.states}", flush=True)
    return rows


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    add_input_arguments(parser, default_seeds=5)
    parser.add_argument("--rounds", type=int, default=2,
                        help="baseline and current measured this many times in turn per sequence; the fastest kept "
                             "(outputs are deterministic, so only the time differs between rounds)")
    parser.add_argument("--trackers", nargs="+", default=[t.value for t in TrackerName])
    add_result_arguments(parser, RESULT)
    parser.add_argument("--merge", nargs="+", default=[], metavar="RESULT",
                        help="earlier results of the same code, seeds and baseline: their rounds count with this run's "
                             "(the fastest per tracker, sequence and code is kept), for a machine whose speed swings")
    args = parser.parse_args(argv)
    if write_doc_only(args, START_MARKER, END_MARKER, doc_block):
        return 0
    earlier = [json.loads(Path(f).read_text(encoding="utf-8")) for f in args.merge]
    seeds = list(range(args.seeds))
    rows = measure_rounds(args, seeds) if args.rounds > 0 else []  # --rounds 0 --merge: fold results only
    rows = rows + merged_rows(earlier, args.baseline, seeds, args.trackers)  # every round, kept in the result
    rounds = args.rounds + sum(e["rounds"] for e in earlier)
    table = with_round_spread(summary(fastest(rows)), rows)
    kept = failure_kept(table)
    measured = table[table["sequence"] != "noise_gap"]
    print()
    print(table.to_string(index=False, float_format=lambda v: f"{v:.3f}"))
    print()
    for tracker in args.trackers:
        mine = measured[measured["tracker"] == tracker]
        print(f"{tracker}: speed-up {mine['speedup'].min():.2f}x to {mine['speedup'].max():.2f}x per CPU second "
              f"(goal {SPEEDUP_GOAL:.0f}x: {'met' if (mine['speedup'] >= SPEEDUP_GOAL).all() else 'NOT met'}; "
              f"round by round {mine['speedup_round_min'].min():.2f}x to {mine['speedup_round_max'].max():.2f}x, "
              f"the least median {mine['speedup_round_median'].min():.2f}x); "
              f"APE within +{100 * APE_BOUND:.0f} % on {int(mine['ape_within_bound'].sum())}/{len(mine)} "
              f"sequences; explicit-failure states on the noise gap kept: {kept.get(tracker)}")
        ceiling = _ceiling_text(measured[measured["tracker"] == tracker]).strip()
        if ceiling:
            print(ceiling)
    result = {"baseline_commit": args.baseline, "current_version": TRACKERS_VERSION, "seeds": seeds,
              "speedup_goal": SPEEDUP_GOAL, "ape_bound": APE_BOUND, "machine": platform.platform(),
              "cpu_count": os.cpu_count(), "rounds": rounds, "rows": [asdict(r) for r in rows],
              "summary": json.loads(table.to_json(orient="records")), "failure_states_kept": kept}
    publish(result, args.out, args.doc, START_MARKER, END_MARKER, doc_block)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
