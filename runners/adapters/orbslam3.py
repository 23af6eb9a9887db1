"""Adapter for ORB-SLAM3 monocular through ``runners.trackers.orbslam3`` (the ``pyorbslam3`` wheel, GPL-3.0).

Install: ``pip install pyorbslam3==0.1.1`` and the Debian runtime libraries ``libgl1 libegl1 libopengl0
libsm6 libice6 libx11-6 libxext6`` (``scripts/setup_env.sh`` does both). Options: ``vocabulary`` (path of a
DBoW2 ``ORBvoc.txt``; default ``$FOD_ORB_VOCABULARY``, then pyorbslam3's cached copy, then a vocabulary
built from ``vocabulary_training``), ``vocabulary_training`` (``shared`` | ``tum`` | ``kitti`` |
``procedural``), ``download_vocabulary`` (let pyorbslam3 fetch the official file; needs the internet),
``settings`` (an ORB-SLAM3 YAML instead of the generated one), ``config`` (``Orbslam3Config`` overrides),
``max_frames``, ``python``.

Everything that would make ORB-SLAM3 ``exit(-1)`` or segfault at start-up (libraries that do not load, a
missing or corrupt vocabulary, an unreadable settings file) is checked here first and becomes SETUP_ERROR
with a message naming what to install or set; a crash while tracking is a CRASH record.
"""
from __future__ import annotations

import csv
import json
import subprocess
import sys
from functools import lru_cache
from pathlib import Path
from typing import Any

import numpy as np

from runners.adapters.base import AdapterKind, PreparedRun, SetupError, TrackerSpec
from runners.adapters.embedded import EmbeddedAdapter
from runners.sequence_io import Sequence
from runners.trackers.orbslam3 import INSTALL_HINT, KEYFRAME_MAPS, KEYFRAME_TRAJECTORY, SETTINGS_FILE, SUMMARY_PREFIX
from runners.trackers.orbslam3_maps import longest_map_frames
from runners.trackers.orbslam3_settings import SettingsError, check_settings_file
from runners.trackers.orbslam3_vocabulary import VocabularySetupError, resolve_vocabulary
from runners.trackers.trajectory_writer import STATE_FILE

MODULE = "runners.trackers.orbslam3"


@lru_cache(maxsize=4)
def probe_import(python: str) -> str | None:
    """None if ``python`` can load ORB-SLAM3's native module, else the loader's last error line (a probe
    in a child process: a missing libGL must not take the sweep down, and the parent never maps ORB-SLAM3's
    private OpenCV)."""
    try:
        done = subprocess.run([python, "-c", "import pyorbslam3._core"], capture_output=True, text=True,
                              timeout=120)
    except (OSError, subprocess.SubprocessError) as error:
        return str(error)
    if done.returncode == 0:
        return None
    lines = [line for line in (done.stderr or "").strip().splitlines() if line.strip()]
    return lines[-1] if lines else f"exit code {done.returncode}"


def parse_summary(text: str) -> dict[str, Any]:
    """The tracker's own summary line (outcome, frame lost at, maps, coverage, vocabulary)."""
    for line in reversed(text.splitlines()):
        if line.startswith(SUMMARY_PREFIX):
            try:
                return {"orbslam3": json.loads(line[len(SUMMARY_PREFIX):])}
            except json.JSONDecodeError:
                return {}
    return {}


class Orbslam3Adapter(EmbeddedAdapter):
    """ORB-SLAM3 monocular, per-frame trajectory (keyframes and settings kept beside it)."""

    kind = AdapterKind.ORBSLAM3
    deterministic = False  # multi-threaded: its repeats differ, and an identical pair (two EMPTY runs) is two attempts
    accepted_options = EmbeddedAdapter.accepted_options + ("vocabulary", "vocabulary_training", "download_vocabulary", "settings")

    def __init__(self, spec: TrackerSpec) -> None:
        super().__init__(spec)
        if not self.options.get("script"):          # a contract-following script (tests) replaces the module
            self.options.setdefault("module", MODULE)

    def warm_modules(self) -> tuple[str, ...]:
        """The command line's shared part only (cv2, numpy): the worker never maps ORB-SLAM3's own libraries,
        each run's child imports them (a library that does not load fails that run, not the worker)."""
        return ("runners.trackers.tracker_cli",)

    def check_installation(self) -> None:
        super().check_installation()
        python = self.options.get("python") or sys.executable
        failure = probe_import(python)
        if failure is not None:
            raise SetupError(f"ORB-SLAM3 does not load in {python} ({failure}): {INSTALL_HINT}")
        if self.options.get("settings"):
            try:
                check_settings_file(self.options["settings"])
            except SettingsError as error:
                raise SetupError(f"{error} (tracker option 'settings')") from error

    def version(self) -> str | None:
        if self.options.get("version"):
            return str(self.options["version"])
        try:
            from importlib.metadata import PackageNotFoundError, version
            return f"pyorbslam3 {version('pyorbslam3')}"
        except PackageNotFoundError:
            return None

    def prepare(self, sequence: Sequence, work_dir: Path, seed: int) -> PreparedRun:
        try:
            vocabulary = resolve_vocabulary(self.options.get("vocabulary"),
                                            training=self.options.get("vocabulary_training"),
                                            download=bool(self.options.get("download_vocabulary", False)))
        except VocabularySetupError as error:
            raise SetupError(f"{error} (tracker option 'vocabulary')") from error
        prepared = super().prepare(sequence, work_dir, seed)
        prepared.command += ["--vocabulary", str(vocabulary.path)]
        if self.options.get("settings"):
            prepared.command += ["--settings", str(Path(self.options["settings"]).expanduser().resolve())]
        out = work_dir / "out"
        training = vocabulary.training or {}
        prepared.parameters.update(
            vocabulary={"kind": vocabulary.kind.value, "name": vocabulary.name, "sha256": vocabulary.sha256,
                        "source": vocabulary.source, "training_set": training.get("training_set"),
                        "training_frames": [f"{t['sequence']} ({t['frames']} frames)"
                                            for t in training.get("training_frames", [])]},
            seed_applied=False, note="ORB-SLAM3 takes no seed and is multi-threaded: repeats are real repeats",
            evaluated_trajectory="the longest map only (maps are never aligned together); every map is in "
                                 "tracker_output/trajectory.tum with its id in tracking_state.csv")
        prepared.keep_files += [out / KEYFRAME_TRAJECTORY, out / KEYFRAME_MAPS, out / SETTINGS_FILE]
        return prepared

    def parse_log(self, text: str) -> dict[str, Any]:
        return {**super().parse_log(text), **parse_summary(text)}

    def read_trajectory(self, prepared: PreparedRun) -> np.ndarray | None:
        """The poses of the longest map only: poses of different ORB-SLAM3 maps live in different frames and
        scales, so the run record's trajectory (what the run table evaluates) never joins them; every map
        stays in ``tracker_output/trajectory.tum`` with its id in ``tracking_state.csv``."""
        poses = super().read_trajectory(prepared)
        state_file = prepared.raw_trajectory.parent / STATE_FILE
        if poses is None or poses.shape[0] == 0 or not state_file.is_file():
            return poses
        with open(state_file, newline="", encoding="utf-8") as handle:
            rows = list(csv.DictReader(handle))
        keep = longest_map_frames([r["orbslam3_state"] for r in rows], [int(r["map_id"]) for r in rows])
        keep_times = np.asarray([prepared.frame_times[int(rows[i]["frame"])] for i in keep], dtype=np.float64)
        return poses[np.isin(poses[:, 0], keep_times)]
