"""Image-space corruptions (imagecorruptions families) with the paper's channel policy and seeding."""
from __future__ import annotations

import warnings
from enum import Enum

import cv2
import numpy as np

from runners.corruptions.fast_paths import fast_corrupt, is_gray_stacked
from runners.corruptions.imagecorruptions_compat import as_three_channel, library_corrupt
from runners.corruptions.registry import Family, frame_seed
from runners.vocabulary import TemporalMode, check_severity


class Backend(str, Enum):
    """Which implementation computes an image-space corruption."""

    LIBRARY = "library"  # imagecorruptions itself (the reference)
    FAST = "fast"        # fast_paths where available (same draws, or identically distributed for the noise
                         # families and snow: see fast_stochastic), library otherwise


class OutputChannels(str, Enum):
    """Channel policy of the written frames."""

    RGB = "rgb"    # keep the library's 3-channel output (the paper's policy)
    GRAY = "gray"  # convert the 3-channel output back to one gray channel


def corrupt_compact(image: np.ndarray, family: Family | str, severity: int, seed: int | None, *,
                    backend: Backend | str = Backend.FAST) -> np.ndarray:
    """One corrupted frame, uint8: HxW when all three output channels are equal (a gray frame's output under
    the paper's policy for most families), else HxWx3 RGB. :func:`apply_image_space` expands it."""
    family = Family(getattr(family, "value", family))
    check_severity(severity)
    if Backend(backend) is Backend.FAST:
        if image.dtype != np.uint8 or not (image.ndim == 2 or (image.ndim == 3 and image.shape[2] in (1, 3))):
            as_three_channel(image)  # raises the library layer's error for the wrong dtype or shape
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            fast = fast_corrupt(image[..., 0] if image.ndim == 3 and image.shape[2] == 1 else image,
                                family.value, severity, seed)
        if fast is not None:
            return fast
    return compact_channels(library_corrupt(image, family.value, severity, seed))


def compact_channels(image: np.ndarray) -> np.ndarray:
    """HxW when an HxWx3 image's three channels are equal (lossless), else the image unchanged."""
    if image.ndim == 3 and is_gray_stacked(image):
        return np.ascontiguousarray(image[..., 0])
    return image


def expand_channels(compact: np.ndarray) -> np.ndarray:
    """HxW -> HxWx3 (identical channels); HxWx3 unchanged."""
    return cv2.merge([compact] * 3) if compact.ndim == 2 else compact


def apply_image_space(image: np.ndarray, family: Family | str, severity: int, seed: int | None, *,
                      backend: Backend | str = Backend.FAST,
                      output: OutputChannels | str = OutputChannels.RGB) -> np.ndarray:
    """Corrupt one frame: gray frames are stacked to 3 channels, output is uint8 HxWx3 (or HxW for gray)."""
    backend, output = Backend(backend), OutputChannels(output)
    if backend is Backend.LIBRARY:
        result = library_corrupt(image, Family(getattr(family, "value", family)).value, severity, seed)
        return cv2.cvtColor(result, cv2.COLOR_RGB2GRAY) if output is OutputChannels.GRAY else result
    compact = corrupt_compact(image, family, severity, seed, backend=backend)
    if output is OutputChannels.GRAY:
        # RGB2GRAY of three equal channels is that channel (OpenCV's integer weights sum to 1).
        return compact if compact.ndim == 2 else cv2.cvtColor(compact, cv2.COLOR_RGB2GRAY)
    return expand_channels(compact)


def image_space_seed(sequence_id: str, family: Family | str, severity: int, frame_index: int, *,
                     temporal: TemporalMode | str = TemporalMode.PER_FRAME, repeat: int = 0) -> int:
    """The seed for one frame under a temporal mode (FIXED: the same seed, hence the same draw, every frame).

    EVOLVING has no single seed per frame (each frame blends two key draws): use
    :func:`runners.corruptions.temporal_evolving.corrupt_evolving`.
    """
    mode = TemporalMode(temporal)
    if mode is TemporalMode.EVOLVING:
        raise ValueError("temporal mode 'evolving' has no single seed per frame (each frame blends two key "
                         "draws): use runners.corruptions.temporal_evolving.corrupt_evolving")
    coherent = mode is TemporalMode.FIXED
    return frame_seed(sequence_id, getattr(family, "value", family), severity, frame_index, repeat, coherent)
