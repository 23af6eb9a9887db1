"""Image-space corruptions (imagecorruptions families) with the paper's channel policy and seeding."""
from __future__ import annotations

import warnings
from enum import Enum

import cv2
import numpy as np

from runners.corruptions.fast_paths import fast_corrupt_float
from runners.corruptions.imagecorruptions_compat import as_three_channel, library_corrupt, seed_global_rng
from runners.corruptions.registry import Family, TemporalMode, frame_seed


class Backend(str, Enum):
    """Which implementation computes an image-space corruption."""

    LIBRARY = "library"  # imagecorruptions itself (the reference)
    FAST = "fast"        # fast_paths where available (same RNG draws), library otherwise


class OutputChannels(str, Enum):
    """Channel policy of the written frames."""

    RGB = "rgb"    # keep the library's 3-channel output (the paper's policy)
    GRAY = "gray"  # convert the 3-channel output back to one gray channel


def apply_image_space(image: np.ndarray, family: Family | str, severity: int, seed: int | None, *,
                      backend: Backend | str = Backend.FAST,
                      output: OutputChannels | str = OutputChannels.RGB) -> np.ndarray:
    """Corrupt one frame: gray frames are stacked to 3 channels, output is uint8 HxWx3 (or HxW for gray)."""
    family = Family(getattr(family, "value", family))
    backend, output = Backend(backend), OutputChannels(output)
    if backend is Backend.LIBRARY:
        result = library_corrupt(image, family.value, severity, seed)
    else:
        if severity not in (1, 2, 3, 4, 5):
            raise ValueError(f"severity must be an integer in 1..5, got {severity!r}")
        rgb = as_three_channel(image)
        seed_global_rng(seed)
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            fast = fast_corrupt_float(rgb, family.value, severity)
        result = np.uint8(fast) if fast is not None else library_corrupt(rgb, family.value, severity, seed)
    if output is OutputChannels.GRAY:
        return cv2.cvtColor(result, cv2.COLOR_RGB2GRAY)
    return result


def image_space_seed(sequence_id: str, family: Family | str, severity: int, frame_index: int, *,
                     temporal: TemporalMode | str = TemporalMode.PER_FRAME, repeat: int = 0) -> int:
    """The seed for one frame under a temporal mode (FIXED: the same seed, hence the same draw, every frame)."""
    coherent = TemporalMode(temporal) is TemporalMode.FIXED
    return frame_seed(sequence_id, getattr(family, "value", family), severity, frame_index, repeat, coherent)
