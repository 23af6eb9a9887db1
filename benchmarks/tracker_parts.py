"""The named parts of an embedded tracker's CPU time, for ``tracker_probe.py --components`` and the profile bench.

A module of its own, without side effects: the probe sets thread variables when imported, the bench and its tests
only need the names and the timers."""
from __future__ import annotations

import time

# tracker -> part -> (where, attribute): the parts of its CPU time that ``--components`` reports (the profile bench,
# ``bench_sparse_vo_profile.py``). "extractor": the tracker's feature extractor; "class": a method of the tracker
# class; "module": a function the tracker module calls by its own global name. A part called inside another timed
# part counts for the outer one, so the parts never overlap and the rest of the run is what none of them took.
EXTRACTION = "ORB extraction"  # timed on every probe run (its share sets the versions bench's ceiling)
COMPONENTS = {"sparse_vo": {EXTRACTION: ("extractor", "extract"),
                            "initialisation": ("class", "_initialise"),
                            "bundle adjustment": ("module", "local_bundle_adjustment"),
                            "triangulation": ("class", "_triangulate_new"),
                            "optical flow": ("module", "checked_flow"),
                            "PnP": ("class", "_pnp"),
                            "projection matching": ("module", "match_by_projection")}}


class PartTimers:
    """CPU seconds per named part of a run, exclusive: while one timed part runs, the parts it calls are not timed
    again (their time is the outer part's), so the totals add up to at most the run's own CPU seconds."""

    def __init__(self):
        self.totals: dict[str, float] = {}
        self._running = False

    def wrap(self, label: str, function):
        def timed(*args, **kwargs):
            if self._running:
                return function(*args, **kwargs)
            self._running, started = True, time.process_time()
            try:
                return function(*args, **kwargs)
            finally:
                self.totals[label] = self.totals.get(label, 0.0) + time.process_time() - started
                self._running = False
        return timed


def time_parts(timers: PartTimers, module, tracker_cls, parts: dict[str, tuple[str, str]]) -> None:
    """Put a timer around every class method and module function of ``parts`` (once per process); a part this
    version of the tracker does not have is left out."""
    owners = {"class": tracker_cls, "module": module}
    for label, (where, attribute) in parts.items():
        owner = owners.get(where)
        if owner is not None and callable(getattr(owner, attribute, None)):
            setattr(owner, attribute, timers.wrap(label, getattr(owner, attribute)))


def time_extractor(timers: PartTimers, tracker) -> None:
    """The tracker's feature extractor (sparse_vo's ``extractor``, in every version), timed per instance: the share
    no other change can remove, so the bench can print the speed-up ceiling it sets."""
    extractor = getattr(tracker, "extractor", None)
    if extractor is not None:
        extractor.extract = timers.wrap(EXTRACTION, extractor.extract)
