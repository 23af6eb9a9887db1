"""Compound corruptions: naming, archive mapping, order of application and depth needs, on a real TUM frame."""
from __future__ import annotations

import cv2
import numpy as np
import pytest

from runners.corruptions.compound import (
    ARCHIVE_NAMES,
    SEED_STRIDE,
    CompoundFamily,
    apply_compound,
    compose,
    from_archive_name,
    parse_compound,
)
from runners.corruptions.depth import DatasetDepth, MissingDepthError
from runners.corruptions.geometry_aware import apply_geometry
from runners.corruptions.imagecorruptions_compat import corrupt
from runners.corruptions.registry import PAPER_COMPOUND, Family
from runners.sequence_io import load_sequence


@pytest.fixture(scope="module")
def frame(shared):
    """Quarter-size TUM frame 30 with its depth and scaled intrinsics."""
    sequence = load_sequence(shared / "sequences" / "tum_fr1_xyz_head90")
    rgb = cv2.resize(sequence.read_frame(30, "rgb"), (160, 120), interpolation=cv2.INTER_AREA)
    depth = cv2.resize(DatasetDepth().depth(sequence, 30), (160, 120), interpolation=cv2.INTER_NEAREST)
    k = sequence.intrinsics
    return rgb, depth, (k.fx / 4, k.fy / 4, k.cx / 4, k.cy / 4)


def test_config_strings_match_the_registry_and_the_archive():
    assert [f.value for f in CompoundFamily] == list(PAPER_COMPOUND)
    for family, archive in ARCHIVE_NAMES.items():
        assert archive == "mix_" + family.value.replace("+", "_")
        assert from_archive_name(archive) is family
        assert from_archive_name(f"{archive}_00_3") is family
    with pytest.raises(ValueError, match="mix_snow_contrast"):
        from_archive_name("mix_snow_contrast")


@pytest.mark.parametrize("name", [f.value for f in CompoundFamily])
def test_second_stage_is_applied_to_the_output_of_the_first(frame, name):
    rgb, depth, camera = frame
    first, second = name.split("+")
    seed = 17
    if first in ("fog", "rain"):
        middle = apply_geometry(first, rgb, 3, depth, seed, frame_index=2, intrinsics=camera)
    else:
        middle = corrupt(rgb, first, 3, seed)
    expected = corrupt(middle, second, 3, seed + SEED_STRIDE)
    out = apply_compound(name, rgb, 3, depth, seed, frame_index=2, intrinsics=camera)
    assert out.dtype == np.uint8 and out.shape == rgb.shape
    assert np.array_equal(out, expected)
    assert np.array_equal(out, apply_compound(ARCHIVE_NAMES[CompoundFamily(name)], rgb, 3, depth, seed,
                                              frame_index=2, intrinsics=camera))


def test_compound_is_harsher_than_its_first_stage(frame):
    rgb, depth, camera = frame
    for severity in (1, 5):
        fog = apply_geometry("fog", rgb, severity, depth, 0, intrinsics=camera)
        both = apply_compound("fog+contrast", rgb, severity, depth, 0, intrinsics=camera)
        assert both.astype(float).std() < fog.astype(float).std()


def test_fog_in_a_compound_is_the_depth_based_fog(frame):
    rgb, depth, _ = frame
    assert parse_compound("fog+contrast").first.geometry_aware
    assert parse_compound("fog+contrast").needs_depth and not parse_compound("brightness+contrast").needs_depth
    with pytest.raises(MissingDepthError, match="frame 4"):
        apply_compound("fog+contrast", rgb, 2, None, 0, frame_index=4)
    assert apply_compound("brightness+contrast", rgb, 2, None, 0).shape == rgb.shape
    library_fog = compose(Family.FOG, Family.CONTRAST)  # a registry.Family member selects the image-space one
    assert not library_fog.first.geometry_aware and not library_fog.needs_depth


def test_any_two_families_compose_in_order(frame):
    rgb, depth, camera = frame
    rain_then_noise = compose("rain", "gaussian_noise")
    noise_then_rain = compose("gaussian_noise", "rain")
    assert rain_then_noise.name == "rain+gaussian_noise"
    a = rain_then_noise(rgb, 2, depth, 5, intrinsics=camera)
    b = noise_then_rain(rgb, 2, depth, 5, intrinsics=camera)
    assert a.shape == b.shape == rgb.shape and not np.array_equal(a, b)
    geometric = compose("low_light", "near_focus")(rgb, 4, depth, 5, intrinsics=camera)
    assert geometric.astype(float).mean() < rgb.astype(float).mean()
    gray = compose("brightness", "contrast")(rgb[..., 0], 1, None, 0)
    assert gray.shape == rgb.shape


def test_malformed_names_are_refused():
    for bad in ("fog", "fog+", "fog+contrast+rain"):
        with pytest.raises(ValueError, match="first\\+second"):
            parse_compound(bad)


def test_world_fixed_rain_in_a_compound_follows_the_camera_pose(frame):
    rgb, depth, camera = frame
    state: dict = {}
    pose = np.eye(4)
    for index, forward in enumerate((0.0, 0.3)):
        pose[2, 3] = forward
        out = apply_compound("rain+contrast", rgb, 3, depth, 5, frame_index=index, temporal_state=state,
                             intrinsics=camera, camera_pose=pose.copy())
        assert out.shape == rgb.shape and out.dtype == np.uint8
    assert np.allclose(state["rain"]["pose"], pose)  # the rain stage got the pose and keeps world-fixed drops
    with pytest.raises(ValueError, match="needs camera_pose"):
        apply_compound("rain+contrast", rgb, 3, depth, 5, frame_index=2, temporal_state=state, intrinsics=camera)


@pytest.mark.parametrize("severity", [1, 5])
def test_fast_image_space_stages_agree_with_the_library(frame, severity):
    rgb, _, _ = frame
    gray_stacked = np.stack([cv2.cvtColor(rgb, cv2.COLOR_RGB2GRAY)] * 3, axis=-1)
    for image in (rgb, gray_stacked):
        fast = apply_compound("brightness+contrast", image, severity, None, 3, backend="fast")
        library = apply_compound("brightness+contrast", image, severity, None, 3, backend="library")
        within_one = np.mean(np.abs(fast.astype(int) - library.astype(int)) <= 1)
        print(f"brightness+contrast s{severity} {image.shape}: {within_one:.5f} of values within +-1 of the library")
        assert fast.shape == library.shape and within_one >= 0.999
