"""Time-supported coverage on constructed trajectories with known answers."""
from __future__ import annotations

import numpy as np
import pandas as pd
import pytest

from analysis.live.time_coverage import COVERAGE_COLUMNS, coverage_frame, coverage_summary, time_coverage

FRAMES = np.arange(101) * 0.1  # a 10 s sequence at 10 Hz


def test_full_track_covers_everything():
    result = time_coverage(FRAMES, FRAMES)
    assert result.time_coverage == pytest.approx(1.0)
    assert result.longest_gap_s == pytest.approx(0.1) and result.longest_gap_frames == pytest.approx(1.0)
    assert result.longest_untracked_share == pytest.approx(0.01)
    assert result.head_gap_s == 0 and result.tail_gap_s == 0


def test_lost_in_the_middle_and_at_the_end():
    poses = np.concatenate([FRAMES[:30], FRAMES[60:81]])  # 0.0-2.9 s, then 6.0-8.0 s
    result = time_coverage(poses, FRAMES)
    assert result.time_coverage == pytest.approx(0.8)
    assert result.longest_gap_s == pytest.approx(3.1)
    assert result.longest_gap_share == pytest.approx(0.31)
    assert result.longest_gap_frames == pytest.approx(31.0)
    assert result.tail_gap_s == pytest.approx(2.0)
    assert result.longest_untracked_s == pytest.approx(3.1)
    assert result.n_pose_times == 51


def test_late_start_dominates_untracked_span():
    result = time_coverage(FRAMES[70:], FRAMES)
    assert result.head_gap_s == pytest.approx(7.0)
    assert result.time_coverage == pytest.approx(0.3)
    assert result.longest_untracked_share == pytest.approx(0.7)


def test_keyframe_spacing_is_a_gap_but_covers_the_span():
    keyframes = FRAMES[::10]
    result = time_coverage(keyframes, FRAMES)
    assert result.time_coverage == pytest.approx(1.0)
    assert result.longest_gap_frames == pytest.approx(10.0)


def test_empty_and_single_pose_runs():
    empty = time_coverage([], FRAMES)
    assert empty.time_coverage == 0.0 and empty.longest_untracked_share == 1.0
    assert np.isnan(empty.longest_gap_s) and empty.n_pose_times == 0
    single = time_coverage([5.0], FRAMES)
    assert single.time_coverage == 0.0 and np.isnan(single.longest_gap_s)
    assert single.longest_untracked_s == pytest.approx(5.0)


def test_out_of_span_and_unsorted_duplicated_stamps():
    result = time_coverage([12.0, 2.0, 2.0, -1.0, 4.0], FRAMES)
    assert (result.time_t_first, result.time_t_last) == (0.0, 10.0)
    assert result.n_pose_times == 4
    assert result.longest_gap_s == pytest.approx(6.0)


def test_bad_input_is_rejected():
    with pytest.raises(ValueError, match="at least two frame times"):
        time_coverage([0.0], [0.0])
    with pytest.raises(ValueError, match="NaN"):
        time_coverage([np.nan], FRAMES)


def test_coverage_frame_and_summary():
    runs = pd.DataFrame({"run_id": ["a", "b", "c"], "sequence": ["s", "s", "s"],
                         "branch": ["clean", "clean", "clean"], "method": ["m1", "m1", "m2"]})
    frame = coverage_frame(runs, {"a": FRAMES, "b": FRAMES[:51]}, {"s": FRAMES})
    assert list(frame.columns) == list(COVERAGE_COLUMNS)
    assert frame["time_coverage"].tolist() == pytest.approx([1.0, 0.5, 0.0])
    summary = coverage_summary(pd.concat([runs, frame], axis=1)).set_index("method")
    assert summary.loc["m1", "median_time_coverage"] == pytest.approx(0.75)
    assert summary.loc["m1", "share_full_coverage"] == pytest.approx(0.5)
    assert summary.loc["m2", "median_longest_untracked_share"] == 1.0
    with pytest.raises(KeyError, match="run a"):
        coverage_frame(runs, {}, {"other": FRAMES})
