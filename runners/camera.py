"""A sequence's camera: pinhole intrinsics with distortion, read from OpenCV/ORB-SLAM style YAML files.

Below both ``runners.sequence_io`` (which reads whole sequences) and ``runners.tum_camera`` (which decides
a raw TUM folder's camera), so neither has to import the other.
"""
from __future__ import annotations

import math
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


DISTORTION_LENGTHS = (0, 4, 5, 8, 12, 14)  # what cv2.undistortPoints takes (k1 k2 p1 p2 [k3 [k4 k5 k6 [...]]])
_OPENCV_DISTORTION = ("k1", "k2", "p1", "p2", "k3")


def check_intrinsics(intrinsics: Intrinsics, where: str, frame_size: tuple[int, int] | None = None) -> Intrinsics:
    """The schema's ranges: finite positive focal lengths, a principal point inside the image, 4/5/8/12/14
    finite distortion coefficients (or none), a positive integer image size equal to the frames' (when known).
    A violation is a SequenceError naming ``where``, the field and what is accepted."""
    intr = intrinsics

    def refuse(field: str, got: object, accepts: str) -> SequenceError:
        return SequenceError(f"{where}: {field} is {got}; accepted: {accepts}")

    for name in ("fx", "fy"):
        value = float(getattr(intr, name))
        if not math.isfinite(value) or value <= 0:
            raise refuse(name, value, "a finite focal length > 0 (pixels)")
    for name in ("width", "height"):
        value = getattr(intr, name)
        if isinstance(value, bool) or not isinstance(value, (int, np.integer)) or value <= 0:
            raise refuse(f"image {name}", value, "an integer > 0 (pixels)")
    if frame_size is not None and (intr.width, intr.height) != tuple(frame_size):
        raise refuse("the image size", f"{intr.width}x{intr.height}",
                     f"the frames' size {frame_size[0]}x{frame_size[1]}")
    for name, size in (("cx", intr.width), ("cy", intr.height)):
        value = float(getattr(intr, name))
        if not math.isfinite(value) or not 0 <= value < size:
            raise refuse(name, value, f"a principal point inside the image (0 <= {name} < {size})")
    if len(intr.distortion) not in DISTORTION_LENGTHS:
        raise refuse("the distortion", f"{len(intr.distortion)} coefficient(s)",
                     f"{', '.join(map(str, DISTORTION_LENGTHS[1:]))} coefficients (OpenCV's radtan models) or none")
    bad = [v for v in intr.distortion if not math.isfinite(float(v))]
    if bad:
        raise refuse("a distortion coefficient", bad[0], "finite numbers")
    return intrinsics


def read_opencv_yaml(path: Path) -> dict[str, float | str]:
    """Top-level scalar entries of an OpenCV/ORB-SLAM YAML (``%YAML:1.0``), read by ``cv2.FileStorage`` (the
    reader ORB-SLAM itself uses): numbers as floats, strings as strings; nested maps and sequences left out."""
    import cv2

    read_text_file(path)  # missing / unreadable: named here (FileStorage only says it failed)
    try:
        storage = cv2.FileStorage(str(path), cv2.FILE_STORAGE_READ)
    except (cv2.error, SystemError) as error:
        raise SequenceError(f"{path}: not a valid OpenCV YAML file ({str(error).splitlines()[-1][:200]})") from error
    try:
        if not storage.isOpened():
            raise SequenceError(f"{path}: OpenCV cannot open it as a YAML file")
        root = storage.root()
        entries: dict[str, float | str] = {}
        for key in root.keys():
            node = root.getNode(key)
            if node.isInt() or node.isReal():
                entries[key] = float(node.real())
            elif node.isString():
                entries[key] = node.string()
        return entries
    finally:
        storage.release()


def parse_opencv_yaml(path: Path) -> dict[str, str]:
    """Top-level scalar entries of an OpenCV YAML as strings (``read_opencv_yaml``'s values, for comparisons)."""
    return {key: (repr(value) if isinstance(value, float) else value)
            for key, value in read_opencv_yaml(path).items()}


def _number_field(entries: dict, path: Path, key: str) -> float:
    value = entries.get(key)
    if not isinstance(value, float):
        got = "absent" if value is None else f"{value!r} (a string)"
        raise SequenceError(f"{path}: {key} is {got}; accepted: a number")
    return value


def intrinsics_from_opencv_yaml(path: Path, width: int, height: int) -> Intrinsics:
    """Camera of an OpenCV/ORB-SLAM YAML: ``Camera.fx/fy/cx/cy`` required; ``Camera.k1 k2 p1 p2 k3`` optional
    (absent ones are 0: four coefficients, five with ``k3``); ``Camera.width``/``height`` (or ``w``/``h``)
    optional, else the frames' size; checked by ``check_intrinsics`` against the frames' size."""
    entries = read_opencv_yaml(path)
    fx, fy, cx, cy = (_number_field(entries, path, f"Camera.{k}") for k in ("fx", "fy", "cx", "cy"))
    given = {k: _number_field(entries, path, f"Camera.{k}") for k in _OPENCV_DISTORTION if f"Camera.{k}" in entries}
    distortion: tuple[float, ...] = ()
    if any(given.values()):
        names = _OPENCV_DISTORTION if "k3" in given else _OPENCV_DISTORTION[:4]
        distortion = tuple(given.get(k, 0.0) for k in names)
    size = []
    for names, frames in ((("Camera.width", "Camera.w"), width), (("Camera.height", "Camera.h"), height)):
        key = next((k for k in names if k in entries), None)
        value = frames if key is None else _number_field(entries, path, key)
        if value != int(value):
            raise SequenceError(f"{path}: {key} is {value!r}; accepted: an integer (pixels)")
        size.append(int(value))
    return check_intrinsics(Intrinsics(fx, fy, cx, cy, size[0], size[1], distortion), str(path), (width, height))


_VSLAMLAB_ACCEPTS = ("VSLAM-LAB calibration.yaml: 'cameras:' a list of mappings, the one with cam_name rgb_0 "
                     "(else the first) having focal_length [fx, fy], principal_point [cx, cy], optional "
                     "image_dimension [w, h], distortion_coefficients (4, 5, 8, 12 or 14), depth_factor > 0")


def _numbers(path: Path, camera: dict, key: str, length: int | None, *, optional: bool = False) -> list[float] | None:
    """``camera[key]`` as a list of finite numbers (of ``length`` when given), else a SequenceError naming it."""
    value = camera.get(key)
    if value is None and optional:
        return None
    ok = isinstance(value, list) and all(isinstance(v, (int, float)) and not isinstance(v, bool) and
                                         math.isfinite(v) for v in value)
    if not ok or (length is not None and len(value) != length):
        shape = f"a list of {length} numbers" if length is not None else "a list of numbers"
        raise SequenceError(f"{path}: cameras[rgb_0].{key} is {value!r}; accepted: {shape}")
    return [float(v) for v in value]


def vslamlab_camera(path: Path, width: int, height: int) -> tuple[Intrinsics, float | None]:
    """Camera and depth factor of a VSLAM-LAB ``calibration.yaml``, parsed by PyYAML against its schema
    (``_VSLAMLAB_ACCEPTS``); a ``%YAML:1.0`` file is the OpenCV form (``intrinsics_from_opencv_yaml``)."""
    import yaml

    text = read_text_file(path)
    if text.lstrip().startswith("%YAML:1.0"):
        entries = read_opencv_yaml(path)
        factor = entries.get("depth_factor", entries.get("DepthMapFactor"))
        if factor is not None and (not isinstance(factor, float) or not factor > 0):
            raise SequenceError(f"{path}: depth_factor is {factor!r}; accepted: a number > 0")
        return intrinsics_from_opencv_yaml(path, width, height), factor
    try:
        data = yaml.safe_load(text)
    except yaml.YAMLError as error:
        raise SequenceError(f"{path}: invalid YAML ({error})") from error
    cameras = data.get("cameras") if isinstance(data, dict) else None
    if not isinstance(cameras, list) or not cameras or not all(isinstance(c, dict) for c in cameras):
        got = f"top level {type(data).__name__}" if not isinstance(data, dict) else f"cameras: {cameras!r}"
        raise SequenceError(f"{path}: {got[:120]}; accepted: {_VSLAMLAB_ACCEPTS}")
    camera = next((c for c in cameras if c.get("cam_name") == "rgb_0"), cameras[0])
    if camera.get("cam_model", "pinhole") != "pinhole":
        raise SequenceError(f"{path}: cam_model is {camera.get('cam_model')!r}; accepted: pinhole")
    fx, fy = _numbers(path, camera, "focal_length", 2)
    cx, cy = _numbers(path, camera, "principal_point", 2)
    size = _numbers(path, camera, "image_dimension", 2, optional=True) or [width, height]
    if any(v != int(v) for v in size):
        raise SequenceError(f"{path}: cameras[rgb_0].image_dimension is {size!r}; accepted: two integers [w, h]")
    w, h = (int(v) for v in size)
    if (w, h) == (0, 0):
        w, h = width, height
    distortion = tuple(_numbers(path, camera, "distortion_coefficients", None, optional=True) or ())
    factor = camera.get("depth_factor")
    if factor is not None and (isinstance(factor, bool) or not isinstance(factor, (int, float)) or not factor > 0):
        raise SequenceError(f"{path}: cameras[rgb_0].depth_factor is {factor!r}; accepted: a number > 0")
    intrinsics = check_intrinsics(Intrinsics(fx, fy, cx, cy, w, h, distortion), str(path), (width, height))
    return intrinsics, (float(factor) if factor else None)
