"""Semi-dense optical-flow monocular VO that never stops (the silent-drift behaviour)."""
from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np

from runners.trackers import TrackingState
from runners.trackers.geometry import (
    PinholeCamera,
    essential_motion,
    invert_pose,
    make_pose,
    two_view_depths,
)
from runners.trackers.health import ratio
from runners.trackers.seeded import EssentialMethod, find_essential, frame_rng
from runners.trackers.trajectory_writer import FrameRecord


@dataclass
class FlowVOConfig:
    """Parameters of the flow VO (all overridable from ``--config JSON``)."""

    max_corners: int = 1000  # 0.4.0: was 1500 (Lucas-Kanade's cost grows with the tracks)
    corner_quality: float = 0.005
    corner_min_distance: int = 8
    redetect_ratio: float = 0.8  # 0.5.0: top up below this share of the last top-up (was: below 800 tracks)
    detect_halve_at: int = 640  # 0.5.0: corners are found on the frame halved while it is at least this wide
    lk_window: int = 9  # 0.4.0: was 21; Lucas-Kanade's cost grows with the window's area
    lk_levels: int = 2  # 0.5.0: was 3
    lk_iterations: int = 5  # 0.5.0: was 10, 0.3.0: 20
    backward_levels: int = 2  # 0.5.0: the backward check starts from where the track was (was: from its forward position)
    forward_backward_max_px: float = 1.0
    min_flow_px: float = 1.0
    ransac_threshold_px: float = 0.5  # 0.4.0: was 1.0 (MAGSAC++'s bound on the residual scale)
    ransac_max_iterations: int = 100  # 0.5.0: was 300 (MAGSAC++ stops well before 100 on tracked frames; noise frames ran to the cap)
    essential_method: str = EssentialMethod.USAC_MAGSAC_LEAN.value  # 0.5.0: was USAC_MAGSAC, 0.3.0: RANSAC
    min_inliers: int = 40
    min_inlier_ratio: float = 0.3
    min_scale_tracks: int = 15
    max_scale_change: float = 3.0
    min_parallax_deg: float = 0.5
    seeded_ransac: bool = True  # the seed orders RANSAC's correspondences (False: OpenCV's fixed draws)


def _scale_motion(relative: np.ndarray, factor: float) -> np.ndarray:
    """Relative motion scaled along its geodesic by ``factor`` (first-order: rotation vector and translation)."""
    rvec, _ = cv2.Rodrigues(relative[:3, :3])
    rotation, _ = cv2.Rodrigues(rvec * factor)
    return make_pose(rotation, relative[:3, 3] * factor)


def _disc(radius: int) -> np.ndarray:
    """The filled ``cv2.circle`` of ``radius`` around the centre of a (2r+1)^2 patch, as a 0/1 kernel."""
    disc = np.zeros((2 * radius + 1, 2 * radius + 1), np.uint8)
    cv2.circle(disc, (radius, radius), radius, 1, -1)
    return disc


def _exclusion_mask(shape: tuple[int, int], points: np.ndarray, radius: int) -> np.ndarray:
    """255 except a filled disc of ``radius`` around each point (truncated to its pixel): where no new corner may
    be detected. One dilation of the points by the disc instead of a ``cv2.circle`` per point: a filled circle
    at integer centre is the same disc shifted (the kernel is symmetric), so the mask is the same pixel for pixel;
    points outside the image (never the case for tracks that passed the inside check) take the per-point path."""
    mask = np.full(shape, 255, dtype=np.uint8)
    if len(points) == 0:
        return mask
    cols, rows = points[:, 0].astype(np.int64), points[:, 1].astype(np.int64)
    if radius < 0 or cols.min() < 0 or rows.min() < 0 or cols.max() >= shape[1] or rows.max() >= shape[0]:
        for x, y in points:
            cv2.circle(mask, (int(x), int(y)), radius, 0, -1)
        return mask
    seeds = np.zeros(shape, dtype=np.uint8)
    seeds[rows, cols] = 1
    mask[cv2.dilate(seeds, _disc(radius)) > 0] = 0
    return mask


class FlowVO:
    """Frame-by-frame flow VO; returns a pose for every frame.

    Corners spread by a minimum distance are tracked frame to frame with pyramidal Lucas-Kanade
    (forward-backward checked); the motion from the reference frame comes from the essential matrix,
    its scale from the depths of tracks triangulated in the previous pair (falling back to a
    constant-speed prior); when flow or geometry is degenerate the constant-velocity motion model
    gives the pose (state MOTION_MODEL).
    CLI: ``python -m runners.trackers.flow_vo --sequence DIR --out DIR [--max-frames N] [--seed S]``."""

    name = "flow_vo"

    def __init__(self, camera: PinholeCamera, config: FlowVOConfig | None = None, seed: int = 0):
        self.camera = camera
        self.config = config or FlowVOConfig()
        self.seed = seed
        self._rng = frame_rng(seed, 0) if self.config.seeded_ransac else None
        self._records: list[FrameRecord] = []
        self._previous_gray: np.ndarray | None = None
        self._tracks = np.zeros((0, 2), np.float32)      # raw pixel positions in the previous frame
        self._ref_pixels = np.zeros((0, 2))              # undistorted positions in the reference frame
        self._ref_depth = np.zeros(0)                    # depth in the reference camera (NaN: unknown)
        self._ref_pose = np.eye(4)                       # T_cw of the reference frame
        self._ref_index = 0
        self._last_pose = np.eye(4)
        self._velocity: np.ndarray | None = None          # per-frame relative motion T_cw(k) T_cw(k-1)^-1
        self._candidates = 0                              # corners given to the last essential-matrix RANSAC
        self._topped_up = 0                               # tracks right after the last top-up

    # ------------------------------------------------------------------ public
    def process(self, frame_index: int, timestamp: float, gray: np.ndarray) -> FrameRecord:
        self._rng = frame_rng(self.seed, frame_index) if self.config.seeded_ransac else None  # RANSAC draws
        if self._previous_gray is None:
            self._reset_reference(gray, frame_index, np.eye(4), None)
            record = FrameRecord(frame_index, timestamp, TrackingState.OK, 0, len(self._tracks), True,
                                 np.eye(4))
            self._records.append(record)
            self._previous_gray = gray
            return record
        alive = self._track_flow(gray)
        survival = ratio(int(alive.sum()), len(alive))
        self._candidates = 0
        pose, state, n_inliers, depth = self._estimate(frame_index, alive)
        health = (self._candidates or None, ratio(n_inliers, self._candidates), survival)
        if state == TrackingState.MOTION_MODEL:
            pose = (self._velocity if self._velocity is not None else np.eye(4)) @ self._last_pose
            self._reset_reference(gray, frame_index, pose, None)
        elif state == TrackingState.OK:
            n_frames = frame_index - self._ref_index
            self._velocity = _scale_motion(pose @ invert_pose(self._ref_pose), 1.0 / max(n_frames, 1))
            self._reset_reference(gray, frame_index, pose, depth)
        else:  # INIT: too little flow since the reference, keep it and extrapolate
            pose = (self._velocity if self._velocity is not None else np.eye(4)) @ self._last_pose
            state = TrackingState.MOTION_MODEL
        self._last_pose = pose
        self._previous_gray = gray
        record = FrameRecord(frame_index, timestamp, state, n_inliers, len(self._tracks), False,
                             invert_pose(pose), *health)
        self._records.append(record)
        return record

    def records(self) -> list[FrameRecord]:
        return list(self._records)

    # ------------------------------------------------------------------ flow
    def _track_flow(self, gray: np.ndarray) -> np.ndarray:
        """Track corners previous -> current; drop those failing the forward-backward check."""
        c = self.config
        if len(self._tracks) == 0:
            return np.zeros(0, dtype=bool)
        params = dict(winSize=(c.lk_window, c.lk_window), maxLevel=c.lk_levels,
                      criteria=(cv2.TERM_CRITERIA_EPS | cv2.TERM_CRITERIA_COUNT, c.lk_iterations, 0.03))
        forward, status, _ = cv2.calcOpticalFlowPyrLK(self._previous_gray, gray, self._tracks, None, **params)
        inside = (forward[..., 0] >= 0) & (forward[..., 0] < self.camera.width) \
            & (forward[..., 1] >= 0) & (forward[..., 1] < self.camera.height)
        candidate = (status.ravel() > 0) & inside.ravel()
        # the backward check only for tracks that can survive: Lucas-Kanade tracks every point on its own (the
        # pyramids do not depend on the points), so the subset gets the same backward positions and statuses
        backward, status_back = self._tracks.copy(), np.zeros_like(status)
        if candidate.any():
            back, back_status, _ = cv2.calcOpticalFlowPyrLK(
                gray, self._previous_gray, forward[candidate], self._tracks[candidate].copy(),
                **dict(params, maxLevel=c.backward_levels), flags=cv2.OPTFLOW_USE_INITIAL_FLOW)
            backward[candidate], status_back[candidate] = back, back_status
        error = np.linalg.norm(backward.reshape(-1, 2) - self._tracks.reshape(-1, 2), axis=1)
        alive = candidate & (status_back.ravel() > 0) & (error < c.forward_backward_max_px)
        self._tracks = forward[alive].reshape(-1, 1, 2)
        self._ref_pixels = self._ref_pixels[alive]
        self._ref_depth = self._ref_depth[alive]
        return alive

    def _reset_reference(self, gray: np.ndarray, index: int, pose: np.ndarray, depth: np.ndarray | None) -> None:
        """Make the current frame the reference; top the corners up to ``max_corners`` once the tracks fell below
        ``redetect_ratio`` of the last top-up. Relative, not a fixed count: how many corners fit depends on the frame
        size: a fixed 800 (of 1000) meant a detection on every 192x144 frame, where about 250 fit; where 1000 fit,
        the two rules agree."""
        c = self.config
        self._ref_pose, self._ref_index = pose, index
        self._ref_pixels = self.camera.undistort_points(self._tracks.reshape(-1, 2))
        self._ref_depth = depth if depth is not None else np.full(len(self._tracks), np.nan)
        if self._topped_up and len(self._tracks) >= c.redetect_ratio * self._topped_up:
            return
        corners = self._detect(gray, c.max_corners - len(self._tracks))
        if corners is None:
            self._topped_up = len(self._tracks)
            return
        self._tracks = np.concatenate([self._tracks.reshape(-1, 1, 2), corners]).astype(np.float32)
        self._ref_pixels = np.concatenate([self._ref_pixels, self.camera.undistort_points(corners.reshape(-1, 2))])
        self._ref_depth = np.concatenate([self._ref_depth, np.full(len(corners), np.nan)])
        self._topped_up = len(self._tracks)

    def _detect(self, gray: np.ndarray, n_corners: int) -> np.ndarray | None:
        """New Shi-Tomasi corners away from the live tracks, as (N,1,2) full-resolution float32 pixels.

        On frames at least ``detect_halve_at`` wide the corners are found on a ``cv2.pyrDown`` copy (halved while it
        is that wide) and scaled back: the minimum-eigenvalue map costs the same per pixel whatever is asked of it, a
        quarter of the frame's pixels finds the same corners at the detection scale, and Lucas-Kanade tracks each
        from its patch at full resolution. On the KITTI head (1226 px wide) detection was a quarter of the
        tracker's time (0.4.0); 0.5.0 also halves 640 px frames (TUM), where it was a sixth."""
        c = self.config
        factor, small = 1, gray
        while small.shape[1] >= c.detect_halve_at:
            small, factor = cv2.pyrDown(small), factor * 2
        mask = _exclusion_mask(small.shape, self._tracks.reshape(-1, 2) / factor, max(1, c.corner_min_distance // factor))
        corners = cv2.goodFeaturesToTrack(small, n_corners, c.corner_quality, max(1, c.corner_min_distance // factor),
                                          mask=mask)
        if corners is None:
            return None
        return ((corners.astype(np.float32) + 0.5) * factor - 0.5).reshape(-1, 1, 2)

    # ------------------------------------------------------------------ geometry
    def _estimate(self, index: int, alive: np.ndarray) -> tuple[np.ndarray | None, TrackingState, int, np.ndarray | None]:
        """Pose of the current frame from the reference, or the reason it cannot be measured."""
        c = self.config
        current = self.camera.undistort_points(self._tracks.reshape(-1, 2))
        if len(current) < c.min_inliers:
            return None, TrackingState.MOTION_MODEL, 0, None
        flow = np.median(np.linalg.norm(current - self._ref_pixels, axis=1))
        if flow < c.min_flow_px:
            return None, TrackingState.INIT, 0, None
        K = self.camera.K
        self._candidates = len(current)
        try:
            E, mask = find_essential(self._rng, self._ref_pixels, current, K, 0.999, c.ransac_threshold_px,
                                     c.ransac_max_iterations, c.essential_method)
            if E is None or E.shape != (3, 3):
                return None, TrackingState.MOTION_MODEL, 0, None
            R, t = essential_motion(E, self.camera, self._ref_pixels, current, mask.ravel() > 0)
        except cv2.error:  # degenerate correspondences: no geometry from this pair
            return None, TrackingState.MOTION_MODEL, 0, None
        depth_ref_unit, depth_cur_unit, parallax = two_view_depths(R, t.ravel(), self.camera, self._ref_pixels,
                                                                   current)
        # recoverPose's mask: RANSAC inliers in front of both cameras, nearer than its distanceThresh (1e7)
        inlier = (mask.ravel() > 0) & (depth_ref_unit > 0) & (depth_cur_unit > 0) & (depth_ref_unit < 1e7) \
            & (depth_cur_unit < 1e7)
        n_good = int(inlier.sum())
        if n_good < c.min_inliers or n_good < c.min_inlier_ratio * len(current):
            return None, TrackingState.MOTION_MODEL, n_good, None
        valid = inlier & (parallax > c.min_parallax_deg)  # inlier: in front of both cameras already
        prior = self._prior_scale(index)
        common = valid & np.isfinite(self._ref_depth) & (self._ref_depth > 0)
        if common.sum() >= c.min_scale_tracks:
            scale = float(np.median(self._ref_depth[common] / depth_ref_unit[common]))
            if prior is not None and not (prior / c.max_scale_change <= scale <= prior * c.max_scale_change):
                scale = prior
        else:
            scale = prior if prior is not None else 1.0
        relative = make_pose(R, t.ravel() * scale)
        depth = np.where(valid, depth_cur_unit * scale, np.nan)
        return relative @ self._ref_pose, TrackingState.OK, int(n_good), depth

    def _prior_scale(self, index: int) -> float | None:
        """Constant-speed prior: last per-frame translation times the frames since the reference."""
        if self._velocity is None:
            return None
        speed = float(np.linalg.norm(self._velocity[:3, 3]))
        return speed * (index - self._ref_index) if speed > 0 else None


def main(argv: list[str] | None = None) -> int:
    from runners.trackers.tracker_cli import run_cli
    return run_cli(argv, FlowVO, FlowVOConfig, "Semi-dense optical-flow VO (never stops; silent drift).")


if __name__ == "__main__":
    raise SystemExit(main())
