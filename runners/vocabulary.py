"""The study's vocabulary, defined once at the ground floor: branches, the family table, severities, the clean
condition, temporal modes, conditions and the runner's run statuses. (The evaluation convention, which only
``analysis/`` uses, is defined once in ``analysis.core.convention``.)

Both sides of the seam import these names from here: ``runners/`` (which produces runs) and ``analysis/``
(which reads them). This module imports nothing from the project but ``runners.errors``, so any module may
import it without a cycle. Implementations stay where they are (``runners.corruptions.*``); a new corruption
family is one row of :data:`FAMILIES` plus its implementation (see the README, "Adding a corruption family").
"""
from __future__ import annotations

from dataclasses import dataclass
from enum import Enum
from typing import Callable, Iterable

from runners.errors import ProjectError


class VocabularyError(ProjectError, ValueError):
    """A name or value outside the study's vocabulary (unknown family, wrong branch, severity outside 1..5)."""


class UnknownFamilyError(VocabularyError):
    """A corruption family that no row of :data:`FAMILIES` (or no implementation) names; the message names it."""


class SeverityError(VocabularyError):
    """A severity outside the study's levels (:data:`SEVERITIES`)."""


class Branch(str, Enum):
    """Branches of the study; values are the config strings of run keys, variant folders and run tables."""

    CLEAN = "clean"                    # the unmodified sequences (reference of every paired comparison)
    IMAGE_SPACE = "image_space"        # ImageNet-C style 2D corruptions (imagecorruptions)
    GEOMETRY_AWARE = "geometry_aware"  # 3D Common Corruptions style, driven by metric depth
    COMPOUND = "compound"              # one family applied to another's output (the paper's X+contrast)
    REAL = "real"                      # real-world conditions (the archive's 4Seasons recordings): never generated


SYNTHETIC_BRANCHES: tuple[Branch, ...] = (Branch.IMAGE_SPACE, Branch.GEOMETRY_AWARE, Branch.COMPOUND)


class TemporalMode(str, Enum):
    """How the random field of a family behaves over the frames of a sequence."""

    PER_FRAME = "per_frame"  # default: an independent draw for every frame (seed includes the frame index)
    FIXED = "fixed"          # one draw for the whole sequence (seed without the frame index): a static field
    EVOLVING = "evolving"    # the field drifts slowly between key draws, each frame with the per-frame law
                             # (runners.corruptions.temporal_evolving; image-space families only)


# --- severities --------------------------------------------------------------------------------------------------

SEVERITIES: tuple[int, ...] = (1, 2, 3, 4, 5)
CLEAN_SEVERITY = 0  # the severity of a clean run key (run tables hold none for clean rows)


def is_severity(value: object) -> bool:
    """Whether ``value`` is one of :data:`SEVERITIES` (the one test; booleans are not, although ``True == 1``)."""
    return not isinstance(value, bool) and value in SEVERITIES


def check_severity(severity: object, what: str = "") -> int:
    """``severity`` as an int when :func:`is_severity`, else :class:`SeverityError` naming it (the one check).

    ``what`` names the family or field in the message.
    """
    if not is_severity(severity):
        where = f" for {what}" if what else ""
        raise SeverityError(f"severity must be an integer in {SEVERITIES[0]}..{SEVERITIES[-1]}, got {severity!r}"
                            f"{where}")
    return int(severity)  # type: ignore[arg-type]


# --- the clean condition -----------------------------------------------------------------------------------------

# The clean condition has two spellings, kept apart on purpose:
# - CLEAN_CORRUPTION ("none") is the ``corruption=`` component of a clean run's folder. Every run folder written
#   since the first sweep (``runs/seq=.../corruption=none/...``) and every sweep spec uses it, so it stays the
#   on-disk key: renaming it would orphan finished runs and break resuming.
# - CLEAN_CONDITION ("clean") is the clean row's ``condition`` in run tables and the clean branch's value, as in
#   the authors' archive (``kitti_clean``) and the paper's tables.
# Readers translate the first into the second (``analysis.live.live_records``); nothing else spells either.
CLEAN_CORRUPTION = "none"
CLEAN_CONDITION = Branch.CLEAN.value


# --- the family table --------------------------------------------------------------------------------------------

@dataclass(frozen=True)
class FamilySpec:
    """One corruption family: its config string, branch and the facts that callers decide by.

    ``stochastic``: the per-frame output depends on the seed. ``needs_depth``: the family reads metric depth.
    ``archive_name``: the family's stem in the authors' archive (run folders ``00_<stem>_s<k>``,
    ``<stem>_00_<k>``, ``<stem>_00_<k>`` for ``mix_*``). ``in_paper``: part of the paper's 23-family grid.
    """

    name: str
    branch: Branch
    stochastic: bool
    needs_depth: bool
    archive_name: str
    in_paper: bool

    @property
    def key(self) -> str:
        """``branch/name``: unique across branches (``fog`` is a family of two branches)."""
        return f"{self.branch.value}/{self.name}"


def compound_archive_name(name: str) -> str:
    """``brightness+contrast`` -> ``mix_brightness_contrast`` (the archive's folder stem of a compound)."""
    return "mix_" + name.replace("+", "_")


def _image(name: str, stochastic: bool, in_paper: bool) -> FamilySpec:
    return FamilySpec(name, Branch.IMAGE_SPACE, stochastic, False, name, in_paper)


def _geometry(name: str, stochastic: bool, needs_depth: bool) -> FamilySpec:
    return FamilySpec(name, Branch.GEOMETRY_AWARE, stochastic, needs_depth, name, True)


def _compound(name: str, stochastic: bool, needs_depth: bool) -> FamilySpec:
    return FamilySpec(name, Branch.COMPOUND, stochastic, needs_depth, compound_archive_name(name), True)


# Rows in the order the branches' enums list them (the geometry-aware order seeds each family's RNG stream).
FAMILIES: tuple[FamilySpec, ...] = (
    # image-space (imagecorruptions): the paper's 13, ImageNet-C fog and glass blur, the 4 validation families
    _image("brightness", False, True), _image("contrast", False, True), _image("defocus_blur", False, True),
    _image("elastic_transform", True, True), _image("frost", True, True), _image("gaussian_noise", True, True),
    _image("impulse_noise", True, True), _image("jpeg_compression", False, True), _image("motion_blur", True, True),
    _image("pixelate", False, True), _image("shot_noise", True, True), _image("snow", True, True),
    _image("zoom_blur", False, True),
    _image("fog", True, False),  # ImageNet-C fog (plasma fractal); the paper's fog is the geometry-aware one
    _image("glass_blur", True, False),
    _image("speckle_noise", True, False), _image("gaussian_blur", False, False), _image("spatter", True, False),
    _image("saturate", False, False),
    # geometry-aware (geometry_aware.py); fog draws only in a temporal mode, so its per-frame output is seedless
    _geometry("far_focus", False, True), _geometry("near_focus", False, True), _geometry("flash", False, True),
    _geometry("fog", False, True), _geometry("iso_noise", True, False), _geometry("low_light", True, False),
    _geometry("rain", True, True),
    # compound (compound.py): a first family, then contrast
    _compound("brightness+contrast", False, False), _compound("fog+contrast", False, True),
    _compound("rain+contrast", True, True),
)


def families(branch: Branch | str | None = None, *, in_paper: bool | None = None) -> tuple[FamilySpec, ...]:
    """Rows of :data:`FAMILIES` of ``branch`` (all when None), only those in (or out of) the paper if given."""
    wanted = None if branch is None else Branch(branch)
    return tuple(f for f in FAMILIES if (wanted is None or f.branch is wanted)
                 and (in_paper is None or f.in_paper is in_paper))


def family_names(branch: Branch | str | None = None, *, in_paper: bool | None = None) -> tuple[str, ...]:
    """The config strings of :func:`families` (same filters, same order)."""
    return tuple(f.name for f in families(branch, in_paper=in_paper))


_ROWS: dict[tuple[Branch, str], FamilySpec] = {(f.branch, f.name): f for f in FAMILIES}
assert len(_ROWS) == len(FAMILIES), "a family is listed twice in one branch"


def family(branch: Branch | str, name: str) -> FamilySpec:
    """The row of ``name`` in ``branch``; :class:`UnknownFamilyError` naming both when there is none."""
    row = _ROWS.get((Branch(branch), name))
    if row is not None:
        return row
    raise UnknownFamilyError(f"family {name!r} is not in branch {Branch(branch).value!r}; known: "
                             f"{', '.join(family_names(branch))}")


def is_compound_name(name: str) -> bool:
    """Whether ``name`` is ``first+second`` of two known single families (a composition outside the table)."""
    parts = name.split("+")
    singles = {f.name for f in FAMILIES if f.branch is not Branch.COMPOUND}
    return len(parts) == 2 and all(part in singles for part in parts)


def branch_of(name: str, branch: Branch | str | None = None) -> Branch:
    """The branch of a family string; a name of two branches (``fog``) needs ``branch`` to be given.

    ``clean`` is the clean branch; any ``first+second`` is a compound (the table lists the paper's three).
    """
    if branch is not None:
        branch = Branch(branch)
        known = set(family_names(branch)) | ({name} if branch is Branch.COMPOUND and "+" in name else set()) \
            | ({CLEAN_CONDITION} if branch is Branch.CLEAN else set())
        if name not in known:
            raise UnknownFamilyError(f"family {name!r} is not in branch {branch.value!r}")
        return branch
    candidates = [f.branch for f in FAMILIES if f.name == name]
    if "+" in name and Branch.COMPOUND not in candidates:
        candidates.append(Branch.COMPOUND)
    if name == CLEAN_CONDITION:
        candidates.append(Branch.CLEAN)
    if not candidates:
        raise UnknownFamilyError(f"unknown corruption family {name!r}")
    if len(candidates) > 1:
        raise VocabularyError(f"family {name!r} is ambiguous ({', '.join(c.value for c in candidates)}): pass branch=")
    return candidates[0]


def default_branch(corruption: str) -> Branch:
    """The branch of a run key's corruption string that names no branch (run folders written before run keys
    had one): the clean branch for :data:`CLEAN_CORRUPTION`, else the family's only branch, else the branch of
    the one family of that name in the paper's grid (``fog`` -> geometry-aware: the paper has no ImageNet-C fog).
    """
    if corruption == CLEAN_CORRUPTION:
        return Branch.CLEAN
    rows = [f for f in FAMILIES if f.name == corruption]
    paper = [f for f in rows if f.in_paper]
    if len(rows) == 1 or len(paper) == 1:
        return (rows if len(rows) == 1 else paper)[0].branch
    return branch_of(corruption)  # a compound outside the table, or an error naming the unknown family


def family_labels() -> frozenset[str]:
    """Every single-family config string of every branch (image-space, geometry-aware, the paper's compounds)."""
    return frozenset(f.name for f in FAMILIES)


def is_family_label(label: str) -> bool:
    """Whether ``label`` names a corruption family: a known family, or a compound ``first+second`` of two."""
    return label in family_labels() or is_compound_name(label)


# --- conditions --------------------------------------------------------------------------------------------------

@dataclass(frozen=True)
class Condition:
    """One corruption condition: branch, family config string and severity (1..5; 0 for clean)."""

    branch: Branch
    family: str
    severity: int

    @property
    def label(self) -> str:
        return CLEAN_CONDITION if self.branch is Branch.CLEAN else f"{self.branch.value}/{self.family}/s{self.severity}"


def paper_conditions(severities: tuple[int, ...] = SEVERITIES) -> list[Condition]:
    """The paper's 23 families x severities (13 image-space, 7 geometry-aware, 3 compound) = 115 at 5 severities."""
    return [Condition(f.branch, f.name, s) for f in families(in_paper=True) for s in severities]


def conditions_for(names: Iterable[str] | None, severities: Iterable[int]) -> list[Condition]:
    """Conditions for ``names`` (``branch/family`` or unambiguous names; None or empty: the paper's 23)."""
    severities = tuple(severities)
    if not names:
        return paper_conditions(severities)
    conditions = []
    for name in names:
        branch, _, family_name = name.rpartition("/")
        resolved = branch_of(family_name, branch or None)
        conditions += [Condition(resolved, family_name, s) for s in severities]
    return conditions


# Branch -> the authors' run-folder name of a condition on a sequence (the archive's three naming schemes).
_ARCHIVE_RUN_NAMES: dict[Branch, Callable[[Condition, str], str]] = {
    Branch.IMAGE_SPACE: lambda c, sequence: f"{sequence}_{c.family}_s{c.severity}",
    Branch.GEOMETRY_AWARE: lambda c, sequence: f"{c.family}_{sequence}_{c.severity}",
    Branch.COMPOUND: lambda c, sequence: f"{compound_archive_name(c.family)}_{sequence}_{c.severity}",
}


def archive_run_name(condition: Condition, sequence: str = "00") -> str:
    """The authors' run-folder name for a condition (``00_fog_s3``, ``fog_00_3``, ``mix_fog_contrast_00_3``);
    the sequence itself for clean and real-world runs."""
    name = _ARCHIVE_RUN_NAMES.get(condition.branch)
    return name(condition, sequence) if name is not None else sequence


# --- run statuses shared by both sides ---------------------------------------------------------------------------

class RunnerStatus(str, Enum):
    """What the runner recorded for one run (``run.json``'s ``status``); the run table's verdicts, decided from
    this and the trajectory, are ``analysis.archive.run_status.RunStatus``."""

    OK = "OK"                        # exit 0 (or normal end) and a non-empty trajectory
    EMPTY = "EMPTY"                  # the tracker ended normally but returned no pose
    CRASH = "CRASH"                  # non-zero exit, signal, or unusable output
    TIMEOUT = "TIMEOUT"              # killed by the runner at the wall-clock limit
    KILLED_MEMORY = "KILLED_MEMORY"  # killed at the memory limit, or out of (GPU) memory
    SETUP_ERROR = "SETUP_ERROR"      # never started: bad input or tracker not installed (not a tracker failure)

    @property
    def tracker_ran(self) -> bool:
        """False only when the tracker was never started (the configuration stays 'missing')."""
        return self is not RunnerStatus.SETUP_ERROR


class SweepOutcome(str, Enum):
    """Summary-only statuses of a sweep entry that has no record of this spec's run (never in ``run.json``)."""

    NOT_RECORDED = "NOT_RECORDED"          # the runner itself failed, no record was written (retried later)
    IDENTITY_CHANGED = "IDENTITY_CHANGED"  # a record made under another identity holds the key (refused, kept)
