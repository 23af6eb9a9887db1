"""Figure logic of the corruption-samples page, on generated sequences and the paper's samples."""
from __future__ import annotations

import numpy as np
import pytest
from synthetic_sequence import write_synthetic_sequence

from analysis.live import corruption_samples as page
from runners.corruptions.depth import default_provider
from runners.sequence_io import load_sequence
from runners.vocabulary import Branch, conditions_for

pytestmark = pytest.mark.slow  # real trackers, the whole archive or process kills: outside the fast loop


def test_sample_rows_and_grid(tmp_path):
    seq = load_sequence(write_synthetic_sequence(tmp_path / "tum", "tum", n_frames=3, with_depth=True, rgb=True))
    conditions = conditions_for(["contrast", "geometry_aware/fog", "rain+contrast"], [1, 5])
    rows = page.sample_rows(seq, conditions, 1, depth_provider=default_provider(seq))
    assert [(r.branch, r.family) for r in rows] == [(Branch.IMAGE_SPACE, "contrast"),
                                                   (Branch.GEOMETRY_AWARE, "fog"), (Branch.COMPOUND, "rain+contrast")]
    assert all(sorted(r.images) == [1, 5] and not r.missing for r in rows)
    assert rows[0].images[5].std() < rows[0].images[1].std()  # stronger contrast reduction at severity 5
    fig = page.plot_sample_grid(seq.read_frame(1, "rgb"), rows, [1, 5], "t")
    assert len(fig.axes) == 3 * 3


def test_missing_depth_is_a_reason_not_a_failure(tmp_path):
    seq = load_sequence(write_synthetic_sequence(tmp_path / "k", "kitti", n_frames=3))
    rows = page.sample_rows(seq, conditions_for(["geometry_aware/fog"], [2]), 0, depth_provider=None)
    assert not rows[0].images and "depth" in rows[0].missing[2]


def test_sample_pages_and_ids(tmp_path):
    root = write_synthetic_sequence(tmp_path / "syn_seq", "kitti", n_frames=3)
    pages = page.sample_pages([root], ["zoom_blur", "pixelate"], [1, 3], 0)
    assert [p["figure_id"] for p in pages] == ["fig-samples-syn-seq-image-space"]
    assert pages[0]["inputs"][0].name == "000000.png"


def test_paper_comparison_reports_exact_and_missing(shared):
    table, pages = page.paper_comparison(shared / "corruption_samples")
    zoom = table[(table.family == "zoom_blur") & (table.branch == "image_space")]
    assert len(zoom) == 2 and (zoom.identical_fraction == 1.0).all()
    needs_depth = table[table.family == "near_focus"]
    assert needs_depth.identical_fraction.isna().all() and needs_depth.missing_reason.str.contains("depth").all()
    assert {p["figure_id"] for p in pages} == {"fig-paper-samples-image-space", "fig-paper-samples-geometry-aware",
                                              "fig-paper-samples-compound"}


def test_paper_comparison_without_samples():
    table, pages = page.paper_comparison(None)
    assert pages == [] and "not available" in table.missing_reason.iloc[0]


def test_temporal_table_covers_all_families():
    table = page.temporal_behaviour_table()
    assert len(table) == 19 and table.in_paper.sum() == 13
    assert table.set_index("family").loc["zoom_blur", "fast_path"]
    assert np.all(table.temporal_fixed.str.len() > 10) and np.all(table.temporal_evolving.str.len() > 10)
    deterministic = table[~table.stochastic]
    assert (deterministic.temporal_evolving == deterministic.temporal_fixed).all()  # both: same as per-frame


def test_sample_frames_are_cached_by_content(tmp_path, monkeypatch):
    monkeypatch.setenv("FOD_CACHE", str(tmp_path / "cache"))
    seq = load_sequence(write_synthetic_sequence(tmp_path / "tum", "tum", n_frames=3, with_depth=True, rgb=True))
    conditions = conditions_for(["gaussian_noise", "geometry_aware/fog"], [2])
    first = page.sample_rows(seq, conditions, 1, depth_provider=default_provider(seq))
    assert len(list((tmp_path / "cache" / "samples").glob("*.png"))) == 2
    calls = []
    monkeypatch.setattr(page, "corrupt_single_frame", lambda *a, **k: calls.append(a) or np.zeros((1, 1, 3), np.uint8))
    again = page.sample_rows(seq, conditions, 1, depth_provider=default_provider(seq))
    assert calls == []  # read back, bit for bit
    assert all(np.array_equal(a.images[2], b.images[2]) for a, b in zip(first, again))
    page.sample_rows(seq, conditions_for(["gaussian_noise"], [3]), 1)  # another severity: another key
    other = seq.frame_paths[0]
    other.write_bytes(seq.frame_paths[2].read_bytes())  # an input frame changes: every key changes
    page.sample_rows(load_sequence(seq.root), conditions, 1, depth_provider=default_provider(seq))
    assert len(calls) == 3
