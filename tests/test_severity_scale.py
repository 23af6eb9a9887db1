"""Fog severity relative to the scene's depth, beside the paper's absolute beta; the manifest records both."""
from __future__ import annotations

import json
import math

import numpy as np
import pytest
from synthetic_sequence import write_synthetic_sequence

from runners.corruptions.generate import generate_variant
from runners.corruptions.severity_scale import FOG_MEDIAN_TRANSMITTANCE, scene_relative_fog
from runners.sequence_io import SequenceLayout, load_sequence


@pytest.fixture
def indoor(tmp_path):
    """A TUM-layout sequence with depth maps of 1-5 m (an indoor scene)."""
    return load_sequence(write_synthetic_sequence(tmp_path / "room", SequenceLayout.TUM, n_frames=4, with_depth=True,
                                                  rgb=True))


def _manifest(folder):
    return json.loads((folder / "manifest.json").read_text())


def _median_depth(sequence):
    depth = np.concatenate([d[np.isfinite(d) & (d > 0)] for d in (sequence.read_depth(i) for i in range(len(sequence)))])
    return float(np.median(depth))


def test_each_severity_gives_its_documented_median_transmittance():
    for severity, target in FOG_MEDIAN_TRANSMITTANCE.items():
        fog = scene_relative_fog(severity, 2.0)
        assert math.exp(-fog.beta_per_m * 2.0) == pytest.approx(target, rel=1e-5)
    assert [FOG_MEDIAN_TRANSMITTANCE[s] for s in range(1, 6)] == sorted(FOG_MEDIAN_TRANSMITTANCE.values(), reverse=True)


def test_scene_relative_fog_is_set_from_the_sequences_depth_and_recorded(indoor, tmp_path):
    relative = generate_variant(indoor, "fog", 1, tmp_path / "relative", branch="geometry_aware", progress=False,
                                severity_scale="scene_relative")
    absolute = generate_variant(indoor, "fog", 1, tmp_path / "absolute", branch="geometry_aware", progress=False)
    rel, abs_ = _manifest(relative.out_dir), _manifest(absolute.out_dir)
    median = _median_depth(indoor)
    assert rel["severity_scale"] == "scene_relative" and rel["scene_median_depth_m"] == pytest.approx(median)
    beta = rel["physical_parameters"]["beta_per_m"]
    assert math.exp(-beta * median) == pytest.approx(FOG_MEDIAN_TRANSMITTANCE[1], rel=1e-4)
    assert abs_["severity_scale"] == "absolute" and abs_["physical_parameters"]["beta_per_m"] == 0.02
    assert abs_["physical_parameters"]["airlight"] == rel["physical_parameters"]["airlight"] == 0.80
    assert rel["parameters"] != abs_["parameters"]  # different variants, never mixed in one folder
    clean = indoor.read_frame(1, "rgb").astype(float)
    changed = [np.abs(load_sequence(r.out_dir).read_frame(1, "rgb").astype(float) - clean).mean()
               for r in (relative, absolute)]
    assert changed[0] > 2 * changed[1]  # indoors the absolute severity-1 fog is nearly invisible


def test_every_depth_aware_variant_records_its_physical_parameters(indoor, tmp_path):
    rain = _manifest(generate_variant(indoor, "rain", 2, tmp_path / "rain", progress=False).out_dir)
    assert rain["physical_parameters"]["family"] == "rain" and rain["physical_parameters"]["drops_per_m3"] > 0
    compound = _manifest(generate_variant(indoor, "fog+contrast", 3, tmp_path / "fc", progress=False,
                                          severity_scale="scene_relative").out_dir)
    assert compound["physical_parameters"]["family"] == "fog" and compound["severity_scale"] == "scene_relative"
    image = _manifest(generate_variant(indoor, "contrast", 2, tmp_path / "contrast", progress=False).out_dir)
    assert image["physical_parameters"] is None and image["severity_scale"] is None
