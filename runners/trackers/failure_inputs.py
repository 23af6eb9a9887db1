"""Sequences that must make a tracker fail: real frames, then noise or black frames (optionally real again)."""
from __future__ import annotations

import shutil
from enum import Enum
from pathlib import Path

import numpy as np

from runners.sequence_io import Sequence, load_sequence, output_frame_path, write_frame, write_sequence_metadata


class FailureFrames(str, Enum):
    """What replaces the frames after the real prefix (values are config strings)."""

    NOISE = "noise"   # uniform random uint8 pixels
    BLACK = "black"   # all zeros


def write_sequence_with_failure_tail(source: str | Path | Sequence, out_dir: str | Path, n_real: int,
                                     n_failure: int, kind: FailureFrames | str = FailureFrames.NOISE,
                                     seed: int = 0, n_resume: int = 0) -> Path:
    """Copy the first ``n_real`` frames of ``source``, replace the next ``n_failure`` by noise/black frames,
    then (``n_resume`` > 0) copy the real frames that follow them again.

    The copy keeps the source's layout, timestamps, calibration and ground truth (frame lists are
    rewritten for exactly ``n_real + n_failure + n_resume`` frames)."""
    sequence = source if isinstance(source, Sequence) else load_sequence(source)
    n_total = n_real + n_failure + n_resume
    if n_total > len(sequence):
        raise ValueError(f"{sequence.root}: has {len(sequence)} frames, {n_total} requested")
    head = sequence.head(n_total)
    out_dir = Path(out_dir)
    kind = FailureFrames(kind)
    rng = np.random.default_rng(seed)
    shape = (head.intrinsics.height, head.intrinsics.width)
    for index in range(n_total):
        target = output_frame_path(head, out_dir, index)
        real = index < n_real or index >= n_real + n_failure
        if real and head.frame_paths[index].suffix.lower() == ".png":
            target.parent.mkdir(parents=True, exist_ok=True)
            shutil.copyfile(head.frame_paths[index], target)
        elif real:
            write_frame(target, head.read_frame(index, "gray"))
        elif kind == FailureFrames.NOISE:
            write_frame(target, rng.integers(0, 256, shape, dtype=np.uint8))
        else:
            write_frame(target, np.zeros(shape, dtype=np.uint8))
    write_sequence_metadata(head, out_dir, copy_depth=False)
    return out_dir
