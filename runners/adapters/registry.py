"""Map a tracker spec to its adapter class."""
from __future__ import annotations

import importlib

from runners.adapters.base import AdapterKind, TrackerAdapter, TrackerSpec

# Trackers that the live study and notebooks name by ``tracker=`` alone; every other name is an embedded one.
NAMED_TRACKER_KINDS: dict[str, AdapterKind] = {"orbslam3": AdapterKind.ORBSLAM3}


def kind_of_named_tracker(name: str) -> AdapterKind:
    """The adapter of a tracker given only by name (``orbslam3`` -> its adapter, else embedded)."""
    return NAMED_TRACKER_KINDS.get(name, AdapterKind.EMBEDDED)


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


def make_adapter(spec: TrackerSpec) -> TrackerAdapter:
    """An adapter instance for ``spec``."""
    return adapter_class(spec.kind)(spec)
