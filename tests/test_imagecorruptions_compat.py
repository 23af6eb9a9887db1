"""imagecorruptions 1.1.2 works on this stack through the compatibility layer: all 19 families, seeded."""
from __future__ import annotations

import sys
import time

import numpy as np
import pytest

from runners.corruptions.image_space import apply_image_space
from runners.corruptions.imagecorruptions_compat import (
    LIBRARY_FAMILIES,
    corrupt,
    library_versions,
    load_imagecorruptions,
)
from runners.corruptions.registry import STOCHASTIC, Family

pytestmark = pytest.mark.slow  # real trackers, the whole archive or process kills: outside the fast loop

KITTI_SHAPE = (370, 1226)


@pytest.fixture(scope="module")
def kitti_frame(shared):
    from runners.sequence_io import load_sequence

    frame = load_sequence(shared / "sequences" / "kitti_07_head160").read_frame(0)
    assert frame.shape == KITTI_SHAPE
    return frame


def test_import_needs_no_site_packages_edit():
    package = load_imagecorruptions()
    assert sorted(package.get_corruption_names("all")) == sorted(LIBRARY_FAMILIES)
    assert {f.value for f in Family} == set(LIBRARY_FAMILIES)
    shim = sys.modules["pkg_resources"]
    frost_file = shim.resource_filename("imagecorruptions.corruptions", "./frost/frost1.png")
    assert frost_file.endswith("imagecorruptions/frost/frost1.png")
    assert "imagecorruptions" in library_versions()


def test_the_shim_survives_a_sys_path_change_once_loaded(monkeypatch, tmp_path):
    """pytest's syspath_prepend (and setuptools-era code) call fixup_namespace_packages on a loaded pkg_resources."""
    load_imagecorruptions()
    monkeypatch.syspath_prepend(str(tmp_path))
    assert sys.path[0] == str(tmp_path)


@pytest.mark.parametrize("severity", [1, 5])
@pytest.mark.parametrize("family", LIBRARY_FAMILIES)
def test_every_family_on_kitti_sized_frame(kitti_frame, family, severity):
    started = time.perf_counter()
    if family == "glass_blur" and severity == 5:
        # ~8 s per full frame in the library: severity 5 runs the fast path (bit-identical to the library on
        # crops, see test_image_space.py); severity 1 runs the library on the full frame.
        first = apply_image_space(kitti_frame, family, severity, 11, backend="fast")
    else:
        first = corrupt(kitti_frame, family, severity, seed=11)
    elapsed = time.perf_counter() - started
    print(f"{family} s{severity}: {elapsed:.2f} s per full frame")
    assert first.shape == KITTI_SHAPE + (3,) and first.dtype == np.uint8
    if not (family == "saturate" and severity < 4):  # saturate 1-3 only scales saturation: gray stays gray
        assert not np.array_equal(first, np.stack([kitti_frame] * 3, axis=-1)), f"{family}: frame unchanged"
    if Family(family) not in STOCHASTIC:
        return
    # Seeding: glass_blur's library path costs ~8 s per full frame, so its repeat check runs on a crop.
    image = kitti_frame[:96, :160] if family == "glass_blur" else kitti_frame
    reference = first if family != "glass_blur" else corrupt(image, family, severity, seed=11)
    again = corrupt(image, family, severity, seed=11)
    other = corrupt(image, family, severity, seed=12)
    assert np.array_equal(reference, again), f"{family}: same seed must reproduce"
    assert not np.array_equal(reference, other), f"{family}: different seeds must differ"


def test_impulse_noise_follows_the_seed(kitti_frame):
    # skimage.util.random_noise ignores np.random.seed by itself; the layer derives its rng from the seed.
    a, b = corrupt(kitti_frame, "impulse_noise", 3, seed=5), corrupt(kitti_frame, "impulse_noise", 3, seed=5)
    assert np.array_equal(a, b)
    changed = np.mean(a[..., 0] != kitti_frame)
    assert 0.03 < changed < 0.12  # amount 0.09 of pixels set to salt or pepper


def test_bad_input_is_refused():
    with pytest.raises(ValueError, match="severity"):
        corrupt(np.zeros((64, 64), np.uint8), "fog", 6, seed=0)
    with pytest.raises(ValueError, match="uint8"):
        corrupt(np.zeros((64, 64), np.float32), "fog", 1, seed=0)
    with pytest.raises(ValueError, match="unknown imagecorruptions family"):
        corrupt(np.zeros((64, 64), np.uint8), "haze", 1, seed=0)
