"""Corruption families, branches, temporal modes and stable per-frame seeds (the single registry of names)."""
from __future__ import annotations

import hashlib
from dataclasses import dataclass
from enum import Enum
from typing import Iterable


class Branch(str, Enum):
    """The paper's corruption branches (plus the clean reference); values are the config strings."""

    CLEAN = "clean"
    IMAGE_SPACE = "image_space"
    GEOMETRY_AWARE = "geometry_aware"
    COMPOUND = "compound"


class Family(str, Enum):
    """Image-space families (imagecorruptions); values are the library's / archive's config strings."""

    BRIGHTNESS = "brightness"
    CONTRAST = "contrast"
    DEFOCUS_BLUR = "defocus_blur"
    ELASTIC_TRANSFORM = "elastic_transform"
    FROST = "frost"
    GAUSSIAN_NOISE = "gaussian_noise"
    IMPULSE_NOISE = "impulse_noise"
    JPEG_COMPRESSION = "jpeg_compression"
    MOTION_BLUR = "motion_blur"
    PIXELATE = "pixelate"
    SHOT_NOISE = "shot_noise"
    SNOW = "snow"
    ZOOM_BLUR = "zoom_blur"
    FOG = "fog"                      # ImageNet-C fog (plasma fractal); not the paper's geometry-aware fog
    GLASS_BLUR = "glass_blur"
    SPECKLE_NOISE = "speckle_noise"  # the 4 ImageNet-C validation families
    GAUSSIAN_BLUR = "gaussian_blur"
    SPATTER = "spatter"
    SATURATE = "saturate"


class TemporalMode(str, Enum):
    """How the random field of an image-space family behaves over the frames of a sequence."""

    PER_FRAME = "per_frame"  # default: an independent draw for every frame (seed includes the frame index)
    FIXED = "fixed"          # one draw for the whole sequence (seed without the frame index): a static field
    EVOLVING = "evolving"    # the field drifts slowly between key draws, each frame with the per-frame law
                             # (runners.corruptions.temporal_evolving; image-space families only)


class SeedPolicy(str, Enum):
    """How per-frame seeds are derived."""

    SHA256 = "sha256"  # frame_seed(): sha256 of (sequence, family, severity, frame, repeat), see below


PAPER_IMAGE_SPACE: tuple[Family, ...] = (
    Family.BRIGHTNESS, Family.CONTRAST, Family.DEFOCUS_BLUR, Family.ELASTIC_TRANSFORM, Family.FROST,
    Family.GAUSSIAN_NOISE, Family.IMPULSE_NOISE, Family.JPEG_COMPRESSION, Family.MOTION_BLUR, Family.PIXELATE,
    Family.SHOT_NOISE, Family.SNOW, Family.ZOOM_BLUR,
)
VALIDATION_FAMILIES: tuple[Family, ...] = (Family.SPECKLE_NOISE, Family.GAUSSIAN_BLUR, Family.SPATTER,
                                           Family.SATURATE)
# Config strings of the other branches (families implemented in geometry_aware.py / compound.py).
PAPER_GEOMETRY_AWARE: tuple[str, ...] = ("far_focus", "near_focus", "flash", "fog", "iso_noise", "low_light", "rain")
PAPER_COMPOUND: tuple[str, ...] = ("brightness+contrast", "fog+contrast", "rain+contrast")
SEVERITIES: tuple[int, ...] = (1, 2, 3, 4, 5)

# Families whose output depends on the RNG (all draw from NumPy's global RNG, seeded per frame).
STOCHASTIC: frozenset[Family] = frozenset({
    Family.GAUSSIAN_NOISE, Family.SHOT_NOISE, Family.IMPULSE_NOISE, Family.SPECKLE_NOISE, Family.GLASS_BLUR,
    Family.MOTION_BLUR, Family.SNOW, Family.FROST, Family.FOG, Family.ELASTIC_TRANSFORM, Family.SPATTER,
})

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


@dataclass(frozen=True)
class Condition:
    """One corruption condition: branch, family config string and severity (1..5; 0 for clean)."""

    branch: Branch
    family: str
    severity: int

    @property
    def label(self) -> str:
        return "clean" if self.branch is Branch.CLEAN else f"{self.branch.value}/{self.family}/s{self.severity}"


def branch_of(family: str, branch: Branch | str | None = None) -> Branch:
    """The branch a family string belongs to; ``fog`` exists in two branches and needs ``branch`` to be given."""
    if branch is not None:
        branch = Branch(branch)
        known = {Branch.IMAGE_SPACE: {f.value for f in Family}, Branch.GEOMETRY_AWARE: set(PAPER_GEOMETRY_AWARE),
                 Branch.COMPOUND: set(PAPER_COMPOUND) | ({family} if "+" in family else set()),
                 Branch.CLEAN: {"clean"}}[branch]
        if family not in known:
            raise ValueError(f"family {family!r} is not in branch {branch.value!r}")
        return branch
    candidates = []
    if family in {f.value for f in Family}:
        candidates.append(Branch.IMAGE_SPACE)
    if family in PAPER_GEOMETRY_AWARE:
        candidates.append(Branch.GEOMETRY_AWARE)
    if family in PAPER_COMPOUND or "+" in family:
        candidates.append(Branch.COMPOUND)
    if family == "clean":
        candidates.append(Branch.CLEAN)
    if not candidates:
        raise ValueError(f"unknown corruption family {family!r}")
    if len(candidates) > 1:
        raise ValueError(f"family {family!r} is ambiguous ({', '.join(c.value for c in candidates)}): pass branch=")
    return candidates[0]


def paper_conditions(severities: tuple[int, ...] = SEVERITIES) -> list[Condition]:
    """The paper's 23 families x severities (13 image-space, 7 geometry-aware, 3 compound) = 115 at 5 severities."""
    conditions = [Condition(Branch.IMAGE_SPACE, f.value, s) for f in PAPER_IMAGE_SPACE for s in severities]
    conditions += [Condition(Branch.GEOMETRY_AWARE, f, s) for f in PAPER_GEOMETRY_AWARE for s in severities]
    conditions += [Condition(Branch.COMPOUND, f, s) for f in PAPER_COMPOUND for s in severities]
    return conditions


def conditions_for(families: Iterable[str] | None, severities: Iterable[int]) -> list[Condition]:
    """Conditions for ``families`` (``branch/family`` or unambiguous names; None or empty: the paper's 23)."""
    severities = tuple(severities)
    if not families:
        return paper_conditions(severities)
    conditions = []
    for name in families:
        branch, _, family = name.rpartition("/")
        resolved = branch_of(family, branch or None)
        conditions += [Condition(resolved, family, s) for s in severities]
    return conditions


def archive_run_name(condition: Condition, sequence: str = "00") -> str:
    """The authors' run-folder name for a condition (``00_fog_s3``, ``fog_00_3``, ``mix_fog_contrast_00_3``)."""
    if condition.branch is Branch.IMAGE_SPACE:
        return f"{sequence}_{condition.family}_s{condition.severity}"
    if condition.branch is Branch.GEOMETRY_AWARE:
        return f"{condition.family}_{sequence}_{condition.severity}"
    if condition.branch is Branch.COMPOUND:
        return f"mix_{condition.family.replace('+', '_')}_{sequence}_{condition.severity}"
    return sequence


def frame_seed(sequence_id: str, family: str, severity: int, frame_index: int, repeat: int = 0,
               coherent: bool = False) -> int:
    """Stable 32-bit seed from sha256; ``coherent=True`` drops the frame index (same draw on every frame).

    Depends only on its arguments, so any frame can be regenerated alone, in any order or process.
    """
    family = getattr(family, "value", family)
    frame_part = "coherent" if coherent else str(int(frame_index))
    key = f"fod-v1|{sequence_id}|{family}|{int(severity)}|{frame_part}|{int(repeat)}"
    return int.from_bytes(hashlib.sha256(key.encode("utf-8")).digest()[:4], "big")



def family_labels() -> frozenset[str]:
    """Every single-family config string of every branch (image-space, geometry-aware, the paper's compounds)."""
    return frozenset({f.value for f in Family} | set(PAPER_GEOMETRY_AWARE) | set(PAPER_COMPOUND))


def is_family_label(label: str) -> bool:
    """Whether ``label`` names a corruption family: a known family, or a compound ``first+second`` of two."""
    if label in family_labels():
        return True
    parts = label.split("+")
    return len(parts) == 2 and all(part in family_labels() for part in parts)
