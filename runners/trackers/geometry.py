"""Pinhole camera and rigid-pose helpers shared by the embedded trackers (poses are 4x4 T_cw)."""
from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np

from runners.sequence_io import Intrinsics


@dataclass(frozen=True)
class PinholeCamera(Intrinsics):
    """A sequence's intrinsics (pinhole plus optional OpenCV distortion) with what the trackers compute from them."""

    @classmethod
    def of(cls, intrinsics: Intrinsics) -> "PinholeCamera":
        """The camera of a sequence's intrinsics (same values, as floats/ints)."""
        return cls(float(intrinsics.fx), float(intrinsics.fy), float(intrinsics.cx), float(intrinsics.cy),
                   int(intrinsics.width), int(intrinsics.height),
                   tuple(float(c) for c in (intrinsics.distortion or ())))

    @property
    def K(self) -> np.ndarray:
        return self.matrix()

    @property
    def has_distortion(self) -> bool:
        return any(abs(c) > 0.0 for c in self.distortion)

    def undistort_points(self, pixels: np.ndarray) -> np.ndarray:
        """Map distorted pixel coordinates (N,2) to ideal pinhole pixel coordinates."""
        if not self.has_distortion or len(pixels) == 0:
            return pixels.astype(np.float64)
        und = cv2.undistortPoints(pixels.reshape(-1, 1, 2).astype(np.float64), self.K,
                                  np.asarray(self.distortion, dtype=np.float64), P=self.K)
        return und.reshape(-1, 2)

    def project(self, points_cam: np.ndarray) -> np.ndarray:
        """Project camera-frame points (N,3) to pixels (N,2)."""
        z = points_cam[:, 2]
        return np.stack([self.fx * points_cam[:, 0] / z + self.cx,
                         self.fy * points_cam[:, 1] / z + self.cy], axis=1)


def make_pose(rotation: np.ndarray, translation: np.ndarray) -> np.ndarray:
    pose = np.eye(4)
    pose[:3, :3] = rotation
    pose[:3, 3] = np.asarray(translation).reshape(3)
    return pose


def invert_pose(pose: np.ndarray) -> np.ndarray:
    rotation = pose[:3, :3]
    return make_pose(rotation.T, -rotation.T @ pose[:3, 3])


def transform_points(pose: np.ndarray, points: np.ndarray) -> np.ndarray:
    """Apply a 4x4 pose to (N,3) points."""
    return points @ pose[:3, :3].T + pose[:3, 3]


def pose_to_rvec_tvec(pose: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    rvec, _ = cv2.Rodrigues(pose[:3, :3])
    return rvec.reshape(3, 1), pose[:3, 3].reshape(3, 1).copy()


def rvec_tvec_to_pose(rvec: np.ndarray, tvec: np.ndarray) -> np.ndarray:
    rotation, _ = cv2.Rodrigues(np.asarray(rvec, dtype=np.float64).reshape(3, 1))
    return make_pose(rotation, np.asarray(tvec, dtype=np.float64).reshape(3))


def fundamental_matrix(pose_a: np.ndarray, pose_b: np.ndarray, camera: PinholeCamera) -> np.ndarray:
    """F of two T_cw poses, x_b^T F x_a = 0 for ideal pixels: the epipolar line in b of each pixel of a is F x_a."""
    relative = pose_b @ invert_pose(pose_a)
    R, t = relative[:3, :3], relative[:3, 3]
    tx = np.array([[0, -t[2], t[1]], [t[2], 0, -t[0]], [-t[1], t[0], 0]])
    Kinv = np.linalg.inv(camera.K)
    return Kinv.T @ tx @ R @ Kinv


def triangulate(pose_a: np.ndarray, pose_b: np.ndarray, camera: PinholeCamera,
                pixels_a: np.ndarray, pixels_b: np.ndarray) -> np.ndarray:
    """Linear triangulation of pixel correspondences seen from two T_cw poses; world points (N,3)."""
    K = camera.K
    homog = cv2.triangulatePoints(K @ pose_a[:3], K @ pose_b[:3],
                                  pixels_a.T.astype(np.float64), pixels_b.T.astype(np.float64))
    w = homog[3]
    w = np.where(np.abs(w) < 1e-12, 1e-12, w)
    return (homog[:3] / w).T


def parallax_degrees(center_a: np.ndarray, center_b: np.ndarray, points: np.ndarray) -> np.ndarray:
    """Angle (deg) between the two viewing rays of each world point."""
    ray_a = points - center_a
    ray_b = points - center_b
    cos = np.sum(ray_a * ray_b, axis=1) / (np.linalg.norm(ray_a, axis=1) * np.linalg.norm(ray_b, axis=1) + 1e-12)
    return np.degrees(np.arccos(np.clip(cos, -1.0, 1.0)))


def camera_center(pose: np.ndarray) -> np.ndarray:
    return -pose[:3, :3].T @ pose[:3, 3]


def essential_motion(E: np.ndarray, camera: PinholeCamera, pixels_a: np.ndarray, pixels_b: np.ndarray,
                     inlier: np.ndarray, n_check: int = 100) -> tuple[np.ndarray, np.ndarray]:
    """The relative motion (R, unit t) of ``E``'s four decompositions that puts the most of (up to ``n_check``
    evenly spread) inliers in front of both cameras.

    Why not ``cv2.recoverPose``: it triangulates every correspondence under all four candidates, while the caller
    triangulates every correspondence under the chosen one anyway (for depths and parallax); the cheirality vote
    needs only a sample, and only the signs of the two depths, which the two-ray least squares gives in closed
    form (``_ray_depths``). On the KITTI 07 head recoverPose was a sixth of flow_vo's time after its flow was
    made cheaper (0.4.0)."""
    R1, R2, t = cv2.decomposeEssentialMat(E)
    index = np.flatnonzero(inlier)
    if len(index) > n_check:
        index = index[np.arange(n_check) * (len(index) - 1) // (n_check - 1)]
    rays_a, rays_b = _rays(camera, pixels_a[index]), _rays(camera, pixels_b[index])
    candidates = ((R1, t.ravel()), (R1, -t.ravel()), (R2, t.ravel()), (R2, -t.ravel()))
    in_front = []
    for R in (R1, R2):  # the depths are linear in t: -t negates both exactly, so one solve per rotation
        depths = _ray_depths(R, t.ravel(), rays_a, rays_b)
        in_front += [int(np.sum(np.all(depths > 0, axis=1))), int(np.sum(np.all(depths < 0, axis=1)))]
    return candidates[int(np.argmax(in_front))]


def two_view_depths(R: np.ndarray, t: np.ndarray, camera: PinholeCamera, pixels_a: np.ndarray,
                    pixels_b: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Depths (d_a, d_b) of each correspondence in both cameras of the motion (R, t) from a to b, and the angle
    (deg) between its two viewing rays. Why not ``triangulate``: the two-ray least squares is closed form, so
    the depths, the cheirality and the parallax come from one vectorised pass; on the 192x144 courtyard the
    DLT and the work around it were a sixth of flow_vo's frame (0.5.0)."""
    rays_a, rays_b = _rays(camera, pixels_a), _rays(camera, pixels_b)
    depths = _ray_depths(R, t, rays_a, rays_b)
    back = rays_b @ R  # the rays of b in a's frame (R^T rays_b, row-wise)
    cos = np.sum(rays_a * back, axis=1) / (np.linalg.norm(rays_a, axis=1) * np.linalg.norm(back, axis=1))
    return depths[:, 0], depths[:, 1], np.degrees(np.arccos(np.clip(cos, -1.0, 1.0)))


def _rays(camera: PinholeCamera, pixels: np.ndarray) -> np.ndarray:
    """z = 1 viewing rays (N,3) of ideal pixels: K^-1 [u v 1] written out (no inverse per call)."""
    rays = np.ones((len(pixels), 3))
    rays[:, 0] = (pixels[:, 0] - camera.cx) / camera.fx
    rays[:, 1] = (pixels[:, 1] - camera.cy) / camera.fy
    return rays


def _ray_depths(R: np.ndarray, t: np.ndarray, rays_a: np.ndarray, rays_b: np.ndarray) -> np.ndarray:
    """(N,2) depths (d_a, d_b) minimising |d_b rays_b - (d_a R rays_a + t)|: where each point lies on its two rays
    (z = 1 rays, so these are the depths in each camera)."""
    u = rays_a @ R.T
    uu, vv, uv = np.sum(u * u, axis=1), np.sum(rays_b * rays_b, axis=1), np.sum(u * rays_b, axis=1)
    ut, vt = u @ t, rays_b @ t
    with np.errstate(divide="ignore", invalid="ignore"):
        det = uu * vv - uv ** 2
        return np.stack([(uv * vt - ut * vv) / det, (uu * vt - uv * ut) / det], axis=1)
