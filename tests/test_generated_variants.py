"""Generation page: plan -> generate_variants -> tables and read-back checks, on generated sequences."""
from __future__ import annotations

import json

import pytest
from synthetic_sequence import write_synthetic_sequence

from analysis.live import generated_variants as page
from runners.corruptions.variant_plan import plan_generation, run_generation


@pytest.fixture()
def tum_like(tmp_path):
    return write_synthetic_sequence(tmp_path / "tum_like", "tum", n_frames=5, with_depth=True, rgb=True)


def test_plan_folders_are_self_describing_and_head_is_recorded(tum_like, tmp_path):
    plan = plan_generation(tum_like, ["contrast", "geometry_aware/fog"], [1, 5], n_frames=3,
                           output_root=tmp_path / "variants")
    assert len(plan.sequence) == 3 and plan.needs_depth and plan.depth_provider.name == "dataset"
    summary = page.plan_summary(plan).set_index("branch")
    assert summary.loc["geometry_aware", "variants"] == 2 and summary.loc["image_space", "severities"] == "1, 5"
    folders = page.plan_table(plan)["folder"].tolist()
    assert folders[0] == ("seq=tum_like/branch=image_space/corruption=contrast/severity=1/temporal=per_frame/"
                          "repeat=0")
    assert all(str(spec.out_dir).startswith(str(tmp_path / "variants" / "frames=3")) for spec in plan.specs)


def test_generation_table_readback_and_reuse(tum_like, tmp_path):
    plan = plan_generation(tum_like, ["gaussian_noise", "zoom_blur", "geometry_aware/rain", "fog+contrast"],
                           [2], output_root=tmp_path / "v")
    table = page.generation_table(plan, run_generation(plan, workers=2, progress=False))
    assert table["status"].tolist() == ["generated"] * 4 and table["complete"].all()
    assert table["frames_written"].tolist() == [5] * 4
    assert table.set_index("family").loc["rain", "depth_source"] == "dataset"
    check = page.readback_check(plan, [0, 4])
    assert check["hash_matches_manifest"].all() and check["recomputed_alone_identical"].all()
    summary = page.generation_summary(table).set_index("branch")
    assert summary.loc["image_space", "generated"] == 2 and summary.loc["compound", "frames_written"] == 5
    assert summary.loc["geometry_aware", "depth_sources"] == "dataset" and summary["all_complete"].all()
    again = page.generation_table(plan, run_generation(plan, workers=1, progress=False))
    assert again["status"].tolist() == ["reused"] * 4 and again["frames_written"].sum() == 0


def test_readback_detects_a_changed_frame(tum_like, tmp_path):
    plan = plan_generation(tum_like, ["snow"], [3], output_root=tmp_path / "v")
    run_generation(plan, progress=False)
    out = plan.specs[0].out_dir
    frame = out / json.loads((out / "manifest.json").read_text())["output_frames"][1]
    other = out / json.loads((out / "manifest.json").read_text())["output_frames"][2]
    frame.write_bytes(other.read_bytes())
    check = page.readback_check(plan, [1, 2])
    assert page.readback_failures(check)["frame"].tolist() == [1]
    check = check.set_index("frame")
    assert not check.loc[1, "hash_matches_manifest"] and not check.loc[1, "recomputed_alone_identical"]
    assert check.loc[2, "hash_matches_manifest"] and check.loc[2, "recomputed_alone_identical"]


def test_readback_pages_one_figure_per_branch(tum_like, tmp_path):
    plan = plan_generation(tum_like, ["contrast", "geometry_aware/low_light"], [1, 3], output_root=tmp_path / "v")
    run_generation(plan, progress=False)
    pages = page.readback_pages(plan, 0)
    assert [p["figure_id"] for p in pages] == ["fig-generated-tum-like-image-space",
                                               "fig-generated-tum-like-geometry-aware"]
    assert all(not p["missing"] for p in pages) and all(p["inputs"] for p in pages)


def test_unknown_sequence_names_the_folder(tmp_path):
    with pytest.raises(FileNotFoundError, match="no_such_sequence"):
        plan_generation("no_such_sequence", None, [1], sequences=tmp_path)


def test_readback_verdicts_are_cached_and_a_changed_frame_is_recomputed(tum_like, tmp_path, monkeypatch):
    plan = plan_generation(tum_like, ["snow", "brightness"], [3], output_root=tmp_path / "v")
    run_generation(plan, progress=False)
    first = page.readback_check(plan, [0, 2], cache_root=tmp_path / "cache")
    assert first["recomputed_alone_identical"].all() and len(list((tmp_path / "cache").glob("*.json"))) == 4
    calls = []
    real = page.corrupt_single_frame
    monkeypatch.setattr(page, "corrupt_single_frame", lambda *a, **k: calls.append(a) or real(*a, **k))
    again = page.readback_check(plan, [0, 2], cache_root=tmp_path / "cache")
    assert calls == [] and again.equals(first)  # every verdict read back, the hashes checked again
    out = plan.specs[0].out_dir
    frames = json.loads((out / "manifest.json").read_text())["output_frames"]
    (out / frames[2]).write_bytes((out / frames[0]).read_bytes())
    changed = page.readback_check(plan, [0, 2], cache_root=tmp_path / "cache").set_index(["family", "frame"])
    assert len(calls) == 1  # only the changed frame is recomputed
    assert not changed.loc[("snow", 2), "hash_matches_manifest"]
    assert not changed.loc[("snow", 2), "recomputed_alone_identical"]
    assert changed.drop(index=("snow", 2))["recomputed_alone_identical"].all()


def test_readback_recomputes_when_a_depth_map_changes(tum_like, tmp_path):
    plan = plan_generation(tum_like, ["geometry_aware/fog"], [3], output_root=tmp_path / "v")
    run_generation(plan, progress=False)
    assert page.readback_check(plan, [1], cache_root=tmp_path / "cache")["recomputed_alone_identical"].all()
    depth = plan.sequence.depth_paths
    depth[1].write_bytes(depth[3].read_bytes())  # the frame on disk was made from the old depth map
    again = page.readback_check(plan, [1], cache_root=tmp_path / "cache")
    assert again["hash_matches_manifest"].all() and not again["recomputed_alone_identical"].any()
