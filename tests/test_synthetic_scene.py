"""The procedural sequence: deterministic, geometrically exact, trackable, written in VSLAM-LAB layout."""
from __future__ import annotations

import csv

import cv2
import numpy as np
import pytest
import yaml

from runners.synthetic_scene import (
    GROUNDTRUTH_CSV_HEADER,
    RGB_CSV_HEADER,
    SceneConfig,
    build_scene,
    camera_poses,
    render_frame,
    write_sequence,
)

SMALL = SceneConfig(width=128, height=96, n_frames=12, n_boxes=8, seed=3)


@pytest.fixture(scope="module")
def small_sequence(tmp_path_factory):
    return write_sequence(tmp_path_factory.mktemp("synthetic") / "courtyard", SMALL, progress=False)


def _backproject(depth: np.ndarray, config: SceneConfig) -> np.ndarray:
    fx, fy, cx, cy = config.intrinsics
    vv, uu = np.mgrid[0:config.height, 0:config.width]
    return np.stack([(uu - cx) / fx * depth, (vv - cy) / fy * depth, depth], axis=-1).reshape(-1, 3)


def test_render_is_deterministic_and_seed_dependent():
    scene = build_scene(SMALL)
    pose = camera_poses(SMALL)[5]
    rgb_a, depth_a = render_frame(scene, pose, SMALL)
    rgb_b, depth_b = render_frame(build_scene(SMALL), pose, SMALL)
    assert np.array_equal(rgb_a, rgb_b) and np.array_equal(depth_a, depth_b)
    other = SceneConfig(**{**SMALL.__dict__, "seed": 4})
    rgb_c, _ = render_frame(build_scene(other), pose, other)
    assert np.mean(np.abs(rgb_a.astype(int) - rgb_c.astype(int))) > 10


def test_motion_matches_documented_defaults():
    config = SceneConfig()
    poses = camera_poses(config)
    path_length = np.sum(np.linalg.norm(np.diff(poses[:, :3, 3], axis=0), axis=1))
    assert path_length == pytest.approx(config.speed_mps * (config.n_frames - 1) / config.fps, rel=0.02)
    forward_start, forward_end = poses[0, :3, 2], poses[-1, :3, 2]
    turn = np.degrees(np.arccos(np.clip(forward_start @ forward_end, -1, 1)))
    assert turn == pytest.approx(config.yaw_total_deg, abs=1.5)
    for pose in poses:
        assert np.allclose(pose[:3, :3] @ pose[:3, :3].T, np.eye(3), atol=1e-12)


def test_depth_and_poses_are_geometrically_consistent():
    """Back-project frame i with its depth, move it into frame j: depth and colour must agree there."""
    scene, poses = build_scene(SMALL), camera_poses(SMALL)
    rgb_i, depth_i = render_frame(scene, poses[2], SMALL)
    rgb_j, depth_j = render_frame(scene, poses[8], SMALL)
    points_world = _backproject(depth_i, SMALL) @ poses[2][:3, :3].T + poses[2][:3, 3]
    points_j = (points_world - poses[8][:3, 3]) @ poses[8][:3, :3]
    fx, fy, cx, cy = SMALL.intrinsics
    u = np.rint(fx * points_j[:, 0] / points_j[:, 2] + cx).astype(int)
    v = np.rint(fy * points_j[:, 1] / points_j[:, 2] + cy).astype(int)
    inside = (points_j[:, 2] > 0) & (u >= 0) & (u < SMALL.width) & (v >= 0) & (v < SMALL.height)
    assert inside.mean() > 0.5
    rel_error = np.abs(depth_j[v[inside], u[inside]] - points_j[inside, 2]) / points_j[inside, 2]
    assert np.median(rel_error) < 0.01  # exact up to pixel rounding; occlusions are the minority
    colour_error = np.abs(rgb_j[v[inside], u[inside]].astype(int) - rgb_i.reshape(-1, 3)[inside].astype(int))
    random_error = np.abs(rgb_j.reshape(-1, 3)[::7][: inside.sum()].astype(int).mean() - rgb_i.mean())
    assert np.median(colour_error) < 25 and np.median(colour_error) < np.mean(colour_error) + random_error


def test_orb_features_recover_the_true_relative_rotation():
    config = SceneConfig()  # the default motion: frames 30 and 38 are 0.8 s apart, mid-turn
    scene, poses = build_scene(config), camera_poses(config)
    gray = [cv2.cvtColor(render_frame(scene, poses[k], config)[0], cv2.COLOR_RGB2GRAY) for k in (30, 38)]
    orb = cv2.ORB_create(1000)
    (kp_a, des_a), (kp_b, des_b) = (orb.detectAndCompute(image, None) for image in gray)
    assert len(kp_a) > 300 and len(kp_b) > 300
    matches = cv2.BFMatcher(cv2.NORM_HAMMING, crossCheck=True).match(des_a, des_b)
    assert len(matches) > 100
    pts_a = np.float64([kp_a[m.queryIdx].pt for m in matches])
    pts_b = np.float64([kp_b[m.trainIdx].pt for m in matches])
    fx, fy, cx, cy = config.intrinsics
    camera = np.array([[fx, 0, cx], [0, fy, cy], [0, 0, 1]])
    essential, _ = cv2.findEssentialMat(pts_a, pts_b, camera, cv2.RANSAC, 0.999, 1.0)
    _, rotation, translation, _ = cv2.recoverPose(essential[:3], pts_a, pts_b, camera)
    relative = np.linalg.inv(poses[30]) @ poses[38]      # pose of camera 38 in camera 30
    true_rotation = relative[:3, :3].T                    # maps camera-30 points into camera 38
    angle = np.degrees(np.arccos(np.clip((np.trace(rotation.T @ true_rotation) - 1) / 2, -1, 1)))
    assert angle < 1.0
    true_direction = -true_rotation @ relative[:3, 3]
    cosine = float(translation.ravel() @ true_direction / np.linalg.norm(true_direction))
    assert cosine > 0.98


def test_sequence_layout_is_vslamlab(small_sequence):
    root = small_sequence
    rgb_lines = (root / "rgb.csv").read_text().splitlines()
    assert rgb_lines[0] == RGB_CSV_HEADER and len(rgb_lines) == SMALL.n_frames + 1
    rows = list(csv.reader(rgb_lines[1:]))
    assert int(rows[1][0]) == pytest.approx(1e9 / SMALL.fps)
    for ts_rgb, rgb_rel, ts_depth, depth_rel in rows:
        assert ts_rgb == ts_depth and (root / rgb_rel).is_file() and (root / depth_rel).is_file()
    image = cv2.imread(str(root / rows[0][1]), cv2.IMREAD_UNCHANGED)
    depth = cv2.imread(str(root / rows[0][3]), cv2.IMREAD_UNCHANGED)
    assert image.shape == (SMALL.height, SMALL.width, 3) and image.dtype == np.uint8
    assert depth.dtype == np.uint16 and depth.min() > 0
    _, true_depth = render_frame(build_scene(SMALL), camera_poses(SMALL)[0], SMALL)
    assert np.max(np.abs(depth / SMALL.depth_factor - true_depth)) <= 0.5 / SMALL.depth_factor + 1e-9
    gt_lines = (root / "groundtruth.csv").read_text().splitlines()
    assert gt_lines[0] == GROUNDTRUTH_CSV_HEADER and len(gt_lines) == SMALL.n_frames + 1
    quat = np.array(gt_lines[3].split(",")[4:], dtype=float)
    assert np.linalg.norm(quat) == pytest.approx(1.0, abs=1e-6)
    camera = yaml.safe_load((root / "calibration.yaml").read_text())["cameras"][0]
    assert camera["cam_name"] == "rgb_0" and camera["depth_name"] == "depth_0"
    assert camera["focal_length"][0] == pytest.approx(SMALL.intrinsics[0])
    assert camera["image_dimension"] == [SMALL.width, SMALL.height]
    assert camera["depth_factor"] == SMALL.depth_factor and camera["fps"] == SMALL.fps


def test_write_resumes_and_refuses_a_different_config(small_sequence):
    frame = small_sequence / "rgb_0" / "000004.png"
    original = frame.read_bytes()
    (small_sequence / "scene.json").rename(small_sequence / "scene.json.bak")
    frame.unlink()
    write_sequence(small_sequence, SMALL, progress=False)
    assert frame.read_bytes() == original
    with pytest.raises(FileExistsError, match="scene.json"):
        write_sequence(small_sequence, SceneConfig(**{**SMALL.__dict__, "seed": 9}), progress=False)


def test_bad_config_is_rejected():
    with pytest.raises(ValueError, match="at least 2 frames"):
        SceneConfig(n_frames=1)


def test_project_loader_reads_the_sequence(small_sequence):
    from runners.sequence_io import SequenceLayout, load_sequence

    sequence = load_sequence(small_sequence)
    assert sequence.layout == SequenceLayout.VSLAMLAB.value and len(sequence) == SMALL.n_frames
    assert np.allclose(sequence.timestamps, SMALL.timestamps())
    assert (sequence.intrinsics.fx, sequence.intrinsics.cx) == pytest.approx(SMALL.intrinsics[::2])
    _, true_depth = render_frame(build_scene(SMALL), camera_poses(SMALL)[3], SMALL)
    assert np.nanmax(np.abs(sequence.read_depth(3) - true_depth)) <= 0.5 / SMALL.depth_factor + 1e-6
    groundtruth = sequence.groundtruth()
    assert np.allclose(groundtruth.positions_xyz, camera_poses(SMALL)[:, :3, 3], atol=1e-8)
    assert np.allclose(groundtruth.poses_se3, camera_poses(SMALL), atol=1e-7)


# The long page's scene (notebooks/report_plan.yml, live_study_long): 600 frames on the figure-eight, 40 boxes.
LONG = SceneConfig(width=320, height=240, n_frames=600, route="figure_eight", n_boxes=40, seed=0)


def _route_digest(poses: np.ndarray) -> str:
    """The poses to 1e-9 (and -0.0 as 0.0). Exact bytes pin a machine, not the route: the bytes pinned on the
    AVX-512 VM (sha256 6f757b46...) were other bytes on an AVX2-only one (625ad993...), old and new code alike
    (numpy picks its float64 sin/cos kernels by CPU feature; which difference it was is not traced)."""
    import hashlib

    return hashlib.sha256((np.round(poses, 9) + 0.0).tobytes()).hexdigest()[:16]


def test_default_route_is_unchanged_and_not_recorded():
    """The route option leaves the default drive as it was (the digest of the code before the option existed,
    2b0fb4a^, on the same machine) and scene.json of a default sequence as it was, so existing sequences still
    count as complete and existing pins hold."""
    poses = camera_poses(SceneConfig())
    assert _route_digest(poses) == "811211935cb140b7"
    rng = np.random.default_rng(0)  # another CPU's last bits: a few ULP either way, and noise around exact zeros
    other = np.nextafter(poses, np.where(rng.random(poses.shape) < 0.5, -np.inf, np.inf))
    other = np.where(np.abs(poses) < 1e-15, rng.normal(0.0, 1e-18, poses.shape), other)
    assert _route_digest(other) == "811211935cb140b7"
    assert "route" not in SceneConfig().record() and LONG.record()["route"] == "figure_eight"
    with pytest.raises(ValueError, match="no_such_route"):
        SceneConfig(route="no_such_route")


def test_long_route_turns_both_ways_and_revisits_its_start():
    poses = camera_poses(LONG)
    xz = poses[:, [0, 2], 3]
    steps = np.linalg.norm(np.diff(poses[:, :3, 3], axis=0), axis=1)
    assert steps.sum() == pytest.approx(LONG.speed_mps * (LONG.n_frames - 1) / LONG.fps, rel=0.02)
    heading = np.unwrap(np.arctan2(poses[:, 0, 2], poses[:, 2, 2]))   # yaw of the optical axis in the x-z plane
    turn = np.diff(heading)
    assert np.degrees(turn[turn > 0].sum()) > 300 and np.degrees(-turn[turn < 0].sum()) > 300  # both ways
    start_gap = np.linalg.norm(xz - xz[0], axis=1)
    far = np.flatnonzero(start_gap > 5.0)
    assert far.size and far[0] < 100                                     # it leaves the start ...
    back = np.flatnonzero((start_gap < 0.3) & (np.arange(len(xz)) > far[0]))
    assert back.size and back.min() < LONG.n_frames * 0.6 and back.max() == LONG.n_frames - 1  # ... passes it twice
    forward_end = poses[-1, :3, 2]
    assert forward_end @ poses[0, :3, 2] > 0.99                          # looking the way it started
    assert np.ptp(xz[:, 0]) > 20 and np.ptp(xz[:, 1]) > 10               # not a straight line


def test_long_route_frames_keep_texture_at_every_distance_it_takes():
    """A sample of frames along the route, at a quarter of the page's resolution and without supersampling (the
    texture only gets finer at the page's): each frame holds corners a FAST detector finds across the image, the
    far walls included."""
    small = SceneConfig(**{**LONG.__dict__, "width": 160, "height": 120, "supersample": 1})
    scene, poses = build_scene(small), camera_poses(small)
    detector = cv2.FastFeatureDetector_create(threshold=10)
    for index in range(0, small.n_frames, 75):
        rgb, depth = render_frame(scene, poses[index], small)
        gray = cv2.cvtColor(rgb, cv2.COLOR_RGB2GRAY)
        points = np.array([k.pt for k in detector.detect(gray)])
        assert len(points) > 150, (index, len(points))
        far = depth[points[:, 1].astype(int), points[:, 0].astype(int)] > 8.0
        assert far.sum() > 20, (index, int(far.sum()), float(depth.max()))  # corners on what is far away too
