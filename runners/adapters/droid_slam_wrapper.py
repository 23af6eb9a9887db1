"""Run DROID-SLAM on a frame list and save its full trajectory in TUM layout with the frames' own timestamps.

Runs inside the DROID-SLAM environment (torch, lietorch, droid_backends, cv2, numpy); it imports nothing
from this project. It follows upstream ``demo.py`` (same image stream, same ``Droid`` arguments and defaults),
then, unlike demo.py, writes ``droid.terminate(...)`` (one pose per streamed frame, ``tx ty tz qx qy qz qw``)
to ``--out`` stamped with the timestamp of each frame it was given::

    python droid_slam_wrapper.py --frames frames.txt --calib calib.txt --weights droid.pth --out traj.tum \
        [--droid-root DROID-SLAM] [--stride 1] [--seed 0] [--buffer 512] [--upsample] ...

``frames.txt``: ``timestamp path`` per line. ``calib.txt``: ``fx fy cx cy [k1 k2 p1 p2 [k3]]``.
"""
from __future__ import annotations

import argparse
import os
import random
import sys


def image_stream(frames, calib_path, stride):
    """Upstream demo.py's stream over an explicit frame list: resize to ~384x512 area, crop to /8."""
    import cv2
    import numpy as np
    import torch

    calib = np.loadtxt(calib_path, delimiter=" ")
    fx, fy, cx, cy = calib[:4]
    K = np.eye(3)
    K[0, 0], K[0, 2], K[1, 1], K[1, 2] = fx, cx, fy, cy
    for t, (_, path) in enumerate(frames[::stride]):
        image = cv2.imread(path)
        if image is None:
            raise RuntimeError(f"{path}: cannot read frame")
        if len(calib) > 4:
            image = cv2.undistort(image, K, calib[4:])
        h0, w0, _ = image.shape
        h1 = int(h0 * np.sqrt((384 * 512) / (h0 * w0)))
        w1 = int(w0 * np.sqrt((384 * 512) / (h0 * w0)))
        image = cv2.resize(image, (w1, h1))
        image = image[:h1 - h1 % 8, :w1 - w1 % 8]
        image = torch.as_tensor(image).permute(2, 0, 1)
        intrinsics = torch.as_tensor([fx, fy, cx, cy])
        intrinsics[0::2] *= (w1 / w0)
        intrinsics[1::2] *= (h1 / h0)
        yield t, image[None], intrinsics


def read_frames(path):
    frames = []
    with open(path, encoding="utf-8") as handle:
        for line in handle:
            text = line.strip()
            if text and not text.startswith("#"):
                stamp, name = text.split(maxsplit=1)
                frames.append((float(stamp), name))
    if not frames:
        raise SystemExit(f"{path}: no frames listed")
    return frames


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--frames", required=True)
    parser.add_argument("--calib", required=True)
    parser.add_argument("--out", required=True)
    parser.add_argument("--droid-root", default=None, help="DROID-SLAM checkout (adds <root>/droid_slam to sys.path)")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--stride", type=int, default=1)
    parser.add_argument("--weights", default="droid.pth")
    parser.add_argument("--buffer", type=int, default=512)
    parser.add_argument("--image_size", default=[240, 320])
    parser.add_argument("--disable_vis", action="store_true")
    parser.add_argument("--beta", type=float, default=0.3)
    parser.add_argument("--filter_thresh", type=float, default=2.4)
    parser.add_argument("--warmup", type=int, default=8)
    parser.add_argument("--keyframe_thresh", type=float, default=4.0)
    parser.add_argument("--frontend_thresh", type=float, default=16.0)
    parser.add_argument("--frontend_window", type=int, default=25)
    parser.add_argument("--frontend_radius", type=int, default=2)
    parser.add_argument("--frontend_nms", type=int, default=1)
    parser.add_argument("--backend_thresh", type=float, default=22.0)
    parser.add_argument("--backend_radius", type=int, default=2)
    parser.add_argument("--backend_nms", type=int, default=3)
    parser.add_argument("--upsample", action="store_true")
    return parser


def import_droid(droid_root):
    if droid_root:
        sys.path.insert(0, os.path.join(droid_root, "droid_slam"))
        sys.path.insert(0, droid_root)
    try:
        from droid import Droid  # upstream layout: demo.py does sys.path.append('droid_slam')
    except ImportError:
        from droid_slam.droid import Droid  # installed package layout (pip install .)
    return Droid


def write_tum(path, stamps, poses):
    tmp = f"{path}.tmp"
    with open(tmp, "w", encoding="utf-8") as handle:
        for stamp, pose in zip(stamps, poses):
            handle.write(" ".join(repr(float(v)) for v in (stamp, *pose[:7])) + "\n")
    os.replace(tmp, path)


def main(argv=None) -> int:
    args = build_parser().parse_args(argv)
    args.stereo = False
    frames = read_frames(args.frames)
    import numpy as np
    import torch

    random.seed(args.seed)
    np.random.seed(args.seed)
    torch.manual_seed(args.seed)
    torch.cuda.manual_seed_all(args.seed)
    torch.multiprocessing.set_start_method("spawn")
    Droid = import_droid(args.droid_root)
    droid = None
    for t, image, intrinsics in image_stream(frames, args.calib, args.stride):
        if droid is None:
            args.image_size = [image.shape[2], image.shape[3]]
            droid = Droid(args)
        droid.track(t, image, intrinsics=intrinsics)
    traj_est = droid.terminate(image_stream(frames, args.calib, args.stride))
    traj_est = np.asarray(traj_est, dtype=np.float64).reshape(-1, 7)
    streamed = frames[::args.stride]
    if traj_est.shape[0] != len(streamed):
        print(f"droid returned {traj_est.shape[0]} poses for {len(streamed)} streamed frames", file=sys.stderr)
        return 3
    write_tum(args.out, [stamp for stamp, _ in streamed], traj_est)
    print(f"saved {traj_est.shape[0]} poses to {args.out}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
