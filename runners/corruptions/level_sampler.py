"""Draw one output level per pixel and channel from its input level's law: exact inverse CDF on a 2**-32 grid.

The pixel-wise noise families (gaussian, shot and impulse noise) map each input value independently to an
output value whose law depends only on the input level: 256 laws over 256 outcomes. Sampling them directly
replaces the library's float pipeline (normals or Poisson counts, clip, scale, truncate) by one 32-bit draw
and one table look-up per value, and produces the HxWx3 frame without intermediate float planes.

Level ``v``'s outcome at the draw ``u`` (uniform on 0 .. 2**32 - 1) is the number of its CDF values, rounded
to multiples of 2**-32, that are <= u / 2**32: outcome k has probability ``(C[v, k] - C[v, k - 1]) / 2**32``,
the law's own to 2**-32, and an impossible outcome is never drawn. A guide table over the top GUIDE_BITS of
``u`` gives the outcome outright where the whole bucket lies within one outcome; the few draws that fall in a
bucket straddling a CDF step (a fraction of at most 256 / 2**GUIDE_BITS) are resolved by binary search.
"""
from __future__ import annotations

import sys
from dataclasses import dataclass

import cv2
import numpy as np

GUIDE_BITS = 12  # 256 x 4096 uint16 guide entries (2 MB: stays in cache, unlike a full 16-bit inverse table)
MAX_GUIDE_BITS = 14  # cv2.remap's coordinates are int16 (and below SHRT_MAX): at most 2**14 buckets a level
_OPEN = 256      # guide entry of a bucket that straddles a CDF step
_SCALE = 1 << 32
_LITTLE_ENDIAN = sys.byteorder == "little"


@dataclass(frozen=True)
class LevelSampler:
    """Inverse-CDF sampler of 256 per-level laws (build with :meth:`from_probabilities`)."""

    guide: np.ndarray  # (256, 2**bits) uint16: outcome of bucket b of level v at [v, b], or _OPEN
    keys: np.ndarray   # (256 * 256,) uint64: (v << 32) + C[v, k], increasing over the whole array

    @classmethod
    def from_probabilities(cls, probabilities: np.ndarray, guide_bits: int = GUIDE_BITS) -> LevelSampler:
        """``probabilities``: (256 input levels, 256 outcomes), each row summing to 1 (rows are renormalised).

        ``guide_bits``: buckets a level (2**bits); a wide law (gaussian noise: ~100 outcomes a level) needs more
        of them to keep the binary searches rare, at 2**bits * 512 bytes of table."""
        if not 1 <= guide_bits <= MAX_GUIDE_BITS:
            raise ValueError(f"guide_bits must be in 1..{MAX_GUIDE_BITS}, got {guide_bits!r}")
        probabilities = np.asarray(probabilities, dtype=np.float64)
        if probabilities.shape != (256, 256) or (probabilities < 0).any():
            raise ValueError(f"expected (256, 256) non-negative probabilities, got shape {probabilities.shape}")
        cdf = np.cumsum(probabilities, axis=1)
        cdf /= cdf[:, -1:]
        steps = np.round(cdf * _SCALE).astype(np.uint64)
        steps[:, -1] = _SCALE  # the last outcome takes every draw above the previous step
        edges = np.arange((1 << guide_bits) + 1, dtype=np.uint64) << np.uint64(32 - guide_bits)
        guide = np.empty((256, 1 << guide_bits), dtype=np.uint16)
        for v in range(256):
            first = np.searchsorted(steps[v], edges[:-1], side="right")     # outcome at the bucket's lowest draw
            last = np.searchsorted(steps[v], edges[1:] - 1, side="right")   # ... and at its highest
            guide[v] = np.where(first == last, first, _OPEN)
        keys = (np.arange(256, dtype=np.uint64)[:, None] << np.uint64(32)) + steps
        return cls(guide=guide, keys=keys.ravel())

    def sample(self, image: np.ndarray, rng: np.random.Generator) -> np.ndarray:
        """HxWx3 uint8 outcomes for an HxW gray frame (its level broadcast to the three channels, each channel
        drawn independently) or an HxWx3 RGB frame; 32 bits of ``rng`` per value, in C order.

        The guide look-up is one ``cv2.remap`` (nearest) of the (256 levels x 2**bits buckets) guide at
        int16 (bucket, level) pairs, packed in place as ``level << 16 | bucket`` (little-endian): NumPy's
        ``take`` would first widen 3 indices a pixel to int64, which cost twice the whole draw."""
        height, width = image.shape[:2]
        count = height * width * 3
        draws = rng.bit_generator.random_raw((count + 1) // 2).view(np.uint32)[:count].reshape(height, width, 3)
        levels = image[..., None] if image.ndim == 2 else image
        bits = int(self.guide.shape[1]).bit_length() - 1  # the guide has 2**bits buckets a level
        packed = draws >> np.uint32(32 - bits)
        if _LITTLE_ENDIAN:  # int16 pair (x = bucket, y = level) in memory order
            packed |= levels.astype(np.uint32) << np.uint32(16)
        else:
            packed <<= np.uint32(16)
            packed |= levels.astype(np.uint32)
        coordinates = packed.view(np.int16).reshape(height, width * 3, 2)
        outcome = cv2.remap(self.guide, coordinates, None,
                            cv2.INTER_NEAREST).reshape(height, width, 3)
        open_draws = np.flatnonzero(outcome == _OPEN)
        if open_draws.size:
            pixel = open_draws // 3 if image.ndim == 2 else open_draws  # a gray level serves three values
            level = np.ascontiguousarray(image).reshape(-1)[pixel].astype(np.uint64)
            key = (level << np.uint64(32)) + draws.reshape(-1)[open_draws]
            below = np.searchsorted(self.keys, key, side="right").astype(np.uint64)  # every key of lower levels too
            outcome.reshape(-1)[open_draws] = (below - (level << np.uint64(8))).astype(np.uint16)
        return outcome.astype(np.uint8)
