"""Adapters: exact upstream command lines, end-to-end runs of stand-in programs, recorded real outputs."""
from __future__ import annotations

import sys
from pathlib import Path

import numpy as np
import pandas as pd
import pytest
from fake_trackers import (
    DPVO_DEMO_FAKE,
    DROID_MODULE_FAKE,
    EMBEDDED_FAKE,
    MONO_TUM_FAKE,
    PIXI_FAKE,
    write_kitti_sequence,
    write_script,
)
from synthetic_sequence import write_synthetic_sequence

from runners.adapters import RunLimits, TrackerSpec, make_adapter, run_tracker
from runners.adapters.dpvo import SEED_BOOTSTRAP
from runners.adapters.droid_slam import WRAPPER
from runners.adapters.orbslam2 import settings_yaml_text
from runners.adapters.staging import load_checked_sequence
from runners.adapters.vslamlab import VslamlabBaseline, import_recorded_run
from runners.run_paths import RunKey, run_dir
from runners.run_record import read_raw_trajectory
from runners.sequence_io import load_sequence, parse_opencv_yaml
from runners.vocabulary import RunnerStatus


@pytest.fixture()
def kitti_seq(tmp_path):
    return write_kitti_sequence(tmp_path / "seq", n_frames=6)


def _key(tracker: str, seed: int = 0) -> RunKey:
    return RunKey("tiny", tracker=tracker, seed=seed)


def test_orbslam2_settings_match_upstream_kitti_yaml(shared):
    folder = shared / "sequences" / "kitti_07_head160"
    sequence = load_sequence(folder)
    ours = parse_opencv_yaml_text(settings_yaml_text(sequence.intrinsics, 10.0))
    upstream = parse_opencv_yaml(folder / "ORB_SLAM2_KITTI04-12.yaml")
    for name in ("Camera.fx", "Camera.fy", "Camera.cx", "Camera.cy", "Camera.k1", "Camera.k2", "Camera.p1",
                 "Camera.p2", "Camera.fps", "ORBextractor.nFeatures", "ORBextractor.scaleFactor",
                 "ORBextractor.nLevels", "ORBextractor.iniThFAST", "ORBextractor.minThFAST"):
        assert float(ours[name]) == pytest.approx(float(upstream[name]), abs=1e-9), name
    assert set(upstream) <= set(ours) | {"Viewer.PointSize"}  # upstream writes 'Viewer.PointSize:2' (no space)


def parse_opencv_yaml_text(text: str) -> dict[str, str]:
    import tempfile

    with tempfile.NamedTemporaryFile("w", suffix=".yaml", delete=False) as handle:
        handle.write(text)
    return parse_opencv_yaml(Path(handle.name))


def _orb_install(tmp_path: Path) -> dict:
    mono = write_script(tmp_path / "ORB_SLAM2" / "Examples" / "Monocular" / "mono_tum", MONO_TUM_FAKE)
    vocabulary = tmp_path / "ORB_SLAM2" / "Vocabulary" / "ORBvoc.txt"
    vocabulary.parent.mkdir(parents=True)
    vocabulary.write_text("vocabulary")
    return {"executable": str(mono), "vocabulary": str(vocabulary)}


def test_orbslam2_command_line_and_staging(tmp_path, kitti_seq):
    options = _orb_install(tmp_path)
    adapter = make_adapter(TrackerSpec("orbslam2", "orbslam2", options))
    work = tmp_path / "work"
    work.mkdir()
    prepared = adapter.prepare(load_checked_sequence(kitti_seq), work, seed=0)
    assert prepared.command == [options["executable"], options["vocabulary"], str(work / "settings.yaml"),
                                str(work / "sequence")]
    lines = (work / "sequence" / "rgb.txt").read_text().splitlines()
    assert len(lines) == 3 + 6 and lines[3].split()[1] == "rgb/000000.png"
    assert float(lines[4].split()[0]) == 0.1038752
    assert (work / "sequence" / "rgb" / "000005.png").resolve() == (kitti_seq / "image_0" / "000005.png").resolve()
    kitti = make_adapter(TrackerSpec("orbslam2", "orbslam2", {**options, "example": "mono_kitti", "xvfb": False}))
    work2 = tmp_path / "work2"
    work2.mkdir()
    kitti.prepare(load_checked_sequence(kitti_seq), work2, seed=0)
    assert (work2 / "sequence" / "image_0" / "000000.png").exists()
    assert [float(v) for v in (work2 / "sequence" / "times.txt").read_text().split()][1] == 0.1038752


@pytest.mark.parametrize("mode, status, message", [
    ("ok", RunnerStatus.OK, "3 poses"),
    ("segv_on_exit", RunnerStatus.OK, "then ended with exit code 139 on shutdown"),
    ("crash", RunnerStatus.CRASH, "std::length_error: cannot create std::vector larger than max_size()"),
])
def test_orbslam2_run_outcomes(tmp_path, kitti_seq, monkeypatch, mode, status, message):
    monkeypatch.setenv("FAKE_ORB_MODE", mode)
    spec = TrackerSpec("orbslam2", "orbslam2", _orb_install(tmp_path))
    record = run_tracker(kitti_seq, spec, _key("orbslam2"), tmp_path / "runs", limits=RunLimits(timeout_s=30))
    assert record.status is status and message in record.message
    folder = run_dir(tmp_path / "runs", _key("orbslam2"))
    if status is RunnerStatus.OK:
        times = read_raw_trajectory(folder / "trajectory.tum")[:, 0]
        sequence_times = load_sequence(kitti_seq).timestamps
        assert times.tolist() == sequence_times[::2].tolist()  # keyframes, the sequence's own times
        assert (folder / "tracker_output" / "KeyFrameTrajectory.txt").is_file()
        assert record.diagnostics["maps_created"] == 1
    else:
        assert record.trajectory is None and record.exit_code == 134


def test_missing_vocabulary_and_missing_frames_are_setup_errors(tmp_path):
    options = _orb_install(tmp_path)
    (Path(options["vocabulary"])).unlink()
    seq = write_kitti_sequence(tmp_path / "seq", n_frames=5)
    record = run_tracker(seq, TrackerSpec("orbslam2", "orbslam2", options), _key("orbslam2"), tmp_path / "runs")
    assert record.status is RunnerStatus.SETUP_ERROR and "vocabulary" in record.message and not record.status.tracker_ran
    broken = write_kitti_sequence(tmp_path / "broken", n_frames=5, missing=2)
    spec = TrackerSpec("fake", "embedded", {"script": str(write_script(tmp_path / "fake.py", EMBEDDED_FAKE))})
    record = run_tracker(broken, spec, _key("fake"), tmp_path / "runs")
    assert record.status is RunnerStatus.SETUP_ERROR and "bad input sequence" in record.message
    assert "000002.png is missing" in record.message
    bad_calib = write_kitti_sequence(tmp_path / "calib", n_frames=5)
    (bad_calib / "calib.txt").write_text("P0: 1 2 3\n")
    record = run_tracker(bad_calib, spec, RunKey("other", tracker="fake"), tmp_path / "runs")
    assert record.status is RunnerStatus.SETUP_ERROR and "calib.txt" in record.message


def test_dpvo_command_line_and_index_timestamps(tmp_path, kitti_seq):
    root = tmp_path / "DPVO"
    write_script(root / "demo.py", DPVO_DEMO_FAKE, executable=False)
    (root / "config").mkdir()
    (root / "config" / "default.yaml").write_text("MIXED_PRECISION: True\n")
    (root / "dpvo.pth").write_text("weights")
    options = {"root": str(root), "python": sys.executable, "network": str(root / "dpvo.pth"), "stride": 2}
    spec = TrackerSpec("dpvo", "dpvo", options)
    work = tmp_path / "work"
    work.mkdir()
    prepared = make_adapter(spec).prepare(load_checked_sequence(kitti_seq), work, seed=7)
    assert prepared.command == [sys.executable, "-c", SEED_BOOTSTRAP, "7", str(root / "demo.py"),
                                "--imagedir", str(work / "images"), "--calib", str(work / "calib.txt"),
                                "--stride", "2", "--network", str(root / "dpvo.pth"),
                                "--config", str(root / "config" / "default.yaml"), "--name", "run", "--save_trajectory"]
    assert (work / "calib.txt").read_text().split() == ["25.6", "25.6", "16.0", "12.0"]
    record = run_tracker(kitti_seq, spec, _key("dpvo", 7), tmp_path / "runs", limits=RunLimits(timeout_s=120))
    assert record.status is RunnerStatus.OK, record.message
    poses = read_raw_trajectory(run_dir(tmp_path / "runs", _key("dpvo", 7)) / "trajectory.tum")
    assert poses[:, 0].tolist() == load_sequence(kitti_seq).timestamps[::2].tolist()  # index t -> frame 2t
    assert poses[0, 1] == np.random.RandomState(7).rand()  # the run's seed reached demo.py's numpy RNG


def test_droid_wrapper_stamps_every_frame_with_its_own_time(tmp_path, kitti_seq):
    root = tmp_path / "DROID-SLAM"
    (root / "droid_slam").mkdir(parents=True)
    (root / "droid_slam" / "droid.py").write_text(DROID_MODULE_FAKE)
    (root / "droid.pth").write_text("weights")
    spec = TrackerSpec("droid_slam", "droid_slam", {"root": str(root), "python": sys.executable,
                                                    "weights": str(root / "droid.pth"),
                                                    "droid_args": {"filter_thresh": 2.4}})
    work = tmp_path / "work"
    work.mkdir()
    prepared = make_adapter(spec).prepare(load_checked_sequence(kitti_seq), work, seed=3)
    assert prepared.command == [sys.executable, str(WRAPPER), "--frames", str(work / "frames.txt"), "--calib",
                                str(work / "calib.txt"), "--weights", str(root / "droid.pth"), "--out",
                                str(work / "trajectory_raw.tum"), "--droid-root", str(root), "--stride", "1",
                                "--seed", "3", "--buffer", "512", "--disable_vis", "--filter_thresh", "2.4"]
    record = run_tracker(kitti_seq, spec, _key("droid_slam"), tmp_path / "runs", limits=RunLimits(timeout_s=120))
    assert record.status is RunnerStatus.OK, record.message
    poses = read_raw_trajectory(run_dir(tmp_path / "runs", _key("droid_slam")) / "trajectory.tum")
    assert poses[:, 0].tolist() == load_sequence(kitti_seq).timestamps.tolist()


@pytest.mark.parametrize("baseline, model_option, model_file", [
    ("orbslam2", "vocabulary", "Vocabulary/ORBvoc.txt"), ("dpvo", "network", "dpvo.pth"),
    ("droidslam", "weights", "droid.pth")])
def test_vslamlab_passthrough_command_and_import(tmp_path, baseline, model_option, model_file):
    root = tmp_path / "VSLAM-LAB"
    folder = root / "Baselines" / {"orbslam2": "ORB_SLAM2", "dpvo": "DPVO", "droidslam": "DROID-SLAM"}[baseline]
    (folder / model_file).parent.mkdir(parents=True, exist_ok=True)
    (folder / model_file).write_text("model")
    (folder / f"vslamlab_{baseline}_settings.yaml").write_text("x: 1\n")
    (root / "pixi.toml").write_text("[project]\n")
    pixi = write_script(tmp_path / "bin" / "pixi", PIXI_FAKE)
    seq = write_synthetic_sequence(tmp_path / "seq", "vslamlab_old", n_frames=5, width=32, height=24)
    spec = TrackerSpec(baseline, "vslamlab", {"root": str(root), "baseline": baseline, "pixi": str(pixi)})
    work = tmp_path / "work"
    work.mkdir()
    prepared = make_adapter(spec).prepare(load_checked_sequence(seq), work, seed=0)
    exp, settings = work / "exp", folder / f"vslamlab_{baseline}_settings.yaml"
    head = [str(pixi), "run", "--frozen", "--manifest-path", str(root / "pixi.toml"), "-e", baseline, "execute_mono"]
    if baseline == "orbslam2":
        tail = [f"sequence_path:{seq}", f"calibration_yaml:{seq / 'calibration.yaml'}",
                f"rgb_txt:{exp / 'rgb_exp.txt'}", f"exp_folder:{exp}", "exp_id:0", f"settings_yaml:{settings}",
                "verbose:0", "mode:mono", f"vocabulary:{folder / model_file}"]
    else:
        tail = ["--sequence_path", str(seq), "--calibration_yaml", str(seq / "calibration.yaml"), "--rgb_txt",
                str(exp / "rgb_exp.txt"), "--exp_folder", str(exp), "--exp_it", "0", "--settings_yaml", str(settings),
                "--verbose", "0", "--mode", "mono"] + (["--upsample", "0"] if baseline == "droidslam" else []) + [
                f"--{model_option}", str(folder / model_file)]
    assert prepared.command == head + tail
    assert (exp / "rgb_exp.txt").read_text().splitlines()[0].split()[1].startswith("rgb/")
    record = run_tracker(seq, spec, RunKey("tiny", tracker=baseline), tmp_path / "runs", limits=RunLimits(timeout_s=30))
    assert record.status is RunnerStatus.OK, record.message
    assert record.trajectory["n_poses"] == 5


# ----------------------------------------------------------------------------- recorded real outputs
def _exp_logs(root: Path) -> pd.DataFrame:
    frames = []
    for log in sorted((root / "VSLAM-LAB-Evaluation").glob("*/vslamlab_exp_log.csv")):
        table = pd.read_csv(log, dtype=str)
        table = table[table["STATUS"] == "completed"]
        table["experiment"] = log.parent.name
        frames.append(table)
    return pd.concat(frames, ignore_index=True)


def test_recorded_orbslam2_runs_classified_like_the_archive(shared):
    from analysis.archive.archive_source import open_archive

    root = open_archive(progress=False)
    logs = _exp_logs(root)
    orb = logs[logs["method_name"] == "orbslam2"]
    checked = {RunnerStatus.OK: 0, RunnerStatus.EMPTY: 0, RunnerStatus.CRASH: 0}
    for row in orb.itertuples():
        folders = list((root / "VSLAM-LAB-Evaluation" / row.experiment).glob(f"*/{row.sequence_name}"))
        assert len(folders) <= 1, (row.experiment, row.sequence_name)
        if not folders:
            continue  # logged, but its folder is not among the runs the paper reports (not archived)
        result = import_recorded_run(folders[0], VslamlabBaseline.ORBSLAM2)
        checked[result["status"]] += 1
        if row.SUCCESS == "True":  # VSLAM-LAB only checks that the file exists: a 0-byte one is EMPTY here
            assert result["status"] in (RunnerStatus.OK, RunnerStatus.EMPTY), (folders[0], result["message"])
        else:
            assert result["status"] is RunnerStatus.CRASH, (folders[0], result["message"])
        if result["status"] is RunnerStatus.EMPTY:
            assert (folders[0] / "00000_KeyFrameTrajectory.txt").stat().st_size == 0
        if result["status"] is RunnerStatus.OK:
            sequence_times = np.loadtxt(folders[0] / "rgb_exp.txt", usecols=0, dtype=np.float64)
            assert np.isin(result["poses"][:, 0], sequence_times).all()  # keyframe times snapped exactly
    # the pinned archive: 78 with keyframes, 38 logged as successes with a 0-byte trajectory, 12 C++ crashes
    assert checked == {RunnerStatus.OK: 78, RunnerStatus.EMPTY: 38, RunnerStatus.CRASH: 12}


def test_recorded_std_length_error_and_track_loss_are_parsed(shared):
    from analysis.archive.archive_source import open_archive

    root = open_archive(progress=False) / "VSLAM-LAB-Evaluation"
    crash = import_recorded_run(root / "exp_kitti3d_orb2" / "KITTI_3D_CORRUPTED" / "far_focus_00_1", "orbslam2")
    assert crash["status"] is RunnerStatus.CRASH and "std::length_error" in crash["message"]
    assert crash["diagnostics"]["images_in_sequence"] == 4541 and crash["poses"] is None
    lost = import_recorded_run(root / "exp_kitti3d_orb2" / "KITTI_3D_CORRUPTED" / "flash_00_2", "orbslam2")
    assert lost["status"] is RunnerStatus.OK and lost["diagnostics"]["track_lost_after_init"] >= 1
    assert lost["diagnostics"]["system_resets"] >= 1 and lost["diagnostics"]["trajectory_saved"]


@pytest.mark.parametrize("experiment, baseline", [("exp_droid_kitti_clean_10seq", "droidslam"),
                                                  ("exp_kitti3d_dpvo", "dpvo"), ("exp_4seasons_part1", "dpvo"),
                                                  ("exp_droid", "droidslam")])
def test_recorded_learned_tracker_runs_map_onto_their_frames(shared, experiment, baseline):
    from analysis.archive.archive_source import open_archive

    root = open_archive(progress=False) / "VSLAM-LAB-Evaluation" / experiment
    folders = sorted(p.parent for p in root.glob("*/*/system_output_00000.txt"))
    assert folders
    for folder in folders:
        result = import_recorded_run(folder, baseline)
        assert result["status"] is RunnerStatus.OK, (folder, result["message"])
        frames = np.loadtxt(folder / "rgb_exp.txt", usecols=0, dtype=np.float64)
        assert len(result["poses"]) == len(frames)  # per-frame trajectories, one pose per frame given
        assert np.array_equal(result["poses"][:, 0], frames)
        if experiment == "exp_droid" and "neighborhood_4" in folder.name:
            assert result["diagnostics"]["visualization_failed"]  # Open3D traceback, yet a full trajectory


def test_every_adapter_kind_resolves_and_an_unknown_kind_is_refused():
    from runners.adapters.base import AdapterKind, TrackerAdapter
    from runners.adapters.registry import ADAPTERS, adapter_class

    assert set(ADAPTERS) == set(AdapterKind)
    for kind in AdapterKind:
        assert issubclass(adapter_class(kind), TrackerAdapter)
        assert adapter_class(kind.value) is adapter_class(kind)
    with pytest.raises(ValueError):
        adapter_class("orbslam9")


def test_every_named_tracker_resolves_and_an_unknown_name_is_refused_before_anything_runs():
    """A typo in ``trackers`` used to become the embedded adapter, then a SETUP_ERROR record per run."""
    import importlib.util

    from runners.adapters.base import AdapterKind
    from runners.adapters.registry import NAMED_TRACKER_KINDS, UnknownTrackerError, adapter_class, kind_of_named_tracker
    from runners.live_study import LivePlan
    from runners.trackers import TrackerName

    for name, kind in NAMED_TRACKER_KINDS.items():
        assert kind_of_named_tracker(name) is kind and adapter_class(kind)
    for name in TrackerName:  # every embedded tracker is a module the embedded adapter can launch
        assert NAMED_TRACKER_KINDS[name.value] is AdapterKind.EMBEDDED
        assert importlib.util.find_spec(f"runners.trackers.{name.value}") is not None
    with pytest.raises(UnknownTrackerError, match="sparse_v0"):
        kind_of_named_tracker("sparse_v0")
    with pytest.raises(UnknownTrackerError, match="known"):
        LivePlan(trackers=("sparse_vo", "sparse_v0"))
