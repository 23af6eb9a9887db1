"""Map a tracker spec to its adapter class."""
from __future__ import annotations

import importlib

from runners.adapters.base import AdapterKind, TrackerAdapter, TrackerSpec
from runners.errors import ProjectError
from runners.trackers import TrackerName
from runners.validation import known_keys


class UnknownTrackerError(ProjectError, ValueError):
    """A tracker named by name alone that no table row knows (a typo must not become a SETUP_ERROR per run)."""


# Trackers that the live study and notebooks name by ``tracker=`` alone, and their adapters. A new tracker is
# one row here (plus its adapter row below and its implementation); a sweep spec names the kind itself.
NAMED_TRACKER_KINDS: dict[str, AdapterKind] = {
    **{name.value: AdapterKind.EMBEDDED for name in TrackerName},
    "orbslam3": AdapterKind.ORBSLAM3,
}


def kind_of_named_tracker(name: str) -> AdapterKind:
    """The adapter of a tracker given only by name; an unknown name is refused, naming the known ones."""
    try:
        return NAMED_TRACKER_KINDS[name]
    except KeyError:
        raise UnknownTrackerError(f"unknown tracker {name!r}; known: {sorted(NAMED_TRACKER_KINDS)}") from None


# Each kind's adapter, imported lazily (each module documents its tracker's installation): kind -> (module, class).
ADAPTERS: dict[AdapterKind, tuple[str, str]] = {
    AdapterKind.EMBEDDED: ("runners.adapters.embedded", "EmbeddedAdapter"),
    AdapterKind.ORBSLAM2: ("runners.adapters.orbslam2", "OrbSlam2Adapter"),
    AdapterKind.ORBSLAM3: ("runners.adapters.orbslam3", "Orbslam3Adapter"),
    AdapterKind.DPVO: ("runners.adapters.dpvo", "DpvoAdapter"),
    AdapterKind.DROID_SLAM: ("runners.adapters.droid_slam", "DroidSlamAdapter"),
    AdapterKind.VSLAMLAB: ("runners.adapters.vslamlab", "VslamlabAdapter"),
}


def adapter_class(kind: AdapterKind | str) -> type[TrackerAdapter]:
    """The adapter class for ``kind``; an unknown kind is a ValueError naming the known ones, never a fallback."""
    module, name = ADAPTERS[AdapterKind(kind)]
    return getattr(importlib.import_module(module), name)


def check_tracker_options(spec: TrackerSpec, origin: str = "") -> TrackerSpec:
    """``spec`` whose option names are all its adapter's (``accepted_options``); a typo (``max_frame``) is a
    ``ParameterError`` listing the accepted names, never an ignored option and a full-length run."""
    accepted = adapter_class(spec.kind).accepted_options
    known_keys(f"tracker {spec.name!r} options", dict(spec.options), accepted, origin)
    return spec


def make_adapter(spec: TrackerSpec) -> TrackerAdapter:
    """An adapter instance for ``spec``."""
    return adapter_class(spec.kind)(spec)
