"""The report build's inputs: resolve (and by default fetch) every catalogued input the selected pages need.

``runners.config.resolve_input`` finds each input (argument, environment variable, ``../shared``, verified cache)
and otherwise calls ``runners.fetch.fetch_input``; this module decides which inputs the build needs, turns
the result into the locations the pages are given (parameters and the environment their kernels inherit),
and keeps, per input that is not available, the reason the pages that need it are skipped with.
"""
from __future__ import annotations

import dataclasses
import os
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Iterable

from analysis.site.plan import PageSpec, Requirement
from runners import fetch
from runners.config import ResolvedInput, cache_dir, offline, resolve_input, shared_dir

# Requirement -> (catalogue input, the BuildOptions field that names a local copy of it).
CATALOGUED: dict[Requirement, tuple[str, str]] = {
    Requirement.ARCHIVE: ("archive", "archive"),
    Requirement.KITTI_POSES: ("kitti_poses", "kitti_poses"),
    Requirement.TUM_FR1_XYZ: ("tum_fr1_xyz_head90", "sequences"),
    Requirement.TUM_FR1_XYZ_WHOLE: ("tum_fr1_xyz", "sequences"),
    Requirement.KITTI_07: ("kitti_07_head160", "sequences"),
    Requirement.CORRUPTION_SAMPLES: ("corruption_samples", "corruption_samples"),
}
SEQUENCE_INPUTS = (Requirement.TUM_FR1_XYZ, Requirement.KITTI_07, Requirement.TUM_FR1_XYZ_WHOLE)
LINKED_SEQUENCES = "sequences-linked"  # <cache>/<this>/<name> -> each sequence, when they live in different folders


@dataclass(frozen=True)
class BuildInputs:
    """Per requirement its location (None: not available) and, for those, why (``problems``, the reason alone);
    ``resolved`` per catalogue input."""

    locations: dict[Requirement, str | None]
    problems: dict[Requirement, str]
    resolved: dict[str, ResolvedInput]

    def record(self) -> dict[str, Any]:
        """What the build record (and the landing page) says about the inputs."""
        return {"inputs": {req.value: where for req, where in self.locations.items()},
                "input_problems": {req.value: why for req, why in self.problems.items()},
                "input_origins": {name: r.origin for name, r in self.resolved.items()}}


def needed_requirements(pages: Iterable[PageSpec]) -> set[Requirement]:
    return {requirement for page in pages for requirement in page.requires}


def _sequences_root(paths: list[Path], given: str | None) -> str | None:
    """One folder holding every available sequence (the pages take a ``sequences`` folder and a name)."""
    parents = {p.parent for p in paths}
    if len(parents) == 1:
        return str(parents.pop())
    if not parents:
        return given
    linked = cache_dir() / LINKED_SEQUENCES
    linked.mkdir(parents=True, exist_ok=True)
    for path in paths:
        link = linked / path.name
        if link.is_symlink() or link.exists():
            link.unlink()
        os.symlink(path, link)
    return str(linked)


def resolve_build_inputs(options: Any, needed: set[Requirement], *, log: Any = None) -> tuple[Any, BuildInputs]:
    """Resolve every catalogued input; fetch only what ``needed`` names, and never when ``options.offline`` or
    ``$FOD_OFFLINE`` says so. Returns the options with each found location filled in, and the inputs."""
    no_network = options.offline or offline()
    resolved: dict[str, ResolvedInput] = {}
    locations: dict[Requirement, str | None] = {}
    problems: dict[Requirement, str] = {}
    for requirement, (name, field) in CATALOGUED.items():
        fetcher = None if no_network or requirement not in needed else (
            lambda n, c: fetch.fetch_input(n, c, log=log))
        result = resolve_input(name, getattr(options, field), fetcher=fetcher)
        if result.path is None and not no_network and requirement not in needed and result.origin == "offline":
            result = dataclasses.replace(result, origin="not needed", reason="not fetched: no selected page needs it")
        resolved[name] = result
        locations[requirement] = str(result.path) if result.path is not None else None
        if result.path is None:
            problems[requirement] = result.reason
    sequences = [Path(locations[r]) for r in SEQUENCE_INPUTS if locations[r]]
    root = _sequences_root(sequences, options.sequences)
    locations[Requirement.SEQUENCES] = root if root and Path(root).exists() else None
    shared = shared_dir()
    locations[Requirement.SHARED] = str(shared) if shared is not None else None
    filled = dataclasses.replace(options, archive=locations[Requirement.ARCHIVE],
                                 kitti_poses=locations[Requirement.KITTI_POSES],
                                 sequences=locations[Requirement.SEQUENCES],
                                 corruption_samples=locations[Requirement.CORRUPTION_SAMPLES])
    return filled, BuildInputs(locations, problems, resolved)


def page_input_values(inputs: BuildInputs) -> dict[str, str]:
    """Notebook parameter name -> location, injected into pages that declare it (and the plan does not set)."""
    by_parameter = {"archive": Requirement.ARCHIVE, "kitti_poses": Requirement.KITTI_POSES,
                    "sequences": Requirement.SEQUENCES, "samples": Requirement.CORRUPTION_SAMPLES}
    return {param: inputs.locations[req] for param, req in by_parameter.items() if inputs.locations.get(req)}
