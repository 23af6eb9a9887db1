"""Adapter for the project's embedded CPU trackers (and any script following their command-line contract).

Contract: ``python -m <module> --sequence DIR --out DIR [--max-frames N] [--seed S] [--config JSON]``
writes ``trajectory.tum`` (TUM layout, the sequence's own timestamps) and ``tracking_state.csv`` into
``--out`` and exits non-zero on a crash. Options: ``module`` (default ``runners.trackers.<tracker name>``)
or ``script`` (a Python file with the same contract), ``python`` (interpreter, default: this one),
``max_frames``, ``config`` (dict of tracker parameters), ``threads``. Nothing to install beyond the project.
"""
from __future__ import annotations

import json
import sys
from pathlib import Path

import numpy as np

from runners.adapters.base import AdapterKind, PreparedRun, SetupError, TrackerAdapter, require_executable
from runners.run_record import TimestampSource
from runners.sequence_io import Sequence

OUTPUT_TRAJECTORY = "trajectory.tum"
OUTPUT_FILES = ("tracking_state.csv", "tracker_info.json")


class EmbeddedAdapter(TrackerAdapter):
    """Runs ``runners.trackers.sparse_vo`` / ``flow_vo`` (or a contract-following script) as a subprocess."""

    kind = AdapterKind.EMBEDDED
    accepted_options = ("module", "script", "python", "max_frames", "config", "threads", "version")
    warm_start = True
    deterministic = True  # single-threaded given its seed; tests/test_tracker_outputs_unchanged.py pins the bytes

    def warm_modules(self) -> tuple[str, ...]:
        """The tracker module itself (cv2, numpy, scipy and the tracker's code), unless a script is run."""
        if self.options.get("script"):
            return ()
        return (self.options.get("module") or f"runners.trackers.{self.spec.name}",)

    def _entry(self) -> list[str]:
        script = self.options.get("script")
        if script:
            return [str(Path(script).expanduser().resolve())]
        return ["-m", self.options.get("module") or f"runners.trackers.{self.spec.name}"]

    def check_installation(self) -> None:
        python = require_executable(self.options.get("python") or sys.executable, "Python interpreter", "python")
        script = self.options.get("script")
        if script:
            if not Path(script).expanduser().is_file():
                raise SetupError(f"tracker script not found at {script} (tracker option 'script')")
            return
        module = self.options.get("module") or f"runners.trackers.{self.spec.name}"
        if python == sys.executable or Path(python).resolve() == Path(sys.executable).resolve():
            import importlib.util

            try:
                found = importlib.util.find_spec(module)
            except (ImportError, ValueError):
                found = None
            if found is None:
                raise SetupError(f"embedded tracker module {module!r} is not importable (tracker option 'module')")

    def version(self) -> str | None:
        if self.options.get("version"):
            return str(self.options["version"])
        if self.options.get("script"):
            return None
        try:
            from runners.trackers import TRACKERS_VERSION
        except ImportError:
            return None
        return str(TRACKERS_VERSION)

    def prepare(self, sequence: Sequence, work_dir: Path, seed: int) -> PreparedRun:
        out = work_dir / "out"
        out.mkdir(parents=True, exist_ok=True)
        command = [self.options.get("python") or sys.executable, *self._entry(), "--sequence", str(sequence.root),
                   "--out", str(out), "--seed", str(int(seed))]
        parameters: dict = {"seed": int(seed)}
        if self.options.get("max_frames") is not None:
            command += ["--max-frames", str(int(self.options["max_frames"]))]
            parameters["max_frames"] = int(self.options["max_frames"])
        if self.options.get("config"):
            command += ["--config", json.dumps(self.options["config"], sort_keys=True)]
            parameters["config"] = dict(self.options["config"])
        if self.options.get("threads") is not None:
            command += ["--threads", str(int(self.options["threads"]))]
            parameters["threads"] = int(self.options["threads"])
        return PreparedRun(command=command, cwd=work_dir, raw_trajectory=out / OUTPUT_TRAJECTORY,
                           timestamp_source=TimestampSource.FRAME_TIME,
                           frame_times=np.asarray(sequence.timestamps, dtype=np.float64), parameters=parameters,
                           keep_files=[out / name for name in OUTPUT_FILES])
