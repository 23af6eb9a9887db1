"""Image-space corruptions: fast paths vs library, the paper's samples, seeds, temporal modes, registry."""
from __future__ import annotations

import numpy as np
import pytest

from runners.corruptions.fast_paths import FAST_PATHS
from runners.corruptions.image_space import apply_image_space, image_space_seed
from runners.corruptions.registry import PAPER_IMAGE_SPACE, STOCHASTIC, Family, frame_seed
from runners.sequence_io import read_image
from runners.vocabulary import Branch, Condition, TemporalMode, archive_run_name, branch_of, paper_conditions

DETERMINISTIC_SAMPLES = ("brightness", "contrast", "defocus_blur", "jpeg_compression", "pixelate", "zoom_blur")


@pytest.fixture(scope="module")
def kitti_crop(shared):
    from runners.sequence_io import load_sequence

    return load_sequence(shared / "sequences" / "kitti_07_head160").read_frame(5)[100:260, 300:700]


SAME_DRAW = sorted(f for f, kind in FAST_PATHS.items() if kind == "same_draws")
DISTRIBUTIONAL = sorted(f for f, kind in FAST_PATHS.items() if kind == "distributional")


@pytest.mark.parametrize("family", SAME_DRAW)
def test_fast_path_agrees_with_library(kitti_crop, family):
    image = kitti_crop[:96, :200] if family == "glass_blur" else kitti_crop
    for severity in (1, 3, 5):
        library = apply_image_space(image, family, severity, 21, backend="library").astype(int)
        fast = apply_image_space(image, family, severity, 21, backend="fast").astype(int)
        diff = np.abs(library - fast)
        within_one = float(np.mean(diff <= 1))
        print(f"{family} s{severity}: identical {np.mean(diff == 0):.6f}, within +-1 {within_one:.6f}, "
              f"max |diff| {diff.max()}")
        assert within_one >= 0.999


def _residuals(image, family, severity, seeds, backend):
    return np.concatenate([(apply_image_space(image, family, severity, k, backend=backend).astype(np.int16)
                            - image[..., None]).ravel() for k in seeds])


def _ks_statistic(a, b):
    """Two-sample Kolmogorov-Smirnov statistic of integer samples (exact for discrete data)."""
    low = min(a.min(), b.min())
    size = int(max(a.max(), b.max()) - low + 1)
    cdf_a = np.cumsum(np.bincount(a - low, minlength=size)) / a.size
    cdf_b = np.cumsum(np.bincount(b - low, minlength=size)) / b.size
    return float(np.abs(cdf_a - cdf_b).max())


@pytest.mark.parametrize("family", DISTRIBUTIONAL)
def test_distributional_fast_paths_match_library(kitti_crop, family):
    # These fast paths draw from PCG64, not the library's global RNG: same law, different draws. Compare the
    # perturbation (output - clean, every pixel and channel) of the library over seeds 0.. with the fast path
    # over disjoint seeds; the library against itself on other seeds shows the sampling spread.
    n_seeds = 16 if family == "snow" else 3  # snow: one streak angle and a correlated flake layer per frame
    levels = np.repeat(kitti_crop[..., None], 3, axis=2).ravel()
    level_bins = np.digitize(np.tile(levels, n_seeds), np.quantile(levels, [0.25, 0.5, 0.75]))
    for severity in (1, 3, 5):
        library = _residuals(kitti_crop, family, severity, range(n_seeds), "library")
        reference = _residuals(kitti_crop, family, severity, range(100, 100 + n_seeds), "library")
        fast = _residuals(kitti_crop, family, severity, range(1000, 1000 + n_seeds), "fast")
        assert not np.array_equal(library, fast)
        ks_fast, ks_ref = _ks_statistic(library, fast), _ks_statistic(library, reference)
        print(f"{family} s{severity}: perturbation mean library {library.mean():.3f} / fast {fast.mean():.3f} "
              f"(library other seeds {reference.mean():.3f}), std {library.std():.3f} / {fast.std():.3f} "
              f"({reference.std():.3f}), KS library-fast {ks_fast:.4f} (library-library {ks_ref:.4f})")
        assert ks_fast <= (0.01 if family == "snow" else 0.005)
        assert abs(fast.mean() - library.mean()) <= 0.5
        assert fast.std() == pytest.approx(library.std(), rel=0.02)
        for quartile in range(4):  # signal-dependent laws (shot noise, clipping): per input-level quartile
            in_bin = level_bins == quartile
            lib_std, fast_std = library[in_bin].std(), fast[in_bin].std()
            assert fast_std == pytest.approx(lib_std, rel=0.04, abs=0.3), f"input quartile {quartile}"


def test_fast_lut_falls_back_for_colour(kitti_crop):
    rng = np.random.default_rng(0)
    colour = rng.integers(0, 256, kitti_crop.shape + (3,), dtype=np.uint8)
    assert np.array_equal(apply_image_space(colour, "brightness", 3, 0, backend="fast"),
                          apply_image_space(colour, "brightness", 3, 0, backend="library"))


@pytest.mark.parametrize("family", DETERMINISTIC_SAMPLES)
@pytest.mark.parametrize("severity", [1, 5])
def test_deterministic_families_reproduce_paper_samples_exactly(shared, family, severity):
    samples = shared / "corruption_samples"
    clean = read_image(samples / "KITTI_CLEAN" / "00" / "00_clean_00_000000.png", "gray")
    folder = samples / "KITTI_CORRUPTED_2D" / f"00_{family}_s{severity}"
    published = read_image(folder / f"00_{family}_s{severity}_00_000000.png", "rgb")
    library = apply_image_space(clean, family, severity, seed=0, backend="library")
    mismatched = int(np.count_nonzero(library != published))
    print(f"{family} s{severity} [library]: {mismatched} of {published.size} values differ")
    assert mismatched == 0
    # The fast path (float32 warps for zoom_blur) may flip a uint8 truncation by one level on a few values.
    fast = apply_image_space(clean, family, severity, seed=0, backend="fast").astype(int)
    diff = np.abs(fast - published)
    print(f"{family} s{severity} [fast]: {int(np.count_nonzero(diff))} differ, max |diff| {diff.max()}")
    assert diff.max() <= 1 and np.mean(diff == 0) >= 0.999


@pytest.mark.parametrize("family,tolerance", [("gaussian_noise", 0.02), ("shot_noise", 0.02),
                                              ("impulse_noise", 0.02), ("snow", 0.05),
                                              ("elastic_transform", 0.12)])
def test_stochastic_families_match_paper_samples_in_distribution(shared, family, tolerance):
    # The authors' seeds are unknown (not 0..200000 for gaussian_noise): compare the mean absolute change.
    samples = shared / "corruption_samples"
    clean = read_image(samples / "KITTI_CLEAN" / "00" / "00_clean_00_000000.png", "gray")
    for severity in (1, 5):
        published = read_image(samples / "KITTI_CORRUPTED_2D" / f"00_{family}_s{severity}" /
                               f"00_{family}_s{severity}_00_000000.png", "rgb")
        ours = apply_image_space(clean, family, severity, seed=3)
        change_published = np.abs(published.astype(float) - clean[..., None]).mean()
        change_ours = np.abs(ours.astype(float) - clean[..., None]).mean()
        print(f"{family} s{severity}: mean |change| published {change_published:.3f}, ours {change_ours:.3f}")
        assert change_ours == pytest.approx(change_published, rel=tolerance)
        assert not np.array_equal(ours, published)


def test_frame_seed_is_stable_and_coherent_option_drops_frame():
    a = frame_seed("kitti_07", "fog", 3, 10)
    assert a == frame_seed("kitti_07", Family.FOG, 3, 10) and 0 <= a < 2**32
    assert a != frame_seed("kitti_07", "fog", 3, 11) != frame_seed("kitti_07", "fog", 4, 10)
    assert a != frame_seed("kitti_07", "fog", 3, 10, repeat=1)
    assert frame_seed("kitti_07", "fog", 3, 1, coherent=True) == frame_seed("kitti_07", "fog", 3, 99, coherent=True)
    assert image_space_seed("s", "snow", 2, 4, temporal="fixed") == image_space_seed("s", "snow", 2, 7, temporal="fixed")


def test_fixed_temporal_mode_freezes_the_noise_field(kitti_crop):
    frame_a, frame_b = kitti_crop, np.roll(kitti_crop, 17, axis=1)
    seeds = [image_space_seed("seq", "gaussian_noise", 2, i, temporal=TemporalMode.FIXED) for i in (0, 1)]
    noise = [apply_image_space(f, "gaussian_noise", 2, s).astype(float)[..., 0] - f for f, s in zip((frame_a, frame_b), seeds)]
    inside = (frame_a > 60) & (frame_a < 190) & (frame_b > 60) & (frame_b < 190)  # away from clipping
    assert np.mean(np.abs(noise[0] - noise[1])[inside] <= 1.0) > 0.98  # the rest: clipped at 0 or 255
    per_frame = [image_space_seed("seq", "gaussian_noise", 2, i) for i in (0, 1)]
    redrawn = [apply_image_space(f, "gaussian_noise", 2, s).astype(float)[..., 0] - f for f, s in zip((frame_a, frame_b), per_frame)]
    assert np.abs(redrawn[0] - redrawn[1])[inside].mean() > 10.0


def test_gray_output_option(kitti_crop):
    gray = apply_image_space(kitti_crop, "contrast", 2, 0, output="gray")
    assert gray.shape == kitti_crop.shape and gray.dtype == np.uint8


def test_registry_names_and_conditions():
    conditions = paper_conditions()
    assert len(conditions) == 115 and len(PAPER_IMAGE_SPACE) == 13
    assert sum(c.branch is Branch.IMAGE_SPACE for c in conditions) == 65
    assert branch_of("zoom_blur") is Branch.IMAGE_SPACE and branch_of("rain") is Branch.GEOMETRY_AWARE
    assert branch_of("rain+contrast") is Branch.COMPOUND
    with pytest.raises(ValueError, match="ambiguous"):
        branch_of("fog")
    assert branch_of("fog", "geometry_aware") is Branch.GEOMETRY_AWARE
    assert archive_run_name(Condition(Branch.IMAGE_SPACE, "snow", 5)) == "00_snow_s5"
    assert archive_run_name(Condition(Branch.GEOMETRY_AWARE, "fog", 1)) == "fog_00_1"
    assert archive_run_name(Condition(Branch.COMPOUND, "fog+contrast", 5)) == "mix_fog_contrast_00_5"
    assert Family.GLASS_BLUR in STOCHASTIC and Family.ZOOM_BLUR not in STOCHASTIC


def test_level_sampler_reproduces_per_level_laws():
    from runners.corruptions import fast_stochastic
    from runners.corruptions.level_sampler import LevelSampler

    rng = np.random.default_rng(0)
    probabilities = rng.random((256, 256)) ** 8  # uneven laws with many tiny probabilities
    probabilities[:, ::3] = 0.0                 # and impossible outcomes
    probabilities /= probabilities.sum(axis=1, keepdims=True)
    sampler = LevelSampler.from_probabilities(probabilities)
    assert (sampler.guide == 256).mean() > 0.01  # many buckets straddle a CDF step: the binary search is exercised
    levels = np.repeat(np.array([0, 77, 255], dtype=np.uint8), 400_000).reshape(-1, 1000)
    draws = sampler.sample(levels, fast_stochastic.rng_for(5))[..., 0]  # one channel: 400 000 values a level
    for level in (0, 77, 255):
        counts = np.bincount(draws[levels == level], minlength=256) / 400_000
        worst = np.abs(counts - probabilities[level]).max()
        print(f"level {level}: max |empirical - law| {worst:.5f}, impossible drawn {counts[::3].sum()}")
        assert counts[::3].sum() == 0 and worst < 0.003


@pytest.mark.parametrize("guide_bits", [12, 14])
def test_level_sampler_guide_lookup_is_the_plain_inverse_cdf(guide_bits):
    # The guide look-up (cv2.remap at packed int16 pairs) must give, value for value, the outcome of the plain
    # inverse CDF: the number of the level's 2**-32-rounded CDF steps at or below the draw.
    from runners.corruptions import fast_stochastic
    from runners.corruptions.level_sampler import LevelSampler

    probabilities = np.random.default_rng(1).random((256, 256)) ** 6
    probabilities /= probabilities.sum(axis=1, keepdims=True)
    sampler = LevelSampler.from_probabilities(probabilities, guide_bits=guide_bits)
    steps = (sampler.keys.reshape(256, 256) - (np.arange(256, dtype=np.uint64)[:, None] << np.uint64(32)))
    image_rng = np.random.default_rng(2)
    for image in (image_rng.integers(0, 256, (37, 53), dtype=np.uint8),
                  image_rng.integers(0, 256, (37, 53, 3), dtype=np.uint8)):
        out = sampler.sample(image, fast_stochastic.rng_for(9))
        assert out.shape == (37, 53, 3) and out.dtype == np.uint8
        rng = fast_stochastic.rng_for(9)
        draws = rng.bit_generator.random_raw((out.size + 1) // 2).view(np.uint32)[:out.size].astype(np.uint64)
        levels = np.broadcast_to(image[..., None] if image.ndim == 2 else image, out.shape).ravel()
        expected = [np.searchsorted(steps[v], u, side="right") for v, u in zip(levels, draws)]
        assert np.array_equal(out.ravel(), np.asarray(expected))
