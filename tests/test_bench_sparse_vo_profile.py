"""The profile bench: which parts of sparse_vo's CPU time could still buy the 3x goal.

Its table tells the reader which part is worth making faster. A part timed twice (inside another), a part renamed in
the tracker and so silently counted as "rest", or timers that changed what the tracker computes would each print a
wrong table without any error; these tests catch each."""
from __future__ import annotations

import json
import subprocess
import sys
import time
from pathlib import Path

import pytest

BENCHMARKS = Path(__file__).resolve().parents[1] / "benchmarks"
sys.path.insert(0, str(BENCHMARKS))

import bench_sparse_vo_profile as bench  # noqa: E402
from tracker_parts import COMPONENTS, PartTimers  # noqa: E402

from runners.synthetic_scene import SceneConfig, write_sequence  # noqa: E402
from runners.trackers import sparse_vo  # noqa: E402


def _busy(seconds: float) -> None:
    end = time.process_time() + seconds
    while time.process_time() < end:
        pass


def test_a_part_called_inside_another_counts_for_the_outer_one_only():
    timers = PartTimers()
    inner = timers.wrap("inner", lambda: _busy(0.02))
    outer = timers.wrap("outer", lambda: (_busy(0.02), inner()))
    outer()
    inner()
    assert set(timers.totals) == {"outer", "inner"}
    assert timers.totals["outer"] >= 0.04                  # its own 0.02 s and the inner call it made
    assert 0.02 <= timers.totals["inner"] < 0.04            # only the call made outside the outer part


def test_every_named_part_exists_in_the_current_tracker():
    """A renamed method would leave its time in "rest" without a word: the probe skips parts a version lacks."""
    for label, (where, attribute) in COMPONENTS["sparse_vo"].items():
        owner = {"class": sparse_vo.SparseVO, "module": sparse_vo, "extractor": sparse_vo.GridOrbExtractor}[where]
        assert callable(getattr(owner, attribute, None)), f"{label}: {where}.{attribute} is gone"


def test_share_to_remove_and_the_parts_enough_alone():
    parts = {p: 0.05 for p in bench.PARTS} | {"bundle adjustment": 0.40}
    row = bench.profile_row("s", fps_baseline=10.0, fps_current=20.0, part_shares=parts)
    assert row["speedup"] == pytest.approx(2.0)
    assert row["share_to_remove"] == pytest.approx(1.0 / 3.0)  # 20 fps -> 30 fps: a third of the time must go
    assert row["parts_enough_alone"] == ["bundle adjustment"]
    met = bench.profile_row("s", fps_baseline=10.0, fps_current=31.0, part_shares=parts)
    assert met["share_to_remove"] == 0.0 and met["parts_enough_alone"] == []


def test_shares_are_per_seed_medians_and_the_rest_is_what_no_part_took():
    times = {"n_frames": 10, "seeds": {"0": 2.0, "1": 4.0, "2": 10.0},
             "components_cpu_s": {"0": {"bundle adjustment": 1.0}, "1": {"bundle adjustment": 1.0, "PnP": 1.0},
                                  "2": {"bundle adjustment": 2.0}}}
    out = bench.shares(times)
    assert out["bundle adjustment"] == pytest.approx(0.25)      # median of 0.5, 0.25, 0.2
    assert out["PnP"] == pytest.approx(0.0)                     # median of 0, 0.25, 0
    assert out[bench.REST] == pytest.approx(0.5)                # median of 0.5, 0.5, 0.8
    assert bench.fps(times) == pytest.approx(10 / 4.0)


@pytest.mark.slow
def test_timed_parts_add_up_and_leave_the_outputs_unchanged(tmp_path):
    scene = write_sequence(tmp_path / "scene", SceneConfig(width=192, height=144, n_frames=30, seed=0), progress=False)
    outputs = {}
    for flag in ([], ["--components"]):
        out = tmp_path / ("timed" if flag else "plain")
        subprocess.run([sys.executable, str(BENCHMARKS / "tracker_probe.py"), "--tracker", "sparse_vo", "--sequence",
                        str(scene), "--seeds", "0", "--out", str(out), *flag], check=True)
        outputs[bool(flag)] = (out / "seed=0" / "trajectory.tum").read_bytes()
        times = json.loads((out / "times.json").read_text())
    assert outputs[True] == outputs[False]  # the timers measure the tracker, they do not change it
    parts = times["components_cpu_s"]["0"]
    assert {"ORB extraction", "initialisation", "bundle adjustment", "PnP"} <= set(parts)
    assert all(v > 0 for v in parts.values())
    assert sum(parts.values()) <= times["seeds"]["0"]
    assert times["extract_cpu_s"]["0"] == parts["ORB extraction"]


def test_the_doc_table_names_every_part_and_says_when_no_part_is_enough():
    parts = {p: 0.1 for p in bench.PARTS} | {bench.REST: 0.3}
    rows = [bench.profile_row("short", 10.0, 20.0, parts), bench.profile_row("met", 10.0, 40.0, parts)]
    result = {"rows": rows, "current_version": "x", "seeds": [0], "rounds": 1, "baseline_commit": "b" * 40,
              "speedup_goal": 3.0, "cpu_count": 2, "machine": "m"}
    block = bench.doc_block(result)
    header = next(line for line in block.splitlines() if line.startswith("| sequence"))
    assert all(f" {p} " in header for p in bench.PARTS + [bench.REST])
    short = next(line for line in block.splitlines() if line.startswith("| short"))
    assert "33 %" in short and short.rstrip(" |").endswith("none")   # 10 % each: no part takes a third alone
    assert next(line for line in block.splitlines() if line.startswith("| met")).rstrip(" |").endswith("goal met")
    assert block.startswith(bench.START_MARKER) and block.endswith(bench.END_MARKER)
