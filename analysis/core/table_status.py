"""The run table's status of a run and its validity V_r: one vocabulary for the archive's and the live runs.

It sits in ``core`` because evaluation records store these values (``analysis.core.evaluate``) and both the
archive's run table and the live study's table read them; how the archive's own evidence decides a status
stays in ``analysis.archive.run_status``.
"""
from __future__ import annotations

from enum import Enum


class RunStatus(str, Enum):
    """What became of one configuration's run; the values are the strings the run table holds."""

    OK = "OK"  # evaluable trajectory (metrics recomputed, or archived where no ground truth is here)
    EMPTY = "EMPTY"  # the run finished but returned no poses
    CRASH = "CRASH"  # the process failed (message: the log line that says why)
    KILLED = "KILLED"  # killed for memory/swap or time
    UNASSOCIABLE = "UNASSOCIABLE"  # poses, but none associate with the ground truth
    MISSING = "MISSING"  # never executed
    MALFORMED = "MALFORMED"  # trajectory file unreadable (header, NaN/inf, columns, timestamps, < 3 poses)
    INPUT_MISSING = "INPUT_MISSING"  # a file the evidence says should exist is absent
    CHECKSUM_MISMATCH = "CHECKSUM_MISMATCH"  # a source file's sha256 differs from the archive manifest
    UNEVALUABLE = "UNEVALUABLE"  # the run's record or its sequence cannot be evaluated (message says why)


# Failures attributable to the tracker: they count against validity V_r.
TRACKER_FAILURES = frozenset({RunStatus.EMPTY, RunStatus.CRASH, RunStatus.KILLED, RunStatus.UNASSOCIABLE})
# No verdict about the tracker is possible: validity stays missing.
NO_VERDICT = frozenset({RunStatus.MISSING, RunStatus.MALFORMED, RunStatus.INPUT_MISSING,
                        RunStatus.CHECKSUM_MISMATCH, RunStatus.UNEVALUABLE})


def validity(status: RunStatus) -> bool | None:
    """V_r: True for an evaluable trajectory, False for a tracker failure, None where no verdict is possible."""
    if status is RunStatus.OK:
        return True
    return False if status in TRACKER_FAILURES else None
