"""Multi-view plane-sweep depth from frames and ground-truth poses (ZNCC over inverse-depth planes), CPU only."""
from __future__ import annotations

from dataclasses import asdict, dataclass
from typing import Any

import cv2
import numpy as np
from scipy.spatial.transform import Rotation, Slerp

from runners.corruptions.depth_errors import MissingDepthError, frame_label

POSE_MAX_GAP_S = 0.05  # ground-truth samples farther than this from a frame time leave that frame without pose


def frame_poses(sequence: Any, max_gap_s: float = POSE_MAX_GAP_S) -> np.ndarray:
    """Camera-to-world 4x4 pose of every frame, interpolated from ground truth (NaN where none is close enough).

    Positions are interpolated linearly and rotations by slerp between the bracketing ground-truth samples.
    """
    trajectory = sequence.groundtruth()
    if trajectory is None:
        raise MissingDepthError(f"sequence {sequence.name!r}: no ground-truth poses, plane sweep needs them")
    stamps = np.asarray(trajectory.timestamps, dtype=np.float64)
    order = np.argsort(stamps)
    stamps = stamps[order]
    poses = np.asarray(trajectory.poses_se3)[order]
    frames = np.asarray(sequence.timestamps, dtype=np.float64)
    result = np.full((len(frames), 4, 4), np.nan)
    if len(stamps) == 1:
        close = np.abs(frames - stamps[0]) <= max_gap_s
        result[close] = poses[0]
        return result
    right = np.clip(np.searchsorted(stamps, frames), 1, len(stamps) - 1)
    left = right - 1
    gap_ok = (frames >= stamps[left] - max_gap_s) & (frames <= stamps[right] + max_gap_s) & \
        (np.minimum(np.abs(frames - stamps[left]), np.abs(frames - stamps[right])) <= max_gap_s)
    slerp = Slerp(stamps, Rotation.from_matrix(poses[:, :3, :3]))
    inside = gap_ok & (frames >= stamps[0]) & (frames <= stamps[-1])
    exact = gap_ok & ~inside  # just outside the ground-truth span: take the nearest sample
    if inside.any():
        t = frames[inside]
        w = ((t - stamps[left[inside]]) / (stamps[right[inside]] - stamps[left[inside]]))[:, None]
        result[inside, :3, 3] = (1 - w) * poses[left[inside], :3, 3] + w * poses[right[inside], :3, 3]
        result[inside, :3, :3] = slerp(t).as_matrix()
        result[inside, 3] = (0, 0, 0, 1)
    for k in np.flatnonzero(exact):
        nearest = left[k] if abs(frames[k] - stamps[left[k]]) <= abs(frames[k] - stamps[right[k]]) else right[k]
        result[k] = poses[nearest]
    return result


@dataclass(frozen=True)
class PlaneSweepParameters:
    """Settings of the plane sweep (all part of the cache key)."""

    scale: float = 0.25               # working resolution relative to the frame
    planes: int = 64                  # fronto-parallel planes, uniform in inverse depth
    depth_min_m: float = 1.0
    depth_max_m: float = 100.0
    window: int = 7                   # ZNCC window side [px at working resolution]
    neighbours_per_side: int = 2      # source frames before and after the reference frame
    min_baseline_m: float = 0.05      # skip neighbours closer than this to the reference camera
    max_frame_offset: int = 300       # farthest neighbour considered [frames] (long enough to bridge stops)
    min_zncc: float = 0.6             # best-plane correlation needed to keep a pixel
    min_texture: float = 4.0          # reference window grey-level std needed to keep a pixel
    min_peak_margin: float = 0.05     # best cost must beat the best cost outside +-2 planes by this much
    min_agreeing_sources: int = 2     # sources whose own best plane must lie within +-2 planes of the winner
    median_size: int = 5              # median filter on inverse depth at working resolution
    undistort: bool = False           # sweep on undistorted frames, resample back (measured worse on TUM fr1)


class PlaneSweepDepth:
    """Depth for sequences without a depth sensor (KITTI) from neighbouring frames with ground-truth poses.

    For each fronto-parallel plane at inverse depth rho in the reference camera, every source frame is warped
    into the reference view by the plane homography H = K (R + t n^T rho) K^-1; the ZNCC cost over a window is
    averaged over the best half of the sources (occlusion robustness); winner-take-all with parabolic sub-plane
    refinement; pixels with weak correlation, little texture, an ambiguous minimum or a boundary plane become
    NaN (sky and textureless regions); a median filter removes speckle; the result is upsampled to full size.
    """

    name = "plane_sweep"

    def __init__(self, **settings: Any) -> None:
        self.settings = PlaneSweepParameters(**settings)
        self._poses: dict[str, np.ndarray] = {}

    def parameters(self) -> dict[str, Any]:
        return {"provider": self.name, **asdict(self.settings)}

    def _poses_of(self, sequence: Any) -> np.ndarray:
        key = f"{sequence.name}:{getattr(sequence, 'root', '')}:{len(sequence.timestamps)}"
        if key not in self._poses:
            self._poses[key] = frame_poses(sequence)
        return self._poses[key]

    def neighbours(self, poses: np.ndarray, frame_index: int) -> list[int]:
        """Source frames: per side the nearest ``neighbours_per_side`` frames at least ``min_baseline_m`` away."""
        s = self.settings
        chosen: list[int] = []
        centre = poses[frame_index, :3, 3]
        for direction in (-1, 1):
            picked = 0
            for offset in range(1, s.max_frame_offset + 1):
                j = frame_index + direction * offset
                if not 0 <= j < len(poses) or picked >= s.neighbours_per_side:
                    break
                if np.isnan(poses[j]).any():
                    continue
                if np.linalg.norm(poses[j, :3, 3] - centre) >= s.min_baseline_m * (picked + 1):
                    chosen.append(j)
                    picked += 1
        return chosen

    def frame_key(self, sequence: Any, frame_index: int) -> str:
        """The source frames this frame's depth is swept from (they change when a sequence is shortened)."""
        poses = self._poses_of(sequence)
        if np.isnan(poses[frame_index]).any():
            return "nopose"
        return "src" + "_".join(str(j) for j in self.neighbours(poses, frame_index))

    def depth(self, sequence: Any, frame_index: int) -> np.ndarray:
        poses = self._poses_of(sequence)
        if np.isnan(poses[frame_index]).any():
            raise MissingDepthError(f"{frame_label(sequence, frame_index)}: no ground-truth pose near this "
                                    f"frame's timestamp, plane sweep cannot run")
        sources = self.neighbours(poses, frame_index)
        if not sources:
            raise MissingDepthError(f"{frame_label(sequence, frame_index)}: no neighbouring frame with a "
                                    f"baseline >= {self.settings.min_baseline_m} m within "
                                    f"{self.settings.max_frame_offset} frames")
        reference = sequence.read_frame(frame_index, "gray")
        images = [sequence.read_frame(j, "gray") for j in sources]
        relative = [np.linalg.inv(poses[j]) @ poses[frame_index] for j in sources]  # reference -> source camera
        intr = sequence.intrinsics
        camera = (intr.fx, intr.fy, intr.cx, intr.cy)
        distortion = tuple(getattr(intr, "distortion", ()) or ())
        if not self.settings.undistort or not any(distortion):
            return sweep(reference, images, relative, camera, self.settings)
        K = _scaled_camera(camera, 1.0)
        dist = np.asarray(distortion, dtype=np.float64)
        reference, images = cv2.undistort(reference, K, dist), [cv2.undistort(img, K, dist) for img in images]
        return redistort_depth(sweep(reference, images, relative, camera, self.settings), K, dist)


def _scaled_camera(camera: tuple[float, float, float, float], scale: float) -> np.ndarray:
    fx, fy, cx, cy = camera
    return np.array([[fx * scale, 0, (cx + 0.5) * scale - 0.5], [0, fy * scale, (cy + 0.5) * scale - 0.5],
                     [0, 0, 1]], dtype=np.float64)


def _box(x: np.ndarray, window: int) -> np.ndarray:
    return cv2.boxFilter(x, -1, (window, window), normalize=True, borderType=cv2.BORDER_REFLECT)


def sweep(reference: np.ndarray, sources: list[np.ndarray], reference_to_source: list[np.ndarray],
          camera: tuple[float, float, float, float], settings: PlaneSweepParameters) -> np.ndarray:
    """Plane-sweep depth [m] of a grey reference image (NaN where rejected), at the reference's full size."""
    s = settings
    full_h, full_w = reference.shape[:2]
    size = (max(8, int(round(full_w * s.scale))), max(8, int(round(full_h * s.scale))))
    ref = cv2.resize(reference, size, interpolation=cv2.INTER_AREA).astype(np.float32)
    srcs = [cv2.resize(img, size, interpolation=cv2.INTER_AREA).astype(np.float32) for img in sources]
    K = _scaled_camera(camera, size[0] / full_w)
    K_inv = np.linalg.inv(K)
    ref_mean = _box(ref, s.window)
    ref_var = np.maximum(_box(ref * ref, s.window) - ref_mean ** 2, 0.0)
    inverse_depths = np.linspace(1.0 / s.depth_max_m, 1.0 / s.depth_min_m, s.planes)
    normal = np.array([[0.0, 0.0, 1.0]])
    costs = np.empty((s.planes, size[1], size[0]), np.float32)
    source_costs = np.empty((len(srcs), s.planes, size[1], size[0]), np.float32)
    keep = max(1, (len(srcs) + 1) // 2)
    ones = np.ones_like(ref)
    for p, rho in enumerate(inverse_depths):
        per_source = []
        for img, T in zip(srcs, reference_to_source):
            H = K @ (T[:3, :3] + T[:3, 3:4] @ normal * rho) @ K_inv
            flags = cv2.INTER_LINEAR | cv2.WARP_INVERSE_MAP
            warped = cv2.warpPerspective(img, H, size, flags=flags, borderMode=cv2.BORDER_CONSTANT, borderValue=0.0)
            inside = cv2.warpPerspective(ones, H, size, flags=flags, borderMode=cv2.BORDER_CONSTANT, borderValue=0.0)
            src_mean = _box(warped, s.window)
            src_var = _box(warped * warped, s.window) - src_mean ** 2
            cov = _box(warped * ref, s.window) - src_mean * ref_mean
            zncc = cov / np.sqrt(np.maximum(ref_var * src_var, 1e-6))
            whole_window_inside = _box(inside, s.window) > 0.999  # (box filters smear NaN, so mask instead)
            per_source.append(np.where(whole_window_inside, 1.0 - np.clip(zncc, -1, 1), 2.0))
        source_costs[:, p] = per_source
        costs[p] = np.sort(source_costs[:, p], axis=0)[:keep].mean(axis=0)
    best = np.argmin(costs, axis=0)
    rows, cols = np.indices(best.shape)
    best_cost = costs[best, rows, cols]
    # ambiguity: the lowest cost outside +-2 planes of the winner
    plane_index = np.arange(s.planes)[:, None, None]
    far_from_best = np.abs(plane_index - best[None]) > 2
    runner_up = np.where(far_from_best, costs, np.inf).min(axis=0)
    lo = np.clip(best - 1, 0, s.planes - 1)
    hi = np.clip(best + 1, 0, s.planes - 1)
    c_lo, c_hi = costs[lo, rows, cols], costs[hi, rows, cols]
    curvature = c_lo + c_hi - 2 * best_cost
    shift = np.where(curvature > 1e-6, 0.5 * (c_lo - c_hi) / np.maximum(curvature, 1e-6), 0.0)
    step = inverse_depths[1] - inverse_depths[0] if s.planes > 1 else 0.0
    inv = inverse_depths[best] + np.clip(shift, -0.5, 0.5) * step
    # multi-view consistency: enough sources must place their own minimum within +-2 planes of the winner
    agreeing = (np.abs(np.argmin(source_costs, axis=1) - best[None]) <= 2).sum(axis=0)
    valid = (agreeing >= min(s.min_agreeing_sources, len(srcs))) & (best_cost <= 1.0 - s.min_zncc) & (np.sqrt(ref_var) >= s.min_texture) & \
        (best > 0) & (best < s.planes - 1) & (runner_up - best_cost >= s.min_peak_margin)
    inv = np.where(valid, inv, 0.0).astype(np.float32)
    if s.median_size > 1:
        filtered = cv2.medianBlur(inv, s.median_size if s.median_size <= 5 else 5)
        valid &= filtered > 0
        inv = np.where(valid, filtered, 0.0).astype(np.float32)
    numerator = cv2.resize(inv, (full_w, full_h), interpolation=cv2.INTER_LINEAR)
    weight = cv2.resize(valid.astype(np.float32), (full_w, full_h), interpolation=cv2.INTER_LINEAR)
    with np.errstate(divide="ignore", invalid="ignore"):
        up_inv = numerator / weight
        depth = np.where(weight > 0.5, 1.0 / up_inv, np.nan)
    depth[~np.isfinite(depth) | (depth <= 0)] = np.nan
    return depth.astype(np.float32)


def redistort_depth(depth: np.ndarray, K: np.ndarray, distortion: np.ndarray) -> np.ndarray:
    """Depth computed on the undistorted image, resampled onto the original (distorted) pixel grid."""
    height, width = depth.shape
    v, u = np.mgrid[:height, :width].astype(np.float32)
    pixels = np.stack([u.ravel(), v.ravel()], axis=1)[:, None, :]
    ideal = cv2.undistortPoints(pixels, K, distortion, P=K).reshape(height, width, 2)
    valid = np.isfinite(depth).astype(np.float32)
    inv = np.where(np.isfinite(depth), 1.0 / depth, 0.0).astype(np.float32)
    num = cv2.remap(inv, ideal[..., 0], ideal[..., 1], cv2.INTER_LINEAR, borderValue=0.0)
    den = cv2.remap(valid, ideal[..., 0], ideal[..., 1], cv2.INTER_LINEAR, borderValue=0.0)
    with np.errstate(divide="ignore", invalid="ignore"):
        out = np.where(den > 0.5, den / num, np.nan)
    out[~np.isfinite(out) | (out <= 0)] = np.nan
    return out.astype(np.float32)
