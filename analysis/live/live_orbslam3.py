"""The live pages' ORB-SLAM3 section: maps, repeats, keyframe vs per-frame trajectories, the vocabulary used.

ORB-SLAM3 fails explicitly: after a loss it starts a new map. Every run is evaluated map by map
(``analysis.live.orbslam3_maps``: never aligned together) and its coverage is the share of frames in its longest
map. ORB-SLAM3 is multi-threaded and takes no seed, so its seeds are real repeats of one input: the spread
across them is shown per setting. The keyframe-only trajectory (what ORB-SLAM2's examples export, and the
paper's RPE was computed on) is evaluated beside the per-frame one. The page names the vocabulary from the
run records; a built vocabulary is not the official ``ORBvoc.txt``, and results may differ with it.
"""
from __future__ import annotations

from pathlib import Path

import matplotlib.pyplot as plt
import numpy as np
import pandas as pd
from matplotlib.figure import Figure

from analysis.live.live_records import LiveGroundTruth, ground_truth_of
from analysis.live.orbslam3_maps import output_folder, run_map_summary
from runners.run_record import load_run_record
from runners.trackers.trajectory_writer import STATE_FILE
from runners.vocabulary import RunnerStatus

ORBSLAM3 = "orbslam3"
BUILT_CAVEAT = ("The vocabulary was built by this project (DBoW2 format, k-majority clustering of ORB descriptors "
                "of the frames named above), not the official ORBvoc.txt trained by ORB-SLAM's authors on a large "
                "image set: results with it may differ from those with the official vocabulary, in either direction.")


def study_ground_truth(plan, live_root=None) -> LiveGroundTruth:
    """Ground truth of the study's base sequence (the same one the run table was evaluated against)."""
    from runners.live_study import study_paths

    paths = study_paths(plan, live_root or None)
    return ground_truth_of(plan.sequence, paths.sequence_root / plan.sequence)


def orbslam3_runs(table: pd.DataFrame, gt: LiveGroundTruth, tracker: str = ORBSLAM3) -> pd.DataFrame:
    """One row per ORB-SLAM3 run that tracked: maps, longest-map coverage, per-frame and keyframe APE."""
    rows = []
    for _, row in table[table["method"] == tracker].iterrows():
        folder = Path(str(row["run_dir"]))
        if row["run_status"] != RunnerStatus.OK.value or not (output_folder(folder) / STATE_FILE).is_file():
            continue
        record = load_run_record(folder)
        vocabulary = (record.parameters or {}).get("vocabulary", {})
        summary = (record.diagnostics or {}).get("orbslam3", {})
        maps = run_map_summary(folder, gt.data, len(gt.frame_times))
        rows.append({"run_id": row["run_id"], "branch": row["branch"], "condition": row["condition"],
                     "severity": row["severity"], "seed": row["seed"], "outcome": summary.get("outcome"),
                     "lost_at_frame": summary.get("lost_at_frame"), "n_maps": maps["n_maps"],
                     "longest_map_share": maps["coverage"], "ape_per_frame_m": maps["ape_m_per_frame"],
                     "ape_keyframes_m": maps["ape_m_keyframes"], "n_keyframes": maps["n_poses_keyframes"],
                     "vocabulary": vocabulary.get("name"), "vocabulary_kind": vocabulary.get("kind"),
                     "vocabulary_sha256": vocabulary.get("sha256"),
                     "vocabulary_training": ", ".join(vocabulary.get("training_frames", [])),
                     "wall_time_s": row["wall_time_s"]})
    return pd.DataFrame(rows)


def vocabulary_markdown(runs: pd.DataFrame) -> str:
    """Which vocabulary (or vocabularies) the ORB-SLAM3 runs of this page used, from their records."""
    if runs.empty:
        return "No ORB-SLAM3 run tracked on this page, so no vocabulary is reported."
    lines = []
    for (name, kind, sha, training), group in runs.groupby(
            ["vocabulary", "vocabulary_kind", "vocabulary_sha256", "vocabulary_training"], dropna=False):
        trained = f", trained on {training}" if training else ""
        lines.append(f"- ORB vocabulary **{name}** ({kind}{trained}; sha256 `{str(sha)[:16]}…`): {len(group)} runs")
    if (runs["vocabulary_kind"] == "built").any():
        lines.append("")
        lines.append(BUILT_CAVEAT)
    return "\n".join(lines)


def repeat_spread(runs: pd.DataFrame) -> pd.DataFrame:
    """Per setting: the spread of ORB-SLAM3's repeats (seeds re-run the same input; ORB-SLAM3 ignores them)."""
    if runs.empty:
        return pd.DataFrame()
    grouped = runs.groupby(["branch", "condition", "severity"], dropna=False)
    out = grouped.agg(repeats=("seed", "size"), ape_min_m=("ape_per_frame_m", "min"),
                      ape_median_m=("ape_per_frame_m", "median"), ape_max_m=("ape_per_frame_m", "max"),
                      maps_min=("n_maps", "min"), maps_max=("n_maps", "max"),
                      longest_map_share_min=("longest_map_share", "min"),
                      longest_map_share_max=("longest_map_share", "max"))
    out["ape_range_m"] = out["ape_max_m"] - out["ape_min_m"]
    return out.reset_index()


def keyframe_vs_frame(runs: pd.DataFrame) -> pd.DataFrame:
    """Per branch: APE of the keyframe-only vs the per-frame trajectory of the same runs (longest map)."""
    both = runs.dropna(subset=["ape_per_frame_m", "ape_keyframes_m"]) if not runs.empty else runs
    if both.empty:
        return pd.DataFrame()
    both = both.assign(difference_m=both["ape_keyframes_m"] - both["ape_per_frame_m"])
    out = both.groupby("branch").agg(runs=("run_id", "size"), per_frame_median_m=("ape_per_frame_m", "median"),
                                     keyframes_median_m=("ape_keyframes_m", "median"),
                                     difference_median_m=("difference_m", "median"),
                                     keyframes_lower_share=("difference_m", lambda d: float((d < 0).mean())))
    return out.reset_index()


def figure_keyframe_vs_frame(runs: pd.DataFrame) -> Figure:
    """Keyframe APE against per-frame APE per run (longest map), and maps per run by branch."""
    fig, axes = plt.subplots(1, 2, figsize=(10, 4), layout="tight")
    if not runs.empty:
        for branch, group in runs.groupby("branch"):
            axes[0].scatter(group["ape_per_frame_m"], group["ape_keyframes_m"], s=14, alpha=0.7, label=branch)
            axes[1].scatter(np.full(len(group), branch), group["n_maps"] + np.random.default_rng(0).uniform(
                -0.1, 0.1, len(group)), s=14, alpha=0.7)
        finite = runs[["ape_per_frame_m", "ape_keyframes_m"]].to_numpy(dtype=float)
        finite = finite[np.isfinite(finite)]
        if finite.size:
            lim = (finite.min() * 0.9, finite.max() * 1.1)
            axes[0].plot(lim, lim, color="0.5", lw=1, ls="--")
        axes[0].legend(fontsize=8)
    axes[0].set(xlabel="APE per-frame trajectory [m]", ylabel="APE keyframe trajectory [m]",
                title="ORB-SLAM3: keyframes vs every frame (longest map)")
    axes[1].set(ylabel="maps per run", title="ORB-SLAM3: new maps after loss")
    return fig


def tracker_seconds(table: pd.DataFrame, workers: int) -> pd.DataFrame:
    """Tracker wall time each tracker added to this page (sum over its runs; / workers ~ page seconds)."""
    if table.empty:
        return pd.DataFrame()
    out = table.groupby("method").agg(runs=("run_id", "size"), tracker_seconds=("wall_time_s", "sum"),
                                      median_run_s=("wall_time_s", "median"))
    out["page_seconds_at_workers"] = out["tracker_seconds"] / max(1, int(workers))
    return out.reset_index()


def orbslam3_ids(tag: str) -> dict[str, str]:
    """Figure and table ids of the ORB-SLAM3 section of one sequence's live page."""
    return {"fig_orbslam3": f"fig-live-{tag}-orbslam3", "tbl_orbslam3_keyframes": f"tbl-live-{tag}-orbslam3-keyframes",
            "tbl_orbslam3_repeats": f"tbl-live-{tag}-orbslam3-repeats"}


def outcome_counts(table: pd.DataFrame, tracker: str = ORBSLAM3) -> pd.DataFrame:
    """Per branch: ORB-SLAM3 runs never initialised (EMPTY), lost for good (with the median frame lost at),
    tracked to the end; from each run record's ``orbslam3`` diagnostics. Runs that never started are left out."""
    rows = []
    for _, row in table[table["method"] == tracker].iterrows():
        record = load_run_record(Path(str(row["run_dir"])))
        summary = (record.diagnostics or {}).get("orbslam3")
        if summary:
            rows.append({"branch": row["branch"], "outcome": summary.get("outcome"),
                         "lost_at_frame": summary.get("lost_at_frame"), "n_maps": summary.get("n_maps")})
    if not rows:
        return pd.DataFrame()
    frame = pd.DataFrame(rows)
    counts = frame.pivot_table(index="branch", columns="outcome", values="n_maps", aggfunc="size", fill_value=0)
    counts["median_lost_at_frame"] = frame.groupby("branch")["lost_at_frame"].median()
    counts["runs_with_new_maps"] = frame.groupby("branch")["n_maps"].agg(lambda s: int((s > 1).sum()))
    return counts.reset_index()
