"""Adapter for DROID-SLAM (github.com/princeton-vl/DROID-SLAM) through the shipped trajectory-saving wrapper.

Install: ``git clone --recursive`` DROID-SLAM, create its conda env (``environment.yaml``), ``python setup.py
install`` (builds ``droid_backends`` and lietorch), download ``droid.pth`` (``./tools/download_model.sh``); a
CUDA GPU is required. Upstream ``demo.py`` does not save the trajectory, so this adapter runs
``droid_slam_wrapper.py`` (next to this file; it follows demo.py and writes ``droid.terminate(...)`` with each
frame's own timestamp) with the DROID-SLAM environment's interpreter. Options: ``root`` (the checkout),
``python``, ``weights`` (``droid.pth``), ``stride`` (default 1), ``buffer`` (512), ``upsample`` (False),
``droid_args`` (dict of further demo.py arguments, e.g. ``{"filter_thresh": 2.4}``), ``version``. Command::

    <python> runners/adapters/droid_slam_wrapper.py --frames frames.txt --calib calib.txt --weights droid.pth \
        --out trajectory_raw.tum --droid-root <root> --stride 1 --seed <seed> --buffer 512 --disable_vis
"""
from __future__ import annotations

import re
from pathlib import Path
from typing import Any

import numpy as np

from runners.adapters.base import AdapterKind, PreparedRun, SetupError, TrackerAdapter, require_executable, require_file
from runners.adapters.staging import write_frame_list, write_pinhole_calib_txt
from runners.run_record import TimestampSource
from runners.sequence_io import Sequence

WRAPPER = Path(__file__).with_name("droid_slam_wrapper.py")
RAW_TRAJECTORY = "trajectory_raw.tum"
DROID_ARGS = {"beta", "filter_thresh", "warmup", "keyframe_thresh", "frontend_thresh", "frontend_window",
              "frontend_radius", "frontend_nms", "backend_thresh", "backend_radius", "backend_nms"}
_BA = re.compile(r"Global BA Iteration #(\d+)")


def parse_droid_log(text: str) -> dict[str, Any]:
    """DROID-SLAM's own signals: global BA passes; a viewer traceback (Open3D without display) is not fatal."""
    return {"global_ba_iterations": len(_BA.findall(text)),
            "visualization_failed": "droid_visualization" in text and "load_from_json" in text}


class DroidSlamAdapter(TrackerAdapter):
    """DROID-SLAM monocular (per-frame trajectory from the trajectory filler)."""

    checkout_option = "root"

    kind = AdapterKind.DROID_SLAM
    accepted_options = ("buffer", "droid_args", "python", "root", "stride", "upsample", "weights", "version")

    def check_installation(self) -> None:
        require_file(self.options.get("root"), "DROID-SLAM checkout", "root")
        require_file(self.options.get("weights"), "DROID-SLAM weights droid.pth", "weights")
        require_executable(self.options.get("python") or "python", "DROID-SLAM environment's Python", "python")
        unknown = sorted(set(self.options.get("droid_args", {})) - DROID_ARGS)
        if unknown:
            raise SetupError(f"unknown DROID-SLAM argument(s) {unknown}; known: {sorted(DROID_ARGS)}")


    def prepare(self, sequence: Sequence, work_dir: Path, seed: int) -> PreparedRun:
        root = require_file(self.options.get("root"), "DROID-SLAM checkout", "root")
        weights = require_file(self.options.get("weights"), "DROID-SLAM weights droid.pth", "weights")
        stride = int(self.options.get("stride", 1))
        times = np.asarray(sequence.timestamps, dtype=np.float64)
        frames = write_frame_list(work_dir / "frames.txt", times, [str(p.resolve()) for p in sequence.frame_paths])
        calib = write_pinhole_calib_txt(sequence.intrinsics, work_dir / "calib.txt")
        command = [self.options.get("python") or "python", str(WRAPPER), "--frames", str(frames), "--calib",
                   str(calib), "--weights", str(weights), "--out", str(work_dir / RAW_TRAJECTORY),
                   "--droid-root", str(root), "--stride", str(stride), "--seed", str(int(seed)),
                   "--buffer", str(int(self.options.get("buffer", 512))), "--disable_vis"]
        if self.options.get("upsample"):
            command.append("--upsample")
        droid_args = dict(self.options.get("droid_args", {}))
        for name in sorted(droid_args):
            command += [f"--{name}", str(droid_args[name])]
        parameters = {"stride": stride, "buffer": int(self.options.get("buffer", 512)),
                      "upsample": bool(self.options.get("upsample")), "droid_args": droid_args, "seed": int(seed),
                      "seed_applied": True}
        return PreparedRun(command=command, cwd=work_dir, raw_trajectory=work_dir / RAW_TRAJECTORY,
                           timestamp_source=TimestampSource.FRAME_TIME, frame_times=times, parameters=parameters,
                           keep_files=[calib])

    def parse_log(self, text: str) -> dict[str, Any]:
        return {**super().parse_log(text), **parse_droid_log(text)}
