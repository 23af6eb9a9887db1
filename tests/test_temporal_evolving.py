"""The evolving temporal mode: any frame alone and reproducible, slow continuous change, the per-frame law."""
from __future__ import annotations

import hashlib
import subprocess
import sys

import numpy as np
import pytest
from scipy import stats

from runners.corruptions import fast_paths, fast_stochastic
from runners.corruptions import temporal_evolving as evolving
from runners.corruptions.image_space import corrupt_compact, image_space_seed
from runners.corruptions.imagecorruptions_compat import as_three_channel, library_corrupt
from runners.corruptions.registry import (
    EVOLVING_TEMPORAL_BEHAVIOUR,
    FIXED_TEMPORAL_BEHAVIOUR,
    STOCHASTIC,
    Family,
    frame_seed,
)
from runners.vocabulary import TemporalMode

PERIOD = evolving.EVOLVING_PERIOD
MID_PHASE = PERIOD // 2  # theta = pi / 4: both keys weigh equally, the furthest from either key's field
STOCHASTIC_FAMILIES = sorted(f.value for f in STOCHASTIC)
DETERMINISTIC_FAMILIES = sorted(f.value for f in Family if f not in STOCHASTIC)


@pytest.fixture(scope="module")
def kitti_crop(shared):
    from runners.sequence_io import load_sequence

    return load_sequence(shared / "sequences" / "kitti_07_head160").read_frame(5, "gray")[100:196, 300:460]


def _frame(image, family, frame_index, *, severity=3, sequence_id="seq", period=PERIOD):
    return evolving.corrupt_evolving(image, family, severity, sequence_id=sequence_id, frame_index=frame_index,
                                     period=period)


def _per_frame(image, family, frame_index, *, severity=3, sequence_id="seq", backend="fast"):
    seed = image_space_seed(sequence_id, family, severity, frame_index)
    return corrupt_compact(image, family, severity, seed, backend=backend)


def _noise(output, clean):
    """Output minus clean input, channel by channel (HxW outputs broadcast to three channels)."""
    output = output if output.ndim == 3 else output[..., None]
    return (output.astype(np.int16) - clean[..., None]).astype(float)


# --- registry ---------------------------------------------------------------------------------------------------

def test_every_family_has_an_evolving_statement_and_every_stochastic_family_a_path():
    assert TemporalMode("evolving") is TemporalMode.EVOLVING
    assert set(EVOLVING_TEMPORAL_BEHAVIOUR) == set(Family) == set(FIXED_TEMPORAL_BEHAVIOUR)
    assert set(evolving.EVOLVING_PATHS) == STOCHASTIC
    assert all(len(text) > 10 for text in EVOLVING_TEMPORAL_BEHAVIOUR.values())
    assert evolving.EVOLVING_VERSION == 1 and PERIOD == 30


def test_image_space_seed_keeps_per_frame_and_fixed_and_refuses_evolving():
    assert image_space_seed("s", "snow", 2, 4) == frame_seed("s", "snow", 2, 4)
    assert image_space_seed("s", "snow", 2, 4, temporal="fixed") == frame_seed("s", "snow", 2, 0, coherent=True)
    with pytest.raises(ValueError, match="no single seed"):
        image_space_seed("s", "snow", 2, 4, temporal=TemporalMode.EVOLVING)


# --- reproducibility ----------------------------------------------------------------------------------------------

@pytest.mark.parametrize("family", STOCHASTIC_FAMILIES)
def test_any_frame_alone_equals_the_frame_of_a_loop(kitti_crop, family):
    frames = [0, 1, PERIOD - 1, PERIOD, PERIOD + 1, 47]
    in_order = [_frame(kitti_crop, family, t) for t in frames]
    for t, expected in reversed(list(zip(frames, in_order))):
        np.random.seed(t + 99)  # the global RNG plays no part
        alone = _frame(kitti_crop, family, t)
        assert alone.dtype == np.uint8 and alone.shape[:2] == kitti_crop.shape
        assert np.array_equal(alone, expected), f"{family} frame {t}"
    assert np.array_equal(_frame(np.stack([kitti_crop] * 3, axis=-1), family, 47), in_order[-1])  # gray policy
    assert not np.array_equal(in_order[0], in_order[-1])
    assert not np.array_equal(_frame(kitti_crop, family, 47, sequence_id="other"), in_order[-1])


def test_a_frame_is_the_same_in_another_process():
    code = ("import hashlib, numpy as np\n"
            "from runners.corruptions.temporal_evolving import corrupt_evolving\n"
            "image = np.random.default_rng(0).integers(0, 256, (64, 80), dtype=np.uint8)\n"
            "for family in ('shot_noise', 'frost', 'elastic_transform'):\n"
            "    out = corrupt_evolving(image, family, 4, sequence_id='seq', frame_index=47)\n"
            "    print(hashlib.sha256(out.tobytes()).hexdigest())\n")
    hashes = subprocess.run([sys.executable, "-c", code], check=True, capture_output=True, text=True).stdout.split()
    image = np.random.default_rng(0).integers(0, 256, (64, 80), dtype=np.uint8)
    here = [hashlib.sha256(_frame(image, f, 47, severity=4).tobytes()).hexdigest()
            for f in ("shot_noise", "frost", "elastic_transform")]
    assert hashes == here


# --- continuity -------------------------------------------------------------------------------------------------

@pytest.mark.parametrize("family", STOCHASTIC_FAMILIES)
def test_a_key_frame_is_its_key_field_alone(kitti_crop, family):
    # Frame k * period depends on key k only: the same frame for any period (here key 2 at periods 30 and 12).
    assert np.array_equal(_frame(kitti_crop, family, 2 * PERIOD), _frame(kitti_crop, family, 24, period=12))
    assert not np.array_equal(_frame(kitti_crop, family, 2 * PERIOD + 6), _frame(kitti_crop, family, 30, period=12))


def test_gaussian_key_frame_is_the_per_frame_fast_path_on_the_key_seed(kitti_crop):
    key_seed = frame_seed("seq", "gaussian_noise|evolving-key", 3, 2)
    key_field = fast_stochastic.gaussian_noise(kitti_crop, 3, fast_stochastic.rng_for(key_seed))
    assert np.array_equal(_frame(kitti_crop, "gaussian_noise", 2 * PERIOD), key_field)
    assert not np.array_equal(_frame(kitti_crop, "gaussian_noise", 2 * PERIOD), _per_frame(kitti_crop, "gaussian_noise",
                                                                                          2 * PERIOD))


def test_noise_changes_slowly_and_continuously_across_keys():
    flat = np.full((64, 64), 128, dtype=np.uint8)  # mid-gray: no clipping at severity 1
    frames = range(0, 2 * PERIOD + 4)
    noise = {"evolving": [_noise(_frame(flat, "gaussian_noise", t, severity=1), flat) for t in frames],
             "per_frame": [_noise(_per_frame(flat, "gaussian_noise", t, severity=1), flat) for t in frames]}
    step = {mode: np.array([np.abs(b - a).mean() for a, b in zip(n[:-1], n[1:])]) for mode, n in noise.items()}
    print(f"mean |noise change| per frame: evolving {step['evolving'].mean():.3f} (max {step['evolving'].max():.3f}"
          f", at the key {step['evolving'][PERIOD - 1]:.3f}), per-frame {step['per_frame'].mean():.3f}")
    assert 0 < step["evolving"].min() and step["evolving"].max() < 0.1 * step["per_frame"].mean()
    assert step["evolving"][PERIOD - 1] < 2 * np.median(step["evolving"])  # no jump from frame 29 to key 1

    def correlation(a, b):
        return float(np.corrcoef(noise["evolving"][a].ravel(), noise["evolving"][b].ravel())[0, 1])

    lags = (1, 5, 15, PERIOD, 2 * PERIOD)
    correlations = [correlation(3, 3 + lag) for lag in lags]
    print("correlation of frame 3 with lag " + ", ".join(f"{lag}: {c:.3f}" for lag, c in zip(lags, correlations)))
    assert correlations[0] > 0.9 and all(a > b for a, b in zip(correlations[:-1], correlations[1:]))
    assert abs(correlations[-1]) < 0.05  # two periods apart: independent keys
    assert abs(np.corrcoef(noise["per_frame"][3].ravel(), noise["per_frame"][4].ravel())[0, 1]) < 0.05


# --- marginal law -----------------------------------------------------------------------------------------------

@pytest.mark.parametrize("family,backend", [("gaussian_noise", "fast"), ("impulse_noise", "fast"),
                                            ("shot_noise", "fast"), ("speckle_noise", "library")])
def test_mid_phase_frames_have_the_per_frame_law(kitti_crop, family, backend):
    sequences = [f"law{i}" for i in range(4)]
    evolving_noise = np.concatenate([_noise(_frame(kitti_crop, family, MID_PHASE, sequence_id=s), kitti_crop).ravel()
                                     for s in sequences])
    per_frame_noise = np.concatenate([_noise(_per_frame(kitti_crop, family, MID_PHASE, sequence_id=s, backend=backend),
                                             kitti_crop).ravel() for s in sequences])
    result = stats.ks_2samp(evolving_noise, per_frame_noise)
    print(f"{family}: KS evolving vs per-frame ({backend}) statistic {result.statistic:.5f}, p {result.pvalue:.3f}; "
          f"std {evolving_noise.std():.3f} vs {per_frame_noise.std():.3f}")
    assert result.pvalue > 1e-3
    assert evolving_noise.std() == pytest.approx(per_frame_noise.std(), rel=0.02)


@pytest.mark.parametrize("level", [1, 30, 128, 220, 255])
def test_shot_noise_mid_phase_frequencies_match_the_exact_per_level_law(level):
    flat = np.full((64, 64), level, dtype=np.uint8)
    severity = 3
    counts = np.bincount(np.concatenate([_frame(flat, "shot_noise", MID_PHASE + PERIOD * k, severity=severity).ravel()
                                         for k in (0, 2, 4, 6)]), minlength=256)
    law = fast_stochastic.shot_noise_probabilities(severity)[level]
    expected = law * counts.sum()
    assert counts[law == 0].sum() == 0
    frequent, rare = expected >= 5, (expected < 5) & (law > 0)  # the rare outcomes are pooled into one bin
    observed = np.append(counts[frequent], counts[rare].sum()) if rare.any() else counts[frequent]
    expected = np.append(expected[frequent], expected[rare].sum()) if rare.any() else expected[frequent]
    result = stats.chisquare(observed, expected)
    print(f"shot noise s{severity} level {level}: chi2 {result.statistic:.1f} over {observed.size} bins, "
          f"p {result.pvalue:.3f}")
    assert result.pvalue > 1e-3


def test_impulse_salt_and_pepper_fractions_are_binomial():
    flat = np.full((128, 128), 100, dtype=np.uint8)
    severity = 4
    amount = [.03, .06, .09, 0.17, 0.27][severity - 1]
    values = np.concatenate([_frame(flat, "impulse_noise", MID_PHASE + 2 * PERIOD * k, severity=severity).ravel()
                             for k in range(3)])
    tolerance = 4 * np.sqrt(amount / 2 * (1 - amount / 2) / values.size)
    salt, pepper = np.mean(values == 255), np.mean(values == 0)
    print(f"impulse s{severity}: salt {salt:.4f}, pepper {pepper:.4f} (each {amount / 2:.4f} +- {tolerance:.4f})")
    assert abs(salt - amount / 2) < tolerance and abs(pepper - amount / 2) < tolerance
    assert np.all((values == 0) | (values == 255) | (values == 100))


def test_inverse_cdf_sampler_is_the_definition():
    inverse = evolving._shot_noise_inverse_cdf(1)
    rng = np.random.default_rng(0)
    levels = rng.integers(0, 256, 40_000).astype(np.uint8)
    uniforms = np.concatenate([[0.0, 1.0, 1e-300, 1 - 1e-16], rng.random(40_000 - 4)])
    cdf = inverse.cdf.reshape(256, 256)
    by_definition = np.minimum((cdf[levels] <= uniforms[:, None]).sum(axis=1), inverse.last_possible[levels])
    assert np.array_equal(inverse.sample(levels, uniforms), by_definition)


# --- angles, frost ------------------------------------------------------------------------------------------------

def _recorded_angles(monkeypatch, family, frames_and_sequences):
    angles = []
    if family == "motion_blur":
        def record(image, severity, angle):
            angles.append(float(angle))
            return image.astype(float)
        monkeypatch.setattr(fast_paths, "motion_blur_at_angle", record)
    else:
        kernel = fast_stochastic.motion_kernel

        def record(radius, sigma, angle, shape):
            angles.append(float(angle))
            return kernel(radius, sigma, angle, shape)
        monkeypatch.setattr(fast_stochastic, "motion_kernel", record)
    small = np.random.default_rng(1).integers(0, 256, (32, 32), dtype=np.uint8)
    for frame_index, sequence_id in frames_and_sequences:
        _frame(small, family, frame_index, sequence_id=sequence_id)
    return np.array(angles)


@pytest.mark.parametrize("family,low", [("motion_blur", -45.0), ("snow", -135.0)])
def test_blur_and_streak_angles_are_uniform_in_the_library_range_and_drift(monkeypatch, family, low):
    independent = _recorded_angles(monkeypatch, family, [(7 * i, f"angle{i}") for i in range(300)])
    result = stats.kstest(independent, "uniform", args=(low, 90.0))
    print(f"{family}: angle range [{independent.min():.1f}, {independent.max():.1f}], KS vs uniform "
          f"{result.statistic:.4f} (p {result.pvalue:.3f})")
    assert np.all((independent >= low) & (independent <= low + 90)) and result.pvalue > 1e-3
    path = _recorded_angles(monkeypatch, family, [(t, "one") for t in range(3 * PERIOD)])[-3 * PERIOD:]
    steps = np.abs(np.diff(path))
    print(f"{family}: along one sequence max step {steps.max():.2f} deg, spanned {np.ptp(path):.1f} deg")
    assert 0 < steps.min() and steps.max() < 8.0 and np.ptp(path) > 10.0


def test_frost_keeps_its_image_and_slides_its_crop(monkeypatch):
    crops = []
    composite = fast_paths.frost_composite

    def record(image, severity, index, top, left):
        crops.append((index, top, left))
        return composite(image, severity, index, top, left)

    monkeypatch.setattr(fast_paths, "frost_composite", record)
    image = np.random.default_rng(2).integers(0, 256, (64, 96), dtype=np.uint8)
    for t in range(2 * PERIOD):
        _frame(image, "frost", t)
    index, top, left = np.array(crops).T
    assert len(set(index)) == 1  # one frost image for the sequence
    rows, cols = fast_paths.frost_crop_ranges(int(index[0]), *image.shape)
    assert np.all((0 <= top) & (top < rows) & (0 <= left) & (left < cols))
    moves = np.abs(np.diff(top)) / rows + np.abs(np.diff(left)) / cols  # in crop ranges
    print(f"frost: image {index[0]}, crop ranges {rows} x {cols} px, moves per frame mean {moves.mean():.3f}, max "
          f"{moves.max():.3f} ranges (independent draws: 0.667), spanned top {np.ptp(top)} / left {np.ptp(left)} px")
    assert np.mean(moves > 0) > 0.5 and moves.max() < 0.1 and np.ptp(top) > 0.2 * rows  # sliding, not frozen
    crops.clear()
    for i in range(200):  # over sequences: each of the library's five frost images
        _frame(image, "frost", 0, sequence_id=f"frost{i}")
    result = stats.chisquare(np.bincount([c[0] for c in crops], minlength=fast_paths.FROST_IMAGE_COUNT))
    print(f"frost image over 200 sequences: chi2 p {result.pvalue:.3f}")
    assert result.pvalue > 1e-3


# --- library constructions without a fast path ------------------------------------------------------------------

@pytest.mark.parametrize("severity", [1, 4])
def test_fog_and_spatter_given_the_library_draws_are_the_library(kitti_crop, severity):
    np.random.seed(11)
    fog = np.uint8(evolving.fog_from_plasma(kitti_crop, severity, np.random.uniform))
    assert np.array_equal(np.stack([fog] * 3, axis=-1), library_corrupt(kitti_crop, "fog", severity, 11))
    loc, scale = evolving.SPATTER_PARAMETERS[severity - 1][:2]
    np.random.seed(11)
    liquid = np.random.normal(size=kitti_crop.shape, loc=loc, scale=scale)
    spatter = np.uint8(evolving.spatter_from_liquid(as_three_channel(kitti_crop), severity, liquid))
    assert np.array_equal(spatter, library_corrupt(kitti_crop, "spatter", severity, 11))


# --- deterministic families, errors -----------------------------------------------------------------------------

@pytest.mark.parametrize("family", DETERMINISTIC_FAMILIES)
def test_deterministic_families_equal_per_frame(kitti_crop, family):
    for t in (0, 47):
        assert np.array_equal(_frame(kitti_crop, family, t), _per_frame(kitti_crop, family, t))


def test_invalid_arguments_raise_clear_errors(kitti_crop):
    with pytest.raises(ValueError, match="not an image-space family"):
        _frame(kitti_crop, "rain", 0)
    with pytest.raises(ValueError, match="frame_index"):
        _frame(kitti_crop, "snow", -1)
    with pytest.raises(ValueError, match="period"):
        _frame(kitti_crop, "brightness", 3, period=0)
    with pytest.raises(ValueError, match="severity"):
        _frame(kitti_crop, "snow", 3, severity=6)
    with pytest.raises(ValueError, match="uint8"):
        _frame(kitti_crop.astype(float), "snow", 3)
