"""A variant folder made with other parameters is stale: a typed error (not a message match) the live study
answers by regenerating the folder; any other generation error still stops it."""
from __future__ import annotations

import json

import pytest
from synthetic_sequence import write_synthetic_sequence

from runners.corruptions.generate import GenerationError, StaleVariantError, generate_variant
from runners.live_study import _generate
from runners.sequence_io import load_sequence


def test_stale_variant_is_typed_and_the_live_study_regenerates_it(tmp_path):
    base = write_synthetic_sequence(tmp_path / "base", "kitti", n_frames=4, width=96, height=64)
    out = tmp_path / "variant"
    generate_variant(load_sequence(base), "gaussian_noise", 3, out, sequence_id="base", progress=False)
    manifest = json.loads((out / "manifest.json").read_text())
    manifest["parameters"]["code_version"] = "an older corruption code"
    (out / "manifest.json").write_text(json.dumps(manifest))
    with pytest.raises(StaleVariantError, match="different variant") as caught:
        generate_variant(load_sequence(base), "gaussian_noise", 3, out, sequence_id="base", progress=False)
    assert isinstance(caught.value, GenerationError)
    folder, status = _generate(str(base), "gaussian_noise", "image_space", 3, str(out), "per_frame", 0, "base",
                               str(tmp_path / "depth"))
    assert folder == str(out) and status.startswith("regenerated")
    assert json.loads((out / "manifest.json").read_text())["parameters"] != manifest["parameters"]


def test_other_generation_errors_are_not_taken_for_stale(tmp_path):
    base = write_synthetic_sequence(tmp_path / "base", "kitti", n_frames=4, width=96, height=64)
    other = write_synthetic_sequence(tmp_path / "other", "kitti", n_frames=4, width=96, height=64, seed=5)
    out = tmp_path / "variant"
    generate_variant(load_sequence(base), "gaussian_noise", 3, out, sequence_id="base", progress=False)
    with pytest.raises(GenerationError) as caught:
        _generate(str(other), "gaussian_noise", "image_space", 3, str(out), "per_frame", 0, "base",
                  str(tmp_path / "depth"))
    assert not isinstance(caught.value, StaleVariantError)
