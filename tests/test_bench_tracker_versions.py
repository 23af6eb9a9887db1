"""The versions bench's ``--merge``: rounds of an earlier run count only if they measured the same code.

On a machine whose speed swings, the bench keeps the fastest of its rounds; folding in an earlier run's rounds is
the same estimate over more rounds, but only of the same trackers version, baseline and seeds. A merge that took
another version's rows would report a speed-up that code never had."""
from __future__ import annotations

import sys
from dataclasses import asdict
from pathlib import Path

import pytest

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "benchmarks"))

import bench_tracker_versions as bench  # noqa: E402

from runners.errors import ProjectError  # noqa: E402
from runners.trackers import TRACKERS_VERSION  # noqa: E402


def _row(code: str, fps: float) -> bench.Row:
    return bench.Row("sparse_vo", "kitti", code, TRACKERS_VERSION, 100, fps, fps, 0.3, [0.3], 1, 0, "OK")


def _result(rows: list[bench.Row], version: str = TRACKERS_VERSION, seeds=(0,)) -> dict:
    return {"current_version": version, "baseline_commit": bench.BASELINE_COMMIT, "seeds": list(seeds), "rounds": 2,
            "rows": [asdict(r) for r in rows]}


def test_merged_rounds_keep_the_fastest_of_each_code():
    now = [_row("baseline", 30.0), _row("current", 60.0)]
    earlier = _result([_row("baseline", 25.0), _row("current", 90.0)])
    best = {r.code: r.fps_cpu for r in bench.fastest(now + bench.merged_rows([earlier], bench.BASELINE_COMMIT, [0],
                                                                              ["sparse_vo"]))}
    assert best == {"baseline": 30.0, "current": 90.0}


@pytest.mark.parametrize("change", [{"version": "0.0.1"}, {"seeds": (0, 1)}])
def test_rounds_of_other_code_or_seeds_are_refused(change):
    with pytest.raises(bench.MergeError) as error:
        bench.merged_rows([_result([_row("current", 90.0)], **change)], bench.BASELINE_COMMIT, [0], ["sparse_vo"])
    assert isinstance(error.value, ProjectError)


def test_each_round_pairs_the_current_with_the_baseline_measured_beside_it():
    """The fastest of each code (90 over 30: 3x) can hide that no single round reached 3x; the per-round
    spread is what shows it."""
    rows = [_row("baseline", 30.0), _row("current", 60.0), _row("baseline", 20.0), _row("current", 90.0),
            _row("baseline", 25.0), _row("current", 50.0)]
    table = bench.with_round_spread(bench.summary(bench.fastest(rows)), rows)
    assert table["speedup"].item() == pytest.approx(3.0)
    assert [table[c].item() for c in bench.ROUND_COLUMNS] == pytest.approx([2.0, 2.0, 4.5])
    block = bench.doc_block({"summary": table.to_dict(orient="records"), "baseline_commit": bench.BASELINE_COMMIT,
                             "current_version": TRACKERS_VERSION, "seeds": [0], "cpu_count": 2, "machine": "m",
                             "rounds": 3, "failure_states_kept": {}})
    assert "2.00x to 4.50x" in block
