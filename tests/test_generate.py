"""generate_variant on tiny generated sequences: layout, manifest, reuse, resume, refusal, parallel, dispatch."""
from __future__ import annotations

import json
from pathlib import Path

import cv2
import numpy as np
import pytest
from synthetic_sequence import write_synthetic_sequence

from runners.corruptions.generate import GenerationError, generate_variant, variant_dir
from runners.sequence_io import SequenceError, load_sequence


@pytest.fixture()
def kitti_like(tmp_path):
    return load_sequence(write_synthetic_sequence(tmp_path / "kitti_like", "kitti", n_frames=6, width=96, height=64))


def _manifest(out):
    return json.loads((out / "manifest.json").read_text())


def test_generates_same_layout_with_complete_manifest(kitti_like, tmp_path):
    out = tmp_path / "out"
    result = generate_variant(kitti_like, "gaussian_noise", 3, out, progress=False)
    assert result.status == "generated" and result.frames_written == 6
    copy = load_sequence(out)
    assert copy.layout == "kitti" and len(copy) == 6 and copy.intrinsics == kitti_like.intrinsics
    assert copy.read_frame(2, "rgb").shape == (64, 96, 3)
    assert copy.groundtruth().num_poses == 6
    manifest = _manifest(out)
    assert manifest["complete"] and manifest["parameters"]["family"] == "gaussian_noise"
    assert manifest["parameters"]["severity"] == 3 and manifest["parameters"]["seed_policy"] == "sha256"
    assert "imagecorruptions" in manifest["library_versions"] and len(manifest["output_sha256"]) == 6
    assert len(manifest["input"]["frame_sha256"]) == 6 and len(set(manifest["seeds"])) == 6


def test_reuse_resume_and_refusal(kitti_like, tmp_path):
    out = tmp_path / "out"
    first = generate_variant(kitti_like, "snow", 2, out, progress=False)
    frame3 = (out / "image_0" / "000003.png").read_bytes()
    assert generate_variant(kitti_like, "snow", 2, out, progress=False).status == "reused"
    # Interrupted run: a frame missing and the manifest not complete -> only that frame is redone.
    (out / "image_0" / "000003.png").unlink()
    manifest = _manifest(out)
    manifest["complete"] = False
    (out / "manifest.json").write_text(json.dumps(manifest))
    resumed = generate_variant(kitti_like, "snow", 2, out, progress=False)
    assert resumed.status == "completed" and resumed.frames_written == 1
    assert (out / "image_0" / "000003.png").read_bytes() == frame3  # same seed -> same frame
    # A tampered output frame breaks the recorded hash: never taken as complete.
    (out / "image_0" / "000001.png").write_bytes(b"\x89PNG\r\n\x1a\ntruncated")
    redone = generate_variant(kitti_like, "snow", 2, out, progress=False)
    assert redone.status == "completed" and redone.frames_written == 1
    with pytest.raises(GenerationError, match="different variant"):
        generate_variant(kitti_like, "snow", 3, out, progress=False)
    assert first.manifest_path == out / "manifest.json"


def test_parallel_equals_sequential(kitti_like, tmp_path):
    a = generate_variant(kitti_like, "glass_blur", 1, tmp_path / "a", workers=1, progress=False)
    b = generate_variant(kitti_like, "glass_blur", 1, tmp_path / "b", workers=2, progress=False)
    assert _manifest(a.out_dir)["output_sha256"] == _manifest(b.out_dir)["output_sha256"]


def test_fixed_temporal_mode_uses_one_seed(kitti_like, tmp_path):
    result = generate_variant(kitti_like, "frost", 4, tmp_path / "f", temporal="fixed", progress=False)
    assert len(set(_manifest(result.out_dir)["seeds"])) == 1


@pytest.mark.parametrize("workers", [1, 2])
def test_bad_input_frame_names_it_and_leaves_manifest_incomplete(tmp_path, workers):
    root = write_synthetic_sequence(tmp_path / "seq", "kitti", n_frames=4)
    bad = root / "image_0" / "000002.png"
    bad.write_bytes(bad.read_bytes()[:50])
    with pytest.raises(SequenceError, match=r"000002\.png") as caught:
        generate_variant(root, "contrast", 1, tmp_path / "out", workers=workers, progress=False)
    assert any("frame 2" in note for note in getattr(caught.value, "__notes__", []))
    assert _manifest(tmp_path / "out")["complete"] is False


def test_geometry_dispatch_with_dataset_depth(tmp_path):
    seq = load_sequence(write_synthetic_sequence(tmp_path / "tum", "tum", n_frames=3, with_depth=True, rgb=True))
    result = generate_variant(seq, "fog", 3, tmp_path / "fog", branch="geometry_aware", progress=False)
    manifest = _manifest(result.out_dir)
    assert manifest["parameters"]["branch"] == "geometry_aware"
    assert manifest["parameters"]["depth_source"]["provider"] == "dataset"
    copy = load_sequence(result.out_dir)
    assert copy.layout == "tum" and copy.read_depth(0) is not None
    assert not np.array_equal(copy.read_frame(1, "rgb"), seq.read_frame(1, "rgb"))
    with pytest.raises(ValueError, match="ambiguous"):
        generate_variant(seq, "fog", 3, tmp_path / "x", progress=False)


def test_variant_dir_is_self_describing(tmp_path):
    path = variant_dir(tmp_path, "kitti_07_head160", "image_space", "fog", 3)
    assert path.relative_to(tmp_path).as_posix() == (
        "seq=kitti_07_head160/branch=image_space/corruption=fog/severity=3/temporal=per_frame/repeat=0")


def test_compound_dispatch_without_depth(kitti_like, tmp_path):
    result = generate_variant(kitti_like, "brightness+contrast", 2, tmp_path / "bc", progress=False)
    assert _manifest(result.out_dir)["parameters"]["branch"] == "compound"
    frame = load_sequence(result.out_dir).read_frame(0, "rgb").astype(float)
    assert frame.std() < kitti_like.read_frame(0, "rgb").astype(float).std()  # contrast reduced


def test_clean_branch_copies_frames(kitti_like, tmp_path):
    result = generate_variant(kitti_like, "clean", 0, tmp_path / "clean", progress=False)
    copy = load_sequence(result.out_dir)
    assert np.array_equal(copy.read_frame(3), kitti_like.read_frame(3))


def test_frames_without_manifest_are_not_trusted(kitti_like, tmp_path):
    out = tmp_path / "out"
    (out / "image_0").mkdir(parents=True)
    stranger = kitti_like.frame_paths[0].read_bytes()  # a valid PNG, but not made by this variant
    (out / "image_0" / "000000.png").write_bytes(stranger)
    result = generate_variant(kitti_like, "pixelate", 2, out, progress=False)
    assert result.status == "generated" and result.frames_written == 6
    assert (out / "image_0" / "000000.png").read_bytes() != stranger


def test_compact_gray_png_is_lossless(kitti_like, tmp_path):
    compact = generate_variant(kitti_like, "zoom_blur", 2, tmp_path / "c", progress=False)
    full = generate_variant(kitti_like, "zoom_blur", 2, tmp_path / "f", compact_gray_png=False, progress=False)
    a, b = load_sequence(compact.out_dir), load_sequence(full.out_dir)
    assert a.is_gray and not b.is_gray
    assert np.array_equal(a.read_frame(4, "rgb"), b.read_frame(4, "rgb"))


def test_frame_encodings_store_the_same_pixels(kitti_like, tmp_path):
    stored = generate_variant(kitti_like, "gaussian_noise", 5, tmp_path / "s", frame_encoding="stored",
                              progress=False)
    deflated = generate_variant(kitti_like, "gaussian_noise", 5, tmp_path / "d", frame_encoding="deflate",
                                progress=False)
    auto = generate_variant(kitti_like, "gaussian_noise", 5, tmp_path / "a", progress=False)
    assert _manifest(auto.out_dir)["frame_encoding"] == "auto"
    a, b, c = (load_sequence(r.out_dir) for r in (stored, deflated, auto))
    for i in (0, 5):
        assert np.array_equal(a.read_frame(i, "rgb"), b.read_frame(i, "rgb"))
        assert np.array_equal(a.read_frame(i, "rgb"), c.read_frame(i, "rgb"))
    # AUTO stores incompressible (noise) frames like STORED; the pixels never depend on the encoding.
    assert (auto.out_dir / "image_0" / "000000.png").read_bytes() == (stored.out_dir / "image_0" / "000000.png").read_bytes()
    assert _manifest(stored.out_dir)["parameters"] == _manifest(deflated.out_dir)["parameters"]


def _batch_specs(tmp_path, tag):
    from runners.corruptions.generate import VariantSpec

    return [VariantSpec(family, severity, tmp_path / tag / f"{family}-{severity}")
            for family in ("gaussian_noise", "zoom_blur", "snow") for severity in (1, 4)]


@pytest.mark.parametrize("workers", [1, 2])
def test_batch_equals_one_variant_at_a_time(kitti_like, tmp_path, workers):
    from runners.corruptions.generate import generate_variants

    batch = generate_variants(kitti_like, _batch_specs(tmp_path, "batch"), workers=workers, progress=False)
    assert [r.status for r in batch] == ["generated"] * 6
    for spec, result in zip(_batch_specs(tmp_path, "single"), batch):
        single = generate_variant(kitti_like, spec.family, spec.severity, spec.out_dir, progress=False)
        assert _manifest(single.out_dir)["output_sha256"] == _manifest(result.out_dir)["output_sha256"]
        assert _manifest(single.out_dir)["seeds"] == _manifest(result.out_dir)["seeds"]


def test_batch_reads_each_input_frame_once(kitti_like, tmp_path, monkeypatch):
    from runners.corruptions.generate import generate_variants
    from runners.sequence_io import Sequence

    reads: list[tuple[int, str]] = []
    original = Sequence.read_frame

    def counting(self, index, mode="gray"):
        reads.append((index, mode))
        return original(self, index, mode)

    monkeypatch.setattr(Sequence, "read_frame", counting)
    generate_variants(kitti_like, _batch_specs(tmp_path, "b"), workers=1, progress=False)
    assert sorted(reads) == sorted(set(reads)) and len({i for i, _ in reads}) == len(kitti_like)


def test_batch_failure_keeps_finished_variants_and_resumes(kitti_like, tmp_path, monkeypatch):
    from runners.corruptions import generate as generate_module
    from runners.corruptions.generate import generate_variants

    specs = _batch_specs(tmp_path, "b")
    original = generate_module.corrupt_compact
    snow4_calls = []

    def failing_on_last_frame(image, family, severity, seed, **kwargs):
        if family == "snow" and severity == 4:
            snow4_calls.append(seed)
            if len(snow4_calls) == len(kitti_like):
                raise RuntimeError("injected failure")
        return original(image, family, severity, seed, **kwargs)

    monkeypatch.setattr(generate_module, "corrupt_compact", failing_on_last_frame)
    with pytest.raises(RuntimeError, match="injected failure") as caught:
        generate_variants(kitti_like, specs, workers=1, progress=False)
    assert any("snow s4" in note and "frame 5" in note for note in caught.value.__notes__)
    # Frame-major order: the last frame of the five other variants was written before the failure, so they
    # are finished and complete; the failed one is not, and keeps its first five frames.
    complete = {spec.out_dir.name: _manifest(spec.out_dir)["complete"] for spec in specs}
    assert complete == {name: name != "snow-4" for name in complete}
    monkeypatch.setattr(generate_module, "corrupt_compact", original)
    resumed = generate_variants(kitti_like, specs, workers=1, progress=False)
    assert {spec.out_dir.name: (r.status, r.frames_written) for r, spec in zip(resumed, specs)} == {
        name: ("completed", 1) if name == "snow-4" else ("reused", 0) for name in complete}
    again = generate_variants(kitti_like, specs, workers=2, progress=False)
    assert [r.status for r in again] == ["reused"] * 6


def test_evolving_mode_writes_the_single_frame_result_and_records_its_keys(kitti_like, tmp_path):
    from runners.corruptions.generate import corrupt_single_frame
    from runners.corruptions.temporal_evolving import EVOLVING_PERIOD, key_seeds
    from runners.sequence_io import read_image

    out = tmp_path / "evolving"
    generate_variant(kitti_like, "gaussian_noise", 3, out, temporal="evolving", workers=2, progress=False)
    manifest = _manifest(out)
    assert manifest["parameters"]["evolving_period"] == EVOLVING_PERIOD
    assert manifest["parameters"]["evolving_version"] >= 1
    assert manifest["seeds"][4] == list(key_seeds(kitti_like.name, "gaussian_noise", 3, 4))
    for index in (0, 5):
        written = read_image(out / manifest["output_frames"][index], "rgb")
        alone = corrupt_single_frame(kitti_like, "gaussian_noise", 3, index, temporal="evolving")
        assert np.array_equal(written, alone)
    per_frame = generate_variant(kitti_like, "gaussian_noise", 3, tmp_path / "pf", progress=False).out_dir
    clean = [kitti_like.read_frame(i, "rgb").astype(float) for i in (2, 3)]

    def step(folder):  # how much the noise field changes from frame 2 to frame 3
        frames = [read_image(folder / _manifest(folder)["output_frames"][i], "rgb").astype(float) for i in (2, 3)]
        return np.abs((frames[1] - clean[1]) - (frames[0] - clean[0])).mean()

    assert 0 < step(out) < 0.3 * step(per_frame)
    # Stateless: an interrupted evolving variant resumes frame by frame like a per-frame one.
    (out / manifest["output_frames"][3]).unlink()
    manifest["complete"] = False
    (out / "manifest.json").write_text(json.dumps(manifest))
    resumed = generate_variant(kitti_like, "gaussian_noise", 3, out, temporal="evolving", progress=False)
    assert resumed.status == "completed" and resumed.frames_written == 1
    with pytest.raises(GenerationError, match="different variant"):
        generate_variant(kitti_like, "gaussian_noise", 3, out, temporal="fixed", progress=False)


def test_peak_memory_does_not_grow_with_sequence_length(tmp_path):
    """Frames are streamed: 4x the frames must not mean (anywhere near) 4x the traced peak memory."""
    import tracemalloc

    from runners.corruptions.generate import VariantSpec, generate_variants

    sequence = load_sequence(write_synthetic_sequence(tmp_path / "s", "kitti", n_frames=48, width=320, height=240,
                                                      rgb=True))
    frame_bytes = 320 * 240 * 3

    def traced_peak(n_frames: int) -> int:
        head = sequence.head(n_frames)
        generate_variants(head, [VariantSpec("contrast", 1, tmp_path / f"warm{n_frames}")], progress=False)
        specs = [VariantSpec(f, 3, tmp_path / f"run{n_frames}" / f) for f in ("gaussian_noise", "zoom_blur")]
        tracemalloc.start()
        try:
            generate_variants(head, specs, progress=False)
            return tracemalloc.get_traced_memory()[1]
        finally:
            tracemalloc.stop()

    short, long = traced_peak(12), traced_peak(48)
    print(f"traced peak: 12 frames {short / 1e6:.2f} MB, 48 frames {long / 1e6:.2f} MB")
    assert long < short + 4 * frame_bytes  # holding the 36 extra frames would add 8.3 MB


def test_auto_deflates_only_frames_where_it_saves_two_thirds():
    from runners.corruptions.generate import DEFLATE_RATIO, FrameEncoding, _deflate_pays, _png_bytes

    rng = np.random.default_rng(3)
    smooth = np.tile(np.arange(320, dtype=np.uint8)[None, :] // 3, (120, 1))   # a ramp: deflates to a few %
    noisy = rng.integers(0, 256, size=(120, 320, 3), dtype=np.uint8)          # does not deflate at all
    textured = np.clip(smooth.astype(int) + rng.integers(-12, 13, size=smooth.shape), 0, 255).astype(np.uint8)
    assert _deflate_pays(smooth) and not _deflate_pays(noisy) and not _deflate_pays(textured)
    for image in (smooth, noisy, textured):
        stored = _png_bytes(image, Path("x.png"), FrameEncoding.STORED)
        auto = _png_bytes(image, Path("x.png"), FrameEncoding.AUTO)
        deflated = _png_bytes(image, Path("x.png"), FrameEncoding.DEFLATE)
        assert auto == (deflated if _deflate_pays(image) else stored)  # one of the two, chosen by the pixels alone
        assert auto == _png_bytes(image.copy(), Path("y.png"), FrameEncoding.AUTO)  # reproducible bytes
        decoded = cv2.imdecode(np.frombuffer(auto, np.uint8), cv2.IMREAD_UNCHANGED)
        assert np.array_equal(decoded if image.ndim == 2 else cv2.cvtColor(decoded, cv2.COLOR_BGR2RGB), image)
    assert len(_png_bytes(smooth, Path("x.png"), FrameEncoding.AUTO)) < DEFLATE_RATIO * smooth.nbytes


def test_fast_paths_version_is_per_family(kitti_like, tmp_path):
    # A change to one family's fast path (shot noise: version 3) must not turn the others' folders stale.
    from runners.corruptions.fast_paths import FAMILY_VERSIONS, FAST_PATHS_VERSION

    shot = generate_variant(kitti_like, "shot_noise", 2, tmp_path / "shot", progress=False)
    zoom = generate_variant(kitti_like, "zoom_blur", 2, tmp_path / "zoom", progress=False)
    assert _manifest(shot.out_dir)["parameters"]["fast_paths_version"] == FAMILY_VERSIONS["shot_noise"] == 3
    assert _manifest(zoom.out_dir)["parameters"]["fast_paths_version"] == FAST_PATHS_VERSION == 2
