"""Map a tracker spec to its adapter class."""
from __future__ import annotations

from runners.adapters.base import AdapterKind, TrackerAdapter, TrackerSpec

# Trackers that the live study and notebooks name by ``tracker=`` alone; every other name is an embedded one.
NAMED_TRACKER_KINDS: dict[str, AdapterKind] = {"orbslam3": AdapterKind.ORBSLAM3}


def kind_of_named_tracker(name: str) -> AdapterKind:
    """The adapter of a tracker given only by name (``orbslam3`` -> its adapter, else embedded)."""
    return NAMED_TRACKER_KINDS.get(name, AdapterKind.EMBEDDED)


def adapter_class(kind: AdapterKind | str) -> type[TrackerAdapter]:
    """The adapter class for ``kind`` (imported lazily: each module documents its tracker's installation)."""
    kind = AdapterKind(kind)
    if kind is AdapterKind.ORBSLAM2:
        from runners.adapters.orbslam2 import OrbSlam2Adapter
        return OrbSlam2Adapter
    if kind is AdapterKind.DPVO:
        from runners.adapters.dpvo import DpvoAdapter
        return DpvoAdapter
    if kind is AdapterKind.DROID_SLAM:
        from runners.adapters.droid_slam import DroidSlamAdapter
        return DroidSlamAdapter
    if kind is AdapterKind.ORBSLAM3:
        from runners.adapters.orbslam3 import Orbslam3Adapter
        return Orbslam3Adapter
    if kind is AdapterKind.VSLAMLAB:
        from runners.adapters.vslamlab import VslamlabAdapter
        return VslamlabAdapter
    from runners.adapters.embedded import EmbeddedAdapter
    return EmbeddedAdapter


def make_adapter(spec: TrackerSpec) -> TrackerAdapter:
    """An adapter instance for ``spec``."""
    return adapter_class(spec.kind)(spec)
