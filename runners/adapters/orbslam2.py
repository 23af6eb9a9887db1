"""Adapter for ORB-SLAM2's monocular examples (``mono_tum`` / ``mono_kitti``) as a user builds them.

Install (upstream github.com/raulmur/ORB_SLAM2): build Pangolin, OpenCV, Eigen3, then ``./build.sh`` in the
checkout; untar ``Vocabulary/ORBvoc.txt.tar.gz``. Options: ``executable`` (``.../Examples/Monocular/mono_tum``
or ``mono_kitti``), ``vocabulary`` (``.../Vocabulary/ORBvoc.txt``), optional ``orb`` (dict overriding
``nFeatures`` 2000, ``scaleFactor`` 1.2, ``nLevels`` 8, ``iniThFAST`` 20, ``minThFAST`` 7), ``rgb_order``
(``Camera.RGB``, default 1), ``xvfb`` (prefix ``xvfb-run -a``: the examples open a Pangolin viewer and need
a display), ``version``. The adapter writes a settings YAML from the sequence's calibration in ORB-SLAM2's
own format, stages the frames as the example expects (``rgb.txt`` with 3 header lines for ``mono_tum``;
``image_0/NNNNNN.png`` + ``times.txt`` for ``mono_kitti``) and runs
``<executable> <vocabulary> <settings.yaml> <staged sequence>`` in the work folder, where the example saves
``KeyFrameTrajectory.txt`` (keyframes only, TUM layout, times printed with 6 decimals and snapped back to
the sequence's own frame times).
"""
from __future__ import annotations

import re
from enum import Enum
from pathlib import Path
from typing import Any

import numpy as np

from runners.adapters.base import AdapterKind, PreparedRun, SetupError, TrackerAdapter, require_executable, require_file
from runners.adapters.staging import format_time, frame_rate, link_frames, write_frame_list
from runners.atomic_io import atomic_write_text
from runners.run_record import TimestampSource
from runners.sequence_io import Intrinsics, Sequence

KEYFRAME_TRAJECTORY = "KeyFrameTrajectory.txt"
DEFAULT_ORB = {"nFeatures": 2000, "scaleFactor": 1.2, "nLevels": 8, "iniThFAST": 20, "minThFAST": 7}
DEFAULT_VIEWER = {"KeyFrameSize": 0.1, "KeyFrameLineWidth": 1, "GraphLineWidth": 1, "PointSize": 2,
                  "CameraSize": 0.15, "CameraLineWidth": 2, "ViewpointX": 0, "ViewpointY": -10,
                  "ViewpointZ": -0.1, "ViewpointF": 2000}


class OrbSlam2Example(str, Enum):
    """Which monocular example program is called (they read different input layouts)."""

    MONO_TUM = "mono_tum"
    MONO_KITTI = "mono_kitti"


def settings_yaml_text(intrinsics: Intrinsics, fps: float, orb: dict[str, Any] | None = None,
                       rgb_order: int = 1) -> str:
    """An ORB-SLAM2 monocular settings file (``%YAML:1.0``, ``Camera.*``, ``ORBextractor.*``, ``Viewer.*``)."""
    params = {**DEFAULT_ORB, **(orb or {})}
    unknown = sorted(set(params) - set(DEFAULT_ORB))
    if unknown:
        raise SetupError(f"unknown ORB-SLAM2 ORBextractor parameter(s) {unknown}; known: {sorted(DEFAULT_ORB)}")
    k = list(intrinsics.distortion) + [0.0] * max(0, 4 - len(intrinsics.distortion))
    lines = ["%YAML:1.0", "",
             "#" + "-" * 92, "# Camera Parameters (written by runners.adapters.orbslam2 from the sequence)",
             "#" + "-" * 92, "",
             f"Camera.fx: {intrinsics.fx!r}", f"Camera.fy: {intrinsics.fy!r}",
             f"Camera.cx: {intrinsics.cx!r}", f"Camera.cy: {intrinsics.cy!r}", "",
             f"Camera.k1: {float(k[0])!r}", f"Camera.k2: {float(k[1])!r}",
             f"Camera.p1: {float(k[2])!r}", f"Camera.p2: {float(k[3])!r}"]
    if len(k) > 4:
        lines.append(f"Camera.k3: {float(k[4])!r}")
    lines += ["", f"Camera.width: {int(intrinsics.width)}", f"Camera.height: {int(intrinsics.height)}", "",
              "# Camera frames per second", f"Camera.fps: {round(float(fps), 6)!r}", "",
              "# Color order of the images (0: BGR, 1: RGB. It is ignored if images are grayscale)",
              f"Camera.RGB: {int(rgb_order)}", "",
              "#" + "-" * 92, "# ORB Parameters", "#" + "-" * 92, "",
              f"ORBextractor.nFeatures: {int(params['nFeatures'])}",
              f"ORBextractor.scaleFactor: {float(params['scaleFactor'])!r}",
              f"ORBextractor.nLevels: {int(params['nLevels'])}",
              f"ORBextractor.iniThFAST: {int(params['iniThFAST'])}",
              f"ORBextractor.minThFAST: {int(params['minThFAST'])}", "",
              "#" + "-" * 92, "# Viewer Parameters", "#" + "-" * 92]
    lines += [f"Viewer.{name}: {value}" for name, value in DEFAULT_VIEWER.items()]
    return "\n".join(lines) + "\n"


_TRACK_LOST = re.compile(r"Track lost soon after initiali[sz]ation")
_RESET = re.compile(r"System Reseting|Reseting Local Mapper|Resetting")
_NEW_MAP = re.compile(r"New Map created with (\d+) points")
_N_IMAGES = re.compile(r"Images in the sequence:\s*(\d+)")


def parse_orbslam2_log(text: str) -> dict[str, Any]:
    """ORB-SLAM2's own signals: initialisations, early track losses, resets, loops, the normal end."""
    maps = [int(n) for n in _NEW_MAP.findall(text)]
    images = _N_IMAGES.search(text)
    return {
        "maps_created": len(maps),
        "track_lost_after_init": len(_TRACK_LOST.findall(text)),
        "system_resets": text.count("System Reseting"),
        "loops_detected": text.count("Loop detected!"),
        "images_in_sequence": int(images.group(1)) if images else None,
        "trajectory_saved": "trajectory saved!" in text,
        "image_load_failures": text.count("Failed to load image"),
    }


class OrbSlam2Adapter(TrackerAdapter):
    """ORB-SLAM2 monocular (keyframe trajectory)."""

    checkout_option = "executable"

    kind = AdapterKind.ORBSLAM2
    accepted_options = ("example", "executable", "orb", "rgb_order", "vocabulary", "xvfb", "version")

    def _example(self) -> OrbSlam2Example:
        style = self.options.get("example")
        if style:
            return OrbSlam2Example(style)
        name = Path(str(self.options.get("executable", ""))).name
        return OrbSlam2Example.MONO_KITTI if name == OrbSlam2Example.MONO_KITTI.value else OrbSlam2Example.MONO_TUM

    def check_installation(self) -> None:
        require_file(self.options.get("executable"), "ORB-SLAM2 monocular example executable", "executable")
        require_file(self.options.get("vocabulary"), "ORB-SLAM2 vocabulary ORBvoc.txt", "vocabulary")
        if self.options.get("xvfb"):
            require_executable("xvfb-run", "xvfb-run (for a headless Pangolin viewer)", "xvfb")


    def prepare(self, sequence: Sequence, work_dir: Path, seed: int) -> PreparedRun:
        executable = require_file(self.options.get("executable"), "ORB-SLAM2 executable", "executable")
        vocabulary = require_file(self.options.get("vocabulary"), "ORB-SLAM2 vocabulary", "vocabulary")
        example = self._example()
        staged = work_dir / "sequence"
        settings = work_dir / "settings.yaml"
        fps = frame_rate(sequence)
        atomic_write_text(settings, settings_yaml_text(sequence.intrinsics, fps, self.options.get("orb"),
                                                       int(self.options.get("rgb_order", 1))))
        times = np.asarray(sequence.timestamps, dtype=np.float64)
        if example is OrbSlam2Example.MONO_KITTI:
            if any(path.suffix.lower() != ".png" for path in sequence.frame_paths):
                raise SetupError("mono_kitti reads image_0/NNNNNN.png: the sequence has non-PNG frames; "
                                 "use mono_tum (tracker option 'example')")
            link_frames(sequence, staged / "image_0")
            atomic_write_text(staged / "times.txt", "".join(f"{format_time(t)}\n" for t in times))
        else:
            names = link_frames(sequence, staged / "rgb")
            write_frame_list(staged / "rgb.txt", times, [f"rgb/{name}" for name in names],
                             header=["# color images", f"# staged from {sequence.root}", "# timestamp filename"])
        command = [str(executable), str(vocabulary), str(settings), str(staged)]
        if self.options.get("xvfb"):
            command = ["xvfb-run", "-a", *command]
        parameters = {"example": example.value, "orb": {**DEFAULT_ORB, **(self.options.get("orb") or {})},
                      "fps": fps, "seed": int(seed), "seed_applied": False,
                      "note": "ORB-SLAM2's examples take no seed; repeats differ by thread timing only"}
        return PreparedRun(command=command, cwd=work_dir, raw_trajectory=work_dir / KEYFRAME_TRAJECTORY,
                           timestamp_source=TimestampSource.FRAME_TIME, frame_times=times,
                           parameters=parameters, keep_files=[settings])

    def parse_log(self, text: str) -> dict[str, Any]:
        return {**super().parse_log(text), **parse_orbslam2_log(text)}

    def ended_normally(self, diagnostics: dict[str, Any]) -> bool:
        return bool(diagnostics.get("trajectory_saved"))
