"""The runner interface: one tracker on one sequence folder -> one complete run record (or none)."""
from __future__ import annotations

import os
import shutil
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from runners.adapters.base import SetupError, TrackerSpec, classify
from runners.adapters.registry import make_adapter
from runners.adapters.staging import check_variant_label, input_digest, load_checked_sequence
from runners.atomic_io import with_path
from runners.errors import SequenceError
from runners.preflight import PREFLIGHTED_VAR, frame_manifest_sha256, preflight
from runners.process_runner import InProcessEntry, MemoryLimitMode, run_process
from runners.run_identity import run_identity
from runners.run_paths import RunKey, is_complete, run_dir
from runners.run_record import (
    STDERR_FILE,
    STDOUT_FILE,
    TRACKER_OUTPUT_DIR,
    RunRecord,
    TrajectoryError,
    commit_run,
    load_run_record,
    new_staging_dir,
    utc_now,
    write_trajectory,
)
from runners.validation import ParameterError, positive_number
from runners.vocabulary import RunnerStatus

_LOG_READ_LIMIT = 64 * 2**20


@dataclass(frozen=True)
class RunLimits:
    """Resource limits of one run."""

    timeout_s: float | None = None
    memory_limit_bytes: int | None = None
    memory_mode: MemoryLimitMode = MemoryLimitMode.RSS_POLL

    def __post_init__(self) -> None:
        """Checked at the door: a negative or textual limit would make every run TIMEOUT / KILLED_MEMORY (or
        unlimited), and such records would be kept and never re-run."""
        object.__setattr__(self, "timeout_s", positive_number("timeout_s", self.timeout_s))
        memory = positive_number("memory_limit_bytes", self.memory_limit_bytes)
        object.__setattr__(self, "memory_limit_bytes", None if memory is None else max(1, int(memory)))
        try:
            object.__setattr__(self, "memory_mode", MemoryLimitMode(self.memory_mode))
        except ValueError:
            raise ParameterError("memory_mode", f"one of {', '.join(m.value for m in MemoryLimitMode)}",
                                 self.memory_mode) from None

    @classmethod
    def recorded_valid(cls, recorded: dict[str, Any]) -> bool:
        """Whether a record's ``limits`` would pass this check (records from before it may not)."""
        try:
            cls(**{name: recorded.get(name) for name in ("timeout_s", "memory_limit_bytes")},
                memory_mode=recorded.get("memory_mode") or MemoryLimitMode.RSS_POLL)
        except ParameterError:
            return False
        return True

    def as_dict(self) -> dict[str, Any]:
        return {"timeout_s": self.timeout_s, "memory_limit_bytes": self.memory_limit_bytes,
                "memory_mode": MemoryLimitMode(self.memory_mode).value}


def _read_log(path: Path) -> str:
    if not path.is_file():
        return ""
    with open(path, "rb") as handle:
        data = handle.read(_LOG_READ_LIMIT)
    return data.decode("utf-8", errors="replace")


def _copy_outputs(paths: list[Path], target: Path) -> None:
    for path in paths:
        if path.is_file():
            target.mkdir(parents=True, exist_ok=True)
            try:
                shutil.copyfile(path, target / path.name)
            except OSError as error:  # a full disk: say which file could not be written
                named = with_path(error, target / path.name)
                if named is error:
                    raise
                raise named from error


def _where_kept(message: str, staging: Path, final: Path, prepared) -> str:
    """Point a message at the committed run record, not at the staging folder that is renamed or deleted."""
    kept = final / TRACKER_OUTPUT_DIR / prepared.raw_trajectory.name
    message = message.replace(str(prepared.raw_trajectory), str(kept))
    return message.replace(str(staging), str(final))


def _stray_note(result) -> str:
    strays = result.stray_processes
    if not strays.left_running:
        return ""
    note = f"; {len(strays.left_running)} process(es) the tracker left running were killed"
    if strays.survived:
        note += f", {len(strays.survived)} survived the kill (pids {', '.join(map(str, strays.survived))})"
    return note


def identity_of(spec: TrackerSpec, record: RunRecord, limits: RunLimits) -> dict[str, Any]:
    """The identity of the run ``record`` is being made for (``runners.run_identity``)."""
    return run_identity(spec.name, spec.kind.value, record.tracker["options"], record.tracker.get("version"),
                        record.key.seed, limits.as_dict(), record.inputs)


def run_tracker(sequence_dir: str | Path, spec: TrackerSpec, key: RunKey, runs_root: str | Path, *,
                limits: RunLimits = RunLimits(), digest: dict[str, Any] | None = None, replace: bool = False,
                extra_parameters: dict[str, Any] | None = None, warm: bool = False) -> RunRecord:
    """Run ``spec`` on ``sequence_dir`` and commit the record at ``runs_root/<key path>``.

    An existing complete record is returned untouched unless ``replace``. Every outcome (including bad input
    and an absent tracker, status ``SETUP_ERROR``) leaves one complete record; an interruption leaves none
    (only a hidden staging folder that ``remove_stale_temp_dirs`` deletes). ``warm``: run a ``python -m``
    tracker as a fork of this process (``InProcessEntry``) when its adapter allows it; the record is the same.
    """
    if key.tracker != spec.name:
        raise ValueError(f"run key tracker {key.tracker!r} differs from the tracker spec {spec.name!r}")
    final = run_dir(runs_root, key)
    if is_complete(final) and not replace:
        return load_run_record(final)
    adapter = make_adapter(spec)
    record = RunRecord(key=key, tracker={"name": spec.name, "adapter": spec.kind.value, "version": None,
                                         "options": {k: str(v) if isinstance(v, Path) else v
                                                     for k, v in spec.options.items()}},
                       parameters={"seed": key.seed, **(extra_parameters or {})}, status=RunnerStatus.SETUP_ERROR,
                       message="", limits=limits.as_dict(), started_at=utc_now())
    staging = new_staging_dir(final)
    work = staging / "_work"
    try:
        record.tracker["version"] = adapter.version()
        record.tracker["deterministic"] = adapter.deterministic
        try:
            adapter.check_installation()
            sequence = preflight(load_checked_sequence(sequence_dir))  # decode every frame: bad input is no failure
            check_variant_label(sequence.root, key)
            record.inputs = digest if digest is not None else input_digest(sequence)
            record.identity = identity_of(spec, record, limits)
            work.mkdir()
            prepared = adapter.prepare(sequence, work, key.seed)
        except (SetupError, SequenceError) as error:
            record.message = str(error)
            record.inputs = record.inputs or {"sequence_dir": str(sequence_dir)}
            record.identity = record.identity or identity_of(spec, record, limits)
            record.finished_at = utc_now()
            shutil.rmtree(work, ignore_errors=True)
            return record if commit_run(staging, final, record, replace=replace) else load_run_record(final)
        record.command = list(prepared.command)
        record.parameters.update(prepared.parameters)
        prepared.env = {**(os.environ if prepared.env is None else prepared.env),
                        PREFLIGHTED_VAR: frame_manifest_sha256(sequence)}  # decoded above: the CLI need not again
        entry = InProcessEntry.of_command(prepared.command) if warm and adapter.warm_start else None
        result = run_process(prepared.command, stdout_path=staging / STDOUT_FILE, stderr_path=staging / STDERR_FILE,
                             cwd=prepared.cwd, env=prepared.env, timeout_s=limits.timeout_s,
                             memory_limit_bytes=limits.memory_limit_bytes,
                             memory_mode=MemoryLimitMode(limits.memory_mode), entry=entry)
        record.started_at, record.finished_at = result.started_at, result.finished_at
        record.exit_code, record.signal = result.exit_code, result.signal
        record.wall_time_s, record.peak_rss_bytes = result.wall_time_s, result.peak_rss_bytes
        record.stray_processes = result.stray_processes.as_dict()
        if result.launch_error is not None:
            record.status, record.message = RunnerStatus.SETUP_ERROR, result.launch_error
        else:
            diagnostics = adapter.parse_log(_read_log(staging / STDOUT_FILE) + "\n" + _read_log(staging / STDERR_FILE))
            poses, trajectory_error = None, None
            try:
                poses = adapter.read_trajectory(prepared)
            except (TrajectoryError, OSError) as error:
                trajectory_error = str(error)
            record.status, record.message = classify(result, diagnostics, poses, trajectory_error,
                                                     adapter.ended_normally(diagnostics))
            record.diagnostics = diagnostics
            record.message = _where_kept(record.message, staging, final, prepared) + _stray_note(result)
            if poses is not None and poses.shape[0] > 0 and trajectory_error is None:
                record.trajectory = write_trajectory(staging, poses)
            _copy_outputs([prepared.raw_trajectory, *prepared.keep_files], staging / TRACKER_OUTPUT_DIR)
        shutil.rmtree(work, ignore_errors=True)
        return record if commit_run(staging, final, record, replace=replace) else load_run_record(final)
    except BaseException:
        shutil.rmtree(staging, ignore_errors=True)
        raise
