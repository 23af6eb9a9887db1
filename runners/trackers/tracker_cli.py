"""Shared command line of the embedded trackers: read a sequence, run frame by frame, write outputs."""
from __future__ import annotations

import argparse
import dataclasses
import json
import os
import sys
import time
import traceback
from pathlib import Path
from typing import Any, Callable

import cv2
from tqdm import tqdm

from runners.errors import ProjectError
from runners.trackers import TRACKERS_VERSION
from runners.trackers.geometry import PinholeCamera
from runners.trackers.trajectory_writer import FrameRecord, state_counts, write_tracker_outputs


class ConfigError(ProjectError, ValueError):
    """A ``--config`` value that names an unknown parameter or has the wrong type."""


def load_config(config_cls: type, text_or_path: str | None) -> Any:
    """Build a config dataclass from defaults overridden by a JSON object (inline text or a file path)."""
    if not text_or_path:
        return config_cls()
    source = text_or_path
    candidate = Path(text_or_path)
    if not text_or_path.lstrip().startswith("{") and candidate.is_file():
        source = candidate.read_text(encoding="utf-8")
        origin = str(candidate)
    else:
        origin = "--config"
    try:
        overrides = json.loads(source)
    except json.JSONDecodeError as error:
        raise ConfigError(f"{origin}: not valid JSON ({error})") from error
    if not isinstance(overrides, dict):
        raise ConfigError(f"{origin}: must be a JSON object of parameter overrides")
    fields = {f.name: f for f in dataclasses.fields(config_cls)}
    unknown = sorted(set(overrides) - set(fields))
    if unknown:
        raise ConfigError(f"{origin}: unknown parameter(s) {unknown}; known: {sorted(fields)}")
    defaults = config_cls()
    for key, value in overrides.items():
        expected = type(getattr(defaults, key))
        if expected is float and isinstance(value, int) and not isinstance(value, bool):
            overrides[key] = float(value)
        elif not isinstance(value, expected) or isinstance(value, bool) != (expected is bool):
            raise ConfigError(f"{origin}: parameter {key!r} must be {expected.__name__}, got {value!r}")
    return dataclasses.replace(defaults, **overrides)


def camera_from_sequence(sequence) -> PinholeCamera:
    return PinholeCamera.of(sequence.intrinsics)


def run_tracker(tracker_factory: Callable, config: Any, sequence, seed: int = 0, max_frames: int | None = None,
                progress: bool = False) -> tuple[list[FrameRecord], dict[str, Any]]:
    """Run a tracker over (the first ``max_frames`` frames of) a loaded sequence."""
    if max_frames is not None:
        sequence = sequence.head(max_frames)
    tracker = tracker_factory(camera_from_sequence(sequence), config, seed)
    started, cpu_started = time.perf_counter(), time.process_time()
    for index in tqdm(range(len(sequence)), desc=tracker.name, disable=not progress, leave=False):
        tracker.process(index, float(sequence.timestamps[index]), sequence.read_frame(index, "gray"))
    elapsed, cpu = time.perf_counter() - started, time.process_time() - cpu_started
    records = tracker.records()
    info = {
        "name": tracker.name,
        "version": TRACKERS_VERSION,
        "params": dataclasses.asdict(config),
        "seed": seed,
        "sequence": str(sequence.root),
        "layout": str(getattr(sequence.layout, "value", sequence.layout)),
        "intrinsics": dataclasses.asdict(sequence.intrinsics),
        "camera_source": sequence.camera_source,
        "n_frames": len(sequence),
        "n_poses": sum(r.pose_wc is not None for r in records),
        "state_counts": state_counts(records),
        "wall_time_s": elapsed,
        # the loop's CPU seconds: unlike wall time, not inflated when runs share the cores (the pipeline
        # benchmark's floor of what no launcher or pipeline can remove)
        "cpu_time_s": cpu,
        "frames_per_second": len(sequence) / elapsed if elapsed > 0 else None,
        "opencv": cv2.__version__,
        "cv2_threads": cv2.getNumThreads(),
    }
    return records, info


def build_parser(description: str) -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(description=description)
    parser.add_argument("--sequence", required=True, help="sequence folder (VSLAM-LAB, raw KITTI or raw TUM)")
    parser.add_argument("--out", required=True, help="output folder for trajectory.tum, tracking_state.csv, "
                                                     "tracker_info.json")
    parser.add_argument("--max-frames", type=int, default=None, help="use only the first N frames")
    parser.add_argument("--seed", type=int, default=0, help="seed of every random choice (RANSAC)")
    parser.add_argument("--config", default=None, help="JSON object (or file) overriding parameters")
    parser.add_argument("--threads", type=int, default=None, help="cv2 thread count (default: leave as is)")
    parser.add_argument("--progress", action="store_true", help="show a tqdm progress bar on stderr")
    return parser


def load_cli_inputs(args: argparse.Namespace, config_cls: type, name: str):
    """(config, sequence) of a tracker command line, or None after printing why (bad input: exit code 2).

    Every tracker's CLI (embedded or ORB-SLAM3) refuses the same bad input the same way, before any work.
    """
    from runners.errors import OutputError
    from runners.preflight import PREFLIGHTED_VAR, check_output_dir, open_sequence
    from runners.sequence_io import SequenceError

    if args.threads is not None:  # our own OpenCV (frame decoding); a wrapped system's threads are its own
        cv2.setNumThreads(args.threads)
    try:
        config = load_config(config_cls, args.config)
        if args.max_frames is not None and args.max_frames < 1:
            raise ConfigError(f"--max-frames must be >= 1, got {args.max_frames}")
        # the sweep's own check (runners.preflight): schema, timestamps, camera ranges, every used frame decoded
        sequence = open_sequence(args.sequence, max_frames=args.max_frames,
                                 checked_manifest=os.environ.get(PREFLIGHTED_VAR))
        check_output_dir(args.out, "--out")
    except (ConfigError, SequenceError, OutputError, OSError) as error:
        print(f"{name}: error: {error}", file=sys.stderr)
        return None
    return config, sequence


def run_cli(argv: list[str] | None, tracker_cls: type, config_cls: type, description: str) -> int:
    """Entry point: exit 0 on normal completion (also when tracking was lost), 2 on bad input, 1 on crash."""

    args = build_parser(description).parse_args(argv)
    loaded = load_cli_inputs(args, config_cls, tracker_cls.name)
    if loaded is None:
        return 2
    config, sequence = loaded
    try:
        records, info = run_tracker(tracker_cls, config, sequence, args.seed, args.max_frames, args.progress)
        info["command"] = [sys.executable, "-m", f"runners.trackers.{tracker_cls.name}"] + list(
            argv if argv is not None else sys.argv[1:])
        info["environment"] = {k: os.environ.get(k) for k in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS")}
        write_tracker_outputs(Path(args.out), records, info)
    except Exception as error:  # a crash is a result the runner records: message + traceback on stderr
        traceback.print_exc(file=sys.stderr)
        print(f"{tracker_cls.name}: crashed: {type(error).__name__}: {error}", file=sys.stderr)
        return 1
    counts = info["state_counts"]
    print(f"{tracker_cls.name}: {info['n_poses']}/{info['n_frames']} frames with a pose, states {counts}, "
          f"{info['frames_per_second']:.1f} frames/s -> {args.out}")
    return 0
