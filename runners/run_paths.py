"""Self-describing run folders: ``runs/seq=<s>/branch=<b>/corruption=<c>/severity=<k>/tracker=<t>/seed=<n>/``.

The branch names which family a corruption string means (``fog`` is both ImageNet-C's image-space fog and the
paper's geometry-aware fog), so no reader has to guess it. Keys made without a branch, and folders written
before keys had one (``runs/seq=<s>/corruption=<c>/...``), keep the old five-folder layout and still load; a
reader takes their branch from the run record, else ``runners.vocabulary.default_branch``.
"""
from __future__ import annotations

import re
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Iterator

from runners.config import DATA_DIR
from runners.vocabulary import CLEAN_CORRUPTION, Branch

DEFAULT_RUNS_ROOT = DATA_DIR / "runs"
RUN_RECORD_FILE = "run.json"
_KEY_ORDER = ("seq", "branch", "corruption", "severity", "tracker", "seed")
_LEGACY_KEY_ORDER = tuple(name for name in _KEY_ORDER if name != "branch")  # keys without a branch
_SAFE_VALUE = re.compile(r"^[A-Za-z0-9][A-Za-z0-9._+-]*$")


def _check_component(name: str, value: str) -> str:
    if not _SAFE_VALUE.match(value):
        raise ValueError(
            f"run key field {name}={value!r} is not usable in a path: use letters, digits and . _ + - only"
        )
    return value


@dataclass(frozen=True, order=True)
class RunKey:
    """Identity of one run: which sequence, which corruption variant (branch and family), which tracker, which seed.

    ``branch`` is a ``runners.vocabulary.Branch`` value, or "" for a key without one (the old layout).
    """

    seq: str
    corruption: str = CLEAN_CORRUPTION
    severity: int = 0
    tracker: str = ""
    seed: int = 0
    branch: str = ""

    def __post_init__(self) -> None:
        _check_component("seq", self.seq)
        if self.branch:
            object.__setattr__(self, "branch", Branch(self.branch).value)  # an unknown branch: ValueError
            if (self.branch == Branch.CLEAN.value) != (self.corruption == CLEAN_CORRUPTION):
                raise ValueError(f"run key branch {self.branch!r} does not fit corruption {self.corruption!r}: the "
                                 f"clean branch, and only it, has corruption {CLEAN_CORRUPTION!r}")
        _check_component("corruption", self.corruption)
        _check_component("tracker", self.tracker)
        if not isinstance(self.severity, int) or self.severity < 0:
            raise ValueError(f"run key severity must be a non-negative int, got {self.severity!r}")
        if not isinstance(self.seed, int) or self.seed < 0:
            raise ValueError(f"run key seed must be a non-negative int, got {self.seed!r}")
        if self.corruption == CLEAN_CORRUPTION and self.severity != 0:
            raise ValueError(f"a clean run ({CLEAN_CORRUPTION!r}) has severity 0, got {self.severity}")

    @property
    def run_id(self) -> str:
        """The key as one string, the same as the relative path with '/' separators."""
        return self.relative_path().as_posix()

    def relative_path(self) -> Path:
        """``seq=<s>/branch=<b>/corruption=<c>/severity=<k>/tracker=<t>/seed=<n>`` (no ``branch=`` without one)."""
        return Path(*(f"{name}={getattr(self, name)}" for name in (_KEY_ORDER if self.branch else _LEGACY_KEY_ORDER)))

    def as_dict(self) -> dict[str, str | int]:
        return asdict(self)

    @classmethod
    def from_relative_path(cls, relative: str | Path) -> "RunKey":
        """Parse a ``key=value`` path (relative to a runs root) back into a key."""
        parts = Path(relative).parts
        order = _LEGACY_KEY_ORDER if len(parts) == len(_LEGACY_KEY_ORDER) else _KEY_ORDER
        if len(parts) != len(order):
            raise ValueError(f"{relative}: expected {len(_KEY_ORDER)} key=value folders {_KEY_ORDER} (or "
                             f"{len(_LEGACY_KEY_ORDER)}, without branch)")
        values: dict[str, str] = {}
        for expected, part in zip(order, parts):
            name, sep, value = part.partition("=")
            if not sep or name != expected:
                raise ValueError(f"{relative}: folder {part!r} should be '{expected}=<value>'")
            values[name] = value
        try:
            return cls(seq=values["seq"], corruption=values["corruption"], severity=int(values["severity"]),
                       tracker=values["tracker"], seed=int(values["seed"]), branch=values.get("branch", ""))
        except ValueError as error:
            raise ValueError(f"{relative}: {error}") from error


def run_dir(runs_root: str | Path, key: RunKey) -> Path:
    """The folder holding the complete record of ``key`` under ``runs_root``."""
    return Path(runs_root) / key.relative_path()


def is_complete(run_folder: str | Path) -> bool:
    """A run folder is complete when its ``run.json`` exists (it is written last, then the folder renamed)."""
    return (Path(run_folder) / RUN_RECORD_FILE).is_file()


def iter_complete_runs(runs_root: str | Path) -> Iterator[tuple[RunKey, Path]]:
    """Every complete run under ``runs_root`` as (key, folder), in sorted path order; skips temp folders.

    Both layouts are read: folders with a ``branch=`` component and the older ones without it.
    """
    root = Path(runs_root)
    if not root.is_dir():
        return
    patterns = ["/".join(f"{name}=*" for name in order) + "/" + RUN_RECORD_FILE
                for order in (_KEY_ORDER, _LEGACY_KEY_ORDER)]
    for record in sorted(path for pattern in patterns for path in root.glob(pattern)):
        folder = record.parent
        yield RunKey.from_relative_path(folder.relative_to(root)), folder
