"""Faster re-implementations of slow imagecorruptions families that consume the same global-RNG draws.

Each same-draw path takes the frame as HxW uint8 (a gray frame: the paper's policy stacks it to 3 identical
channels, so one channel is computed) or HxWx3 RGB, with the global RNG already seeded as the library would
see it, and returns the library's float output before ``np.uint8`` truncation (or uint8 when exact), HxW
when all three output channels are equal. Speed comes from (a) computing one channel for gray frames,
(b) exact look-up tables for pixel-wise families, (c) OpenCV filters/warps in place of SciPy's, and (d) for
``glass_blur`` replacing the per-pixel NumPy swaps by an index map built in a plain Python loop. Noise and
snow use the identically distributed paths of :mod:`runners.corruptions.fast_stochastic`. Agreement with
the library is measured in tests/test_image_space.py.
"""
from __future__ import annotations

from functools import lru_cache
from typing import Callable, Iterable

import numpy as np
from skimage.filters import gaussian

from runners.corruptions import fast_stochastic
from runners.corruptions.imagecorruptions_compat import library_function, load_imagecorruptions, seed_global_rng


def is_gray_stacked(image: np.ndarray) -> bool:
    """True if an HxWx3 image has three identical channels (a gray frame stacked to 3 channels)."""
    first = image[0]
    if not (np.array_equal(first[:, 0], first[:, 1]) and np.array_equal(first[:, 0], first[:, 2])):
        return False  # cheap early exit for colour frames
    return bool(np.array_equal(image[..., 0], image[..., 1]) and np.array_equal(image[..., 0], image[..., 2]))


def _per_channel(image: np.ndarray, function: Callable[[np.ndarray], np.ndarray]) -> np.ndarray:
    """``function`` on the one channel of a gray frame (HxW result), or on each channel of an RGB frame."""
    if image.ndim == 2:
        return function(image)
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
    def apply(image: np.ndarray, severity: int) -> np.ndarray | None:
        import cv2

        if image.ndim != 2:
            return None  # colour pixels: no 1-D table; caller falls back to the library
        lut = _gray_lut(family, severity)
        if np.array_equal(lut[:, 0], lut[:, 1]) and np.array_equal(lut[:, 0], lut[:, 2]):
            return cv2.LUT(image, np.ascontiguousarray(lut[:, 0]))
        return cv2.merge([cv2.LUT(image, np.ascontiguousarray(lut[:, k])) for k in range(3)])
    return apply


def _pixelate(image: np.ndarray, severity: int) -> np.ndarray | None:
    """The library's PIL box-downscale + nearest-upscale, on the one channel of a gray frame."""
    from PIL import Image

    if image.ndim != 2:
        return None
    factor = [0.6, 0.5, 0.4, 0.3, 0.25][severity - 1]
    height, width = image.shape
    small = Image.fromarray(image).resize((int(width * factor), int(height * factor)), Image.BOX)
    return np.asarray(small.resize((width, height), Image.NEAREST))


def _jpeg_compression(image: np.ndarray, severity: int) -> np.ndarray | None:
    """PIL JPEG at the library's quality, as a 1-channel JPEG: for R = G = B the library's YCbCr JPEG has
    Y = gray and constant chroma 128, so its luma is this image's (checked against the paper's samples)."""
    from io import BytesIO

    from PIL import Image

    if image.ndim != 2:
        return None
    quality = [25, 18, 15, 10, 7][severity - 1]
    buffer = BytesIO()
    Image.fromarray(image).save(buffer, "JPEG", quality=quality)
    return np.asarray(Image.open(buffer).convert("L"))


# ------------------------------------------------------------------------------------------------- blurs
def _defocus_blur(image: np.ndarray, severity: int) -> np.ndarray:
    import cv2

    corruptions = load_imagecorruptions().corruptions
    radius, alias_blur = [(3, 0.1), (4, 0.5), (6, 0.5), (8, 0.5), (10, 0.5)][severity - 1]
    kernel = corruptions.disk(radius=radius, alias_blur=alias_blur)
    x = image / 255.0
    return np.clip(_per_channel(x, lambda ch: cv2.filter2D(ch, -1, kernel)), 0, 1) * 255


def _gaussian_blur(image: np.ndarray, severity: int) -> np.ndarray:
    sigma = [1, 2, 3, 4, 6][severity - 1]
    x = image / 255.0
    return np.clip(_per_channel(x, lambda ch: gaussian(ch, sigma=sigma)), 0, 1) * 255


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


def _zoom_blur(image: np.ndarray, severity: int) -> np.ndarray:
    factors = [np.arange(1, 1.11, 0.01), np.arange(1, 1.16, 0.01), np.arange(1, 1.21, 0.02),
               np.arange(1, 1.26, 0.02), np.arange(1, 1.31, 0.03)][severity - 1]

    def one_channel(ch: np.ndarray) -> np.ndarray:
        out = np.zeros_like(ch)
        for zoom_factor in factors:
            layer = _zoom_layer(ch, zoom_factor)
            out[:layer.shape[0], :layer.shape[1]] += layer
        return (ch + out) / (len(factors) + 1)

    x = (image / 255.0).astype(np.float32)
    return np.clip(_per_channel(x, one_channel), 0, 1) * 255


def _correlate_replicate(channel: np.ndarray, kernel: np.ndarray) -> np.ndarray:
    import cv2

    return cv2.filter2D(np.asarray(channel, dtype=np.float64), cv2.CV_64F, kernel,
                        borderType=cv2.BORDER_REPLICATE)


MOTION_BLUR_ANGLE_RANGE = (-45, 45)  # degrees: the library's uniform draw of the blur direction


def _motion_blur(image: np.ndarray, severity: int) -> np.ndarray:
    return motion_blur_at_angle(image, severity, np.random.uniform(*MOTION_BLUR_ANGLE_RANGE))  # the one draw


def motion_blur_at_angle(image: np.ndarray, severity: int, angle: float) -> np.ndarray:
    """The library's motion blur along ``angle`` degrees (its only random draw), float output."""
    radius, sigma = [(10, 3), (15, 5), (15, 8), (15, 12), (20, 15)][severity - 1]
    kernel = fast_stochastic.motion_kernel(radius, sigma, angle, image.shape[:2])
    return np.clip(_per_channel(image, lambda ch: _correlate_replicate(ch, kernel)), 0, 255)


def _contrast(image: np.ndarray, severity: int) -> np.ndarray:
    """Per channel (x - mean) * c + mean: a 256-entry table per channel once the channel mean is known."""
    import cv2

    factor = [0.4, .3, .2, .1, .05][severity - 1]
    levels = np.arange(256) / 255.0

    def one_channel(ch: np.ndarray) -> np.ndarray:
        mean = float(np.sum(ch, dtype=np.int64)) / ch.size / 255.0
        lut = np.uint8(np.clip((levels - mean) * factor + mean, 0, 1) * 255)
        return cv2.LUT(np.ascontiguousarray(ch), lut)

    return _per_channel(image, one_channel)


def _glass_blur_parameters(severity: int) -> tuple[float, int, int]:
    """(sigma, max_delta, iterations) of the library's glass blur."""
    return [(0.7, 1, 2), (0.9, 2, 1), (1, 2, 3), (1.1, 3, 2), (1.5, 4, 2)][severity - 1]


def _glass_blur_targets(shape: tuple[int, ...], max_delta: int) -> tuple[np.ndarray, np.ndarray]:
    """Rows and columns of the shuffled pixels, in the library's (reverse raster) loop order."""
    rows = np.arange(shape[0] - max_delta, max_delta, -1)
    cols = np.arange(shape[1] - max_delta, max_delta, -1)
    return np.repeat(rows, len(cols)), np.tile(cols, len(rows))


def glass_blur_draw_layout(shape: tuple[int, ...], severity: int) -> tuple[int, int, int]:
    """(iterations, max_delta, size): per iteration the library draws ``size`` integers in [-max_delta, max_delta)
    (dx, dy of every shuffled pixel)."""
    _, max_delta, iterations = _glass_blur_parameters(severity)
    pixels = len(range(shape[0] - max_delta, max_delta, -1)) * len(range(shape[1] - max_delta, max_delta, -1))
    return iterations, max_delta, 2 * pixels


def _glass_blur(image: np.ndarray, severity: int) -> np.ndarray:
    iterations, max_delta, size = glass_blur_draw_layout(image.shape, severity)
    # The library draws (dx, dy) per pixel in raster order, iteration by iteration; one call per iteration
    # yields the same stream.
    offsets = [np.random.randint(-max_delta, max_delta, size=(size,)) for _ in range(iterations)]
    return glass_blur_with_offsets(image, severity, offsets)


def glass_blur_with_offsets(image: np.ndarray, severity: int, offsets: list[np.ndarray]) -> np.ndarray:
    """The library's glass blur given its draws: per iteration the interleaved (dx, dy) of every shuffled pixel
    (integers in [-max_delta, max_delta)), float output."""
    sigma, max_delta, _ = _glass_blur_parameters(severity)
    height, width = image.shape[:2]
    blurred = np.uint8(_per_channel(image / 255.0, lambda ch: gaussian(ch, sigma=sigma)) * 255)
    target_h, target_w = _glass_blur_targets(image.shape, max_delta)
    targets = (target_h * width + target_w).tolist()
    source_of = list(range(height * width))
    for iteration_offsets in offsets:
        pairs = iteration_offsets.reshape(-1, 2)
        sources = ((target_h + pairs[:, 1]) * width + (target_w + pairs[:, 0])).tolist()
        # NumPy pixel 'swap' x[a], x[b] = x[b], x[a] on views copies x[b] into x[a] and leaves x[b]: replay it.
        for target, source in zip(targets, sources):
            source_of[target] = source_of[source]
    shuffled = blurred.reshape(height * width, -1)[np.asarray(source_of)].reshape(blurred.shape)
    return np.clip(_per_channel(shuffled / 255.0, lambda ch: gaussian(ch, sigma=sigma)), 0, 1) * 255


@lru_cache(maxsize=4)
def _elastic_kernels(height: int, width: int) -> tuple[np.ndarray, np.ndarray]:
    """scipy/skimage ``gaussian(sigma=shape * 0.01, truncate=3)`` 1-D kernels (rows, columns)."""
    from scipy.ndimage import _filters

    kernels = []
    for sigma in np.array((height, width)) * 0.01:
        kernels.append(_filters._gaussian_kernel1d(float(sigma), 0, int(3 * float(sigma) + 0.5))[::-1].copy())
    return kernels[0], kernels[1]


def elastic_noise_limit(height: int) -> float:
    """The library's displacement noise is uniform(-limit, limit) per pixel, for both directions."""
    return height * 0.005


def _elastic_transform(image: np.ndarray, severity: int) -> np.ndarray:
    """The library's draws and displacement; OpenCV separable filter and remap (= map_coordinates order 1)."""
    height, width = image.shape[:2]
    limit = elastic_noise_limit(height)
    noise_x = np.random.uniform(-limit, limit, size=(height, width))  # drawn first, as the library's dx
    noise_y = np.random.uniform(-limit, limit, size=(height, width))
    return elastic_transform_from_noise(image, severity, noise_x, noise_y)


def elastic_transform_from_noise(image: np.ndarray, severity: int, noise_x: np.ndarray,
                                 noise_y: np.ndarray) -> np.ndarray:
    """The library's elastic transform given its two HxW uniform(-limit, limit) noise fields, float output."""
    import cv2

    height, width = image.shape[:2]
    alpha = [250 * 0.05, 250 * 0.065, 250 * 0.085, 250 * 0.1, 250 * 0.12][severity - 1]
    row_kernel, col_kernel = _elastic_kernels(height, width)

    def field(noise: np.ndarray) -> np.ndarray:
        # skimage gaussian(mode='reflect') == scipy 'reflect' == OpenCV BORDER_REFLECT (half-sample symmetric);
        # float32 filtering: relative error ~1e-7 of a displacement of a few pixels
        smooth = cv2.sepFilter2D(noise.astype(np.float32), cv2.CV_32F, col_kernel.astype(np.float32),
                                 row_kernel.astype(np.float32), borderType=cv2.BORDER_REFLECT)
        smooth *= np.float32(alpha)
        return smooth

    dx, dy = field(noise_x), field(noise_y)
    grid_x, grid_y = np.meshgrid(np.arange(width, dtype=np.float32), np.arange(height, dtype=np.float32))
    dx += grid_x
    dy += grid_y
    x = np.asarray(image, dtype=np.float32) / np.float32(255.)
    warped = cv2.remap(x, dx, dy, cv2.INTER_LINEAR, borderMode=cv2.BORDER_REFLECT)
    return np.clip(warped, 0, 1) * 255


FROST_IMAGE_COUNT = 5  # the library draws randint(5): one of frost1..frost5 (frost6.jpg is never used)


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


@lru_cache(maxsize=8)
def _frost_table(severity: int) -> np.ndarray:
    """uint8 table [v * 256 + f]: the library's clip(w_image * v + w_frost * f, 0, 255) truncated."""
    weight_image, weight_frost = [(1, 0.4), (0.8, 0.6), (0.7, 0.7), (0.65, 0.7), (0.6, 0.75)][severity - 1]
    levels = np.arange(256, dtype=np.uint8)
    return np.uint8(np.clip(weight_image * levels[:, None] + weight_frost * levels[None, :], 0, 255)).ravel()


def frost_crop_ranges(index: int, height: int, width: int) -> tuple[int, int]:
    """The library draws the crop's top in [0, rows) and its left in [0, cols) of frost image ``index``."""
    layer_rows, layer_cols = _frost_layer(index, height, width).shape[:2]
    return layer_rows - height, layer_cols - width


def _frost(image: np.ndarray, severity: int) -> np.ndarray:
    """The library's frost with the decoded, rescaled frost images cached (same three draws), exact table."""
    index = int(np.random.randint(FROST_IMAGE_COUNT))
    rows, cols = frost_crop_ranges(index, *image.shape[:2])
    top = np.random.randint(0, rows)
    left = np.random.randint(0, cols)
    return frost_composite(image, severity, index, top, left)


def frost_composite(image: np.ndarray, severity: int, index: int, top: int, left: int) -> np.ndarray:
    """The library's blend of ``image`` with frost image ``index`` (rescaled to the frame) cropped at
    (top, left), uint8 HxWx3."""
    height, width = image.shape[:2]
    layer = _frost_layer(index, height, width)
    crop = layer[top:top + height, left:left + width][..., [2, 1, 0]]
    levels = image[..., None] if image.ndim == 2 else image
    combined = levels.astype(np.uint16) << np.uint16(8)
    combined = combined | crop  # broadcast a gray frame over the frost image's three channels
    return _frost_table(severity)[combined]


# family -> same-draw function(image HxW or HxWx3 uint8, severity) -> float / uint8 array, or None to fall back
SAME_DRAW_PATHS: dict[str, Callable[[np.ndarray, int], np.ndarray | None]] = {
    "brightness": _lut_family("brightness"),
    "saturate": _lut_family("saturate"),
    "defocus_blur": _defocus_blur,
    "gaussian_blur": _gaussian_blur,
    "zoom_blur": _zoom_blur,
    "motion_blur": _motion_blur,
    "contrast": _contrast,
    "glass_blur": _glass_blur,
    "elastic_transform": _elastic_transform,
    "frost": _frost,
    "pixelate": _pixelate,
    "jpeg_compression": _jpeg_compression,
}
# Bumped when a fast path's output for a given seed changes (2: PCG64 noise/snow, OpenCV elastic); recorded in
# manifests so an output of an older version is never completed with frames of a newer one. A change to one
# family bumps only that family (FAMILY_VERSIONS), so the folders of the others stay valid.
FAST_PATHS_VERSION = 2
FAMILY_VERSIONS: dict[str, int] = {"shot_noise": 3}  # 3: sampled from its exact per-level law (level_sampler)


def fast_paths_version(families: Iterable[str]) -> int:
    """The fast-path version recorded for an output made with these image-space families."""
    return max((FAMILY_VERSIONS.get(family, FAST_PATHS_VERSION) for family in families), default=FAST_PATHS_VERSION)
# Every family with a fast path and how it relates to the library: "same_draws" (the library's global-RNG draws,
# agreeing within +-1 level) or "distributional" (own PCG64 draws, identically distributed).
FAST_PATHS: dict[str, str] = {**{f: "same_draws" for f in SAME_DRAW_PATHS},
                              **{f: "distributional" for f in fast_stochastic.DISTRIBUTIONAL_PATHS}}


def fast_corrupt(image: np.ndarray, family: str, severity: int, seed: int | None) -> np.ndarray | None:
    """The fast path's uint8 output (HxW when the three channels are equal, else HxWx3), None: no fast path.

    ``image``: HxW gray or HxWx3 RGB uint8 (a gray frame stacked to 3 channels is treated as gray).
    """
    compact = image[..., 0] if image.ndim == 3 and is_gray_stacked(image) else image
    stochastic = fast_stochastic.DISTRIBUTIONAL_PATHS.get(family)
    if stochastic is not None:
        return stochastic(np.ascontiguousarray(compact), severity, fast_stochastic.rng_for(seed))
    function = SAME_DRAW_PATHS.get(family)
    if function is None:
        return None
    seed_global_rng(seed)
    out = function(np.ascontiguousarray(compact), severity)
    if out is None:
        return None
    return out if out.dtype == np.uint8 else np.uint8(out)


def warm_up(family: str, severity: int, shape: tuple[int, int]) -> None:
    """Fill a family's caches (tables, frost images) once, e.g. before forking worker processes."""
    load_imagecorruptions()
    fast_stochastic.warm_up(family, severity)
    if family in ("brightness", "saturate"):
        _gray_lut(family, severity)
    elif family == "frost":
        _frost_table(severity)
        for index in range(FROST_IMAGE_COUNT):
            _frost_layer(index, shape[0], shape[1])
    elif family == "elastic_transform":
        _elastic_kernels(shape[0], shape[1])
