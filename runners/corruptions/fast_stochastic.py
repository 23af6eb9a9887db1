"""Fast stochastic image-space families, identically distributed to imagecorruptions (not the same draws).

These draw from ``np.random.Generator(PCG64(seed))`` instead of NumPy's legacy global RNG, so a frame's
output differs from the library's for the same seed, but its distribution given the input frame is the
library's: per-pixel independent noise with the library's law (gaussian: float32 normals; impulse: the same
salt-and-pepper probabilities; shot noise: each value drawn from the library's exact output law for its input
level, inverse CDF on a 2**-32 grid, :mod:`level_sampler`), the same snow layer construction (only the centre
crop that the library keeps is drawn). Agreement is measured in tests/test_image_space.py.
Each function takes a gray frame (HxW uint8, the paper's gray-stacked channel policy) or an RGB frame
(HxWx3) and returns uint8: HxW when all three output channels are equal, else HxWx3.
"""
from __future__ import annotations

import math
from functools import lru_cache
from typing import Callable, Protocol

import cv2
import numpy as np

from runners.corruptions.imagecorruptions_compat import load_imagecorruptions
from runners.corruptions.level_sampler import LevelSampler


class Draws(Protocol):
    """The draws of gaussian_noise, impulse_noise and snow: an ``np.random.Generator``, or the slowly evolving
    draws of :mod:`runners.corruptions.temporal_evolving` (the same laws)."""

    def standard_normal(self, size: tuple[int, ...], dtype: type = np.float64) -> np.ndarray: ...

    def random(self, size: tuple[int, ...], dtype: type = np.float64) -> np.ndarray: ...

    def uniform(self, low: float, high: float) -> float: ...


def rng_for(seed: int | None) -> np.random.Generator:
    """The generator for one frame: PCG64 from the frame seed (None: a seed drawn from the global RNG)."""
    if seed is None:
        seed = int(np.random.randint(0, 2**31 - 1))
    return np.random.Generator(np.random.PCG64(int(seed)))


def _noise_shape(image: np.ndarray) -> tuple[int, int, int]:
    """Channel-first (3, H, W): noise is drawn per plane so that NumPy's loops run over contiguous rows."""
    return 3, image.shape[0], image.shape[1]


def _levels(image: np.ndarray) -> np.ndarray:
    """Input levels per output value, channel-first (3, H, W); a gray frame is broadcast to three planes."""
    if image.ndim == 2:
        return np.broadcast_to(image, _noise_shape(image))
    return np.stack(cv2.split(np.ascontiguousarray(image)))


def _interleave(planes: np.ndarray) -> np.ndarray:
    """(3, H, W) planes -> HxWx3 RGB."""
    return cv2.merge([np.ascontiguousarray(plane) for plane in planes])


# ------------------------------------------------------------------------------------------ gaussian noise
GAUSSIAN_SCALES = (.08, .12, 0.18, 0.26, 0.38)  # the library's standard deviation c (x in [0, 1])


def gaussian_noise(image: np.ndarray, severity: int, rng: Draws) -> np.ndarray:
    """clip(x + N(0, c)) in level units: float32 normals, independent per pixel and channel, as the library."""
    c = GAUSSIAN_SCALES[severity - 1]
    noisy = rng.standard_normal(_noise_shape(image), dtype=np.float32)
    noisy *= np.float32(255.0 * c)
    noisy += _levels(image)
    np.clip(noisy, 0, 255, out=noisy)
    return _interleave(noisy.astype(np.uint8))  # truncation, as np.uint8 of the library's float output


# -------------------------------------------------------------------------------------------- shot noise
def shot_noise_probabilities(severity: int) -> np.ndarray:
    """(256 levels, 256 outcomes): exact law of the library's uint8(clip(Poisson(v/255 * c) / c, 0, 1) * 255)
    for every input level v."""
    c = [60, 25, 12, 5, 3][severity - 1]
    lam = np.arange(256) / 255. * c  # the library's x * c
    counts = np.arange(c)  # k >= c all give 255
    out_level = np.uint8(np.clip(counts / float(c), 0, 1) * 255)
    probabilities = np.zeros((256, 256))
    pmf = np.empty((256, c))
    pmf[:, 0] = np.exp(-lam)
    for k in range(1, c):  # Poisson pmf by the recurrence p(k) = p(k - 1) * lambda / k
        pmf[:, k] = pmf[:, k - 1] * lam / k
    for k, level in enumerate(out_level):
        probabilities[:, level] += pmf[:, k]
    probabilities[:, 255] += np.clip(1.0 - pmf.sum(axis=1), 0.0, None)  # P(k >= c)
    probabilities[0] = 0.0
    probabilities[0, 0] = 1.0  # lambda 0: always 0
    return probabilities


# ------------------------------------------------------------------------------------------ impulse noise
IMPULSE_AMOUNTS = (.03, .06, .09, 0.17, 0.27)  # the library's s&p amount: each value flipped with this probability


@lru_cache(maxsize=1)
def _float_roundtrip_lut() -> np.ndarray:
    """np.uint8(clip(v / 255., 0, 1) * 255) for every level v (the library's float round trip)."""
    return np.uint8(np.clip(np.arange(256) / 255.0, 0, 1) * 255)


def impulse_noise(image: np.ndarray, severity: int, rng: Draws) -> np.ndarray:
    """Salt and pepper: each value independently salt with p = amount/2, pepper with p = amount/2."""
    amount = IMPULSE_AMOUNTS[severity - 1]
    out = np.empty(_noise_shape(image), dtype=np.uint8)
    if image.ndim == 2:
        out[...] = cv2.LUT(image, _float_roundtrip_lut())  # broadcast over the three planes
    else:
        out[...] = _float_roundtrip_lut()[_levels(image)]
    draws = rng.random(out.shape, dtype=np.float32)
    np.putmask(out, draws < np.float32(amount), 0)           # flipped: pepper ...
    np.putmask(out, draws < np.float32(amount * 0.5), 255)   # ... half of them salt (salt_vs_pepper 0.5)
    return _interleave(out)


# ------------------------------------------------------------------------------- per-frame: sampled laws
# family -> (256 levels, 256 outcomes) exact output law of the library given the input level. Only shot noise
# is sampled this way: the table look-up (~6 ms a 3-channel KITTI frame, one cv2.remap) beats its Poisson
# construction; measured side by side, it does not beat the float32 normals of gaussian noise (~16 ms: its wide
# laws send 5 % of the draws to binary searches) nor impulse noise's two comparisons (~9 ms).
LEVEL_LAWS: dict[str, Callable[[int], np.ndarray]] = {"shot_noise": shot_noise_probabilities}


@lru_cache(maxsize=16)
def level_sampler(family: str, severity: int) -> LevelSampler:
    """The inverse-CDF sampler of a pixel-wise noise family's law (built once per process or before forking)."""
    return LevelSampler.from_probabilities(LEVEL_LAWS[family](severity))


def _sampled_law(family: str) -> Callable[[np.ndarray, int, np.random.Generator], np.ndarray]:
    def sample(image: np.ndarray, severity: int, rng: np.random.Generator) -> np.ndarray:
        return level_sampler(family, severity).sample(image, rng)
    sample.__name__ = sample.__qualname__ = family
    sample.__doc__ = f"Per-frame {family}: every value drawn from the library's exact law for its input level."
    return sample


# ---------------------------------------------------------------------------------------------------- snow
def motion_kernel(radius: int, sigma: float, angle: float, shape: tuple[int, int]) -> np.ndarray:
    """The library's motion blur (a sum of edge-replicating shifts) as one correlation kernel (centre = no shift).

    Here, not in ``fast_paths``, so that both the motion-blur fast path and snow's streaks use it without
    the two modules importing each other."""
    corruptions = load_imagecorruptions().corruptions
    width = radius * 2 + 1
    weights = corruptions.getMotionBlurKernel(width, sigma)
    point = (width * np.sin(np.deg2rad(angle)), width * np.cos(np.deg2rad(angle)))
    hypot = math.hypot(point[0], point[1])
    kernel = np.zeros((2 * width + 1, 2 * width + 1))
    for i in range(width):
        dy = -math.ceil(((i * point[0]) / hypot) - 0.5)
        dx = -math.ceil(((i * point[1]) / hypot) - 0.5)
        if abs(dy) >= shape[0] or abs(dx) >= shape[1]:
            break
        kernel[width - dy, width - dx] += weights[i]  # shifted(y, x) = image(y - dy, x - dx), edges replicated
    return kernel


def _zoom_like_scipy(layer: np.ndarray, zoom_factor: float) -> np.ndarray:
    """scipy ``zoom(order=1)`` of a whole 2-D layer (grid_mode=False) as one affine warp."""
    rows, cols = layer.shape
    out_rows, out_cols = int(round(rows * zoom_factor)), int(round(cols * zoom_factor))
    matrix = np.array([[(cols - 1) / (out_cols - 1), 0.0, 0.0], [0.0, (rows - 1) / (out_rows - 1), 0.0]])
    return cv2.warpAffine(layer, matrix, (out_cols, out_rows), flags=cv2.INTER_LINEAR | cv2.WARP_INVERSE_MAP,
                          borderMode=cv2.BORDER_REPLICATE)


@lru_cache(maxsize=8)
def _snow_composite_table(severity: int, weight: float) -> np.ndarray:
    """uint8 table [v * 511 + s]: the library's composite of gray level v and flake sum s (0..510) / 255."""
    x = np.arange(256, dtype=np.float32) / np.float32(255.)
    lit = weight * x + (1 - weight) * np.maximum(x, x * 1.5 + 0.5)  # float32, as the library (gray = x)
    flakes = np.arange(511) / 255.
    return np.uint8(np.clip(lit[:, None] + flakes[None, :], 0, 1) * 255).ravel()


def snow(image: np.ndarray, severity: int, rng: Draws) -> np.ndarray:
    """The library's snow: only the centre crop it zooms is drawn (the rest of its draw is discarded)."""
    c = [(0.1, 0.3, 3, 0.5, 10, 4, 0.8), (0.2, 0.3, 2, 0.5, 12, 4, 0.7), (0.55, 0.3, 4, 0.9, 12, 8, 0.7),
         (0.55, 0.3, 4.5, 0.85, 12, 8, 0.65), (0.55, 0.3, 2.5, 0.85, 12, 12, 0.55)][severity - 1]
    height, width = image.shape[:2]
    crop = (int(np.ceil(height / float(c[2]))), int(np.ceil(width / float(c[2]))))
    layer = rng.standard_normal(crop, dtype=np.float32)
    layer *= np.float32(c[1])
    layer += np.float32(c[0])
    layer = _zoom_like_scipy(layer, c[2])
    layer[layer < c[3]] = 0
    np.clip(layer, 0, 1, out=layer)
    kernel = motion_kernel(c[4], c[5], rng.uniform(-135, -45), layer.shape).astype(np.float32)
    layer = cv2.filter2D(layer, cv2.CV_32F, kernel, borderType=cv2.BORDER_REPLICATE)
    flakes = np.round(layer * 255)[:height, :width].astype(np.uint16)  # the library rounds the layer to uint8
    np.clip(flakes, 0, 255, out=flakes)
    flakes += flakes[::-1, ::-1]  # layer + rot90(layer, 2)
    if image.ndim == 2:
        index = image.astype(np.uint32) * np.uint32(511)
        index += flakes
        return _snow_composite_table(severity, c[6])[index]
    x = image.astype(np.float32) / np.float32(255.)
    luminance = cv2.cvtColor(x, cv2.COLOR_RGB2GRAY)[..., None]
    lit = c[6] * x + (1 - c[6]) * np.maximum(x, luminance * 1.5 + 0.5)
    return np.uint8(np.clip(lit + flakes[..., None] / np.float32(255.), 0, 1) * 255)


# family -> function(image HxW or HxWx3 uint8, severity, generator) -> uint8 (HxW: equal channels)
DISTRIBUTIONAL_PATHS: dict[str, Callable[[np.ndarray, int, np.random.Generator], np.ndarray]] = {
    "gaussian_noise": gaussian_noise,
    **{family: _sampled_law(family) for family in LEVEL_LAWS},
    "impulse_noise": impulse_noise,
    "snow": snow,
}


def warm_up(family: str, severity: int) -> None:
    """Build the cached tables of a family once (call before forking workers)."""
    if family in LEVEL_LAWS:
        level_sampler(family, severity)
    elif family == "impulse_noise":
        _float_roundtrip_lut()
    elif family == "snow":
        c = [0.8, 0.7, 0.7, 0.65, 0.55][severity - 1]
        _snow_composite_table(severity, c)
        load_imagecorruptions()
