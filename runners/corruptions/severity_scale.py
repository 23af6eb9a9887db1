"""Severity across datasets: the paper's absolute fog density, or one relative to the scene's depth.

The paper's fog (``geometry_params``) uses an absolute extinction beta of 0.02-0.30 per metre, tuned for
street scenes: at KITTI's depths severity 3 hides most of the scene, indoors (median depth ~2 m) severities
1 and 3 leave transmittance ~0.96 and ~0.85, nearly invisible. ``SCENE_RELATIVE`` sets beta from the
sequence's own depth distribution instead, so that the *median* pixel's transmittance t = exp(-beta * d_med)
is ``FOG_MEDIAN_TRANSMITTANCE[severity]`` on every dataset; the airlight stays the paper's. ``ABSOLUTE``
(the default) is the paper-compatible scale. The manifest records which scale was used, the median depth
and the physical parameters of every depth-aware variant (``physical_parameters``).
"""
from __future__ import annotations

import math
from dataclasses import asdict, replace
from enum import Enum
from typing import Any

import numpy as np

from runners.corruptions.geometry_params import FogParameters, GeometryFamily, family_of, parameters_for
from runners.errors import ProjectError

# Median-pixel transmittance per severity on the scene-relative scale (1: light haze ... 5: dense fog).
FOG_MEDIAN_TRANSMITTANCE: dict[int, float] = {1: 0.85, 2: 0.70, 3: 0.50, 4: 0.30, 5: 0.15}
DEPTH_SAMPLE_FRAMES = 8  # frames (evenly spaced) whose valid depth gives the scene's median depth


class SeverityScale(str, Enum):
    """How a depth-aware severity maps onto physical parameters; values are the config strings."""

    ABSOLUTE = "absolute"              # the paper's per-metre parameters (geometry_params.PARAMETERS)
    SCENE_RELATIVE = "scene_relative"  # fog beta from the scene's median depth (FOG_MEDIAN_TRANSMITTANCE)


class SeverityScaleError(ProjectError, ValueError):
    """A scene-relative severity cannot be set: the sequence gives no valid depth."""


def median_scene_depth(sequence, depth_provider, n_samples: int = DEPTH_SAMPLE_FRAMES) -> float:
    """Median of the valid (finite, positive) depth of ``n_samples`` evenly spaced frames, in metres."""
    if depth_provider is None:
        raise SeverityScaleError(f"{sequence.root}: a scene-relative fog needs depth (none given or in the sequence)")
    indices = sorted({int(i) for i in np.linspace(0, len(sequence) - 1, min(n_samples, len(sequence)))})
    values = []
    for index in indices:
        depth = depth_provider.depth(sequence, index)
        if depth is not None:
            values.append(depth[np.isfinite(depth) & (depth > 0)])
    valid = np.concatenate(values) if values else np.zeros(0)
    if valid.size == 0:
        raise SeverityScaleError(f"{sequence.root}: no valid depth in frames {indices} for a scene-relative fog")
    return float(np.median(valid))


def scene_relative_fog(severity: int, median_depth_m: float) -> FogParameters:
    """Fog whose median-depth transmittance is ``FOG_MEDIAN_TRANSMITTANCE[severity]`` (airlight: the paper's)."""
    absolute = parameters_for(GeometryFamily.FOG, severity)
    beta = -math.log(FOG_MEDIAN_TRANSMITTANCE[severity]) / float(median_depth_m)
    return replace(absolute, beta_per_m=round(beta, 6), visibility_m=round(3.912 / beta, 1))


def fog_component(family: str) -> bool:
    """Whether a geometry-aware or compound family's depth-based stage is the fog."""
    return family.split("+")[0] == GeometryFamily.FOG.value


def family_parameters(family: str, severity: int, scale: SeverityScale | str,
                      median_depth_m: float | None) -> Any:
    """The override of a family's physical parameters under ``scale`` (None: the family's absolute ones)."""
    if SeverityScale(scale) is SeverityScale.ABSOLUTE or not fog_component(family):
        return None
    return scene_relative_fog(severity, median_depth_m)


def physical_parameters(family: str, severity: int, override: Any = None) -> dict[str, Any] | None:
    """The physical parameters (beta, airlight, rain density, ...) a depth-aware variant used, for its manifest."""
    stage = family.split("+")[0]
    try:
        fam = family_of(stage)
    except ValueError:
        return None  # an image-space compound stage (brightness+contrast): no depth-aware parameters
    return {"family": fam.value, **asdict(override if override is not None else parameters_for(fam, severity))}
