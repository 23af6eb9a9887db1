"""Benchmark corrupted-sequence generation (frames/s per family) against plain imagecorruptions.corrupt calls.

For the paper's 23 families x severities, runs ``generate_variants`` (fast backend, one process pool per family
serving all its severities, each input frame read once) on the first ``--frames`` frames of a sequence
(default: KITTI 07 head from ../shared). For the 13 image-space families the baseline, measured in the same run,
is a plain single-process loop per severity: cv2.imread -> imagecorruptions.corrupt -> cv2.imwrite per frame.
Prints frames/s per family (frames x severities / time) and the ratio, and the overall ratio (total times), with
the megabytes each side wrote: ours stores frames uncompressed unless deflate saves two thirds of their bytes
(``FrameEncoding.AUTO``; ``--frame-encoding deflate`` measures ours with the baseline's PNG compression).

    .venv/bin/python benchmarks/bench_corruptions.py --frames 8 --severities 1 5
"""
from __future__ import annotations

import argparse
import os
import shutil
import sys
import tempfile
import time
from pathlib import Path

os.environ.setdefault("MPLBACKEND", "Agg")
sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

import cv2  # noqa: E402

from runners.config import resolve_inputs  # noqa: E402
from runners.corruptions.generate import FrameEncoding, VariantSpec, generate_variants  # noqa: E402
from runners.corruptions.imagecorruptions_compat import library_versions, load_imagecorruptions  # noqa: E402
from runners.sequence_io import load_sequence  # noqa: E402
from runners.vocabulary import Branch, paper_conditions  # noqa: E402


def written_mb(folder: Path) -> float:
    """Megabytes of the frames under ``folder``."""
    return sum(p.stat().st_size for p in folder.rglob("*.png")) / 1e6 if folder.is_dir() else 0.0


def baseline_seconds(frame_paths: list[Path], family: str, severity: int, out_dir: Path) -> float:
    """Plain per-frame imagecorruptions.corrupt in one process, with the same read and write work."""
    import numpy as np

    package = load_imagecorruptions()
    out_dir.mkdir(parents=True, exist_ok=True)
    started = time.perf_counter()
    for k, path in enumerate(frame_paths):
        frame = cv2.imread(str(path), cv2.IMREAD_GRAYSCALE)
        np.random.seed(k)
        corrupted = package.corrupt(frame, severity=severity, corruption_name=family)
        cv2.imwrite(str(out_dir / f"{k:06d}.png"), cv2.cvtColor(corrupted, cv2.COLOR_RGB2BGR))
    return time.perf_counter() - started


def _burn(n: int) -> int:
    total = 0
    for i in range(n):
        total += i * i
    return total


def parallel_capacity(workers: int, n: int = 2_000_000) -> float:
    """Speedup of ``workers`` processes over one on a pure-CPU task right now (shared machines: often < workers)."""
    from concurrent.futures import ProcessPoolExecutor

    started = time.perf_counter()
    for _ in range(2 * workers):
        _burn(n)
    serial = time.perf_counter() - started
    with ProcessPoolExecutor(max_workers=workers) as pool:
        started = time.perf_counter()
        list(pool.map(_burn, [n] * (2 * workers)))
        parallel = time.perf_counter() - started
    return serial / parallel


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--sequence", default=None, help="sequence folder (default: ../shared KITTI 07 head)")
    parser.add_argument("--frames", type=int, default=160, help="frames of the sequence to use")
    parser.add_argument("--severities", type=int, nargs="+", default=[1, 2, 3, 4, 5])
    parser.add_argument("--workers", type=int, default=os.cpu_count() or 1)
    parser.add_argument("--families", nargs="*", default=None, help="restrict to these family config strings")
    parser.add_argument("--skip-geometry", action="store_true", help="only the image-space families")
    parser.add_argument("--frame-encoding", choices=[e.value for e in FrameEncoding], default=FrameEncoding.AUTO.value,
                        help="PNG compression of our frames (the baseline always writes cv2.imwrite's default)")
    args = parser.parse_args(argv)

    if args.sequence is None:
        sequences = resolve_inputs().sequences
        if sequences is None:
            parser.error("no --sequence given and ../shared/sequences not found")
        args.sequence = sequences / "kitti_07_head160"
    sequence = load_sequence(args.sequence).head(args.frames)
    print(f"sequence {sequence.root} ({len(sequence)} frames, {sequence.intrinsics.width}x"
          f"{sequence.intrinsics.height}), workers={args.workers}, cpu_count={os.cpu_count()}")
    print("versions:", library_versions())
    print("load average (1, 5, 15 min) at start: " + ", ".join(f"{v:.2f}" for v in os.getloadavg()))
    print(f"parallel capacity now: {parallel_capacity(args.workers):.2f}x for {args.workers} processes "
          f"(pure-CPU probe; ratios below assume what this machine gives at the moment)")
    conditions = [c for c in paper_conditions(tuple(args.severities))
                  if (args.families is None or not args.families or c.family in args.families)
                  and not (args.skip_geometry and c.branch is not Branch.IMAGE_SPACE)]

    depth_provider = None
    with tempfile.TemporaryDirectory(prefix="bench_corruptions_") as tmp:
        tmp_path = Path(tmp)
        if any(c.branch is not Branch.IMAGE_SPACE for c in conditions) and sequence.depth_paths is None:
            from runners.corruptions.depth import CachedDepth
            from runners.corruptions.plane_sweep import PlaneSweepDepth

            depth_provider = CachedDepth(PlaneSweepDepth(), root=tmp_path / "depth_cache")
            started = time.perf_counter()
            for index in range(len(sequence)):
                depth_provider.depth(sequence, index)
            depth_s = time.perf_counter() - started
            print(f"plane-sweep depth (computed once, cached, excluded from per-family times): "
                  f"{len(sequence) / depth_s:.2f} frames/s")

        rows = []  # (branch, family, severities, ours_s, baseline_s or None)
        groups: dict[tuple[Branch, str], list[int]] = {}
        for condition in conditions:
            groups.setdefault((condition.branch, condition.family), []).append(condition.severity)
        for (branch, family), severities in groups.items():
            specs = [VariantSpec(family, s, tmp_path / "ours" / branch.value / family / str(s), branch)
                     for s in severities]
            started = time.perf_counter()
            generate_variants(sequence, specs, workers=args.workers, depth_provider=depth_provider, progress=False,
                              frame_encoding=args.frame_encoding)
            ours_s = time.perf_counter() - started
            ours_mb = written_mb(tmp_path / "ours" / branch.value / family)
            base_s = None
            if branch is Branch.IMAGE_SPACE:
                base_s = sum(baseline_seconds(sequence.frame_paths, family, s,
                                              tmp_path / "baseline" / family / str(s)) for s in severities)
            base_mb = written_mb(tmp_path / "baseline" / family)
            rows.append((branch, family, severities, ours_s, base_s, ours_mb, base_mb))
            n = len(sequence) * len(severities)
            ratio = f"ratio {base_s / ours_s:6.1f}x" if base_s else ""
            base = f"{n / base_s:8.2f} fps" if base_s else "     n/a    "
            size = f"{ours_mb:7.1f} MB / {base_mb:7.1f} MB" if base_s else f"{ours_mb:7.1f} MB"
            print(f"  {branch.value:15s} {family:22s} s{','.join(map(str, severities))}  ours {n / ours_s:8.2f} fps"
                  f"  baseline {base}  {ratio}  written {size}", flush=True)
            shutil.rmtree(tmp_path / "ours" / branch.value / family, ignore_errors=True)  # bounded disk use
            shutil.rmtree(tmp_path / "baseline" / family, ignore_errors=True)

    image_space = [(o, b, om, bm) for br, _, _, o, b, om, bm in rows if b is not None]
    if image_space:
        total_ours, total_base = sum(r[0] for r in image_space), sum(r[1] for r in image_space)
        print(f"\nimage-space families: ours {total_ours:.1f} s, baseline {total_base:.1f} s; written: ours "
              f"{sum(r[2] for r in image_space):.1f} MB ({args.frame_encoding}), baseline "
              f"{sum(r[3] for r in image_space):.1f} MB (cv2.imwrite PNG)")
        print(f"overall image-space ratio (total baseline time / total ours): {total_base / total_ours:.1f}x")
    other = [(br, o, len(sv)) for br, _, sv, o, b, _, _ in rows if b is None]
    if other:
        frames = len(sequence) * sum(k for _, _, k in other)
        print(f"geometry-aware + compound: {frames} frames in {sum(o for _, o, _ in other):.1f} s "
              f"({frames / sum(o for _, o, _ in other):.2f} fps; no library baseline exists)")
    print("load average (1, 5, 15 min) at end: " + ", ".join(f"{v:.2f}" for v in os.getloadavg()))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
