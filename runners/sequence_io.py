"""Read and write monocular image sequences in VSLAM-LAB, raw KITTI odometry and raw TUM RGB-D layouts."""
from __future__ import annotations

import shutil
import struct
from dataclasses import dataclass, field, replace
from enum import Enum
from pathlib import Path
from typing import Iterable

import cv2
import numpy as np

from runners.atomic_io import atomic_write_bytes, atomic_write_text
from runners.camera import (  # noqa: F401 (re-exported: the sequence's camera types)
    TUM_CAMERA_DEFAULTS,
    Intrinsics,
    check_intrinsics,
    intrinsics_from_opencv_yaml,
    parse_opencv_yaml,
    read_text_file,
    vslamlab_camera,
)
from runners.errors import SequenceError  # noqa: F401 (re-exported)
from runners.text_tables import Row, check_increasing, csv_rows, floats_of, numeric_rows
from runners.trajectory_io import TrajectoryFormatError, read_tum_rows
from runners.tum_camera import TUM_INTRINSICS_FILE, intrinsics_yaml, tum_intrinsics

PNG_SIGNATURE = b"\x89PNG\r\n\x1a\n"
PNG_IEND = b"\x00\x00\x00\x00IEND\xaeB`\x82"
JPEG_END = b"\xff\xd9"
IMAGE_SUFFIXES = (".png", ".jpg", ".jpeg")
TUM_DEPTH_ASSOCIATION_MAX_DIFF_S = 0.02  # VSLAM-LAB's TIME_DIFF_THRESH for TUM rgb/depth association
TUM_DEPTH_SCALE = 5000.0  # TUM RGB-D: 5000 depth units = 1 m
class SequenceLayout(str, Enum):
    """On-disk layouts understood by :func:`load_sequence`; values are the config strings."""

    VSLAMLAB_OLD = "vslamlab_old"   # rgb/ + rgb.txt + calibration.yaml (+ groundtruth.txt)
    VSLAMLAB = "vslamlab"           # rgb_0/ + rgb.csv + calibration.yaml (+ groundtruth.csv)
    KITTI = "kitti"                 # image_0/ + times.txt + calib.txt (+ poses/NN.txt)
    TUM = "tum"                     # rgb/ + rgb.txt (+ depth.txt, groundtruth.txt), no calibration.yaml


@dataclass
class Sequence:
    """A monocular sequence: frame files, timestamps (s), intrinsics, optional depth and ground truth."""

    root: Path
    name: str
    layout: str
    frame_paths: list[Path]
    timestamps: np.ndarray
    intrinsics: Intrinsics
    depth_paths: list[Path | None] | None = None
    depth_scale: float | None = None
    groundtruth_path: Path | None = None
    metadata_files: list[Path] = field(default_factory=list)
    camera_source: str = ""  # where the intrinsics were read: a file relative to root, or the dataset identity

    def __len__(self) -> int:
        return len(self.frame_paths)

    def head(self, n_frames: int) -> "Sequence":
        """The first ``n_frames`` frames of this sequence (same root, same metadata).

        ``n_frames`` is a count: a negative value (Python's "all but the last") or a float is an error."""
        from runners.validation import count

        n = min(count("n_frames", n_frames), len(self))
        return replace(self, frame_paths=self.frame_paths[:n], timestamps=self.timestamps[:n].copy(),
                       depth_paths=None if self.depth_paths is None else self.depth_paths[:n])

    def read_frame(self, index: int, mode: str = "gray") -> np.ndarray:
        """Frame ``index`` as uint8: HxW for ``mode='gray'``, HxWx3 RGB for ``mode='rgb'``."""
        path = self.frame_paths[index]
        image = read_image(path, mode)
        expected = (self.intrinsics.height, self.intrinsics.width)
        if image.shape[:2] != expected:
            raise SequenceError(f"{path}: frame is {image.shape[1]}x{image.shape[0]}, "
                                f"sequence is {expected[1]}x{expected[0]}")
        return image

    def iter_frames(self, mode: str = "gray") -> Iterable[np.ndarray]:
        """Yield every frame in order (one in memory at a time)."""
        for index in range(len(self)):
            yield self.read_frame(index, mode)

    def read_depth(self, index: int) -> np.ndarray | None:
        """Depth of frame ``index`` in metres (float32, NaN where the sensor gave nothing), or None."""
        if self.depth_paths is None or self.depth_scale is None:
            return None
        path = self.depth_paths[index]
        if path is None:
            return None
        raw = read_image(path, "unchanged")
        if raw.ndim != 2:
            raise SequenceError(f"{path}: depth image has {raw.shape[2]} channels, expected 1")
        depth = raw.astype(np.float32) / np.float32(self.depth_scale)
        depth[raw == 0] = np.nan
        return depth

    def groundtruth(self):
        """Ground truth as an evo ``PoseTrajectory3D`` (timestamps in s), or None when there is none."""
        if self.groundtruth_path is None:
            return None
        if self.layout == SequenceLayout.KITTI:
            return _kitti_poses_to_trajectory(self.groundtruth_path, self.timestamps, self.root,
                                              kitti_frame_indices(self.frame_paths))
        return read_tum_like_trajectory(self.groundtruth_path)

    @property
    def is_gray(self) -> bool:
        """True when the frames are single-channel images: every PNG frame's header says colour type 0 (one gray
        frame among colour ones must not make every corrupted copy gray); other files: the first frame decoded."""
        if self.frame_paths[0].suffix.lower() != ".png":
            return read_image(self.frame_paths[0], "unchanged").ndim == 2
        return all(_png_colour_type(path) == 0 for path in self.frame_paths)

    def relative_frame_path(self, index: int) -> Path:
        """Path of frame ``index`` relative to the sequence root (kept identical in written copies)."""
        return self.frame_paths[index].relative_to(self.root)


# ----------------------------------------------------------------------------------------------- reading images
def _png_colour_type(path: Path) -> int | None:
    """A PNG's colour type from its header (0: gray, 2: RGB, ...), None for another or a short file."""
    if path.suffix.lower() != ".png":
        return None
    with open(path, "rb") as handle:
        head = handle.read(26)
    return head[25] if len(head) == 26 else None


def check_image_complete(path: Path, data: bytes) -> None:
    """Raise :class:`SequenceError` if a PNG/JPEG byte stream is empty or truncated."""
    if not data:
        raise SequenceError(f"{path}: file is empty")
    suffix = path.suffix.lower()
    if suffix == ".png":
        if not data.startswith(PNG_SIGNATURE):
            raise SequenceError(f"{path}: not a PNG file (bad signature)")
        if PNG_IEND not in data[-64:]:
            raise SequenceError(f"{path}: truncated PNG (no IEND chunk at the end, {len(data)} bytes)")
    elif suffix in (".jpg", ".jpeg"):
        if not data.startswith(b"\xff\xd8"):
            raise SequenceError(f"{path}: not a JPEG file (bad SOI marker)")
        if JPEG_END not in data[-16:]:
            raise SequenceError(f"{path}: truncated JPEG (no EOI marker, {len(data)} bytes)")


def png_size(path: Path) -> tuple[int, int]:
    """(width, height) from a PNG header without decoding the image."""
    try:
        with open(path, "rb") as handle:
            head = handle.read(24)
    except OSError as error:
        raise SequenceError(f"{path}: cannot read ({error})") from error
    if len(head) < 24 or not head.startswith(PNG_SIGNATURE) or head[12:16] != b"IHDR":
        raise SequenceError(f"{path}: not a readable PNG header")
    width, height = struct.unpack(">II", head[16:24])
    return int(width), int(height)


def image_size(path: Path) -> tuple[int, int]:
    """(width, height) of an image file (header only for PNG)."""
    if path.suffix.lower() == ".png":
        return png_size(path)
    image = read_image(path, "unchanged")
    return int(image.shape[1]), int(image.shape[0])


_MODES = {"gray": cv2.IMREAD_GRAYSCALE, "rgb": cv2.IMREAD_COLOR, "unchanged": cv2.IMREAD_UNCHANGED}


def read_image(path: Path, mode: str = "gray") -> np.ndarray:
    """Decode one image file, refusing missing, truncated or undecodable files with a clear error."""
    if mode not in _MODES:
        raise ValueError(f"mode must be one of {sorted(_MODES)}, got {mode!r}")
    path = Path(path)
    try:
        data = path.read_bytes()
    except FileNotFoundError as error:
        raise SequenceError(f"{path}: frame file is missing") from error
    except OSError as error:
        raise SequenceError(f"{path}: cannot read ({error})") from error
    check_image_complete(path, data)
    image = cv2.imdecode(np.frombuffer(data, dtype=np.uint8), _MODES[mode])
    if image is None or image.size == 0:
        raise SequenceError(f"{path}: OpenCV could not decode the image")
    if mode == "rgb":
        image = cv2.cvtColor(image, cv2.COLOR_BGR2RGB)
    elif mode == "unchanged" and image.ndim == 3:
        image = cv2.cvtColor(image, cv2.COLOR_BGR2RGB if image.shape[2] == 3 else cv2.COLOR_BGRA2RGBA)
    return image


def encode_png(image: np.ndarray, path: Path | str = "<memory>", *, stored: bool = False) -> bytes:
    """PNG bytes of a uint8/uint16 gray (HxW) or RGB (HxWx3) array; ``stored``: uncompressed (zlib level 0, no
    filter: same pixels, ~10x faster to encode and decode), else OpenCV's default compression."""
    if image.dtype not in (np.uint8, np.uint16):
        raise SequenceError(f"{path}: refusing to write {image.dtype} image, expected uint8 or uint16")
    if image.ndim == 3 and image.shape[2] == 3:
        image = cv2.cvtColor(image, cv2.COLOR_RGB2BGR)
    elif image.ndim != 2:
        raise SequenceError(f"{path}: refusing to write image of shape {image.shape}")
    params = [cv2.IMWRITE_PNG_COMPRESSION, 0, cv2.IMWRITE_PNG_FILTER, cv2.IMWRITE_PNG_FILTER_NONE] if stored else []
    ok, buffer = cv2.imencode(".png", image, params)
    if not ok:
        raise SequenceError(f"{path}: OpenCV could not encode the image")
    return buffer.tobytes()


def write_frame(path: Path, image: np.ndarray) -> Path:
    """Atomically write one frame as PNG (RGB arrays are stored as RGB; gray as 8-bit gray)."""
    return atomic_write_bytes(path, encode_png(image, path))


# ---------------------------------------------------------------------------------------------- text formats
QUATERNION_NORM_TOLERANCE = 1e-3  # a ground-truth quaternion's |norm - 1| (TUM's 4 decimals are within 1e-4)
_FRAME_LIST = "'timestamp filename' (seconds, then a path relative to the folder)"


def frame_path(root: Path, name: str, listed_in: Path, line: int) -> Path:
    """``root / name`` for a frame named in a list, which must be a path relative to the folder, inside it."""
    relative = Path(name)
    if relative.is_absolute() or ".." in relative.parts:
        raise SequenceError(f"{listed_in}: line {line}: frame path {name!r}; accepted: a path relative to the "
                            f"sequence folder, inside it (e.g. rgb/000000.png)")
    return root / relative


def read_timestamped_rows(path: Path) -> tuple[np.ndarray, list[str], list[int]]:
    """TUM-style ``timestamp filename`` list (rgb.txt, depth.txt): seconds, names (which may hold spaces) and
    each row's line; timestamps must be finite and strictly increasing."""
    rows = numeric_rows(path, accepts=_FRAME_LIST, min_fields=2, maxsplit=1)
    stamps = np.array([float(row.fields[0]) for row in rows], dtype=np.float64)
    lines = [row.line for row in rows]
    check_increasing(path, stamps, lines)
    return stamps, [row.fields[1].strip() for row in rows], lines


def read_timestamped_list(path: Path) -> tuple[np.ndarray, list[str]]:
    """TUM-style ``timestamp filename`` list (rgb.txt, depth.txt): (float64 seconds, relative paths)."""
    stamps, names, _ = read_timestamped_rows(path)
    return stamps, names


def _intrinsics_from_vslamlab_yaml(path: Path, width: int, height: int) -> tuple[Intrinsics, float | None]:
    """VSLAM-LAB calibration.yaml (either form): ``runners.camera.vslamlab_camera``."""
    return vslamlab_camera(path, width, height)


# --------------------------------------------------------------------------------------------- ground truth
def read_tum_like_trajectory(path: Path):
    """TUM ``t tx ty tz qx qy qz qw`` file (space or comma separated, '#' comments, header tolerated).

    A ``groundtruth.csv`` (VSLAM-LAB, ``ts (ns)`` first column) has its timestamps converted to seconds.
    The rows are parsed by ``runners.trajectory_io.read_tum_rows`` (the one TUM reader).
    """
    from evo.core.trajectory import PoseTrajectory3D

    path = Path(path)
    try:
        table = read_tum_rows(path)
    except TrajectoryFormatError as error:
        raise SequenceError(str(error)) from error
    if not len(table):
        raise SequenceError(f"{path}: no poses")
    header = read_text_file(path).lstrip("\ufeff").splitlines()[0] if path.suffix.lower() == ".csv" else ""
    stamps = table[:, 0] / 1e9 if "(ns)" in header else table[:, 0]
    norms = np.linalg.norm(table[:, 4:8], axis=1)
    if (np.abs(norms - 1.0) > QUATERNION_NORM_TOLERANCE).any():
        bad = int(np.argmax(np.abs(norms - 1.0) > QUATERNION_NORM_TOLERANCE))
        raise SequenceError(f"{path}: pose {bad + 1} (t={table[bad, 0]!r}): quaternion norm {norms[bad]:.6g}; "
                            f"accepted: unit quaternions qx qy qz qw (|norm - 1| <= {QUATERNION_NORM_TOLERANCE})")
    quat_wxyz = np.roll(table[:, 4:8], 1, axis=1)
    return PoseTrajectory3D(positions_xyz=table[:, 1:4], orientations_quat_wxyz=quat_wxyz, timestamps=stamps)


def kitti_frame_indices(frames: list[Path]) -> list[int]:
    """KITTI frame numbers from the file names (``000123.png`` -> 123): rows of times.txt and the poses."""
    try:
        indices = [int(path.stem) for path in frames]
    except ValueError as exc:
        raise SequenceError(f"{frames[0].parent}: KITTI frame names must be frame numbers ({exc})") from exc
    if any(b <= a for a, b in zip(indices, indices[1:])):
        raise SequenceError(f"{frames[0].parent}: KITTI frame numbers are not strictly increasing")
    return indices


def _kitti_poses_to_trajectory(poses_path: Path, timestamps: np.ndarray, root: Path,
                               indices: list[int] | None = None):
    """KITTI 3x4 camera-0 poses of the given frame numbers, stamped with the frames' timestamps.

    A frame missing from ``image_0`` never shifts the others: rows are taken by frame number.
    """
    from evo.core.trajectory import PoseTrajectory3D

    accepts = "12 numbers per line (a 3x4 camera-to-world pose, row-major)"
    rows = numeric_rows(poses_path, accepts=accepts, min_fields=12, max_fields=12, header=False)
    indices = list(range(len(timestamps))) if indices is None else indices
    if indices and len(rows) <= indices[-1]:
        raise SequenceError(f"{poses_path}: {len(rows)} poses, but {root} has frame number {indices[-1]}")
    poses = []
    for row in (rows[i] for i in indices):
        pose = np.eye(4)
        pose[:3, :] = np.array(floats_of(poses_path, row, accepts)).reshape(3, 4)
        poses.append(pose)
    return PoseTrajectory3D(poses_se3=poses, timestamps=np.asarray(timestamps, dtype=np.float64))


# ------------------------------------------------------------------------------------------ layout detection
def detect_layout(root: Path) -> SequenceLayout:
    """Which layout a folder uses (raises :class:`SequenceError` if none fits)."""
    if (root / "rgb.csv").is_file() and (root / "rgb_0").is_dir():
        return SequenceLayout.VSLAMLAB
    if (root / "image_0").is_dir() and (root / "times.txt").is_file():
        return SequenceLayout.KITTI
    if (root / "rgb.txt").is_file() and (root / "rgb").is_dir():
        return SequenceLayout.VSLAMLAB_OLD if (root / "calibration.yaml").is_file() else SequenceLayout.TUM
    raise SequenceError(f"{root}: not a known sequence layout (expected rgb_0/+rgb.csv, rgb/+rgb.txt "
                        f"or image_0/+times.txt)")


def _frame_files(folder: Path) -> list[Path]:
    files = sorted(p for p in folder.iterdir() if p.suffix.lower() in IMAGE_SUFFIXES and p.is_file())
    if not files:
        raise SequenceError(f"{folder}: no image files")
    return files


def _load_kitti(root: Path) -> Sequence:
    frames = _frame_files(root / "image_0")
    times_rows = numeric_rows(root / "times.txt", accepts="one time in seconds per line", max_fields=1,
                              header=False)
    times = [float(row.fields[0]) for row in times_rows]
    check_increasing(root / "times.txt", np.array(times), [row.line for row in times_rows])
    indices = kitti_frame_indices(frames)
    if indices[-1] >= len(times):
        raise SequenceError(f"{root / 'times.txt'}: {len(times)} timestamps, but frame {frames[-1].name} "
                            f"needs row {indices[-1] + 1}")
    width, height = image_size(frames[0])
    calib = root / "calib.txt"
    intrinsics = check_intrinsics(_kitti_p0(calib, width, height), f"{calib} (P0)", (width, height))
    poses = sorted((root / "poses").glob("*.txt")) if (root / "poses").is_dir() else []
    gt = poses[0] if len(poses) == 1 else (root / "poses" / f"{root.name}.txt" if poses else None)
    if gt is not None and not gt.is_file():
        gt = None
    metadata = [root / "times.txt", calib] + poses
    return Sequence(root, root.name, SequenceLayout.KITTI.value, frames, np.array([times[i] for i in indices]),
                    intrinsics, groundtruth_path=gt, metadata_files=metadata, camera_source="calib.txt (P0)")


def _kitti_p0(calib: Path, width: int, height: int) -> Intrinsics:
    """The camera of KITTI's ``calib.txt`` row ``P0:`` (12 numbers, the 3x4 projection of camera 0)."""
    accepts = "a row 'P0: ' then 12 numbers (the 3x4 projection matrix of camera 0)"
    for number, line in enumerate(read_text_file(calib).splitlines(), start=1):
        if line.startswith("P0:"):
            values = line.split()[1:]
            p0 = floats_of(calib, Row(number, values), accepts)
            if len(p0) != 12:
                raise SequenceError(f"{calib}: line {number}: {len(p0)} numbers; accepted: {accepts}")
            return Intrinsics(p0[0], p0[5], p0[2], p0[6], width, height)
    raise SequenceError(f"{calib}: no 'P0:' row; accepted: {accepts}")


def _associate_nearest(stamps: np.ndarray, candidates: np.ndarray, max_diff: float) -> list[int | None]:
    """For each stamp, the index of the nearest candidate stamp within ``max_diff`` seconds (else None)."""
    if len(candidates) == 0:
        return [None] * len(stamps)
    order = np.argsort(candidates)
    sorted_c = candidates[order]
    pos = np.clip(np.searchsorted(sorted_c, stamps), 1, len(sorted_c) - 1) if len(sorted_c) > 1 else None
    result: list[int | None] = []
    for k, stamp in enumerate(stamps):
        if pos is None:
            best = 0
        else:
            left, right = pos[k] - 1, pos[k]
            best = left if abs(stamp - sorted_c[left]) <= abs(sorted_c[right] - stamp) else right
        result.append(int(order[best]) if abs(sorted_c[best] - stamp) <= max_diff else None)
    return result


def _load_rgb_txt(root: Path, layout: SequenceLayout) -> Sequence:
    stamps, names, lines = read_timestamped_rows(root / "rgb.txt")
    if not names:
        raise SequenceError(f"{root / 'rgb.txt'}: lists no frames; accepted: {_FRAME_LIST} per line")
    frames = [frame_path(root, name, root / "rgb.txt", line) for name, line in zip(names, lines)]
    width, height = image_size(frames[0])
    depth_paths, depth_scale, gt = None, None, None
    metadata = [root / "rgb.txt"]
    if layout == SequenceLayout.VSLAMLAB_OLD:
        intrinsics, depth_scale = _intrinsics_from_vslamlab_yaml(root / "calibration.yaml", width, height)
        metadata.append(root / "calibration.yaml")
        camera_source = "calibration.yaml"
    else:

        intrinsics, camera_source = tum_intrinsics(root, width, height)
        metadata += sorted(p for p in root.glob("intrinsics*/*") if p.is_file())
        metadata += [p for p in (root / "accelerometer.txt",) if p.is_file()]
    if (root / "depth.txt").is_file():
        depth_stamps, depth_names, depth_lines = read_timestamped_rows(root / "depth.txt")
        matches = _associate_nearest(stamps, depth_stamps, TUM_DEPTH_ASSOCIATION_MAX_DIFF_S)
        depth_paths = [None if m is None else frame_path(root, depth_names[m], root / "depth.txt", depth_lines[m])
                       for m in matches]
        depth_scale = depth_scale or TUM_DEPTH_SCALE
        metadata.append(root / "depth.txt")
    if (root / "groundtruth.txt").is_file():
        gt = root / "groundtruth.txt"
        metadata.append(gt)
    return Sequence(root, root.name, layout.value, frames, stamps, intrinsics, depth_paths, depth_scale, gt,
                    metadata, camera_source)


_CSV_COLUMNS = {"ts": ("ts_rgb_0", "ts_rgb0"), "path": ("path_rgb_0", "path_rgb0"),
                "depth": ("path_depth_0", "path_depth0")}


def _load_vslamlab(root: Path) -> Sequence:
    csv_path = root / "rgb.csv"
    header, columns, body = csv_rows(csv_path, _CSV_COLUMNS, may_be_empty=("depth",))
    if "ts" not in columns or "path" not in columns:
        raise SequenceError(f"{csv_path}: header {header}; accepted: a first line with ts_rgb_0 (ns) and "
                            f"path_rgb_0 columns (optionally ts_depth_0 (ns), path_depth_0)")
    if not body:
        raise SequenceError(f"{csv_path}: no frames listed")
    ts_col, path_col, depth_col = columns["ts"], columns["path"], columns.get("depth")
    scale = 1e-9 if "(ns)" in header[ts_col] else 1.0
    accepts = f"a number in column {header[ts_col]!r}"
    stamps = np.array([floats_of(csv_path, Row(r.line, [r.fields[ts_col]]), accepts)[0] * scale for r in body],
                      dtype=np.float64)
    check_increasing(csv_path, stamps, [r.line for r in body])
    frames = [frame_path(root, r.fields[path_col], csv_path, r.line) for r in body]
    width, height = image_size(frames[0])
    intrinsics, depth_scale = _intrinsics_from_vslamlab_yaml(root / "calibration.yaml", width, height)
    depth_paths = ([frame_path(root, r.fields[depth_col], csv_path, r.line) if r.fields[depth_col] else None
                    for r in body] if depth_col is not None else None)
    if depth_paths is not None and depth_scale is None:
        depth_scale = TUM_DEPTH_SCALE
    gt = root / "groundtruth.csv" if (root / "groundtruth.csv").is_file() else None
    metadata = [csv_path, root / "calibration.yaml"] + ([gt] if gt else [])
    return Sequence(root, root.name, SequenceLayout.VSLAMLAB.value, frames, stamps, intrinsics,
                    depth_paths, depth_scale if depth_paths else None, gt, metadata, "calibration.yaml")


def load_sequence(path: str | Path) -> Sequence:
    """Load a sequence folder, detecting its layout (VSLAM-LAB old/current, raw KITTI, raw TUM RGB-D)."""
    root = Path(path).expanduser().resolve()
    if not root.is_dir():
        raise SequenceError(f"{root}: sequence folder does not exist")
    layout = detect_layout(root)
    if layout == SequenceLayout.KITTI:
        return _load_kitti(root)
    if layout == SequenceLayout.VSLAMLAB:
        return _load_vslamlab(root)
    return _load_rgb_txt(root, layout)


# ---------------------------------------------------------------------------------------------- writing
def output_frame_path(sequence: Sequence, out_dir: Path, index: int) -> Path:
    """Where frame ``index`` goes in a copy of ``sequence`` under ``out_dir`` (same relative path, .png)."""
    return Path(out_dir) / sequence.relative_frame_path(index).with_suffix(".png")


def write_sequence_metadata(sequence: Sequence, out_dir: Path, *, copy_depth: bool = True,
                            frame_names: list[str] | None = None) -> list[Path]:
    """Write everything of ``sequence`` except its frames into ``out_dir``, in the same layout.

    Frame lists are rewritten for exactly the frames of ``sequence`` (so a ``head()`` stays consistent),
    naming ``frame_names`` (the files actually written, relative to ``out_dir``; default: the PNG paths of
    ``output_frame_path``); calibration and ground-truth files are copied byte for byte, and a TUM camera
    known only from the folder name is written as ``TUM_INTRINSICS_FILE`` (a copy's folder name says
    nothing about its camera). Returns the files written.
    """
    out_dir = Path(out_dir)
    written: list[Path] = []
    rel = frame_names if frame_names is not None else [
        output_frame_path(sequence, out_dir, i).relative_to(out_dir).as_posix() for i in range(len(sequence))]
    if len(rel) != len(sequence):
        raise SequenceError(f"{out_dir}: {len(rel)} frame names given for a sequence of {len(sequence)}")
    layout = SequenceLayout(sequence.layout)
    frame_list_names = {"rgb.txt", "rgb.csv", "depth.txt"}
    if layout in (SequenceLayout.TUM, SequenceLayout.VSLAMLAB_OLD):
        lines = ["# color images", "# timestamp filename"] if layout == SequenceLayout.TUM else []
        lines += [f"{_format_seconds(t)} {name}" for t, name in zip(sequence.timestamps, rel)]
        written.append(atomic_write_text(out_dir / "rgb.txt", "\n".join(lines) + "\n"))
    elif layout == SequenceLayout.VSLAMLAB:
        header = "ts_rgb_0 (ns),path_rgb_0"
        depth_rel = None
        if sequence.depth_paths is not None and copy_depth:
            header += ",ts_depth_0 (ns),path_depth_0"
            depth_rel = [p.relative_to(sequence.root).as_posix() if p else "" for p in sequence.depth_paths]
        lines = [header]
        for i, (t, name) in enumerate(zip(sequence.timestamps, rel)):
            ns = int(round(t * 1e9))
            lines.append(f"{ns},{name}" + (f",{ns},{depth_rel[i]}" if depth_rel else ""))
        written.append(atomic_write_text(out_dir / "rgb.csv", "\n".join(lines) + "\n"))
    if sequence.depth_paths is not None and copy_depth:
        if layout != SequenceLayout.VSLAMLAB and (sequence.root / "depth.txt").is_file():
            used = sorted({p for p in sequence.depth_paths if p is not None})
            stamps = [p.stem for p in used]
            lines = ["# depth maps", "# timestamp filename"] + [
                f"{s} {p.relative_to(sequence.root).as_posix()}" for s, p in zip(stamps, used)]
            written.append(atomic_write_text(out_dir / "depth.txt", "\n".join(lines) + "\n"))
        for p in sorted({p for p in sequence.depth_paths if p is not None}):
            written.append(atomic_write_bytes(out_dir / p.relative_to(sequence.root), p.read_bytes()))
    for source in sequence.metadata_files:
        if source.name in frame_list_names:
            continue
        target = out_dir / source.relative_to(sequence.root)
        written.append(atomic_write_bytes(target, source.read_bytes()))
    from_file = any(p.relative_to(sequence.root).as_posix() == sequence.camera_source for p in sequence.metadata_files)
    if layout == SequenceLayout.TUM and not from_file:

        written.append(atomic_write_text(out_dir / TUM_INTRINSICS_FILE, intrinsics_yaml(sequence.intrinsics)))
    return written


def _format_seconds(t: float) -> str:
    return f"{t:.6f}" if abs(t) > 1e5 else repr(float(t))


def write_sequence_layout(sequence: Sequence, out_dir: Path, frames: Iterable[np.ndarray], *,
                          copy_depth: bool = True) -> Path:
    """Write a full copy of ``sequence`` with ``frames`` (one array per frame, in order) replacing its images."""
    out_dir = Path(out_dir)
    count = 0
    for index, image in enumerate(frames):
        if index >= len(sequence):
            raise SequenceError(f"{out_dir}: more frames given than the sequence has ({len(sequence)})")
        write_frame(output_frame_path(sequence, out_dir, index), image)
        count += 1
    if count != len(sequence):
        raise SequenceError(f"{out_dir}: {count} frames given for a sequence of {len(sequence)}")
    write_sequence_metadata(sequence, out_dir, copy_depth=copy_depth)
    return out_dir


def copy_sequence(sequence: Sequence, out_dir: Path) -> Path:
    """Byte-for-byte copy of a sequence's frames and metadata into ``out_dir`` (same layout)."""
    out_dir = Path(out_dir)
    names = []
    for path in sequence.frame_paths:
        target = out_dir / path.relative_to(sequence.root)
        target.parent.mkdir(parents=True, exist_ok=True)
        shutil.copyfile(path, target)
        names.append(target.relative_to(out_dir).as_posix())
    write_sequence_metadata(sequence, out_dir, frame_names=names)  # the frames keep their own format (.jpg)
    return out_dir
