"""Which ORB vocabulary ORB-SLAM3 uses: the official ``ORBvoc.txt`` when a user has it, else one built here.

Order: an explicit path, then ``$FOD_ORB_VOCABULARY`` (``runners.config``), then pyorbslam3's own cached
copy (``pyorbslam3.vocabulary_path(download=False)``; with ``download=True`` it fetches and checksums the
official file, which needs the internet), else a vocabulary built by ``runners.trackers.orb_vocabulary``
from a named training set and cached, content-addressed, under ``<cache>/orb_vocabulary/<key>/``.

Every choice is a ``ResolvedVocabulary`` (kind official|built, name, sha256, the training frames of a
built one) that the tracker writes into ``tracker_info.json`` and hence every run record.
"""
from __future__ import annotations

import fcntl
import hashlib
import json
import time
from dataclasses import asdict, dataclass, field
from enum import Enum
from functools import lru_cache
from pathlib import Path
from typing import Any, Callable

import numpy as np

from runners import config
from runners.atomic_io import atomic_write_json, atomic_write_text, sha256_file
from runners.errors import ProjectError
from runners.trackers.orb_vocabulary import (
    BUILDER_VERSION,
    VocabularyError,
    VocabularyParams,
    build_vocabulary,
    check_vocabulary_file,
)

BUILT_FILE = "ORBvoc_built.txt"
BUILD_INFO = "build.json"
SHARED_TUM = "tum_fr1_xyz_head90"
SHARED_KITTI = "kitti_07_head160"


class VocabularyKind(str, Enum):
    OFFICIAL = "official"     # a user-supplied ORBvoc.txt (DBoW2, trained by ORB-SLAM's authors)
    BUILT = "built"           # built here from the frames named in ``training``


class VocabularySetupError(ProjectError, RuntimeError):
    """No usable vocabulary: the message says what to set or install."""


@dataclass(frozen=True)
class ResolvedVocabulary:
    path: Path
    kind: VocabularyKind
    name: str
    sha256: str
    source: str                                   # how it was found: argument | env | pyorbslam3 | built
    training: dict[str, Any] = field(default_factory=dict)

    def as_dict(self) -> dict[str, Any]:
        out = asdict(self)
        out["path"], out["kind"] = str(self.path), self.kind.value
        return out


# ------------------------------------------------------------------------------------------ training sets
def _shared_sequences(*names: str) -> list:
    from runners.sequence_io import load_sequence

    root = config.resolve_inputs().sequences
    if root is None or not all((root / name).is_dir() for name in names):
        raise VocabularySetupError(f"training set needs the shared sequences {list(names)} "
                                   f"(set ${config.ENV_VARS['sequences']} or place ../shared)")
    return [load_sequence(root / name) for name in names]


def _sequence_frames(sequences: list) -> tuple[list[np.ndarray], list[dict]]:
    images, described = [], []
    for sequence in sequences:
        digest = hashlib.sha256()
        for index in range(len(sequence)):
            images.append(sequence.read_frame(index, "gray"))
            digest.update(Path(sequence.frame_paths[index]).read_bytes())
        described.append({"sequence": sequence.name, "root": str(sequence.root), "frames": len(sequence),
                          "frames_sha256": digest.hexdigest()})
    return images, described


def _procedural_frames(n_scenes: int = 3, n_frames: int = 60) -> tuple[list[np.ndarray], list[dict]]:
    """Frames of procedurally rendered courtyards (``runners.synthetic_scene``), seeds 101.. (not the
    live study's seed 0, so a vocabulary trained here never saw the frames it is evaluated on)."""
    import cv2

    from runners.synthetic_scene import SceneConfig, build_scene, camera_poses, render_frame

    images, described = [], []
    for seed in range(101, 101 + n_scenes):
        scene_config = SceneConfig(width=320, height=240, n_frames=n_frames, seed=seed)
        scene = build_scene(scene_config)
        for pose in camera_poses(scene_config):
            rgb, _ = render_frame(scene, pose, scene_config)
            images.append(cv2.cvtColor(rgb, cv2.COLOR_RGB2GRAY))
        described.append({"sequence": f"procedural seed {seed}", "frames": n_frames,
                          "config": asdict(scene_config)})
    return images, described


TRAINING_SETS: dict[str, Callable[[], tuple[list[np.ndarray], list[dict]]]] = {
    "shared": lambda: _sequence_frames(_shared_sequences(SHARED_TUM, SHARED_KITTI)),
    "tum": lambda: _sequence_frames(_shared_sequences(SHARED_TUM)),
    "kitti": lambda: _sequence_frames(_shared_sequences(SHARED_KITTI)),
    "procedural": _procedural_frames,
}


def default_training() -> str:
    """Both shared heads when present (the measured default), else procedural scenes."""
    try:
        _shared_sequences(SHARED_TUM, SHARED_KITTI)
    except VocabularySetupError:
        return "procedural"
    return "shared"


# ------------------------------------------------------------------------------------------------- build
def built_vocabulary(training: str | None = None, params: VocabularyParams = VocabularyParams(),
                     cache_root: str | Path | None = None) -> ResolvedVocabulary:
    """The vocabulary built from ``training`` (built once, then read from the content-addressed cache;
    within one process the frames are read and hashed once)."""
    resolved = _built_vocabulary(training or default_training(), params, str(cache_root or config.cache_dir()))
    if not resolved.path.is_file():          # the cache was cleared under a running process
        _built_vocabulary.cache_clear()
        resolved = _built_vocabulary(training or default_training(), params, str(cache_root or config.cache_dir()))
    return resolved


@lru_cache(maxsize=8)
def _built_vocabulary(training: str, params: VocabularyParams, cache_root: str) -> ResolvedVocabulary:
    if training not in TRAINING_SETS:
        raise VocabularySetupError(f"unknown vocabulary training set {training!r}; known: {sorted(TRAINING_SETS)}")
    images, described = TRAINING_SETS[training]()
    key_source = json.dumps({"builder": BUILDER_VERSION, "params": params.as_dict(), "training": training,
                             "frames": [{k: v for k, v in d.items() if k != "root"} for d in described]},
                            sort_keys=True)
    key = hashlib.sha256(key_source.encode()).hexdigest()[:20]
    folder = Path(cache_root) / "orb_vocabulary" / key
    path, info_path = folder / BUILT_FILE, folder / BUILD_INFO
    folder.mkdir(parents=True, exist_ok=True)
    with open(folder / ".build.lock", "a+b") as lock:   # parallel sweep workers build it once, the others wait
        fcntl.flock(lock, fcntl.LOCK_EX)
        if not (path.is_file() and info_path.is_file()):
            started = time.perf_counter()
            text, stats = build_vocabulary(images, params)
            atomic_write_text(path, text)
            atomic_write_json(info_path, {"training_set": training, "training_frames": described,
                                          "params": params.as_dict(), "builder_version": BUILDER_VERSION,
                                          "build_seconds": time.perf_counter() - started, **stats})
    info = json.loads(info_path.read_text(encoding="utf-8"))
    check_vocabulary_file(path)
    return ResolvedVocabulary(path, VocabularyKind.BUILT, _built_name(info), sha256_file(path), "built", info)


@lru_cache(maxsize=8)
def _official(path: str, size: int, mtime: float) -> str:
    check_vocabulary_file(path)
    return sha256_file(path)


def _official_vocabulary(path: Path, source: str) -> ResolvedVocabulary:
    if not path.is_file():
        raise VocabularySetupError(f"ORB vocabulary not found at {path} ({source}); set "
                                   f"${config.ENV_VARS['orb_vocabulary']} to ORBvoc.txt or leave it unset to "
                                   f"build one")
    stat = path.stat()
    try:
        digest = _official(str(path), stat.st_size, stat.st_mtime)
    except VocabularyError as error:
        raise VocabularySetupError(f"corrupt ORB vocabulary ({source}): {error}") from error
    sidecar = path.parent / BUILD_INFO
    if path.name == BUILT_FILE and sidecar.is_file():   # a built vocabulary handed on by path stays 'built'
        info = json.loads(sidecar.read_text(encoding="utf-8"))
        return ResolvedVocabulary(path.resolve(), VocabularyKind.BUILT, _built_name(info), digest, source, info)
    return ResolvedVocabulary(path.resolve(), VocabularyKind.OFFICIAL, path.name, digest, source)


def _built_name(info: dict) -> str:
    params = info["params"]
    return f"built:{info['training_set']}:{params['k']}x{params['levels']}:{params['max_descriptors'] // 1000}k"


def resolve_vocabulary(path: str | Path | None = None, *, training: str | None = None, download: bool = False,
                       build: bool = True, cache_root: str | Path | None = None) -> ResolvedVocabulary:
    """The vocabulary to use, in the order of the module docstring; ``VocabularySetupError`` if none."""
    if path:
        return _official_vocabulary(Path(path).expanduser(), "path argument")
    env = config.orb_vocabulary_path()
    if env is not None:
        return _official_vocabulary(env, f"${config.ENV_VARS['orb_vocabulary']}")
    try:
        import pyorbslam3.vocab as pyvocab

        return _official_vocabulary(Path(pyvocab.vocabulary_path(download=download, quiet=True)), "pyorbslam3")
    except (ImportError, FileNotFoundError, OSError):
        pass
    if not build:
        raise VocabularySetupError(f"no ORB vocabulary: set ${config.ENV_VARS['orb_vocabulary']} to ORBvoc.txt "
                                   f"(github.com/UZ-SLAMLab/ORB_SLAM3, Vocabulary/ORBvoc.txt.tar.gz)")
    try:
        return built_vocabulary(training, cache_root=cache_root)
    except VocabularyError as error:
        raise VocabularySetupError(f"cannot build an ORB vocabulary: {error}") from error
