"""ORB-SLAM3's per-run overhead (issue 25): how much of a 30 / 90 / 160-frame run is the vocabulary load.

Why: every ORB-SLAM3 run builds its own ``ORB_SLAM3::System``, whose constructor parses the DBoW2 text
vocabulary (``loadFromTextFile``; the wheel has no other loader) before the first frame. This measures,
on both shared heads, per run length and per launcher (a fresh interpreter, and a fork of a warm process as
the live pipeline starts runs, ``runners.process_runner.InProcessEntry``): the whole run's wall and CPU time,
the System construction (``vocabulary_load_s`` in tracker_info: vocabulary + settings + threads), the
per-frame tracking time, the shutdown, and what is left (interpreter, imports, reading frames, writing outputs).

``--vocabularies`` also runs smaller built vocabularies (fewer levels / branches / training descriptors) on
the full heads, as evidence of how load time scales with the node count and what it does to initialisation
and APE (the longest map's, as the live study evaluates). ``--reuse`` runs one System over several runs with
``reset()`` between them in one process (what a worker keeping its System would do) beside fresh runs.

The rows go to ``benchmarks/results/orbslam3_overhead.json``; ``--doc`` writes the overhead table into
``docs/trackers.md`` between its ``orbslam3-overhead`` markers. ORB-SLAM3 is multi-threaded and takes no seed:
repeats are real repeats, and medians are printed. Runs of one repeat alternate over all cells, so a change of
the machine's load (it is shared) spreads over every cell instead of biasing one.
"""
from __future__ import annotations

import os

os.environ.setdefault("MPLBACKEND", "Agg")

import argparse  # noqa: E402
import json  # noqa: E402
import platform  # noqa: E402
import resource  # noqa: E402
import shlex  # noqa: E402
import subprocess  # noqa: E402
import sys  # noqa: E402
import tempfile  # noqa: E402
import time  # noqa: E402
from pathlib import Path  # noqa: E402

import numpy as np  # noqa: E402
import pandas as pd  # noqa: E402
from doc_tables import markdown_table, write_between  # noqa: E402  (benchmarks/, the script's own folder)

from runners.atomic_io import atomic_write_json  # noqa: E402
from runners.config import resolve_inputs  # noqa: E402
from runners.trackers.orb_vocabulary import VocabularyParams  # noqa: E402
from runners.trackers.orbslam3_vocabulary import built_vocabulary  # noqa: E402

PROJECT_ROOT = Path(__file__).resolve().parent.parent
RESULT = PROJECT_ROOT / "benchmarks" / "results" / "orbslam3_overhead.json"
DOC = PROJECT_ROOT / "docs" / "trackers.md"
START_MARKER, END_MARKER = "<!-- orbslam3-overhead:start", "<!-- orbslam3-overhead:end -->"
VOCAB_START, VOCAB_END = "<!-- orbslam3-vocabulary:start", "<!-- orbslam3-vocabulary:end -->"
TUM, KITTI = "tum_fr1_xyz_head90", "kitti_07_head160"
LENGTHS = (30, 90, 160)
DEFAULT_VOCABULARY = "10x6"
VOCABULARIES = {  # name -> the builder's parameters (training set: both shared heads, as the default)
    DEFAULT_VOCABULARY: VocabularyParams(),  # 60k training descriptors at most
    "10x6, 300k descriptors (before)": VocabularyParams(max_descriptors=300_000),  # the default until issue 25
    "8x6": VocabularyParams(k=8),
    "6x6": VocabularyParams(k=6),
    "10x5": VocabularyParams(levels=5),
}
LAUNCHERS = ("fresh", "forked")


def vocabulary_facts(name: str, params: VocabularyParams) -> dict:
    """The built vocabulary (built once, cached) with its size on disk and node count."""
    resolved = built_vocabulary("shared", params)
    return {"vocabulary": name, "path": str(resolved.path), "name": resolved.name, "sha256": resolved.sha256,
            "size_mb": resolved.path.stat().st_size / 1e6, "n_nodes": resolved.training["n_nodes"],
            "n_words": resolved.training["n_words"], "build_seconds": resolved.training["build_seconds"]}


def _children_cpu() -> float:
    usage = resource.getrusage(resource.RUSAGE_CHILDREN)
    return usage.ru_utime + usage.ru_stime


def _command(sequence_dir: Path, out: Path, n_frames: int, vocabulary: str) -> list[str]:
    return [sys.executable, "-m", "runners.trackers.orbslam3", "--sequence", str(sequence_dir), "--out", str(out),
            "--max-frames", str(n_frames), "--vocabulary", vocabulary]


def launch(launcher: str, command: list[str], out: Path) -> tuple[float, float, int | None]:
    """(wall s, CPU s of the run's process, exit code) of one tracker process started as ``launcher``."""
    from runners.fork_safety import fork_is_safe
    from runners.process_runner import InProcessEntry, run_process

    cpu = _children_cpu()
    if launcher == "forked":
        if not fork_is_safe():
            raise RuntimeError("this process runs native threads it did not have at hold_native_pools: a fork would "
                               "not be what the live pipeline does")
        result = run_process(command, stdout_path=out / "stdout.log", stderr_path=out / "stderr.log", timeout_s=900,
                             entry=InProcessEntry.of_command(command))
        return result.wall_time_s, _children_cpu() - cpu, result.exit_code
    started = time.perf_counter()
    done = subprocess.run(command, capture_output=True, text=True, timeout=900, cwd=PROJECT_ROOT)
    (out / "stderr.log").write_text(done.stderr)
    return time.perf_counter() - started, _children_cpu() - cpu, done.returncode


def first_ok_frame(out: Path) -> float:
    states = pd.read_csv(out / "tracking_state.csv")
    ok = np.flatnonzero(states["orbslam3_state"].to_numpy() == "OK")
    return float(ok[0]) if len(ok) else np.nan


def one_run(launcher: str, name: str, sequence_dir: Path, n_frames: int, vocabulary: dict, repeat: int,
            work: Path, gt=None) -> dict:
    evaluated = "_evaluated" if gt is not None else ""
    out = work / (f"{name}_{n_frames}_{launcher}_{vocabulary['vocabulary'].replace(' ', '').replace(',', '_')}_"
                  f"{repeat}{evaluated}")
    out.mkdir(parents=True)
    wall, cpu, code = launch(launcher, _command(sequence_dir, out, n_frames, vocabulary["path"]), out)
    if code != 0:
        raise RuntimeError(f"{out.name}: orbslam3 exited {code}: {(out / 'stderr.log').read_text()[-2000:]}")
    info = json.loads((out / "tracker_info.json").read_text())
    n = info["n_frames"]
    row = {"sequence": name, "n_frames": n, "launcher": launcher, "vocabulary": vocabulary["vocabulary"],
           "vocabulary_nodes": vocabulary["n_nodes"], "repeat": repeat, "total_wall_s": wall, "total_cpu_s": cpu,
           "load_s": info["vocabulary_load_s"], "load_cpu_s": info["vocabulary_load_cpu_s"],
           "track_s": info["wall_time_s"], "shutdown_s": info["shutdown_s"],
           "track_ms_per_frame": 1000.0 * info["wall_time_s"] / n, "tracked_pct": 100.0 * info["n_poses"] / n,
           "first_ok_frame": first_ok_frame(out), "vocabulary_sha256": info["vocabulary"]["sha256"]}
    row["other_s"] = wall - row["load_s"] - row["track_s"] - row["shutdown_s"]
    row["load_share_pct"] = 100.0 * row["load_s"] / wall
    row["load_cpu_share_pct"] = 100.0 * row["load_cpu_s"] / cpu  # robust to a busy machine: CPU is not waiting
    if gt is not None:
        from analysis.live.orbslam3_maps import run_map_summary

        maps = run_map_summary(out, gt.data, n)
        row.update(n_maps=maps["n_maps"], longest_map_pct=100.0 * maps["coverage"],
                   ape_cm=100.0 * maps["ape_m_per_frame"], ape_pct=maps["ape_pct_per_frame"])
    return row


# One System over several runs of one sequence in one process, reset() between them: what a worker that kept its
# System (and so its vocabulary) would do. Prints one JSON line per run.
REUSE_CHILD = r"""
import json, sys, time
import numpy as np
import pyorbslam3 as pos
from pathlib import Path
from scipy.spatial.transform import Rotation
from runners.sequence_io import load_sequence
from runners.trackers.orbslam3 import Orbslam3Config, write_settings
sequence_dir, vocabulary, out, runs = sys.argv[1], sys.argv[2], Path(sys.argv[3]), int(sys.argv[4])
sequence = load_sequence(sequence_dir)
settings, _ = write_settings(sequence, Orbslam3Config(), out, None)
started = time.perf_counter()
slam = pos.Slam(vocabulary, str(settings), pos.Sensor.MONOCULAR, use_viewer=False)
load_s = time.perf_counter() - started
for run in range(runs):
    reset_s = 0.0
    if run:
        started = time.perf_counter()
        slam.reset()          # ORB-SLAM3 resets on the next frame it is given (System::mbReset)
        reset_s = time.perf_counter() - started
    started, rows, states = time.perf_counter(), [], []
    for index in range(len(sequence)):
        t = float(sequence.timestamps[index])
        result = slam.track_monocular(sequence.read_frame(index, "gray"), t)
        states.append(result.state.name)
        if result.state.name == "OK" and result.pose_valid:
            pose = np.array(result.pose_wc, dtype=float)
            rows.append([t, *pose[:3, 3], *Rotation.from_matrix(pose[:3, :3]).as_quat()])
    track_s = time.perf_counter() - started
    np.savetxt(out / f"run{run}.tum", np.array(rows).reshape(-1, 8), fmt="%.9f")
    ok = [i for i, s in enumerate(states) if s == "OK"]
    print(json.dumps({"run": run, "load_s": load_s if run == 0 else 0.0, "reset_s": reset_s, "track_s": track_s,
                      "first_ok_frame": ok[0] if ok else None, "n_ok": len(ok),
                      "lost_frames": states.count("LOST"), "recently_lost": states.count("RECENTLY_LOST")}),
          flush=True)
slam.shutdown()
"""


def reuse_rows(name: str, sequence_dir: Path, vocabulary: dict, runs: int, gt, work: Path) -> list[dict]:
    from analysis.core.evaluate import evaluate_pair
    from runners.trajectory_io import read_tum_array, trajectory_from_array

    out = work / f"reuse_{name}"
    out.mkdir(parents=True)
    done = subprocess.run([sys.executable, "-c", REUSE_CHILD, str(sequence_dir), vocabulary["path"], str(out),
                           str(runs)], capture_output=True, text=True, timeout=1800, cwd=PROJECT_ROOT,
                          env={**os.environ, "PYTHONPATH": str(PROJECT_ROOT)})
    if done.returncode != 0:
        raise RuntimeError(f"reuse probe exited {done.returncode}: {done.stderr[-2000:]}")
    rows = []
    for line in done.stdout.splitlines():
        if not line.startswith("{"):
            continue
        row = {"sequence": name, **json.loads(line)}
        poses = read_tum_array(out / f"run{row['run']}.tum") if row["n_ok"] >= 3 else None
        ape = evaluate_pair(trajectory_from_array(gt.data), trajectory_from_array(poses)) if poses is not None else {}
        row["ape_cm_all_ok"] = 100.0 * ape.get("ape_rmse", np.nan)
        rows.append(row)
    return rows


def overhead_table(rows: pd.DataFrame) -> pd.DataFrame:
    keys = ["sequence", "n_frames", "launcher"]
    metrics = ["total_wall_s", "total_cpu_s", "load_s", "load_share_pct", "load_cpu_s", "load_cpu_share_pct",
               "track_ms_per_frame", "shutdown_s", "other_s"]
    table = rows.groupby(keys, sort=False)[metrics].median()
    table["repeats"] = rows.groupby(keys, sort=False).size()
    return table.reset_index()


def vocabulary_table(rows: pd.DataFrame, facts: list[dict]) -> pd.DataFrame:
    metrics = ["load_s", "track_ms_per_frame", "tracked_pct", "first_ok_frame", "longest_map_pct", "ape_cm",
               "ape_pct"]
    grouped = rows.groupby(["sequence", "vocabulary"], sort=False)
    table = grouped[metrics].median()
    table["ape_cm_range"] = grouped["ape_cm"].agg(lambda s: f"{s.min():.2f}–{s.max():.2f}")
    table["repeats"] = grouped.size()
    table = table.reset_index()
    by_name = {f["vocabulary"]: f for f in facts}
    table.insert(2, "nodes", [by_name[v]["n_nodes"] for v in table["vocabulary"]])
    table.insert(3, "size_mb", [by_name[v]["size_mb"] for v in table["vocabulary"]])
    default_load = table[table["vocabulary"] == DEFAULT_VOCABULARY].set_index("sequence")["load_s"]
    table["load_vs_default"] = table["load_s"] / table["sequence"].map(default_load)
    return table


def doc_block(overhead: pd.DataFrame, vocab: pd.DataFrame | None, facts: list[dict], command: str) -> str:
    default = next(f for f in facts if f["vocabulary"] == DEFAULT_VOCABULARY)
    shown = overhead.rename(columns={"n_frames": "frames", "total_wall_s": "run wall s", "total_cpu_s": "run CPU s",
                                     "load_s": "System (vocabulary) s", "load_share_pct": "load % of run wall",
                                     "load_cpu_s": "System CPU s", "load_cpu_share_pct": "load % of run CPU",
                                     "track_ms_per_frame": "tracking ms/frame", "shutdown_s": "shutdown s",
                                     "other_s": "rest s"})
    text = (f"{START_MARKER} (written by benchmarks/bench_orbslam3_overhead.py{command}; do not edit) -->\n\n"
            f"Default built vocabulary ({default['name']}): {default['n_nodes']} nodes, {default['n_words']} words, "
            f"{default['size_mb']:.1f} MB of text. Medians over the repeats; host {platform.node()} "
            f"({os.cpu_count()} cores, shared).\n\n" + markdown_table(shown, decimals=2) + "\n")
    return text + "\n" + END_MARKER


def vocabulary_block(vocab: pd.DataFrame, facts: list[dict], command: str) -> str:
    """The built vocabularies compared on the full heads, with their build time (the doc's second block)."""
    built = {f["vocabulary"]: f["build_seconds"] for f in facts}
    shown = vocab.assign(build_s=vocab["vocabulary"].map(built))
    return (f"{VOCAB_START} (written by benchmarks/bench_orbslam3_overhead.py{command}; do not edit) -->\n\n"
            f"Built vocabularies on the full heads (fresh interpreter; APE of the longest map; medians over the "
            f"repeats; build_s: the cached build's time, on {os.cpu_count()} cores):\n\n"
            + markdown_table(shown, decimals=2) + "\n\n" + VOCAB_END)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--sequences", default=None, help="folder holding the shared heads")
    parser.add_argument("--repeats", type=int, default=3)
    parser.add_argument("--lengths", default=",".join(map(str, LENGTHS)), help="run lengths (capped at the head's)")
    parser.add_argument("--vocabularies", action="store_true", help="also run the smaller built vocabularies")
    parser.add_argument("--vocabulary", action="append", default=[], choices=list(VOCABULARIES),
                        help="compare only these vocabularies (repeatable; implies --vocabularies)")
    parser.add_argument("--no-overhead", action="store_true", help="skip the per-length overhead runs")
    parser.add_argument("--reuse", type=int, default=0, help="runs of one reused System per head (0: none)")
    parser.add_argument("--json", type=Path, default=RESULT)
    parser.add_argument("--doc", type=Path, default=None, help="write the tables into this doc's markers")
    args = parser.parse_args(argv)
    root = Path(args.sequences) if args.sequences else resolve_inputs().sequences
    if root is None or not (root / TUM).is_dir() or not (root / KITTI).is_dir():
        parser.error("needs the shared heads: pass --sequences or set FOD_SHARED / FOD_SEQUENCES")
    from analysis.live.live_records import ground_truth_of
    from runners.sequence_io import load_sequence
    from runners.sweep import preload

    # This process becomes a warm worker as the live pipeline's first: its OpenCV stays on one thread (reading the
    # training frames below would otherwise start OpenCV's pool, and a fork after that hangs: runners.fork_safety).
    preload(("runners.trackers.tracker_cli",))
    args.vocabularies = args.vocabularies or bool(args.vocabulary)
    wanted = [DEFAULT_VOCABULARY, *args.vocabulary] if args.vocabulary else \
        [f for f in VOCABULARIES if args.vocabularies or f == DEFAULT_VOCABULARY]
    names = {f: VOCABULARIES[f] for f in dict.fromkeys(wanted)}
    facts = [vocabulary_facts(name, params) for name, params in names.items()]
    for fact in facts:
        print(f"vocabulary {fact['vocabulary']}: {fact['n_nodes']} nodes, {fact['n_words']} words, "
              f"{fact['size_mb']:.1f} MB, sha256 {fact['sha256'][:12]}", flush=True)
    heads = {name: len(load_sequence(root / name)) for name in (TUM, KITTI)}
    gts = {name: ground_truth_of(name, root / name) for name in (TUM, KITTI)}
    lengths = [int(v) for v in args.lengths.split(",")]
    cells = [(name, n) for name in (TUM, KITTI) for n in dict.fromkeys(min(n, heads[name]) for n in lengths)]
    overhead_rows, vocab_rows, reuse = [], [], []
    with tempfile.TemporaryDirectory(prefix="bench_orbslam3_overhead_") as tmp:
        work = Path(tmp)
        for repeat in range(args.repeats):
            for name, n in cells if not args.no_overhead else ():
                for launcher in LAUNCHERS:
                    row = one_run(launcher, name, root / name, n, facts[0], repeat, work)
                    overhead_rows.append(row)
                    print(f"  #{repeat} {name} {n} frames {launcher}: run {row['total_wall_s']:.2f} s, System "
                          f"{row['load_s']:.2f} s ({row['load_share_pct']:.0f} %), {row['track_ms_per_frame']:.0f} "
                          f"ms/frame, shutdown {row['shutdown_s']:.2f} s", flush=True)
            for fact in facts if args.vocabularies else ():
                for name in (TUM, KITTI):
                    row = one_run("fresh", name, root / name, heads[name], fact, repeat, work, gts[name])
                    vocab_rows.append(row)
                    print(f"  #{repeat} {name} vocabulary {fact['vocabulary']}: System {row['load_s']:.2f} s, first "
                          f"OK frame {row['first_ok_frame']:.0f}, longest map {row['longest_map_pct']:.0f} %, APE "
                          f"{row['ape_cm']:.2f} cm", flush=True)
        for name in (TUM, KITTI) if args.reuse else ():
            reuse += reuse_rows(name, root / name, facts[0], args.reuse, gts[name], work)
    overhead = overhead_table(pd.DataFrame(overhead_rows)) if overhead_rows else pd.DataFrame()
    vocab = vocabulary_table(pd.DataFrame(vocab_rows), facts) if vocab_rows else None
    with pd.option_context("display.width", 250, "display.max_columns", 30):
        print(f"\nhost {platform.node()}, {os.cpu_count()} cores, load average {os.getloadavg()[0]:.1f}; medians")
        print(overhead.to_string(index=False, float_format=lambda v: f"{v:.2f}"))
        if vocab is not None:
            print("\n" + vocab.to_string(index=False, float_format=lambda v: f"{v:.2f}"))
        if reuse:
            print("\none System reused with reset() between runs:\n" + pd.DataFrame(reuse).to_string(index=False))
    atomic_write_json(args.json, {"vocabularies": facts, "overhead": overhead_rows, "vocabulary_runs": vocab_rows,
                                  "reuse": reuse, "host": platform.node(), "cpu_count": os.cpu_count(),
                                  "load_average_1min": os.getloadavg()[0], "argv": sys.argv[1:]})
    print(f"wrote {args.json}")
    if args.doc:
        flags = shlex.join([a for a in (argv if argv is not None else sys.argv[1:]) if a != "--doc" and a != str(args.doc)])
        command = f" {flags}" if flags else ""
        if overhead_rows:
            write_between(args.doc, START_MARKER, END_MARKER, doc_block(overhead, vocab, facts, command))
        if vocab is not None:
            write_between(args.doc, VOCAB_START, VOCAB_END, vocabulary_block(vocab, facts, command))
        print(f"wrote the tables into {args.doc}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
