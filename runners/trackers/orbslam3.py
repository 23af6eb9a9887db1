"""ORB-SLAM3 monocular (the ``pyorbslam3`` wheel, GPL-3.0) behind the embedded trackers' command line.

``python -m runners.trackers.orbslam3 --sequence DIR --out DIR [--max-frames N] [--seed S] [--config JSON]
[--vocabulary ORBvoc.txt] [--settings YAML]`` writes, like ``sparse_vo`` / ``flow_vo``:

* ``trajectory.tum``: ``pose_wc`` of every frame ORB-SLAM3 tracked (state OK), at the sequence's own
  timestamps; RECENTLY_LOST frames are gaps (their poses are motion-model guesses, not tracking);
* ``tracking_state.csv``: the project's state columns plus ORB-SLAM3's own state and the map id, then the
  health ratios (``runners.trackers.health.ORBSLAM3_LAYOUT``; keypoints of the frame, tracked / keypoints);
* ``keyframe_trajectory.tum`` + ``keyframes.csv``: the keyframe poses (what ORB-SLAM2's examples export),
  saved from each map before ORB-SLAM3 replaces it and, for the last map, after shutdown;
* ``settings.yaml`` (generated from the calibration unless ``--settings``) and ``tracker_info.json``
  (vocabulary kind / name / sha256 / training frames, ORB parameters, maps, outcome, frames/s).

Exit 0 on a normal end (also when tracking was lost), 2 on a setup problem (message on stderr names what
to install or set), 1 on a Python-level crash; a native crash ends the process by signal (CRASH).
ORB-SLAM3 is multi-threaded and takes no seed: repeats of one input are real, different repeats.
"""
from __future__ import annotations

import csv
import dataclasses
import io
import json
import os
import sys
import tempfile
import time
import traceback
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from runners.atomic_io import atomic_write_json, atomic_write_text, sha256_file
from runners.errors import ProjectError
from runners.trackers import TRACKERS_VERSION
from runners.trackers.health import ORBSLAM3_LAYOUT, format_count, format_ratio, ratio
from runners.trackers.orbslam3_maps import NO_MAP, ORB_TO_PROJECT_STATE, TRACKED, MapCounter, OrbState, summarize
from runners.trackers.orbslam3_settings import (
    SettingsError,
    check_settings_file,
    scaled_orb_parameters,
    settings_yaml_text,
)
from runners.trackers.orbslam3_vocabulary import VocabularySetupError, resolve_vocabulary
from runners.trackers.tracker_cli import ConfigError, build_parser, load_cli_inputs
from runners.trackers.trajectory_writer import (
    INFO_FILE,
    STATE_FILE,
    TRAJECTORY_FILE,
    FrameRecord,
    format_timestamp,
    state_counts,
    tum_text,
)
from runners.trajectory_io import read_tum_rows

NAME = "orbslam3"
KEYFRAME_TRAJECTORY = "keyframe_trajectory.tum"
KEYFRAME_MAPS = "keyframes.csv"
SETTINGS_FILE = "settings.yaml"
ORB_STATE_COLUMNS = ORBSLAM3_LAYOUT  # every column defined in runners.trackers.health
SUMMARY_PREFIX = "ORBSLAM3_SUMMARY "
DEBIAN_LIBS = "libgl1 libegl1 libopengl0 libsm6 libice6 libx11-6 libxext6"
INSTALL_HINT = f"pip install pyorbslam3==0.1.1 and apt-get install {DEBIAN_LIBS}"


class Orbslam3SetupError(ProjectError, RuntimeError):
    """ORB-SLAM3 cannot start: a missing library, vocabulary or settings file (the message says which)."""


@dataclass(frozen=True)
class Orbslam3Config:
    """ORB extractor parameters; 0 features / levels means 'scale with the image size'."""

    n_features: int = 0
    scale_factor: float = 1.2
    n_levels: int = 0
    ini_th_fast: int = 20
    min_th_fast: int = 7
    feature_exponent: float = 1.5
    vocabulary_training: str = ""        # training set of a built vocabulary ('' = default)


def import_pyorbslam3():
    """The bindings, or ``Orbslam3SetupError`` saying what to install (a missing libGL and friends)."""
    try:
        import pyorbslam3
    except ImportError as error:
        raise Orbslam3SetupError(f"pyorbslam3 cannot be imported ({error}): {INSTALL_HINT}") from error
    return pyorbslam3


def frame_rate(timestamps: np.ndarray) -> float:
    steps = np.diff(np.asarray(timestamps, dtype=float))
    steps = steps[steps > 0]
    return float(1.0 / np.median(steps)) if len(steps) else 30.0


def write_settings(sequence, config: Orbslam3Config, out: Path, settings: str | None) -> tuple[Path, dict]:
    """The settings file ORB-SLAM3 reads (generated unless given) and the ORB parameters in it."""
    if settings:
        path = Path(settings).expanduser()
        values = check_settings_file(path)
        atomic_write_text(out / SETTINGS_FILE, path.read_text(encoding="utf-8"))
        return path, {"source": str(path), **values}
    intr = sequence.intrinsics
    orb = scaled_orb_parameters(intr.width, intr.height, config.n_features, config.scale_factor, config.n_levels,
                                config.ini_th_fast, config.min_th_fast, config.feature_exponent)
    path = atomic_write_text(out / SETTINGS_FILE, settings_yaml_text(intr, frame_rate(sequence.timestamps), orb))
    check_settings_file(path)
    return path, {"source": "generated from the sequence calibration", **orb.as_dict()}


def _read_keyframes(path: Path, frame_times: np.ndarray) -> np.ndarray:
    """Keyframe rows (t tx ty tz qx qy qz qw) snapped to the frames' own times (ORB-SLAM3 prints 6 decimals)."""
    if not path.is_file() or path.stat().st_size == 0:
        return np.zeros((0, 8))
    rows = read_tum_rows(path)
    nearest = np.abs(rows[:, :1] - frame_times[None, :]).argmin(axis=1)
    rows[:, 0] = frame_times[nearest]
    return rows


class KeyframeCollector:
    """Saves each map's keyframes while it is still ORB-SLAM3's current map (the Atlas replaces it after a
    loss, and ``SaveKeyFrameTrajectoryTUM`` only writes the current map)."""

    def __init__(self, frame_times: np.ndarray) -> None:
        self.frame_times = frame_times
        self.by_map: dict[int, np.ndarray] = {}
        self._dir = tempfile.mkdtemp(prefix="orbslam3_kf_")

    def save(self, slam, map_id: int) -> None:
        if map_id == NO_MAP:
            return
        path = Path(self._dir) / f"map{map_id}.txt"
        slam.save_keyframe_trajectory_tum(str(path))
        rows = _read_keyframes(path, self.frame_times)
        if len(rows):
            self.by_map[map_id] = rows

    def rows(self) -> list[tuple[int, np.ndarray]]:
        out = [(m, row) for m, rows in sorted(self.by_map.items()) for row in rows]
        return sorted(out, key=lambda item: item[1][0])

    def close(self) -> None:
        import shutil
        shutil.rmtree(self._dir, ignore_errors=True)


def track_sequence(sequence, vocabulary: Path, settings: Path, progress: bool = False) -> dict[str, Any]:
    """Run ORB-SLAM3 over the frames; per-frame states, poses, map ids and keyframes."""
    from tqdm import tqdm

    pos = import_pyorbslam3()
    times = np.asarray(sequence.timestamps, dtype=np.float64)
    started, cpu_started = time.perf_counter(), time.process_time()
    # System construction: measured all but a few ms of it is DBoW2's loadFromTextFile (docs/trackers.md, per-run overhead)
    slam = pos.Slam(str(vocabulary), str(settings), pos.Sensor.MONOCULAR, use_viewer=False)
    loaded, cpu_loaded = time.perf_counter(), time.process_time()
    states, poses, points, map_ids, keypoints = [], [], [], [], []
    keyframes = KeyframeCollector(times)
    counter = MapCounter()
    try:
        for index in tqdm(range(len(sequence)), desc=NAME, disable=not progress, leave=False):
            result = slam.track_monocular(sequence.read_frame(index, "gray"), float(times[index]))
            state = OrbState(result.state.name)
            map_id, ended = counter.step(state)
            if ended is not None:
                keyframes.save(slam, ended)      # the map is still current on the frame that reports LOST
            elif state is OrbState.RECENTLY_LOST and states and states[-1] in TRACKED:
                keyframes.save(slam, map_id)
            states.append(state)
            map_ids.append(map_id)
            poses.append(np.array(result.pose_wc, dtype=np.float64) if state in TRACKED and result.pose_valid
                         else None)
            points.append(int(result.num_tracked_points))
            keypoints.append(len(slam.tracked_keypoints()))  # every keypoint of the frame (mvKeysUn)
        tracked_end = time.perf_counter()
        slam.shutdown()
        shut_down = time.perf_counter()
        cpu = time.process_time() - cpu_started  # every ORB-SLAM3 thread, the vocabulary load included
        if counter.in_map:
            keyframes.save(slam, counter.current)
        return {"states": states, "poses": poses, "points": points, "map_ids": map_ids, "keypoints": keypoints,
                "keyframes": keyframes.rows(), "load_s": loaded - started, "load_cpu_s": cpu_loaded - cpu_started,
                "track_s": tracked_end - loaded,
                "shutdown_s": shut_down - tracked_end, "cpu_s": cpu}
    finally:
        keyframes.close()


def state_csv_text(sequence, run: dict) -> str:
    buffer = io.StringIO()
    writer = csv.writer(buffer, lineterminator="\n")
    writer.writerow(ORB_STATE_COLUMNS)
    kf_frames = {float(row[0]) for _, row in run["keyframes"]}
    for index, state in enumerate(run["states"]):
        t = float(sequence.timestamps[index])
        n_corr, inlier_ratio = _keypoint_health(run, index)
        writer.writerow([index, format_timestamp(t), ORB_TO_PROJECT_STATE[state].value,
                         run["points"][index], run["points"][index], int(t in kf_frames), state.value,
                         run["map_ids"][index], format_count(n_corr), format_ratio(inlier_ratio), ""])
    return buffer.getvalue()


def _keypoint_health(run: dict, index: int) -> tuple[int | None, float]:
    """(keypoints of the frame, tracked map points / keypoints); missing for a run recorded without keypoints."""
    keypoints = run.get("keypoints")
    if not keypoints:
        return None, float("nan")
    return keypoints[index], ratio(run["points"][index], keypoints[index])


def keyframe_outputs(run: dict) -> tuple[str, str]:
    """(TUM text of the keyframes of all maps, CSV of timestamp -> map id)."""
    tum = "\n".join(f"{format_timestamp(row[0])} " + " ".join(f"{v:.9f}" for v in row[1:])
                    for _, row in run["keyframes"])
    maps = "timestamp,map_id\n" + "".join(f"{format_timestamp(row[0])},{m}\n" for m, row in run["keyframes"])
    return tum + ("\n" if tum else ""), maps


def records_of(sequence, run: dict) -> list[FrameRecord]:
    return [FrameRecord(i, float(sequence.timestamps[i]), ORB_TO_PROJECT_STATE[s], run["points"][i],
                        run["points"][i], False, run["poses"][i], *_keypoint_health(run, i))
            for i, s in enumerate(run["states"])]


def run_orbslam3(sequence, out: Path, config: Orbslam3Config, vocabulary_path: str | None = None,
                 settings: str | None = None, progress: bool = False) -> dict[str, Any]:
    """Track ``sequence`` and write every output file into ``out``; returns tracker_info."""
    out.mkdir(parents=True, exist_ok=True)
    vocabulary = resolve_vocabulary(vocabulary_path, training=config.vocabulary_training or None)
    settings_path, orb = write_settings(sequence, config, out, settings)
    import_pyorbslam3()
    run = track_sequence(sequence, vocabulary.path, settings_path, progress)
    records = records_of(sequence, run)
    summary = summarize(run["states"])
    kf_tum, kf_maps = keyframe_outputs(run)
    atomic_write_text(out / TRAJECTORY_FILE, tum_text(records))
    atomic_write_text(out / STATE_FILE, state_csv_text(sequence, run))
    atomic_write_text(out / KEYFRAME_TRAJECTORY, kf_tum)
    atomic_write_text(out / KEYFRAME_MAPS, kf_maps)
    n = len(sequence)
    return {"name": NAME, "version": _version(), "params": dataclasses.asdict(config), "orb": orb,
            "settings_sha256": sha256_file(out / SETTINGS_FILE), "vocabulary": vocabulary.as_dict(),
            "sequence": str(sequence.root), "n_frames": n, "n_poses": sum(p is not None for p in run["poses"]),
            "n_keyframes": len(run["keyframes"]), "state_counts": state_counts(records),
            "orbslam3_state_counts": {s.value: run["states"].count(s) for s in OrbState if s in run["states"]},
            "maps": summary.as_dict(), "vocabulary_load_s": run["load_s"],
            "vocabulary_load_cpu_s": run["load_cpu_s"], "wall_time_s": run["track_s"],
            "shutdown_s": run["shutdown_s"], "cpu_time_s": run["cpu_s"],
            "frames_per_second": n / run["track_s"] if run["track_s"] > 0 else None,
            "deterministic": False, "seed_applied": False}


def _version() -> str:
    try:
        from importlib.metadata import version
        return f"pyorbslam3 {version('pyorbslam3')} (runners.trackers {TRACKERS_VERSION})"
    except Exception:  # noqa: BLE001 - metadata absent: the version is unknown, not an error
        return f"pyorbslam3 unknown (runners.trackers {TRACKERS_VERSION})"


SETUP_ERRORS = (ConfigError, VocabularySetupError, SettingsError, Orbslam3SetupError)


def main(argv: list[str] | None = None) -> int:
    parser = build_parser("ORB-SLAM3 monocular (pyorbslam3) with the embedded trackers' outputs")
    parser.add_argument("--vocabulary", default=None, help="DBoW2 ORB vocabulary (default: see "
                                                           "runners.trackers.orbslam3_vocabulary)")
    parser.add_argument("--settings", default=None, help="ORB-SLAM3 settings YAML (default: generated)")
    args = parser.parse_args(argv)
    loaded = load_cli_inputs(args, Orbslam3Config, NAME)
    if loaded is None:
        return 2
    config, sequence = loaded
    try:
        info = run_orbslam3(sequence, Path(args.out), config, args.vocabulary, args.settings, args.progress)
    except SETUP_ERRORS as error:
        print(f"{NAME}: setup error: {error}", file=sys.stderr)
        return 2
    except Exception as error:  # a crash is a result the runner records: message + traceback on stderr
        traceback.print_exc(file=sys.stderr)
        print(f"{NAME}: crashed: {type(error).__name__}: {error}", file=sys.stderr)
        return 1
    info.update(seed=args.seed, command=[sys.executable, "-m", f"runners.trackers.{NAME}"] + list(
        argv if argv is not None else sys.argv[1:]),
        environment={k: os.environ.get(k) for k in ("OMP_NUM_THREADS", "FOD_ORB_VOCABULARY")})
    atomic_write_json(Path(args.out) / INFO_FILE, info)
    maps = info["maps"]
    print(SUMMARY_PREFIX + json.dumps({"outcome": maps["outcome"], "lost_at_frame": maps["lost_at_frame"],
                                       "n_maps": maps["n_maps"], "coverage": maps["coverage"],
                                       "vocabulary": info["vocabulary"]["name"],
                                       "vocabulary_kind": info["vocabulary"]["kind"],
                                       "vocabulary_sha256": info["vocabulary"]["sha256"]}, sort_keys=True))
    print(f"{NAME}: {info['n_poses']}/{info['n_frames']} frames tracked in {maps['n_maps']} map(s), "
          f"{info['frames_per_second']:.1f} frames/s -> {args.out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
