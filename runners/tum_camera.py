"""The camera of a raw TUM RGB-D folder: its own intrinsics file, else the one TUM camera its name identifies.

A folder name decides only when it is unambiguous (``rgbd_dataset_freiburg2_desk``, ``tum_fr1_xyz_head90``);
anything else is refused with a ``SequenceError`` that says what to add, never guessed (a freiburg2 or
freiburg3 sequence read with freiburg1's camera gives silently wrong runs). Copies whose camera came from
the name get it written as ``TUM_INTRINSICS_FILE`` (a copy's folder, e.g. ``repeat=0``, names no camera).
"""
from __future__ import annotations

import re
from pathlib import Path

from runners.camera import (
    TUM_CAMERA_DEFAULTS,
    Intrinsics,
    check_intrinsics,
    intrinsics_from_opencv_yaml,
    read_opencv_yaml,
)
from runners.errors import SequenceError

# A TUM camera named in a folder name: ``rgbd_dataset_freiburg2_desk``, ``tum_fr1_xyz_head90``, ``fr3_office``.
_TUM_CAMERA_NAME = re.compile(r"(?<![a-z0-9])(?:freiburg|fr)([123])(?![0-9])")
TUM_INTRINSICS_FILE = "intrinsics/Monocular_camera.yaml"  # written into copies whose camera had no file


def tum_camera_of(name: str) -> str | None:
    """``freiburgN`` when ``name`` names exactly one TUM RGB-D camera, else None (no or conflicting names)."""
    found = {f"freiburg{digit}" for digit in _TUM_CAMERA_NAME.findall(name.lower())}
    return found.pop() if len(found) == 1 else None


def camera_files(root: Path) -> list[Path]:
    """The YAML files that may hold a raw TUM folder's camera: exactly ``intrinsics*/*.yaml``, monocular ones
    first. A stray ``*.yaml`` at the root (e.g. a KITTI ORB-SLAM settings file copied in) is never taken."""
    files = sorted(p for p in root.glob("intrinsics*/*.yaml") if p.is_file())
    return sorted(files, key=lambda p: ("monocular" not in p.name.lower(), p.as_posix()))


def tum_intrinsics(root: Path, width: int, height: int) -> tuple[Intrinsics, str]:
    """Intrinsics of a raw TUM folder and where they came from: an intrinsics YAML in the folder, else the
    official values of the one TUM camera its name identifies; anything else is refused (never a guess)."""
    for candidate in camera_files(root):
        if "Camera.fx" in read_opencv_yaml(candidate):
            return intrinsics_from_opencv_yaml(candidate, width, height), candidate.relative_to(root).as_posix()
    camera = tum_camera_of(root.name)
    if camera is None:
        raise SequenceError(
            f"{root}: no camera calibration. Add calibration.yaml (VSLAM-LAB format, see README 'Sequence formats'), "
            f"or an OpenCV-style intrinsics/<name>.yaml with Camera.fx/fy/cx/cy (a *.yaml at the folder's root is not "
            f"read), or name the folder after its TUM "
            f"camera (e.g. rgbd_dataset_freiburg2_desk)")
    fx, fy, cx, cy, *dist = TUM_CAMERA_DEFAULTS[camera]
    source = f"TUM {camera} (official intrinsics, camera named by the folder name)"
    intrinsics = Intrinsics(fx, fy, cx, cy, width, height, tuple(dist) if any(dist) else ())
    return check_intrinsics(intrinsics, f"{root}: {source}", (width, height)), source


def intrinsics_yaml(intrinsics: Intrinsics) -> str:
    """An OpenCV/ORB-SLAM style YAML of ``intrinsics`` (what the TUM reader accepts in ``intrinsics/``)."""
    names = ("k1", "k2", "p1", "p2", "k3")
    lines = ["%YAML:1.0", f"Camera.fx: {intrinsics.fx!r}", f"Camera.fy: {intrinsics.fy!r}",
             f"Camera.cx: {intrinsics.cx!r}", f"Camera.cy: {intrinsics.cy!r}"]
    lines += [f"Camera.{k}: {float(v)!r}" for k, v in zip(names, intrinsics.distortion)]
    lines += [f"Camera.width: {intrinsics.width}", f"Camera.height: {intrinsics.height}"]
    return "\n".join(lines) + "\n"
