"""Resumable sweeps: sequences x variants x trackers x seeds, run by a local process pool or Dask.

A grid entry is (variant folder, tracker, seed); its run record lives at the self-describing path of its
``RunKey``. Finished runs are skipped on re-execution; a sweep killed at any moment (even ``kill -9``)
resumes with no finished run lost or duplicated, because a record only appears by renaming a complete
staging folder (``runners.run_record.commit_run``). Generation of corrupted variants is separate: pass
already generated folders (e.g. from ``runners.corruptions.generate.generate_variant``).

Command line: ``python -m runners.sweep SPEC.json [--runs-root DIR] [--executor local|dask|serial]
[--workers N] [--dask-address tcp://...]``; the spec is the dict ``SweepSpec.from_dict`` reads.
"""
from __future__ import annotations

import argparse
import json
import os
import sys
import uuid
from concurrent.futures import as_completed
from dataclasses import dataclass, field
from enum import Enum
from pathlib import Path
from typing import TYPE_CHECKING, Any, Callable, Iterable, Iterator, Sequence

from runners.adapters.base import TrackerSpec
from runners.adapters.registry import check_tracker_options
from runners.adapters.runner import RunLimits, run_tracker
from runners.adapters.staging import input_digest, load_checked_sequence
from runners.errors import OutputError, ProjectError
from runners.process_runner import MemoryLimitMode
from runners.progress import tqdm
from runners.run_identity import INPUT_IDENTITY_FIELDS, identity_changes, superseded
from runners.run_paths import DEFAULT_RUNS_ROOT, RunKey, is_complete, run_dir
from runners.run_record import load_run_record, remove_stale_temp_dirs
from runners.validation import ParameterError, choice, count, known_keys, positive_number, seed_list, text
from runners.vocabulary import (
    CLEAN_CORRUPTION,
    SEVERITIES,
    Branch,
    RunnerStatus,
    SeverityError,
    SweepOutcome,
    UnknownFamilyError,
    branch_of,
    check_severity,
    family_labels,
    is_family_label,
)
from runners.worker_pool import worker_pool

if TYPE_CHECKING:  # pandas only where a table is built: a pool worker (whose fork is each warm run) stays lean
    import pandas as pd


class Launcher(str, Enum):
    """How a local pool worker starts each tracker run (both give the same run record)."""

    WARM = "warm"    # a fork of the worker, which imported the trackers once (runners.process_runner.InProcessEntry)
    FRESH = "fresh"  # a new interpreter per run (the only way before issue 15; the benchmark's baseline)


class ExecutorKind(str, Enum):
    """Where grid entries run."""

    LOCAL = "local"    # concurrent.futures process pool on this machine (default)
    DASK = "dask"      # a dask.distributed cluster (LocalCluster, SLURMCluster, ...) via a Client
    SERIAL = "serial"  # in this process, one after another (debugging)


@dataclass(frozen=True)
class Variant:
    """One input folder: a clean sequence or a corrupted copy of it."""

    sequence_dir: Path
    seq: str
    corruption: str = CLEAN_CORRUPTION
    severity: int = 0
    branch: str = ""  # a runners.vocabulary.Branch value; "" keeps the run key (and folder) without a branch

    def __post_init__(self) -> None:
        """Checked at the door: an unknown corruption label, a family not of ``branch`` or a severity outside
        1..5 never becomes a run."""
        object.__setattr__(self, "sequence_dir", Path(self.sequence_dir))
        text("variant seq", self.seq)
        text("variant corruption", self.corruption)
        if self.corruption == CLEAN_CORRUPTION:
            count("variant severity", self.severity)
            if self.branch not in ("", Branch.CLEAN.value):
                raise ParameterError("variant branch", f"{Branch.CLEAN.value!r} (or none) for the clean sequence",
                                     self.branch)
        else:
            if not is_family_label(self.corruption):
                raise ParameterError("variant corruption", f"{CLEAN_CORRUPTION!r} or a corruption family of "
                                     f"runners.vocabulary ({', '.join(sorted(family_labels()))}, "
                                     "or first+second)", self.corruption)
            try:
                check_severity(self.severity)
            except SeverityError:
                raise ParameterError("variant severity", f"an integer in {SEVERITIES[0]}..{SEVERITIES[-1]}",
                                     self.severity) from None
            if self.branch:
                branch = choice("variant branch", self.branch, [b.value for b in Branch])
                try:
                    branch_of(self.corruption, branch)
                except UnknownFamilyError:
                    raise ParameterError("variant branch", f"a branch that has {self.corruption!r}",
                                         self.branch) from None
        object.__setattr__(self, "severity", int(self.severity))
        self.key_for("check", 0)

    def key_for(self, tracker: str, seed: int) -> RunKey:
        """The run key of this variant tracked by ``tracker`` with ``seed``."""
        return RunKey(seq=self.seq, corruption=self.corruption, severity=int(self.severity), tracker=tracker,
                      seed=int(seed), branch=self.branch)


@dataclass(frozen=True)
class GridEntry:
    """One run of the grid."""

    variant: Variant
    tracker: TrackerSpec
    seed: int

    @property
    def key(self) -> RunKey:
        return self.variant.key_for(self.tracker.name, self.seed)


def build_grid(variants: Iterable[Variant], trackers: Iterable[TrackerSpec], seeds: Iterable[int]) -> list[GridEntry]:
    """Every (variant, tracker, seed), sorted by run key; two variants claiming the same key are an error."""
    variants, trackers, seeds = list(variants), list(trackers), sorted(set(seed_list("seeds", seeds)))
    names = [t.name for t in trackers]
    if len(set(names)) != len(names):
        raise ParameterError("trackers", "unique tracker names (the name is part of the run key)", names,
                             got=f"tracker names must be unique in a sweep, got {names}")
    for tracker in trackers:
        check_tracker_options(tracker)
    claimed: dict[tuple[str, str, str, int], Path] = {}
    for variant in variants:
        label = (variant.seq, variant.branch, variant.corruption, int(variant.severity))
        if label in claimed and claimed[label] != variant.sequence_dir:
            raise ParameterError("variants", "one folder per (seq, branch, corruption, severity)", label,
                                 got=f"{label} given twice with different folders: {claimed[label]} and {variant.sequence_dir}")
        claimed[label] = variant.sequence_dir
    unique = {(v.seq, v.branch, v.corruption, int(v.severity)): v for v in variants}
    grid = [GridEntry(v, t, s) for v in unique.values() for t in trackers for s in seeds]
    return sorted(grid, key=lambda entry: entry.key)


class SweepSpecError(ProjectError, ValueError):
    """A sweep spec that cannot be read (missing field, unknown tracker kind, unusable name)."""


_SPEC_KEYS = ("variants", "trackers", "seeds", "timeout_s", "memory_limit_mb", "memory_mode", "executor",
              "workers", "dask_address")
# Spec variants: "branch" is optional. Without it the run key (and folder) has none, the old layout; with it one
# family name of two branches (fog: ImageNet-C's and the geometry-aware one) can be swept twice in one spec.
_VARIANT_KEYS = ("path", "seq", "corruption", "severity", "branch")
_TRACKER_KEYS = ("name", "kind", "options")


def _listed(data: dict[str, Any], name: str, origin: str) -> list:
    if name not in data:
        raise KeyError(name)
    value = data[name]
    if not isinstance(value, list):
        raise ParameterError(name, "a list", value, origin)
    return value


def _variant_from_dict(data: Any, origin: str) -> Variant:
    known_keys("variant", data, _VARIANT_KEYS, origin)
    return Variant(Path(text("variant path", data["path"], origin=origin)), data["seq"],
                   data.get("corruption", CLEAN_CORRUPTION), data.get("severity", 0),
                   text("variant branch", data.get("branch"), optional=True, origin=origin) or "")


def _tracker_from_dict(data: Any, origin: str) -> TrackerSpec:
    known_keys("tracker", data, _TRACKER_KEYS, origin)
    spec = TrackerSpec(text("tracker name", data.get("name"), origin=origin), data["kind"], data.get("options", {}))
    return check_tracker_options(spec, origin)


@dataclass
class SweepSpec:
    """A sweep as data (JSON / notebook parameters): variants, trackers, seeds, limits, executor."""

    variants: list[Variant]
    trackers: list[TrackerSpec]
    seeds: list[int] = field(default_factory=lambda: [0])
    limits: RunLimits = field(default_factory=RunLimits)
    executor: ExecutorKind = ExecutorKind.LOCAL
    workers: int | None = None
    dask_address: str | None = None

    @classmethod
    def from_dict(cls, data: dict[str, Any], origin: str = "sweep spec") -> "SweepSpec":
        """Read and check a spec: every field's type and range, unknown keys rejected (``ParameterError``
        naming the field and what it accepts)."""
        known_keys("sweep spec", data, _SPEC_KEYS, origin)
        try:
            variants = [_variant_from_dict(v, origin) for v in _listed(data, "variants", origin)]
            trackers = [_tracker_from_dict(t, origin) for t in _listed(data, "trackers", origin)]
            memory_mb = positive_number("memory_limit_mb", data.get("memory_limit_mb"), origin=origin)
            limits = RunLimits(timeout_s=positive_number("timeout_s", data.get("timeout_s"), origin=origin),
                               memory_limit_bytes=int(memory_mb * 2**20) if memory_mb else None,
                               memory_mode=choice("memory_mode", data.get("memory_mode", MemoryLimitMode.RSS_POLL),
                                                  [mode.value for mode in MemoryLimitMode], origin))
            executor = choice("executor", data.get("executor", ExecutorKind.LOCAL.value),
                              [e.value for e in ExecutorKind], origin)
            seeds = seed_list("seeds", data.get("seeds", [0]), origin=origin)
            spec = cls(variants=variants, trackers=trackers, seeds=seeds, limits=limits,
                       executor=ExecutorKind(executor), workers=count("workers", data.get("workers"), minimum=1, optional=True, origin=origin),
                       dask_address=text("dask_address", data.get("dask_address"), optional=True, origin=origin))
            spec.grid()  # duplicate tracker names, one label with two folders: refused here, named
            return spec
        except ParameterError as error:
            if origin and not str(error).startswith(origin):
                raise ParameterError(error.field, error.accepts, error.value, origin, error.got) from error
            raise
        except (KeyError, TypeError, ValueError) as error:
            raise SweepSpecError(f"{origin}: invalid sweep spec ({type(error).__name__}: {error})") from error

    @classmethod
    def from_json(cls, path: str | Path) -> "SweepSpec":
        path = Path(path)
        try:
            data = json.loads(path.read_text(encoding="utf-8"))
        except (OSError, json.JSONDecodeError) as error:
            raise SweepSpecError(f"{path}: cannot read sweep spec ({error})") from error
        return cls.from_dict(data, origin=str(path))

    def grid(self) -> list[GridEntry]:
        return build_grid(self.variants, self.trackers, self.seeds)


@dataclass(frozen=True)
class _Task:
    sequence_dir: str
    tracker: TrackerSpec
    key: RunKey
    runs_root: str
    limits: RunLimits
    digest: dict[str, Any] | None
    replace: bool
    warm: bool = False


def _summary(key: RunKey, record, action: str) -> dict[str, Any]:
    return {**key.as_dict(), "run_id": key.run_id, "status": record.status.value, "message": record.message,
            "wall_time_s": record.wall_time_s, "peak_rss_bytes": record.peak_rss_bytes,
            "n_poses": (record.trajectory or {}).get("n_poses", 0), "action": action}


NOT_RECORDED = SweepOutcome.NOT_RECORDED.value  # summary-only: the runner itself failed, no record (retried later)
IDENTITY_CHANGED = SweepOutcome.IDENTITY_CHANGED.value  # summary-only: another identity's record holds the key


def _not_recorded(key: RunKey, error: BaseException) -> dict[str, Any]:
    return {**key.as_dict(), "run_id": key.run_id, "status": NOT_RECORDED,
            "message": f"runner error, no record written: {type(error).__name__}: {error}", "wall_time_s": None,
            "peak_rss_bytes": None, "n_poses": 0, "action": "ran"}


def execute_task(task: _Task) -> dict[str, Any]:
    """Run one grid entry (in a worker process or thread) and return its summary row."""
    try:
        record = run_tracker(task.sequence_dir, task.tracker, task.key, task.runs_root, limits=task.limits,
                             digest=task.digest, replace=task.replace, warm=task.warm)
    except Exception as error:  # e.g. disk full: this run stays absent, the sweep goes on
        return _not_recorded(task.key, error)
    return _summary(task.key, record, "ran")


def input_digests(entries: Sequence[GridEntry], hash_frame_content: bool = False) -> dict[Path, dict[str, Any] | None]:
    """Input hashes once per input folder (None where the folder is bad: the run records the error)."""
    digests: dict[Path, dict[str, Any] | None] = {}
    for folder in sorted({entry.variant.sequence_dir for entry in entries}):
        try:
            digests[folder] = input_digest(load_checked_sequence(folder), hash_frame_content)
        except (ProjectError, OSError):  # bad input: that variant's runs record it (SETUP_ERROR), the others run
            digests[folder] = None
    return digests


def inputs_changed(recorded: dict[str, Any] | None, current: dict[str, Any] | None) -> bool:
    """True when a finished run was made from other input than the folder now holds (e.g. a regenerated variant)."""
    if not recorded or not current:
        return False
    return any(recorded.get(name) != current.get(name) for name in INPUT_IDENTITY_FIELDS
               if current.get(name) is not None)


def _refused(entry: GridEntry, differences: list[str]) -> dict[str, Any]:
    folder = run_dir(Path("."), entry.key).as_posix()
    return {**entry.key.as_dict(), "run_id": entry.key.run_id, "status": IDENTITY_CHANGED,
            "message": f"the record at {folder} was made under another identity ({'; '.join(differences)}); it is "
                       "kept and not reported as this spec's result: give the changed tracker its own name or use "
                       "another runs root (docs/inputs_and_faults.md)",
            "wall_time_s": None, "peak_rss_bytes": None, "n_poses": 0, "action": "refused"}


def plan(grid: Sequence[GridEntry], runs_root: str | Path, retry_setup_errors: bool = True,
         digests: dict[Path, dict[str, Any] | None] | None = None,
         limits: RunLimits | None = None,
         supersede: Sequence[str] = ()) -> tuple[list[GridEntry], list[dict[str, Any]]]:
    """Split the grid into entries still to run and summary rows of complete records (skipped or refused).

    With ``digests`` (current input digest per input folder), a finished record made from different
    input is stale and runs again; the new record replaces it atomically. With ``limits`` (the sweep's), a
    finished record made under another identity (options, config, tracker version, seed, limits:
    ``runners.run_identity``) is refused: an ``IDENTITY_CHANGED`` row naming what differs, the record kept;
    unless it differs only in ``supersede``'s fields (``run_identity.superseded``): then it runs again and the
    new record replaces it.
    """
    from runners.adapters.registry import make_adapter

    versions = {t.name: make_adapter(t).version() for t in {e.tracker for e in grid}} if limits is not None else {}
    pending, done = [], []
    for entry in grid:
        folder = run_dir(runs_root, entry.key)
        if not is_complete(folder):
            pending.append(entry)
            continue
        record = load_run_record(folder)
        current = (digests or {}).get(entry.variant.sequence_dir)
        if retry_setup_errors and record.status is RunnerStatus.SETUP_ERROR:
            pending.append(entry)
        elif not RunLimits.recorded_valid(record.limits):  # made under limits now rejected (e.g. a negative timeout)
            pending.append(entry)
        elif inputs_changed(record.inputs, current):
            pending.append(entry)
        elif limits is not None and (differences := identity_changes(
                record, entry.tracker, entry.seed, limits.as_dict(), versions.get(entry.tracker.name))):
            if differences == ["rerun"]:
                pending.append(entry)  # killed at its limit, now another limit: the limit's result, re-run
            elif superseded(record, entry.tracker, entry.seed, limits.as_dict(), versions.get(entry.tracker.name),
                            supersede):
                pending.append(entry)  # another version of the same tracker: the new version's record replaces it
            else:
                done.append(_refused(entry, differences))
        else:
            done.append(_summary(entry.key, record, "skipped"))
    return pending, done


def refused_run_ids(summary: "pd.DataFrame | Sequence[dict[str, Any]]") -> set[str]:
    """Run ids a summary marks ``IDENTITY_CHANGED``: their records are another identity's, never this spec's
    result (an evaluation of this spec leaves them out, so they stay missing)."""
    rows = summary.to_dict("records") if hasattr(summary, "to_dict") else list(summary)
    return {row["run_id"] for row in rows if row["status"] == IDENTITY_CHANGED}


def warm_modules(trackers: Iterable[TrackerSpec]) -> tuple[str, ...]:
    """What a warm worker imports once for these trackers (each adapter says; unknown kinds: nothing)."""
    from runners.adapters.registry import make_adapter

    return tuple(sorted({module for spec in trackers for module in make_adapter(spec).warm_modules()}))


def preload(modules: Sequence[str]) -> None:
    """Pool initializer: import the trackers' modules once. A module that does not import is left to its
    runs, each of which then records the error (a SETUP_ERROR or CRASH), as a fresh interpreter would.
    The worker's own OpenCV then stays on one thread, so that its forks stay safe (``runners.fork_safety``)."""
    import importlib

    from runners.fork_safety import hold_native_pools

    for module in modules:
        try:
            importlib.import_module(module)
        except Exception:  # noqa: BLE001 - reported by the runs themselves
            continue
    hold_native_pools()


def _iter_local(tasks: list[_Task], workers: int | None) -> Iterator[dict[str, Any]]:
    # forkserver workers that die with this process, whatever ends it (runners.worker_pool)
    modules = warm_modules({task.tracker for task in tasks if task.warm})
    with worker_pool(workers or max(1, (os.cpu_count() or 2) // 2), initializer=preload,
                     initargs=(modules,)) as pool:
        futures = {pool.submit(execute_task, task): task for task in tasks}
        for future in as_completed(futures):
            try:
                yield future.result()
            except Exception as error:  # a worker process died (e.g. the kernel's OOM killer)
                yield _not_recorded(futures[future].key, error)


def _iter_dask(tasks: list[_Task], client=None, address: str | None = None) -> Iterator[dict[str, Any]]:
    try:
        from distributed import Client
        from distributed import as_completed as dask_as_completed
    except ImportError as error:  # pragma: no cover - distributed is in the project's environment
        raise RuntimeError("the Dask executor needs 'distributed' (pip install distributed)") from error
    own = client is None
    if own:
        if not address:
            raise ValueError("the Dask executor needs a dask_client or a dask_address (scheduler address)")
        client = Client(address)
    try:
        batch = uuid.uuid4().hex[:8]
        futures = client.map(execute_task, tasks, pure=False, key=[f"run-{t.key.run_id}-{batch}" for t in tasks])
        by_future = dict(zip(futures, tasks))
        for future in dask_as_completed(futures):
            try:
                yield future.result()
            except Exception as error:  # a worker was lost
                yield _not_recorded(by_future[future].key, error)
    finally:
        if own:
            client.close()


def run_sweep(grid: Sequence[GridEntry], runs_root: str | Path = DEFAULT_RUNS_ROOT, *,
              executor: ExecutorKind | str = ExecutorKind.LOCAL, workers: int | None = None,
              limits: RunLimits = RunLimits(), dask_client=None, dask_address: str | None = None,
              retry_setup_errors: bool = True, hash_frame_content: bool = False, progress: bool = True,
              on_result: Callable[[dict[str, Any]], None] | None = None,
              launcher: Launcher | str = Launcher.WARM, supersede: Sequence[str] = ()) -> pd.DataFrame:
    """Run every grid entry without a complete record; return one summary row per grid entry.

    ``supersede``: identity fields whose change re-runs a record instead of refusing it (``plan``).

    ``retry_setup_errors`` re-runs entries whose record says the tracker never started (fixed installs).
    The progress bar counts runs done and failed (any status but OK) and those remaining, with an ETA.
    ``launcher``: how the local pool starts runs (``Launcher``); the serial and Dask executors, whose runs
    share a process with other threads, always start a fresh interpreter.
    """
    from runners.preflight import check_output_dir

    executor = ExecutorKind(executor)
    if executor is ExecutorKind.DASK and dask_client is None and not dask_address:
        raise ParameterError("dask_address", "a scheduler address (tcp://host:port) with the Dask executor",
                             dask_address)
    warm = Launcher(launcher) is Launcher.WARM and executor is ExecutorKind.LOCAL
    runs_root = check_output_dir(runs_root, "runs root")  # read-only, a file: refused before any run
    remove_stale_temp_dirs(runs_root)
    digests = input_digests(grid, hash_frame_content)
    pending, rows = plan(grid, runs_root, retry_setup_errors, digests, limits, supersede)
    tasks = make_tasks(pending, runs_root, limits, digests, warm)
    if executor is ExecutorKind.SERIAL:
        results: Iterable[dict[str, Any]] = (execute_task(task) for task in tasks)
    elif executor is ExecutorKind.LOCAL:
        results = _iter_local(tasks, workers)
    else:
        results = _iter_dask(tasks, dask_client, dask_address)
    failed = 0
    with tqdm(total=len(tasks), desc="runs", unit="run", disable=not progress or not tasks) as bar:
        bar.set_postfix(done=0, failed=0, remaining=len(tasks), skipped=len(rows))
        for row in results:
            rows.append(row)
            failed += row["status"] != RunnerStatus.OK.value
            done = bar.n + 1
            bar.set_postfix(done=done, failed=failed, remaining=len(tasks) - done, skipped=len(rows) - done,
                            refresh=False)
            bar.update(1)
            if on_result is not None:
                on_result(row)
    remove_stale_temp_dirs(runs_root)  # staging left by runs killed in an earlier session, whose owners are gone now
    return summary_table(rows)


SUMMARY_COLUMNS = ("run_id", "seq", "corruption", "severity", "tracker", "seed", "status", "message", "n_poses",
                   "wall_time_s", "peak_rss_bytes", "action")


def summary_table(rows: Sequence[dict[str, Any]]) -> pd.DataFrame:
    """The sweep's summary rows as a table sorted by run id (what ``run_sweep`` returns)."""
    import pandas as pd

    return pd.DataFrame(list(rows), columns=list(SUMMARY_COLUMNS)).sort_values("run_id", ignore_index=True)


def make_tasks(pending: Sequence[GridEntry], runs_root: str | Path, limits: RunLimits,
               digests: dict[Path, dict[str, Any] | None], warm: bool) -> list[_Task]:
    """The pool tasks of the entries ``plan`` left to run (a complete stale record is replaced atomically)."""
    return [_Task(str(e.variant.sequence_dir), e.tracker, e.key, str(runs_root), limits,
                  digests[e.variant.sequence_dir], replace=is_complete(run_dir(Path(runs_root), e.key)), warm=warm)
            for e in pending]


def run_sweep_spec(spec: SweepSpec, runs_root: str | Path = DEFAULT_RUNS_ROOT, **kwargs: Any) -> pd.DataFrame:
    """``run_sweep`` of a ``SweepSpec`` (its executor, workers, limits and Dask address)."""
    kwargs.setdefault("executor", spec.executor)
    kwargs.setdefault("workers", spec.workers)
    kwargs.setdefault("dask_address", spec.dask_address)
    return run_sweep(spec.grid(), runs_root, limits=spec.limits, **kwargs)


def spec_from_parameters(sequence_names: Sequence[str], sequences_dir: str, variant_dirs: Sequence[Sequence[Any]],
                         trackers: Sequence[dict[str, Any]], seeds: Sequence[int], executor: str = "local",
                         workers: int | None = None, timeout_s: float | None = None,
                         memory_limit_mb: float | None = None, dask_address: str = "") -> SweepSpec:
    """A ``SweepSpec`` from notebook parameters (literals only).

    ``sequence_names`` are clean sequences under ``sequences_dir`` (empty: ``resolve_inputs().sequences``);
    ``variant_dirs`` lists already generated corrupted folders as ``[seq, corruption, severity, path]``.
    """
    from runners.config import resolve_inputs

    root = Path(sequences_dir) if sequences_dir else resolve_inputs().sequences
    if sequence_names and root is None:
        raise ValueError("no sequences folder: pass sequences_dir or set $FOD_SEQUENCES")
    variants = [{"path": str(Path(root) / name), "seq": name} for name in sequence_names]
    variants += [{"seq": str(seq), "corruption": str(corruption), "severity": severity, "path": str(path)}
                 for seq, corruption, severity, path in variant_dirs]
    return SweepSpec.from_dict({"variants": variants, "trackers": list(trackers), "seeds": seeds,
                                "executor": executor, "workers": workers, "timeout_s": timeout_s,
                                "memory_limit_mb": memory_limit_mb, "dask_address": dask_address or None},
                               origin="notebook parameters")


def grid_table(grid: Sequence[GridEntry]) -> pd.DataFrame:
    """One row per grid entry: its run key fields, input folder and tracker adapter."""
    import pandas as pd

    return pd.DataFrame([{**entry.key.as_dict(), "adapter": entry.tracker.kind.value,
                          "input": str(entry.variant.sequence_dir)} for entry in grid],
                        columns=["seq", "corruption", "severity", "tracker", "seed", "adapter", "input"])


def status_counts(table: pd.DataFrame) -> pd.DataFrame:
    """Runs per (tracker, corruption, severity) and status, from a sweep's summary table."""
    import pandas as pd

    if table.empty:
        return pd.DataFrame()
    counts = table.pivot_table(index=["tracker", "corruption", "severity"], columns="status", values="run_id",
                               aggfunc="count", fill_value=0)
    counts.columns.name = None
    return counts.reset_index()


def _workers_argument(value: str) -> int:
    """``--workers``: an integer >= 1 (0 or a negative number is refused, never taken for the default)."""
    try:
        return int(count("--workers", int(value), minimum=1))
    except (ValueError, ParameterError):
        raise argparse.ArgumentTypeError(f"must be an integer >= 1, got {value!r}") from None


def report_unfinished(table: pd.DataFrame) -> int:
    """Print every entry that has no record of this spec's run, with its reason, to stderr; return how many."""
    unfinished = table[table["status"].isin([outcome.value for outcome in SweepOutcome])]
    for row in unfinished.itertuples():
        print(f"{row.status}: {row.run_id}: {row.message}", file=sys.stderr)
    return len(unfinished)


def main(argv: list[str] | None = None) -> int:
    """Exit 0 when every entry has a record of this spec's run, 1 when some have none (each printed with its
    reason: ``NOT_RECORDED``, ``IDENTITY_CHANGED``), 2 for a spec, runs root or option that is refused."""
    parser = argparse.ArgumentParser(description="Run (or resume) a sweep described by a JSON spec.")
    parser.add_argument("spec", help="JSON sweep spec (variants, trackers, seeds, timeout_s, memory_limit_mb)")
    parser.add_argument("--runs-root", default=str(DEFAULT_RUNS_ROOT))
    parser.add_argument("--executor", choices=[kind.value for kind in ExecutorKind], default=None)
    parser.add_argument("--workers", type=_workers_argument, default=None)
    parser.add_argument("--dask-address", default=None)
    parser.add_argument("--no-progress", action="store_true")
    args = parser.parse_args(argv)
    try:
        spec = SweepSpec.from_json(args.spec)
    except ValueError as error:
        print(f"error: {error}", file=sys.stderr)
        return 2
    options: dict[str, Any] = {"progress": not args.no_progress}
    for name in ("executor", "workers", "dask_address"):
        if getattr(args, name) is not None:
            options[name] = getattr(args, name)
    try:
        table = run_sweep_spec(spec, args.runs_root, **options)
    except (OutputError, ParameterError) as error:
        print(f"error: {error}", file=sys.stderr)
        return 2
    counts = table["status"].value_counts().to_dict()
    print(json.dumps({"runs": len(table), "status_counts": counts,
                      "ran": int((table["action"] == "ran").sum())}, sort_keys=True))
    return 1 if report_unfinished(table) else 0


if __name__ == "__main__":
    raise SystemExit(main())
