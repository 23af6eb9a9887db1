"""Fake tracker programs for tests: same command lines and outputs as the real ones, no SLAM inside."""
from __future__ import annotations

import os
import stat
import sys
from pathlib import Path

# Follows the embedded-tracker contract; behaviour chosen by --config '{"mode": ...}'.
EMBEDDED_FAKE = r'''
import argparse, json, os, sys, time
parser = argparse.ArgumentParser()
parser.add_argument("--sequence"); parser.add_argument("--out"); parser.add_argument("--seed", type=int, default=0)
parser.add_argument("--max-frames", type=int, default=None); parser.add_argument("--config", default="{}")
args = parser.parse_args()
cfg = json.loads(args.config)
mode = cfg.get("mode", "ok")
times = [float(line) for line in open(os.path.join(args.sequence, "times.txt")) if line.strip()]
times = times[:args.max_frames] if args.max_frames else times
log = cfg.get("invocation_log")
if log:
    with open(log, "a") as handle:
        handle.write(f"{os.path.basename(args.sequence)} {args.seed}\n")
print(f"fake tracker mode={mode} frames={len(times)} seed={args.seed}", flush=True)
time.sleep(float(cfg.get("sleep_s", 0)))
if mode == "hang":
    time.sleep(3600)
if mode == "crash":
    print("Traceback (most recent call last):\n  File \"x\", line 1\nRuntimeError: tracking exploded", file=sys.stderr)
    sys.exit(1)
if mode == "cuda_oom":
    print("torch.OutOfMemoryError: CUDA out of memory. Tried to allocate 2.00 GiB", file=sys.stderr)
    sys.exit(1)
if mode in ("escape", "segv_with_child"):  # leave a process behind: out of the session (double fork + setsid) or in it
    pid_file = cfg["pid_file"]
    if os.fork() == 0:
        if mode == "escape":
            os.setsid()
            if os.fork() != 0:
                os._exit(0)
        with open(pid_file + ".tmp", "w") as handle:
            handle.write(str(os.getpid()))
        os.rename(pid_file + ".tmp", pid_file)
        time.sleep(120)
        os._exit(0)
    while not os.path.exists(pid_file):
        time.sleep(0.01)
    if mode == "segv_with_child":
        import signal
        os.kill(os.getpid(), signal.SIGSEGV)
if mode == "memory":
    blocks = []
    while True:
        blocks.append(b"x" * (20 * 2**20)); time.sleep(0.01)
os.makedirs(args.out, exist_ok=True)
with open(os.path.join(args.out, "trajectory.tum"), "w") as handle:
    if mode == "bad_times":
        handle.write("123.456 0 0 0 0 0 0 1\n")
    elif mode != "empty":
        for i, t in enumerate(times):
            handle.write(f"{t:.6f} {0.1 * i + 0.01 * args.seed} 0 0 0 0 0 1\n")
with open(os.path.join(args.out, "tracking_state.csv"), "w") as handle:
    handle.write("frame,state\n" + "".join(f"{i},OK\n" for i in range(len(times))))
'''

# ORB-SLAM2 mono_tum: argv = vocabulary settings sequence; rgb.txt has 3 header lines; saves in cwd.
MONO_TUM_FAKE = r'''
import os, sys
vocabulary, settings, sequence = sys.argv[1:4]
assert open(settings).readline().startswith("%YAML:1.0")
lines = open(os.path.join(sequence, "rgb.txt")).read().splitlines()[3:]
stamps = [float(line.split()[0]) for line in lines]
for line in lines:
    assert os.path.exists(os.path.join(sequence, line.split()[1]))
print("Images in the sequence: %d" % len(stamps))
print("New Map created with 156 points")
mode = os.environ.get("FAKE_ORB_MODE", "ok")
if mode == "crash":
    print("terminate called after throwing an instance of 'std::length_error'")
    print("  what():  cannot create std::vector larger than max_size()")
    sys.exit(134)
with open("KeyFrameTrajectory.txt", "w") as f:
    for i, t in enumerate(stamps[::2]):
        f.write("%.6f %.7f 0.0000000 0.0000000 0.0000000 0.0000000 0.0000000 1.0000000\n" % (t, 0.1 * i))
print("Saving keyframe trajectory to KeyFrameTrajectory.txt ...\n\ntrajectory saved!")
sys.exit(139 if mode == "segv_on_exit" else 0)
'''

# DPVO demo.py: upstream argparse; writes saved_trajectories/<name>.txt stamped with frame indices.
DPVO_DEMO_FAKE = r'''
import argparse, os, random
from pathlib import Path
import numpy as np
parser = argparse.ArgumentParser()
parser.add_argument('--network', type=str, default='dpvo.pth'); parser.add_argument('--imagedir', type=str)
parser.add_argument('--calib', type=str); parser.add_argument('--name', type=str, default='result')
parser.add_argument('--stride', type=int, default=2); parser.add_argument('--skip', type=int, default=0)
parser.add_argument('--config', default="config/default.yaml"); parser.add_argument('--timeit', action='store_true')
parser.add_argument('--viz', action="store_true"); parser.add_argument('--plot', action="store_true")
parser.add_argument('--opts', nargs='+', default=[]); parser.add_argument('--save_ply', action="store_true")
parser.add_argument('--save_colmap', action="store_true"); parser.add_argument('--save_trajectory', action="store_true")
args = parser.parse_args()
print("Running with config...")
fx, fy, cx, cy = np.loadtxt(args.calib, delimiter=" ")[:4]
images = sorted(os.listdir(args.imagedir))[args.skip::args.stride]
noise = np.random.rand()  # seeded by the bootstrap
if args.save_trajectory:
    Path("saved_trajectories").mkdir(exist_ok=True)
    with open(f"saved_trajectories/{args.name}.txt", "w") as f:
        for t in range(len(images)):
            f.write(f"{float(t)} {t * 0.1 + noise} 0 0 0 0 0 1\n")
'''

# DROID-SLAM's droid.Droid stand-in (in <root>/droid_slam/droid.py): one pose per streamed frame.
DROID_MODULE_FAKE = r'''
import numpy as np
class Droid:
    def __init__(self, args):
        self.args, self.n = args, 0
    def track(self, t, image, intrinsics=None):
        assert image.ndim == 4 and image.shape[0] == 1
        self.n += 1
    def terminate(self, stream):
        count = sum(1 for _ in stream)
        poses = np.zeros((count, 7)); poses[:, 6] = 1.0; poses[:, 0] = np.arange(count) * 0.1
        return poses
'''

# pixi stand-in: `pixi run ... -e <env> execute_mono <args>` -> writes <exp>/00000_KeyFrameTrajectory.txt.
PIXI_FAKE = r'''
import os, sys
argv = sys.argv[1:]
env = argv[argv.index("-e") + 1]
rest = argv[argv.index("execute_mono") + 1:]
if env == "orbslam2":
    values = dict(part.split(":", 1) for part in rest)
else:
    values = {rest[i][2:]: rest[i + 1] for i in range(0, len(rest), 2)}
stamps = [line.split()[0] for line in open(values["rgb_txt"]) if line.strip()]
with open(os.path.join(values["exp_folder"], "00000_KeyFrameTrajectory.txt"), "w") as f:
    for i, t in enumerate(stamps):
        f.write("%.6f %f 0 0 0 0 0 1\n" % (float(t), 0.1 * i))
print("trajectory saved!")
'''


def write_script(path: Path, body: str, executable: bool = True) -> Path:
    """Write a Python script (with a shebang of this interpreter) and make it executable."""
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(f"#!{sys.executable}\n{body}")
    if executable:
        path.chmod(path.stat().st_mode | stat.S_IXUSR | stat.S_IXGRP | stat.S_IXOTH)
    return path


def write_kitti_sequence(folder: Path, n_frames: int = 6, missing: int | None = None) -> Path:
    """A tiny raw-KITTI sequence through the project's own writer (optionally with one frame deleted)."""
    from synthetic_sequence import write_synthetic_sequence

    write_synthetic_sequence(folder, "kitti", n_frames=n_frames, width=32, height=24)
    times = [0.1038752 * i for i in range(n_frames)]  # KITTI-like times with 7 significant digits
    (folder / "times.txt").write_text("".join(f"{t:.7e}\n" for t in times))
    if missing is not None:
        os.remove(folder / "image_0" / f"{missing:06d}.png")
    return folder
