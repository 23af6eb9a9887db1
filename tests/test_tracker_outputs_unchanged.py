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

Issue 25 (0.6.0) changed sparse_vo on purpose (optical flow between keyframes, epipolar-guided matching of new
points, the bundle adjustment's reduced system as matrix products): its digests are the 0.6.0 outputs, produced by
``output_digests`` on the development VM of 2026-12-25 (AMD EPYC, AVX-512). Issue 25 again (0.7.0) changed sparse_vo
on purpose (windowed matching in the initialisation, at most 300 points followed by the flow, a 9 px Lucas-Kanade
window): its digests are the 0.7.0 outputs, produced by ``output_digests`` on the same kind of VM. Issue 25 again
(0.8.0) moved sparse_vo's bundle adjustment and epipolar matching into compiled loops (``runners.trackers.kernels``:
the same equations summed in another order, so other last bits): its digests are the 0.8.0 outputs, produced by
``output_digests`` on the same kind of VM.

Machines. OpenCV, numpy and OpenBLAS pick their SIMD kernels by CPU, and a chaotic tracker can turn a last-bit
difference into another trajectory: sparse_vo 0.5.0 wrote other bytes on that VM than on the one that pinned it.
0.6.0's and 0.7.0's digests were checked there with AVX-512 disabled in numpy and OpenCV and OpenBLAS on its Haswell
(AVX2+FMA) kernels: the same bytes. Without AVX2/FMA (OpenBLAS's Sandybridge kernels, or OpenCV's baseline SSE paths) they
differ. On a second development VM (AMD EPYC without AVX-512: AVX2+FMA, numpy at X86_V3, OpenCV at AVX2) the 0.7.0
and 0.8.0 sparse_vo digests differ too, even with ``OPENBLAS_CORETYPE=Haswell``; the cause was not traced (flow_vo's
bytes are the same there). That VM's 0.8.0 set, the same in two runs, is ``ALSO_SEEN``: a change of the code fails on
both machines.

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
# 0.8.0, flow_vo from 0.5.0 (issue 25)
EXPECTED = {
    ('noise_gap', 'flow_vo', 0): (
        "5dfae3578a003119a89ea5a5c8189f7c912945ea32c646acabd877c3f134c6a0",
        "8582eb35e7e6c51366bea7ac8cea9c9185509792fd6bd11c913a25361863a370"),
    ('noise_gap', 'sparse_vo', 0): (
        "5f18ab21e8a2d48cbe6e0a5b02329ecbab9287ad3f0b47718295a480bd324a26",
        "3f30d361604e9c5cb90777f1a61ec74ce4a8df5b26908b09ba3174054fe84244"),
    ('scene', 'flow_vo', 0): (
        "7981e568932002b0811228ba120670fc11c8ea0d7edac104bc3208569a4433c1",
        "d89920c2deca1408127a8571767016154d0729201cb61350c6345def8d428379"),
    ('scene', 'flow_vo', 5): (
        "5482e86abbd9db99e4ceb09c64f32154edde30f924e58deed5b8af6ec9b7f697",
        "db27205661b76fa90530bf70af467e96b43496a0d1899d8ae9bb3e7025035e2f"),
    ('scene', 'sparse_vo', 0): (
        "625e69c470e5817e0c2ad267e69f87a1f0f1a2f3954fb840ba43fc1f7113f540",
        "fa91f125a870dd022f6c68b565bc46ee20baa201315184b3ec4b36254804327c"),
    ('scene', 'sparse_vo', 5): (
        "7a9016d1db4a2009d1dd97bb338ac9b9247570d8e6fa2882b1a4093167669f57",
        "be309e503c91fc62259f11116c8509ac20bc4a7ee7973b2c08f1eef9b1327344"),
}

# (sequence, tracker, seed) -> sha256 of the whole tracking_state.csv with the ratio columns (issue 26)
EXPECTED_WITH_RATIOS: dict = {
    ('noise_gap', 'flow_vo', 0):
        "7bd5e4a4a78657b50711110644a9defaaaf7411f524085aad1c8406f49181201",
    ('noise_gap', 'sparse_vo', 0):
        "c438329f946937ba8735b89be994210b137b9545bce4e4421f20e73b9b5536a6",
    ('scene', 'flow_vo', 0):
        "20ba9924746fcd7dcac11bc8dc9776a247284360b3743b20ca510c99e1c96c90",
    ('scene', 'flow_vo', 5):
        "fec42c1d358485c9350be16df96c97511ec044b39ed2f2a7f8264f312aa87ecc",
    ('scene', 'sparse_vo', 0):
        "c42646cf842048e1cd611be534df35697e271855731b83f23a6f71dbd062b25e",
    ('scene', 'sparse_vo', 5):
        "4e33f3341634d7594e19c591f6a744ef756edd4d778dbd5675d690a4aa9c730d",
}

# (sequence, tracker, seed) -> (trajectory, BASE columns, whole state file) sha256 of the same code on another machine,
# where its floating-point kernels give other last bits (see the module docstring): sparse_vo 0.8.0 on the AVX2-only VM
ALSO_SEEN: dict = {
    ('noise_gap', 'sparse_vo', 0): (
        "a1be7616fb229e7de3a0775392707342de3a1823e8afa956d698a342af50aa1d",
        "2208568cc3cf9d01e6d12dc390736725b642211b59143cd85532fc879af1f72c",
        "3121c1b0bf647d641a87e0a81ec32b8f6e4c7529197fd9323695d5b5230a4ec6"),
    ('scene', 'sparse_vo', 0): (
        "85112bd1f523703336dd84f44f5931ccb1e129f3e4bb2e8d0eb74e2b9019e518",
        "db8819a6bc3085867c1f94c0fb7aa922f6a65c4f2902f7ee059969e871de8d5d",
        "7bdd1b9afce5a2b87d71d8fdf15a4c0db1d08b9c995e01335a78158d2896e5c1"),
    ('scene', 'sparse_vo', 5): (
        "362cce4509686b42a9b5ef25ca91b70480c79f867594cf1064dac6a938fc02ca",
        "3a0c25139110a6fc41decd49b22d5fc990b56bfa876f7501e87de597009e21e3",
        "c737d94d27ce5348d1e772cc7baedf2e5139dc56564c0061be051046ca5873eb"),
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
