"""The one loader and the one full input check of every entry point: tracker CLIs, sweep runs, generation, live study.

Bad input is never a tracker's failure: a truncated, undecodable or differently sized frame, a camera with
NaN/inf/non-positive intrinsics, a principal point outside the image, unsorted timestamps or a sequence too
short to evaluate would otherwise surface as a CRASH, an EMPTY or an UNASSOCIABLE run and lower the
valid-run rate. Found here, it is a ``PreflightError``: a ``SetupError`` (the runner records ``SETUP_ERROR``,
the configuration stays missing, never failed) and a ``SequenceError`` (a tracker command line exits 2 with
the message). The message names the file and the problem. ``open_sequence`` is the path every entry point
takes, so they refuse the same bad input the same way, before any work.
"""
from __future__ import annotations

import hashlib
import os
import sys
import tempfile
from contextlib import contextmanager
from pathlib import Path
from typing import Iterator

import numpy as np

from runners.camera import check_intrinsics
from runners.errors import OutputError, SetupError
from runners.sequence_io import Sequence, SequenceError, load_sequence
from runners.trajectory_io import MIN_POSES

# Set by the runner in a tracker's environment: the frame manifest it has just checked, every frame decoded; a
# tracker command line given the same manifest does not decode every frame a second time (its cheap checks stay).
PREFLIGHTED_VAR = "FOD_PREFLIGHTED"
MIN_FRAMES = MIN_POSES  # fewer frames than evaluation needs poses: nothing a tracker does can be evaluated
# libjpeg's warnings about damaged data (it decodes on, filling what it lost with one flat value)
_JPEG_DAMAGE = (b"Corrupt JPEG data", b"Premature end of JPEG file", b"JPEG datastream contains no image")


class PreflightError(SetupError, SequenceError):
    """The input sequence cannot be tracked as given (the message names the file and the problem)."""


def check_structure(sequence: Sequence) -> None:
    """Frames exist and are non-empty files, KITTI frames are numbered without gaps, timestamps are finite and
    strictly increasing, and there are at least ``MIN_FRAMES`` frames."""
    root = sequence.root
    if len(sequence) < MIN_FRAMES:
        raise PreflightError(f"bad input sequence: {root}: {len(sequence)} frame(s); accepted: at least {MIN_FRAMES} "
                             f"(evaluation needs {MIN_POSES} poses)")
    missing = [path for path in sequence.frame_paths if not path.is_file()]
    if missing:
        raise PreflightError(f"bad input sequence: {len(missing)} of {len(sequence)} frames are missing, "
                             f"first {missing[0]}: frame file is missing")
    if str(getattr(sequence.layout, "value", sequence.layout)) == "kitti":
        for position, path in enumerate(sequence.frame_paths):
            if not path.stem.isdigit() or int(path.stem) != position:
                raise PreflightError(f"bad input sequence: frame {path.parent / f'{position:06d}{path.suffix}'} is "
                                     f"missing (found {path.name} at position {position} of image_0/)")
    empty = [path for path in sequence.frame_paths if path.stat().st_size == 0]
    if empty:
        raise PreflightError(f"bad input sequence: {len(empty)} frames are empty files, first {empty[0]}: file is empty")
    stamps = np.asarray(sequence.timestamps, dtype=np.float64)
    if stamps.size != len(sequence) or not np.all(np.isfinite(stamps)) or np.any(np.diff(stamps) <= 0):
        raise PreflightError(f"bad input sequence: {root} timestamps are not finite and strictly increasing")


def check_calibration(sequence: Sequence) -> None:
    """The camera schema's ranges (``runners.camera.check_intrinsics``) against the first frame's size."""
    where = f"bad input sequence: {sequence.root}: camera from {sequence.camera_source or 'the calibration'}"
    try:
        check_intrinsics(sequence.intrinsics, where)
    except SequenceError as error:
        raise PreflightError(str(error)) from error


@contextmanager
def _codec_messages() -> Iterator[list[bytes]]:
    """What native code writes to file descriptor 2 meanwhile (libjpeg's warnings), as one item; passed on."""
    found: list[bytes] = []
    sys.stderr.flush()
    saved = os.dup(2)
    with tempfile.TemporaryFile() as capture:
        os.dup2(capture.fileno(), 2)
        try:
            yield found
        finally:
            os.dup2(saved, 2)
            os.close(saved)
            capture.seek(0)
            found.append(capture.read())
    others = b"\n".join(line for line in found[0].splitlines() if not line.startswith(_JPEG_DAMAGE))
    if others.strip():
        sys.stderr.write(others.decode(errors="replace") + "\n")


def flat_fill_fraction(image: np.ndarray) -> float:
    """Share of the image's rows, from the bottom up, that are one single value (what libjpeg fills in)."""
    rows = image.reshape(image.shape[0], -1)
    value = rows[-1, 0]
    flat = np.all(rows == value, axis=1)
    return float(np.argmin(flat[::-1]) if not flat.all() else len(flat)) / len(flat)


def _read_checked(sequence: Sequence, index: int) -> np.ndarray:
    path = sequence.frame_paths[index]
    if path.suffix.lower() not in (".jpg", ".jpeg"):
        return sequence.read_frame(index, "gray")
    with _codec_messages() as messages:
        image = sequence.read_frame(index, "gray")
    damage = next((line for line in messages[0].splitlines() if line.startswith(_JPEG_DAMAGE)), None)
    if damage is not None:
        raise SequenceError(f"{path}: damaged JPEG: the decoder reported {damage.decode(errors='replace')!r}; "
                            f"{flat_fill_fraction(image):.0%} of the image is one flat fill value")
    return image


def check_frames(sequence: Sequence) -> None:
    """Decode every frame (as the trackers will, gray) and check its size against the sequence's camera; a JPEG
    that libjpeg reports damaged (it would decode on, filling the rest with one value) is refused."""
    for index in range(len(sequence)):
        try:
            _read_checked(sequence, index)  # refuses missing, truncated, damaged, undecodable, differently sized
        except SequenceError as error:
            raise PreflightError(f"bad input sequence: frame {index}: {error}") from error


def preflight(sequence: Sequence) -> Sequence:
    """The whole check of a loaded sequence (cheap ones first); returns the sequence for chaining."""
    check_structure(sequence)
    check_calibration(sequence)
    check_frames(sequence)
    return sequence


def frame_manifest_sha256(sequence: Sequence) -> str:
    """sha256 of the frame list (relative path, size, time of every frame): what the runner's preflight saw."""
    manifest = hashlib.sha256()
    for path, t in zip(sequence.frame_paths, np.asarray(sequence.timestamps, dtype=np.float64)):
        manifest.update(f"{path.relative_to(sequence.root).as_posix()}\t{path.stat().st_size}\t{t!r}\n".encode())
    return manifest.hexdigest()


def open_sequence(path: str | Path, *, max_frames: int | None = None, decode: bool = True,
                  checked_manifest: str | None = None) -> Sequence:
    """Load ``path`` and check it (every entry point's one way in): the loader's schema, then ``check_structure``
    and ``check_calibration`` on the whole sequence, then (``decode``) every frame of its first ``max_frames``
    (all by default) decoded, unless ``checked_manifest`` is this sequence's ``frame_manifest_sha256`` (the
    runner decoded them just before). Any problem is a ``PreflightError`` naming the file and what is accepted."""
    try:
        sequence = load_sequence(path)
    except (SequenceError, OSError) as error:
        raise PreflightError(f"bad input sequence: {error}") from error
    check_structure(sequence)
    check_calibration(sequence)
    decode = decode and not (checked_manifest and checked_manifest == frame_manifest_sha256(sequence))
    if max_frames is not None:
        sequence = sequence.head(max_frames)
    if decode:
        check_frames(sequence)
    return sequence


def check_output_dir(path: str | Path, what: str = "output folder") -> Path:
    """``path`` is (or is created as) a folder this process can write a file in, checked before any work: an
    ``OutputError`` naming the folder otherwise (a tracker would else track every frame, then fail to write)."""
    folder = Path(path).expanduser()
    try:
        folder.mkdir(parents=True, exist_ok=True)
        if not folder.is_dir():
            raise NotADirectoryError(f"{folder} is not a folder")
        with tempfile.NamedTemporaryFile(dir=folder, prefix=".write-check-"):
            pass
    except OSError as error:
        raise OutputError(f"{what} {folder} cannot be written ({type(error).__name__}: {error}); accepted: a "
                          f"writable folder (or a path where one can be created)") from error
    return folder
