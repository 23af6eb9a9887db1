"""Forward-backward checked pyramidal Lucas-Kanade, as sparse_vo follows map points between keyframes."""
from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np


@dataclass(frozen=True)
class FlowParams:
    """Lucas-Kanade's window, pyramid depth and iterations, and the forward-backward disagreement (px) above
    which a track is dropped: a track that does not come back to where it started followed something else. No
    defaults: the tracker's config (``SparseVOConfig.flow_*``) is where they are set."""

    window: int
    levels: int
    iterations: int
    max_forward_backward_px: float

    def lk(self) -> dict:
        return dict(winSize=(self.window, self.window), maxLevel=self.levels,
                    criteria=(cv2.TERM_CRITERIA_EPS | cv2.TERM_CRITERIA_COUNT, self.iterations, 0.03),
                    flags=cv2.OPTFLOW_USE_INITIAL_FLOW)


def checked_flow(previous: np.ndarray, gray: np.ndarray, start: np.ndarray, initial: np.ndarray,
                 params: FlowParams) -> np.ndarray:
    """Positions (N,2) float32 in ``gray`` of the points ``start`` of ``previous``, NaN where a track failed
    (lost, outside the image, or failing the forward-backward check). ``initial`` is the predicted position:
    started there, Lucas-Kanade needs neither a deep pyramid nor a wide window for fast image motion."""
    start = np.ascontiguousarray(start, dtype=np.float32).reshape(-1, 1, 2)
    guess = np.ascontiguousarray(initial, dtype=np.float32).reshape(-1, 1, 2)
    if len(start) == 0:
        return np.zeros((0, 2), np.float32)
    forward, status, _ = cv2.calcOpticalFlowPyrLK(previous, gray, start, guess, **params.lk())
    backward, status_back, _ = cv2.calcOpticalFlowPyrLK(gray, previous, forward, start.copy(), **params.lk())
    error = np.linalg.norm(backward.reshape(-1, 2) - start.reshape(-1, 2), axis=1)
    forward = forward.reshape(-1, 2)
    h, w = gray.shape[:2]
    inside = (forward[:, 0] >= 0) & (forward[:, 0] <= w - 1) & (forward[:, 1] >= 0) & (forward[:, 1] <= h - 1)
    ok = (status.ravel() > 0) & (status_back.ravel() > 0) & (error < params.max_forward_backward_px) & inside
    return np.where(ok[:, None], forward, np.nan).astype(np.float32)
