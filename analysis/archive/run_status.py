"""Status of each run from the archive's own evidence (run folder, stdout, experiment log), with the reason."""
from __future__ import annotations

import re
from dataclasses import dataclass
from pathlib import Path

from analysis.archive.archive_layout import STDOUT_NAME, TRAJECTORY_NAME, ExpLogRow, RunLocation
from analysis.core.table_status import NO_VERDICT, TRACKER_FAILURES, RunStatus, validity  # noqa: F401 (the table's statuses)

_KILL = re.compile(r"process killed|\bkilled\b|out of memory|\boom\b|swap memory|timed? ?out|time limit", re.I)
_CRASH = re.compile(r"terminate called|what\(\)|segmentation fault|core dumped|traceback|\berror\b|exception|"
                    r"aborted|\bkilled\b", re.I)


@dataclass(frozen=True)
class Verdict:
    """A status decided before evaluation; ``status`` None means 'evaluate the trajectory'."""

    status: RunStatus | None
    message: str = ""


def failure_lines(stdout_path: str | Path, max_lines: int = 2) -> str:
    """The last log lines that say why a process failed (joined with ' | '), or '' when none does."""
    path = Path(stdout_path)
    if not path.is_file():
        return ""
    lines = [ln.strip() for ln in path.read_text(encoding="utf-8", errors="replace").splitlines()]
    hits = [ln for ln in lines if ln and _CRASH.search(ln)]
    return " | ".join(hits[-max_lines:])


def _log_ref(row: ExpLogRow) -> str:
    return f"{row.log_path}:{row.line_no}"


def _log_failure(row: ExpLogRow, stdout: Path, where: str) -> Verdict:
    """Status for a run its experiment log marks SUCCESS=False."""
    resources = f"RAM {row.ram_gb} GB, swap {row.swap_gb} GB, {row.time_s} s"
    if row.comments and _KILL.search(row.comments):
        return Verdict(RunStatus.KILLED, f"{_log_ref(row)}: {row.comments} ({resources}){where}")
    reason = failure_lines(stdout)
    if reason and _KILL.search(reason) and not re.search(r"terminate called|what\(\)", reason):
        return Verdict(RunStatus.KILLED, f"{stdout.name}: {reason}")
    if reason:
        return Verdict(RunStatus.CRASH, f"{stdout.name}: {reason} (log {_log_ref(row)}: SUCCESS False)")
    detail = f"; comments: {row.comments}" if row.comments else ""
    return Verdict(RunStatus.CRASH, f"{_log_ref(row)}: SUCCESS False after {row.time_s} s, no reason in the run's "
                                    f"stdout{detail}{where}")


def execution_verdict(loc: RunLocation, archive_root: str | Path) -> Verdict:
    """Decide MISSING / CRASH / KILLED / EMPTY / INPUT_MISSING from the evidence, else 'evaluate' (status None)."""
    root = Path(archive_root)
    row = loc.exp_log
    if loc.run_dir is None:
        if row is not None and row.executed:
            where = "; its run folder is not in the archive"
            if row.success is False:
                return _log_failure(row, Path("/nonexistent") / STDOUT_NAME, where)
            return Verdict(RunStatus.INPUT_MISSING, f"{_log_ref(row)} says completed (SUCCESS {row.success}) but no "
                                                    f"run folder for {loc.cell.condition_folder} is in the archive")
        if row is not None:
            return Verdict(RunStatus.MISSING, f"never executed: {_log_ref(row)} has an empty STATUS")
        if loc.consolidation_status == "MISSING":
            return Verdict(RunStatus.MISSING, f"never executed: {loc.consolidation_manifest} lists it as MISSING "
                                              "and no experiment log ran it")
        return Verdict(RunStatus.MISSING, "never executed: no run folder, experiment-log row or consolidation entry")
    run_dir = root / loc.run_dir
    if not run_dir.is_dir():
        return Verdict(RunStatus.INPUT_MISSING, f"{loc.run_dir}: run folder named by "
                                                f"{loc.consolidation_manifest or 'the experiment log'} is absent")
    stdout = run_dir / STDOUT_NAME
    if row is not None and row.success is False:
        return _log_failure(row, stdout, "")
    trajectory = run_dir / TRAJECTORY_NAME
    if not trajectory.is_file():
        reason = failure_lines(stdout)
        if reason:
            status = RunStatus.KILLED if _KILL.search(reason) and "what()" not in reason else RunStatus.CRASH
            return Verdict(status, f"{loc.run_dir}/{STDOUT_NAME}: {reason} (no trajectory written)")
        return Verdict(RunStatus.INPUT_MISSING, f"{loc.run_dir}/{TRAJECTORY_NAME}: expected file absent")
    if trajectory.stat().st_size == 0:
        return Verdict(RunStatus.EMPTY, f"{loc.run_dir}/{TRAJECTORY_NAME}: 0 bytes (the run returned no poses)")
    return Verdict(None)
