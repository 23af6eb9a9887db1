"""The sparse VO's settings, every one overridable from the CLI's ``--config JSON``.

Kept apart from the tracker so the tracker module stays readable; ``runners.trackers.sparse_vo`` imports it, and
the comments date each setting's change (a run record names the trackers' version it ran with)."""
from __future__ import annotations

from dataclasses import dataclass

from runners.trackers.bundle_adjustment import BundleSolver


@dataclass
class SparseVOConfig:
    """Parameters of the sparse VO (all overridable from ``--config JSON``)."""

    n_features: int = 2000
    n_levels: int = 6
    scale_factor: float = 1.2
    fast_threshold: int = 12
    min_fast_threshold: int = 5
    cell_size: int = 48
    init_min_matches: int = 100
    init_min_parallax_deg: float = 1.0
    init_min_points: int = 80
    init_max_frames: int = 20
    init_min_flow_px: float = 2.0
    # 0.7.0: the initialisation matches each reference keypoint among the current keypoints near where it was last
    # matched (ORB-SLAM's search window; 100 px at 640x480 is an eighth of the diagonal), not against all of them;
    # 0 restores the brute force of 0.6.0 and before
    init_window: float = 0.1            # search radius, as a share of the image diagonal
    init_candidates: int = 20           # the nearest keypoints inside that radius compared by descriptor
    search_radius_px: float = 15.0
    wide_search_radius_px: float = 60.0
    refine_radius_px: float = 6.0
    match_max_distance: int = 64
    match_ratio: float = 0.9
    pnp_reprojection_px: float = 3.0
    pnp_iterations: int = 100
    min_tracking_inliers: int = 30
    reloc_min_inliers: int = 50
    keyframe_max_interval: int = 5
    keyframe_min_ratio: float = 0.5
    keyframe_min_inliers: int = 100
    local_map_keyframes: int = 8
    triangulation_keyframes: int = 1
    triangulation_min_parallax_deg: float = 0.5
    triangulation_max_reprojection_px: float = 2.0
    ba_window: int = 5
    ba_fixed: int = 2
    ba_max_iterations: int = 10
    ba_solver: str = BundleSolver.SCHUR_LM.value
    cull_min_found_ratio: float = 0.25
    # 0.6.0: frames between keyframes follow the last frame's map points by optical flow instead of extracting
    # ORB features; a frame whose flow pose would make a keyframe is extracted and matched (the flow positions
    # first), and one the flow cannot place is tracked by descriptors alone, so LOST is decided as before
    flow_tracking: bool = True
    flow_window: int = 9                # 0.7.0 (was 11): as flow_vo's; started at the prediction
    flow_levels: int = 1  # pyramid levels above the image: the motion model predicts where each point went
    flow_iterations: int = 10
    flow_max_fb_px: float = 1.0
    flow_match_radius_px: float = 3.0   # a flow position claims the nearest keypoint this close...
    flow_match_max_distance: int = 80   # ...if its descriptor is this close to the point's
    # flow keeps ~all of a keyframe's points where descriptor matches decay with the viewpoint: a keyframe is
    # due once the flow inliers fall below this share of the keyframe's points (the descriptor rule still holds)
    flow_keyframe_ratio: float = 0.8
    flow_min_keyframes: int = 3         # the two-keyframe initial map is tracked by descriptors
    # 0.7.0: a PnP pose needs a few hundred points spread over the image, not all of a keyframe's: the flow follows
    # at most this many, the same share of every image cell (0: all); the keyframe rule counts them for the whole map
    flow_max_points: int = 300
    seeded_ransac: bool = True  # the seed orders RANSAC's correspondences (False: OpenCV's fixed draws)
