"""The paper's published numbers: the only place they are typed, used only as the 'published' side."""
from __future__ import annotations

from dataclasses import dataclass
from enum import Enum


class ClaimKind(str, Enum):
    """How a published value is compared with its reproduction."""

    NUMBER = "number"      # a float printed with ``decimals`` digits: agrees if it rounds to the same value
    FRACTION = "fraction"  # "n/m": agrees if both counts are equal
    COUNT = "count"        # an integer: agrees if equal
    LABEL = "label"        # a name or list of names: agrees if equal as a set of comma-separated names
    FLAG = "flag"          # a statement that is true or false: published is always True


@dataclass(frozen=True)
class PublishedValue:
    """One quantitative statement of the paper, as printed."""

    claim_id: str
    section: str
    statement: str
    kind: ClaimKind
    value: float | int | str | bool
    decimals: int = 0
    unit: str = ""


_S41 = "4.1 Fail or drift"
_S42 = "4.2 Fidelity and selection"
_S43 = "4.3 Consistency across layers"
_S44 = "4.4 Transfer to real conditions"

PUBLISHED: tuple[PublishedValue, ...] = (
    PublishedValue("clean_valid_orb", _S41, "ORB-SLAM2 returns an evaluable trajectory on all 11 clean KITTI sequences",
                   ClaimKind.FRACTION, "11/11"),
    PublishedValue("clean_valid_dpvo", _S41, "DPVO returns an evaluable trajectory on all 11 clean KITTI sequences",
                   ClaimKind.FRACTION, "11/11"),
    PublishedValue("clean_valid_droid", _S41, "DROID-SLAM returns an evaluable trajectory on all 11 clean KITTI sequences",
                   ClaimKind.FRACTION, "11/11"),
    PublishedValue("clean_median_orb", _S41, "ORB-SLAM2 median conditional APE on clean KITTI", ClaimKind.NUMBER, 8.2, 1, "m"),
    PublishedValue("clean_max_orb", _S41, "ORB-SLAM2 APE on clean sequence 01", ClaimKind.NUMBER, 518.0, 1, "m"),
    PublishedValue("clean_max_orb_sequence", _S41, "ORB-SLAM2's worst clean sequence", ClaimKind.LABEL, "01"),
    PublishedValue("clean_median_dpvo", _S41, "DPVO median conditional APE on clean KITTI", ClaimKind.NUMBER, 64.9, 1, "m"),
    PublishedValue("clean_median_droid", _S41, "DROID-SLAM median conditional APE on clean KITTI", ClaimKind.NUMBER, 82.0, 1, "m"),
    PublishedValue("clean_orb_lowest_median", _S41, "ORB-SLAM2 has the lowest clean median APE", ClaimKind.FLAG, True),
    PublishedValue("clean_dpvo_better_01", _S41, "DPVO is better than DROID-SLAM on clean sequence 01", ClaimKind.FLAG, True),
    PublishedValue("clean_droid_better_08", _S41, "DROID-SLAM is better than DPVO on clean sequence 08", ClaimKind.FLAG, True),
    PublishedValue("learned_all_valid_synthetic", _S41,
                   "DPVO and DROID-SLAM return an evaluable trajectory for every archived synthetic attempt",
                   ClaimKind.FLAG, True),
    PublishedValue("orb_valid_image_space", _S41, "ORB-SLAM2 valid image-space attempts", ClaimKind.FRACTION, "37/63"),
    PublishedValue("orb_valid_geometry_aware", _S41, "ORB-SLAM2 valid geometry-aware attempts", ClaimKind.FRACTION, "15/23"),
    PublishedValue("orb_valid_compound", _S41, "ORB-SLAM2 valid compound attempts", ClaimKind.FRACTION, "10/15"),
    PublishedValue("orb_empty_image_space", _S41, "empty ORB-SLAM2 trajectories in the image-space archive", ClaimKind.COUNT, 25),
    PublishedValue("orb_sync_failure_image_space", _S41, "ORB-SLAM2 synchronization failures in the image-space archive",
                   ClaimKind.COUNT, 1),
    PublishedValue("orb_never_valid_image_space", _S41,
                   "image-space families with no evaluable ORB-SLAM2 trajectory at any recorded severity",
                   ClaimKind.LABEL, "gaussian_noise, impulse_noise, snow"),
    PublishedValue("wins_image_space", _S42, "paired image-space settings where DPVO has lower APE", ClaimKind.FRACTION, "30/43"),
    PublishedValue("image_space_dpvo_every_severity", _S42,
                   "brightness and contrast favor DPVO at every tested severity", ClaimKind.FLAG, True),
    PublishedValue("wins_geometry_aware", _S42, "paired geometry-aware settings where DROID-SLAM has lower APE",
                   ClaimKind.FRACTION, "33/33"),
    PublishedValue("wins_compound", _S42, "paired compound settings where DROID-SLAM has lower APE", ClaimKind.FRACTION, "14/15"),
    PublishedValue("reversal_compound", _S42, "the only compound setting favoring DPVO", ClaimKind.LABEL, "fog+contrast s5"),
    PublishedValue("rho_dpvo_low_light", _S43, "Spearman rho, DPVO, low light vs brightness+contrast", ClaimKind.NUMBER, 1.00, 2),
    PublishedValue("rho_dpvo_rain", _S43, "Spearman rho, DPVO, rain vs rain+contrast", ClaimKind.NUMBER, -0.10, 2),
    PublishedValue("rho_dpvo_fog", _S43, "Spearman rho, DPVO, fog vs fog+contrast", ClaimKind.NUMBER, 0.90, 2),
    PublishedValue("rho_droid_low_light", _S43, "Spearman rho, DROID-SLAM, low light vs brightness+contrast",
                   ClaimKind.NUMBER, -0.10, 2),
    PublishedValue("rho_droid_rain", _S43, "Spearman rho, DROID-SLAM, rain vs rain+contrast", ClaimKind.NUMBER, 0.80, 2),
    PublishedValue("rho_droid_fog", _S43, "Spearman rho, DROID-SLAM, fog vs fog+contrast", ClaimKind.NUMBER, -0.20, 2),
    PublishedValue("rain_droid_s1", _S43, "DROID-SLAM APE, geometry-aware rain severity 1", ClaimKind.NUMBER, 111.9, 1, "m"),
    PublishedValue("rain_droid_s5", _S43, "DROID-SLAM APE, geometry-aware rain severity 5", ClaimKind.NUMBER, 87.9, 1, "m"),
    PublishedValue("rain_dpvo_min", _S43, "lowest DPVO APE over geometry-aware rain severities", ClaimKind.NUMBER, 125.5, 1, "m"),
    PublishedValue("rain_dpvo_max", _S43, "highest DPVO APE over geometry-aware rain severities", ClaimKind.NUMBER, 129.2, 1, "m"),
    PublishedValue("margin_rain_contrast", _S44, "dAPE of rain+contrast averaged over severities", ClaimKind.NUMBER, 17.96, 2, "m"),
    PublishedValue("margin_rainy", _S44, "dAPE on the real rainy sequence", ClaimKind.NUMBER, 16.40, 2, "m"),
    PublishedValue("margin_fog_contrast", _S44, "dAPE of fog+contrast averaged over severities", ClaimKind.NUMBER, 2.27, 2, "m"),
    PublishedValue("margin_winter", _S44, "dAPE on the real winter sequence", ClaimKind.NUMBER, 5.15, 2, "m"),
    PublishedValue("margin_brightness_contrast", _S44, "dAPE of brightness+contrast averaged over severities",
                   ClaimKind.NUMBER, 5.51, 2, "m"),
    PublishedValue("margin_evening", _S44, "dAPE on the real evening sequence (negative favors DPVO)",
                   ClaimKind.NUMBER, -10.85, 2, "m"),
    PublishedValue("transfer_same_sign", _S44, "adverse conditions whose compound-proxy ordering holds on real data",
                   ClaimKind.FRACTION, "2/3"),
)


def published_by_id() -> dict[str, PublishedValue]:
    """The published values keyed by claim id."""
    return {value.claim_id: value for value in PUBLISHED}
