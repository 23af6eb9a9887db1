"""Plot styling shared by the paper's figures and the live study's: branch labels and the strip-plot jitter.

Defined once so the archive's figures and the live pages name a branch the same way and scatter their points
with the same seeded jitter (a figure redrawn from the same table is the same picture).
"""
from __future__ import annotations

import numpy as np

BRANCH_LABEL = {"clean": "clean", "image_space": "image-space", "geometry_aware": "geometry-aware",
                "compound": "compound", "real": "real (4Seasons)"}


def jitter(n: int, width: float = 0.12, seed: int = 0) -> np.ndarray:
    """``n`` horizontal offsets in ``[-width, width]`` for a strip plot, reproducible from ``seed``."""
    return np.random.default_rng(seed).uniform(-width, width, size=n)
