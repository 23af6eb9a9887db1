"""The slowly evolving temporal mode of the image-space families (``TemporalMode.EVOLVING``).

Between ``per_frame`` (an independent draw on every frame) and ``fixed`` (one frozen draw for the whole
sequence), ``evolving`` lets the random field drift slowly and continuously. Key fields are drawn every
``period`` frames (:data:`EVOLVING_PERIOD`): key ``k`` is ``np.random.Generator(PCG64(seed_k))`` with
``seed_k = frame_seed(sequence_id, f"{family}|evolving-key", severity, k, repeat)`` (a hashed key distinct
from every per-frame one, so key fields are not the per-frame draws; the period is not part of it). Frame
``t`` lies between keys ``k = t // period`` and ``k + 1`` at the phase ``theta = (pi / 2) * (t mod period) /
period``, and every standard-normal draw of the family is
``z_t = cos(theta) * z_k + sin(theta) * z_(k+1)``, with ``z_k`` and ``z_(k+1)`` drawn with identical shapes,
in the same order, from the two key generators. As cos^2 + sin^2 = 1 and the keys are independent, ``z_t`` is
exactly N(0, 1) per element, independent across elements, so

* every frame has exactly the per-frame mode's law given its input frame (severity means the same thing):
  normals are used as they are, uniforms are ``low + (high - low) * Phi(z_t)``, integers are the floor of
  such uniforms, and shot noise is its exact per-level output law at the uniform ``Phi(z_t)`` (inverse CDF);
* at ``t = k * period`` the frame is key ``k``'s alone, and as ``t`` approaches ``(k + 1) * period`` it tends
  to key ``k + 1``'s, so the path is continuous across keys: consecutive frames' normals correlate by
  ``cos(pi / (2 * period))`` (0.9986 for period 30), frames at least two periods apart are independent (the
  correlation at a given lag depends on the phase: the process is not stationary);
* any frame is computed alone, in any order and process, from (sequence_id, family, severity, frame_index,
  repeat, period): no sequential state, no global RNG.

Per family (one line each in :data:`EVOLVING_TEMPORAL_BEHAVIOUR`): the noise families, snow, motion blur,
elastic transform, glass blur, fog and spatter evolve every draw of their per-frame construction (the same
code paths as :mod:`fast_stochastic` / :mod:`fast_paths`, or, for speckle noise, fog and spatter, which have
no fast path, the library's construction given its draws). Frost keeps one frost image for the whole
sequence (drawn once per sequence, uniform over the library's five) and evolves its crop offset, so the frost
slides over the frame (by about 1 % of the crop range per frame at period 30): a frame's law is the
library's, but the frost image never changes within a sequence. Integer draws (glass-blur offsets, frost crop)
change in whole steps, a few elements or pixels per frame. The deterministic families give exactly the
per-frame output.
"""
from __future__ import annotations

import math
import warnings
from dataclasses import dataclass
from functools import lru_cache
from typing import Callable

import cv2
import numpy as np
from scipy.special import ndtr
from skimage.filters import gaussian

from runners.corruptions import fast_paths, fast_stochastic
from runners.corruptions.image_space import compact_channels, corrupt_compact, image_space_seed
from runners.corruptions.imagecorruptions_compat import as_three_channel, load_imagecorruptions
from runners.corruptions.registry import EVOLVING_TEMPORAL_BEHAVIOUR, Family, frame_seed
from runners.vocabulary import check_severity

__all__ = ["EVOLVING_PERIOD", "EVOLVING_TEMPORAL_BEHAVIOUR", "EVOLVING_VERSION", "EvolvingDraws",
           "corrupt_evolving", "evolving_draws", "key_seeds"]

EVOLVING_PERIOD = 30  # frames between key fields
EVOLVING_VERSION = 1  # bumped when a frame's output for the same arguments changes; recorded in manifests


class EvolvingDraws:
    """The draws of one frame: each standard normal is ``cos(phase) * z_k + sin(phase) * z_(k+1)`` of two key
    generators; uniforms and integers are derived from such normals through Phi (same laws as a Generator's).

    Implements the subset of ``np.random.Generator`` that the distributional paths use
    (:class:`fast_stochastic.Draws`), plus ``integers``. ``sequence`` is a generator for draws that stay the
    same on every frame of the sequence.
    """

    def __init__(self, current_seed: int, following_seed: int, phase: float, sequence_seed: int) -> None:
        self._current = np.random.Generator(np.random.PCG64(current_seed))
        self._following = np.random.Generator(np.random.PCG64(following_seed))
        self._cos, self._sin = math.cos(phase), math.sin(phase)
        self.sequence = np.random.Generator(np.random.PCG64(sequence_seed))

    def standard_normal(self, size: tuple[int, ...] | None = None, dtype: type = np.float64):
        """N(0, 1) draws (an array of ``size``, or a float), evolving between the two keys."""
        current = self._current.standard_normal(size, dtype=dtype)
        following = self._following.standard_normal(size, dtype=dtype)
        if size is None:
            return self._cos * current + self._sin * following
        current *= self._cos
        following *= self._sin
        current += following
        return current

    def random(self, size: tuple[int, ...] | None = None, dtype: type = np.float64):
        """Uniform draws on [0, 1] as Phi of evolving normals (1.0 only past float precision)."""
        return ndtr(self.standard_normal(size, dtype))

    def uniform(self, low: float = 0.0, high: float = 1.0, size: tuple[int, ...] | None = None):
        """Uniform draws on [low, high], as the library's ``low + (high - low) * U``."""
        return low + (high - low) * self.random(size)

    def integers(self, low: int, high: int, size: tuple[int, ...] | None = None):
        """Uniform integers in [low, high): the floor of evolving uniforms (an int64 array, or an int)."""
        span = high - low
        values = low + np.minimum(np.floor(span * self.random(size)), span - 1).astype(np.int64)
        return int(values) if size is None else values


def _key_seed(sequence_id: str, family: Family, severity: int, key: int, repeat: int) -> int:
    return frame_seed(sequence_id, f"{family.value}|evolving-key", severity, key, repeat)


def key_and_phase(frame_index: int, period: int = EVOLVING_PERIOD) -> tuple[int, float]:
    """Frame ``frame_index`` lies between keys k and k + 1 at phase theta in [0, pi/2): (k, theta)."""
    if int(frame_index) != frame_index or frame_index < 0:
        raise ValueError(f"frame_index must be an integer >= 0, got {frame_index!r}")
    if int(period) != period or period < 1:
        raise ValueError(f"period must be a positive integer number of frames, got {period!r}")
    key, step = divmod(int(frame_index), int(period))
    return key, (math.pi / 2) * step / int(period)


def key_seeds(sequence_id: str, family: Family | str, severity: int, frame_index: int, repeat: int = 0,
              period: int = EVOLVING_PERIOD) -> tuple[int, int]:
    """The seeds of the two key fields that frame ``frame_index`` lies between (recorded in manifests)."""
    family = Family(getattr(family, "value", family))
    key, _ = key_and_phase(frame_index, period)
    return _key_seed(sequence_id, family, severity, key, repeat), _key_seed(sequence_id, family, severity, key + 1,
                                                                              repeat)


def evolving_draws(sequence_id: str, family: Family | str, severity: int, frame_index: int, repeat: int = 0,
                   period: int = EVOLVING_PERIOD) -> EvolvingDraws:
    """The draws of frame ``frame_index``: between keys ``frame_index // period`` and the next one."""
    family = Family(getattr(family, "value", family))
    key, phase = key_and_phase(frame_index, period)
    sequence_seed = frame_seed(sequence_id, f"{family.value}|evolving-sequence", severity, 0, repeat, coherent=True)
    return EvolvingDraws(_key_seed(sequence_id, family, severity, key, repeat),
                         _key_seed(sequence_id, family, severity, key + 1, repeat), phase, sequence_seed)


# ------------------------------------------------------------------------------------------------ families
GUIDE_BINS = 1024  # inverse-CDF guide table: uniforms in a bin that lies within one outcome need no search


@dataclass(frozen=True)
class PerLevelInverseCdf:
    """Inverse CDFs of 256 per-level laws over 256 outcomes: the outcome of level v at uniform u is the number
    of CDF values of v that are <= u (monotone in u), found by a guide-table look-up or, for the few bins that
    straddle a CDF step, by binary search in the level's CDF."""

    cdf: np.ndarray            # (256 * 256,) level v's CDF at v * 256 + j
    last_possible: np.ndarray  # (256,) each level's last outcome with positive probability
    guide: np.ndarray          # (256 * GUIDE_BINS,) uint8: the outcome of every u in bin b of level v ...
    guide_exact: np.ndarray    # (256 * GUIDE_BINS,) bool: ... where the whole bin maps to that one outcome

    @classmethod
    def from_probabilities(cls, probabilities: np.ndarray) -> PerLevelInverseCdf:
        outcomes = probabilities.shape[1]
        cdf = np.cumsum(probabilities, axis=1)
        cdf /= cdf[:, -1:]  # the last possible outcome's and every later entry are exactly 1
        edges = np.arange(GUIDE_BINS + 1) / GUIDE_BINS
        first = np.stack([np.searchsorted(row, edges[:-1], side="right") for row in cdf])  # at u = b / B
        last = np.stack([np.searchsorted(row, edges[1:], side="left") for row in cdf])     # as u -> (b + 1) / B
        return cls(cdf=cdf.ravel(), last_possible=(outcomes - 1) - np.argmax(probabilities[:, ::-1] > 0, axis=1),
                   guide=first.astype(np.uint8).ravel(), guide_exact=(first == last).ravel())

    def sample(self, levels: np.ndarray, uniforms: np.ndarray) -> np.ndarray:
        """uint8 outcome of every element given its input level (uint8) and its uniform in [0, 1]."""
        index = levels.astype(np.int32) * GUIDE_BINS
        index += np.minimum(uniforms * GUIDE_BINS, GUIDE_BINS - 1).astype(np.int32)
        outcome = self.guide[index]
        open_bins = ~self.guide_exact[index]
        level = levels[open_bins].astype(np.int64)
        outcome[open_bins] = np.minimum(self._count_at_most(level, uniforms[open_bins]), self.last_possible[level])
        return outcome

    def _count_at_most(self, level: np.ndarray, uniforms: np.ndarray) -> np.ndarray:
        """How many of level's CDF values are <= u (at most 255: u = 1 is clipped by the caller), bit by bit."""
        count = np.zeros(level.shape, dtype=np.int64)
        row_start = level << 8
        for step in (128, 64, 32, 16, 8, 4, 2, 1):
            candidate = count + step
            np.copyto(count, candidate, where=self.cdf[row_start + candidate - 1] <= uniforms)
        return count


@lru_cache(maxsize=8)
def _shot_noise_inverse_cdf(severity: int) -> PerLevelInverseCdf:
    return PerLevelInverseCdf.from_probabilities(fast_stochastic.shot_noise_probabilities(severity))


def _shot_noise(image: np.ndarray, severity: int, draws: EvolvingDraws) -> np.ndarray:
    """The library's exact per-level shot-noise law by inverse CDF, monotone in the evolving uniform."""
    levels = fast_stochastic._levels(image)
    outcome = _shot_noise_inverse_cdf(severity).sample(levels, draws.random(levels.shape))
    return fast_stochastic._interleave(outcome)


def _speckle_noise(image: np.ndarray, severity: int, draws: EvolvingDraws) -> np.ndarray:
    """The library's clip(x + x * N(0, c), 0, 1) * 255, truncated to uint8."""
    c = [.15, .2, 0.35, 0.45, 0.6][severity - 1]
    x = fast_stochastic._levels(image) / 255.
    noise = draws.standard_normal(x.shape)
    noise *= c
    noisy = np.clip(x + x * noise, 0, 1) * 255
    return fast_stochastic._interleave(noisy.astype(np.uint8))


def _motion_blur(image: np.ndarray, severity: int, draws: EvolvingDraws) -> np.ndarray:
    angle = draws.uniform(*fast_paths.MOTION_BLUR_ANGLE_RANGE)
    return np.uint8(fast_paths.motion_blur_at_angle(image, severity, angle))


def _elastic_transform(image: np.ndarray, severity: int, draws: EvolvingDraws) -> np.ndarray:
    limit = fast_paths.elastic_noise_limit(image.shape[0])
    noise_x = draws.uniform(-limit, limit, image.shape[:2])
    noise_y = draws.uniform(-limit, limit, image.shape[:2])
    return np.uint8(fast_paths.elastic_transform_from_noise(image, severity, noise_x, noise_y))


def _glass_blur(image: np.ndarray, severity: int, draws: EvolvingDraws) -> np.ndarray:
    iterations, max_delta, size = fast_paths.glass_blur_draw_layout(image.shape, severity)
    offsets = [draws.integers(-max_delta, max_delta, (size,)) for _ in range(iterations)]
    return np.uint8(fast_paths.glass_blur_with_offsets(image, severity, offsets))


def _frost(image: np.ndarray, severity: int, draws: EvolvingDraws) -> np.ndarray:
    """One frost image per sequence (``draws.sequence``), its crop offset evolving."""
    index = int(draws.sequence.integers(fast_paths.FROST_IMAGE_COUNT))
    rows, cols = fast_paths.frost_crop_ranges(index, *image.shape[:2])
    return fast_paths.frost_composite(image, severity, index, draws.integers(0, rows), draws.integers(0, cols))


def plasma_fractal(mapsize: int, wibbledecay: float,
                   uniform: Callable[[float, float, tuple[int, ...]], np.ndarray]) -> np.ndarray:
    """imagecorruptions' ``plasma_fractal`` (diamond-square), its uniform draws taken from
    ``uniform(low, high, shape)`` in the library's order (``np.random.uniform`` gives the library's map)."""
    maparray = np.empty((mapsize, mapsize), dtype=np.float64)
    maparray[0, 0] = 0
    stepsize = mapsize
    wibble = 100

    def wibbledmean(array: np.ndarray) -> np.ndarray:
        return array / 4 + wibble * uniform(-wibble, wibble, array.shape)

    def fillsquares() -> None:
        cornerref = maparray[0:mapsize:stepsize, 0:mapsize:stepsize]
        squareaccum = cornerref + np.roll(cornerref, shift=-1, axis=0)
        squareaccum += np.roll(squareaccum, shift=-1, axis=1)
        maparray[stepsize // 2:mapsize:stepsize, stepsize // 2:mapsize:stepsize] = wibbledmean(squareaccum)

    def filldiamonds() -> None:
        drgrid = maparray[stepsize // 2:mapsize:stepsize, stepsize // 2:mapsize:stepsize]
        ulgrid = maparray[0:mapsize:stepsize, 0:mapsize:stepsize]
        ltsum = drgrid + np.roll(drgrid, 1, axis=0) + (ulgrid + np.roll(ulgrid, -1, axis=1))
        maparray[0:mapsize:stepsize, stepsize // 2:mapsize:stepsize] = wibbledmean(ltsum)
        ttsum = drgrid + np.roll(drgrid, 1, axis=1) + (ulgrid + np.roll(ulgrid, -1, axis=0))
        maparray[stepsize // 2:mapsize:stepsize, 0:mapsize:stepsize] = wibbledmean(ttsum)

    while stepsize >= 2:
        fillsquares()
        filldiamonds()
        stepsize //= 2
        wibble /= wibbledecay

    maparray -= maparray.min()
    return maparray / maparray.max()


def fog_from_plasma(image: np.ndarray, severity: int,
                    uniform: Callable[[float, float, tuple[int, ...]], np.ndarray]) -> np.ndarray:
    """The library's fog (float output) with the plasma fractal's draws from ``uniform``; a gray frame is
    computed on its one channel (the three are equal)."""
    c = [(1.5, 2), (2., 2), (2.5, 1.7), (2.5, 1.5), (3., 1.4)][severity - 1]
    height, width = image.shape[:2]
    map_size = load_imagecorruptions().corruptions.next_power_of_2(max(height, width))
    x = image / 255.
    max_val = x.max()
    plasma = plasma_fractal(map_size, c[1], uniform)[:height, :width]
    x += c[0] * (plasma if image.ndim == 2 else plasma[..., np.newaxis])
    return np.clip(x * max_val / (max_val + c[0]), 0, 1) * 255


def _fog(image: np.ndarray, severity: int, draws: EvolvingDraws) -> np.ndarray:
    return np.uint8(fog_from_plasma(image, severity, draws.uniform))


SPATTER_PARAMETERS: tuple[tuple[float, ...], ...] = (
    (0.65, 0.3, 4, 0.69, 0.6, 0), (0.65, 0.3, 3, 0.68, 0.6, 0), (0.65, 0.3, 2, 0.68, 0.5, 0),
    (0.65, 0.3, 1, 0.65, 1.5, 1), (0.67, 0.4, 1, 0.65, 1.5, 1))  # the library's (loc, scale, sigma, ...)


def spatter_from_liquid(rgb: np.ndarray, severity: int, liquid_layer: np.ndarray) -> np.ndarray:
    """The library's spatter of an HxWx3 frame (float output) given its one draw, the HxW liquid layer
    N(loc, scale) of :data:`SPATTER_PARAMETERS` (water for severities 1-3, mud for 4-5)."""
    c = SPATTER_PARAMETERS[severity - 1]
    x = np.array(rgb, dtype=np.float32) / 255.
    liquid_layer = gaussian(liquid_layer, sigma=c[2])
    liquid_layer[liquid_layer < c[3]] = 0
    if c[5] == 0:  # water: pale turquoise, shaded by the distance to the liquid's edges
        liquid_layer = (liquid_layer * 255).astype(np.uint8)
        dist = 255 - cv2.Canny(liquid_layer, 50, 150)
        dist = cv2.distanceTransform(dist, cv2.DIST_L2, 5)
        _, dist = cv2.threshold(dist, 20, 20, cv2.THRESH_TRUNC)
        dist = cv2.blur(dist, (3, 3)).astype(np.uint8)
        dist = cv2.equalizeHist(dist)
        dist = cv2.filter2D(dist, cv2.CV_8U, np.array([[-2, -1, 0], [-1, 1, 1], [0, 1, 2]]))
        dist = cv2.blur(dist, (3, 3)).astype(np.float32)
        m = cv2.cvtColor(liquid_layer * dist, cv2.COLOR_GRAY2BGRA)
        m /= np.max(m, axis=(0, 1))
        m *= c[4]
        ones = np.ones_like(m[..., :1])
        color = cv2.cvtColor(np.concatenate((175 / 255. * ones, 238 / 255. * ones, 238 / 255. * ones), axis=2),
                             cv2.COLOR_BGR2BGRA)
        x = cv2.cvtColor(x, cv2.COLOR_BGR2BGRA)
        return cv2.cvtColor(np.clip(x + m * color, 0, 1), cv2.COLOR_BGRA2BGR) * 255
    m = gaussian(np.where(liquid_layer > c[3], 1, 0).astype(np.float32), sigma=c[4])  # mud: brown
    m[m < 0.8] = 0
    ones = np.ones(x.shape[:2] + (1,))  # float64, as the library's colour from its uint8 frame
    color = np.concatenate((63 / 255. * ones, 42 / 255. * ones, 20 / 255. * ones), axis=2)
    color *= m[..., np.newaxis]
    x *= (1 - m[..., np.newaxis])
    return np.clip(x + color, 0, 1) * 255


def _spatter(image: np.ndarray, severity: int, draws: EvolvingDraws) -> np.ndarray:
    loc, scale = SPATTER_PARAMETERS[severity - 1][:2]
    liquid_layer = loc + scale * draws.standard_normal(image.shape[:2])
    return np.uint8(spatter_from_liquid(as_three_channel(image), severity, liquid_layer))


# family -> function(image HxW or HxWx3 uint8, severity, draws) -> uint8 (HxW or HxWx3); every stochastic family
EVOLVING_PATHS: dict[Family, Callable[[np.ndarray, int, EvolvingDraws], np.ndarray]] = {
    Family.GAUSSIAN_NOISE: fast_stochastic.gaussian_noise,
    Family.SHOT_NOISE: _shot_noise,
    Family.IMPULSE_NOISE: fast_stochastic.impulse_noise,
    Family.SPECKLE_NOISE: _speckle_noise,
    Family.SNOW: fast_stochastic.snow,
    Family.MOTION_BLUR: _motion_blur,
    Family.ELASTIC_TRANSFORM: _elastic_transform,
    Family.GLASS_BLUR: _glass_blur,
    Family.FROST: _frost,
    Family.FOG: _fog,
    Family.SPATTER: _spatter,
}


def _compact_input(image: np.ndarray) -> np.ndarray:
    """HxW for a gray frame (HxW, HxWx1 or three equal channels), else the HxWx3 RGB frame (contiguous)."""
    if image.dtype != np.uint8 or not (image.ndim == 2 or (image.ndim == 3 and image.shape[2] in (1, 3))):
        as_three_channel(image)  # raises the library layer's error for the wrong dtype or shape
    if image.ndim == 3 and (image.shape[2] == 1 or fast_paths.is_gray_stacked(image)):
        image = image[..., 0]
    return np.ascontiguousarray(image)


def corrupt_evolving(image: np.ndarray, family: Family | str, severity: int, *, sequence_id: str,
                     frame_index: int, repeat: int = 0, period: int = EVOLVING_PERIOD) -> np.ndarray:
    """Frame ``frame_index`` of a sequence under the evolving temporal mode, uint8: HxW when all three output
    channels are equal, else HxWx3 RGB (the contract of :func:`image_space.corrupt_compact`).

    ``image``: HxW gray or HxWx3 RGB uint8. Depends only on the arguments (no state, no global RNG).
    """
    try:
        family = Family(getattr(family, "value", family))
    except ValueError:
        raise ValueError(f"{family!r} is not an image-space family; temporal mode 'evolving' exists for the "
                         f"image-space families only ({', '.join(f.value for f in Family)})") from None
    check_severity(severity)
    key_and_phase(frame_index, period)  # validates both
    path = EVOLVING_PATHS.get(family)
    if path is None:  # deterministic: no draws, the per-frame output
        return corrupt_compact(image, family, severity, image_space_seed(sequence_id, family, severity,
                                                                         frame_index, repeat=repeat))
    draws = evolving_draws(sequence_id, family, severity, frame_index, repeat, period)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        return compact_channels(path(_compact_input(image), severity, draws))
