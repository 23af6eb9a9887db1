"""Physical parameters, per severity 1..5, of the geometry-aware corruption families (3D Common Corruptions style)."""
from __future__ import annotations

from dataclasses import asdict, dataclass, fields
from enum import Enum

import numpy as np
import pandas as pd

from runners.vocabulary import SEVERITIES, Branch, UnknownFamilyError, check_severity, family, family_names


class _GeometryFamilyBase(str, Enum):
    """Members are built from the family table (``runners.vocabulary.FAMILIES``), below."""

    @property
    def needs_depth(self) -> bool:
        """Whether the effect is a function of metric depth (ISO noise and low light are not): the table's row."""
        return family(Branch.GEOMETRY_AWARE, self.value).needs_depth


# Geometry-aware corruption families; values are the config strings (as in the archive's run names). The order
# is the table's, and it matters: a family's position seeds its RNG stream (geometry_aware._rng).
GeometryFamily = _GeometryFamilyBase(
    "GeometryFamily", [(name.upper(), name) for name in family_names(Branch.GEOMETRY_AWARE)], module=__name__)
GeometryFamily.__doc__ = "Geometry-aware corruption families; values are the config strings (as in the archive's run names)."


# What ``temporal_state`` does per family (one line each); the default (no state) redraws every frame from the seed.
TEMPORAL_BEHAVIOUR: dict[GeometryFamily, str] = {
    GeometryFamily.FAR_FOCUS: "focus distance follows an exponential moving average over frames (no focus flicker).",
    GeometryFamily.NEAR_FOCUS: "focus distance follows an exponential moving average over frames (no focus flicker).",
    GeometryFamily.FLASH: "flash power (tied to the median depth) follows an exponential moving average over frames.",
    GeometryFamily.FOG: "extinction beta drifts as a slow bounded random walk (fog bank thickening/thinning).",
    GeometryFamily.ISO_NOISE: "the noise field evolves as an AR(1) process (correlation rho between frames).",
    GeometryFamily.LOW_LIGHT: "the sensor noise field evolves as an AR(1) process (correlation rho between frames).",
    GeometryFamily.RAIN: "3D drops persist and fall by v*dt per frame, in the camera frame (respawning above the view) "
                         "or, given camera_pose, fixed in the world and re-projected with the camera's motion.",
}


@dataclass(frozen=True)
class FogParameters:
    """Koschmieder fog: I = J*t + A*(1-t), t = exp(-beta*d); visibility V = 3.912/beta."""

    beta_per_m: float          # extinction coefficient [1/m]
    airlight: float            # airlight A, fraction of white
    visibility_m: float        # meteorological visibility implied by beta (documentation)


@dataclass(frozen=True)
class FocusParameters:
    """Thin lens: blur-circle diameter c = A * fx * |1/s - 1/d| pixels (A aperture [m], s focus distance [m])."""

    focus_quantile: float      # focus distance s = this quantile of the frame's valid depth
    aperture_m: float          # lens aperture diameter A [m] (exaggerated like 3DCC to be visible at KITTI scale)
    max_coc_px: float          # blur-circle diameter cap [px]
    layers: int                # number of blur layers for the layered (gather) defocus


@dataclass(frozen=True)
class FlashParameters:
    """Camera flash: linear radiance L = J_lin * (ambient + (d_eq/r)^2 * cos(theta)^beam_exponent), r the range.

    The flash power is given as d_eq, the range at which flash irradiance equals the (full) ambient level, set
    to ``equal_light_depth_fraction`` times the frame's median depth so one table fits indoor (TUM, ~1 m) and
    street (KITTI, ~12 m) scenes, like the focus quantiles; the 1/r^2 falloff itself is physical.
    """

    ambient: float             # remaining ambient illumination (1 = unchanged)
    equal_light_depth_fraction: float  # d_eq / median scene depth
    beam_exponent: float       # off-axis falloff of the flash beam, cos(theta)^n


@dataclass(frozen=True)
class IsoNoiseParameters:
    """Sensor noise at high ISO: Poisson shot noise on photo-electrons plus Gaussian read noise."""

    iso: int                   # nominal ISO (documentation)
    electrons_at_white: float  # photo-electrons collected for a white pixel at this ISO
    read_noise_e: float        # read noise standard deviation [electrons]


@dataclass(frozen=True)
class LowLightParameters:
    """Under-exposure: linear radiance times exposure factor, shot + read noise, then a gamma (tone) curve."""

    exposure_factor: float     # multiplies linear radiance
    gamma: float               # output = srgb(noisy)^gamma (>1 crushes shadows)
    electrons_at_white: float  # photo-electrons for a white pixel at full exposure
    read_noise_e: float        # read noise standard deviation [electrons]


@dataclass(frozen=True)
class RainParameters:
    """Rain: 3D drops in the view frustum rendered as depth-scaled streaks, occluded by the scene, plus extinction."""

    rain_rate_mm_h: float      # nominal rain rate (documentation)
    drops_per_m3: float        # density of visible drops (>= 1 mm) in the camera frustum [1/m^3]
    fall_speed_m_s: float      # terminal velocity of drops [m/s]
    exposure_s: float          # camera exposure time [s]; streak length = v*T*fx/z px
    drop_diameter_m: float     # drop diameter [m]; streak width = D*fx/z px (>= 1 px)
    wind_angle_deg: float      # streak angle from the image vertical [deg]
    streak_alpha: float        # opacity of a streak at full width
    blur_px_at_1m: float       # defocus blur sigma of a drop at 1 m [px]; sigma = blur_px_at_1m / z
    attenuation_beta_per_m: float  # extinction of the rainy air [1/m] (fog-like veil)
    contrast: float            # global contrast kept (wet lens / scattering veil)
    veil_airlight: float       # radiance of the rain veil, fraction of white
    streak_value: float        # radiance of a streak (drops refract bright sky light), fraction of white
    z_near_m: float            # nearest drop depth [m]
    z_far_m: float             # farthest drop depth rendered as streaks [m]


def _fog(beta: float, airlight: float) -> FogParameters:
    return FogParameters(beta_per_m=beta, airlight=airlight, visibility_m=round(3.912 / beta, 1))


VISIBLE_DROP_MIN_DIAMETER_MM = 1.0  # smaller drops give no visible streak; they are part of the veil


def _rain(rate_mm_h: float, wind_deg: float, alpha: float, beta: float, contrast: float) -> RainParameters:
    """Drop statistics from the rain rate: Marshall-Palmer N(D) = 8000 exp(-L D) /m^3/mm, L = 4.1 R^-0.21 /mm,
    counting drops >= 1 mm (density 8000/L exp(-L), mean diameter 1 + 1/L mm); terminal speed by Atlas et al.
    (1973) v = 9.65 - 10.3 exp(-0.6 D[mm]) m/s."""
    slope = 4.1 * rate_mm_h ** -0.21
    count = 8000.0 / slope * float(np.exp(-slope * VISIBLE_DROP_MIN_DIAMETER_MM))
    diameter_mm = VISIBLE_DROP_MIN_DIAMETER_MM + 1.0 / slope
    speed = 9.65 - 10.3 * float(np.exp(-0.6 * diameter_mm))
    return RainParameters(rain_rate_mm_h=rate_mm_h, drops_per_m3=round(count, 1), fall_speed_m_s=round(speed, 2),
                          exposure_s=0.01, drop_diameter_m=round(diameter_mm / 1000.0, 5), wind_angle_deg=wind_deg,
                          streak_alpha=alpha, blur_px_at_1m=1.5, attenuation_beta_per_m=beta, contrast=contrast,
                          veil_airlight=0.75, streak_value=0.85, z_near_m=0.5, z_far_m=10.0)


PARAMETERS: dict[GeometryFamily, dict[int, object]] = {
    GeometryFamily.FOG: {
        1: _fog(0.02, 0.80), 2: _fog(0.04, 0.82), 3: _fog(0.08, 0.84), 4: _fog(0.15, 0.86), 5: _fog(0.30, 0.88),
    },
    GeometryFamily.NEAR_FOCUS: {
        s: FocusParameters(focus_quantile=0.05, aperture_m=a, max_coc_px=c, layers=10)
        for s, a, c in zip(SEVERITIES, (0.015, 0.03, 0.05, 0.08, 0.12), (8, 12, 18, 24, 30))
    },
    GeometryFamily.FAR_FOCUS: {
        s: FocusParameters(focus_quantile=0.95, aperture_m=a, max_coc_px=c, layers=10)
        for s, a, c in zip(SEVERITIES, (0.015, 0.03, 0.05, 0.08, 0.12), (8, 12, 18, 24, 30))
    },
    GeometryFamily.FLASH: {
        s: FlashParameters(ambient=amb, equal_light_depth_fraction=f, beam_exponent=2.0)
        for s, amb, f in zip(SEVERITIES, (1.0, 0.9, 0.8, 0.7, 0.6), (0.4, 0.6, 0.8, 1.1, 1.5))
    },
    GeometryFamily.ISO_NOISE: {
        s: IsoNoiseParameters(iso=iso, electrons_at_white=e, read_noise_e=r)
        for s, iso, e, r in zip(SEVERITIES, (800, 1600, 3200, 6400, 12800),
                                (2000.0, 1000.0, 500.0, 250.0, 125.0), (2.0, 3.0, 4.0, 5.0, 6.0))
    },
    GeometryFamily.LOW_LIGHT: {
        s: LowLightParameters(exposure_factor=x, gamma=g, electrons_at_white=e, read_noise_e=r)
        for s, x, g, e, r in zip(SEVERITIES, (0.30, 0.20, 0.12, 0.07, 0.04), (1.10, 1.20, 1.30, 1.40, 1.50),
                                 (4000.0, 3000.0, 2000.0, 1500.0, 1000.0), (3.0, 4.0, 5.0, 6.0, 8.0))
    },
    GeometryFamily.RAIN: {
        s: _rain(rate, wind, alpha, beta, contrast)
        for s, rate, wind, alpha, beta, contrast in zip(
            SEVERITIES, (2.0, 5.0, 10.0, 25.0, 50.0), (5.0, 8.0, 11.0, 14.0, 17.0), (0.30, 0.35, 0.40, 0.45, 0.50),
            (0.003, 0.006, 0.01, 0.02, 0.035), (0.97, 0.93, 0.89, 0.85, 0.80))
    },
}


def family_of(family: str | GeometryFamily) -> GeometryFamily:
    """The family enum for a config string, with a clear error listing the valid names."""
    try:
        return GeometryFamily(family)
    except ValueError:
        valid = ", ".join(f.value for f in GeometryFamily)
        raise UnknownFamilyError(f"unknown geometry-aware corruption family {family!r}; valid: {valid}") from None


def parameters_for(family: str | GeometryFamily, severity: int):
    """The parameter record of one family at one severity (1..5)."""
    fam = family_of(family)
    return PARAMETERS[fam][check_severity(severity, fam.value)]


def severity_parameters(family: str | GeometryFamily) -> pd.DataFrame:
    """One row per severity, one column per physical parameter (index ``severity``), for printing on a page."""
    fam = family_of(family)
    rows = [{"severity": s, **asdict(PARAMETERS[fam][s])} for s in SEVERITIES]
    return pd.DataFrame(rows).set_index("severity")


def parameter_fields(family: str | GeometryFamily) -> list[str]:
    """Names of the parameters documented for a family, in table order."""
    return [f.name for f in fields(type(PARAMETERS[family_of(family)][1]))]


def parameter_table() -> pd.DataFrame:
    """Every family's parameters in long form: columns family, severity, parameter, value."""
    rows = [{"family": fam.value, "severity": s, "parameter": name, "value": value}
            for fam in GeometryFamily for s in SEVERITIES for name, value in asdict(PARAMETERS[fam][s]).items()]
    return pd.DataFrame(rows)


def temporal_behaviour_table() -> pd.DataFrame:
    """What ``temporal_state`` does per family (index family), for printing on a page."""
    return pd.DataFrame({"family": [f.value for f in TEMPORAL_BEHAVIOUR],
                         "with temporal_state": list(TEMPORAL_BEHAVIOUR.values())}).set_index("family")
