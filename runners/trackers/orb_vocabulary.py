"""Build a DBoW2 ORB vocabulary (ORB-SLAM's ``ORBvoc.txt`` text format) from frames the project has.

ORB-SLAM3 cannot start without a bag-of-words vocabulary, and the official ``ORBvoc.txt`` cannot be
downloaded on every machine. DBoW2 builds one by hierarchical k-majority clustering of binary ORB
descriptors (k-means++ seeding, Hamming distance, each centre the bitwise majority of its cluster) down
to ``L`` levels, then weights each word by its inverse document frequency (TF-IDF). This module does the
same, vectorised with numpy (Hamming distances as one matrix product of unpacked bits), so a 10-ary,
6-level vocabulary from a few hundred frames builds in about a minute.

Text format (``TemplatedVocabulary::loadFromTextFile``): a header line ``k L scoring weighting``
(``0 0`` = L1 norm, TF-IDF), then one line per node except the root, parents before children:
``parent_id is_leaf b0 ... b31 weight``. There must be no trailing newline: DBoW2 reads lines until EOF
and turns a final empty line into a node with an undefined parent.

Depth matters: ORB-SLAM3 groups features for matching at the node 4 levels above the words, so ``L``
must be at least 6 for that grouping to separate anything.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Iterable
from typing import Sequence as Seq

import cv2
import numpy as np

from runners.errors import ProjectError

DESCRIPTOR_BYTES = 32
SCORING_L1 = 0
WEIGHTING_TF_IDF = 0
MAX_KMEANS_ITERATIONS = 12
BUILDER_VERSION = "1"


class VocabularyError(ProjectError, ValueError):
    """A vocabulary file that ORB-SLAM3's DBoW2 reader would reject or misread."""


@dataclass(frozen=True)
class VocabularyParams:
    """Shape of the tree and how training descriptors are drawn."""

    k: int = 10
    levels: int = 6
    features_per_frame: int = 1000
    # A uniform subsample above this. 60k rather than the 250k the shared heads give: the tree has 74 k instead of
    # 272 k nodes, so every ORB-SLAM3 run loads it in about 0.5 s instead of 1.8 s and it builds in about 9 s instead
    # of 25-35 s, with the heads' accuracy no worse over 3 repeats (benchmarks/bench_orbslam3_overhead.py --vocabulary,
    # its table in docs/trackers.md).
    max_descriptors: int = 60_000
    seed: int = 0

    def as_dict(self) -> dict:
        return {"k": self.k, "levels": self.levels, "features_per_frame": self.features_per_frame,
                "max_descriptors": self.max_descriptors, "seed": self.seed}


@dataclass
class VocabularyTree:
    """Nodes in breadth-first order; node 0 is the root (never written)."""

    k: int
    levels: int
    parents: list[int] = field(default_factory=lambda: [-1])
    descriptors: list[np.ndarray] = field(default_factory=lambda: [np.zeros(DESCRIPTOR_BYTES, np.uint8)])
    is_leaf: list[bool] = field(default_factory=lambda: [False])
    weights: list[float] = field(default_factory=lambda: [0.0])

    @property
    def n_nodes(self) -> int:
        return len(self.parents)

    @property
    def n_words(self) -> int:
        return int(sum(self.is_leaf))


def orb_descriptors(images: Iterable[np.ndarray], features_per_frame: int = 1000) -> list[np.ndarray]:
    """ORB descriptors (uint8, n x 32) of each grey image, with ORB-SLAM's pyramid (1.2, 8 levels)."""
    orb = cv2.ORB_create(nfeatures=features_per_frame, scaleFactor=1.2, nlevels=8, edgeThreshold=19,
                         fastThreshold=20)
    out = []
    for image in images:
        _, desc = orb.detectAndCompute(image, None)
        out.append(np.zeros((0, DESCRIPTOR_BYTES), np.uint8) if desc is None else desc)
    return out


def _bits(desc: np.ndarray) -> np.ndarray:
    return np.unpackbits(desc, axis=1).astype(np.float32)


def _hamming(bits: np.ndarray, centre_bits: np.ndarray) -> np.ndarray:
    """Hamming distances (n x m) of bit rows: |a| + |b| - 2 a.b."""
    return bits.sum(1, keepdims=True) + centre_bits.sum(1)[None, :] - 2.0 * bits @ centre_bits.T


def _kmeans_pp(bits: np.ndarray, k: int, rng: np.random.Generator) -> np.ndarray:
    """k-means++ seeding (as DBoW2): each next centre drawn with probability ~ squared distance."""
    chosen = [int(rng.integers(len(bits)))]
    nearest = _hamming(bits, bits[chosen]).ravel()
    for _ in range(1, k):
        weights = nearest ** 2
        total = weights.sum()
        index = int(rng.integers(len(bits))) if total <= 0 else int(rng.choice(len(bits), p=weights / total))
        chosen.append(index)
        nearest = np.minimum(nearest, _hamming(bits, bits[[index]]).ravel())
    return bits[chosen].copy()


def k_majority(bits: np.ndarray, k: int, rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray]:
    """Cluster bit rows into (at most) k groups: (centre bits k' x 256, label of each row)."""
    centres = _kmeans_pp(bits, k, rng)
    labels = np.full(len(bits), -1)
    for _ in range(MAX_KMEANS_ITERATIONS):
        new = np.argmin(_hamming(bits, centres), axis=1)
        if np.array_equal(new, labels):
            break
        labels = new
        for c in range(len(centres)):
            members = bits[labels == c]
            if len(members):
                centres[c] = (members.mean(0) >= 0.5).astype(np.float32)
    used = np.unique(labels)
    remap = np.full(len(centres), -1)
    remap[used] = np.arange(len(used))
    return centres[used], remap[labels]


def build_tree(descriptors: np.ndarray, k: int, levels: int, seed: int = 0) -> tuple[VocabularyTree, np.ndarray]:
    """The hierarchical tree and, for each training descriptor, the node id of its word (leaf)."""
    rng = np.random.default_rng(seed)
    bits = _bits(descriptors)
    tree = VocabularyTree(k, levels)
    word_of = np.zeros(len(descriptors), dtype=np.int64)
    frontier = [(0, np.arange(len(descriptors)))]   # (node id, member rows), breadth-first
    for level in range(1, levels + 1):
        next_frontier = []
        for node, rows in frontier:
            if len(rows) <= k:   # as DBoW2: each descriptor its own child
                centres, labels = bits[rows], np.arange(len(rows))
            else:
                centres, labels = k_majority(bits[rows], k, rng)
            for c in range(len(centres)):
                child = tree.n_nodes
                members = rows[labels == c]
                tree.parents.append(node)
                tree.descriptors.append(np.packbits(centres[c].astype(np.uint8)))
                leaf = level == levels or len(members) <= 1
                tree.is_leaf.append(leaf)
                tree.weights.append(0.0)
                if leaf:
                    word_of[members] = child
                else:
                    next_frontier.append((child, members))
        frontier = next_frontier
    return tree, word_of


def set_idf_weights(tree: VocabularyTree, word_of: np.ndarray, image_of: np.ndarray) -> None:
    """TF-IDF: each word's weight is log(N images / images holding it), as DBoW2's ``setNodeWeights``."""
    n_images = int(image_of.max()) + 1 if len(image_of) else 1
    pairs = np.unique(np.stack([word_of, image_of], axis=1), axis=0)
    words, counts = np.unique(pairs[:, 0], return_counts=True)
    for word, count in zip(words.tolist(), counts.tolist()):
        tree.weights[word] = math.log(n_images / count)


def vocabulary_text(tree: VocabularyTree) -> str:
    """The DBoW2 text file: header ``k L 0 0``, one line per node, no trailing newline."""
    lines = [f"{tree.k} {tree.levels} {SCORING_L1} {WEIGHTING_TF_IDF}"]
    for node in range(1, tree.n_nodes):
        desc = " ".join(str(int(b)) for b in tree.descriptors[node])
        lines.append(f"{tree.parents[node]} {int(tree.is_leaf[node])} {desc} {tree.weights[node]:.6g}")
    return "\n".join(lines)


def build_vocabulary(images: Iterable[np.ndarray], params: VocabularyParams = VocabularyParams()) -> tuple[str, dict]:
    """Vocabulary text and build statistics from grey training images."""
    per_image = orb_descriptors(images, params.features_per_frame)
    image_of = np.concatenate([np.full(len(d), i) for i, d in enumerate(per_image)]) if per_image else np.zeros(0)
    descriptors = np.concatenate(per_image) if per_image else np.zeros((0, DESCRIPTOR_BYTES), np.uint8)
    if len(descriptors) < params.k:
        raise VocabularyError(f"only {len(descriptors)} ORB descriptors in {len(per_image)} training frames: "
                              f"at least k={params.k} are needed")
    if len(descriptors) > params.max_descriptors:
        keep = np.sort(np.random.default_rng(params.seed).choice(len(descriptors), params.max_descriptors,
                                                                 replace=False))
        descriptors, image_of = descriptors[keep], image_of[keep]
    tree, word_of = build_tree(descriptors, params.k, params.levels, params.seed)
    set_idf_weights(tree, word_of, image_of)
    stats = {"n_frames": len(per_image), "n_descriptors": int(len(descriptors)), "n_nodes": tree.n_nodes,
             "n_words": tree.n_words}
    return vocabulary_text(tree), stats


@dataclass(frozen=True)
class VocabularyHeader:
    k: int
    levels: int
    scoring: int
    weighting: int


def check_vocabulary_file(path: str | Path, sample_lines: int = 200) -> VocabularyHeader:
    """Check what DBoW2's reader needs (header ranges, node lines of 35 fields, parents before children,
    no trailing newline) on the header, the first ``sample_lines`` and the last line, without reading the
    whole (up to 140 MB) file into Python objects; ``VocabularyError`` names the problem."""
    path = Path(path)
    try:
        with open(path, "rb") as handle:
            head = [handle.readline() for _ in range(sample_lines + 1)]
            handle.seek(0, 2)
            size = handle.tell()
            handle.seek(max(0, size - 4096))
            tail = handle.read()
    except OSError as error:
        raise VocabularyError(f"{path}: cannot read the ORB vocabulary ({error})") from error
    if size == 0:
        raise VocabularyError(f"{path}: the ORB vocabulary file is empty")
    if tail.endswith(b"\n"):
        raise VocabularyError(f"{path}: ends with a newline; DBoW2 would read an empty last node")
    try:
        fields = head[0].decode("ascii").split()
        header = VocabularyHeader(*(int(v) for v in fields[:4]))
    except (UnicodeDecodeError, ValueError, TypeError) as error:
        raise VocabularyError(f"{path}: first line is not a DBoW2 header 'k L scoring weighting'") from error
    if not (0 <= header.k <= 20 and 1 <= header.levels <= 10 and 0 <= header.scoring <= 5
            and 0 <= header.weighting <= 3):
        raise VocabularyError(f"{path}: header {fields[:4]} is outside DBoW2's accepted ranges")
    lines = [line for line in head[1:] if line.strip()] + [tail.rsplit(b"\n", 1)[-1]]
    for number, line in enumerate(lines, start=2):
        parts = line.split()
        if len(parts) != DESCRIPTOR_BYTES + 3:
            raise VocabularyError(f"{path}: node line {number} has {len(parts)} fields, expected "
                                  f"{DESCRIPTOR_BYTES + 3} (parent, leaf flag, 32 bytes, weight)")
        try:
            values = [int(p) for p in parts[:-1]]
            float(parts[-1])
        except ValueError as error:
            raise VocabularyError(f"{path}: node line {number} is not numeric") from error
        if number - 1 <= sample_lines and not 0 <= values[0] < number - 1:
            raise VocabularyError(f"{path}: node {number - 1} names parent {values[0]} that does not precede it")
        if any(not 0 <= b <= 255 for b in values[2:]):
            raise VocabularyError(f"{path}: node line {number} has a descriptor byte outside 0..255")
    return header


def read_vocabulary_text(text: str) -> VocabularyTree:
    """Parse the text format back (for tests and inspection), exactly as DBoW2's reader would."""
    rows = text.split("\n")
    k, levels = (int(v) for v in rows[0].split()[:2])
    tree = VocabularyTree(k, levels)
    for row in rows[1:]:
        parts = row.split()
        tree.parents.append(int(parts[0]))
        tree.is_leaf.append(parts[1] == "1")
        tree.descriptors.append(np.array([int(b) for b in parts[2:2 + DESCRIPTOR_BYTES]], np.uint8))
        tree.weights.append(float(parts[-1]))
    return tree


def frames_of(sequences: Seq, max_frames_each: int | None = None, stride: int = 1):
    """(sequence root, frame index, grey image) of the training frames, in order."""
    for sequence in sequences:
        n = len(sequence) if max_frames_each is None else min(len(sequence), max_frames_each * stride)
        for index in range(0, n, stride):
            yield sequence.root, index, sequence.read_frame(index, "gray")
