"""Keyframes and map points of the sparse VO (growable arrays; observations live in the keyframes)."""
from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from runners.trackers.features import FrameFeatures


@dataclass
class Keyframe:
    """A keyframe: its frame index, pose T_cw, features and the map point id of each keypoint (-1: none)."""

    frame_index: int
    pose: np.ndarray
    features: FrameFeatures
    point_ids: np.ndarray = field(default=None)  # type: ignore[assignment]

    def __post_init__(self) -> None:
        if self.point_ids is None:
            self.point_ids = np.full(len(self.features), -1, dtype=np.int64)


class PointMap:
    """World points with a representative descriptor and visibility statistics."""

    def __init__(self, capacity: int = 4096):
        self.positions = np.zeros((capacity, 3))
        self.descriptors = np.zeros((capacity, 32), dtype=np.uint8)
        self.alive = np.zeros(capacity, dtype=bool)
        self.n_visible = np.zeros(capacity, dtype=np.int64)
        self.n_found = np.zeros(capacity, dtype=np.int64)
        self.size = 0

    def _grow(self, needed: int) -> None:
        capacity = len(self.positions)
        if self.size + needed <= capacity:
            return
        new_capacity = max(2 * capacity, self.size + needed)
        for name in ("positions", "descriptors", "alive", "n_visible", "n_found"):
            old = getattr(self, name)
            grown = np.zeros((new_capacity,) + old.shape[1:], dtype=old.dtype)
            grown[: self.size] = old[: self.size]
            setattr(self, name, grown)

    def add(self, positions: np.ndarray, descriptors: np.ndarray) -> np.ndarray:
        """Append points; returns their ids."""
        n = len(positions)
        self._grow(n)
        ids = np.arange(self.size, self.size + n)
        self.positions[ids] = positions
        self.descriptors[ids] = descriptors
        self.alive[ids] = True
        self.n_visible[ids] = 1
        self.n_found[ids] = 1
        self.size += n
        return ids

    def kill(self, ids: np.ndarray, keyframes: list[Keyframe]) -> None:
        """Remove points and their observations from the given keyframes."""
        if len(ids) == 0:
            return
        self.alive[ids] = False
        dead = np.zeros(self.size + 1, dtype=bool)  # the last slot stays False: it is what id -1 (no point) reads
        dead[ids] = True
        for keyframe in keyframes:
            keyframe.point_ids[dead[keyframe.point_ids]] = -1

    @property
    def n_alive(self) -> int:
        return int(self.alive[: self.size].sum())


def points_of(keyframes: list[Keyframe], point_map: PointMap) -> np.ndarray:
    """Sorted unique ids of live points observed by any of the keyframes."""
    if not keyframes:
        return np.zeros(0, dtype=np.int64)
    seen = np.zeros(point_map.size + 1, dtype=bool)  # a mark per id instead of sorting them; slot -1: no point
    for kf in keyframes:
        seen[kf.point_ids] = True
    seen[-1] = False
    return np.flatnonzero(seen[:-1] & point_map.alive[:point_map.size])
