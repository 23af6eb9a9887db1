"""Image-space specifics (the ``Family`` enum, temporal behaviour per family) and stable per-frame seeds.

The shared names (branches, the family table, severities, conditions, temporal modes) are defined once in
``runners.vocabulary``; the lists here are derived from its family table.
"""
from __future__ import annotations

import hashlib
from enum import Enum

from runners.vocabulary import Branch, families, family_names

# The image-space families, built from the family table (runners.vocabulary.FAMILIES) in its order; values are
# the library's / archive's config strings. ``Family.FOG`` is ImageNet-C fog (plasma fractal), not the paper's
# geometry-aware fog.
Family = Enum("Family", [(f.name.upper(), f.name) for f in families(Branch.IMAGE_SPACE)], type=str, module=__name__)
Family.__doc__ = "Image-space families (imagecorruptions); values are the library's / archive's config strings."


class SeedPolicy(str, Enum):
    """How per-frame seeds are derived."""

    SHA256 = "sha256"  # frame_seed(): sha256 of (sequence, family, severity, frame, repeat), see below


PAPER_IMAGE_SPACE: tuple[Family, ...] = tuple(Family(n) for n in family_names(Branch.IMAGE_SPACE, in_paper=True))
# The 4 ImageNet-C validation families (image-space, not in the paper; ImageNet-C fog and glass blur are neither).
VALIDATION_FAMILIES: tuple[Family, ...] = (Family.SPECKLE_NOISE, Family.GAUSSIAN_BLUR, Family.SPATTER,
                                           Family.SATURATE)
# Config strings of the other branches (families implemented in geometry_aware.py / compound.py).
PAPER_GEOMETRY_AWARE: tuple[str, ...] = family_names(Branch.GEOMETRY_AWARE, in_paper=True)
PAPER_COMPOUND: tuple[str, ...] = family_names(Branch.COMPOUND, in_paper=True)

# Families whose output depends on the RNG (all draw from NumPy's global RNG, seeded per frame).
STOCHASTIC: frozenset[Family] = frozenset(Family(f.name) for f in families(Branch.IMAGE_SPACE) if f.stochastic)

# What TemporalMode.FIXED does per family (the random draws are identical on every frame).
FIXED_TEMPORAL_BEHAVIOUR: dict[Family, str] = {
    Family.GAUSSIAN_NOISE: "the same additive Gaussian noise pattern on every frame (fixed-pattern noise)",
    Family.SHOT_NOISE: "the same random stream on every frame: noise is signal dependent, so it follows the "
                       "image but is spatially frozen where the scene is static",
    Family.IMPULSE_NOISE: "the same salt-and-pepper pixels on every frame (stuck/dead pixels)",
    Family.SPECKLE_NOISE: "the same multiplicative noise pattern on every frame",
    Family.GLASS_BLUR: "the same local pixel-shuffle offsets on every frame (a fixed frosted-glass pane)",
    Family.MOTION_BLUR: "the same blur angle (one kernel) on every frame",
    Family.SNOW: "the same snowflake layer and streak angle on every frame (snow stuck on the lens)",
    Family.FROST: "the same frost image and crop on every frame (frost on the lens)",
    Family.FOG: "the same plasma-fractal fog field on every frame",
    Family.ELASTIC_TRANSFORM: "the same displacement field on every frame (a fixed lens warp)",
    Family.SPATTER: "the same liquid/mud spatter layer on every frame (dirt on the lens)",
}
# What TemporalMode.EVOLVING does per family (runners.corruptions.temporal_evolving): every random draw moves
# slowly and continuously between key draws, each frame keeping the per-frame law.
EVOLVING_TEMPORAL_BEHAVIOUR: dict[Family, str] = {
    Family.GAUSSIAN_NOISE: "the additive Gaussian noise field drifts smoothly (each pixel's N(0, c) value moves "
                           "between key fields)",
    Family.SHOT_NOISE: "the Poisson noise drifts smoothly: each value is its input level's exact output law at a "
                       "slowly moving uniform (inverse CDF), so the noise follows the image",
    Family.IMPULSE_NOISE: "salt-and-pepper pixels appear and disappear slowly (each value's uniform drifts "
                          "across the salt/pepper thresholds)",
    Family.SPECKLE_NOISE: "the multiplicative noise field drifts smoothly",
    Family.GLASS_BLUR: "the local pixel-shuffle offsets change slowly (a few offsets switch per frame)",
    Family.MOTION_BLUR: "the blur angle drifts smoothly within the library's (-45, 45) degrees",
    Family.SNOW: "the snowflake layer morphs and the streak angle swings slowly within (-135, -45) degrees",
    Family.FROST: "one frost image for the whole sequence; its crop offset drifts, so the frost slides slowly "
                  "across the frame",
    Family.FOG: "the plasma-fractal fog field morphs smoothly (every draw of the diamond-square drifts)",
    Family.ELASTIC_TRANSFORM: "the displacement field drifts smoothly (the lens warp wobbles slowly)",
    Family.SPATTER: "the liquid/mud layer drifts, so the spatter blobs grow, shrink and move slowly",
}
for _family in Family:  # deterministic families: nothing random, so every mode gives the same frames
    FIXED_TEMPORAL_BEHAVIOUR.setdefault(_family, "deterministic family: identical to per-frame (no random draws)")
    EVOLVING_TEMPORAL_BEHAVIOUR.setdefault(_family, "deterministic family: identical to per-frame (no random draws)")


def frame_seed(sequence_id: str, family: str, severity: int, frame_index: int, repeat: int = 0,
               coherent: bool = False) -> int:
    """Stable 32-bit seed from sha256; ``coherent=True`` drops the frame index (same draw on every frame).

    Depends only on its arguments, so any frame can be regenerated alone, in any order or process.
    """
    family = getattr(family, "value", family)
    frame_part = "coherent" if coherent else str(int(frame_index))
    key = f"fod-v1|{sequence_id}|{family}|{int(severity)}|{frame_part}|{int(repeat)}"
    return int.from_bytes(hashlib.sha256(key.encode("utf-8")).digest()[:4], "big")
