"""Per-map evaluation of ORB-SLAM3 runs: each Atlas map on its own, never aligned together.

After a loss, monocular ORB-SLAM3 starts a new map with its own origin and scale; aligning all maps as one
trajectory scores the jump between them (metres on KITTI), not the tracking. Here every map is associated
and Sim(3)-aligned to ground truth separately (``analysis.core.evaluate.evaluate_pair``, the project's evo
convention) for both the per-frame trajectory and the keyframe-only one (what ORB-SLAM2's examples export).
A run's coverage is the share of its frames tracked in its longest map (``runners.trackers.orbslam3_maps``).
"""
from __future__ import annotations

from dataclasses import asdict, dataclass
from pathlib import Path

import numpy as np
import pandas as pd

from analysis.core.evaluate import evaluate_pair
from runners.run_record import TRACKER_OUTPUT_DIR
from runners.trackers.orbslam3 import KEYFRAME_MAPS, KEYFRAME_TRAJECTORY, ORB_STATE_COLUMNS
from runners.trackers.orbslam3_maps import NO_MAP
from runners.trackers.trajectory_writer import STATE_FILE, TRAJECTORY_FILE
from runners.trajectory_io import read_tum_rows, trajectory_from_array

MIN_MAP_POSES = 3
TRAJECTORY_KINDS = ("per_frame", "keyframes")


@dataclass(frozen=True)
class MapEvaluation:
    """One map of one run, one trajectory kind."""

    kind: str                 # per_frame | keyframes
    map_id: int
    n_poses: int
    n_assoc: int
    ape_m: float
    rpe_m: float
    gt_length_m: float        # ground-truth path length over the map's associated poses
    ape_pct_distance: float   # 100 * APE / path length
    scale: float
    error: str | None


def output_folder(folder: str | Path) -> Path:
    """The tracker's own output folder: a run record's ``tracker_output/`` or a CLI ``--out`` folder."""
    folder = Path(folder)
    return folder / TRACKER_OUTPUT_DIR if (folder / TRACKER_OUTPUT_DIR / STATE_FILE).is_file() else folder


def _tum(path: Path) -> np.ndarray:
    if not path.is_file() or path.stat().st_size == 0:
        return np.zeros((0, 8))
    return read_tum_rows(path)


def map_poses(folder: str | Path) -> dict[str, dict[int, np.ndarray]]:
    """{kind: {map id: (n, 8) TUM rows}} of one ORB-SLAM3 output folder."""
    out = output_folder(folder)
    states = pd.read_csv(out / STATE_FILE, dtype={"timestamp": str})
    missing = [c for c in ORB_STATE_COLUMNS if c not in states.columns]
    if missing:
        raise ValueError(f"{out / STATE_FILE}: not an ORB-SLAM3 state file (no column {missing})")
    map_of_time = dict(zip(states["timestamp"].astype(float), states["map_id"].astype(int)))
    frames = _tum(out / TRAJECTORY_FILE)
    per_frame: dict[int, list] = {}
    for row in frames:
        per_frame.setdefault(map_of_time.get(float(row[0]), NO_MAP), []).append(row)
    keyframes = _tum(out / KEYFRAME_TRAJECTORY)
    kf_maps = pd.read_csv(out / KEYFRAME_MAPS) if (out / KEYFRAME_MAPS).is_file() else pd.DataFrame()
    by_kf: dict[int, list] = {}
    for row, map_id in zip(keyframes, kf_maps.get("map_id", pd.Series(dtype=int)).astype(int)):
        by_kf.setdefault(int(map_id), []).append(row)
    return {"per_frame": {m: np.array(rows) for m, rows in per_frame.items() if m != NO_MAP},
            "keyframes": {m: np.array(rows) for m, rows in by_kf.items()}}


def _path_length(gt: np.ndarray, t0: float, t1: float) -> float:
    inside = gt[(gt[:, 0] >= t0) & (gt[:, 0] <= t1), 1:4]
    return float(np.linalg.norm(np.diff(inside, axis=0), axis=1).sum()) if len(inside) > 1 else float("nan")


def evaluate_map(kind: str, map_id: int, est: np.ndarray, gt: np.ndarray) -> MapEvaluation:
    if len(est) < MIN_MAP_POSES:
        return MapEvaluation(kind, map_id, len(est), 0, np.nan, np.nan, np.nan, np.nan, np.nan,
                             f"{len(est)} pose(s): at least {MIN_MAP_POSES} needed")
    result = evaluate_pair(trajectory_from_array(gt), trajectory_from_array(est))
    length = _path_length(gt, result["t_first"], result["t_last"]) if result["associable"] else np.nan
    pct = 100.0 * result["ape_rmse"] / length if length and np.isfinite(length) and length > 0 else np.nan
    return MapEvaluation(kind, map_id, len(est), result["n_assoc"], result["ape_rmse"], result["rpe_rmse"],
                         length, pct, result["scale"], result["error"])


def evaluate_maps(folder: str | Path, gt: np.ndarray) -> pd.DataFrame:
    """One row per (trajectory kind, map): APE in m and in % of the distance travelled, each map alone."""
    rows = [asdict(evaluate_map(kind, map_id, est, gt))
            for kind, maps in map_poses(folder).items() for map_id, est in sorted(maps.items())]
    columns = list(MapEvaluation.__dataclass_fields__)
    return pd.DataFrame(rows, columns=columns)


def run_map_summary(folder: str | Path, gt: np.ndarray, n_frames: int) -> dict:
    """Maps, coverage (frames of the longest map / all frames) and the longest map's APE, both kinds."""
    table = evaluate_maps(folder, gt)
    frames = table[table["kind"] == "per_frame"]
    out = {"n_maps": int(len(frames)), "longest_map_frames": int(frames["n_poses"].max()) if len(frames) else 0}
    out["coverage"] = out["longest_map_frames"] / n_frames if n_frames else np.nan
    longest = int(frames.loc[frames["n_poses"].idxmax(), "map_id"]) if len(frames) else None
    for kind in TRAJECTORY_KINDS:
        row = table[(table["kind"] == kind) & (table["map_id"] == longest)]
        out[f"ape_m_{kind}"] = float(row["ape_m"].iloc[0]) if len(row) else np.nan
        out[f"ape_pct_{kind}"] = float(row["ape_pct_distance"].iloc[0]) if len(row) else np.nan
        out[f"n_poses_{kind}"] = int(row["n_poses"].iloc[0]) if len(row) else 0
    return out
