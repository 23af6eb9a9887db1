"""The full input check before a tracker starts: every frame decodes, all have one size, the calibration is finite.

Bad input is never a tracker's failure: a truncated, undecodable or differently sized frame, or a camera
with NaN/inf/non-positive intrinsics, would otherwise surface as a CRASH or an EMPTY run and lower the
valid-run rate. Found here, it is a ``PreflightError`` (a ``SetupError``), which the runner records as
``SETUP_ERROR`` (the configuration stays missing, never failed). The message names the file and the problem.
"""
from __future__ import annotations

import math

from runners.adapters.base import SetupError
from runners.sequence_io import Sequence, SequenceError


class PreflightError(SetupError):
    """The input sequence cannot be tracked as given (the message names the file and the problem)."""


def check_calibration(sequence: Sequence) -> None:
    """Finite, positive focal lengths and image size; finite principal point and distortion."""
    intr = sequence.intrinsics
    where = sequence.camera_source or "the calibration"
    values = {"fx": intr.fx, "fy": intr.fy, "cx": intr.cx, "cy": intr.cy,
              **{f"distortion[{i}]": v for i, v in enumerate(intr.distortion)}}
    bad = {name: value for name, value in values.items() if not math.isfinite(float(value))}
    if bad:
        raise PreflightError(f"bad input sequence: {sequence.root}: camera from {where} has non-finite values {bad}")
    if intr.fx <= 0 or intr.fy <= 0 or intr.width <= 0 or intr.height <= 0:
        raise PreflightError(f"bad input sequence: {sequence.root}: camera from {where}: focal lengths and image "
                             f"size must be positive (fx={intr.fx}, fy={intr.fy}, {intr.width}x{intr.height})")


def check_frames(sequence: Sequence) -> None:
    """Decode every frame (as the trackers will, gray) and check its size against the sequence's camera."""
    for index in range(len(sequence)):
        try:
            sequence.read_frame(index, "gray")  # refuses missing, truncated, undecodable and differently sized
        except SequenceError as error:
            raise PreflightError(f"bad input sequence: frame {index}: {error}") from error


def preflight(sequence: Sequence) -> Sequence:
    """The whole check (calibration first: it is cheap); returns the sequence for chaining."""
    check_calibration(sequence)
    check_frames(sequence)
    return sequence
