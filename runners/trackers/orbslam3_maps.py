"""ORB-SLAM3's per-frame states -> maps, gaps and the run's outcome (pure functions, no ORB-SLAM3 needed).

Monocular ORB-SLAM3 starts a new map in its Atlas after a loss; poses of different maps live in different
frames and scales, so every tracked frame carries the id of the map it was tracked in. The bindings do not
expose ORB-SLAM3's map ids, so they are derived from the states: a map begins at a tracked frame that
follows a frame outside any map (never initialised, LOST, re-initialising); RECENTLY_LOST keeps the map
(ORB-SLAM3 relocalises only against the current map), so RECENTLY_LOST -> OK is a gap within one map.

TrackingOutcome (the run-status taxonomy): never tracked -> ``never_initialised`` (the run is EMPTY); tracked and
not tracking at the last frame -> ``lost`` with the frame it was lost at (a failure); else
``tracked_to_end``. Untracked stretches between the first and last tracked frame are gaps.
"""
from __future__ import annotations

from dataclasses import asdict, dataclass, field
from enum import Enum
from typing import Sequence

from runners.trackers import TrackingState

NO_MAP = -1


class OrbState(str, Enum):
    """ORB-SLAM3's ``Tracking::eTrackingState`` names (as ``pyorbslam3.TrackingState``)."""

    SYSTEM_NOT_READY = "SYSTEM_NOT_READY"
    NO_IMAGES_YET = "NO_IMAGES_YET"
    NOT_INITIALIZED = "NOT_INITIALIZED"
    OK = "OK"
    RECENTLY_LOST = "RECENTLY_LOST"
    LOST = "LOST"
    OK_KLT = "OK_KLT"


ORB_TO_PROJECT_STATE: dict[OrbState, TrackingState] = {
    OrbState.SYSTEM_NOT_READY: TrackingState.INIT, OrbState.NO_IMAGES_YET: TrackingState.INIT,
    OrbState.NOT_INITIALIZED: TrackingState.INIT, OrbState.OK: TrackingState.OK,
    OrbState.OK_KLT: TrackingState.OK, OrbState.RECENTLY_LOST: TrackingState.RELOC,
    OrbState.LOST: TrackingState.LOST,
}
TRACKED = frozenset({OrbState.OK, OrbState.OK_KLT})


class TrackingOutcome(str, Enum):
    """How an ORB-SLAM3 run ended (its tracking, not the runner's status nor the run table's verdict)."""

    NEVER_INITIALISED = "never_initialised"
    LOST = "lost"
    TRACKED_TO_END = "tracked_to_end"


class GapKind(str, Enum):
    RECENTLY_LOST = "recently_lost"     # relocalised in the same map afterwards
    NEW_MAP = "new_map"                 # lost, then a new map was initialised


@dataclass(frozen=True)
class Gap:
    first_frame: int
    last_frame: int
    kind: GapKind

    @property
    def n_frames(self) -> int:
        return self.last_frame - self.first_frame + 1


@dataclass
class RunSummary:
    n_frames: int
    n_tracked: int
    n_maps: int
    frames_per_map: dict[int, int]
    longest_map: int | None
    longest_map_frames: int
    coverage: float                     # share of all frames tracked in the longest map
    outcome: TrackingOutcome
    first_tracked_frame: int | None
    lost_at_frame: int | None
    gaps: list[Gap] = field(default_factory=list)

    def as_dict(self) -> dict:
        out = asdict(self)
        out["outcome"] = self.outcome.value
        out["frames_per_map"] = {str(k): v for k, v in self.frames_per_map.items()}
        out["gaps"] = [{"first_frame": g.first_frame, "last_frame": g.last_frame, "kind": g.kind.value}
                       for g in self.gaps]
        return out


class MapCounter:
    """Online map ids: ``step(state)`` -> (map id of this frame, id of a map that just ended or None)."""

    def __init__(self) -> None:
        self.current, self.in_map = NO_MAP, False

    def step(self, state: OrbState) -> tuple[int, int | None]:
        state = OrbState(state)
        if state in TRACKED:
            if not self.in_map:
                self.current, self.in_map = self.current + 1, True
            return self.current, None
        if state is OrbState.RECENTLY_LOST and self.in_map:
            return self.current, None
        ended = self.current if self.in_map else None
        self.in_map = False
        return NO_MAP, ended


def assign_maps(states: Sequence[OrbState]) -> list[int]:
    """Map id of each frame (``NO_MAP`` outside a map; RECENTLY_LOST frames keep their map's id)."""
    counter = MapCounter()
    return [counter.step(state)[0] for state in states]


def _gaps(states: Sequence[OrbState], map_ids: Sequence[int], first: int, last: int) -> list[Gap]:
    gaps, start = [], None
    for index in range(first, last + 1):
        tracked = OrbState(states[index]) in TRACKED
        if not tracked and start is None:
            start = index
        if tracked and start is not None:
            same_map = map_ids[start - 1] == map_ids[index]
            gaps.append(Gap(start, index - 1, GapKind.RECENTLY_LOST if same_map else GapKind.NEW_MAP))
            start = None
    return gaps


def summarize(states: Sequence[OrbState]) -> RunSummary:
    """Maps, coverage, outcome and gaps of one run from its per-frame states."""
    states = [OrbState(s) for s in states]
    map_ids = assign_maps(states)
    tracked = [i for i, s in enumerate(states) if s in TRACKED]
    per_map: dict[int, int] = {}
    for index in tracked:
        per_map[map_ids[index]] = per_map.get(map_ids[index], 0) + 1
    n = len(states)
    if not tracked:
        return RunSummary(n, 0, 0, {}, None, 0, 0.0, TrackingOutcome.NEVER_INITIALISED, None, None)
    longest = max(per_map, key=lambda m: (per_map[m], -m))
    lost_at = tracked[-1] + 1 if tracked[-1] < n - 1 else None
    return RunSummary(n, len(tracked), len(per_map), per_map, longest, per_map[longest],
                      per_map[longest] / n if n else 0.0,
                      TrackingOutcome.LOST if lost_at is not None else TrackingOutcome.TRACKED_TO_END, tracked[0], lost_at,
                      _gaps(states, map_ids, tracked[0], tracked[-1]))


def longest_map_frames(states: Sequence[OrbState], map_ids: Sequence[int]) -> list[int]:
    """Frame indices tracked in the run's longest map (the one a run is scored on; maps are never joined)."""
    longest = summarize(states).longest_map
    return [i for i, (s, m) in enumerate(zip(states, map_ids)) if m == longest and OrbState(s) in TRACKED] \
        if longest is not None else []
