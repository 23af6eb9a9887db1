"""Make imagecorruptions 1.1.2 import and run on NumPy 2 / SciPy 1.17 / scikit-image 0.26 without editing it.

What is wrong with the released package on this stack, and what this layer does (nothing in site-packages
is modified; the fixes live in module-level names of ``imagecorruptions.corruptions`` only):

* ``from pkg_resources import resource_filename`` fails (setuptools >= 81 dropped ``pkg_resources``):
  a minimal ``pkg_resources`` module with ``resource_filename`` (via ``importlib.resources``) is
  registered before the import, only when the real one is absent.
* ``from scipy.ndimage.interpolation import map_coordinates`` is deprecated: imported with the warning muted.
* ``fog`` uses ``np.float_`` (removed in NumPy 2): the module's ``np`` is a proxy that adds ``float_``.
* ``gaussian_blur`` and ``glass_blur`` pass ``multichannel=True`` (removed in scikit-image 0.19/0.20):
  the module's ``gaussian`` translates it to ``channel_axis=-1``.
* ``impulse_noise`` calls ``skimage.util.random_noise`` which uses its own unseeded generator: the module's
  ``sk`` is a proxy whose ``util.random_noise`` gets ``rng`` drawn from the (seeded) global NumPy RNG.
"""
from __future__ import annotations

import importlib
import importlib.resources
import os
import sys
import types
import warnings
from functools import lru_cache
from pathlib import Path
from typing import Any

import numpy as np

from runners.vocabulary import Branch, check_severity, family_names

# The library's families (its ``corruption_dict`` keys): the image-space rows of the family table.
LIBRARY_FAMILIES: tuple[str, ...] = family_names(Branch.IMAGE_SPACE)
SEED_MODULUS = 2**32  # np.random.seed accepts [0, 2**32)


def _resource_filename(package_or_requirement: Any, resource_name: str) -> str:
    """Stand-in for ``pkg_resources.resource_filename`` for packages installed as plain folders."""
    name = package_or_requirement if isinstance(package_or_requirement, str) else package_or_requirement.__name__
    module = importlib.import_module(name)
    if hasattr(module, "__path__"):  # a package: resources live inside it
        base = Path(str(importlib.resources.files(name)))
    else:  # a module: resources live beside it, as with pkg_resources
        base = Path(module.__file__).resolve().parent
    return os.path.normpath(base / resource_name)


def _install_pkg_resources_shim() -> bool:
    """Register a minimal ``pkg_resources`` if the real one cannot be imported; True if the shim is used."""
    if "pkg_resources" in sys.modules:
        return getattr(sys.modules["pkg_resources"], "__fod_shim__", False)
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            importlib.import_module("pkg_resources")
        return False
    except ImportError:
        shim = types.ModuleType("pkg_resources")
        shim.resource_filename = _resource_filename  # type: ignore[attr-defined]
        # Callers that see a loaded pkg_resources call this after changing sys.path (pytest's syspath_prepend):
        # without pkg_resources-style namespace packages there is nothing to fix up.
        shim.fixup_namespace_packages = lambda path_item, parent=None: None  # type: ignore[attr-defined]
        shim.__fod_shim__ = True  # type: ignore[attr-defined]
        sys.modules["pkg_resources"] = shim
        return True


class _NamespaceProxy(types.ModuleType):
    """A module stand-in: selected attributes overridden, everything else forwarded to the wrapped module."""

    def __init__(self, wrapped: types.ModuleType, **overrides: Any) -> None:
        super().__init__(wrapped.__name__)
        self.__wrapped = wrapped
        for name, value in overrides.items():
            setattr(self, name, value)

    def __getattr__(self, name: str) -> Any:
        return getattr(self.__wrapped, name)


def _gaussian_with_channel_axis(original):
    def gaussian(image, *args, multichannel: bool | None = None, **kwargs):
        if multichannel is not None and "channel_axis" not in kwargs:
            kwargs["channel_axis"] = -1 if multichannel else None
        return original(image, *args, **kwargs)

    gaussian.__wrapped__ = original  # type: ignore[attr-defined]
    return gaussian


def _seeded_random_noise(original):
    def random_noise(image, mode: str = "gaussian", rng=None, clip: bool = True, **kwargs):
        if rng is None:  # derive the generator from the global NumPy RNG, which corrupt() seeds
            rng = int(np.random.randint(0, 2**31 - 1))
        return original(image, mode=mode, rng=rng, clip=clip, **kwargs)

    random_noise.__wrapped__ = original  # type: ignore[attr-defined]
    return random_noise


@lru_cache(maxsize=1)
def load_imagecorruptions() -> types.ModuleType:
    """Import imagecorruptions with the compatibility fixes applied; returns the package module."""
    _install_pkg_resources_shim()
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", DeprecationWarning)
        package = importlib.import_module("imagecorruptions")
    corruptions = importlib.import_module("imagecorruptions.corruptions")
    import skimage
    import skimage.util

    if not hasattr(np, "float_"):
        corruptions.np = _NamespaceProxy(np, float_=np.float64)
    corruptions.gaussian = _gaussian_with_channel_axis(getattr(corruptions.gaussian, "__wrapped__",
                                                               corruptions.gaussian))
    util_proxy = _NamespaceProxy(skimage.util, random_noise=_seeded_random_noise(skimage.util.random_noise))
    corruptions.sk = _NamespaceProxy(skimage, util=util_proxy)
    return package


def library_function(family: str):
    """The imagecorruptions function for ``family`` (one of :data:`LIBRARY_FAMILIES`)."""
    if family not in LIBRARY_FAMILIES:
        raise ValueError(f"unknown imagecorruptions family {family!r}; known: {', '.join(LIBRARY_FAMILIES)}")
    return load_imagecorruptions().corruption_dict[family]


def as_three_channel(image: np.ndarray) -> np.ndarray:
    """The paper's channel policy: a gray frame is stacked to 3 identical channels (uint8 HxWx3)."""
    if image.dtype != np.uint8:
        raise ValueError(f"expected a uint8 image, got {image.dtype}")
    if image.ndim == 2:
        return np.stack((image,) * 3, axis=-1)
    if image.ndim == 3 and image.shape[2] == 1:
        return np.repeat(image, 3, axis=2)
    if image.ndim == 3 and image.shape[2] == 3:
        return image
    raise ValueError(f"expected an HxW or HxWx3 image, got shape {image.shape}")


def seed_global_rng(seed: int | None) -> None:
    """Seed NumPy's global RNG (which every stochastic imagecorruptions function draws from)."""
    if seed is not None:
        np.random.seed(int(seed) % SEED_MODULUS)


def library_corrupt(image: np.ndarray, family: str, severity: int, seed: int | None = None) -> np.ndarray:
    """Exactly ``imagecorruptions.corrupt`` (3-channel in, ``np.uint8`` truncation out), seeded first."""
    from PIL import Image

    check_severity(severity)
    rgb = as_three_channel(image)
    if rgb.shape[0] < 32 or rgb.shape[1] < 32:
        raise ValueError(f"image must be at least 32x32 pixels, got {rgb.shape[1]}x{rgb.shape[0]}")
    function = library_function(family)
    seed_global_rng(seed)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        result = function(Image.fromarray(rgb), severity)
    return np.uint8(result)


@lru_cache(maxsize=1)
def _library_versions_cached() -> tuple[tuple[str, str], ...]:
    return tuple(_library_versions().items())


def library_versions() -> dict[str, str]:
    """Versions of the packages whose behaviour the corruptions depend on (for manifests; read once)."""
    return dict(_library_versions_cached())


def _library_versions() -> dict[str, str]:
    """Versions of the packages whose behaviour the corruptions depend on (for manifests)."""
    from importlib.metadata import PackageNotFoundError, version

    names = ("imagecorruptions", "numpy", "scipy", "scikit-image", "opencv-python-headless", "opencv-python",
             "pillow")
    versions = {}
    for name in names:
        try:
            versions[name] = version(name)
        except PackageNotFoundError:
            continue
    return versions


def corrupt(image: np.ndarray, family: str, severity: int, seed: int | None = None) -> np.ndarray:
    """Corrupt an image with the imagecorruptions library (reference path): uint8 HxWx3 RGB out."""
    return library_corrupt(image, getattr(family, "value", family), severity, seed)
