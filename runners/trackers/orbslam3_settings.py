"""ORB-SLAM3 monocular settings files generated from a sequence's calibration.

ORB-SLAM3 1.0 reads an OpenCV YAML file in its "File.version 1.0" layout (``Camera.type: "PinHole"``,
``Camera1.fx`` ... ``Camera1.k3``, ``Camera.width`` / ``height`` / ``fps`` / ``RGB``, ``ORBextractor.*``,
``Viewer.*``). On a missing key it prints a message and calls ``exit(-1)``, so the file is checked here
(read back with OpenCV's FileStorage) before ORB-SLAM3 sees it.

ORB parameters scale with the image: ORB-SLAM's own settings use 1000 features for TUM's 640x480 and
2000 for KITTI's 1241x376, i.e. more features for wider images; the pyramid has fewer levels on small
images so that its coarsest level keeps about 60 pixels on the short side.
"""
from __future__ import annotations

import math
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any

from runners.errors import ProjectError
from runners.sequence_io import Intrinsics

REFERENCE_PIXELS = 640 * 480
REFERENCE_FEATURES = 1000
MIN_FEATURES, MAX_FEATURES = 500, 3000
COARSEST_LEVEL_PX = 60
REQUIRED_KEYS = ("Camera1.fx", "Camera1.fy", "Camera1.cx", "Camera1.cy", "Camera.width", "Camera.height",
                 "Camera.fps", "ORBextractor.nFeatures", "ORBextractor.scaleFactor", "ORBextractor.nLevels",
                 "ORBextractor.iniThFAST", "ORBextractor.minThFAST")
VIEWER = {"KeyFrameSize": 0.05, "KeyFrameLineWidth": 1.0, "GraphLineWidth": 0.9, "PointSize": 2.0,
          "CameraSize": 0.08, "CameraLineWidth": 3.0, "ViewpointX": 0.0, "ViewpointY": -0.7,
          "ViewpointZ": -1.8, "ViewpointF": 500.0}


class SettingsError(ProjectError, ValueError):
    """A settings file ORB-SLAM3 could not read (it would exit without saying which file)."""


@dataclass(frozen=True)
class OrbParameters:
    """ORB-SLAM3's ``ORBextractor.*`` block."""

    n_features: int
    scale_factor: float
    n_levels: int
    ini_th_fast: int
    min_th_fast: int

    def as_dict(self) -> dict[str, Any]:
        return asdict(self)


def scaled_orb_parameters(width: int, height: int, n_features: int = 0, scale_factor: float = 1.2,
                          n_levels: int = 0, ini_th_fast: int = 20, min_th_fast: int = 7,
                          feature_exponent: float = 1.5) -> OrbParameters:
    """ORB parameters for a ``width`` x ``height`` image; 0 for features / levels means 'scale with size'.

    Features grow as (pixels / 640x480) ** ``feature_exponent``: 1.5 gives TUM's 1000 and about 1900 for
    KITTI's 1241x376, ORB-SLAM's own choices (a linear rule would give KITTI only 1500).
    """
    if n_features <= 0:
        raw = REFERENCE_FEATURES * (width * height / REFERENCE_PIXELS) ** feature_exponent
        n_features = int(min(MAX_FEATURES, max(MIN_FEATURES, round(raw / 50) * 50)))
    if n_levels <= 0:
        ratio = min(width, height) / COARSEST_LEVEL_PX
        n_levels = int(min(8, max(1, 1 + math.floor(math.log(max(ratio, 1.0)) / math.log(scale_factor)))))
    return OrbParameters(int(n_features), float(scale_factor), int(n_levels), int(ini_th_fast), int(min_th_fast))


def settings_yaml_text(intrinsics: Intrinsics, fps: float, orb: OrbParameters) -> str:
    """The settings file for a monocular pinhole camera with OpenCV radial-tangential distortion."""
    k = list(intrinsics.distortion) + [0.0] * max(0, 4 - len(intrinsics.distortion))
    lines = ["%YAML:1.0", "# written by runners.trackers.orbslam3_settings from the sequence's calibration",
             'File.version: "1.0"', 'Camera.type: "PinHole"',
             f"Camera1.fx: {float(intrinsics.fx)!r}", f"Camera1.fy: {float(intrinsics.fy)!r}",
             f"Camera1.cx: {float(intrinsics.cx)!r}", f"Camera1.cy: {float(intrinsics.cy)!r}",
             f"Camera1.k1: {float(k[0])!r}", f"Camera1.k2: {float(k[1])!r}",
             f"Camera1.p1: {float(k[2])!r}", f"Camera1.p2: {float(k[3])!r}"]
    if len(k) > 4:
        lines.append(f"Camera1.k3: {float(k[4])!r}")
    lines += [f"Camera.width: {int(intrinsics.width)}", f"Camera.height: {int(intrinsics.height)}",
              f"Camera.fps: {max(1, round(float(fps)))}", "Camera.RGB: 1",
              f"ORBextractor.nFeatures: {orb.n_features}", f"ORBextractor.scaleFactor: {orb.scale_factor!r}",
              f"ORBextractor.nLevels: {orb.n_levels}", f"ORBextractor.iniThFAST: {orb.ini_th_fast}",
              f"ORBextractor.minThFAST: {orb.min_th_fast}"]
    lines += [f"Viewer.{name}: {value!r}" for name, value in VIEWER.items()]
    return "\n".join(lines) + "\n"


def check_settings_file(path: str | Path) -> dict[str, float]:
    """Read the file back with OpenCV's FileStorage (ORB-SLAM3's reader); ``SettingsError`` names what is
    wrong. Returns the required numeric keys."""
    import cv2

    path = Path(path)
    if not path.is_file():
        raise SettingsError(f"{path}: ORB-SLAM3 settings file not found")
    try:
        storage = cv2.FileStorage(str(path), cv2.FILE_STORAGE_READ)
    except (cv2.error, SystemError) as error:   # OpenCV 5 raises SystemError wrapping its parse error
        raise SettingsError(f"{path}: not a readable OpenCV YAML settings file ({error})") from error
    if not storage.isOpened():
        raise SettingsError(f"{path}: not a readable OpenCV YAML settings file")
    values: dict[str, float] = {}
    missing = []
    for key in REQUIRED_KEYS:
        node = storage.getNode(key)
        if node.empty() or not node.isReal() and not node.isInt():
            missing.append(key)
        else:
            values[key] = float(node.real())
    storage.release()
    if missing:
        raise SettingsError(f"{path}: ORB-SLAM3 settings lack numeric value(s) for {missing}")
    return values
