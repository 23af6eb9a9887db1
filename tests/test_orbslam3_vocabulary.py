"""The DBoW2 vocabulary builder: k-majority clustering, TF-IDF weights, the text format ORB-SLAM3 reads."""
from __future__ import annotations

import math

import numpy as np
import pytest

from runners.trackers import orbslam3_vocabulary as vocab_mod
from runners.trackers.orb_vocabulary import (
    DESCRIPTOR_BYTES,
    VocabularyError,
    VocabularyParams,
    build_tree,
    build_vocabulary,
    check_vocabulary_file,
    k_majority,
    read_vocabulary_text,
    set_idf_weights,
    vocabulary_text,
)
from runners.trackers.orbslam3_vocabulary import (
    VocabularyKind,
    VocabularySetupError,
    built_vocabulary,
    resolve_vocabulary,
)

pytestmark = pytest.mark.slow  # real trackers, the whole archive or process kills: outside the fast loop


def _textured_frames(n: int = 6, size: int = 160) -> list[np.ndarray]:
    """Grey frames with corners and blobs (a shifting random texture, so ORB finds features)."""
    rng = np.random.default_rng(3)
    base = (rng.random((size + 8 * n, size + 8 * n)) > 0.5).astype(np.uint8) * 255
    import cv2
    base = cv2.resize(cv2.resize(base, None, fx=0.25, fy=0.25, interpolation=cv2.INTER_AREA), base.shape[::-1],
                      interpolation=cv2.INTER_NEAREST)
    return [np.ascontiguousarray(base[4 * i:4 * i + size, 3 * i:3 * i + size]) for i in range(n)]


def test_k_majority_centres_are_bitwise_majorities():
    rng = np.random.default_rng(0)
    prototypes = rng.random((5, 256)) > 0.5
    flips = rng.random((400, 256)) < 0.1                         # descriptors near 5 prototypes
    bits = (prototypes[np.arange(400) % 5] ^ flips).astype(np.float32)
    centres, labels = k_majority(bits, 5, rng)
    assert len(centres) <= 5 and labels.min() == 0 and labels.max() == len(centres) - 1
    hamming = (bits[:, None, :] != centres[None, :, :]).sum(2)
    np.testing.assert_array_equal(hamming.argmin(1), labels)          # converged: each row at its nearest centre
    for c in range(len(centres)):
        np.testing.assert_array_equal(centres[c], (bits[labels == c].mean(0) >= 0.5).astype(np.float32))


def test_tree_text_round_trip_header_nodes_weights_and_no_trailing_newline(tmp_path):
    rng = np.random.default_rng(1)
    descriptors = rng.integers(0, 256, (3000, DESCRIPTOR_BYTES), dtype=np.uint8)
    image_of = np.repeat(np.arange(30), 100)
    tree, word_of = build_tree(descriptors, k=6, levels=3, seed=0)
    set_idf_weights(tree, word_of, image_of)
    text = vocabulary_text(tree)
    lines = text.split("\n")
    assert lines[0] == "6 3 0 0" and not text.endswith("\n")
    assert len(lines) - 1 == tree.n_nodes - 1                        # one line per node but the root
    back = read_vocabulary_text(text)
    assert back.parents == tree.parents and back.is_leaf == tree.is_leaf
    assert all(p < i for i, p in enumerate(back.parents) if i)      # parents precede children
    assert all(len(back.descriptors[i]) == DESCRIPTOR_BYTES for i in range(1, back.n_nodes))
    word = int(word_of[0])
    images_with_word = len(set(image_of[word_of == word].tolist()))
    assert back.weights[word] == pytest.approx(math.log(30 / images_with_word), rel=1e-5)
    assert all(w == 0 for w, leaf in zip(back.weights[1:], back.is_leaf[1:]) if not leaf)
    path = tmp_path / "voc.txt"
    path.write_text(text)
    assert check_vocabulary_file(path).levels == 3


def test_check_vocabulary_file_rejects_what_dbow2_would_misread(tmp_path):
    good = vocabulary_text(build_tree(np.random.default_rng(2).integers(0, 256, (200, 32), dtype=np.uint8), 4, 2)[0])
    cases = {"trailing_newline": good + "\n", "bad_header": "x y\n" + good.split("\n", 1)[1],
             "short_line": good + "\n0 1 2 3", "empty": "",
             "header_out_of_range": "30 6 0 0\n" + good.split("\n", 1)[1]}
    for name, text in cases.items():
        path = tmp_path / f"{name}.txt"
        path.write_text(text)
        with pytest.raises(VocabularyError):
            check_vocabulary_file(path)


def test_build_vocabulary_from_frames_counts_words():
    text, stats = build_vocabulary(_textured_frames(), VocabularyParams(k=5, levels=3, features_per_frame=300))
    tree = read_vocabulary_text(text)
    assert stats["n_frames"] == 6 and stats["n_nodes"] == tree.n_nodes and stats["n_words"] == tree.n_words > 25


def test_built_vocabulary_is_cached_by_content(tmp_path, monkeypatch):
    frames = _textured_frames()
    calls = []

    def tiny():
        calls.append(1)
        return frames, [{"sequence": "tiny", "frames": len(frames), "frames_sha256": "abc"}]

    monkeypatch.setitem(vocab_mod.TRAINING_SETS, "tiny", tiny)
    params = VocabularyParams(k=5, levels=3, features_per_frame=300)
    first = built_vocabulary("tiny", params, cache_root=tmp_path)
    built_at = first.path.stat().st_mtime_ns
    vocab_mod._built_vocabulary.cache_clear()
    second = built_vocabulary("tiny", params, cache_root=tmp_path)
    assert first.kind is VocabularyKind.BUILT and first.sha256 == second.sha256
    assert second.path.stat().st_mtime_ns == built_at                # read from the cache, not rebuilt
    assert second.training["training_frames"][0]["sequence"] == "tiny"
    # handed on by path (as the adapter does), it is still named as built
    again = resolve_vocabulary(second.path)
    assert again.kind is VocabularyKind.BUILT and again.sha256 == first.sha256


def test_resolve_vocabulary_missing_or_corrupt_path_is_a_setup_error(tmp_path, monkeypatch):
    with pytest.raises(VocabularySetupError, match="not found"):
        resolve_vocabulary(tmp_path / "ORBvoc.txt")
    corrupt = tmp_path / "ORBvoc.txt"
    corrupt.write_text("10 6 0 0\n0 1 garbage\n")
    with pytest.raises(VocabularySetupError, match="corrupt"):
        resolve_vocabulary(corrupt)
    monkeypatch.setenv("FOD_ORB_VOCABULARY", str(tmp_path / "absent.txt"))
    with pytest.raises(VocabularySetupError, match="FOD_ORB_VOCABULARY"):
        resolve_vocabulary()
