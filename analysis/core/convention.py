"""The evaluation convention as parameters, defined once: association tolerance, alignment, RPE delta and unit.

Every evaluation (the run table's time association, the audit's frame-index re-evaluation, the live
records) takes an :class:`EvaluationConvention`; its :meth:`~EvaluationConvention.as_dict` enters the
content-addressed cache keys, so a record computed under one convention is never reused under another.
The default reproduces the archived ``summary.csv`` (0.01 s, Sim(3), RPE over 1 frame).
"""
from __future__ import annotations

import math
from dataclasses import asdict, dataclass
from enum import Enum
from typing import Any, Callable, Mapping

from evo.core import metrics
from evo.core.trajectory import PoseTrajectory3D

from runners.errors import ProjectError


class ConventionError(ProjectError, ValueError):
    """An evaluation-convention value outside what the project accepts (the message lists the allowed values)."""


class Alignment(str, Enum):
    """How an estimate is aligned to ground truth before APE/RPE."""

    SIM3 = "sim3"      # Umeyama with scale (monocular: the archive's choice)
    SE3 = "se3"        # Umeyama without scale
    ORIGIN = "origin"  # first poses made equal (evo ``align_origin``)
    NONE = "none"      # as estimated


class RpeUnit(str, Enum):
    """What the RPE delta counts."""

    FRAMES = "frames"
    METRES = "metres"

    @classmethod
    def _missing_(cls, value: object) -> "RpeUnit | None":
        return cls.METRES if value == "meters" else None  # evo's spelling


EVO_UNIT: dict[RpeUnit, metrics.Unit] = {RpeUnit.FRAMES: metrics.Unit.frames, RpeUnit.METRES: metrics.Unit.meters}
# Run-table columns the statistics may be computed on.
METRIC_COLUMNS: tuple[str, ...] = ("ape_rmse", "rpe_rmse")


def _choice(enum: type[Enum], name: str, value: Any) -> Enum:
    try:
        return enum(value)
    except ValueError:
        allowed = ", ".join(repr(m.value) for m in enum)
        raise ConventionError(f"{name}={value!r} is not accepted; allowed values: {allowed}") from None


def _positive(name: str, value: Any) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value) or value <= 0:
        raise ConventionError(f"{name}={value!r} is not accepted; allowed values: a finite number > 0")
    return float(value)


@dataclass(frozen=True)
class EvaluationConvention:
    """One evaluation convention. Construct through :func:`convention_from` to get validated values."""

    max_diff: float = 0.01            # association tolerance (s), nearest time
    alignment: Alignment = Alignment.SIM3
    rpe_delta: float = 1.0
    rpe_unit: RpeUnit = RpeUnit.FRAMES
    rpe_all_pairs: bool = False

    def __post_init__(self) -> None:
        object.__setattr__(self, "max_diff", _positive("max_diff", self.max_diff))
        object.__setattr__(self, "alignment", _choice(Alignment, "alignment", self.alignment))
        object.__setattr__(self, "rpe_delta", _positive("rpe_delta", self.rpe_delta))
        object.__setattr__(self, "rpe_unit", _choice(RpeUnit, "rpe_unit", self.rpe_unit))
        if self.rpe_unit is RpeUnit.FRAMES and not float(self.rpe_delta).is_integer():
            raise ConventionError(f"rpe_delta={self.rpe_delta!r} is not accepted with rpe_unit='frames'; "
                                  "allowed values: a whole number of frames >= 1")
        if not isinstance(self.rpe_all_pairs, bool):
            raise ConventionError(f"rpe_all_pairs={self.rpe_all_pairs!r} is not accepted; allowed values: True, False")

    def as_dict(self) -> dict[str, Any]:
        """Plain values (cache keys, sidecars, records)."""
        out = asdict(self)
        out.update(alignment=self.alignment.value, rpe_unit=self.rpe_unit.value)
        return out

    def without_tolerance(self) -> dict[str, Any]:
        """``as_dict`` less the association tolerance: the key of a result that depends on the tolerance only
        through the pairs it makes (those are keyed themselves)."""
        return {name: value for name, value in self.as_dict().items() if name != "max_diff"}

    @property
    def evo_delta(self) -> float | int:
        """The delta as evo wants it (an int for frames)."""
        return int(self.rpe_delta) if self.rpe_unit is RpeUnit.FRAMES else float(self.rpe_delta)

    @property
    def is_default(self) -> bool:
        return self == DEFAULT_CONVENTION

    def label(self) -> str:
        """Short human description, e.g. ``0.01 s, Sim(3), RPE over 1 frame``."""
        unit = "frame" if self.rpe_unit is RpeUnit.FRAMES else "m"
        plural = "s" if unit == "frame" and self.rpe_delta != 1 else ""
        return (f"association within {self.max_diff:g} s, {ALIGNMENT_LABEL[self.alignment]} alignment, "
                f"RPE over {self.rpe_delta:g} {unit}{plural}" + (" (all pairs)" if self.rpe_all_pairs else ""))


DEFAULT_CONVENTION = EvaluationConvention()
ALIGNMENT_LABEL: dict[Alignment, str] = {Alignment.SIM3: "Sim(3)", Alignment.SE3: "SE(3)",
                                         Alignment.ORIGIN: "origin", Alignment.NONE: "no"}


def convention_from(value: EvaluationConvention | Mapping[str, Any] | None = None, **overrides: Any) -> EvaluationConvention:
    """A validated convention from a convention, a mapping (e.g. notebook parameters) or keywords.

    Unknown keys fail with the accepted ones; invalid values fail with the allowed values.
    """
    if isinstance(value, EvaluationConvention):
        base = value.as_dict()
    else:
        base = dict(value or {})
    base.update(overrides)
    known = set(DEFAULT_CONVENTION.as_dict())
    unknown = sorted(set(base) - known)
    if unknown:
        raise ConventionError(f"unknown convention parameter(s) {unknown}; accepted: {sorted(known)}")
    return EvaluationConvention(**base)


def _align_sim3(est: PoseTrajectory3D, ref: PoseTrajectory3D) -> float:
    return float(est.align(ref, correct_scale=True)[2])


def _align_se3(est: PoseTrajectory3D, ref: PoseTrajectory3D) -> float:
    est.align(ref, correct_scale=False)
    return 1.0


def _align_origin(est: PoseTrajectory3D, ref: PoseTrajectory3D) -> float:
    est.align_origin(ref)
    return 1.0


def _align_none(est: PoseTrajectory3D, ref: PoseTrajectory3D) -> float:
    return 1.0


TRAJECTORY_ALIGNERS: dict[Alignment, Callable[[PoseTrajectory3D, PoseTrajectory3D], float]] = {
    Alignment.SIM3: _align_sim3, Alignment.SE3: _align_se3, Alignment.ORIGIN: _align_origin,
    Alignment.NONE: _align_none,
}


def align_trajectory(est: PoseTrajectory3D, ref: PoseTrajectory3D, alignment: Alignment) -> float:
    """Align ``est`` (in place, evo) to ``ref`` as ``alignment`` says; return the scale applied."""
    return TRAJECTORY_ALIGNERS[Alignment(alignment)](est, ref)


def rpe_metric(convention: EvaluationConvention) -> metrics.RPE:
    """evo's translation-part RPE under ``convention``."""
    return metrics.RPE(metrics.PoseRelation.translation_part, delta=convention.evo_delta,
                       delta_unit=EVO_UNIT[convention.rpe_unit], all_pairs=convention.rpe_all_pairs)
