"""Run one embedded tracker over one sequence for several seeds and write its outputs and CPU times.

Run by ``benchmarks/bench_tracker_versions.py`` once with the current ``runners`` and once with a baseline version's
``runners`` (extracted from git) first on ``PYTHONPATH``: this file only uses what every tracker version has
(``load_sequence``, ``camera_from_sequence``, the tracker classes and ``write_tracker_outputs``), so the same probe
measures both. Frames are decoded before the clock starts: the CPU seconds are the tracker's own (decoding is
timed separately, once), which is what a faster tracker changes.
"""
from __future__ import annotations

import os

for _var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS", "NUMEXPR_NUM_THREADS"):
    os.environ[_var] = "1"

import argparse  # noqa: E402
import importlib  # noqa: E402
import json  # noqa: E402
import time  # noqa: E402
from pathlib import Path  # noqa: E402

import cv2  # noqa: E402

# benchmarks/, the script's own folder
from tracker_parts import COMPONENTS, EXTRACTION, PartTimers, time_extractor, time_parts  # noqa: E402


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--tracker", required=True, help="module name under runners.trackers (sparse_vo, flow_vo)")
    parser.add_argument("--sequence", required=True)
    parser.add_argument("--seeds", type=int, nargs="+", default=[0])
    parser.add_argument("--out", required=True, help="folder: seed=<s>/ tracker outputs and times.json")
    parser.add_argument("--components", action="store_true",
                        help="also time the parts of COMPONENTS (CPU seconds per part and seed in times.json)")
    parser.add_argument("--config", default=None,
                        help="JSON object of config fields to override, as the tracker CLIs' --config (settings "
                             "trials; the baseline runs its own defaults)")
    args = parser.parse_args(argv)
    cv2.setNumThreads(1)
    from runners.sequence_io import load_sequence
    from runners.trackers import TRACKERS_VERSION
    from runners.trackers.tracker_cli import camera_from_sequence, load_config
    from runners.trackers.trajectory_writer import write_tracker_outputs

    module = importlib.import_module(f"runners.trackers.{args.tracker}")
    tracker_cls = next(getattr(module, n) for n in dir(module)
                       if getattr(getattr(module, n), "name", None) == args.tracker)
    config_cls = next(getattr(module, n) for n in dir(module) if n.endswith("VOConfig"))
    sequence = load_sequence(args.sequence)
    decode_started = time.process_time()
    frames = [sequence.read_frame(i, "gray") for i in range(len(sequence))]
    decode_cpu = time.process_time() - decode_started
    config = load_config(config_cls, args.config)  # an unknown or mistyped field fails here, naming it
    out = Path(args.out)
    times = {"config": json.loads(args.config or "{}"), "version": TRACKERS_VERSION, "n_frames": len(frames),
             "decode_cpu_s": decode_cpu, "seeds": {}}
    timers = PartTimers()
    parts = COMPONENTS.get(args.tracker, {}) if args.components else {}
    time_parts(timers, module, tracker_cls, parts)
    for seed in args.seeds:
        timers.totals = {}
        started = time.process_time()
        tracker = tracker_cls(camera_from_sequence(sequence), config, seed)
        time_extractor(timers, tracker)
        for index, frame in enumerate(frames):
            tracker.process(index, float(sequence.timestamps[index]), frame)
        records = tracker.records()
        times["seeds"][str(seed)] = time.process_time() - started
        if hasattr(tracker, "extractor"):
            times.setdefault("extract_cpu_s", {})[str(seed)] = timers.totals.get(EXTRACTION, 0.0)
        if parts:
            times.setdefault("components_cpu_s", {})[str(seed)] = dict(timers.totals)
        write_tracker_outputs(out / f"seed={seed}", records, {"name": args.tracker, "seed": seed,
                                                              "version": TRACKERS_VERSION})
    (out / "times.json").write_text(json.dumps(times, indent=1), encoding="utf-8")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
