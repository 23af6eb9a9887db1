"""Command line of corrupted-sequence generation: ``python -m runners.corruptions.generate SEQUENCE OUT ...``.

Writes one self-describing folder per family x severity x repeat (``variant_dir`` layout) with its
``manifest.json``; re-running reuses complete folders and completes interrupted ones. Families: names
(``fog``, ``gaussian_noise``, ``rain+contrast``) or ``branch/family`` where a name is ambiguous
(``image_space/fog``, ``geometry_aware/fog``); none given means the paper's 23.
"""
from __future__ import annotations

import argparse
import sys

from runners.errors import ProjectError
from runners.vocabulary import SEVERITIES, TemporalMode

EPILOG = """examples:
  python -m runners.corruptions.generate ../shared/sequences/tum_fr1_xyz_head90 data/corrupted \\
      --families image_space/fog rain+contrast --severities 1 3 5 --n-frames 40
  python -m runners.corruptions.generate /data/my_sequence out/ --temporal fixed --seeds 0 1 2 --workers 4
exit status: 0 done, 2 bad input (the message names the file and what to fix)."""


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="python -m runners.corruptions.generate", description=__doc__,
                                     epilog=EPILOG, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("sequence", help="sequence folder (VSLAM-LAB rgb_0/+rgb.csv+calibration.yaml, old "
                                         "rgb/+rgb.txt+calibration.yaml, raw KITTI odometry or raw TUM RGB-D)")
    parser.add_argument("out", help="output root; variants go to OUT/frames=<n>/seq=<name>/branch=.../...")
    parser.add_argument("--families", nargs="*", default=[],
                        help="family names or branch/family (default: the paper's 23 families)")
    parser.add_argument("--severities", type=int, nargs="+", default=list(SEVERITIES), help="1..5 (default all)")
    parser.add_argument("--seeds", type=int, nargs="+", default=[0],
                        help="corruption repeats: each seed draws new random fields (default 0)")
    parser.add_argument("--n-frames", type=int, default=0, help="corrupt only the first N frames (0: all)")
    parser.add_argument("--temporal", choices=[m.value for m in TemporalMode], default=TemporalMode.PER_FRAME.value,
                        help="per_frame (the paper's redraw), fixed (one field), evolving (slow drift)")
    parser.add_argument("--severity-scale", choices=["absolute", "scene_relative"], default="absolute",
                        help="fog density: the paper's beta per metre, or from the scene's median depth")
    parser.add_argument("--workers", type=int, default=1, help="worker processes")
    parser.add_argument("--depth-cache", default=None, help="where plane-sweep depth is cached")
    parser.add_argument("--quiet", action="store_true", help="no progress bar")
    return parser


def main(argv: list[str] | None = None) -> int:
    """Plan, then generate every variant for every seed; print one line per folder."""
    from runners.corruptions.variant_plan import plan_generation, run_generation

    args = build_parser().parse_args(argv)
    try:
        for seed in args.seeds:
            plan = plan_generation(args.sequence, args.families, args.severities, n_frames=args.n_frames,
                                   output_root=args.out, temporal=args.temporal, repeat=seed,
                                   depth_cache=args.depth_cache)
            print(f"{plan.sequence.name}: {len(plan.sequence)} frames, {len(plan.specs)} variants, repeat {seed}",
                  file=sys.stderr)
            for result in run_generation(plan, workers=args.workers, progress=not args.quiet,
                                         severity_scale=args.severity_scale):
                print(f"{result.status}\t{result.frames_written}/{result.frames_total}\t{result.out_dir}")
    except (ProjectError, ValueError, OSError) as error:
        print(f"generate: error: {error}", file=sys.stderr)
        return 2
    return 0
