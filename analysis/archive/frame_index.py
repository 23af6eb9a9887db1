"""The frames a tracker was given (``rgb_exp.txt``) and which frame each estimated pose belongs to.

Shared by the audit (``analysis.archive.audit``) and the fast re-evaluation (``analysis.archive.reevaluation``): both
associate poses with ground truth by frame index, and neither should import the other.
"""
from __future__ import annotations

import os
import re
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd

from runners.trajectory_io import EmptyTrajectoryError, TrajectoryFormatError
from runners.vocabulary import SYNTHETIC_BRANCHES, Branch

FRAME_MAP_TOL_S = 1e-3     # an estimated pose belongs to the frame whose stamp is this close
# the groups re-evaluated by frame index: clean KITTI and the synthetic branches (4Seasons is real, not KITTI)
KITTI_BRANCHES = tuple(b.value for b in (Branch.CLEAN, *SYNTHETIC_BRANCHES))
REEVALUATED_STATUSES = ("OK", "UNASSOCIABLE")  # run statuses whose trajectory is re-evaluated


_FRAME_STEM = re.compile(r"(\d+)$")


_FRAME_LINE = re.compile(r"^[ \t]*(\S+)[ \t]+(?:\S*/)?[^/\s]*?(\d+)(?:\.[^./\s]*)?[ \t]*$", re.M)


def _fast_frame_index(text: str) -> pd.DataFrame | None:
    """All lines parsed by one regex pass, or None when any line needs the validating loop (for its message)."""
    if "#" in text:
        return None
    rows = _FRAME_LINE.findall(text)
    if not rows or len(rows) != sum(1 for line in text.splitlines() if line.strip()):
        return None
    try:
        stamps = np.fromiter((float(r[0]) for r in rows), dtype=float, count=len(rows))
    except ValueError:
        return None
    return pd.DataFrame({"stamp": stamps, "frame": np.fromiter((int(r[1]) for r in rows), dtype=int, count=len(rows))})


def read_frame_index(path: str | os.PathLike) -> pd.DataFrame:
    """``rgb_exp.txt`` as (stamp, frame): the timestamp given to the tracker and the image's frame number."""
    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"{path}: frame list does not exist")
    text = path.read_text(encoding="utf-8")
    fast = _fast_frame_index(text)
    if fast is not None:
        return fast
    stamps, frames = [], []
    for no, line in enumerate(text.splitlines(), start=1):
        if not line.strip() or line.lstrip().startswith("#"):
            continue
        tokens = line.split()
        match = (_FRAME_STEM.search(os.path.splitext(os.path.basename(tokens[-1]))[0]) if len(tokens) == 2
                 else None)
        if match is None:
            raise TrajectoryFormatError(path, f"line {no}: expected 'timestamp .../<frame number>.png': {line[:80]!r}")
        try:
            stamps.append(float(tokens[0]))
        except ValueError:
            raise TrajectoryFormatError(path, f"line {no}: non-numeric timestamp {tokens[0]!r}") from None
        frames.append(int(match.group(1)))
    if not stamps:
        raise EmptyTrajectoryError(path, "frame list has no frames")
    return pd.DataFrame({"stamp": np.asarray(stamps, dtype=float), "frame": np.asarray(frames, dtype=int)})


def map_poses_to_frames(est_stamps: np.ndarray, frames: pd.DataFrame,
                        tol: float = FRAME_MAP_TOL_S) -> tuple[np.ndarray, np.ndarray]:
    """Frame number of each estimated pose (the frame whose given stamp is within ``tol``); mask of mapped poses."""
    given = frames["stamp"].to_numpy()
    pos = np.clip(np.searchsorted(given, est_stamps), 1, max(len(given) - 1, 1))
    left_closer = np.abs(est_stamps - given[pos - 1]) <= np.abs(given[np.minimum(pos, len(given) - 1)] - est_stamps)
    pos = np.where(left_closer, pos - 1, pos) if len(given) > 1 else np.zeros_like(pos)
    mapped = np.abs(given[pos] - est_stamps) <= tol
    return frames["frame"].to_numpy()[pos], mapped


def archive_path(root: Path, text: object) -> Path | None:
    """A run-table path (absolute, or relative to the archive's root), or None when the table has none."""
    if not isinstance(text, str) or not text:
        return None
    path = Path(text)
    return path if path.is_absolute() else root / path


def ground_truth_arrays(ground_truths: dict[str, Any]) -> dict[str, np.ndarray]:
    """Each sequence's ground truth as an (n, 8) TUM float array (``GroundTruth.data`` or the array itself)."""
    out = {}
    for seq, truth in ground_truths.items():
        data = getattr(truth, "data", truth)
        if data is not None:
            out[str(seq)] = np.asarray(data, dtype=float)
    return out
