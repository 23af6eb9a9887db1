"""Compound corruptions: one family applied to the output of another at the same severity (paper: X+contrast)."""
from __future__ import annotations

from dataclasses import dataclass
from enum import Enum
from typing import Any

import numpy as np

from runners.corruptions.geometry_aware import apply_geometry
from runners.corruptions.geometry_params import GeometryFamily
from runners.vocabulary import Branch, families

SEED_STRIDE = 1_000_003  # the second stage's seed = seed + SEED_STRIDE (mod 2**32): independent draws per stage


# The paper's compound families, built from the family table (runners.vocabulary.FAMILIES); values are the
# config strings ('first+second').
CompoundFamily = Enum("CompoundFamily", [(f.name.replace("+", "_").upper(), f.name)
                                         for f in families(Branch.COMPOUND)], type=str, module=__name__)
CompoundFamily.__doc__ = "The paper's compound families; values are the config strings ('first+second')."

# The authors' archive names the same conditions mix_<first>_<second> (run folders mix_<a>_<b>_00_<k>).
ARCHIVE_NAMES: dict[CompoundFamily, str] = {CompoundFamily(f.name): f.archive_name for f in families(Branch.COMPOUND)}


def from_archive_name(name: str) -> CompoundFamily:
    """``mix_fog_contrast`` (optionally with a ``_00_3`` run suffix) -> ``CompoundFamily.FOG_CONTRAST``."""
    for family, archive in ARCHIVE_NAMES.items():
        if name == archive or name.startswith(archive + "_"):
            return family
    raise ValueError(f"{name!r} is not an archived compound name; known: {', '.join(ARCHIVE_NAMES.values())}")


def _image_space_corrupt(image: np.ndarray, family: str, severity: int, seed: int, backend: str) -> np.ndarray:
    from runners.corruptions.image_space import apply_image_space

    return apply_image_space(image, family, severity, seed, backend=backend)


@dataclass(frozen=True)
class Stage:
    """One stage of a composition: a family and the branch it is taken from."""

    family: str
    geometry_aware: bool

    @classmethod
    def of(cls, family: Any) -> "Stage":
        """Strings naming a geometry-aware family resolve to it (``fog`` is the depth-based fog, as in the paper);
        any other string, or a ``registry.Family`` member, is an image-space (imagecorruptions) family."""
        if isinstance(family, GeometryFamily):
            return cls(family.value, True)
        if isinstance(family, Enum):
            return cls(str(family.value), False)
        if family in {f.value for f in GeometryFamily}:
            return cls(str(family), True)
        return cls(str(family), False)

    @property
    def label(self) -> str:
        return self.family

    def apply(self, image: np.ndarray, severity: int, depth_m: np.ndarray | None, seed: int, *,
              backend: str = "fast", **kwargs: Any) -> np.ndarray:
        """This stage on ``image``; ``backend`` picks the image-space implementation (see ``image_space.Backend``),
        the other keyword arguments go to geometry-aware stages."""
        if self.geometry_aware:
            return apply_geometry(self.family, image, severity, depth_m, seed, **kwargs)
        return _image_space_corrupt(image, self.family, severity, seed, backend)


@dataclass(frozen=True)
class Composition:
    """``second(first(image))`` at one severity; callable like the single-family entry points."""

    first: Stage
    second: Stage

    @property
    def name(self) -> str:
        return f"{self.first.label}+{self.second.label}"

    @property
    def needs_depth(self) -> bool:
        return any(s.geometry_aware and GeometryFamily(s.family).needs_depth for s in (self.first, self.second))

    def __call__(self, image: np.ndarray, severity: int, depth_m: np.ndarray | None, seed: int, *,
                 backend: str = "fast", **kwargs: Any) -> np.ndarray:
        if image.ndim == 2:
            image = np.stack((image,) * 3, axis=-1)
        middle = self.first.apply(image, severity, depth_m, seed, backend=backend, **kwargs)
        second_seed = (int(seed) + SEED_STRIDE) % 2**32
        return self.second.apply(middle, severity, depth_m, second_seed, backend=backend, **kwargs)


def compose(first: Any, second: Any) -> Composition:
    """A composition of any two families (geometry-aware or image-space), the second applied to the first's output."""
    return Composition(Stage.of(first), Stage.of(second))


def parse_compound(name: str | CompoundFamily) -> Composition:
    """A composition from a config string ``'first+second'`` (or an archive name ``mix_first_second``)."""
    text = getattr(name, "value", name)
    if text.startswith("mix_"):
        text = from_archive_name(text).value
    parts = text.split("+")
    if len(parts) != 2 or not all(parts):
        raise ValueError(f"compound family must be 'first+second', got {name!r}")
    return compose(parts[0], parts[1])


def apply_compound(name: str | CompoundFamily, image: np.ndarray, severity: int, depth_m: np.ndarray | None,
                   seed: int, *, backend: str = "fast", **kwargs: Any) -> np.ndarray:
    """Apply a compound corruption, e.g. ``apply_compound('fog+contrast', rgb, 3, depth, seed=7)``.

    ``backend``: image-space stages through the fast paths ("fast") or the library itself ("library", the
    reference). Other keyword arguments (``frame_index``, ``temporal_state``, ``intrinsics``, ...) go to the
    geometry-aware stages.
    """
    return parse_compound(name)(image, severity, depth_m, seed, backend=backend, **kwargs)
