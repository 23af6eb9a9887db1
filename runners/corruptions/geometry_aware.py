"""Geometry-aware corruptions (3D Common Corruptions style): fog, focus, flash, rain driven by metric depth; sensor noise."""
from __future__ import annotations

from dataclasses import dataclass
from typing import Any, Callable

import cv2
import numpy as np

from runners.corruptions.depth import MissingDepthError
from runners.corruptions.geometry_params import (
    FlashParameters,
    FocusParameters,
    FogParameters,
    GeometryFamily,
    IsoNoiseParameters,
    LowLightParameters,
    RainParameters,
    family_of,
    parameters_for,
)
from runners.vocabulary import UnknownFamilyError

TEMPORAL_RHO = 0.9            # AR(1) frame-to-frame correlation of the noise field in temporal mode
FOCUS_EMA = 0.8               # weight of the previous focus distance / flash power in temporal mode
DISK_FULL_RES_MAX_PX = 6.0     # disks wider than twice this are blurred on a downsampled image
FOG_DRIFT_SIGMA = 0.03        # log-step of the fog density random walk in temporal mode
FOG_DRIFT_BOUNDS = (0.8, 1.25)
DEFAULT_FRAME_INTERVAL_S = 0.1  # KITTI 10 Hz; pass frame_interval_s for other rates
RAIN_MARGIN = 0.1             # drops are spawned this fraction of the image size beyond every border
RAIN_LAYERS = 12              # geometric depth layers between z_near and z_far
RAIN_ANGLE_JITTER_DEG = 2.0


def _validate_image(image: np.ndarray) -> None:
    if not isinstance(image, np.ndarray) or image.dtype != np.uint8 or image.ndim != 3 or image.shape[2] != 3:
        got = getattr(image, "shape", None), getattr(image, "dtype", type(image))
        raise ValueError(f"image must be an HxWx3 uint8 RGB array, got shape/dtype {got}")


def camera_of(intrinsics: Any, shape: tuple[int, int]) -> tuple[float, float, float, float]:
    """(fx, fy, cx, cy) from a tuple (fx, fy, cx, cy[, w, h]), an object with those attributes, or None.

    With ``None`` the camera is assumed to have fx = fy = image width (a ~53 degree field of view), centred.
    """
    height, width = shape
    if intrinsics is None:
        return float(width), float(width), width / 2.0, height / 2.0
    if all(hasattr(intrinsics, k) for k in ("fx", "fy", "cx", "cy")):
        return float(intrinsics.fx), float(intrinsics.fy), float(intrinsics.cx), float(intrinsics.cy)
    values = list(intrinsics)
    if len(values) < 4:
        raise ValueError(f"intrinsics must give fx, fy, cx, cy; got {intrinsics!r}")
    return tuple(float(v) for v in values[:4])  # type: ignore[return-value]


def prepare_depth(depth_m: np.ndarray | None, shape: tuple[int, int], family: GeometryFamily,
                  frame_index: int) -> np.ndarray:
    """Validated float32 metric depth; unknown pixels (NaN, <= 0, inf) filled smoothly in inverse depth (push-pull)."""
    where = f"frame {frame_index} ({family.value})"
    if depth_m is None:
        raise MissingDepthError(f"{where}: family {family.value!r} needs metric depth but none was given")
    depth = np.asarray(depth_m, dtype=np.float32)
    if depth.shape != tuple(shape):
        raise ValueError(f"{where}: depth shape {depth.shape} does not match image shape {tuple(shape)}")
    known = np.isfinite(depth) & (depth > 0)
    if not known.any():
        raise MissingDepthError(f"{where}: depth map has no valid pixel (all NaN/0)")
    if known.all():
        return depth
    inverse = np.where(known, 1.0 / np.where(known, depth, 1.0), 0.0).astype(np.float32)
    filled = push_pull_fill(inverse, known.astype(np.float32))
    return (1.0 / np.maximum(filled, 1e-6)).astype(np.float32)


def push_pull_fill(values: np.ndarray, weights: np.ndarray) -> np.ndarray:
    """Fill pixels of zero weight smoothly from their surroundings (push-pull / pyramid normalised convolution).

    Known pixels keep their values; holes take the weight-averaged value of the coarsest pyramid level that sees
    known pixels around them, blended across levels so the fill is smooth instead of Voronoi-blocky.
    """
    if min(values.shape) <= 2 or weights.all():
        return np.where(weights > 0, values, values[weights > 0].mean() if weights.any() else 0.0)
    small_w = cv2.resize(weights, (max(1, values.shape[1] // 2), max(1, values.shape[0] // 2)),
                         interpolation=cv2.INTER_AREA)
    small_v = cv2.resize(values * weights, small_w.shape[::-1], interpolation=cv2.INTER_AREA)
    with np.errstate(divide="ignore", invalid="ignore"):
        small_v = np.where(small_w > 0, small_v / small_w, 0.0).astype(np.float32)
    coarse = push_pull_fill(small_v, np.minimum(small_w * 4.0, 1.0).astype(np.float32))
    coarse = cv2.resize(coarse, values.shape[::-1], interpolation=cv2.INTER_LINEAR)
    return (weights * values + (1.0 - weights) * coarse).astype(np.float32)


def srgb_to_linear(x: np.ndarray) -> np.ndarray:
    """sRGB-encoded values in [0, 1] to linear radiance."""
    return np.where(x <= 0.04045, x / 12.92, ((x + 0.055) / 1.055) ** 2.4).astype(np.float32)


def linear_to_srgb(x: np.ndarray) -> np.ndarray:
    """Linear radiance in [0, 1] to sRGB-encoded values."""
    x = np.clip(x, 0.0, 1.0)
    return np.where(x <= 0.0031308, x * 12.92, 1.055 * np.power(x, 1 / 2.4) - 0.055).astype(np.float32)


def _to_uint8(x: np.ndarray) -> np.ndarray:
    return np.clip(np.rint(x * 255.0), 0, 255).astype(np.uint8)


# --- fog -------------------------------------------------------------------------------------------------------

def fog_transmittance(depth: np.ndarray, beta_per_m: float) -> np.ndarray:
    """Beer-Lambert transmittance t = exp(-beta * d): 1 at the camera, falling with metric depth."""
    return np.exp(-beta_per_m * depth).astype(np.float32)


def _fog(img: np.ndarray, depth: np.ndarray, p: FogParameters, state: dict | None,
         rng: np.random.Generator) -> np.ndarray:
    beta = p.beta_per_m
    if state is not None:
        drift = state.get("beta_factor", 1.0) * float(np.exp(rng.normal(0.0, FOG_DRIFT_SIGMA)))
        state["beta_factor"] = float(np.clip(drift, *FOG_DRIFT_BOUNDS))
        beta *= state["beta_factor"]
    t = fog_transmittance(depth, beta)[..., None]
    return img * t + p.airlight * (1.0 - t)


# --- focus -----------------------------------------------------------------------------------------------------

def circle_of_confusion_px(depth: np.ndarray, focus_m: float, aperture_m: float, fx: float) -> np.ndarray:
    """Thin-lens blur-circle diameter in pixels, A * fx * |1/s - 1/d| (focal length << focus distance)."""
    return (aperture_m * fx * np.abs(1.0 / focus_m - 1.0 / depth)).astype(np.float32)


def _disk_blur(img: np.ndarray, diameter_px: float) -> np.ndarray:
    """Uniform (pillbox) blur of a given diameter; wide disks are applied at reduced resolution (same look, ~k^2 faster)."""
    if diameter_px < 1.0:
        return img
    factor = int(diameter_px // DISK_FULL_RES_MAX_PX)
    if factor >= 2:
        height, width = img.shape[:2]
        small = cv2.resize(img, (max(1, width // factor), max(1, height // factor)), interpolation=cv2.INTER_AREA)
        blurred = _disk_blur(small, diameter_px / factor)
        return cv2.resize(blurred, (width, height), interpolation=cv2.INTER_LINEAR)
    radius = diameter_px / 2.0
    size = int(np.ceil(radius)) * 2 + 1
    yy, xx = np.mgrid[:size, :size] - size // 2
    kernel = np.clip(radius + 0.5 - np.hypot(xx, yy), 0.0, 1.0).astype(np.float32)  # anti-aliased disk
    kernel /= kernel.sum()
    return cv2.filter2D(img, -1, kernel, borderType=cv2.BORDER_REFLECT)


def _focus(img: np.ndarray, depth: np.ndarray, p: FocusParameters, fx: float, state: dict | None) -> np.ndarray:
    focus = float(np.quantile(depth, p.focus_quantile))
    if state is not None and "focus_m" in state:  # EMA in inverse depth (diopters), the lens's own coordinate
        inv = FOCUS_EMA / state["focus_m"] + (1.0 - FOCUS_EMA) / focus
        focus = 1.0 / inv
    if state is not None:
        state["focus_m"] = focus
    coc = np.minimum(circle_of_confusion_px(depth, focus, p.aperture_m, fx), p.max_coc_px)
    top = float(coc.max())
    if top < 1.0:
        return img
    diameters = np.linspace(0.0, top, p.layers)
    position = coc / diameters[1] if p.layers > 1 else np.zeros_like(coc)
    lower = np.clip(np.floor(position).astype(int), 0, p.layers - 1)
    weight = np.clip(position - lower, 0.0, 1.0)
    out = np.empty_like(img)
    previous = None
    for k, diameter in enumerate(diameters):  # pixel blur = linear blend of the two bracketing blur layers
        blurred = _disk_blur(img, diameter)
        if previous is not None:
            here = lower == k - 1
            w = weight[here][:, None]
            out[here] = previous[here] * (1.0 - w) + blurred[here] * w
        previous = blurred
    top_layer = lower == p.layers - 1
    out[top_layer] = previous[top_layer]
    return out


# --- flash -----------------------------------------------------------------------------------------------------

def _ray_cosine(shape: tuple[int, int], camera: tuple[float, float, float, float]) -> np.ndarray:
    fx, fy, cx, cy = camera
    v, u = np.mgrid[: shape[0], : shape[1]].astype(np.float32)
    return 1.0 / np.sqrt(1.0 + ((u - cx) / fx) ** 2 + ((v - cy) / fy) ** 2)


def flash_irradiance(depth: np.ndarray, camera: tuple[float, float, float, float], equal_light_m: float,
                     beam_exponent: float) -> np.ndarray:
    """Flash irradiance relative to ambient: (d_eq / range)^2 * cos(theta)^n, range = depth / cos(theta)."""
    cos = _ray_cosine(depth.shape, camera)
    distance = depth / cos
    return ((equal_light_m / distance) ** 2 * cos ** beam_exponent).astype(np.float32)


def _flash(img: np.ndarray, depth: np.ndarray, p: FlashParameters, camera, state: dict | None) -> np.ndarray:
    equal_light = p.equal_light_depth_fraction * float(np.median(depth))
    if state is not None and "equal_light_m" in state:
        equal_light = FOCUS_EMA * state["equal_light_m"] + (1.0 - FOCUS_EMA) * equal_light
    if state is not None:
        state["equal_light_m"] = equal_light
    lin = srgb_to_linear(img)
    light = p.ambient + flash_irradiance(depth, camera, equal_light, p.beam_exponent)[..., None]
    return linear_to_srgb(lin * light)


# --- sensor noise ----------------------------------------------------------------------------------------------

def _sensor_noise(lin: np.ndarray, electrons_at_white: float, read_noise_e: float, state: dict | None,
                  rng: np.random.Generator) -> np.ndarray:
    """Photo-electrons with Poisson shot noise and Gaussian read noise, returned as linear radiance."""
    signal = np.clip(lin, 0.0, 1.0) * electrons_at_white
    if state is None:
        electrons = rng.poisson(signal).astype(np.float32) + rng.normal(0.0, read_noise_e, lin.shape)
    else:  # Gaussian approximation of the shot noise so that the field can evolve as AR(1)
        fresh = rng.standard_normal(lin.shape).astype(np.float32)
        previous = state.get("noise_field")
        if previous is None or previous.shape != lin.shape:
            field = fresh
        else:
            field = TEMPORAL_RHO * previous + np.sqrt(1.0 - TEMPORAL_RHO ** 2) * fresh
        state["noise_field"] = field
        electrons = signal + np.sqrt(signal + read_noise_e ** 2) * field
    return (electrons / electrons_at_white).astype(np.float32)


def _iso_noise(img: np.ndarray, p: IsoNoiseParameters, state: dict | None, rng: np.random.Generator) -> np.ndarray:
    return linear_to_srgb(_sensor_noise(srgb_to_linear(img), p.electrons_at_white, p.read_noise_e, state, rng))


def _low_light(img: np.ndarray, p: LowLightParameters, state: dict | None, rng: np.random.Generator) -> np.ndarray:
    dark = srgb_to_linear(img) * p.exposure_factor
    noisy = _sensor_noise(dark, p.electrons_at_white, p.read_noise_e, state, rng)
    return linear_to_srgb(noisy) ** p.gamma


# --- rain ------------------------------------------------------------------------------------------------------

def _frustum_volume(z_near: float, z_far: float, shape, camera) -> float:
    fx, fy, _, _ = camera
    return (shape[1] / fx) * (shape[0] / fy) * (z_far ** 3 - z_near ** 3) / 3.0


def _sample_drop_depths(count: int, p: RainParameters, rng: np.random.Generator) -> np.ndarray:
    """Depths uniform in frustum volume (pdf proportional to z^2)."""
    u = rng.random(count)
    return np.cbrt(p.z_near_m ** 3 + u * (p.z_far_m ** 3 - p.z_near_m ** 3))


def _spawn_drops(count: int, p: RainParameters, shape, camera, rng: np.random.Generator,
                 above_view: bool = False) -> np.ndarray:
    """Drops as rows (X, Y, Z) in camera coordinates [m], uniform over the (margin-extended) view or just above it."""
    fx, fy, cx, cy = camera
    z = _sample_drop_depths(count, p, rng)
    u = rng.uniform(-RAIN_MARGIN * shape[1], (1 + RAIN_MARGIN) * shape[1], count)
    top = -RAIN_MARGIN * shape[0]
    v = rng.uniform(top - 0.3 * shape[0], top, count) if above_view else rng.uniform(top, (1 + RAIN_MARGIN) * shape[0],
                                                                                        count)
    return np.stack([(u - cx) * z / fx, (v - cy) * z / fy, z], axis=1)


def _rain_drops(p: RainParameters, shape, camera, state: dict | None, rng: np.random.Generator,
                frame_interval_s: float) -> np.ndarray:
    margin_area = (1 + 2 * RAIN_MARGIN) ** 2  # drops are spawned over the view plus a margin on every side
    count_expected = p.drops_per_m3 * _frustum_volume(p.z_near_m, p.z_far_m, shape, camera) * margin_area
    if state is None or "drops" not in state:
        drops = _spawn_drops(int(rng.poisson(count_expected)), p, shape, camera, rng)
    else:
        drops = state["drops"].copy()
        fall = p.fall_speed_m_s * frame_interval_s
        drops[:, 1] += fall
        drops[:, 0] += fall * np.tan(np.radians(p.wind_angle_deg))
        fx, fy, cx, cy = camera
        v = drops[:, 1] * fy / drops[:, 2] + cy
        left = v > shape[0] * (1 + RAIN_MARGIN)
        drops[left] = _spawn_drops(int(left.sum()), p, shape, camera, rng, above_view=True)
    if state is not None:
        state["drops"] = drops
    return drops


def _checked_pose(camera_pose: Any, frame_index: int) -> np.ndarray:
    pose = np.asarray(camera_pose, dtype=np.float64)
    if pose.shape != (4, 4) or not np.isfinite(pose).all():
        raise ValueError(f"frame {frame_index} (rain): camera_pose must be a finite 4x4 camera-to-world matrix, "
                         f"got shape {pose.shape}")
    return pose


def world_to_camera(points_world: np.ndarray, camera_to_world: np.ndarray) -> np.ndarray:
    """Rows (X, Y, Z) in the world frame expressed in the camera of a 4x4 camera-to-world pose."""
    return (points_world - camera_to_world[:3, 3]) @ camera_to_world[:3, :3]


def camera_to_world(points_camera: np.ndarray, camera_to_world_pose: np.ndarray) -> np.ndarray:
    """Rows (X, Y, Z) in a camera expressed in the world frame."""
    return points_camera @ camera_to_world_pose[:3, :3].T + camera_to_world_pose[:3, 3]


def in_drop_volume(points_camera: np.ndarray, p: RainParameters, shape, camera) -> np.ndarray:
    """Whether camera-frame points lie in the drop volume: z_near..z_far, projecting into the margin-extended view."""
    fx, fy, cx, cy = camera
    z = points_camera[:, 2]
    inside = (z >= p.z_near_m) & (z <= p.z_far_m)
    safe_z = np.where(inside, z, 1.0)
    u = points_camera[:, 0] * fx / safe_z + cx
    v = points_camera[:, 1] * fy / safe_z + cy
    return inside & (u >= -RAIN_MARGIN * shape[1]) & (u <= (1 + RAIN_MARGIN) * shape[1]) & \
        (v >= -RAIN_MARGIN * shape[0]) & (v <= (1 + RAIN_MARGIN) * shape[0])


def _world_rain_drops(p: RainParameters, shape, camera, state: dict, rng: np.random.Generator,
                      frame_interval_s: float, pose: np.ndarray) -> np.ndarray:
    """Drops fixed in the world (falling by v*dt), re-projected into the current camera; returns camera coordinates.

    Fall direction: the first camera's image-down axis tilted by the wind angle toward its x axis. Drops that
    leave the drop volume are dropped; drops enter as a Poisson process of the same density over the part of the
    current volume that was outside the previous one (one fall step earlier): candidates are drawn uniformly in
    the current volume and kept only if they were not visible before, so rain enters from above when the camera
    stands still, from far away when it moves forward and from the side when it turns, with no popping.
    """
    margin_area = (1 + 2 * RAIN_MARGIN) ** 2
    count_expected = p.drops_per_m3 * _frustum_volume(p.z_near_m, p.z_far_m, shape, camera) * margin_area
    if "drops_world" not in state:
        fresh = _spawn_drops(int(rng.poisson(count_expected)), p, shape, camera, rng)
        state["fall_unit_world"] = pose[:3, :3] @ np.array([np.tan(np.radians(p.wind_angle_deg)), 1.0, 0.0])
        state["drops_world"] = camera_to_world(fresh, pose)
        state["drop_ids"] = np.arange(len(fresh))
        state["next_drop_id"] = len(fresh)
        state["pose"] = pose
        return fresh
    step = p.fall_speed_m_s * frame_interval_s * state["fall_unit_world"]
    moved = state["drops_world"] + step
    kept = in_drop_volume(world_to_camera(moved, pose), p, shape, camera)
    candidates = camera_to_world(_spawn_drops(int(rng.poisson(count_expected)), p, shape, camera, rng), pose)
    entering = ~in_drop_volume(world_to_camera(candidates - step, state["pose"]), p, shape, camera)
    new_ids = state["next_drop_id"] + np.arange(int(entering.sum()))
    state["drops_world"] = np.concatenate([moved[kept], candidates[entering]])
    state["drop_ids"] = np.concatenate([state["drop_ids"][kept], new_ids])
    state["next_drop_id"] = int(state["next_drop_id"] + len(new_ids))
    state["pose"] = pose
    return world_to_camera(state["drops_world"], pose)


def _line_kernel(length_px: float, width_px: float, angle_rad: float) -> np.ndarray:
    """Unnormalised streak kernel: a line of ones (anti-aliased) from the origin along the fall direction."""
    reach = int(np.ceil(length_px + width_px)) + 1
    kernel = np.zeros((2 * reach + 1, 2 * reach + 1), np.float32)
    end = (reach + length_px * np.sin(angle_rad), reach + length_px * np.cos(angle_rad))
    cv2.line(kernel, (reach * 16, reach * 16), (int(round(end[0] * 16)), int(round(end[1] * 16))), 1.0,
             max(1, int(round(width_px))), cv2.LINE_AA, shift=4)
    return kernel


def _drops_by_layer(drops: np.ndarray, edges: np.ndarray, fx: float, fy: float, cx: float,
                    cy: float) -> list[tuple[np.ndarray, np.ndarray]]:
    """Projected pixels (u, v) of the drops in each depth layer [edges[k], edges[k+1]).

    Why: a frame holds 10^5..10^6 drops, and four float comparisons of every drop for each of the 12 layers cost
    most of a rain frame. The layer of each drop is found once (13 comparisons summed in int16), and a layer's drops are
    then one integer comparison away. A layer's splat counts are integers, so which drops it holds, not their
    order, is what the output depends on: the frames are the same bits as before."""
    z = np.ascontiguousarray(drops[:, 2])
    layer = np.full(len(z), -1, dtype=np.int16)  # the number of edges <= z, less one: edges[k] <= z < edges[k + 1]
    for edge in edges:
        layer += z >= edge
    u = np.rint(drops[:, 0] * fx / drops[:, 2] + cx).astype(np.int64)
    v = np.rint(drops[:, 1] * fy / drops[:, 2] + cy).astype(np.int64)
    chosen = [np.flatnonzero(layer == k) for k in range(len(edges) - 1)]
    return [(u[index], v[index]) for index in chosen]


def render_rain_layers(drops: np.ndarray, p: RainParameters, shape, camera, rng: np.random.Generator,
                       fall_direction_camera: np.ndarray | None = None) -> list[tuple[float, np.ndarray]]:
    """Streak opacity maps per depth layer as (layer depth [m], HxW alpha), farthest first.

    Per layer, drops are splatted at their projected positions and convolved with a streak kernel of length
    v*T*fx/z (motion during the exposure) and width D*fx/z; thin far streaks are fainter (alpha scales with
    width below 1 px) and near ones are defocused (sigma = blur_px_at_1m / z): long, wide, soft streaks near the
    camera, short faint ones far away. Layers are spaced geometrically so length varies little inside a layer.
    ``fall_direction_camera`` (the fall vector per unit of vertical fall, in this camera) sets the streak angle
    and foreshortening for a camera that has rotated since the rain started; default: the wind angle.
    """
    fx, fy, cx, cy = camera
    wind_deg, length_scale = p.wind_angle_deg, 1.0
    if fall_direction_camera is not None:
        fall = np.asarray(fall_direction_camera, dtype=np.float64)
        wind_deg = float(np.degrees(np.arctan2(fall[0], fall[1])))
        length_scale = float(np.hypot(fall[0], fall[1]) * np.cos(np.radians(p.wind_angle_deg)))
    height, width = shape
    edges = np.geomspace(p.z_near_m, p.z_far_m, RAIN_LAYERS + 1)
    layers: list[tuple[float, np.ndarray]] = []
    by_layer = _drops_by_layer(drops, edges, fx, fy, cx, cy)
    for layer in range(RAIN_LAYERS - 1, -1, -1):
        lo, hi = edges[layer], edges[layer + 1]
        mid = float(np.sqrt(lo * hi))
        length = p.fall_speed_m_s * p.exposure_s * fx / mid * length_scale
        width_px = p.drop_diameter_m * fx / mid
        reach = int(np.ceil(length + width_px)) + 1
        u, v = by_layer[layer]
        inside = (u >= -reach) & (u < width + reach) & (v >= -reach) & (v < height + reach)
        if not inside.any():
            continue
        padded_shape = (height + 2 * reach, width + 2 * reach)
        flat = (v[inside] + reach) * padded_shape[1] + (u[inside] + reach)
        pad = np.bincount(flat, minlength=padded_shape[0] * padded_shape[1]).reshape(padded_shape)
        pad = (pad * (p.streak_alpha * min(1.0, width_px))).astype(np.float32)
        angle = np.radians(wind_deg + rng.normal(0.0, RAIN_ANGLE_JITTER_DEG))
        kernel = _line_kernel(length, width_px, angle)
        streaks = cv2.filter2D(pad, -1, kernel, borderType=cv2.BORDER_CONSTANT)[reach:-reach, reach:-reach]
        sigma = p.blur_px_at_1m / mid
        if sigma > 0.3:
            streaks = cv2.GaussianBlur(streaks, (0, 0), sigma)
        layers.append((mid, np.clip(streaks, 0.0, 1.0)))
    return layers


def rain_veil(img: np.ndarray, depth: np.ndarray, p: RainParameters) -> np.ndarray:
    """The rain's attenuation (fog-like extinction toward the veil airlight) and global contrast loss, no streaks."""
    t = fog_transmittance(depth, p.attenuation_beta_per_m)[..., None]
    veiled = img * t + p.veil_airlight * (1.0 - t)
    mean = float(veiled.mean())
    return mean + (veiled - mean) * p.contrast


def _rain(img: np.ndarray, depth: np.ndarray, p: RainParameters, camera, state: dict | None,
          rng: np.random.Generator, frame_interval_s: float, camera_pose: Any = None,
          frame_index: int = 0) -> np.ndarray:
    out = rain_veil(img, depth, p)
    fall_direction = None
    world_mode = state is not None and (camera_pose is not None or "drops_world" in state)
    if world_mode:
        if camera_pose is None:
            raise ValueError(f"frame {frame_index} (rain): the temporal state holds world-fixed drops, so every "
                             f"frame needs camera_pose (4x4 camera-to-world)")
        if "drops" in state:
            raise ValueError(f"frame {frame_index} (rain): the temporal state holds camera-fixed drops from frames "
                             f"without camera_pose; pass camera_pose from the first frame on or never")
        pose = _checked_pose(camera_pose, frame_index)
        drops = _world_rain_drops(p, depth.shape, camera, state, rng, frame_interval_s, pose)
        fall_direction = pose[:3, :3].T @ state["fall_unit_world"]
    else:
        drops = _rain_drops(p, depth.shape, camera, state, rng, frame_interval_s)
    # Over-compositing every layer with the same streak radiance c: out*prod(1-a_k) + c*(1-prod(1-a_k)).
    transmitted = np.ones(depth.shape, np.float32)
    for layer_depth, alpha in render_rain_layers(drops, p, depth.shape, camera, rng, fall_direction):
        transmitted *= 1.0 - alpha * (depth > layer_depth)  # the scene occludes drops behind it
    transmitted = transmitted[..., None]
    return out * transmitted + p.streak_value * (1.0 - transmitted)


# --- entry point -----------------------------------------------------------------------------------------------

@dataclass(frozen=True)
class _Frame:
    """One frame's inputs to a renderer (float RGB in [0, 1], filled depth or None, the family's parameters)."""

    img: np.ndarray
    depth: np.ndarray | None
    params: Any
    camera: tuple[float, float, float, float]
    state: dict | None
    rng: np.random.Generator
    frame_interval_s: float
    camera_pose: Any
    frame_index: int


# Family -> the function that renders it: a new geometry-aware family is a row here, its parameters per severity
# (geometry_params.PARAMETERS) and its row of the family table (runners.vocabulary.FAMILIES).
RENDERERS: dict[GeometryFamily, Callable[[_Frame], np.ndarray]] = {
    GeometryFamily.FAR_FOCUS: lambda f: _focus(f.img, f.depth, f.params, f.camera[0], f.state),
    GeometryFamily.NEAR_FOCUS: lambda f: _focus(f.img, f.depth, f.params, f.camera[0], f.state),
    GeometryFamily.FLASH: lambda f: _flash(f.img, f.depth, f.params, f.camera, f.state),
    GeometryFamily.FOG: lambda f: _fog(f.img, f.depth, f.params, f.state, f.rng),
    GeometryFamily.ISO_NOISE: lambda f: _iso_noise(f.img, f.params, f.state, f.rng),
    GeometryFamily.LOW_LIGHT: lambda f: _low_light(f.img, f.params, f.state, f.rng),
    GeometryFamily.RAIN: lambda f: _rain(f.img, f.depth, f.params, f.camera, f.state, f.rng, f.frame_interval_s,
                                         f.camera_pose, f.frame_index),
}


def renderer(family: str | GeometryFamily) -> Callable[[_Frame], np.ndarray]:
    """The renderer of a geometry-aware family; ``UnknownFamilyError`` naming it when there is none."""
    fam = family_of(family)
    if fam not in RENDERERS:
        raise UnknownFamilyError(f"geometry-aware family {fam.value!r} has no renderer in geometry_aware.RENDERERS")
    return RENDERERS[fam]


def _rng(seed: int, frame_index: int, family: GeometryFamily, state: dict | None) -> np.random.Generator:
    code = list(GeometryFamily).index(family)
    if state is None:
        return np.random.default_rng([int(seed) & 0xFFFFFFFF, int(frame_index), code])
    if "rng" not in state:  # temporal mode: one stream per family, started from the seed, consumed in frame order
        state["rng"] = np.random.default_rng([int(seed) & 0xFFFFFFFF, code])
    return state["rng"]


def apply_geometry(family: str, image: np.ndarray, severity: int, depth_m: np.ndarray | None, seed: int, *,
                   frame_index: int = 0, temporal_state: dict | None = None, intrinsics: Any = None,
                   frame_interval_s: float = DEFAULT_FRAME_INTERVAL_S, camera_pose: Any = None,
                   parameters: Any = None) -> np.ndarray:
    """Apply one geometry-aware corruption to an HxWx3 uint8 RGB image and return a new uint8 image.

    ``depth_m`` is HxW metric depth (NaN/0 unknown; filled smoothly from known pixels) and may be None for
    families that do not use depth (iso_noise, low_light). Without ``temporal_state`` every frame is drawn
    independently from (seed, frame_index, family); with a dict carried by the caller across frames in order,
    the effect evolves coherently (see ``geometry_params.TEMPORAL_BEHAVIOUR``). The dict holds one entry per family.
    ``camera_pose`` (4x4 camera-to-world [m], e.g. ``plane_sweep.frame_poses(sequence)[i]``) is used by rain in
    temporal mode only: drops then stay fixed in the world and are re-projected as the camera moves; once given it
    is needed on every frame of that state. Other families and the per-frame default ignore it.
    ``parameters`` replaces the family's record at ``severity`` (e.g. a scene-relative fog, ``severity_scale``).
    """
    fam = family_of(family)
    params = parameters if parameters is not None else parameters_for(fam, severity)
    _validate_image(image)
    shape = image.shape[:2]
    state = None if temporal_state is None else temporal_state.setdefault(fam.value, {})
    rng = _rng(seed, frame_index, fam, state)
    img = image.astype(np.float32) / 255.0
    camera = camera_of(intrinsics, shape)
    depth = prepare_depth(depth_m, shape, fam, frame_index) if fam.needs_depth else None
    render = renderer(fam)
    return _to_uint8(render(_Frame(img, depth, params, camera, state, rng, frame_interval_s, camera_pose, frame_index)))
