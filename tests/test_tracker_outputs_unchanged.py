"""The embedded trackers' outputs are pinned: speed-ups of their code must leave every written byte unchanged.

Each case runs a tracker's command line (``python -m runners.trackers.<name>``, in process, one cv2 thread) on a
small generated sequence (the procedural courtyard of ``runners.synthetic_scene``, and a copy of it whose middle
frames are noise, which drives sparse_vo through LOST and RELOC and flow_vo through MOTION_MODEL) and compares the
sha256 of ``trajectory.tum`` and ``tracking_state.csv`` with the digests below.

Issue 26 (runners.trackers 0.3.0) appended the health ratio columns (``runners.trackers.health.RATIOS``) to
``tracking_state.csv``, on purpose. The trajectory digests did not move; the state file is now pinned twice: its six
``health.BASE`` columns (each line cut after its sixth field) still hash to the digests of commit b162e50, and the
whole file (with the ratio columns) to ``EXPECTED_WITH_RATIOS``, produced by ``output_digests`` at issue 26.

Issue 25 (runners.trackers 0.4.0) changed flow_vo on purpose (MAGSAC++, a 9 px Lucas-Kanade window, corners
found on a halved copy of wide frames; re-validated by ``benchmarks/bench_tracker_versions.py``): its digests here are
the 0.4.0 outputs, produced by ``output_digests`` at issue 25 (the old ones are in git history). sparse_vo did not
change: its digests are still those of commit b162e50.

How the digests were first obtained: by ``output_digests`` of this file run on the trackers as of commit b162e50 (before
the issue-15 speed-ups: KD-tree per frame, 64-bit popcount, vectorised ratio filter, BA loop invariants), i.e.
``git archive b162e50 runners | tar -x -C /tmp/orig`` and
``PYTHONPATH=/tmp/orig python -c "import sys; sys.path.insert(0, 'tests'); import test_tracker_outputs_unchanged as t;
print(t.output_digests('/tmp/pin'))"``. A change that moves any output (a pose in its 9th decimal, a state, an inlier
count) fails here; a deliberate change of behaviour updates the digests (and ``TRACKERS_VERSION``) on purpose.
"""
from __future__ import annotations

import hashlib
from pathlib import Path

import cv2
import pytest

from runners.synthetic_scene import SceneConfig, write_sequence
from runners.trackers.failure_inputs import write_sequence_with_failure_tail
from runners.trackers.flow_vo import main as flow_vo_main
from runners.trackers.health import BASE
from runners.trackers.sparse_vo import main as sparse_vo_main
from runners.trackers.trajectory_writer import STATE_FILE, TRAJECTORY_FILE

SCENE = SceneConfig(width=160, height=120, n_frames=40, seed=0)
MAINS = {"sparse_vo": sparse_vo_main, "flow_vo": flow_vo_main}
CASES = (("scene", "sparse_vo", 0), ("scene", "sparse_vo", 5), ("scene", "flow_vo", 0), ("scene", "flow_vo", 5),
         ("noise_gap", "sparse_vo", 0), ("noise_gap", "flow_vo", 0))

# (sequence, tracker, seed) -> (sha256 of trajectory.tum, sha256 of tracking_state.csv's BASE columns): sparse_vo from
# commit b162e50, flow_vo from 0.4.0 (issue 25)
EXPECTED = {
    ('noise_gap', 'flow_vo', 0): (
        "47731acd0160a02236731b2e043dde5cc9eaff42aef200538f6c3e14b7a79c16",
        "16dd2ea47d12844a6f8532e1354b8e3cae5a137da2a6fab10f8db11f726a0104"),
    ('noise_gap', 'sparse_vo', 0): (
        "02afde21cc4b5ec0465ff14e7ca38f705d3db70e63e4ca71377498f7d45439e1",
        "fe905a65c304ec30338df8a8294710ceb61138433d72733b94029fa01197de36"),
    ('scene', 'flow_vo', 0): (
        "4a402fd78ce8ca4fd890dd2235360f0ae55137d0fa0a68500ec81d71dc9ed83d",
        "0140cbab8b97a09b6c8e95f7108c68f2b11a5cf15534cac1a9c7ba604da568f4"),
    ('scene', 'flow_vo', 5): (
        "0047d025ea649ef81ec2f8decc9044203d3ec811d95dfcfcc5608f7d49090186",
        "6201085d7dce3f2623e91828e61057e56103d4042ca34a2b87c05924b2d632dd"),
    ('scene', 'sparse_vo', 0): (
        "c88c029286703eb2df3f35267e70f2d61347b3877df6fa7c43e92881a60c8bdc",
        "6d92b65d39675683fa50d4efd9bf75d7d058d5c62d7348ad2b0c96a0ba82597f"),
    ('scene', 'sparse_vo', 5): (
        "09b49fab1985ac14514491d9aebd48105809054f15edc16f0b330be37d7f7057",
        "ecaa6adc5813efb35a780150e732bdcac748326137cfe0870b6133da757969e5"),
}

# (sequence, tracker, seed) -> sha256 of the whole tracking_state.csv with the ratio columns (issue 26)
EXPECTED_WITH_RATIOS: dict = {
    ('noise_gap', 'flow_vo', 0):
        "f432e5662547fe1bf652118abf2064864c3d183a1b0626d5e1f38131d40c9dfb",
    ('noise_gap', 'sparse_vo', 0):
        "a203cdca454040a781aad74fdc31b6d972eb09fa82bc1c75a7e8e724516aff7c",
    ('scene', 'flow_vo', 0):
        "9fb34edee17bdb39b53285d582efb562ce47edd3f949c1add15966ea9940b646",
    ('scene', 'flow_vo', 5):
        "5c63e34f0d1b5651d01e7ad06651bcf631bb85d0b3447d65acd23681dc4d9960",
    ('scene', 'sparse_vo', 0):
        "78b8044169e6ed82e7870fe656a7426a03e3696de40d808306344bc575d0e567",
    ('scene', 'sparse_vo', 5):
        "3ac199532be073f06496c70dc2e0d939b005c99f65b3790753f9cd36bfe6edab",
}


def base_columns(text: bytes) -> bytes:
    """The file as a reader of the six ``BASE`` columns sees it: every line cut after its sixth field."""
    return b"".join(b",".join(line.split(b",")[:len(BASE)]) + b"\n" for line in text.splitlines())


def make_sequences(root: str | Path) -> dict[str, Path]:
    """The generated inputs: the courtyard scene, and the same with frames 16-19 replaced by noise."""
    root = Path(root)
    scene = write_sequence(root / "scene", SCENE, progress=False)
    gap = root / "noise_gap"
    if not (gap / "rgb.csv").is_file():
        write_sequence_with_failure_tail(scene, gap, n_real=16, n_failure=4, n_resume=20)
    return {"scene": scene, "noise_gap": gap}


def run_case(sequences: dict[str, Path], out_root: Path, sequence: str, tracker: str, seed: int) -> tuple[str, str, str]:
    """Run one tracker CLI; the sha256 of its trajectory, of its state file's ``BASE`` columns, of its state file."""
    out = Path(out_root) / f"{sequence}-{tracker}-{seed}"
    threads = cv2.getNumThreads()
    try:
        code = MAINS[tracker](["--sequence", str(sequences[sequence]), "--out", str(out), "--seed", str(seed),
                               "--threads", "1"])
    finally:
        cv2.setNumThreads(threads)
    assert code == 0, f"{tracker} exited {code} on {sequence}"
    trajectory, state = ((out / name).read_bytes() for name in (TRAJECTORY_FILE, STATE_FILE))
    return tuple(hashlib.sha256(data).hexdigest() for data in (trajectory, base_columns(state), state))


def output_digests(root: str | Path) -> dict:
    """Digests of every case (how ``EXPECTED`` was produced)."""
    sequences = make_sequences(Path(root) / "inputs")
    return {case: run_case(sequences, Path(root) / "out", *case) for case in CASES}


@pytest.fixture(scope="module")
def sequences(tmp_path_factory):
    return make_sequences(tmp_path_factory.mktemp("pinned_inputs"))


@pytest.mark.parametrize("case", CASES, ids=["-".join(map(str, c)) for c in CASES])
def test_tracker_outputs_are_byte_identical_to_the_pinned_digests(sequences, tmp_path, case):
    digests = run_case(sequences, tmp_path, *case)
    assert digests[:2] == EXPECTED[case]
    assert digests[2] == EXPECTED_WITH_RATIOS[case]
