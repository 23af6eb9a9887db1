"""Geometry-aware corruptions on a real TUM frame and depth: shapes, physics, structure, seeding, temporal mode."""
from __future__ import annotations

import cv2
import numpy as np
import pandas as pd
import pytest
from scipy import stats

from runners.corruptions.depth import DatasetDepth, MissingDepthError, PlaneSweepDepth
from runners.corruptions.geometry_aware import (
    RAIN_LAYERS,
    _drops_by_layer,
    apply_geometry,
    camera_of,
    fog_transmittance,
    linear_to_srgb,
    prepare_depth,
    rain_veil,
    render_rain_layers,
    srgb_to_linear,
)
from runners.corruptions.geometry_params import (
    SEVERITIES,
    TEMPORAL_BEHAVIOUR,
    GeometryFamily,
    parameter_table,
    parameters_for,
    severity_parameters,
    temporal_behaviour_table,
)
from runners.sequence_io import load_sequence

FAMILIES = [f.value for f in GeometryFamily]


@pytest.fixture(scope="module")
def tum(shared):
    """(sequence, frame index, full RGB, full depth [m]) of TUM fr1_xyz frame 40."""
    sequence = load_sequence(shared / "sequences" / "tum_fr1_xyz_head90")
    index = 40
    return sequence, index, sequence.read_frame(index, "rgb"), DatasetDepth().depth(sequence, index)


@pytest.fixture(scope="module")
def tum_small(tum):
    """The same frame at quarter size (160x120) with scaled intrinsics, for the full family x severity grid."""
    sequence, index, rgb, depth = tum
    small = cv2.resize(rgb, (160, 120), interpolation=cv2.INTER_AREA)
    small_depth = cv2.resize(depth, (160, 120), interpolation=cv2.INTER_NEAREST)
    k = sequence.intrinsics
    return small, small_depth, (k.fx / 4, k.fy / 4, k.cx / 4, k.cy / 4)


def _contrast(image: np.ndarray) -> float:
    return float(image.astype(np.float64).std())


@pytest.mark.parametrize("family", FAMILIES)
def test_every_family_and_severity_returns_uint8_rgb_of_input_shape(tum_small, family):
    image, depth, camera = tum_small
    for severity in SEVERITIES:
        out = apply_geometry(family, image, severity, depth, seed=1, intrinsics=camera)
        assert out.shape == image.shape and out.dtype == np.uint8
        assert not np.array_equal(out, image), f"{family} s{severity} left the image unchanged"


@pytest.mark.parametrize("family", FAMILIES)
def test_severity_table_has_five_numeric_rows(family):
    table = severity_parameters(family)
    assert isinstance(table, pd.DataFrame)
    assert list(table.index) == list(SEVERITIES) and table.index.name == "severity"
    assert table.shape[1] >= 3 and all(pd.api.types.is_numeric_dtype(t) for t in table.dtypes)
    assert family in {f.value for f in TEMPORAL_BEHAVIOUR}


def test_physical_parameters_grow_with_severity():
    assert severity_parameters("fog")["beta_per_m"].is_monotonic_increasing
    assert severity_parameters("fog")["visibility_m"].is_monotonic_decreasing
    assert severity_parameters("rain")["drops_per_m3"].is_monotonic_increasing
    assert severity_parameters("near_focus")["aperture_m"].is_monotonic_increasing
    assert severity_parameters("low_light")["exposure_factor"].is_monotonic_decreasing
    assert severity_parameters("iso_noise")["electrons_at_white"].is_monotonic_decreasing
    assert severity_parameters("flash")["equal_light_depth_fraction"].is_monotonic_increasing


@pytest.mark.parametrize("family", ["fog", "low_light", "near_focus", "rain"])
def test_image_contrast_drops_monotonically_with_severity(tum_small, family):
    image, depth, camera = tum_small
    contrast = [_contrast(apply_geometry(family, image, s, depth, seed=2, intrinsics=camera)) for s in SEVERITIES]
    assert all(a > b for a, b in zip(contrast, contrast[1:])), contrast
    assert contrast[0] < _contrast(image)


def test_fog_transmittance_falls_as_real_metric_depth_grows(tum):
    sequence, index, rgb, depth = tum
    params = parameters_for("fog", 5)
    out = apply_geometry("fog", rgb, 5, depth, seed=0, frame_index=index).astype(np.float64) / 255
    clean = rgb.astype(np.float64) / 255
    known = np.isfinite(depth) & (depth > 0)
    denominator = params.airlight - clean
    usable = known[..., None] & (np.abs(denominator) > 0.2)
    t_hat = (params.airlight - out) / np.where(usable, denominator, 1.0)  # I = J t + A (1 - t)
    d = np.broadcast_to(depth[..., None], t_hat.shape)[usable]
    t = t_hat[usable]
    rho = stats.spearmanr(d, t).statistic
    print(f"fog s5 on TUM depth {np.nanmin(depth):.2f}-{np.nanmax(depth):.2f} m: Spearman(depth, t) = {rho:.3f}")
    assert rho < -0.8
    bins = np.quantile(d, np.linspace(0, 1, 6))
    medians = [np.median(t[(d >= lo) & (d <= hi)]) for lo, hi in zip(bins, bins[1:])]
    assert all(a > b for a, b in zip(medians, medians[1:])), medians
    assert np.allclose(np.median(t[np.abs(d - 1.0) < 0.02]), np.exp(-params.beta_per_m * 1.0), atol=0.02)
    assert np.all(np.diff(fog_transmittance(np.linspace(0.1, 100, 50), params.beta_per_m)) < 0)


def _structure_coherence(field: np.ndarray) -> tuple[float, float]:
    """Coherence (0 isotropic .. 1 one orientation) and dominant line angle from vertical [deg] of a 2D field."""
    gx = cv2.Sobel(field, cv2.CV_64F, 1, 0, ksize=3)
    gy = cv2.Sobel(field, cv2.CV_64F, 0, 1, ksize=3)
    jxx, jyy, jxy = (gx * gx).sum(), (gy * gy).sum(), (gx * gy).sum()
    root = np.sqrt((jxx - jyy) ** 2 + 4 * jxy ** 2)
    coherence = root / (jxx + jyy)
    gradient_angle = 0.5 * np.degrees(np.arctan2(2 * jxy, jxx - jyy))  # from the x axis
    return float(coherence), float(-gradient_angle)  # lines run perpendicular to the gradient


@pytest.fixture(scope="module")
def kitti(shared):
    """(sequence, frame index, RGB, plane-sweep depth [m]) of KITTI 07 frame 50 (a street with ~50 m of free space)."""
    sequence = load_sequence(shared / "sequences" / "kitti_07_head160")
    index = 50
    return sequence, index, sequence.read_frame(index, "rgb"), PlaneSweepDepth().depth(sequence, index)


def test_rain_is_oriented_streaks_not_noise(kitti):
    sequence, index, rgb, depth = kitti
    params = parameters_for("rain", 5)
    gray = cv2.cvtColor(rgb, cv2.COLOR_RGB2GRAY).astype(np.float64)
    filled = prepare_depth(depth, depth.shape, GeometryFamily.RAIN, index)
    veil = rain_veil(rgb.astype(np.float32) / 255, filled, params).mean(axis=2) * 255
    rain = apply_geometry("rain", rgb, 5, depth, seed=3, intrinsics=sequence.intrinsics).mean(axis=2)
    noise = cv2.cvtColor(apply_geometry("iso_noise", rgb, 5, depth, seed=3), cv2.COLOR_RGB2GRAY).astype(np.float64)
    rain_coherence, rain_angle = _structure_coherence(rain - veil)
    noise_coherence, _ = _structure_coherence(noise - gray)
    print(f"structure-tensor coherence of the added layer: rain {rain_coherence:.2f} (lines {rain_angle:.1f} deg "
          f"from vertical, wind {params.wind_angle_deg} deg), iso noise {noise_coherence:.2f}")
    assert np.abs(rain - veil).mean() > 1.0
    assert rain_coherence > 0.4 and noise_coherence < 0.1
    assert abs(abs(rain_angle) - params.wind_angle_deg) < 6.0


def test_rain_streaks_are_longer_and_softer_near_the_camera(tum):
    sequence, _, rgb, _ = tum
    params = parameters_for("rain", 3)
    camera = camera_of(sequence.intrinsics, rgb.shape[:2])
    rng = np.random.default_rng(0)
    drops = np.array([[0.0, 0.0, 0.6], [0.0, 0.0, 6.0]])  # one near and one far drop on the optical axis
    layers = render_rain_layers(drops, params, rgb.shape[:2], camera, rng)
    (far_depth, far), (near_depth, near) = layers
    assert far_depth > near_depth
    extent = [np.ptp(np.nonzero(a > 0.01)[0]) for a in (near, far)]
    assert extent[0] > 5 * extent[1], extent   # length ~ 1/z
    assert near.max() < params.streak_alpha  # defocused near drop spreads its opacity


def test_drops_are_binned_into_exactly_the_layer_their_depth_falls_in():
    # The renderer visits each drop once, in its depth layer [edges[k], edges[k+1]); a drop counted in two layers
    # or dropped from its own would change the streaks without any visible error. Reference: the per-layer masks.
    rng = np.random.default_rng(3)
    edges = np.geomspace(0.5, 20.0, RAIN_LAYERS + 1)
    z = np.r_[rng.uniform(0.1, 30.0, 5000), edges, edges[0] - 1e-9, edges[-1] + 1e-9]
    drops = np.stack([rng.uniform(-8, 8, len(z)), rng.uniform(-5, 5, len(z)), z], axis=1)
    fx, fy, cx, cy = 300.0, 310.0, 160.0, 120.0
    binned = _drops_by_layer(drops, edges, fx, fy, cx, cy)
    assert len(binned) == RAIN_LAYERS
    u = np.rint(drops[:, 0] * fx / drops[:, 2] + cx).astype(np.int64)
    v = np.rint(drops[:, 1] * fy / drops[:, 2] + cy).astype(np.int64)
    for k, (layer_u, layer_v) in enumerate(binned):
        inside = (z >= edges[k]) & (z < edges[k + 1])
        expected = sorted(zip(u[inside].tolist(), v[inside].tolist()))
        assert sorted(zip(layer_u.tolist(), layer_v.tolist())) == expected, k
    assert sum(len(layer_u) for layer_u, _ in binned) == int(np.sum((z >= edges[0]) & (z < edges[-1])))


def test_scene_occludes_rain_behind_it(tum_small):
    image, _, camera = tum_small
    wall = np.full(image.shape[:2], 0.2, np.float32)  # a surface nearer than every drop
    open_air = np.full(image.shape[:2], 50.0, np.float32)
    behind = apply_geometry("rain", image, 5, wall, seed=4, intrinsics=camera).astype(float)
    free = apply_geometry("rain", image, 5, open_air, seed=4, intrinsics=camera).astype(float)
    params = parameters_for("rain", 5)
    base = image.astype(float) / 255
    veil = base * np.exp(-params.attenuation_beta_per_m * 0.2) + params.veil_airlight * (
        1 - np.exp(-params.attenuation_beta_per_m * 0.2))
    expected = (veil.mean() + (veil - veil.mean()) * params.contrast) * 255
    assert np.abs(behind - expected).max() <= 1.0  # no streak drawn in front of the wall
    assert np.abs(free - behind).mean() > 2.0


def test_same_seed_reproduces_and_other_seed_differs(tum_small):
    image, depth, camera = tum_small
    for family in FAMILIES:
        a = apply_geometry(family, image, 3, depth, seed=11, frame_index=5, intrinsics=camera)
        b = apply_geometry(family, image, 3, depth, seed=11, frame_index=5, intrinsics=camera)
        assert np.array_equal(a, b), family
    for family in ("rain", "iso_noise", "low_light"):
        a = apply_geometry(family, image, 3, depth, seed=11, frame_index=5, intrinsics=camera)
        assert not np.array_equal(a, apply_geometry(family, image, 3, depth, seed=12, frame_index=5,
                                                    intrinsics=camera)), family
        assert not np.array_equal(a, apply_geometry(family, image, 3, depth, seed=11, frame_index=6,
                                                    intrinsics=camera)), family


def _noise_correlation(image, depth, family, temporal: bool) -> float:
    """Correlation between the noise residuals (output minus the noise-free output) of two consecutive frames."""
    clean = image.astype(np.float64)
    if family == "low_light":
        p = parameters_for(family, 4)
        dark = linear_to_srgb(srgb_to_linear(image.astype(np.float32) / 255) * p.exposure_factor) ** p.gamma
        clean = np.clip(np.rint(dark * 255), 0, 255)
    state = {} if temporal else None
    residuals = []
    for frame in range(2):
        out = apply_geometry(family, image, 4, depth, seed=5, frame_index=frame, temporal_state=state)
        residuals.append(out.astype(np.float64) - clean)
    return float(np.corrcoef(residuals[0].ravel(), residuals[1].ravel())[0, 1])


@pytest.mark.parametrize("family", ["iso_noise", "low_light"])
def test_temporal_state_makes_noise_evolve_slowly(tum_small, family):
    image, depth, _ = tum_small
    redraw, coherent = (_noise_correlation(image, depth, family, t) for t in (False, True))
    print(f"{family}: frame-to-frame noise residual correlation redraw {redraw:.2f}, temporal {coherent:.2f}")
    assert abs(redraw) < 0.25  # only rounding and clipping at black/white correlate independent draws
    assert coherent > redraw + 0.3


def test_temporal_rain_drops_fall_consistently(kitti):
    sequence, index, rgb, depth = kitti
    image = cv2.resize(rgb, (rgb.shape[1] // 2, rgb.shape[0] // 2), interpolation=cv2.INTER_AREA)
    depth = prepare_depth(cv2.resize(depth, image.shape[1::-1], interpolation=cv2.INTER_NEAREST), image.shape[:2],
                          GeometryFamily.RAIN, index)
    k = sequence.intrinsics
    camera = (k.fx / 2, k.fy / 2, k.cx / 2, k.cy / 2)
    params = parameters_for("rain", 4)
    veil = rain_veil(image.astype(np.float32) / 255, depth, params) * 255
    state: dict = {}
    dt = 0.0005  # drops move a few pixels between the two frames

    def coherent(frame: int) -> np.ndarray:
        return apply_geometry("rain", image, 4, depth, seed=6, frame_index=frame, temporal_state=state,
                              intrinsics=camera, frame_interval_s=dt)

    outs = [coherent(0), coherent(1)]
    first = state["rain"]["drops"].copy()
    coherent(2)
    second = state["rain"]["drops"]
    stayed = np.isclose(second[:, 2], first[:, 2])  # respawned drops get a new depth
    assert stayed.mean() > 0.9
    assert np.allclose(second[stayed, 1] - first[stayed, 1], params.fall_speed_m_s * dt)
    redraw = [apply_geometry("rain", image, 4, depth, seed=6, frame_index=f, intrinsics=camera) for f in range(2)]

    def streaks(out: np.ndarray) -> np.ndarray:  # the added layer, minus its smooth mean (occlusion pattern)
        layer = (out.astype(np.float64) - veil).mean(axis=2)
        return (layer - cv2.GaussianBlur(layer, (0, 0), 4.0)).ravel()

    corr = [np.corrcoef(streaks(a), streaks(b))[0, 1] for a, b in (outs, redraw)]
    print(f"rain: consecutive-frame streak-layer correlation temporal {corr[0]:.2f}, redraw {corr[1]:.2f}")
    assert corr[0] > 0.8
    assert corr[0] > corr[1] + 0.3


def test_temporal_focus_does_not_jump_with_depth(tum_small):
    image, depth, camera = tum_small
    state: dict = {}
    apply_geometry("near_focus", image, 3, depth, seed=0, frame_index=0, temporal_state=state, intrinsics=camera)
    before = state["near_focus"]["focus_m"]
    apply_geometry("near_focus", image, 3, depth * 2, seed=0, frame_index=1, temporal_state=state, intrinsics=camera)
    after = state["near_focus"]["focus_m"]
    assert before < after < 2 * before * 0.8  # moves toward, but not all the way to, the doubled focus distance


def test_missing_depth_raises_naming_the_frame(tum_small):
    image, depth, camera = tum_small
    with pytest.raises(MissingDepthError, match=r"frame 7 .*fog"):
        apply_geometry("fog", image, 2, None, seed=0, frame_index=7)
    with pytest.raises(MissingDepthError, match="frame 3"):
        apply_geometry("rain", image, 2, np.full(depth.shape, np.nan, np.float32), seed=0, frame_index=3)
    for family in ("iso_noise", "low_light"):  # sensor effects need no depth
        assert apply_geometry(family, image, 2, None, seed=0).shape == image.shape


def test_bad_inputs_are_refused_clearly(tum_small):
    image, depth, _ = tum_small
    with pytest.raises(ValueError, match="unknown geometry-aware corruption family 'haze'"):
        apply_geometry("haze", image, 1, depth, seed=0)
    with pytest.raises(ValueError, match="severity"):
        apply_geometry("fog", image, 6, depth, seed=0)
    with pytest.raises(ValueError, match="HxWx3 uint8"):
        apply_geometry("fog", image[..., 0], 1, depth, seed=0)
    with pytest.raises(ValueError, match="depth shape"):
        apply_geometry("fog", image, 1, depth[:10], seed=0)


def test_unknown_depth_is_filled_between_known_values():
    depth = np.full((40, 40), np.nan, np.float32)
    depth[:, :10], depth[:, 30:] = 2.0, 4.0
    filled = prepare_depth(depth, depth.shape, GeometryFamily.FOG, 0)
    assert np.isfinite(filled).all() and np.all(filled[:, :10] == 2.0) and np.all(filled[:, 30:] == 4.0)
    assert 2.0 <= filled[:, 10:30].min() and filled[:, 10:30].max() <= 4.0


def test_long_parameter_table_and_temporal_statements_cover_every_family():
    table = parameter_table()
    assert set(table["family"]) == set(FAMILIES) and set(table["severity"]) == set(SEVERITIES)
    assert not table["value"].isna().any()
    fog = table[(table.family == "fog") & (table.parameter == "beta_per_m")].set_index("severity")["value"]
    assert fog.to_dict() == severity_parameters("fog")["beta_per_m"].to_dict()
    assert set(temporal_behaviour_table().index) == set(FAMILIES)


def _sharpness(gray: np.ndarray, mask: np.ndarray) -> float:
    return float(np.abs(cv2.Laplacian(gray.astype(np.float64), cv2.CV_64F))[mask].mean())


@pytest.mark.parametrize("family, sharp_side", [("near_focus", "near"), ("far_focus", "far")])
def test_focus_keeps_its_focal_plane_sharp_and_blurs_the_other_depths(tum, family, sharp_side):
    sequence, index, rgb, depth = tum
    known = np.isfinite(depth) & (depth > 0)
    near = known & (depth < np.nanquantile(depth, 0.2))
    far = known & (depth > np.nanquantile(depth, 0.8))
    gray = cv2.cvtColor(rgb, cv2.COLOR_RGB2GRAY)
    out = cv2.cvtColor(apply_geometry(family, rgb, 4, depth, 0, intrinsics=sequence.intrinsics), cv2.COLOR_RGB2GRAY)
    kept = {side: _sharpness(out, m) / _sharpness(gray, m) for side, m in (("near", near), ("far", far))}
    other = "far" if sharp_side == "near" else "near"
    print(f"{family}: Laplacian energy kept near {kept['near']:.2f}, far {kept['far']:.2f}")
    assert kept[sharp_side] > 2 * kept[other]


def test_flash_brightens_near_surfaces_more_than_far_ones(tum):
    sequence, index, rgb, depth = tum
    known = np.isfinite(depth) & (depth > 0)
    lin_in = srgb_to_linear(rgb.astype(np.float32) / 255).mean(axis=2)
    means = []
    for severity in SEVERITIES:
        out = apply_geometry("flash", rgb, severity, depth, 0, intrinsics=sequence.intrinsics)
        means.append(out.mean())
        if severity == 2:
            gain = srgb_to_linear(out.astype(np.float32) / 255).mean(axis=2) / np.maximum(lin_in, 1e-3)
            usable = known & (lin_in > 0.02) & (out.max(axis=2) < 250)
            rho = stats.spearmanr(depth[usable], gain[usable]).statistic
            print(f"flash s2: Spearman(depth, brightness gain) = {rho:.3f}")
            assert rho < -0.7
    assert all(a < b for a, b in zip(means, means[1:])), means


# --- rain fixed in the world (temporal_state + camera_pose) ----------------------------------------------------

def _pose(translation=(0.0, 0.0, 0.0), roll_deg: float = 0.0) -> np.ndarray:
    """Camera-to-world pose: a roll about the optical axis and a translation (camera axes x right, y down, z ahead)."""
    c, s = np.cos(np.radians(roll_deg)), np.sin(np.radians(roll_deg))
    pose = np.eye(4)
    pose[:3, :3] = [[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]]
    pose[:3, 3] = translation
    return pose


def _project(points: np.ndarray, camera) -> np.ndarray:
    fx, fy, cx, cy = camera
    return np.stack([points[:, 0] * fx / points[:, 2] + cx, points[:, 1] * fy / points[:, 2] + cy], axis=1)


def test_world_fixed_rain_expands_from_the_principal_point_under_forward_motion(tum_small):
    image, _, camera = tum_small
    open_air = np.full(image.shape[:2], 50.0, np.float32)  # nothing occludes the drops
    params, dt, forward = parameters_for("rain", 3), 0.0005, 0.4
    world: dict = {}
    fixed: dict = {}
    for frame, z in enumerate((0.0, forward)):
        for state, pose in ((world, _pose((0, 0, z))), (fixed, None)):
            apply_geometry("rain", image, 3, open_air, seed=9, frame_index=frame, temporal_state=state,
                           intrinsics=camera, frame_interval_s=dt, camera_pose=pose)
        if frame == 0:
            first_world = world["rain"]["drops_world"].copy()
            first_ids = world["rain"]["drop_ids"].copy()
            first_fixed = fixed["rain"]["drops"].copy()
    rain = world["rain"]
    ids, before_index, after_index = np.intersect1d(first_ids, rain["drop_ids"], return_indices=True)
    assert len(ids) > 0.5 * len(first_ids)
    step = params.fall_speed_m_s * dt * rain["fall_unit_world"]
    assert np.allclose(rain["drops_world"][after_index], first_world[before_index] + step)  # fixed in the world
    centre = np.array(camera[2:4])
    before = _project(first_world[before_index], camera) - centre
    after = _project(rain["drops_world"][after_index] - [0, 0, forward], camera) - centre
    radial_growth = np.linalg.norm(after, axis=1) / np.linalg.norm(before, axis=1)
    outward = np.sum(after * before, axis=1) / np.linalg.norm(before, axis=1) ** 2  # projection on the old ray
    print(f"forward {forward} m: median radial growth of persisting drops x{np.median(radial_growth):.3f} "
          f"({(radial_growth > 1).mean():.1%} moved outward)")
    assert (radial_growth > 1.0).mean() > 0.97 and np.median(outward) > 1.02
    z_before = first_world[before_index, 2]
    expected = z_before / (z_before - forward)  # pinhole: image radius scales with 1/z
    assert np.allclose(np.median(radial_growth / expected), 1.0, atol=0.01)
    moved_fixed = fixed["rain"]["drops"]  # camera-fixed drops (respawned in place) ignore the camera's motion
    same = np.isclose(moved_fixed[:, 2], first_fixed[:, 2])
    growth = np.linalg.norm(_project(moved_fixed[same], camera) - centre, axis=1) / \
        np.linalg.norm(_project(first_fixed[same], camera) - centre, axis=1)
    assert same.mean() > 0.9 and abs(np.median(growth) - 1.0) < 0.01


def test_world_fixed_rain_keeps_its_density_and_enters_where_space_becomes_visible(tum_small):
    image, _, camera = tum_small
    open_air = np.full(image.shape[:2], 50.0, np.float32)
    params = parameters_for("rain", 2)
    state: dict = {}
    counts, entered_far = [], []
    for frame in range(5):
        apply_geometry("rain", image, 2, open_air, seed=2, frame_index=frame, temporal_state=state,
                       intrinsics=camera, frame_interval_s=0.05, camera_pose=_pose((0, 0, 0.5 * frame)))
        rain = state["rain"]
        counts.append(len(rain["drop_ids"]))
        if frame:
            new = rain["drop_ids"] >= previous_next  # noqa: F821 (bound at the end of the previous frame)
            cam = rain["drops_world"][new] - [0, 0, 0.5 * frame]
            uv = _project(cam, camera)
            interior = (uv[:, 0] > 0.2 * image.shape[1]) & (uv[:, 0] < 0.8 * image.shape[1]) & \
                (uv[:, 1] > 0.2 * image.shape[0]) & (uv[:, 1] < 0.8 * image.shape[0])
            entered_far.append(np.mean(cam[interior, 2] > params.z_far_m - 0.6))  # the camera moved 0.5 m
        previous_next = rain["next_drop_id"]  # noqa: F841 (read on the next frame)
    print(f"drop counts over 5 frames moving 0.5 m/frame: {counts}; share of new interior drops entering far: "
          f"{np.round(entered_far, 3)}")
    assert max(counts) / min(counts) < 1.1  # a Poisson process of constant density, not accumulating or draining
    assert min(entered_far) > 0.95  # moving forward, new drops appear far away, not in front of the lens


def test_world_fixed_rain_streaks_turn_with_the_camera_roll(kitti):
    sequence, index, rgb, depth = kitti
    image = cv2.resize(rgb, (rgb.shape[1] // 2, rgb.shape[0] // 2), interpolation=cv2.INTER_AREA)
    depth = prepare_depth(cv2.resize(depth, image.shape[1::-1], interpolation=cv2.INTER_NEAREST), image.shape[:2],
                          GeometryFamily.RAIN, index)
    k = sequence.intrinsics
    camera = (k.fx / 2, k.fy / 2, k.cx / 2, k.cy / 2)
    params = parameters_for("rain", 5)
    veil = rain_veil(image.astype(np.float32) / 255, depth, params).mean(axis=2) * 255
    angles = []
    for roll in (0.0, 30.0):
        state: dict = {}
        apply_geometry("rain", image, 5, depth, seed=3, frame_index=0, temporal_state=state, intrinsics=camera,
                       camera_pose=_pose())
        out = apply_geometry("rain", image, 5, depth, seed=3, frame_index=1, temporal_state=state,
                             intrinsics=camera, camera_pose=_pose(roll_deg=roll))
        angles.append(_structure_coherence(out.mean(axis=2) - veil)[1])
    print(f"streak angle from vertical: camera upright {angles[0]:.1f} deg, rolled 30 deg {angles[1]:.1f} deg")
    assert abs(abs(angles[0]) - params.wind_angle_deg) < 6.0
    # rolling the camera by +30 deg about its optical axis turns the world-vertical fall by +30 deg in the image
    # (the structure-tensor angle carries a few degrees of bias from the per-layer angle jitter and occlusions)
    assert abs(angles[1] - angles[0] - 30.0) < 8.0


def test_camera_pose_leaves_the_default_unchanged_and_is_checked(tum_small):
    image, depth, camera = tum_small
    plain = apply_geometry("rain", image, 2, depth, seed=1, intrinsics=camera)
    posed = apply_geometry("rain", image, 2, depth, seed=1, intrinsics=camera, camera_pose=_pose((1, 2, 3)))
    assert np.array_equal(plain, posed)  # without temporal_state every frame is redrawn: the pose is irrelevant
    assert np.array_equal(apply_geometry("fog", image, 2, depth, seed=1, temporal_state={}, camera_pose=_pose()),
                          apply_geometry("fog", image, 2, depth, seed=1, temporal_state={}))
    state: dict = {}
    apply_geometry("rain", image, 2, depth, seed=1, temporal_state=state, intrinsics=camera, camera_pose=_pose())
    with pytest.raises(ValueError, match="frame 1 .*needs camera_pose"):
        apply_geometry("rain", image, 2, depth, seed=1, frame_index=1, temporal_state=state, intrinsics=camera)
    with pytest.raises(ValueError, match="4x4 camera-to-world"):
        apply_geometry("rain", image, 2, depth, seed=1, frame_index=2, temporal_state=state, intrinsics=camera,
                       camera_pose=np.eye(3))
    camera_fixed: dict = {}
    apply_geometry("rain", image, 2, depth, seed=1, temporal_state=camera_fixed, intrinsics=camera)
    with pytest.raises(ValueError, match="camera-fixed drops"):
        apply_geometry("rain", image, 2, depth, seed=1, frame_index=1, temporal_state=camera_fixed,
                       intrinsics=camera, camera_pose=_pose())
