"""Faster re-implementations of slow imagecorruptions families that consume the same global-RNG draws.

Each fast path takes the 3-channel uint8 image (already seeded global RNG, as the library would see it)
and returns the library's float output before ``np.uint8`` truncation. Speed comes from (a) computing once on
one channel when the frame is a gray frame stacked to 3 channels (the paper's channel policy), (b) exact
look-up tables for pixel-wise families, and (c) for ``glass_blur`` replacing the per-pixel NumPy swaps by an
index map built in a plain Python loop. Agreement with the library is measured in tests/test_image_space.py.
"""
from __future__ import annotations

import math
from functools import lru_cache
from typing import Callable

import numpy as np
from scipy.ndimage import map_coordinates
from skimage.filters import gaussian

from runners.corruptions.imagecorruptions_compat import library_function, load_imagecorruptions


def is_gray_stacked(image: np.ndarray) -> bool:
    """True if an HxWx3 image has three identical channels (a gray frame stacked to 3 channels)."""
    return bool(np.array_equal(image[..., 0], image[..., 1]) and np.array_equal(image[..., 0], image[..., 2]))


def _per_channel(image: np.ndarray, gray: bool, function: Callable[[np.ndarray], np.ndarray]) -> np.ndarray:
    if gray:
        single = function(image[..., 0])
        return np.repeat(single[..., None], 3, axis=2)
    return np.stack([function(image[..., k]) for k in range(image.shape[2])], axis=-1)


# ------------------------------------------------------------------------------------------ pixel-wise LUTs
@lru_cache(maxsize=32)
def _gray_lut(family: str, severity: int) -> np.ndarray:
    """(256, 3) uint8 table: library output for every gray level (exact for pixel-wise families)."""
    from PIL import Image

    ramp = np.repeat(np.arange(256, dtype=np.uint8)[None, :], 2, axis=0)
    out = library_function(family)(Image.fromarray(np.stack((ramp,) * 3, axis=-1)), severity)
    return np.uint8(out)[0]


def _lut_family(family: str):
    def apply(image: np.ndarray, severity: int, gray: bool) -> np.ndarray | None:
        if not gray:
            return None  # colour pixels: no 1-D table; caller falls back to the library
        return _gray_lut(family, severity)[image[..., 0]]
    return apply


# ------------------------------------------------------------------------------------------------- blurs
def _defocus_blur(image: np.ndarray, severity: int, gray: bool) -> np.ndarray:
    import cv2

    corruptions = load_imagecorruptions().corruptions
    radius, alias_blur = [(3, 0.1), (4, 0.5), (6, 0.5), (8, 0.5), (10, 0.5)][severity - 1]
    kernel = corruptions.disk(radius=radius, alias_blur=alias_blur)
    x = image / 255.0
    return np.clip(_per_channel(x, gray, lambda ch: cv2.filter2D(ch, -1, kernel)), 0, 1) * 255


def _gaussian_blur(image: np.ndarray, severity: int, gray: bool) -> np.ndarray:
    sigma = [1, 2, 3, 4, 6][severity - 1]
    x = image / 255.0
    return np.clip(_per_channel(x, gray, lambda ch: gaussian(ch, sigma=sigma)), 0, 1) * 255


def _zoom_layer(channel: np.ndarray, zoom_factor: float) -> np.ndarray:
    """scipy ``zoom(order=1)`` of the centre crop (the library's clipped_zoom) as one affine warp, cropped."""
    import cv2

    height, width = channel.shape
    ch0 = int(np.ceil(height / float(zoom_factor)))
    top0 = (height - ch0) // 2
    ch1 = int(np.ceil(width / float(zoom_factor)))
    top1 = (width - ch1) // 2
    out0, out1 = int(round(ch0 * zoom_factor)), int(round(ch1 * zoom_factor))
    # scipy.ndimage.zoom (grid_mode=False) maps output o to input o * (n_in - 1) / (n_out - 1).
    matrix = np.array([[(ch1 - 1) / (out1 - 1), 0.0, top1], [0.0, (ch0 - 1) / (out0 - 1), top0]])
    size = (min(width, out1), min(height, out0))
    layer = cv2.warpAffine(channel, matrix, size, flags=cv2.INTER_LINEAR | cv2.WARP_INVERSE_MAP,
                           borderMode=cv2.BORDER_REPLICATE)
    # scipy's mode='constant' gives cval 0 where rounding puts o * zoom just past the last input sample.
    rows_out = np.arange(size[1]) * ((ch0 - 1) / (out0 - 1)) > ch0 - 1
    cols_out = np.arange(size[0]) * ((ch1 - 1) / (out1 - 1)) > ch1 - 1
    layer[rows_out, :] = 0
    layer[:, cols_out] = 0
    return layer


def _zoom_blur(image: np.ndarray, severity: int, gray: bool) -> np.ndarray:
    factors = [np.arange(1, 1.11, 0.01), np.arange(1, 1.16, 0.01), np.arange(1, 1.21, 0.02),
               np.arange(1, 1.26, 0.02), np.arange(1, 1.31, 0.03)][severity - 1]

    def one_channel(ch: np.ndarray) -> np.ndarray:
        out = np.zeros_like(ch)
        for zoom_factor in factors:
            layer = _zoom_layer(ch, zoom_factor)
            out[:layer.shape[0], :layer.shape[1]] += layer
        return (ch + out) / (len(factors) + 1)

    x = (image / 255.0).astype(np.float32)
    return np.clip(_per_channel(x, gray, one_channel), 0, 1) * 255


def _motion_kernel(radius: int, sigma: float, angle: float, shape: tuple[int, int]) -> np.ndarray:
    """The library's sum of edge-replicating shifts as one correlation kernel (centre = no shift)."""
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


def _correlate_replicate(channel: np.ndarray, kernel: np.ndarray) -> np.ndarray:
    import cv2

    return cv2.filter2D(np.asarray(channel, dtype=np.float64), cv2.CV_64F, kernel,
                        borderType=cv2.BORDER_REPLICATE)


def _motion_blur(image: np.ndarray, severity: int, gray: bool) -> np.ndarray:
    radius, sigma = [(10, 3), (15, 5), (15, 8), (15, 12), (20, 15)][severity - 1]
    angle = np.random.uniform(-45, 45)  # the library's single draw
    kernel = _motion_kernel(radius, sigma, angle, image.shape[:2])
    return np.clip(_per_channel(image, gray, lambda ch: _correlate_replicate(ch, kernel)), 0, 255)


def _snow(image: np.ndarray, severity: int, gray: bool) -> np.ndarray:
    import cv2

    corruptions = load_imagecorruptions().corruptions
    c = [(0.1, 0.3, 3, 0.5, 10, 4, 0.8), (0.2, 0.3, 2, 0.5, 12, 4, 0.7), (0.55, 0.3, 4, 0.9, 12, 8, 0.7),
         (0.55, 0.3, 4.5, 0.85, 12, 8, 0.65), (0.55, 0.3, 2.5, 0.85, 12, 12, 0.55)][severity - 1]
    x = np.array(image, dtype=np.float32) / 255.0
    height, width = x.shape[:2]
    layer = np.random.normal(size=(height, width), loc=c[0], scale=c[1])
    layer = corruptions.clipped_zoom(layer[..., np.newaxis], c[2])[..., 0]  # exact: thresholded next
    layer[layer < c[3]] = 0
    layer = np.clip(layer, 0, 1)
    kernel = _motion_kernel(c[4], c[5], np.random.uniform(-135, -45), layer.shape)
    layer = _correlate_replicate(layer, kernel)
    layer = (np.round(layer * 255).astype(np.uint8) / 255.0)[:height, :width]
    flakes = layer + np.rot90(layer, k=2)

    def composite(ch: np.ndarray, luminance: np.ndarray) -> np.ndarray:
        lit = c[6] * ch + (1 - c[6]) * np.maximum(ch, luminance * 1.5 + 0.5)
        return np.clip(lit + flakes, 0, 1) * 255

    luminance = x[..., 0] if gray else cv2.cvtColor(x, cv2.COLOR_RGB2GRAY)
    if gray:
        return np.repeat(composite(x[..., 0], luminance)[..., None], 3, axis=2)
    return np.stack([composite(x[..., k], luminance) for k in range(3)], axis=-1)


def _contrast(image: np.ndarray, severity: int, gray: bool) -> np.ndarray:
    factor = [0.4, .3, .2, .1, .05][severity - 1]

    def one_channel(ch: np.ndarray) -> np.ndarray:
        x = ch / 255.0
        mean = np.mean(x)
        return np.clip((x - mean) * factor + mean, 0, 1) * 255

    return _per_channel(image, gray, one_channel)


def _glass_blur(image: np.ndarray, severity: int, gray: bool) -> np.ndarray:
    sigma, max_delta, iterations = [(0.7, 1, 2), (0.9, 2, 1), (1, 2, 3), (1.1, 3, 2), (1.5, 4, 2)][severity - 1]
    height, width = image.shape[:2]
    blurred = np.uint8(_per_channel(image / 255.0, gray, lambda ch: gaussian(ch, sigma=sigma)) * 255)
    rows = np.arange(height - max_delta, max_delta, -1)
    cols = np.arange(width - max_delta, max_delta, -1)
    target_h = np.repeat(rows, len(cols))
    target_w = np.tile(cols, len(rows))
    targets = (target_h * width + target_w).tolist()
    source_of = list(range(height * width))
    for _ in range(iterations):
        # The library draws (dx, dy) per pixel in this raster order; one call yields the same stream.
        offsets = np.random.randint(-max_delta, max_delta, size=(2 * len(targets),)).reshape(-1, 2)
        sources = ((target_h + offsets[:, 1]) * width + (target_w + offsets[:, 0])).tolist()
        # NumPy pixel 'swap' x[a], x[b] = x[b], x[a] on views copies x[b] into x[a] and leaves x[b]: replay it.
        for target, source in zip(targets, sources):
            source_of[target] = source_of[source]
    shuffled = blurred.reshape(height * width, 3)[np.asarray(source_of)].reshape(height, width, 3)
    return np.clip(_per_channel(shuffled / 255.0, gray, lambda ch: gaussian(ch, sigma=sigma)), 0, 1) * 255


def _elastic_transform(image: np.ndarray, severity: int, gray: bool) -> np.ndarray:
    x = np.array(image, dtype=np.float32) / 255.0
    shape = x.shape
    sigma = np.array(shape[:2]) * 0.01
    alpha = [250 * 0.05, 250 * 0.065, 250 * 0.085, 250 * 0.1, 250 * 0.12][severity - 1]
    max_dx = max_dy = shape[0] * 0.005
    dx = (gaussian(np.random.uniform(-max_dx, max_dx, size=shape[:2]), sigma, mode="reflect", truncate=3)
          * alpha).astype(np.float32)
    dy = (gaussian(np.random.uniform(-max_dy, max_dy, size=shape[:2]), sigma, mode="reflect", truncate=3)
          * alpha).astype(np.float32)
    grid_x, grid_y = np.meshgrid(np.arange(shape[1]), np.arange(shape[0]))
    coords = np.array([(grid_y + dy).ravel(), (grid_x + dx).ravel()])

    def one_channel(ch: np.ndarray) -> np.ndarray:
        return map_coordinates(ch, coords, order=1, mode="reflect").reshape(shape[:2])

    return np.clip(_per_channel(x, gray, one_channel), 0, 1) * 255


def _impulse_noise(image: np.ndarray, severity: int, gray: bool) -> np.ndarray:
    """skimage's s&p noise with the generator the compatibility layer derives, in uint8 (same draws)."""
    amount = [.03, .06, .09, 0.17, 0.27][severity - 1]
    rng = np.random.default_rng(int(np.random.randint(0, 2**31 - 1)))  # as imagecorruptions_compat does
    flipped = rng.random(image.shape) <= amount
    salted = rng.random(image.shape) <= 0.5  # salt_vs_pepper default
    out = _float_roundtrip_lut()[image]
    out[flipped & salted] = 255
    out[flipped & ~salted] = 0
    return out


@lru_cache(maxsize=1)
def _float_roundtrip_lut() -> np.ndarray:
    """np.uint8(clip(v / 255., 0, 1) * 255) for every level v (the library's float round trip)."""
    return np.uint8(np.clip(np.arange(256) / 255.0, 0, 1) * 255)


@lru_cache(maxsize=16)
def _frost_layer(index: int, height: int, width: int) -> np.ndarray:
    """The library's frost image ``index`` rescaled for a ``height`` x ``width`` frame (BGR, cached)."""
    import cv2

    corruptions = load_imagecorruptions().corruptions
    names = ["frost1.png", "frost2.png", "frost3.png", "frost4.jpg", "frost5.jpg", "frost6.jpg"]
    frost = cv2.imread(corruptions.resource_filename(corruptions.__name__, f"./frost/{names[index]}"))
    rows, cols = frost.shape[:2]
    if rows >= height and cols >= width:
        scaling = 1
    elif rows < height and cols >= width:
        scaling = height / rows
    elif rows >= height and cols < width:
        scaling = width / cols
    else:
        scaling = np.maximum(height / rows, width / cols)
    scaling *= 1.1
    size = (int(np.ceil(cols * scaling)), int(np.ceil(rows * scaling)))
    return cv2.resize(frost, dsize=size, interpolation=cv2.INTER_CUBIC)


def _frost(image: np.ndarray, severity: int, gray: bool) -> np.ndarray:
    """The library's frost with the decoded, rescaled frost images cached (same three draws)."""
    weight_image, weight_frost = [(1, 0.4), (0.8, 0.6), (0.7, 0.7), (0.65, 0.7), (0.6, 0.75)][severity - 1]
    index = np.random.randint(5)
    layer = _frost_layer(int(index), image.shape[0], image.shape[1])
    top = np.random.randint(0, layer.shape[0] - image.shape[0])
    left = np.random.randint(0, layer.shape[1] - image.shape[1])
    crop = layer[top:top + image.shape[0], left:left + image.shape[1]][..., [2, 1, 0]]
    return np.clip(weight_image * np.asarray(image) + weight_frost * crop, 0, 255)


# family -> fast function(image_uint8_hxwx3, severity, gray_stacked) -> float array, or None to fall back
FAST_PATHS: dict[str, Callable[[np.ndarray, int, bool], np.ndarray | None]] = {
    "brightness": _lut_family("brightness"),
    "saturate": _lut_family("saturate"),
    "defocus_blur": _defocus_blur,
    "gaussian_blur": _gaussian_blur,
    "zoom_blur": _zoom_blur,
    "motion_blur": _motion_blur,
    "snow": _snow,
    "contrast": _contrast,
    "glass_blur": _glass_blur,
    "elastic_transform": _elastic_transform,
    "impulse_noise": _impulse_noise,
    "frost": _frost,
}


def fast_corrupt_float(image: np.ndarray, family: str, severity: int) -> np.ndarray | None:
    """The fast path's output (before uint8 truncation), or None when ``family`` has no fast path here."""
    function = FAST_PATHS.get(family)
    if function is None:
        return None
    return function(image, severity, is_gray_stacked(image))
