"""VSLAM-LAB passthrough: run a VSLAM-LAB baseline by name through pixi and import its outputs.

Install (github.com/VSLAM-LAB/VSLAM-LAB, the version the paper used): clone it, install pixi, then
``pixi run -e <baseline> install`` for ``orbslam2``, ``dpvo``, ``droidslam`` (downloads vocabulary/weights
into ``Baselines/<folder>/``). The sequence must be in VSLAM-LAB's layout of that version (``rgb/`` +
``rgb.txt`` + ``calibration.yaml``). Options: ``root`` (the VSLAM-LAB checkout), ``baseline``, ``pixi``
(executable, default ``pixi``), ``verbose`` (0: no viewer), ``settings_yaml``/``vocabulary``/``network``/
``weights`` (defaults under ``Baselines/``), ``version``. The command is the one recorded in the authors'
``system_output_00000.txt`` files, e.g.::

    pixi run --frozen --manifest-path <root>/pixi.toml -e dpvo execute_mono --sequence_path <seq> \
        --calibration_yaml <seq>/calibration.yaml --rgb_txt <exp>/rgb_exp.txt --exp_folder <exp> --exp_it 0 \
        --settings_yaml <root>/Baselines/DPVO/vslamlab_dpvo_settings.yaml --verbose 0 --mode mono \
        --network <root>/Baselines/DPVO/dpvo.pth

(ORB-SLAM2 takes ``key:value`` arguments instead). Output: ``<exp>/00000_KeyFrameTrajectory.txt``.
"""
from __future__ import annotations

from enum import Enum
from pathlib import Path
from typing import Any

import numpy as np

from runners.adapters.base import (
    AdapterKind,
    PreparedRun,
    SetupError,
    TrackerAdapter,
    classify,
    parse_common_log,
    require_executable,
    require_file,
)
from runners.adapters.dpvo import parse_dpvo_log
from runners.adapters.droid_slam import parse_droid_log
from runners.adapters.orbslam2 import parse_orbslam2_log
from runners.adapters.staging import write_frame_list
from runners.run_record import TimestampSource, TrajectoryError, map_to_frame_times, read_raw_trajectory
from runners.sequence_io import Sequence, SequenceLayout, read_timestamped_list

EXP_ID = 0
TRAJECTORY = f"{EXP_ID:05d}_KeyFrameTrajectory.txt"
STDOUT = f"system_output_{EXP_ID:05d}.txt"
FRAME_LIST = "rgb_exp.txt"


class VslamlabBaseline(str, Enum):
    """VSLAM-LAB baseline names (pixi environments) used by the paper."""

    ORBSLAM2 = "orbslam2"
    DPVO = "dpvo"
    DROIDSLAM = "droidslam"


_FOLDER = {VslamlabBaseline.ORBSLAM2: "ORB_SLAM2", VslamlabBaseline.DPVO: "DPVO",
           VslamlabBaseline.DROIDSLAM: "DROID-SLAM"}
_MODEL_OPTION = {VslamlabBaseline.ORBSLAM2: ("vocabulary", "Vocabulary/ORBvoc.txt"),
                 VslamlabBaseline.DPVO: ("network", "dpvo.pth"),
                 VslamlabBaseline.DROIDSLAM: ("weights", "droid.pth")}


def parse_baseline_log(baseline: VslamlabBaseline, text: str) -> dict[str, Any]:
    """Common diagnostics plus the baseline's own."""
    own = {VslamlabBaseline.ORBSLAM2: parse_orbslam2_log, VslamlabBaseline.DPVO: parse_dpvo_log,
           VslamlabBaseline.DROIDSLAM: parse_droid_log}[baseline]
    return {**parse_common_log(text), **own(text)}


def import_recorded_run(exp_folder: str | Path, baseline: VslamlabBaseline | str) -> dict[str, Any]:
    """Read one recorded VSLAM-LAB run folder (stdout, trajectory, ``rgb_exp.txt``) into status + trajectory.

    The exit code is not recorded by VSLAM-LAB, so the status comes from the trajectory and the log only.
    Returns ``status``, ``message``, ``diagnostics`` and ``poses`` ((N, 8), stamped with the frame times listed
    in ``rgb_exp.txt``; None without a trajectory file).
    """
    folder, baseline = Path(exp_folder), VslamlabBaseline(baseline)
    stdout = folder / STDOUT
    text = stdout.read_text(encoding="utf-8", errors="replace") if stdout.is_file() else ""
    diagnostics = parse_baseline_log(baseline, text)
    poses, trajectory_error = None, None
    if (folder / TRAJECTORY).is_file():
        try:
            raw = read_raw_trajectory(folder / TRAJECTORY)
            poses = raw.copy()
            if raw.shape[0]:
                frame_times, _ = read_timestamped_list(folder / FRAME_LIST)
                poses[:, 0] = map_to_frame_times(raw[:, 0], frame_times, TimestampSource.FRAME_TIME,
                                                 origin=str(folder / TRAJECTORY))
        except (TrajectoryError, ValueError, OSError) as error:
            trajectory_error = str(error)
    ended = baseline is not VslamlabBaseline.ORBSLAM2 or bool(diagnostics.get("trajectory_saved"))
    status, message = classify(None, diagnostics, poses, trajectory_error, ended)
    return {"status": status, "message": message, "diagnostics": diagnostics, "poses": poses}


class VslamlabAdapter(TrackerAdapter):
    """Any of the paper's baselines, run through VSLAM-LAB's pixi tasks."""

    checkout_option = "root"

    kind = AdapterKind.VSLAMLAB
    accepted_options = ("baseline", "pixi", "root", "settings_yaml", "upsample", "verbose", "vocabulary", "network", "weights", "version")

    @property
    def baseline(self) -> VslamlabBaseline:
        try:
            return VslamlabBaseline(self.options.get("baseline", ""))
        except ValueError as error:
            raise SetupError(f"VSLAM-LAB baseline must be one of {[b.value for b in VslamlabBaseline]} "
                             "(tracker option 'baseline')") from error

    def _paths(self) -> tuple[Path, Path, Path]:
        root = require_file(self.options.get("root"), "VSLAM-LAB checkout", "root")
        folder = root / "Baselines" / _FOLDER[self.baseline]
        settings = self.options.get("settings_yaml") or folder / f"vslamlab_{self.baseline.value}_settings.yaml"
        option, default = _MODEL_OPTION[self.baseline]
        model = self.options.get(option) or folder / default
        return root, require_file(settings, "VSLAM-LAB settings YAML", "settings_yaml"), \
            require_file(model, f"VSLAM-LAB {self.baseline.value} {option}", option)

    def check_installation(self) -> None:
        root, _, _ = self._paths()
        require_file(root / "pixi.toml", "VSLAM-LAB pixi.toml", "root")
        require_executable(self.options.get("pixi") or "pixi", "pixi", "pixi")


    def prepare(self, sequence: Sequence, work_dir: Path, seed: int) -> PreparedRun:
        if str(getattr(sequence.layout, "value", sequence.layout)) != SequenceLayout.VSLAMLAB_OLD.value:
            raise SetupError(f"{sequence.root}: VSLAM-LAB passthrough needs the rgb/ + rgb.txt + calibration.yaml "
                             f"layout, found {sequence.layout}")
        root, settings, model = self._paths()
        exp = work_dir / "exp"
        exp.mkdir(parents=True, exist_ok=True)
        times = np.asarray(sequence.timestamps, dtype=np.float64)
        rgb_exp = write_frame_list(exp / FRAME_LIST, times,
                                   [sequence.relative_frame_path(i).as_posix() for i in range(len(sequence))])
        values = {"sequence_path": sequence.root, "calibration_yaml": sequence.root / "calibration.yaml",
                  "rgb_txt": rgb_exp, "exp_folder": exp, "exp_it": EXP_ID, "settings_yaml": settings,
                  "verbose": int(self.options.get("verbose", 0)), "mode": "mono"}
        option, _ = _MODEL_OPTION[self.baseline]
        if self.baseline is VslamlabBaseline.DROIDSLAM:
            values["upsample"] = int(bool(self.options.get("upsample", False)))
        values[option] = model
        if self.baseline is VslamlabBaseline.ORBSLAM2:  # C++ baseline: key:value, 'exp_id' (as in the archive)
            arguments = [f"{'exp_id' if name == 'exp_it' else name}:{value}" for name, value in values.items()]
        else:
            arguments = [part for name, value in values.items() for part in (f"--{name}", str(value))]
        command = [self.options.get("pixi") or "pixi", "run", "--frozen", "--manifest-path", str(root / "pixi.toml"),
                   "-e", self.baseline.value, "execute_mono", *arguments]
        parameters = {"baseline": self.baseline.value, "settings_yaml": str(settings), "seed": int(seed),
                      "seed_applied": False, "verbose": values["verbose"]}
        return PreparedRun(command=command, cwd=root, raw_trajectory=exp / TRAJECTORY,
                           timestamp_source=TimestampSource.FRAME_TIME, frame_times=times, parameters=parameters,
                           keep_files=[rgb_exp])

    def parse_log(self, text: str) -> dict[str, Any]:
        return parse_baseline_log(self.baseline, text)

    def ended_normally(self, diagnostics: dict[str, Any]) -> bool:
        return bool(diagnostics.get("trajectory_saved"))

