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
change: its digests are still those of commit b162e50. Issue 25 again (0.5.0) changed flow_vo on purpose (3-level
Lucas-Kanade of 5 iterations, the backward check from the track's previous place, top-ups at 80 % of the last, lean
MAGSAC++, closed-form two-view depths): its digests are the 0.5.0 outputs, produced by ``output_digests``.

Two machines, two sets for sparse_vo. OpenCV, numpy and OpenBLAS pick their SIMD kernels by CPU, and a chaotic
tracker turns a last-bit difference into another trajectory: on the development VM of 2026-12-24 (AMD EPYC with
AVX-512) flow_vo matched every digest here, and sparse_vo, unchanged since b162e50, matched none, the same at commit
1f65bbe and after (disabling AVX-512 in numpy and OpenCV, or OpenBLAS's Haswell kernels, did not bring them back).
Its digests on that machine are ``ALSO_SEEN``: an output must match the pinned set or that one. A change of the code
still fails on both machines; a third machine may need its own set (the trackers' accuracy there is checked by
``benchmarks/bench_tracker_versions.py``).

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
# commit b162e50, flow_vo from 0.5.0 (issue 25)
EXPECTED = {
    ('noise_gap', 'flow_vo', 0): (
        "5dfae3578a003119a89ea5a5c8189f7c912945ea32c646acabd877c3f134c6a0",
        "8582eb35e7e6c51366bea7ac8cea9c9185509792fd6bd11c913a25361863a370"),
    ('noise_gap', 'sparse_vo', 0): (
        "02afde21cc4b5ec0465ff14e7ca38f705d3db70e63e4ca71377498f7d45439e1",
        "fe905a65c304ec30338df8a8294710ceb61138433d72733b94029fa01197de36"),
    ('scene', 'flow_vo', 0): (
        "7981e568932002b0811228ba120670fc11c8ea0d7edac104bc3208569a4433c1",
        "d89920c2deca1408127a8571767016154d0729201cb61350c6345def8d428379"),
    ('scene', 'flow_vo', 5): (
        "5482e86abbd9db99e4ceb09c64f32154edde30f924e58deed5b8af6ec9b7f697",
        "db27205661b76fa90530bf70af467e96b43496a0d1899d8ae9bb3e7025035e2f"),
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
        "7bd5e4a4a78657b50711110644a9defaaaf7411f524085aad1c8406f49181201",
    ('noise_gap', 'sparse_vo', 0):
        "a203cdca454040a781aad74fdc31b6d972eb09fa82bc1c75a7e8e724516aff7c",
    ('scene', 'flow_vo', 0):
        "20ba9924746fcd7dcac11bc8dc9776a247284360b3743b20ca510c99e1c96c90",
    ('scene', 'flow_vo', 5):
        "fec42c1d358485c9350be16df96c97511ec044b39ed2f2a7f8264f312aa87ecc",
    ('scene', 'sparse_vo', 0):
        "78b8044169e6ed82e7870fe656a7426a03e3696de40d808306344bc575d0e567",
    ('scene', 'sparse_vo', 5):
        "3ac199532be073f06496c70dc2e0d939b005c99f65b3790753f9cd36bfe6edab",
}

# (sequence, tracker, seed) -> (trajectory, BASE columns, whole state file) sha256 of the same code on the AVX-512 VM
# of 2026-12-24 (``output_digests`` there, at 1f65bbe and at 0.5.0: identical)
ALSO_SEEN: dict = {
    ('scene', 'sparse_vo', 0): (
        "2bb034934125ff84fb24ecefab7ef5b379704cb8946c10749aeae233f389479b",
        "0acf32baea8293c2760e9649e9ad122472f61c4c56336a44fa39a728c35c730f",
        "332a3fa70e5b71fbe68b3b1f84704083508a00a46f8c15c46ed2832a37b9a5ea"),
    ('scene', 'sparse_vo', 5): (
        "caf4acd3349dabff33c3868c20b8d499b12c1c58668d0a7496efd2bc35bc0fec",
        "a3dd5285a2e4c3bb74a5dc7995b7ba302d5ce43c4f68c08046ece42785117260",
        "724e6aead7fe2061ad2ea9cbd39fcf2e045760208c32f50920e8b5049ff941a4"),
    ('noise_gap', 'sparse_vo', 0): (
        "bd3a99c53c43a164453115be0ce198357578425f13170ef0843054263777ae9e",
        "86a1afc72cf5e6c815c7b431acaba5e1d79989f73a160f2a92ae8fda8970893c",
        "cc86eebc8ca0232ff31d295b77ac4bc3a92ab3991d98043301f4059f8957c565"),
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
    pinned = (*EXPECTED[case], EXPECTED_WITH_RATIOS[case])
    assert digests in {pinned, ALSO_SEEN.get(case)}, f"{case}: {digests} is neither the pinned set nor ALSO_SEEN"
