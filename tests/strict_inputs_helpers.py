"""Sequences for the strict-input tests, built from the shared heads (a few frames copied into tmp_path)."""
from __future__ import annotations

import shutil
from pathlib import Path

import cv2

from runners.sequence_io import copy_sequence, load_sequence

TUM = "tum_fr1_xyz_head90"
KITTI = "kitti_07_head160"

# The README's VSLAM-LAB calibration.yaml example, verbatim.
README_VSLAMLAB_YAML = """%YAML 1.2
---
cameras:
  - {cam_name: rgb_0, cam_model: pinhole, focal_length: [517.3, 516.5], principal_point: [318.6, 255.3],
     image_dimension: [640, 480], distortion_coefficients: [0.262, -0.953, -0.005, 0.003, 1.163],
     depth_factor: 5000.0, fps: 30.0}
"""


def opencv_yaml(**fields) -> str:
    """The README's OpenCV/ORB-SLAM form (``%YAML:1.0``, one ``key: value`` per line)."""
    values = {"fx": 517.306408, "fy": 516.469215, "cx": 318.643040, "cy": 255.313989, **fields}
    return "%YAML:1.0\n" + "".join(f"Camera.{k}: {v}\n" for k, v in values.items() if v is not None)


def tum_copy(shared: Path, folder: Path, n_frames: int = 8) -> Path:
    """A raw TUM folder: the first ``n_frames`` of the shared TUM head (its intrinsics file, ground truth, depth)."""
    return copy_sequence(load_sequence(shared / "sequences" / TUM).head(n_frames), folder)


def kitti_copy(shared: Path, folder: Path, n_frames: int = 8) -> Path:
    """A raw KITTI folder: the first ``n_frames`` of the shared KITTI head (times.txt cut to those frames)."""
    root = copy_sequence(load_sequence(shared / "sequences" / KITTI).head(n_frames), folder)
    times = (root / "times.txt").read_text().splitlines()[:n_frames]
    (root / "times.txt").write_text("\n".join(times) + "\n")
    return root


def old_layout(shared: Path, folder: Path, calibration: str, n_frames: int = 8) -> Path:
    """VSLAM-LAB old layout (rgb/ + rgb.txt + calibration.yaml) from the TUM head's frames."""
    root = tum_copy(shared, folder, n_frames)
    shutil.rmtree(root / "intrinsics_from_ORB_SLAM2")
    (root / "calibration.yaml").write_text(calibration)
    return root


def vslamlab_layout(shared: Path, folder: Path, calibration: str = README_VSLAMLAB_YAML, n_frames: int = 8,
                    rows: list[str] | None = None) -> Path:
    """VSLAM-LAB layout (rgb_0/ + rgb.csv + calibration.yaml) from the TUM head's frames; ``rows`` replaces the
    CSV body (header kept) when given."""
    source = load_sequence(shared / "sequences" / TUM).head(n_frames)
    root = Path(folder)
    (root / "rgb_0").mkdir(parents=True)
    body = []
    for index, (path, stamp) in enumerate(zip(source.frame_paths, source.timestamps)):
        shutil.copyfile(path, root / "rgb_0" / f"{index:06d}.png")
        body.append(f"{int(round(stamp * 1e9))},rgb_0/{index:06d}.png")
    (root / "rgb.csv").write_text("\n".join(["ts_rgb_0 (ns),path_rgb_0"] + (rows if rows is not None else body)) + "\n")
    (root / "calibration.yaml").write_text(calibration)
    return root


def as_jpeg(root: Path) -> Path:
    """Re-encode a TUM folder's frames as JPEG and list those in rgb.txt."""
    lines = []
    for line in (root / "rgb.txt").read_text().splitlines():
        if line.startswith("#"):
            lines.append(line)
            continue
        stamp, name = line.split()
        jpeg = Path(name).with_suffix(".jpg")
        cv2.imwrite(str(root / jpeg), cv2.imread(str(root / name)))
        (root / name).unlink()
        lines.append(f"{stamp} {jpeg.as_posix()}")
    (root / "rgb.txt").write_text("\n".join(lines) + "\n")
    return root


def damage_jpeg(path: Path) -> Path:
    """Cut the middle out of a JPEG, keeping its EOI marker (libjpeg decodes on, filling the rest)."""
    data = path.read_bytes()
    path.write_bytes(data[: len(data) // 5] + data[int(len(data) * 0.95):])
    return path


def rgb_txt_rows(root: Path) -> list[str]:
    return [line for line in (root / "rgb.txt").read_text().splitlines() if line and not line.startswith("#")]


def rewrite_rgb_txt(root: Path, rows: list[str], header: bool = True) -> None:
    head = ["# color images", "# timestamp filename"] if header else []
    (root / "rgb.txt").write_text("\n".join(head + rows) + "\n")
