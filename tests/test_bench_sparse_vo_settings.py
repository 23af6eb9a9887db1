"""The settings bench's verdicts: each setting against the baseline of the same sequence, both bounds on every one.

The bench's numbers decide what the docs say about the 3x goal; a summary that divided by another sequence's baseline,
or called a setting good because its average met the goal, would print a wrong verdict silently. Rows are made here
with known speeds and errors, so the expected verdict is known exactly."""
from __future__ import annotations

import sys
from pathlib import Path

import pytest

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "benchmarks"))

import bench_sparse_vo_settings as bench  # noqa: E402
from bench_tracker_versions import Row  # noqa: E402


def _row(code: str, sequence: str, fps: float, ape: float) -> Row:
    return Row("sparse_vo", sequence, code, "x", 100, fps, fps, ape, [ape], 1, 0, "OK")


def _rows() -> list[Row]:
    return [_row(bench.BASELINE, "a", 10.0, 1.0), _row(bench.BASELINE, "b", 40.0, 0.5),
            # fast enough and as accurate on both
            _row("good", "a", 35.0, 1.05), _row("good", "b", 130.0, 0.5),
            # fast on both, but too inaccurate on b (+20 %): fails although its mean change is under the bound
            _row("lossy", "a", 50.0, 0.8), _row("lossy", "b", 200.0, 0.6),
            # as fast as "good" on a in frames/s, but b's baseline is 4x faster: 35/40 is not a speed-up
            _row("slow_on_b", "a", 35.0, 1.0), _row("slow_on_b", "b", 35.0, 0.5)]


def test_each_setting_is_measured_against_the_same_sequences_baseline():
    table = bench.summary(_rows()).set_index(["setting", "sequence"])
    assert table.loc[("good", "a"), "speedup"] == pytest.approx(3.5)
    assert table.loc[("good", "b"), "speedup"] == pytest.approx(3.25)
    assert table.loc[("slow_on_b", "b"), "speedup"] == pytest.approx(35.0 / 40.0)
    assert table.loc[("lossy", "b"), "ape_change_pct"] == pytest.approx(20.0)
    assert bench.BASELINE not in table.index.get_level_values("setting")


def test_the_fastest_timing_round_replaces_each_rows_own_speed():
    """A setting whose first run fell in a slow minute is judged by its fastest round, the baseline likewise."""
    rows = _rows()
    speed = {(r.code, r.sequence): r.fps_cpu for r in rows} | {("lossy", "a"): 20.0, (bench.BASELINE, "a"): 5.0}
    table = bench.summary(rows, speed).set_index(["setting", "sequence"])
    assert table.loc[("lossy", "a"), "speedup"] == pytest.approx(4.0)
    assert table.loc[("good", "a"), "speedup"] == pytest.approx(7.0)
    assert table.loc[("good", "b"), "speedup"] == pytest.approx(3.25)


def test_a_setting_passes_only_if_every_sequence_meets_both_bounds():
    verdicts = bench.verdicts(bench.summary(_rows())).set_index("setting")
    assert bool(verdicts.loc["good", "all_sequences_meet_both"])
    assert not bool(verdicts.loc["lossy", "all_sequences_meet_both"])
    assert verdicts.loc["lossy", "worst_sequence"] == "b"
    assert not bool(verdicts.loc["slow_on_b", "all_sequences_meet_both"])
    assert verdicts.loc["slow_on_b", "min_speedup"] == pytest.approx(35.0 / 40.0)


def test_doc_table_shows_every_setting_in_order_with_its_verdict(tmp_path):
    rows = _rows()
    table = bench.summary(rows)
    result = {"summary": table.to_dict("records"), "verdicts": bench.verdicts(table).to_dict("records"),
              "variants": {"slow_on_b": {}, "good": {}, "lossy": {}}, "baseline_commit": "0123456789abcdef",
              "seeds": [0, 1], "timing_seeds": [0], "timing_rounds": 2, "speedup_goal": 3.0, "ape_bound": 0.1, "current_version": "9.9.9", "cpu_count": 2,
              "machine": "test"}
    block = bench.doc_block(result)
    lines = [line for line in block.splitlines() if line.startswith("| ") and "---" not in line]
    assert [line.split(" | ")[0] for line in lines[1:]] == ["| slow_on_b", "| good", "| lossy"]
    assert "3.50x, +5 %" in lines[2] and lines[2].endswith("| yes |")
    assert "5.00x, +20 %" in lines[3] and lines[3].endswith("| no |")
