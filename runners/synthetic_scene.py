"""Procedurally rendered courtyard sequence with exact poses and metric depth, in VSLAM-LAB layout.

Scene
    A closed rectangular courtyard (floor, ceiling, four walls) with axis-aligned boxes standing on the
    floor beside the camera path. Every surface carries its own procedural texture tile (band-limited
    periodic noise mixed with bricks, checker tiles or painted rectangles), so corners and blobs are
    abundant for ORB-style feature trackers. Because the room is closed, every pixel has a finite depth.

Motion
    The camera starts at the origin looking along +z (camera convention: x right, y down, z forward,
    floor 1.5 m below the camera) and drives at ``speed_mps`` along its heading, with a small vertical bob
    and pitch/roll sway. The heading follows the ``route`` (``Route``): ``drive`` (the default) turns smoothly
    by ``yaw_total_deg`` (smoothstep profile); ``figure_eight`` turns one full circle one way, then one
    full circle the other way, so the camera passes its start at mid-sequence and again at the end, looking
    the way it started (a route that turns both ways and revisits, long enough for drift to show).

Rendering
    Vectorised ray casting against axis-aligned rectangles (numpy): rays are normalised to unit camera
    depth, so the ray parameter of the nearest hit *is* the metric z-depth. Colour is rendered at
    ``supersample`` x the resolution with trilinear mip-mapped texture lookup and box-filtered down;
    depth is cast once per output pixel centre (exact up to the 1 mm PNG quantisation).

Defaults: 320x240 px, 10 Hz, 80 frames (8 s, 12 m driven, 25 deg turn), fx = fy = 0.7 * width.
Output (VSLAM-LAB "current" layout): ``rgb_0/NNNNNN.png`` (8-bit RGB), ``depth_0/NNNNNN.png`` (16-bit,
``depth_factor`` units per metre), ``rgb.csv``, ``groundtruth.csv`` (camera-to-world, TUM order, ns),
``calibration.yaml`` and ``scene.json`` (generator parameters; written last, marks completion).
Everything is deterministic given ``SceneConfig`` (including ``seed``).
"""
from __future__ import annotations

import json
from dataclasses import asdict, dataclass, field
from enum import Enum
from pathlib import Path
from typing import Any, Callable

import cv2
import numpy as np
from scipy.spatial.transform import Rotation

from runners.atomic_io import atomic_write_bytes, atomic_write_json, atomic_write_text
from runners.progress import tqdm

GENERATOR_VERSION = "synthetic_scene/1"
DEFAULT_SEQUENCE_NAME = "synthetic_courtyard"
CAMERA_HEIGHT_M = 1.5
CEILING_HEIGHT_M = 4.5
TILE_SIZE_PX = 512
RGB_CSV_HEADER = "ts_rgb_0 (ns),path_rgb_0,ts_depth_0 (ns),path_depth_0"
GROUNDTRUTH_CSV_HEADER = "ts (ns),tx (m),ty (m),tz (m),qx,qy,qz,qw"


class Route(str, Enum):
    """How the heading turns along the sequence; values are the config strings (``SceneConfig.route``)."""

    DRIVE = "drive"                 # forward, one smooth turn of yaw_total_deg (the scene's original route)
    FIGURE_EIGHT = "figure_eight"   # a full circle one way, then one the other way: back through the start twice


@dataclass(frozen=True)
class SceneConfig:
    """All parameters of a synthetic sequence; equal configs give byte-identical sequences."""

    width: int = 320
    height: int = 240
    fps: float = 10.0
    n_frames: int = 80
    speed_mps: float = 1.5
    yaw_total_deg: float = 25.0
    bob_amplitude_m: float = 0.03
    sway_amplitude_deg: float = 0.6
    n_boxes: int = 12
    focal_factor: float = 0.7
    supersample: int = 2
    depth_factor: float = 1000.0
    seed: int = 0
    route: str = Route.DRIVE.value

    def __post_init__(self) -> None:
        Route(self.route)  # an unknown route: ValueError naming it
        if self.width < 16 or self.height < 16:
            raise ValueError(f"SceneConfig: image must be at least 16x16, got {self.width}x{self.height}")
        if self.n_frames < 2:
            raise ValueError(f"SceneConfig: need at least 2 frames, got {self.n_frames}")
        if self.fps <= 0 or self.speed_mps < 0 or self.supersample < 1:
            raise ValueError("SceneConfig: fps must be > 0, speed >= 0, supersample >= 1")

    @property
    def intrinsics(self) -> tuple[float, float, float, float]:
        """Pinhole (fx, fy, cx, cy) in pixels of the output resolution."""
        f = self.focal_factor * self.width
        return f, f, (self.width - 1) / 2.0, (self.height - 1) / 2.0

    def timestamps(self) -> np.ndarray:
        """Frame timestamps in seconds, starting at 0."""
        return np.arange(self.n_frames, dtype=np.float64) / self.fps

    def record(self) -> dict[str, Any]:
        """The config as ``scene.json`` records it: fields added after a sequence format was first written
        (``route``) are recorded only when they differ from their default, so a sequence written before
        still matches its config (``is_complete``) and is never re-rendered or refused."""
        data = asdict(self)
        if data["route"] == Route.DRIVE.value:
            del data["route"]
        return data


@dataclass(frozen=True)
class Surface:
    """Axis-aligned rectangle ``X[axis] == coord`` bounded on the two other axes (in axis order)."""

    axis: int
    coord: float
    lo: tuple[float, float]
    hi: tuple[float, float]
    texture: int
    texels_per_m: float
    shade: float


@dataclass
class Scene:
    """Surfaces plus one mip-mapped RGB texture tile (float32, 0..1) per texture id."""

    surfaces: list[Surface]
    mipmaps: list[list[np.ndarray]] = field(repr=False)


# --------------------------------------------------------------------------------------------- motion
def _yaw_profile(s: np.ndarray, yaw_total: float) -> np.ndarray:
    return yaw_total * (3 * s**2 - 2 * s**3)


def _drive_yaw(s: np.ndarray, config: SceneConfig) -> np.ndarray:
    return _yaw_profile(s, np.deg2rad(config.yaw_total_deg))


def _figure_eight_yaw(s: np.ndarray, config: SceneConfig) -> np.ndarray:
    """Constant turn rate: +360 deg over the first half, back to 0 over the second (two tangent circles)."""
    return 2 * np.pi * (1.0 - np.abs(2.0 * s - 1.0))


# Heading (rad) as a function of the sequence's progress s in [0, 1], per route.
ROUTE_YAW: dict[Route, Callable[[np.ndarray, SceneConfig], np.ndarray]] = {
    Route.DRIVE: _drive_yaw,
    Route.FIGURE_EIGHT: _figure_eight_yaw,
}


def camera_poses(config: SceneConfig) -> np.ndarray:
    """Camera-to-world poses (N, 4, 4) at the frame timestamps."""
    times = config.timestamps()
    duration = max(times[-1], 1e-9)
    yaw_of = ROUTE_YAW[Route(config.route)]
    fine = np.linspace(0.0, times[-1], (config.n_frames - 1) * 50 + 1)
    yaw_fine = yaw_of(fine / duration, config)
    heading = np.stack([np.sin(yaw_fine), np.zeros_like(yaw_fine), np.cos(yaw_fine)], axis=1)
    step = np.diff(fine)[:, None] * 0.5 * (heading[1:] + heading[:-1]) * config.speed_mps
    position_fine = np.vstack([np.zeros((1, 3)), np.cumsum(step, axis=0)])
    poses = np.zeros((config.n_frames, 4, 4))
    sway = np.deg2rad(config.sway_amplitude_deg)
    for i, t in enumerate(times):
        position = np.array([np.interp(t, fine, position_fine[:, k]) for k in range(3)])
        position[1] += config.bob_amplitude_m * np.sin(2 * np.pi * 0.9 * t)
        yaw = yaw_of(np.array(t / duration), config)
        pitch = sway * np.sin(2 * np.pi * 0.45 * t + 0.3)
        roll = sway * np.sin(2 * np.pi * 0.35 * t + 1.1)
        rotation = Rotation.from_euler("YXZ", [float(yaw), pitch, roll]).as_matrix()
        poses[i, :3, :3] = rotation
        poses[i, :3, 3] = position
        poses[i, 3, 3] = 1.0
    return poses


# ------------------------------------------------------------------------------------------- textures
def _periodic_noise(rng: np.random.Generator, size: int, cutoff: float) -> np.ndarray:
    """Band-limited periodic noise in [0, 1] (white noise low-passed in the Fourier domain)."""
    freq = np.fft.fftfreq(size)
    radius = np.sqrt(freq[:, None] ** 2 + freq[None, :] ** 2)
    spectrum = np.fft.fft2(rng.standard_normal((size, size))) * np.exp(-((radius / cutoff) ** 2))
    noise = np.real(np.fft.ifft2(spectrum))
    return (noise - noise.min()) / max(noise.max() - noise.min(), 1e-12)


def _pattern(rng: np.random.Generator, kind: str, size: int) -> np.ndarray:
    """A periodic 0..1 pattern: bricks, checker tiles or painted rectangles."""
    yy, xx = np.mgrid[0:size, 0:size]
    if kind == "bricks":
        brick_h, brick_w = size // 16, size // 8
        row = yy // brick_h
        shifted = (xx + (row % 2) * brick_w // 2) % size
        mortar = (yy % brick_h < 3) | (shifted % brick_w < 3)
        brick_id = row * 97 + shifted // brick_w
        tone = rng.uniform(0.45, 1.0, size=int(brick_id.max()) + 1)[brick_id]
        return np.where(mortar, 0.08, tone)
    if kind == "checker":
        cell = size // 8
        return np.where(((yy // cell) + (xx // cell)) % 2 == 0, 0.9, 0.25) * rng.uniform(0.8, 1.0)
    canvas = np.full((size, size), 0.5, np.float32)
    for _ in range(40):
        x0, y0 = rng.integers(0, size - 8, size=2)
        w, h = rng.integers(8, size // 5, size=2)
        canvas[y0:y0 + h, x0:x0 + w] = rng.uniform(0.0, 1.0)
    return canvas


def _texture_tile(rng: np.random.Generator, kind: str, size: int = TILE_SIZE_PX) -> np.ndarray:
    """RGB float tile: two random colours blended by pattern, modulated by multi-octave noise."""
    pattern = _pattern(rng, kind, size)
    noise = 0.5 * _periodic_noise(rng, size, 0.02) + 0.3 * _periodic_noise(rng, size, 0.08) \
        + 0.2 * _periodic_noise(rng, size, 0.3)
    colour_a, colour_b = rng.uniform(0.05, 0.45, size=3), rng.uniform(0.55, 1.0, size=3)
    mix = np.clip(0.75 * pattern + 0.45 * (noise - 0.5), 0.0, 1.0)[..., None]
    tile = colour_a * (1 - mix) + colour_b * mix
    return np.clip(tile * (0.7 + 0.6 * noise[..., None]), 0.0, 1.0).astype(np.float32)


def _mipmap(tile: np.ndarray, min_size: int = 8) -> list[np.ndarray]:
    levels = [tile]
    while levels[-1].shape[0] > min_size:
        levels.append(cv2.resize(levels[-1], None, fx=0.5, fy=0.5, interpolation=cv2.INTER_AREA))
    return levels


# ---------------------------------------------------------------------------------------------- scene
def _path_xz(config: SceneConfig) -> np.ndarray:
    return camera_poses(config)[:, [0, 2], 3]


def build_scene(config: SceneConfig) -> Scene:
    """Courtyard walls, floor, ceiling and ``n_boxes`` boxes placed clear of the camera path."""
    rng = np.random.default_rng(config.seed)
    path = _path_xz(config)
    x_lo, x_hi = path[:, 0].min() - 6.0, path[:, 0].max() + 6.0
    z_lo, z_hi = path[:, 1].min() - 5.0, path[:, 1].max() + 14.0
    floor_y, ceiling_y = CAMERA_HEIGHT_M, CAMERA_HEIGHT_M - CEILING_HEIGHT_M
    kinds = ["checker", "rects", "bricks", "bricks", "bricks", "bricks"]
    tiles = [_texture_tile(rng, kind) for kind in kinds]
    surfaces = [
        Surface(1, floor_y, (x_lo, z_lo), (x_hi, z_hi), 0, 160.0, 1.0),
        Surface(1, ceiling_y, (x_lo, z_lo), (x_hi, z_hi), 1, 96.0, 0.65),
        Surface(0, x_lo, (ceiling_y, z_lo), (floor_y, z_hi), 2, 128.0, 0.85),
        Surface(0, x_hi, (ceiling_y, z_lo), (floor_y, z_hi), 3, 128.0, 0.8),
        Surface(2, z_hi, (x_lo, ceiling_y), (x_hi, floor_y), 4, 128.0, 0.9),
        Surface(2, z_lo, (x_lo, ceiling_y), (x_hi, floor_y), 5, 128.0, 0.9),
    ]
    placed: list[tuple[float, float, float, float]] = []
    attempts = 0
    while len(placed) < config.n_boxes and attempts < 2000:
        attempts += 1
        half_x, half_z = rng.uniform(0.3, 1.0, size=2)
        cx, cz = rng.uniform(x_lo + 1.2, x_hi - 1.2), rng.uniform(z_lo + 1.5, z_hi - 1.5)
        nearest_x = np.clip(path[:, 0], cx - half_x, cx + half_x)
        nearest_z = np.clip(path[:, 1], cz - half_z, cz + half_z)
        if np.min(np.hypot(path[:, 0] - nearest_x, path[:, 1] - nearest_z)) < 1.6:
            continue
        if any(abs(cx - ox) < half_x + ohx + 0.3 and abs(cz - oz) < half_z + ohz + 0.3
               for ox, oz, ohx, ohz in placed):
            continue
        placed.append((cx, cz, half_x, half_z))
        texture = len(tiles)
        tiles.append(_texture_tile(rng, ["bricks", "checker", "rects"][len(placed) % 3]))
        top = floor_y - rng.uniform(0.6, 2.8)
        x0, x1, z0, z1 = cx - half_x, cx + half_x, cz - half_z, cz + half_z
        surfaces += [
            Surface(0, x0, (top, z0), (floor_y, z1), texture, 192.0, 0.75),
            Surface(0, x1, (top, z0), (floor_y, z1), texture, 192.0, 0.7),
            Surface(2, z0, (x0, top), (x1, floor_y), texture, 192.0, 0.95),
            Surface(2, z1, (x0, top), (x1, floor_y), texture, 192.0, 0.9),
            Surface(1, top, (x0, z0), (x1, z1), texture, 192.0, 1.0),
        ]
    return Scene(surfaces=surfaces, mipmaps=[_mipmap(tile) for tile in tiles])


# ------------------------------------------------------------------------------------------ rendering
def _corners(surface: Surface) -> np.ndarray:
    b, c = [axis for axis in range(3) if axis != surface.axis]
    corners = np.zeros((4, 3))
    corners[:, surface.axis] = surface.coord
    corners[:, b] = [surface.lo[0], surface.hi[0], surface.lo[0], surface.hi[0]]
    corners[:, c] = [surface.lo[1], surface.lo[1], surface.hi[1], surface.hi[1]]
    return corners


def _pixel_window(surface: Surface, pose: np.ndarray, config: SceneConfig, factor: int,
                  shape: tuple[int, int]) -> tuple[slice, slice] | None:
    """Supersampled-grid window that can contain the surface's image (None: not in view)."""
    cam = (_corners(surface) - pose[:3, 3]) @ pose[:3, :3]
    if np.all(cam[:, 2] <= 1e-6):
        return None
    if np.any(cam[:, 2] <= 1e-6):
        return slice(0, shape[0]), slice(0, shape[1])
    fx, fy, cx, cy = config.intrinsics
    u = (fx * cam[:, 0] / cam[:, 2] + cx + 0.5) * factor
    v = (fy * cam[:, 1] / cam[:, 2] + cy + 0.5) * factor
    col0, col1 = max(int(np.floor(u.min())) - 1, 0), min(int(np.ceil(u.max())) + 1, shape[1])
    row0, row1 = max(int(np.floor(v.min())) - 1, 0), min(int(np.ceil(v.max())) + 1, shape[0])
    if col0 >= col1 or row0 >= row1:
        return None
    return slice(row0, row1), slice(col0, col1)


def _cast(scene: Scene, pose: np.ndarray, config: SceneConfig, factor: int
          ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Nearest hit per unit-depth camera ray: (z-depth, surface index, world ray directions, camera rays).

    Each surface is only tested against the rays inside the image window of its projected corners.
    """
    rays_cam = _pixel_rays(config, factor)
    shape = (config.height * factor, config.width * factor)
    origin = pose[:3, 3]
    directions = (rays_cam @ pose[:3, :3].T).reshape(*shape, 3)
    depth = np.full(shape, np.inf)
    index = np.full(shape, -1, dtype=np.int32)
    for k, surface in enumerate(scene.surfaces):
        window = _pixel_window(surface, pose, config, factor, shape)
        if window is None:
            continue
        a = surface.axis
        b, c = [axis for axis in range(3) if axis != a]
        d = directions[window]
        with np.errstate(divide="ignore", invalid="ignore"):
            t = (surface.coord - origin[a]) / d[..., a]
        pb = origin[b] + t * d[..., b]
        pc = origin[c] + t * d[..., c]
        current = depth[window]
        hit = (t > 1e-6) & (t < current) & (pb >= surface.lo[0]) & (pb <= surface.hi[0]) \
            & (pc >= surface.lo[1]) & (pc <= surface.hi[1])
        current[hit] = t[hit]
        index[window][hit] = k
    return depth.ravel(), index.ravel(), directions.reshape(-1, 3), rays_cam


def _bilinear_wrap(image: np.ndarray, x: np.ndarray, y: np.ndarray) -> np.ndarray:
    size_y, size_x = image.shape[:2]
    x0f, y0f = np.floor(x), np.floor(y)
    fx, fy = (x - x0f)[:, None], (y - y0f)[:, None]
    x0, y0 = x0f.astype(np.int64) % size_x, y0f.astype(np.int64) % size_y
    x1, y1 = (x0 + 1) % size_x, (y0 + 1) % size_y
    top = image[y0, x0] * (1 - fx) + image[y0, x1] * fx
    bottom = image[y1, x0] * (1 - fx) + image[y1, x1] * fx
    return top * (1 - fy) + bottom * fy


def _shade(scene: Scene, pose: np.ndarray, depth: np.ndarray, index: np.ndarray,
           directions: np.ndarray, focal: float) -> np.ndarray:
    """Trilinear mip-mapped texture colour of every ray's nearest hit."""
    colour = np.zeros((len(depth), 3), np.float32)
    ray_length = np.linalg.norm(directions, axis=1)
    for k, surface in enumerate(scene.surfaces):
        mask = index == k
        if not mask.any():
            continue
        b, c = [axis for axis in range(3) if axis != surface.axis]
        hit_depth, direction = depth[mask], directions[mask]
        u = (pose[b, 3] + hit_depth * direction[:, b] - surface.lo[0]) * surface.texels_per_m
        v = (pose[c, 3] + hit_depth * direction[:, c] - surface.lo[1]) * surface.texels_per_m
        # texel footprint of one pixel: (range / focal) metres, stretched by 1 / cos(incidence)
        cos_incidence = np.maximum(np.abs(direction[:, surface.axis]) / ray_length[mask], 0.15)
        footprint = hit_depth * ray_length[mask] / focal * surface.texels_per_m / cos_incidence
        levels = scene.mipmaps[surface.texture]
        level = np.clip(np.log2(np.maximum(footprint, 1.0)), 0, len(levels) - 1.001)
        low = np.floor(level).astype(int)
        frac = (level - low)[:, None]
        sampled = np.zeros((int(mask.sum()), 3), np.float32)
        for lev in np.unique(low):
            sel = low == lev
            fine_scale, coarse_scale = 2.0 ** -lev, 2.0 ** -(lev + 1)
            fine = _bilinear_wrap(levels[lev], u[sel] * fine_scale - 0.5, v[sel] * fine_scale - 0.5)
            coarse = _bilinear_wrap(levels[lev + 1], u[sel] * coarse_scale - 0.5, v[sel] * coarse_scale - 0.5)
            sampled[sel] = fine * (1 - frac[sel]) + coarse * frac[sel]
        colour[mask] = sampled * surface.shade
    return colour


def _pixel_rays(config: SceneConfig, factor: int) -> np.ndarray:
    """Unit-depth camera rays through the centres of a ``factor`` x supersampled pixel grid."""
    fx, fy, cx, cy = config.intrinsics
    us = (np.arange(config.width * factor) + 0.5) / factor - 0.5
    vs = (np.arange(config.height * factor) + 0.5) / factor - 0.5
    uu, vv = np.meshgrid(us, vs)
    return np.stack([(uu.ravel() - cx) / fx, (vv.ravel() - cy) / fy, np.ones(uu.size)], axis=1)


def render_frame(scene: Scene, pose: np.ndarray, config: SceneConfig) -> tuple[np.ndarray, np.ndarray]:
    """Render one view: (RGB uint8 HxWx3, metric z-depth float64 HxW) for a camera-to-world pose."""
    factor = config.supersample
    depth_ss, index, directions, _ = _cast(scene, pose, config, factor)
    if (index < 0).any():
        raise RuntimeError("synthetic_scene: a ray left the closed courtyard (camera outside the room?)")
    colour = _shade(scene, pose, depth_ss, index, directions, config.intrinsics[0] * factor)
    colour = colour.reshape(config.height * factor, config.width * factor, 3)
    if factor > 1:
        colour = cv2.resize(colour, (config.width, config.height), interpolation=cv2.INTER_AREA)
    rgb = np.clip(np.rint(colour * 255.0), 0, 255).astype(np.uint8)
    depth, _, _, _ = _cast(scene, pose, config, 1)
    return rgb, depth.reshape(config.height, config.width)


# ---------------------------------------------------------------------------------------------- output
def _png_bytes(image: np.ndarray, path_hint: str) -> bytes:
    ok, buffer = cv2.imencode(".png", image)
    if not ok:
        raise RuntimeError(f"synthetic_scene: PNG encoding failed for {path_hint}")
    return buffer.tobytes()


def calibration_yaml_text(config: SceneConfig) -> str:
    """VSLAM-LAB ``calibration.yaml`` for the single rgb+depth pinhole camera."""
    fx, fy, cx, cy = config.intrinsics
    identity = ", ".join(f"{x:.13f}" for x in np.eye(4).ravel())
    return "\n".join([
        "%YAML 1.2", "---", "cameras:",
        "  - {cam_name: rgb_0,", "     cam_type: rgb+depth,", "     depth_name: depth_0,",
        "     cam_model: pinhole,", f"     focal_length: [{fx!r}, {fy!r}],",
        f"     principal_point: [{cx!r}, {cy!r}],", f"     image_dimension: [{config.width}, {config.height}],",
        f"     depth_factor: {config.depth_factor!r},", f"     fps: {config.fps!r},",
        f"     T_BS: [{identity}] # Sensor extrinsics wrt. the body-frame.", "    }", "",
    ])


def groundtruth_rows(config: SceneConfig) -> list[tuple[int, float, float, float, float, float, float, float]]:
    """(ts_ns, tx, ty, tz, qx, qy, qz, qw) per frame, camera-to-world."""
    poses = camera_poses(config)
    quats = Rotation.from_matrix(poses[:, :3, :3]).as_quat()  # x, y, z, w
    stamps_ns = np.rint(config.timestamps() * 1e9).astype(np.int64)
    return [(int(ts), *map(float, pose[:3, 3]), *map(float, q)) for ts, pose, q in zip(stamps_ns, poses, quats)]


def is_complete(out_dir: Path, config: SceneConfig) -> bool:
    """True when ``out_dir`` holds a finished sequence generated from exactly ``config``."""
    marker = Path(out_dir) / "scene.json"
    if not marker.is_file():
        return False
    try:
        recorded = json.loads(marker.read_text())
    except (OSError, json.JSONDecodeError):
        return False
    return recorded.get("generator") == GENERATOR_VERSION and recorded.get("config") == config.record()


def write_sequence(out_dir: str | Path, config: SceneConfig = SceneConfig(), *, progress: bool = True) -> Path:
    """Render and write the sequence in VSLAM-LAB layout; resumes frame by frame and is a no-op when done.

    A folder holding a *different* finished configuration is an error (never silently overwritten).
    """
    out = Path(out_dir)
    marker = out / "scene.json"
    if is_complete(out, config):
        return out
    if marker.exists():
        raise FileExistsError(f"{marker}: holds a different synthetic sequence configuration; "
                              "choose another folder or delete it")
    scene = build_scene(config)
    poses = camera_poses(config)
    stamps_ns = np.rint(config.timestamps() * 1e9).astype(np.int64)
    rgb_rows = []
    for i in tqdm(range(config.n_frames), desc=f"render {out.name}", disable=not progress):
        name = f"{i:06d}.png"
        rgb_rows.append(f"{stamps_ns[i]},rgb_0/{name},{stamps_ns[i]},depth_0/{name}")
        rgb_path, depth_path = out / "rgb_0" / name, out / "depth_0" / name
        if rgb_path.is_file() and depth_path.is_file():
            continue
        rgb, depth = render_frame(scene, poses[i], config)
        depth_units = np.rint(depth * config.depth_factor)
        if depth_units.max() >= 65535:
            raise ValueError(f"{depth_path}: depth exceeds the 16-bit range at depth_factor {config.depth_factor}")
        atomic_write_bytes(depth_path, _png_bytes(depth_units.astype(np.uint16), str(depth_path)))
        atomic_write_bytes(rgb_path, _png_bytes(cv2.cvtColor(rgb, cv2.COLOR_RGB2BGR), str(rgb_path)))
    atomic_write_text(out / "rgb.csv", RGB_CSV_HEADER + "\n" + "\n".join(rgb_rows) + "\n")
    gt_lines = [f"{r[0]}," + ",".join(f"{x:.9f}" for x in r[1:]) for r in groundtruth_rows(config)]
    atomic_write_text(out / "groundtruth.csv", GROUNDTRUTH_CSV_HEADER + "\n" + "\n".join(gt_lines) + "\n")
    atomic_write_text(out / "calibration.yaml", calibration_yaml_text(config))
    atomic_write_json(marker, {"generator": GENERATOR_VERSION, "config": config.record(),
                               "sequence_name": out.name, "n_surfaces": len(scene.surfaces)})
    return out
