"""The corruption-parameters page logic: temporal table, plane-sweep accuracy on TUM, fog contrast by row band."""
from __future__ import annotations

import json

import matplotlib

matplotlib.use("Agg")

import numpy as np
import pandas as pd
import pytest

from analysis.core.provenance import save_figure
from analysis.live import depth_accuracy as page
from runners.corruptions.geometry_aware import apply_geometry
from runners.corruptions.geometry_params import GeometryFamily
from runners.corruptions.registry import PAPER_IMAGE_SPACE, Family
from runners.sequence_io import load_sequence


@pytest.fixture(scope="module")
def inputs(shared):
    return page.resolve_page_inputs(str(shared / "sequences"), None, None, str(shared / "corruption_samples"))


@pytest.fixture(scope="module")
def tum_pairs(inputs, tmp_path_factory):
    sequence = load_sequence(inputs.tum)
    provider = page.plane_sweep_provider((0.3, 10.0), cache_root=tmp_path_factory.mktemp("depth"))
    return sequence, page.depth_pairs(sequence, [45, 85], provider)


def test_temporal_table_has_one_statement_per_family_of_both_branches():
    table = page.temporal_coherence_table()
    geometry = table[table.branch == "geometry_aware"]
    assert set(geometry.family) == {f.value for f in GeometryFamily}
    image_space = table[table.branch == "image_space"]
    assert {f.value for f in PAPER_IMAGE_SPACE} <= set(image_space.family)
    for option in ("temporal=fixed", "temporal=evolving"):  # one statement per image-space family and option
        assert sorted(image_space[image_space.option == option].family) == sorted(f.value for f in Family)
    assert set(image_space.option) == {"temporal=fixed", "temporal=evolving"}
    assert table["what it does"].str.len().gt(10).all() and not table.duplicated(["branch", "family", "option"]).any()


def test_row_band_contrast_sees_haze_growing_or_shrinking_with_distance():
    rng = np.random.default_rng(0)
    clean = rng.uniform(40, 200, (120, 160, 3)).astype(np.uint8)
    rows = np.linspace(30.0, 2.0, 120, dtype=np.float32)  # street-like: far at the top, near at the bottom
    far_up = np.repeat(rows[:, None], 160, axis=1)
    gray = clean.mean(axis=2)
    trends = []
    for depth in (far_up, far_up[::-1].copy()):
        fogged = apply_geometry("fog", clean, 2, depth, seed=0).mean(axis=2)
        bands = page.row_band_contrast(gray, fogged, 6, depth).assign(source="synthetic", severity=2)
        assert list(bands.band) == list(range(6)) and bands.row_end.iloc[-1] == 120
        trends.append(page.fog_depth_trend(bands).iloc[0])
    grows, shrinks = trends
    assert grows["spearman(row downward, retained)"] == pytest.approx(1.0)
    assert grows["spearman(band depth, retained)"] == pytest.approx(-1.0)
    assert "grows with distance" in grows["verdict"] and "shrinks with distance" in shrinks["verdict"]
    with pytest.raises(ValueError, match="differ in size"):
        page.row_band_contrast(gray, gray[1:], 4)


def test_paper_and_our_fog_bands_are_computed_from_the_data(inputs, tmp_path):
    paper = page.paper_fog_bands(inputs.samples, [1, 5], 5)
    assert len(paper) == 10 and paper.contrast_retained.between(0.0, 1.5).all()
    strong = paper[paper.severity == 5].contrast_retained.mean()
    assert strong < paper[paper.severity == 1].contrast_retained.mean()  # severity 5 is the thicker fog
    kitti = load_sequence(inputs.kitti)
    provider = page.plane_sweep_provider(cache_root=tmp_path)
    ours = page.our_fog_bands(kitti, 50, [1, 5], 5, provider)
    trend = page.fog_depth_trend(pd.concat([paper, ours], ignore_index=True))
    pd.set_option("display.width", 200)
    print(trend.round(3).to_string(index=False))
    mine = trend[trend.source.str.startswith("ours")]
    assert (mine["spearman(row downward, band depth)"] < 0).all()  # KITTI depth falls toward the bottom rows
    assert mine.verdict.str.contains("grows with distance").all()
    with pytest.raises(FileNotFoundError, match="fog_00_3"):
        page.paper_fog_bands(inputs.samples, [3], 5)
    fig = page.plot_fog_bands(pd.concat([paper, ours]))
    assert len(fig.axes[0].lines) == 4


def test_plane_sweep_accuracy_on_tum_against_kinect_depth(tum_pairs):
    sequence, pairs = tum_pairs
    table = page.accuracy_table(pairs)
    summary = page.accuracy_summary(table)
    print(table.round(3).to_string(index=False))
    assert list(table.frame) == [45, 85] and table.missing.isna().all()
    assert (table.abs_rel < 0.3).all() and (table["delta_1.25"] > 0.7).all() and (table.coverage > 0.01).all()
    assert (table.abs_rel < table.baseline_abs_rel).all()  # better than the oracle constant-depth baseline
    assert summary.loc["abs_rel", "mean"] == pytest.approx(table.abs_rel.mean())
    assert summary["frames evaluated"].iloc[0] == 2
    errors = page.relative_errors(pairs)
    assert errors.size == table.pixels.sum()
    assert np.mean(np.abs(errors)) == pytest.approx(np.average(table.abs_rel, weights=table.pixels))


def test_a_frame_without_estimate_stays_missing(inputs, tmp_path):
    sequence = load_sequence(inputs.tum)
    provider = page.plane_sweep_provider((0.3, 10.0), cache_root=tmp_path, min_baseline_m=50.0)  # no neighbour
    pairs = page.depth_pairs(sequence, [10], provider)
    table = page.accuracy_table(pairs)
    assert table.abs_rel.isna().all() and "baseline" in table.missing.iloc[0]
    assert page.accuracy_summary(table)["frames missing"].iloc[0] == 1
    with pytest.raises(ValueError, match="no estimate"):
        page.plot_depth_example(sequence, pairs[0])
    with pytest.raises(ValueError, match="outside sequence"):
        page.depth_pairs(sequence, [10_000], provider)


def test_figures_are_saved_with_provenance(tum_pairs, inputs, tmp_path):
    sequence, pairs = tum_pairs
    figures = {"fig-plane-sweep-example": page.plot_depth_example(sequence, pairs[0]),
               "fig-plane-sweep-errors": page.plot_error_histogram(pairs)}
    assert len(figures["fig-plane-sweep-example"].axes) >= 4
    for figure_id, fig in figures.items():
        sidecar = save_figure(fig, figure_id, notebook="notebooks/corruption_parameters.ipynb",
                              parameters={"frames": [45, 85]}, inputs=[inputs.tum / "groundtruth.txt"],
                              caption="test", out_dir=tmp_path, display=False)
        assert (tmp_path / f"{figure_id}.png").stat().st_size > 1000
        assert json.loads((tmp_path / f"{figure_id}.json").read_text())["id"] == sidecar["id"] == figure_id


def test_unresolvable_inputs_raise_clearly(tmp_path):
    with pytest.raises(FileNotFoundError, match="TUM sequence .*does not exist"):
        page.resolve_page_inputs(str(tmp_path), None, None, str(tmp_path))
