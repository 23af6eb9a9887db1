"""The real ORB-SLAM3 (pyorbslam3) on a few dozen shared frames, through its CLI and through the runner.

The vocabulary is built once per session from the shared heads (cached under the project's cache folder,
so later sessions reuse it). Skips with a reason when pyorbslam3 cannot load or ../shared is absent.
"""
from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from runners.adapters.base import AdapterKind, TrackerSpec
from runners.adapters.orbslam3 import probe_import
from runners.adapters.runner import run_tracker
from runners.run_paths import RunKey, run_dir
from runners.run_record import TRACKER_OUTPUT_DIR
from runners.sequence_io import load_sequence
from runners.trackers.orbslam3 import KEYFRAME_TRAJECTORY, ORB_STATE_COLUMNS, main
from runners.trackers.orbslam3_maps import OrbState
from runners.vocabulary import RunnerStatus

pytestmark = pytest.mark.slow  # real trackers, the whole archive or process kills: outside the fast loop

TUM = "tum_fr1_xyz_head90"
KITTI = "kitti_07_head160"
ROOT = Path(__file__).resolve().parent.parent
SKIP_NO_ORBSLAM3 = ("needs pyorbslam3 (pip install pyorbslam3==0.1.1) and its Debian libraries "
                    "(libgl1 libegl1 libopengl0 libsm6 libice6 libx11-6 libxext6); scripts/setup_env.sh installs both")


@pytest.fixture(scope="session")
def orbslam3_available():
    failure = probe_import(sys.executable)
    if failure is not None:
        pytest.skip(f"{SKIP_NO_ORBSLAM3} ({failure})")


@pytest.fixture(scope="session")
def vocabulary(shared, orbslam3_available):
    """The default built vocabulary (both shared heads, 10-ary, 6 levels): built once, cached."""
    from runners.trackers.orbslam3_vocabulary import built_vocabulary

    return built_vocabulary("shared")


def _sequence(shared: Path, name: str) -> Path:
    return shared / "sequences" / name


def test_cli_tracks_tum_head_with_orbslam3_states_and_keyframes(shared, vocabulary, tmp_path):
    out = tmp_path / "out"
    code = main(["--sequence", str(_sequence(shared, TUM)), "--out", str(out), "--max-frames", "40",
                 "--vocabulary", str(vocabulary.path)])
    assert code == 0
    states = pd.read_csv(out / "tracking_state.csv", dtype={"timestamp": str})
    assert tuple(states.columns) == ORB_STATE_COLUMNS and len(states) == 40
    assert set(states["orbslam3_state"]) <= {s.value for s in OrbState}
    assert (states["orbslam3_state"] == "OK").sum() >= 15            # measured: initialises at frame ~14
    poses = np.loadtxt(out / "trajectory.tum", ndmin=2)
    frame_times = load_sequence(_sequence(shared, TUM)).timestamps[:40]
    assert np.isin(poses[:, 0], frame_times).all()                   # the sequence's own timestamps
    ok_times = states.loc[states["orbslam3_state"] == "OK", "timestamp"].astype(float).to_numpy()
    np.testing.assert_array_equal(poses[:, 0], ok_times)             # one pose per OK frame, none else
    assert (states.loc[states["orbslam3_state"] == "OK", "map_id"] >= 0).all()
    keyframes = np.loadtxt(out / KEYFRAME_TRAJECTORY, ndmin=2)
    assert 2 <= len(keyframes) < len(poses) + 1 and np.isin(keyframes[:, 0], frame_times).all()
    info = json.loads((out / "tracker_info.json").read_text())
    assert info["vocabulary"]["kind"] == "built" and info["vocabulary"]["sha256"] == vocabulary.sha256
    assert info["vocabulary"]["training"]["training_frames"][0]["sequence"] == TUM
    assert info["orb"]["n_features"] == 1000 and info["maps"]["n_maps"] >= 1
    assert info["cpu_time_s"] > info["vocabulary_load_s"] * 0.5  # its threads' CPU, the vocabulary load included
    assert 0 < info["vocabulary_load_cpu_s"] < info["cpu_time_s"] and info["shutdown_s"] >= 0  # issue 25's split
    assert "Camera1.k3" in (out / "settings.yaml").read_text()


def test_runner_records_kitti_head_run_with_vocabulary_and_maps(shared, vocabulary, tmp_path):
    spec = TrackerSpec("orbslam3", AdapterKind.ORBSLAM3, {"max_frames": 40, "vocabulary": str(vocabulary.path)})
    record = run_tracker(_sequence(shared, KITTI), spec, RunKey(KITTI, tracker="orbslam3"), tmp_path / "runs")
    assert record.status is RunnerStatus.OK, record.message
    assert record.parameters["vocabulary"]["sha256"] == vocabulary.sha256
    assert record.parameters["vocabulary"]["kind"] == "built"
    summary = record.diagnostics["orbslam3"]
    assert summary["n_maps"] >= 1 and 0 < summary["coverage"] <= 1
    folder = run_dir(tmp_path / "runs", RunKey(KITTI, tracker="orbslam3"))
    for name in ("settings.yaml", "keyframe_trajectory.tum", "keyframes.csv", "tracking_state.csv"):
        assert (folder / TRACKER_OUTPUT_DIR / name).is_file(), name


def test_never_initialised_run_is_empty(shared, vocabulary, tmp_path):
    spec = TrackerSpec("orbslam3", AdapterKind.ORBSLAM3, {"max_frames": 3, "vocabulary": str(vocabulary.path)})
    record = run_tracker(_sequence(shared, TUM), spec, RunKey(TUM, tracker="orbslam3"), tmp_path / "runs")
    assert record.status is RunnerStatus.EMPTY, record.message
    assert record.diagnostics["orbslam3"]["outcome"] == "never_initialised"


@pytest.mark.parametrize("problem", ["missing_vocabulary", "corrupt_vocabulary", "unreadable_settings"])
def test_setup_problems_are_setup_errors_naming_what_to_set(shared, orbslam3_available, tmp_path, problem):
    bad_vocabulary = tmp_path / "ORBvoc.txt"
    bad_vocabulary.write_text("10 6 0 0\n0 1 1 2 3\n")
    bad_settings = tmp_path / "settings.yaml"
    bad_settings.write_text("%YAML:1.0\nCamera1.fx: [\n")
    options = {"missing_vocabulary": {"vocabulary": str(tmp_path / "absent" / "ORBvoc.txt")},
               "corrupt_vocabulary": {"vocabulary": str(bad_vocabulary)},
               "unreadable_settings": {"settings": str(bad_settings)}}[problem]
    spec = TrackerSpec("orbslam3", AdapterKind.ORBSLAM3, {"max_frames": 5, **options})
    record = run_tracker(_sequence(shared, TUM), spec, RunKey(TUM, tracker="orbslam3"), tmp_path / "runs")
    assert record.status is RunnerStatus.SETUP_ERROR
    assert ("vocabulary" in record.message) if "vocabulary" in problem else ("settings" in record.message)


def test_interpreter_without_pyorbslam3_is_a_setup_error_naming_the_install(shared, tmp_path):
    python = "/usr/bin/python3"
    if not Path(python).is_file() or probe_import(python) is None:
        pytest.skip(f"needs an interpreter without pyorbslam3 at {python}")
    spec = TrackerSpec("orbslam3", AdapterKind.ORBSLAM3, {"python": python, "max_frames": 5})
    record = run_tracker(_sequence(shared, TUM), spec, RunKey(TUM, tracker="orbslam3"), tmp_path / "runs")
    assert record.status is RunnerStatus.SETUP_ERROR
    assert "pip install pyorbslam3" in record.message and "libgl1" in record.message


SEGFAULTING = r'''
import os, signal, sys
import pyorbslam3  # the native library is loaded, then the process dies as ORB-SLAM3 does when it segfaults

os.kill(os.getpid(), signal.SIGSEGV)
'''


def test_segfault_becomes_a_crash_record_not_a_hang(shared, vocabulary, tmp_path):
    script = tmp_path / "segfaulting_orbslam3.py"
    script.write_text(SEGFAULTING)
    spec = TrackerSpec("orbslam3", AdapterKind.ORBSLAM3, {"script": str(script), "vocabulary": str(vocabulary.path)})
    record = run_tracker(_sequence(shared, TUM), spec, RunKey(TUM, tracker="orbslam3"), tmp_path / "runs")
    assert record.status is RunnerStatus.CRASH and record.signal is not None, record.message


def test_cli_exits_2_with_a_message_on_a_missing_vocabulary(shared, orbslam3_available, tmp_path):
    done = subprocess.run([sys.executable, "-m", "runners.trackers.orbslam3", "--sequence", str(_sequence(shared, TUM)),
                           "--out", str(tmp_path / "out"), "--vocabulary", str(tmp_path / "none.txt")],
                          capture_output=True, text=True, cwd=ROOT, timeout=120)
    assert done.returncode == 2 and "setup error" in done.stderr and "none.txt" in done.stderr


def test_live_page_section_evaluates_maps_repeats_and_names_the_vocabulary(shared, vocabulary, tmp_path):
    from analysis.live.live_orbslam3 import (
        BUILT_CAVEAT,
        keyframe_vs_frame,
        orbslam3_runs,
        outcome_counts,
        repeat_spread,
        tracker_seconds,
        vocabulary_markdown,
    )
    from analysis.live.live_records import ground_truth_of, load_live_runs

    spec = TrackerSpec("orbslam3", AdapterKind.ORBSLAM3, {"max_frames": 40, "vocabulary": str(vocabulary.path)})
    for seed in (0, 1):
        run_tracker(_sequence(shared, TUM), spec, RunKey(TUM, tracker="orbslam3", seed=seed), tmp_path / "runs")
    gt = ground_truth_of(TUM, load_sequence(_sequence(shared, TUM)).head(40).root)
    table = load_live_runs(tmp_path / "runs", {TUM: gt}, cache=False, progress=False)
    runs = orbslam3_runs(table, gt)
    assert len(runs) == 2 and (runs["n_maps"] >= 1).all()
    assert np.isfinite(runs["ape_per_frame_m"]).all() and (runs["ape_per_frame_m"] < 0.05).all()
    assert np.isfinite(runs["ape_keyframes_m"]).all()
    text = vocabulary_markdown(runs)
    assert vocabulary.sha256[:16] in text and BUILT_CAVEAT in text
    spread = repeat_spread(runs)
    assert spread["repeats"].tolist() == [2] and (spread["ape_range_m"] >= 0).all()
    assert keyframe_vs_frame(runs)["runs"].tolist() == [2]
    counts = outcome_counts(table)
    assert counts["tracked_to_end"].tolist() == [2] and counts["runs_with_new_maps"].tolist() == [0]
    seconds = tracker_seconds(table, workers=2)
    assert seconds.loc[0, "runs"] == 2 and seconds.loc[0, "tracker_seconds"] > 0


def test_live_plan_reduced_grid_for_orbslam3():
    from runners.live_study import LivePlan, PlannedVariant, build_live_grid, plan_summary

    plan = LivePlan(trackers=("orbslam3", "flow_vo"), severities=(1, 3), seeds=(0,),
                    families=(("image_space", "gaussian_noise"), ("geometry_aware", "fog")),
                    tracker_families={"orbslam3": ["fog"], "sparse_vo": ["fog"]})
    assert plan.tracker_families == {"orbslam3": ("fog",)}       # an unplanned tracker has nothing to reduce
    assert str(plan_summary(plan).loc["runs planned", "value"]) == str(5 + 3)
    variants = [PlannedVariant(condition, 0, (0,), Path(f"/tmp/{condition.family}_{condition.severity}"))
                for condition in plan.conditions()]
    grid = build_live_grid(plan, variants)
    by_tracker = {name: sorted((e.key.corruption, e.key.severity) for e in grid if e.key.tracker == name)
                  for name in plan.trackers}
    assert by_tracker["orbslam3"] == [("fog", 1), ("fog", 3), ("none", 0)]
    assert len(by_tracker["flow_vo"]) == 5
    assert {e.tracker.kind for e in grid if e.key.tracker == "orbslam3"} == {AdapterKind.ORBSLAM3}
    with pytest.raises(ValueError, match="unknown families"):
        LivePlan(trackers=("orbslam3",), tracker_families={"orbslam3": ["no_such_family"]})


# A warm sweep on a cold vocabulary cache, in a fresh interpreter (its own forkserver, its own cache): the first run's
# prepare builds the vocabulary inside the only worker, then the second run is forked from that worker; threads 1
# as the live study gives it (the child then calls cv2.setNumThreads, where the hang was).
COLD_VOCABULARY_SWEEP = """
import json, sys
from runners.adapters import RunLimits, TrackerSpec
from runners.adapters.base import AdapterKind
from runners.sweep import Variant, build_grid, run_sweep
sequence, runs = sys.argv[1], sys.argv[2]
spec = TrackerSpec("orbslam3", AdapterKind.ORBSLAM3, {"max_frames": 20, "vocabulary_training": "tum", "threads": 1})
grid = build_grid([Variant(sequence, "tum_head")], [spec], [0, 1])
table = run_sweep(grid, runs, workers=1, limits=RunLimits(timeout_s=90), progress=False, launcher="warm")
print(json.dumps(table[["seed", "status"]].astype(str).values.tolist()))
"""


def test_a_warm_sweep_that_builds_the_vocabulary_in_its_worker_does_not_hang_the_next_run(shared, orbslam3_available,
                                                                                         tmp_path):
    """Seen in every cold build before runners.fork_safety: the vocabulary build started OpenCV's thread pool in
    the warm worker, the next forked run hung in cv2.setNumThreads and was recorded as TIMEOUT."""
    import os

    env = {**os.environ, "FOD_CACHE": str(tmp_path / "cache"), "PYTHONPATH": str(ROOT)}
    done = subprocess.run([sys.executable, "-c", COLD_VOCABULARY_SWEEP, str(_sequence(shared, TUM)),
                           str(tmp_path / "runs")], capture_output=True, text=True, timeout=600, env=env, cwd=ROOT)
    assert done.returncode == 0, done.stderr[-3000:]
    statuses = dict(json.loads(done.stdout.strip().splitlines()[-1]))
    assert list((tmp_path / "cache" / "orb_vocabulary").glob("*/ORBvoc_built.txt")), "the sweep built no vocabulary"
    assert len(statuses) == 2 and set(statuses.values()) <= {"OK", "EMPTY"}, statuses  # both ran to their end
    assert "native threads appeared" not in done.stderr  # the worker kept forking: its OpenCV never started a pool


def test_the_wheels_system_reads_the_text_vocabulary_only(orbslam3_available):
    """Why the vocabulary is loaded per run (docs/trackers.md, per-run overhead): pyorbslam3 0.1.1's System has one
    vocabulary loader, DBoW2's ``loadFromTextFile`` (called through the PLT in ``System::System``), no binary loader
    and no constructor taking a loaded vocabulary. A wheel that gains either fails here: then revisit issue 25."""
    import importlib.util
    import shutil

    nm = shutil.which("nm")
    if nm is None:
        pytest.skip("needs binutils' nm to list the wheel's symbols")
    folder = Path(importlib.util.find_spec("pyorbslam3").submodule_search_locations[0])
    core = next(folder.glob("_core*.so"))
    symbols = subprocess.run([nm, "-D", "-C", str(core)], capture_output=True, text=True, check=True).stdout
    member = "TemplatedVocabulary<cv::Mat, DBoW2::FORB>::"
    loaders = {line.split(member, 1)[1].split("(")[0] for line in symbols.splitlines() if member + "load" in line}
    assert loaders == {"loadFromTextFile", "load"}, loaders   # load(cv::FileStorage): DBoW2's YAML, never called
    constructors = [line for line in symbols.splitlines() if " T ORB_SLAM3::System::System(" in line]
    assert constructors and all("TemplatedVocabulary" not in line for line in constructors)


def _long_scene_head(folder: Path, n_frames: int) -> Path:
    """The first ``n_frames`` frames of the long page's scene (notebooks/report_plan.yml, live_study_long) in
    VSLAM-LAB layout, rendered here: the 600-frame figure-eight at 320x240 with 40 boxes, cut to its head (a
    shorter SceneConfig would be a different, tighter route)."""
    import cv2

    from runners.synthetic_scene import (
        GROUNDTRUTH_CSV_HEADER,
        SceneConfig,
        build_scene,
        calibration_yaml_text,
        camera_poses,
        groundtruth_rows,
        render_frame,
    )

    config = SceneConfig(width=320, height=240, n_frames=600, route="figure_eight", n_boxes=40, seed=0)
    scene, poses = build_scene(config), camera_poses(config)
    rows = groundtruth_rows(config)[:n_frames]
    (folder / "rgb_0").mkdir(parents=True)
    for i in range(n_frames):
        rgb, _ = render_frame(scene, poses[i], config)
        cv2.imwrite(str(folder / "rgb_0" / f"{i:06d}.png"), cv2.cvtColor(rgb, cv2.COLOR_RGB2BGR))
    (folder / "rgb.csv").write_text("ts_rgb_0 (ns),path_rgb_0\n" + "".join(  # RGB only: no depth rendered
        f"{r[0]},rgb_0/{i:06d}.png\n" for i, r in enumerate(rows)))
    (folder / "groundtruth.csv").write_text(GROUNDTRUTH_CSV_HEADER + "\n" + "".join(
        f"{r[0]}," + ",".join(f"{x:.9f}" for x in r[1:]) + "\n" for r in rows))
    (folder / "calibration.yaml").write_text(calibration_yaml_text(config))
    return folder


def test_orbslam3_initialises_and_tracks_the_clean_long_scene_at_its_resolution(shared, vocabulary, tmp_path):
    """The long page's resolution was chosen so that ORB-SLAM3 tracks its clean route (measured: initialised at
    frame 1, 149 of 150 frames in one map, twice; at 192x144 the fog variant kept only 29 frames). Its own
    interpreter: ORB-SLAM3's per-process static state must not leak into or out of this run."""
    sequence = _long_scene_head(tmp_path / "long_head", 150)
    out = tmp_path / "out"
    done = subprocess.run([sys.executable, "-m", "runners.trackers.orbslam3", "--sequence", str(sequence), "--out",
                           str(out), "--vocabulary", str(vocabulary.path), "--threads", "1",
                           "--config", json.dumps({"ini_th_fast": 10, "min_th_fast": 5})],
                          capture_output=True, text=True, timeout=600, cwd=ROOT,
                          env={**__import__("os").environ, "PYTHONPATH": str(ROOT)})
    assert done.returncode == 0, done.stderr[-3000:]
    states = pd.read_csv(out / "tracking_state.csv")
    ok = states.index[states["orbslam3_state"] == "OK"]
    assert len(ok) and ok.min() <= 30, f"initialised at frame {ok.min() if len(ok) else None}"
    assert len(ok) >= 120, f"{len(ok)} of 150 frames tracked"
