"""Tiny textured sequences in every supported layout (camera moving along x), for tests of any consumer."""
from __future__ import annotations

from pathlib import Path

import cv2
import numpy as np

from runners.atomic_io import atomic_write_text
from runners.sequence_io import TUM_DEPTH_SCALE, SequenceLayout, write_frame


def write_synthetic_sequence(out_dir: Path, layout: SequenceLayout | str = SequenceLayout.KITTI, *,
                             n_frames: int = 8, width: int = 96, height: int = 64, seed: int = 0,
                             with_depth: bool = False, rgb: bool = False) -> Path:
    """Write a tiny textured sequence (camera moving along x) in ``layout``, for tests of any consumer."""
    layout = SequenceLayout(layout)
    out_dir = Path(out_dir)
    rng = np.random.default_rng(seed)
    texture = cv2.GaussianBlur(rng.integers(0, 256, (height, width + 4 * n_frames, 3)).astype(np.uint8),
                               (5, 5), 1.5)
    fx = fy = 0.8 * width
    cx, cy = width / 2.0, height / 2.0
    stamps = np.arange(n_frames) * 0.1
    folder = {"kitti": "image_0", "vslamlab": "rgb_0"}.get(layout.value, "rgb")
    names = []
    for i in range(n_frames):
        image = texture[:, 4 * i:4 * i + width]
        image = image if rgb else cv2.cvtColor(image, cv2.COLOR_RGB2GRAY)
        name = f"{folder}/{i:06d}.png" if layout in (SequenceLayout.KITTI, SequenceLayout.VSLAMLAB) \
            else f"{folder}/{1000 + stamps[i]:.6f}.png"
        write_frame(out_dir / name, image)
        names.append(name)
    positions = np.column_stack([stamps * 1.0, np.zeros(n_frames), np.zeros(n_frames)])
    if layout == SequenceLayout.KITTI:
        atomic_write_text(out_dir / "times.txt", "".join(f"{t:.6e}\n" for t in stamps))
        p0 = f"{fx:.6e} 0 {cx:.6e} 0 0 {fy:.6e} {cy:.6e} 0 0 0 1 0"
        atomic_write_text(out_dir / "calib.txt", f"P0: {p0}\n")
        atomic_write_text(out_dir / "poses" / f"{out_dir.name}.txt",
                          "".join(f"1 0 0 {x:.6f} 0 1 0 0 0 0 1 0\n" for x in positions[:, 0]))
        return out_dir
    t_abs = 1000 + stamps if layout != SequenceLayout.VSLAMLAB else stamps
    gt_lines = [f"{t:.6f} {x:.6f} 0 0 0 0 0 1" for t, x in zip(t_abs, positions[:, 0])]
    depth_names = []
    if with_depth:
        for i in range(n_frames):
            depth = (rng.uniform(1.0, 5.0, (height, width)) * TUM_DEPTH_SCALE).astype(np.uint16)
            depth[0, 0] = 0
            depth_names.append(f"depth{'_0' if layout == SequenceLayout.VSLAMLAB else ''}/{t_abs[i] + 0.004:.6f}.png")
            write_frame(out_dir / depth_names[-1], depth)
    if layout == SequenceLayout.VSLAMLAB:
        header = "ts_rgb_0 (ns),path_rgb_0" + (",ts_depth_0 (ns),path_depth_0" if with_depth else "")
        rows = [f"{int(round(t * 1e9))},{n}" + (f",{int(round(t * 1e9))},{depth_names[i]}" if with_depth else "")
                for i, (t, n) in enumerate(zip(t_abs, names))]
        atomic_write_text(out_dir / "rgb.csv", "\n".join([header] + rows) + "\n")
        depth_line = f"     depth_name: depth_0,\n     depth_factor: {TUM_DEPTH_SCALE},\n" if with_depth else ""
        atomic_write_text(out_dir / "calibration.yaml", (
            "%YAML 1.2\n---\ncameras:\n"
            f"  - {{cam_name: rgb_0,\n     cam_type: {'rgb+depth' if with_depth else 'gray'},\n{depth_line}"
            f"     cam_model: pinhole,\n     focal_length: [{fx}, {fy}],\n     principal_point: [{cx}, {cy}],\n"
            f"     image_dimension: [{width}, {height}],\n     fps: 10.0,\n"
            "     T_BS: [1, 0, 0, 0, 0, 1, 0, 0, 0, 0, 1, 0, 0, 0, 0, 1] # Sensor extrinsics wrt. the body-frame.\n"
            "    }\n"))
        gt_csv = ["ts (ns),tx (m),ty (m),tz (m),qx,qy,qz,qw"] + [
            f"{int(round(t * 1e9))},{x:.6f},0,0,0,0,0,1" for t, x in zip(t_abs, positions[:, 0])]
        atomic_write_text(out_dir / "groundtruth.csv", "\n".join(gt_csv) + "\n")
        return out_dir
    atomic_write_text(out_dir / "rgb.txt", "".join(f"{t:.6f} {n}\n" for t, n in zip(t_abs, names)))
    atomic_write_text(out_dir / "groundtruth.txt", "# timestamp tx ty tz qx qy qz qw\n" + "\n".join(gt_lines) + "\n")
    if with_depth:
        atomic_write_text(out_dir / "depth.txt", "".join(f"{t + 0.004:.6f} {n}\n" for t, n in zip(t_abs, depth_names)))
    if layout == SequenceLayout.VSLAMLAB_OLD:
        atomic_write_text(out_dir / "calibration.yaml", (
            "%YAML:1.0\n\nCamera.model: Pinhole\n\n"
            f"Camera.fx: {fx}\nCamera.fy: {fy}\nCamera.cx: {cx}\nCamera.cy: {cy}\n\n"
            "Camera.k1: 0.0\nCamera.k2: 0.0\nCamera.p1: 0.0\nCamera.p2: 0.0\nCamera.k3: 0.0\n\n"
            f"Camera.w: {width}\nCamera.h: {height}\n\n# Camera frames per second\nCamera.fps: 10.0\n"
            + (f"\n#Depth map parameters\ndepth_factor: {TUM_DEPTH_SCALE}\n" if with_depth else "")))
    else:
        intr = out_dir / "intrinsics" / "Monocular_synthetic.yaml"
        atomic_write_text(intr, f"%YAML:1.0\nCamera.fx: {fx}\nCamera.fy: {fy}\nCamera.cx: {cx}\nCamera.cy: {cy}\n")
    return out_dir
