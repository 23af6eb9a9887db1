"""ORB-SLAM3 states -> maps, gaps, outcome (the run-status taxonomy), and the settings file."""
from __future__ import annotations

import pytest

from runners.sequence_io import Intrinsics
from runners.trackers.orbslam3_maps import NO_MAP, GapKind, OrbState, TrackingOutcome, assign_maps, summarize
from runners.trackers.orbslam3_settings import (
    SettingsError,
    check_settings_file,
    scaled_orb_parameters,
    settings_yaml_text,
)

N, OK, RL, LOST = OrbState.NOT_INITIALIZED, OrbState.OK, OrbState.RECENTLY_LOST, OrbState.LOST


def test_never_initialised_is_empty_outcome():
    summary = summarize([N] * 10)
    assert summary.outcome is TrackingOutcome.NEVER_INITIALISED and summary.n_tracked == 0 and summary.n_maps == 0
    assert summary.coverage == 0.0 and summary.lost_at_frame is None


def test_initialised_then_lost_for_good_names_the_frame():
    states = [N, N, OK, OK, OK, RL, RL, LOST, N, N]
    summary = summarize(states)
    assert summary.outcome is TrackingOutcome.LOST and summary.lost_at_frame == 5 and summary.n_maps == 1
    assert assign_maps(states) == [NO_MAP, NO_MAP, 0, 0, 0, 0, 0, NO_MAP, NO_MAP, NO_MAP]


def test_recently_lost_then_relocalised_is_a_gap_in_the_same_map():
    summary = summarize([N, OK, OK, RL, RL, OK, OK])
    assert summary.outcome is TrackingOutcome.TRACKED_TO_END and summary.n_maps == 1
    assert [(g.first_frame, g.last_frame, g.kind) for g in summary.gaps] == [(3, 4, GapKind.RECENTLY_LOST)]


def test_loss_then_new_map_counts_maps_and_longest_map_coverage():
    states = [N, OK, OK, OK, RL, LOST, N, N, OK, OK, OK, OK, OK]
    summary = summarize(states)
    assert assign_maps(states)[8:] == [1] * 5
    assert summary.n_maps == 2 and summary.frames_per_map == {0: 3, 1: 5}
    assert summary.longest_map == 1 and summary.coverage == pytest.approx(5 / 13)
    assert summary.gaps[0].kind is GapKind.NEW_MAP and summary.outcome is TrackingOutcome.TRACKED_TO_END


def test_orb_parameters_scale_with_resolution():
    tum = scaled_orb_parameters(640, 480)
    kitti = scaled_orb_parameters(1241, 376)
    small = scaled_orb_parameters(192, 144)
    assert tum.n_features == 1000 and tum.n_levels == 8
    assert 1800 <= kitti.n_features <= 2000                      # ORB-SLAM's own KITTI setting is 2000
    assert small.n_features == 500 and small.n_levels < 8
    assert scaled_orb_parameters(640, 480, n_features=1500).n_features == 1500


def test_settings_file_carries_calibration_and_distortion(tmp_path):
    intr = Intrinsics(517.3, 516.5, 318.6, 255.3, 640, 480, (0.26, -0.95, -0.005, 0.0026, 1.16))
    path = tmp_path / "settings.yaml"
    path.write_text(settings_yaml_text(intr, 30.0, scaled_orb_parameters(640, 480)))
    values = check_settings_file(path)
    assert values["Camera1.fx"] == pytest.approx(517.3) and values["ORBextractor.nFeatures"] == 1000
    text = path.read_text()
    assert 'File.version: "1.0"' in text and "Camera1.k3: 1.16" in text and "Camera1.p2: 0.0026" in text


def test_unreadable_or_incomplete_settings_are_rejected(tmp_path):
    broken = tmp_path / "broken.yaml"
    broken.write_text("%YAML:1.0\nCamera1.fx: [unclosed\n")
    with pytest.raises(SettingsError):
        check_settings_file(broken)
    partial = tmp_path / "partial.yaml"
    partial.write_text("%YAML:1.0\nCamera1.fx: 500.0\n")
    with pytest.raises(SettingsError, match="Camera1.fy"):
        check_settings_file(partial)
    with pytest.raises(SettingsError, match="not found"):
        check_settings_file(tmp_path / "absent.yaml")


def test_run_record_trajectory_is_the_longest_map_only(tmp_path):
    """Two ORB-SLAM3 maps never enter one trajectory: the adapter hands the runner the longest map's poses."""
    import numpy as np

    from runners.adapters.base import PreparedRun, TrackerSpec
    from runners.adapters.orbslam3 import Orbslam3Adapter
    from runners.run_record import TimestampSource
    from runners.trackers.orbslam3 import ORB_STATE_COLUMNS

    states = [N, OK, OK, OK, LOST, N, OK, OK, OK, OK, OK]
    maps = assign_maps(states)
    times = [round(0.1 * i, 1) for i in range(len(states))]
    out = tmp_path / "out"
    out.mkdir()
    lines = [",".join(ORB_STATE_COLUMNS)] + [f"{i},{t!r},X,0,0,0,{s.value},{m}"
                                             for i, (t, s, m) in enumerate(zip(times, states, maps))]
    (out / "tracking_state.csv").write_text("\n".join(lines) + "\n")
    tracked = [i for i, s in enumerate(states) if s is OK]
    (out / "trajectory.tum").write_text("".join(f"{times[i]!r} {i} 0 0 0 0 0 1\n" for i in tracked))
    prepared = PreparedRun(command=[], cwd=tmp_path, raw_trajectory=out / "trajectory.tum",
                           timestamp_source=TimestampSource.FRAME_TIME, frame_times=np.array(times))
    poses = Orbslam3Adapter(TrackerSpec("orbslam3", "orbslam3")).read_trajectory(prepared)
    np.testing.assert_array_equal(poses[:, 1], [6, 7, 8, 9, 10])     # map 1 (5 frames), not map 0 (3 frames)
