"""Sparse keyframe monocular VO on grid-bucketed ORB features that declares LOST when support collapses.

Since 0.6.0 the frames between keyframes are placed from the map points followed by optical flow (no ORB
extraction, the largest per-frame cost); descriptors still make every keyframe, track every frame the flow cannot
place, and decide LOST and relocalisation."""
from __future__ import annotations

from dataclasses import dataclass, replace

import cv2
import numpy as np

from runners.trackers import TrackingState
from runners.trackers.bundle_adjustment import local_bundle_adjustment
from runners.trackers.features import (
    FrameFeatures,
    GridOrbExtractor,
    best_unique_pairs,
    hamming_pairs,
    match_along_epipolar,
    match_brute_force,
    match_by_projection,
    stratified_subset,
)
from runners.trackers.geometry import (
    PinholeCamera,
    camera_center,
    fundamental_matrix,
    invert_pose,
    make_pose,
    parallax_degrees,
    pose_to_rvec_tvec,
    rvec_tvec_to_pose,
    transform_points,
    triangulate,
)
from runners.trackers.health import ratio
from runners.trackers.local_map import Keyframe, PointMap, points_of
from runners.trackers.optical_flow import FlowParams, checked_flow
from runners.trackers.seeded import find_essential, frame_rng, solve_pnp_ransac
from runners.trackers.sparse_vo_config import SparseVOConfig
from runners.trackers.trajectory_writer import FrameRecord

# cells of the flow's subset hold about this many followed points: few enough to keep the layout, enough for a cell's
# share of them to round to something other than its one point
_FLOW_POINTS_PER_CELL = 8


@dataclass
class _Tracked:
    reference: Keyframe
    relative: np.ndarray  # T_cw(frame) @ inv(T_cw(reference)): the frame pose follows its keyframe


@dataclass
class _FlowSeed:
    """Where optical flow starts: the last tracked frame, its map points' image positions and their ids."""

    gray: np.ndarray
    image_pixels: np.ndarray  # (N,2) float32
    point_ids: np.ndarray
    share: float = 1.0        # the part of the frame's map points followed (``flow_max_points``)


@dataclass
class _FlowHandoff:
    """A flow pose that needs a keyframe: the descriptor pass starts from it and from the flow positions."""

    pose: np.ndarray
    point_ids: np.ndarray
    pixels: np.ndarray  # (N,2) undistorted


class SparseVO:
    """Frame-by-frame sparse VO; ``process`` one grayscale frame at a time, then ``records()``.

    Pipeline: essential-matrix initialisation with a parallax check (frames buffered meanwhile get a
    pose by PnP afterwards), PnP tracking against the points of the last keyframes (projection-guided
    matching, RANSAC, LM refinement), keyframe insertion with triangulation of new points and windowed
    bundle adjustment, and after LOST a relocalisation attempt (global matching + PnP) on every frame. Between
    keyframes (once the map has ``flow_min_keyframes``) a frame is placed by PnP on the map points Lucas-Kanade
    followed from the previous frame; a frame that would make a keyframe, or that the flow cannot place, takes
    the descriptor path above.
    CLI: ``python -m runners.trackers.sparse_vo --sequence DIR --out DIR [--max-frames N] [--seed S]``."""

    name = "sparse_vo"

    def __init__(self, camera: PinholeCamera, config: SparseVOConfig | None = None, seed: int = 0):
        self.camera = camera
        self.config = config or SparseVOConfig()
        self.seed = seed
        self._rng = frame_rng(seed, 0) if self.config.seeded_ransac else None
        c = self.config
        self.extractor = GridOrbExtractor(c.n_features, c.n_levels, c.scale_factor, c.fast_threshold,
                                          c.cell_size, min_fast_threshold=c.min_fast_threshold)
        self.point_map = PointMap()
        self.keyframes: list[Keyframe] = []
        self.state = TrackingState.INIT
        self._records: list[FrameRecord] = []
        self._tracked: dict[int, _Tracked] = {}
        self._init_frames: list[tuple[int, FrameFeatures]] = []
        self._init_search: tuple[int, np.ndarray] | None = None  # (reference frame, where its keypoints were last)
        self._last_pose: np.ndarray | None = None
        self._velocity = np.eye(4)
        self._frames_since_keyframe = 0
        self._pnp_candidates = 0  # correspondences of the last PnP attempt (the inlier ratio's denominator)
        self._flow: _FlowSeed | None = None
        self._flow_params = FlowParams(c.flow_window, c.flow_levels, c.flow_iterations, c.flow_max_fb_px)
        self._last_observations = (np.zeros(0, np.int64), np.zeros(0, np.int64))  # tracked frame's (kps, ids)

    # ------------------------------------------------------------------ public
    def process(self, frame_index: int, timestamp: float, gray: np.ndarray) -> FrameRecord:
        self._rng = frame_rng(self.seed, frame_index) if self.config.seeded_ransac else None  # RANSAC draws
        record, handoff = None, None
        if self.state == TrackingState.OK and self._flow is not None \
                and len(self.keyframes) >= self.config.flow_min_keyframes:
            record, handoff = self._track_by_flow(frame_index, timestamp, gray)
        if record is None:
            features = self.extractor.extract(gray, self.camera)
            if self.state == TrackingState.INIT:
                record = self._initialise(frame_index, timestamp, features)
            elif self.state in (TrackingState.OK, TrackingState.RELOC):
                record = self._track(frame_index, timestamp, features, handoff)
            else:
                record = self._relocalise(frame_index, timestamp, features)
            self._seed_flow(gray, features)
        self._records.append(record)
        return record

    def records(self) -> list[FrameRecord]:
        """Per-frame records with final poses (each tracked frame follows its bundle-adjusted keyframe)."""
        out = []
        for record in self._records:
            tracked = self._tracked.get(record.frame_index)
            pose_wc = None
            if tracked is not None:
                pose_wc = invert_pose(tracked.relative @ tracked.reference.pose)
            out.append(replace(record, pose_wc=pose_wc))
        return out

    # ------------------------------------------------------------------ initialisation
    def _initialise(self, index: int, timestamp: float, features: FrameFeatures) -> FrameRecord:
        c = self.config
        record = FrameRecord(index, timestamp, TrackingState.INIT, 0, 0, False, None)
        if not self._init_frames:
            if len(features) >= c.init_min_matches:
                self._init_frames.append((index, features))
            return record
        ref_index, ref = self._init_frames[0]
        qi, ti = self._init_matches(ref_index, ref, features)
        if len(qi) < c.init_min_matches:
            if len(self._init_frames) > c.init_max_frames or len(qi) < c.init_min_matches // 2:
                self._init_frames = [(index, features)] if len(features) >= c.init_min_matches else []
            else:
                self._init_frames.append((index, features))
            return record
        K = self.camera.K
        p_ref, p_cur = ref.pixels[qi], features.pixels[ti]
        if np.median(np.linalg.norm(p_cur - p_ref, axis=1)) < c.init_min_flow_px:
            self._init_frames.append((index, features))  # no parallax yet (or a frozen image)
            self._init_frames = self._init_frames[:1] + self._init_frames[1:][-c.init_max_frames:]
            return record
        try:
            E, mask = find_essential(self._rng, p_ref, p_cur, K, 0.999, 1.0)
        except cv2.error:  # degenerate correspondences
            E = None
        if E is None or E.shape != (3, 3):
            self._init_frames.append((index, features))
            return record
        _, R, t, mask = cv2.recoverPose(E, p_ref, p_cur, K, mask=mask)
        inlier = mask.ravel() > 0
        pose_ref, pose_cur = np.eye(4), make_pose(R, t.ravel())
        points = triangulate(pose_ref, pose_cur, self.camera, p_ref, p_cur)
        good = inlier & self._triangulation_ok(points, pose_ref, pose_cur, p_ref, p_cur, ref, features,
                                               qi, ti, c.triangulation_min_parallax_deg)
        parallax = parallax_degrees(camera_center(pose_ref), camera_center(pose_cur), points)
        if np.sum(good & (parallax >= c.init_min_parallax_deg)) < c.init_min_points:
            self._init_frames.append((index, features))
            if len(self._init_frames) > c.init_max_frames:
                self._init_frames = self._init_frames[-1:]
            return record
        kf_ref = Keyframe(ref_index, pose_ref, ref)
        kf_cur = Keyframe(index, pose_cur, features)
        ids = self.point_map.add(points[good], features.descriptors[ti[good]])
        kf_ref.point_ids[qi[good]] = ids
        kf_cur.point_ids[ti[good]] = ids
        self.keyframes = [kf_ref, kf_cur]
        local_bundle_adjustment(self.keyframes, self.point_map, self.camera, n_window=2, n_fixed=1,
                                max_iterations=c.ba_max_iterations, scale_factor=c.scale_factor,
                                solver=c.ba_solver)
        self._normalise_scale()
        self._tracked[ref_index] = _Tracked(kf_ref, np.eye(4))
        self._tracked[index] = _Tracked(kf_cur, np.eye(4))
        for record_old in self._records:
            if record_old.frame_index == ref_index:
                record_old.state, record_old.is_keyframe = TrackingState.OK, True
        self._retro_track(self._init_frames[1:])
        self._init_frames = []
        self.state = TrackingState.OK
        self._last_pose = kf_cur.pose.copy()
        self._velocity = np.eye(4)
        self._frames_since_keyframe = 0
        return FrameRecord(index, timestamp, TrackingState.OK, int(good.sum()), self.point_map.n_alive,
                           True, None, len(qi), ratio(int(good.sum()), len(qi)))

    def _init_matches(self, ref_index: int, ref: FrameFeatures,
                      features: FrameFeatures) -> tuple[np.ndarray, np.ndarray]:
        """Reference-to-current matches during initialisation. Between the reference and a frame up to
        ``init_max_frames`` later a keypoint moves far, but between consecutive frames little: each reference keypoint
        is searched near where it was matched last (its own position at first), as ORB-SLAM does."""
        c = self.config
        if c.init_window <= 0:
            return match_brute_force(ref.descriptors, features.descriptors, c.match_max_distance, 0.8)
        if self._init_search is None or self._init_search[0] != ref_index:
            self._init_search = (ref_index, ref.pixels.copy())
        last = self._init_search[1]
        radius = c.init_window * float(np.hypot(self.camera.width, self.camera.height))
        qi, ti = match_by_projection(last, ref.descriptors, features, radius, c.match_max_distance, 0.8,
                                     c.init_candidates)
        if len(qi) >= c.init_min_matches:  # a frame that matched too little (a blur, a noise frame) moves nothing
            last[qi] = features.pixels[ti]
        return qi, ti

    def _normalise_scale(self) -> None:
        """Scale the initial map so that the median point depth in the first keyframe is 1."""
        ids = points_of(self.keyframes, self.point_map)
        depth = transform_points(self.keyframes[0].pose, self.point_map.positions[ids])[:, 2]
        scale = 1.0 / max(float(np.median(depth)), 1e-9)
        self.point_map.positions[ids] *= scale
        for kf in self.keyframes:
            kf.pose[:3, 3] *= scale

    def _retro_track(self, frames: list[tuple[int, FrameFeatures]]) -> None:
        """Give the frames buffered between the two initial keyframes a pose by PnP on the new map."""
        ids = points_of(self.keyframes, self.point_map)
        by_index = {r.frame_index: r for r in self._records}
        for index, features in frames:
            pose, inliers = self._pnp_global(features, ids)
            record = by_index.get(index)
            if pose is not None and record is not None and len(inliers) >= self.config.min_tracking_inliers:
                self._tracked[index] = _Tracked(self.keyframes[0], pose @ invert_pose(self.keyframes[0].pose))
                record.state, record.n_inliers = TrackingState.OK, len(inliers)
                record.n_map_points = self.point_map.n_alive
                record.n_correspondences = self._pnp_candidates
                record.inlier_ratio = ratio(len(inliers), self._pnp_candidates)

    def _triangulation_ok(self, points: np.ndarray, pose_a: np.ndarray, pose_b: np.ndarray,
                          px_a: np.ndarray, px_b: np.ndarray, feats_a: FrameFeatures,
                          feats_b: FrameFeatures, ia: np.ndarray, ib: np.ndarray,
                          min_parallax: float) -> np.ndarray:
        c = self.config
        cam_a, cam_b = transform_points(pose_a, points), transform_points(pose_b, points)
        ok = (cam_a[:, 2] > 1e-6) & (cam_b[:, 2] > 1e-6) & np.all(np.isfinite(points), axis=1)
        with np.errstate(invalid="ignore", divide="ignore"):
            err_a = np.linalg.norm(self.camera.project(cam_a) - px_a, axis=1)
            err_b = np.linalg.norm(self.camera.project(cam_b) - px_b, axis=1)
        sigma_a = c.scale_factor ** feats_a.octaves[ia]
        sigma_b = c.scale_factor ** feats_b.octaves[ib]
        ok &= (err_a < c.triangulation_max_reprojection_px * sigma_a)
        ok &= (err_b < c.triangulation_max_reprojection_px * sigma_b)
        parallax = parallax_degrees(camera_center(pose_a), camera_center(pose_b), points)
        return ok & (parallax >= min_parallax)

    # ------------------------------------------------------------------ tracking
    def _pnp(self, world: np.ndarray, pixels: np.ndarray, guess: np.ndarray | None,
             iterations: int) -> tuple[np.ndarray | None, np.ndarray]:
        c = self.config
        self._pnp_candidates = len(world)
        if len(world) < 6:
            return None, np.zeros(0, dtype=np.int64)
        K = self.camera.K
        try:
            if guess is not None:
                rvec, tvec = pose_to_rvec_tvec(guess)
                ok, rvec, tvec, inliers = solve_pnp_ransac(
                    self._rng, world, pixels, K, rvec=rvec, tvec=tvec, useExtrinsicGuess=True,
                    iterationsCount=iterations, reprojectionError=c.pnp_reprojection_px, confidence=0.999,
                    flags=cv2.SOLVEPNP_ITERATIVE)
            else:
                ok, rvec, tvec, inliers = solve_pnp_ransac(
                    self._rng, world, pixels, K, iterationsCount=iterations,
                    reprojectionError=c.pnp_reprojection_px, confidence=0.999, flags=cv2.SOLVEPNP_EPNP)
        except cv2.error:  # degenerate point configuration: no pose from this set
            return None, np.zeros(0, dtype=np.int64)
        if not ok or inliers is None or len(inliers) < 6:
            return None, np.zeros(0, dtype=np.int64)
        inliers = inliers.ravel()
        rvec, tvec = cv2.solvePnPRefineLM(world[inliers], pixels[inliers], K, None, rvec, tvec)
        pose = rvec_tvec_to_pose(rvec, tvec)
        cam = transform_points(pose, world)
        with np.errstate(invalid="ignore", divide="ignore"):
            err = np.linalg.norm(self.camera.project(cam) - pixels, axis=1)
        inliers = np.flatnonzero((cam[:, 2] > 0) & (err < c.pnp_reprojection_px))
        return pose, inliers

    def _pnp_global(self, features: FrameFeatures, ids: np.ndarray) -> tuple[np.ndarray | None, np.ndarray]:
        qi, ti = match_brute_force(self.point_map.descriptors[ids], features.descriptors,
                                   self.config.match_max_distance, 0.8)
        pose, inliers = self._pnp(self.point_map.positions[ids[qi]], features.pixels[ti], None, 300)
        return pose, inliers

    def _project_match(self, pose: np.ndarray, ids: np.ndarray, features: FrameFeatures,
                       radius: float) -> tuple[np.ndarray, np.ndarray]:
        cam = transform_points(pose, self.point_map.positions[ids])
        front = cam[:, 2] > 1e-6
        px = np.full((len(ids), 2), -1e9)
        px[front] = self.camera.project(cam[front])
        visible = front & (px[:, 0] >= 0) & (px[:, 0] < self.camera.width) \
            & (px[:, 1] >= 0) & (px[:, 1] < self.camera.height)
        vis = np.flatnonzero(visible)
        q, t = match_by_projection(px[vis], self.point_map.descriptors[ids[vis]], features, radius,
                                   self.config.match_max_distance, self.config.match_ratio)
        return ids[vis[q]], t

    def _track_against_map(self, features: FrameFeatures, guess: np.ndarray,
                           ids: np.ndarray) -> tuple[np.ndarray | None, np.ndarray, np.ndarray]:
        c = self.config
        pose = None
        for radius in (c.search_radius_px, c.wide_search_radius_px):
            mids, kps = self._project_match(guess, ids, features, radius)
            pose, inliers = self._pnp(self.point_map.positions[mids], features.pixels[kps], guess,
                                      c.pnp_iterations)
            if pose is not None and len(inliers) >= c.min_tracking_inliers:
                break
        if pose is None or len(inliers) < c.min_tracking_inliers:
            pose, inliers = self._pnp_global(features, ids)
            if pose is None or len(inliers) < c.min_tracking_inliers:
                return None, np.zeros(0, np.int64), np.zeros(0, np.int64)
        # second, tight pass with the refined pose: more matches, final refinement
        mids, kps = self._project_match(pose, ids, features, c.refine_radius_px)
        refined, inliers = self._pnp(self.point_map.positions[mids], features.pixels[kps], pose, 30)
        if refined is None or len(inliers) < c.min_tracking_inliers:
            return None, np.zeros(0, np.int64), np.zeros(0, np.int64)
        return refined, mids[inliers], kps[inliers]

    def _track(self, index: int, timestamp: float, features: FrameFeatures,
               handoff: _FlowHandoff | None = None) -> FrameRecord:
        c = self.config
        ids = points_of(self.keyframes[-c.local_map_keyframes:], self.point_map)
        tracked = self._track_from_flow(features, handoff, ids) if handoff is not None else None
        if tracked is None:
            guess = self._velocity @ self._last_pose if handoff is None else handoff.pose
            tracked = self._track_against_map(features, guess, ids)
        pose, mids, kps = tracked
        n_candidates = self._pnp_candidates  # on success the last PnP is the tight refinement pass
        if pose is None:
            self.state = TrackingState.LOST
            return FrameRecord(index, timestamp, TrackingState.LOST, 0, self.point_map.n_alive, False, None)
        self._update_visibility(pose, ids, mids)
        state = TrackingState.OK
        self.state = TrackingState.OK
        self._velocity = pose @ invert_pose(self._last_pose)
        self._last_pose = pose
        self._frames_since_keyframe += 1
        is_keyframe = handoff is not None or self._need_keyframe(len(mids))
        if is_keyframe:
            self._insert_keyframe(index, pose, features, mids, kps)
        else:
            ref = self.keyframes[-1]
            self._tracked[index] = _Tracked(ref, pose @ invert_pose(ref.pose))
            self._last_observations = (kps, mids)
        return FrameRecord(index, timestamp, state, len(mids), self.point_map.n_alive, is_keyframe, None,
                           n_candidates, ratio(len(mids), n_candidates))

    def _update_visibility(self, pose: np.ndarray, ids: np.ndarray, found: np.ndarray) -> None:
        cam = transform_points(pose, self.point_map.positions[ids])
        front = cam[:, 2] > 1e-6
        px = np.full((len(ids), 2), -1.0)
        px[front] = self.camera.project(cam[front])
        visible = front & (px[:, 0] >= 0) & (px[:, 0] < self.camera.width) \
            & (px[:, 1] >= 0) & (px[:, 1] < self.camera.height)
        self.point_map.n_visible[ids[visible]] += 1
        self.point_map.n_found[found] += 1

    def _need_keyframe(self, n_inliers: int, min_ratio: float = 0.0) -> bool:
        c = self.config
        ref = self.keyframes[-1]
        n_ref = int(np.sum(ref.point_ids >= 0))
        return (self._frames_since_keyframe >= c.keyframe_max_interval
                or n_inliers < max(c.keyframe_min_ratio, min_ratio) * n_ref
                or n_inliers < c.keyframe_min_inliers)

    # ------------------------------------------------------------------ optical flow between keyframes
    def _seed_flow(self, gray: np.ndarray, features: FrameFeatures) -> None:
        """Start the next frame's flow from this frame's map points (a keyframe: all of them, new ones included;
        a tracked frame: its inliers), at most ``flow_max_points`` of them, the same share of every part of the image.
        A frame that is not OK leaves no seed: the next one uses descriptors."""
        self._flow = None
        c = self.config
        if self.state != TrackingState.OK or not c.flow_tracking:
            return
        keyframe = self.keyframes[-1]
        if keyframe.features is features:
            kps = np.flatnonzero(keyframe.point_ids >= 0)
            mids = keyframe.point_ids[kps]
        else:
            kps, mids = self._last_observations
        pixels, share = features.image_pixels[kps], 1.0
        if 0 < c.flow_max_points < len(kps):
            area = self.camera.width * self.camera.height
            cell = float(np.sqrt(area * _FLOW_POINTS_PER_CELL / c.flow_max_points))
            keep = stratified_subset(pixels, self.point_map.n_found[mids], c.flow_max_points, cell,
                                     self.camera.width, self.camera.height)
            pixels, mids, share = pixels[keep], mids[keep], len(keep) / len(kps)
        self._flow = _FlowSeed(gray.copy(), pixels.astype(np.float32), mids.copy(), share)

    def _track_by_flow(self, index: int, timestamp: float,
                       gray: np.ndarray) -> tuple[FrameRecord | None, _FlowHandoff | None]:
        """A frame between keyframes placed by PnP on the map points Lucas-Kanade followed from the last frame.
        Returns (None, handoff) when that pose would make a keyframe (mapping needs the frame's ORB features),
        and (None, None) when the flow cannot place the frame."""
        c, seed = self.config, self._flow
        if gray.shape != seed.gray.shape:  # a frame of another size (a damaged input): descriptors decide
            return None, None
        alive = self.point_map.alive[seed.point_ids]
        start, ids = seed.image_pixels[alive], seed.point_ids[alive]
        guess = self._velocity @ self._last_pose
        moved = checked_flow(seed.gray, gray, start, start + self._predicted_shift(ids, guess), self._flow_params)
        good = np.isfinite(moved[:, 0])
        if good.sum() < c.min_tracking_inliers:
            return None, None
        pixels = self.camera.undistort_points(moved[good].astype(np.float64))
        pose, inliers = self._pnp(self.point_map.positions[ids[good]], pixels, guess, c.pnp_iterations)
        if pose is None or len(inliers) < c.min_tracking_inliers:
            return None, None
        self._frames_since_keyframe += 1
        if self._need_keyframe(round(len(inliers) / seed.share), c.flow_keyframe_ratio):
            self._frames_since_keyframe -= 1  # counted again by the descriptor pass
            return None, _FlowHandoff(pose, ids[good][inliers], pixels[inliers])
        n_candidates = self._pnp_candidates
        self._velocity = pose @ invert_pose(self._last_pose)
        self._last_pose = pose
        ref = self.keyframes[-1]
        self._tracked[index] = _Tracked(ref, pose @ invert_pose(ref.pose))
        self._flow = _FlowSeed(gray.copy(), moved[good][inliers], ids[good][inliers], seed.share)
        return FrameRecord(index, timestamp, TrackingState.OK, len(inliers), self.point_map.n_alive, False, None,
                           n_candidates, ratio(len(inliers), n_candidates)), None

    def _predicted_shift(self, ids: np.ndarray, guess: np.ndarray) -> np.ndarray:
        """Image motion of each point from the last pose to the predicted one (where the flow search starts)."""
        positions = self.point_map.positions[ids]
        before, after = transform_points(self._last_pose, positions), transform_points(guess, positions)
        with np.errstate(invalid="ignore", divide="ignore"):
            shift = self.camera.project(after) - self.camera.project(before)
        usable = (before[:, 2] > 1e-6) & (after[:, 2] > 1e-6) & np.all(np.isfinite(shift), axis=1)
        return np.where(usable[:, None], shift, 0.0).astype(np.float32)

    def _track_from_flow(self, features: FrameFeatures, handoff: _FlowHandoff,
                         ids: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray] | None:
        """Match a keyframe-to-be from the flow: each followed point claims the keypoint at its flow position
        (descriptors drift over a few frames of forward motion; the position does not), the other local map
        points are matched by projection from the flow pose, and PnP refines on both."""
        c = self.config
        if len(features) == 0:
            return None
        _, nearest = features.tree.query(handoff.pixels, k=1, distance_upper_bound=c.flow_match_radius_px)
        near = nearest < len(features)
        f_ids, f_kps = handoff.point_ids[near], nearest[near].astype(np.int64)
        distance = hamming_pairs(self.point_map.descriptors, features.descriptors, f_ids, f_kps)
        q, f_kps, _ = best_unique_pairs(np.arange(len(f_ids)), f_kps, distance, c.flow_match_max_distance, 1.0)
        f_ids = f_ids[q]
        rest = np.setdiff1d(ids, f_ids)
        r_ids, r_kps = self._project_match(handoff.pose, rest, features, c.refine_radius_px)
        unclaimed = ~np.isin(r_kps, f_kps)
        mids, kps = np.r_[f_ids, r_ids[unclaimed]], np.r_[f_kps, r_kps[unclaimed]]
        refined, inliers = self._pnp(self.point_map.positions[mids], features.pixels[kps], handoff.pose, 30)
        if refined is None or len(inliers) < c.min_tracking_inliers:
            return None
        return refined, mids[inliers], kps[inliers]

    # ------------------------------------------------------------------ mapping
    def _insert_keyframe(self, index: int, pose: np.ndarray, features: FrameFeatures,
                         mids: np.ndarray, kps: np.ndarray) -> None:
        c = self.config
        keyframe = Keyframe(index, pose.copy(), features)
        keyframe.point_ids[kps] = mids
        self.point_map.descriptors[mids] = features.descriptors[kps]
        for previous in self.keyframes[-c.triangulation_keyframes:]:
            self._triangulate_new(previous, keyframe)
        self.keyframes.append(keyframe)
        self._cull_points()
        local_bundle_adjustment(self.keyframes, self.point_map, self.camera, n_window=c.ba_window,
                                n_fixed=c.ba_fixed, max_iterations=c.ba_max_iterations,
                                scale_factor=c.scale_factor, solver=c.ba_solver)
        self._tracked[index] = _Tracked(keyframe, np.eye(4))
        self._last_pose = keyframe.pose.copy()
        self._frames_since_keyframe = 0

    def _triangulate_new(self, kf_a: Keyframe, kf_b: Keyframe) -> None:
        c = self.config
        free_a = np.flatnonzero(kf_a.point_ids < 0)
        free_b = np.flatnonzero(kf_b.point_ids < 0)
        F = fundamental_matrix(kf_a.pose, kf_b.pose, self.camera)
        band_b = 1.96 * c.scale_factor ** kf_b.features.octaves[free_b]  # epipolar distance bound (px)
        qa, qb = match_along_epipolar(kf_a.features.descriptors[free_a], kf_b.features.descriptors[free_b],
                                      kf_a.features.pixels[free_a], kf_b.features.pixels[free_b], F, band_b,
                                      c.match_max_distance, 0.8)
        if len(qa) == 0:
            return
        ia, ib = free_a[qa], free_b[qb]
        px_a, px_b = kf_a.features.pixels[ia], kf_b.features.pixels[ib]
        points = triangulate(kf_a.pose, kf_b.pose, self.camera, px_a, px_b)
        good = self._triangulation_ok(points, kf_a.pose, kf_b.pose, px_a, px_b, kf_a.features,
                                      kf_b.features, ia, ib, c.triangulation_min_parallax_deg)
        if not np.any(good):
            return
        ids = self.point_map.add(points[good], kf_b.features.descriptors[ib[good]])
        kf_a.point_ids[ia[good]] = ids
        kf_b.point_ids[ib[good]] = ids

    def _cull_points(self) -> None:
        pm = self.point_map
        ids = points_of(self.keyframes[-self.config.local_map_keyframes:], pm)
        ratio = pm.n_found[ids] / np.maximum(pm.n_visible[ids], 1)
        bad = ids[(pm.n_visible[ids] >= 4) & (ratio < self.config.cull_min_found_ratio)]
        pm.kill(bad, self.keyframes[-2 * self.config.local_map_keyframes:])

    # ------------------------------------------------------------------ relocalisation
    def _relocalise(self, index: int, timestamp: float, features: FrameFeatures) -> FrameRecord:
        c = self.config
        ids = points_of(self.keyframes[-c.local_map_keyframes:], self.point_map)
        self._pnp_candidates = 0
        pose, inliers = self._pnp_global(features, ids) if len(features) else (None, [])
        health = (self._pnp_candidates, ratio(len(inliers), self._pnp_candidates))
        if pose is None or len(inliers) < c.reloc_min_inliers:
            return FrameRecord(index, timestamp, TrackingState.LOST, len(inliers), self.point_map.n_alive,
                               False, None, *health)
        self.state = TrackingState.RELOC
        self._last_pose = pose
        self._velocity = np.eye(4)
        ref = self.keyframes[-1]
        self._tracked[index] = _Tracked(ref, pose @ invert_pose(ref.pose))
        return FrameRecord(index, timestamp, TrackingState.RELOC, len(inliers), self.point_map.n_alive,
                           False, None, *health)


def main(argv: list[str] | None = None) -> int:
    from runners.trackers.tracker_cli import run_cli
    return run_cli(argv, SparseVO, SparseVOConfig, "Sparse keyframe ORB VO (explicit failure).")


if __name__ == "__main__":
    raise SystemExit(main())
