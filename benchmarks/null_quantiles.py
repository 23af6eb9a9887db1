"""The null quantiles of the shared sequences, measured: what estimates without information about the route score.

Usage: ``.venv/bin/python benchmarks/null_quantiles.py [--draws 200] [--doc docs/verdicts.md]``.
For every sequence the project evaluates against (KITTI 00-10 from the official poses; the shared KITTI 07 and
TUM fr1_xyz heads at the live pages' default lengths and whole; the procedural courtyard at the default
page's size, and the long page's 600-frame figure-eight) it computes the null over the whole ground truth
(``analysis.core.null_model``, the verdict's reference) and writes the Markdown table into ``docs/verdicts.md``
between its ``null-quantiles`` markers.
Nothing in that table is typed.
"""
from __future__ import annotations

import argparse
import os
import tempfile
import time
from pathlib import Path

os.environ.setdefault("MPLBACKEND", "Agg")

import numpy as np  # noqa: E402
import pandas as pd  # noqa: E402
from doc_tables import markdown_table, write_between  # noqa: E402  (benchmarks/, the script's own folder)

from analysis.archive.ground_truth import kitti_poses_to_tum, read_kitti_poses  # noqa: E402
from analysis.core.null_model import null_quantile_table  # noqa: E402
from analysis.live.live_records import ground_truth_of  # noqa: E402
from runners.config import resolve_inputs  # noqa: E402

START_MARKER, END_MARKER = "<!-- null-quantiles:start", "<!-- null-quantiles:end -->"
LIVE_HEADS = {"kitti_07_head160": (30, 160), "tum_fr1_xyz_head90": (30, 90)}


def shared_ground_truths(work: Path) -> dict[str, np.ndarray]:
    """Every ground truth the pages evaluate against, by the name the table prints."""
    inputs = resolve_inputs()
    out: dict[str, np.ndarray] = {}
    if inputs.kitti_poses is not None:
        for path in sorted(Path(inputs.kitti_poses).glob("[0-9][0-9].txt")):
            poses = read_kitti_poses(path)
            out[f"KITTI {path.stem}"] = kitti_poses_to_tum(poses, np.arange(len(poses)) * 0.1)
    if inputs.sequences is not None:
        for name, lengths in LIVE_HEADS.items():
            folder = Path(inputs.sequences) / name
            if not folder.is_dir():
                continue
            truth = ground_truth_of(name, folder)
            for n in lengths:  # the head as the live page crops it: the frames' time span
                end = truth.frame_times[min(n, len(truth.frame_times)) - 1] + 0.01
                out[f"{name}, {n} frames"] = truth.data[truth.data[:, 0] <= end]
    from runners.synthetic_scene import SceneConfig, groundtruth_rows, write_sequence

    scene = write_sequence(work / "synthetic_courtyard", SceneConfig(width=192, height=144, n_frames=40, seed=0),
                           progress=False)
    out["procedural courtyard, 40 frames"] = ground_truth_of("synthetic_courtyard", scene).data
    # the long live page's route (its ground truth needs no rendering): a figure-eight that revisits its start
    eight = SceneConfig(width=320, height=240, n_frames=600, seed=0, route="figure_eight", n_boxes=40)
    rows = np.array(groundtruth_rows(eight), dtype=float)
    out["procedural figure-eight, 600 frames"] = np.column_stack([rows[:, 0] * 1e-9, rows[:, 1:]])
    return out


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--draws", type=int, default=200)
    parser.add_argument("--doc", type=Path, default=Path("docs/verdicts.md"))
    args = parser.parse_args()
    started = time.perf_counter()
    with tempfile.TemporaryDirectory() as work:
        table = null_quantile_table(shared_ground_truths(Path(work)), n_draws=args.draws, cache=False)
    elapsed = time.perf_counter() - started
    shown = table[["sequence", "poses", "q01", "q05", "q50", "shuffled_steps_q01", "random_walk_q01",
                   "straight_line"]].rename(columns={
        "poses": "poses", "q01": "1st pct", "q05": "5th pct", "q50": "median", "shuffled_steps_q01": "shuffled 1st pct",
        "random_walk_q01": "random walk 1st pct", "straight_line": "straight line"})
    text = (f"<!-- null-quantiles:start (written by benchmarks/null_quantiles.py --draws {args.draws}; do not edit) -->\n\n"
            + markdown_table(shown)
            + f"\n\n{args.draws} draws per random family, seed 0; computed in {elapsed:.0f} s.\n\n"
            + END_MARKER)
    write_between(args.doc, START_MARKER, END_MARKER, text)
    print(text)
    print(f"wrote the table into {args.doc}")


if __name__ == "__main__":
    pd.set_option("display.width", 200)
    main()
