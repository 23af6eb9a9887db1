"""Tracker adapters (ORB-SLAM2, DPVO, DROID-SLAM, VSLAM-LAB passthrough, embedded) and the runner interface."""
from runners.adapters.base import AdapterKind, PreparedRun, SetupError, TrackerAdapter, TrackerSpec
from runners.adapters.registry import adapter_class, make_adapter
from runners.adapters.runner import RunLimits, run_tracker

__all__ = ["AdapterKind", "PreparedRun", "RunLimits", "SetupError", "TrackerAdapter", "TrackerSpec", "adapter_class",
           "make_adapter", "run_tracker"]
