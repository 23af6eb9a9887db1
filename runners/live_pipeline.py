"""The live study's streamed pipeline: corrupt and track at once, runs in warm workers (issue 15).

The phased pipeline (``runners.live_study`` with ``pipeline="phased"``) makes three pools one after the
other (depth, variants, runs) and tracks nothing before the last variant is written, so a core idles at
every barrier and every pool pays its workers' imports again. Here two pools live for the whole study: warm
tracking workers (``runners.sweep.preload``: only the trackers' modules, so that each run, a fork of one,
has the memory footprint of a fresh tracker process and its record the same peak RSS) and corruption
workers (depth and variants: their libraries and frames never enter a tracker's fork). At most
``workers + 1`` tasks are in flight in all, and ready tracking runs always go first:

* the clean runs are ready at once; the depth frames (when a geometry-aware or compound family needs
  them and the sequence has no depth) are next;
* image-space variants do not wait for depth; geometry-aware and compound ones start once every depth frame
  is cached (as in the phased pipeline: no two workers compute the same frame's depth);
* each variant's runs are planned (input digest, skip finished records) the moment it is written.

Every task is the phased pipeline's own function (``_generate``, ``_depth_of_frame``,
``runners.sweep.execute_task``), so variants, run records and the summary tables are the same.
"""
from __future__ import annotations

from collections import deque
from concurrent.futures import FIRST_COMPLETED, Future, wait
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Callable

from runners.corruptions.implementations import needs_depth
from runners.progress import tqdm
from runners.vocabulary import Branch


@dataclass(frozen=True)
class StudyTasks:
    """The study's own functions that this pipeline schedules, given by ``runners.live_study`` (which imports
    this module, never the other way round): the grid of some variants, the tracker specs, and the
    picklable worker functions that write one variant and one frame's depth."""

    grid: Callable[[list], list]
    trackers: tuple
    generate: Callable[..., tuple[str, str]]
    depth_of_frame: Callable[[str, str, int], int]


@dataclass
class _Streams:
    """What is left to submit, in priority order, and what came back."""

    runs: deque = field(default_factory=deque)           # runners.sweep._Task, ready to run
    depth: deque = field(default_factory=deque)          # frame indices still to compute
    variants: deque = field(default_factory=deque)       # PlannedVariant still to generate
    depth_left: int = 0                                  # depth frames submitted or queued, not yet done
    generated: list[dict[str, Any]] = field(default_factory=list)
    summaries: list[dict[str, Any]] = field(default_factory=list)


def _needs_depth(plan, base: Path) -> bool:
    from runners.sequence_io import load_sequence

    return load_sequence(base).depth_paths is None and plan.needs_depth


def _plan_runs(plan, variant, runs_root: Path, limits, streams: _Streams, tasks: StudyTasks) -> int:
    """Queue the runs of one written variant (finished records are summarised as skipped, as in run_sweep);
    returns how many were skipped."""
    from runners.run_identity import OWNED_ROOT_SUPERSEDES
    from runners.sweep import input_digests, make_tasks
    from runners.sweep import plan as plan_entries

    entries = tasks.grid([variant])
    digests = input_digests(entries)
    # another identity's record is refused, except one of an older tracker version: it is re-run and replaced
    pending, done = plan_entries(entries, runs_root, True, digests, limits, OWNED_ROOT_SUPERSEDES)
    streams.summaries.extend(done)
    streams.runs.extend(make_tasks(pending, runs_root, limits, digests, warm=plan.launcher == "warm"))
    return len(done)


def _next_task(plan, base: Path, paths, streams: _Streams, tasks: StudyTasks):
    """(kind, payload, callable, args) of the next task to submit, or None when nothing may start now."""
    from runners.sweep import execute_task

    if streams.runs:
        task = streams.runs.popleft()
        return "run", task, execute_task, (task,)
    if streams.depth:
        index = streams.depth.popleft()
        return "depth", index, tasks.depth_of_frame, (str(base), str(paths.depth), index)
    for position, variant in enumerate(streams.variants):
        if needs_depth(variant.condition.branch, variant.condition.family) and streams.depth_left:
            continue
        del streams.variants[position]
        c = variant.condition
        return "variant", variant, tasks.generate, (str(base), c.family, c.branch.value, c.severity, str(variant.folder),
                                               plan.temporal, variant.repeat, plan.sequence, str(paths.depth))
    return None


def _variant_row(variant, status: str) -> dict[str, Any]:
    return {"branch": variant.condition.branch.value, "condition": variant.condition.family,
            "severity": variant.condition.severity, "repeat": variant.repeat, "folder": str(variant.folder),
            "status": status}


def run_streamed(plan, base: Path, paths, variants: list, limits, tasks: StudyTasks, progress: bool = True):
    """Corrupt and track the plan at once (a warm tracking pool and a corruption pool); returns (variants
    table, sweep summary table) with the phased pipeline's columns."""
    import pandas as pd

    from runners.run_record import remove_stale_temp_dirs
    from runners.sequence_io import load_sequence
    from runners.sweep import _not_recorded, preload, summary_table, warm_modules
    from runners.worker_pool import worker_pool

    runs_root = paths.runs
    remove_stale_temp_dirs(runs_root)
    streams = _Streams(variants=deque(v for v in variants if v.condition.branch is not Branch.CLEAN))
    if streams.variants and _needs_depth(plan, base):
        streams.depth.extend(range(len(load_sequence(base))))
        streams.depth_left = len(streams.depth)
    total = len(streams.variants) + len(tasks.grid(variants))
    in_flight: dict[Future, tuple[str, Any]] = {}
    with worker_pool(plan.workers, initializer=preload, initargs=(warm_modules(tasks.trackers),)) as runs, \
            worker_pool(plan.workers) as makers, \
            tqdm(total=total, desc="corrupt + track", unit="task", disable=not progress) as bar:
        for variant in variants:
            if variant.condition.branch is Branch.CLEAN:
                bar.update(_plan_runs(plan, variant, runs_root, limits, streams, tasks))
        while True:
            while len(in_flight) <= plan.workers:
                task = _next_task(plan, base, paths, streams, tasks)
                if task is None:
                    break
                kind, payload, function, args = task
                in_flight[(runs if kind == "run" else makers).submit(function, *args)] = (kind, payload)
            if not in_flight:
                break
            finished, _ = wait(in_flight, return_when=FIRST_COMPLETED)
            for future in finished:
                kind, payload = in_flight.pop(future)
                if kind == "depth":
                    future.result()
                    streams.depth_left -= 1
                    continue
                if kind == "variant":
                    _, status = future.result()
                    streams.generated.append(_variant_row(payload, status))
                    bar.update(_plan_runs(plan, payload, runs_root, limits, streams, tasks))
                else:
                    try:
                        streams.summaries.append(future.result())
                    except Exception as error:  # a worker process died (e.g. the kernel's OOM killer)
                        streams.summaries.append(_not_recorded(payload.key, error))
                bar.update(1)
    remove_stale_temp_dirs(runs_root)
    generated = pd.DataFrame(streams.generated, columns=["branch", "condition", "severity", "repeat", "folder",
                                                         "status"])
    return generated, summary_table(streams.summaries)
