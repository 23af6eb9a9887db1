"""The main command as a newcomer meets it: a fresh clone, `bash scripts/report.sh` cold, then again warm.

Why a benchmark and not a test: the goal (cold <= 15 min on 2 cores with the default site complete, a warm
re-run with nothing changed <= 1 min) is a wall-clock property of the whole build on a given machine. This
script clones the committed HEAD (uncommitted changes are not measured: commit first), runs the main command
twice in the clone and prints each page's line as the build prints it, both totals and the goals they are
held to. The clone gets empty data/ and figures/ folders, so every cache (evaluation, ORB vocabulary, live
runs) starts cold; ``--reuse-venv`` links this checkout's ``.venv`` instead of installing from the lock
(the install alone is about 3.5 min from PyPI), and the clone's sources are put first on PYTHONPATH so its
code, not this checkout's editable install, is what runs.

    python benchmarks/bench_report_build.py --reuse-venv            # cold + warm, default grid
    python benchmarks/bench_report_build.py --keep /tmp/fod_clone   # keep the clone to inspect the site

    python benchmarks/bench_report_build.py --reuse-venv --no-warm -- --grid full   # the full grid, goal 60 min

Its result is also written to ``benchmarks/results/report_build.json`` (``report_build_full.json`` for
``--grid full``; ``--out``): docs quote measured numbers from that file, never from hand-typed prose.
"""
from __future__ import annotations

import argparse
import json
import os
import re
import resource
import shutil
import signal
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import psutil

from analysis.report_build import parse_args
from analysis.site.plan import Grid

PROJECT_ROOT = Path(__file__).resolve().parents[1]
# Issue 25: the default build (the live pages on the whole shared heads) within 15 min cold, --grid full within 60.
COLD_GOAL_S = {Grid.DEFAULT: 15 * 60, Grid.FULL: 60 * 60}
WARM_GOAL_S = 60
RESULTS = PROJECT_ROOT / "benchmarks" / "results"
RESULT = {Grid.DEFAULT: RESULTS / "report_build.json", Grid.FULL: RESULTS / "report_build_full.json"}
PAGE_LINE = re.compile(r"^\[\s*\d+/\d+\] ")  # the build's line per finished page
STOP_GRACE_S = 30.0


def head_commit() -> str:
    done = subprocess.run(["git", "rev-parse", "--short", "HEAD"], cwd=PROJECT_ROOT, capture_output=True, text=True)
    return done.stdout.strip() or "unknown"


def write_result(path: Path, result: dict) -> None:
    """The measurement as JSON, written atomically (a partial file never replaces an earlier result)."""
    path.parent.mkdir(parents=True, exist_ok=True)
    partial = path.with_name(f".{path.name}.tmp")
    partial.write_text(json.dumps(result, indent=2) + "\n", encoding="utf-8")
    partial.replace(path)


def clone(target: Path, reuse_venv: bool) -> None:
    """A clean clone of HEAD at ``target``; optionally this checkout's virtualenv linked in."""
    subprocess.run(["git", "clone", "--quiet", "--no-hardlinks", str(PROJECT_ROOT), str(target)], check=True)
    if reuse_venv:
        (target / ".venv").symlink_to(PROJECT_ROOT / ".venv")


def _end_build(process: subprocess.Popen) -> None:
    """Stop a build still running (this benchmark was interrupted): SIGTERM first, so that the build shuts its
    kernels and their workers down, then SIGKILL to its whole process group after a grace."""
    if process.poll() is not None:
        return
    os.killpg(process.pid, signal.SIGTERM)
    try:
        process.wait(STOP_GRACE_S)
    except subprocess.TimeoutExpired:
        pass
    try:
        os.killpg(process.pid, signal.SIGKILL)
    except ProcessLookupError:
        pass
    process.wait()


def _children_cpu_s() -> float:
    usage = resource.getrusage(resource.RUSAGE_CHILDREN)
    return usage.ru_utime + usage.ru_stime


def _machine_cpu_s() -> tuple[float, float, float]:
    """(busy, stolen, total) CPU seconds of the whole machine so far (/proc/stat): the build's share where nothing
    else runs. Why beside the children's rusage: processes whose parent never waits for them (a pool's forkserver
    and its workers, reparented when their kernel exits) are missing from that. Stolen time (a virtual machine's
    CPU given to others) is neither busy nor idle: it says how much slower this measurement ran than the cores."""
    times = psutil.cpu_times()
    stolen = getattr(times, "steal", 0.0)
    total = sum(times) - getattr(times, "guest", 0.0) - getattr(times, "guest_nice", 0.0)  # guest is in user
    return total - times.idle - getattr(times, "iowait", 0.0) - stolen, stolen, total


def run_main_command(root: Path, extra: list[str]) -> tuple[float, int, list[str], tuple[float, float]]:
    """Seconds, exit status, page lines and CPU seconds of ``bash scripts/report.sh`` in ``root``; its output
    streams through. The build runs in its own session and never outlives this process (interrupted or killed
    by SIGTERM, the build is stopped first). The CPU seconds are those of every descendant that was waited for
    (kernels, pool workers, trackers): against wall time x cores they say how much of the machine the build used."""
    cpu_before, machine_before = _children_cpu_s(), _machine_cpu_s()
    shared = os.environ.get("FOD_SHARED") or str(PROJECT_ROOT.parent / "shared")
    env = {**os.environ, "PYTHONPATH": str(root), "FOD_SHARED": shared}
    started = time.monotonic()
    process = subprocess.Popen(["bash", "scripts/report.sh", *extra], cwd=root, env=env, stdout=subprocess.PIPE,
                               stderr=subprocess.STDOUT, text=True, bufsize=1, start_new_session=True)
    pages: list[str] = []
    try:
        for line in process.stdout:
            sys.stdout.write(line)
            sys.stdout.flush()
            if PAGE_LINE.match(line):
                pages.append(line.rstrip())
        status = process.wait()
    finally:
        _end_build(process)
    busy, stolen, total = (after - before for after, before in zip(_machine_cpu_s(), machine_before))
    print(f"machine busy {busy / max(total, 1e-9):.0%} of its CPU time during this build ({busy / 60:.1f} of "
          f"{total / 60:.1f} CPU min), stolen by the hypervisor {stolen / max(total, 1e-9):.0%}; the build's "
          f"waited-for processes: {(_children_cpu_s() - cpu_before) / 60:.1f} CPU min", flush=True)
    return time.monotonic() - started, status, pages, (busy, stolen / max(total, 1e-9))


def build_grid(build_args: list[str]) -> Grid:
    """The grid the build arguments select, read by the build's own argument parser (so it sets the goal)."""
    return parse_args(build_args).grid


def _exit_on_sigterm(signum: int, frame) -> None:
    raise SystemExit(128 + signum)  # unwinds through run_main_command's clean-up


def verdict(label: str, seconds: float, goal_s: float) -> str:
    met = "met" if seconds <= goal_s else "NOT met"
    return f"{label}: {seconds / 60:.1f} min ({seconds:.0f} s); goal <= {goal_s / 60:.0f} min: {met}"


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--reuse-venv", action="store_true", help="link this checkout's .venv into the clone")
    parser.add_argument("--keep", type=Path, help="clone here and keep it (default: a temporary folder)")
    parser.add_argument("--no-warm", action="store_true", help="measure the cold build only")
    parser.add_argument("--out", type=Path, help="result JSON (default benchmarks/results/report_build.json, "
                                                 "report_build_full.json with --grid full)")
    parser.add_argument("build_args", nargs="*", help="passed to scripts/report.sh (e.g. -- --grid full)")
    args = parser.parse_args(argv)
    grid = build_grid(args.build_args)
    goal_s, args.out = COLD_GOAL_S[grid], args.out or RESULT[grid]
    signal.signal(signal.SIGTERM, _exit_on_sigterm)
    workdir = args.keep or Path(tempfile.mkdtemp(prefix="fod_bench_report_"))
    target = workdir / "clone" if args.keep is None else workdir
    if target.exists():
        parser.error(f"{target} exists: give --keep a new folder")
    clone(target, args.reuse_venv)
    nproc = os.cpu_count()
    print(f"fresh clone of {PROJECT_ROOT} HEAD at {target}; {nproc} cores; load average {os.getloadavg()[0]:.1f}",
          flush=True)
    lines = []
    result = {"benchmark": "bench_report_build", "commit": head_commit(), "cores": nproc,
              "load_average_at_start": round(os.getloadavg()[0], 2), "build_args": args.build_args,
              "reuse_venv": args.reuse_venv}
    try:
        cold_s, cold_status, cold_pages, (cold_cpu_s, cold_stolen) = run_main_command(target, args.build_args)
        lines.append(verdict(f"cold, {grid.value} grid (exit {cold_status})", cold_s, goal_s))
        utilisation = cold_cpu_s / max(cold_s * (nproc or 1), 1e-9)
        lines.append(f"cold build: machine busy {cold_cpu_s / 60:.1f} CPU min, {utilisation:.0%} of {nproc} cores over "
                     f"its wall time, {cold_stolen:.0%} of the CPU time stolen by the hypervisor (nothing else should "
                     f"run while it is measured)")
        result.update(grid=grid.value, cold_s=round(cold_s, 1), cold_exit=cold_status, cold_goal_s=goal_s, cold_pages=cold_pages,
                      cold_cpu_s=round(cold_cpu_s, 1), cold_cpu_utilisation=round(utilisation, 3),
                      cold_cpu_stolen_share=round(cold_stolen, 3))
        if not args.no_warm:
            warm_s, warm_status, _, _ = run_main_command(target, args.build_args)
            lines.append(verdict(f"warm re-run, nothing changed (exit {warm_status})", warm_s, WARM_GOAL_S))
            result.update(warm_s=round(warm_s, 1), warm_exit=warm_status, warm_goal_s=WARM_GOAL_S)
            lines.append(f"warm re-run against the cold build (its baseline, same run): {cold_s / max(warm_s, 1e-9):.0f}x faster")
    finally:
        if args.keep is None:
            shutil.rmtree(workdir, ignore_errors=True)
    print("\n".join(["", "main command (bash scripts/report.sh " + " ".join(args.build_args) + ")", *lines]))
    write_result(args.out, result)
    print(f"result: {args.out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
