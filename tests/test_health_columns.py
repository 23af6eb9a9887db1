"""Issue 26: every tracker writes the health columns of ``runners.trackers.health``, and their values are plausible
on a clean sequence and on a corrupted one (the procedural courtyard, and a copy whose frames 16-19 are noise)."""
from __future__ import annotations

import sys
from pathlib import Path

import cv2
import numpy as np
import pytest

from analysis.live.trust_frames import read_health
from runners.synthetic_scene import SceneConfig, write_sequence
from runners.trackers.failure_inputs import write_sequence_with_failure_tail
from runners.trackers.flow_vo import main as flow_vo_main
from runners.trackers.health import COLUMNS, EMBEDDED_LAYOUT, ORBSLAM3_LAYOUT, RATIOS, SIGNALS_BY_TRACKER, Direction
from runners.trackers.sparse_vo import main as sparse_vo_main
from runners.trackers.trajectory_writer import STATE_FILE

SCENE = SceneConfig(width=160, height=120, n_frames=40, seed=0)
NOISE = range(16, 20)
MAINS = {"sparse_vo": sparse_vo_main, "flow_vo": flow_vo_main}


@pytest.fixture(scope="module")
def sequences(tmp_path_factory):
    root = tmp_path_factory.mktemp("health_inputs")
    scene = write_sequence(root / "scene", SCENE, progress=False)
    gap = root / "noise_gap"
    write_sequence_with_failure_tail(scene, gap, n_real=16, n_failure=4, n_resume=20)
    return {"clean": scene, "corrupted": gap}


def _run(tracker: str, sequence: Path, out: Path):
    threads = cv2.getNumThreads()
    try:
        assert MAINS[tracker](["--sequence", str(sequence), "--out", str(out), "--threads", "1"]) == 0
    finally:
        cv2.setNumThreads(threads)
    with open(out / STATE_FILE, encoding="utf-8") as handle:
        assert tuple(handle.readline().strip().split(",")) == EMBEDDED_LAYOUT
    return read_health(out / STATE_FILE)


def test_every_column_is_defined_once_with_a_meaning_and_each_layout_is_made_of_them():
    for layout in (EMBEDDED_LAYOUT, ORBSLAM3_LAYOUT):
        assert set(layout) <= set(COLUMNS) and len(set(layout)) == len(layout)
    assert set(ORBSLAM3_LAYOUT) == set(COLUMNS)
    assert all(c.meaning and c.label for c in COLUMNS.values())
    assert all(COLUMNS[s].direction is Direction.HIGHER_IS_HEALTHIER for cols in SIGNALS_BY_TRACKER.values() for s in cols)


@pytest.mark.parametrize("tracker", ["sparse_vo", "flow_vo"])
def test_the_ratios_are_written_consistent_and_fall_under_corruption(sequences, tmp_path, tracker):
    clean = _run(tracker, sequences["clean"], tmp_path / "clean")
    corrupted = _run(tracker, sequences["corrupted"], tmp_path / "corrupted")
    for table in (clean, corrupted):
        measured = table[table["inlier_ratio"].notna()]
        assert len(measured) > len(table) // 2
        assert measured["inlier_ratio"].between(0, 1).all()
        assert (measured["n_correspondences"] >= measured["n_inliers"]).all()
        assert np.allclose(measured["inlier_ratio"], measured["n_inliers"] / measured["n_correspondences"],
                           rtol=1e-5)
        if tracker == "flow_vo":
            assert table["fb_survival"].iloc[1:].between(0, 1).all() and np.isnan(table["fb_survival"].iloc[0])
        else:
            assert table["fb_survival"].isna().all()
    healthy = clean[clean["state"] == "OK"]
    assert healthy["inlier_ratio"].median() > 0.8
    noise = corrupted[corrupted["frame"].isin(NOISE)]
    # on noise frames either nothing was measured or the support collapsed
    assert (noise["n_inliers"].fillna(0) < 0.5 * healthy["n_inliers"].median()).all()
    if tracker == "flow_vo":
        assert noise["fb_survival"].max() < 0.5 * healthy["fb_survival"].median()
    else:
        assert (noise["state"] == "LOST").all()


def test_orbslam3_writes_its_keypoints_and_the_tracked_share(tmp_path):
    """The state file from a recorded run dict (no ORB-SLAM3 needed): keypoints and tracked / keypoints."""
    from types import SimpleNamespace

    from runners.trackers.orbslam3 import state_csv_text
    from runners.trackers.orbslam3_maps import OrbState

    run = {"states": [OrbState.NOT_INITIALIZED, OrbState.OK, OrbState.RECENTLY_LOST], "points": [0, 150, 0],
           "map_ids": [-1, 0, 0], "keyframes": [], "keypoints": [0, 300, 280]}
    sequence = SimpleNamespace(timestamps=np.array([0.0, 0.1, 0.2]))
    path = tmp_path / STATE_FILE
    path.write_text(state_csv_text(sequence, run))
    table = read_health(path)
    assert path.read_text().splitlines()[0].split(",") == list(ORBSLAM3_LAYOUT)
    assert table["n_correspondences"].tolist()[1:] == [300, 280]
    assert np.isnan(table["inlier_ratio"][0]) and table["inlier_ratio"][1] == 0.5 and table["inlier_ratio"][2] == 0
    assert table["fb_survival"].isna().all()


@pytest.mark.slow
def test_the_real_orbslam3_writes_plausible_ratios_on_clean_and_noisy_frames(sequences, tmp_path):
    from runners.adapters.orbslam3 import probe_import

    failure = probe_import(sys.executable)
    if failure is not None:
        pytest.skip(f"needs pyorbslam3 and its Debian libraries ({failure})")
    import subprocess

    from runners.trackers.orbslam3_vocabulary import built_vocabulary

    tables = {}
    for name in ("clean", "corrupted"):
        out = tmp_path / name
        # Its own process, as the runner starts every run: ORB-SLAM3 keeps per-process static state (a frame's
        # image bounds are computed once), so a later in-process System on another camera would not initialise.
        done = subprocess.run([sys.executable, "-m", "runners.trackers.orbslam3", "--sequence", str(sequences[name]),
                               "--out", str(out), "--config", '{"ini_th_fast": 10, "min_th_fast": 5}',
                               "--vocabulary", str(built_vocabulary("shared").path)],
                              capture_output=True, text=True, timeout=600)
        assert done.returncode == 0, done.stderr[-2000:]
        tables[name] = read_health(out / STATE_FILE)
    for table in tables.values():
        assert table[list(RATIOS[:2])].notna().all().all()
        assert table["inlier_ratio"].between(0, 1).all()
        assert np.allclose(table["inlier_ratio"], table["n_inliers"] / table["n_correspondences"].clip(lower=1))
    ok = tables["clean"][tables["clean"]["orbslam3_state"] == "OK"]
    assert len(ok) > 20 and ok["inlier_ratio"].median() > 0.1
