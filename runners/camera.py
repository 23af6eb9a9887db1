"""A sequence's camera: pinhole intrinsics with distortion, read from OpenCV/ORB-SLAM style YAML files.

Below both ``runners.sequence_io`` (which reads whole sequences) and ``runners.tum_camera`` (which decides
a raw TUM folder's camera), so neither has to import the other.
"""
from __future__ import annotations

import re
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from runners.errors import SequenceError

# TUM RGB-D per-camera intrinsics (fx, fy, cx, cy, k1, k2, p1, p2, k3), as published by TUM and VSLAM-LAB
# (https://cvg.cit.tum.de/data/datasets/rgbd-dataset/file_formats: freiburg3 images are already undistorted).
TUM_CAMERA_DEFAULTS: dict[str, tuple[float, ...]] = {
    "freiburg1": (517.306408, 516.469215, 318.643040, 255.313989, 0.262383, -0.953104, -0.005358, 0.002628, 1.163314),
    "freiburg2": (520.908620, 521.007327, 325.141443, 249.701764, 0.231222, -0.784899, -0.003257, -0.000105, 0.917205),
    "freiburg3": (535.4, 539.2, 320.1, 247.6, 0.0, 0.0, 0.0, 0.0, 0.0),
}



@dataclass(frozen=True)
class Intrinsics:
    """Pinhole intrinsics in pixels plus OpenCV radtan distortion (k1, k2, p1, p2[, k3]) if any."""

    fx: float
    fy: float
    cx: float
    cy: float
    width: int
    height: int
    distortion: tuple[float, ...] = ()

    def matrix(self) -> np.ndarray:
        """The 3x3 camera matrix K."""
        return np.array([[self.fx, 0.0, self.cx], [0.0, self.fy, self.cy], [0.0, 0.0, 1.0]])


def read_text_file(path: Path) -> str:
    """The file's text, or a SequenceError naming it (missing, unreadable, not UTF-8)."""
    try:
        return path.read_text(encoding="utf-8")
    except FileNotFoundError as error:
        raise SequenceError(f"{path}: file is missing") from error
    except (OSError, UnicodeDecodeError) as error:
        raise SequenceError(f"{path}: cannot read ({error})") from error


def parse_opencv_yaml(path: Path) -> dict[str, str]:
    """Flat ``key: value`` pairs of an OpenCV/ORB-SLAM style YAML (``%YAML:1.0``), values as strings."""
    pairs: dict[str, str] = {}
    for line in read_text_file(path).splitlines():
        match = re.match(r"^\s*([A-Za-z_][\w.]*)\s*:\s*([^#]*?)\s*(#.*)?$", line)
        if match and match.group(2):
            pairs[match.group(1)] = match.group(2)
    return pairs


def intrinsics_from_opencv_yaml(path: Path, width: int, height: int) -> Intrinsics:
    pairs = parse_opencv_yaml(path)
    try:
        fx, fy, cx, cy = (float(pairs[f"Camera.{k}"]) for k in ("fx", "fy", "cx", "cy"))
    except (KeyError, ValueError) as error:
        raise SequenceError(f"{path}: missing or invalid Camera.fx/fy/cx/cy ({error})") from error
    distortion = tuple(float(pairs[f"Camera.{k}"]) for k in ("k1", "k2", "p1", "p2", "k3")
                       if f"Camera.{k}" in pairs)
    if distortion and not any(distortion):
        distortion = ()
    w = int(float(pairs.get("Camera.w", pairs.get("Camera.width", width))))
    h = int(float(pairs.get("Camera.h", pairs.get("Camera.height", height))))
    return Intrinsics(fx, fy, cx, cy, w, h, distortion)
