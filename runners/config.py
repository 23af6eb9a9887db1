"""The one place that says where inputs are looked for and where outputs land.

Every location can be overridden with an environment variable (listed in ``ENV_VARS``);
notebooks take the same values as papermill parameters and pass them to ``resolve_inputs``.
"""
from __future__ import annotations

import os
from dataclasses import asdict, dataclass
from pathlib import Path

PROJECT_ROOT = Path(__file__).resolve().parent.parent
DATA_DIR = PROJECT_ROOT / "data"
CACHE_DIR = DATA_DIR / "cache"
MANIFEST_DIR = DATA_DIR / "manifests"
FIGURES_DIR = PROJECT_ROOT / "figures"
EXECUTED_DIR = DATA_DIR / "executed"
SITE_DIR = PROJECT_ROOT / "_site"

ARCHIVE_NAME = "master_thesis_vslamlab_robustness-697c33d"
ARCHIVE_REPO = "abhaythomas/master_thesis_vslamlab_robustness"
ARCHIVE_COMMIT = "697c33dc619f4ce1a9fdb01a8cc6156b5332ceef"
ARCHIVE_TARBALL_SHA256 = "8be83da75c30adc3afcfa18d373121faf1e3cbcc74721475146cb3dc8634cbef"
KITTI_POSES_REPO = "Huangying-Zhan/kitti-odom-eval"
KITTI_POSES_COMMIT = "4b850b0815dcd28edef893ca3422125b04a02397"

ENV_VARS = {
    "shared": "FOD_SHARED",          # folder laid out like ../shared (archive/, sequences/, ...)
    "archive": "FOD_ARCHIVE",        # tarball or extracted tree of the authors' archive
    "kitti_poses": "FOD_KITTI_POSES",  # folder with KITTI odometry NN.txt pose files
    "sequences": "FOD_SEQUENCES",    # folder with VSLAM-LAB / KITTI / TUM sequences
    "cache": "FOD_CACHE",            # where extracted / downloaded inputs and caches live
    "orb_vocabulary": "FOD_ORB_VOCABULARY",  # a DBoW2 ORB vocabulary (the official ORBvoc.txt) for ORB-SLAM3
}


def _env_path(key: str) -> Path | None:
    value = os.environ.get(ENV_VARS[key], "").strip()
    return Path(value).expanduser().resolve() if value else None


def shared_dir() -> Path | None:
    """The ``shared`` folder (``$FOD_SHARED`` or ``../shared`` beside the project), if present."""
    explicit = _env_path("shared")
    if explicit is not None:
        return explicit if explicit.is_dir() else None
    beside = PROJECT_ROOT.parent / "shared"
    return beside if beside.is_dir() else None


def cache_dir() -> Path:
    """Root of caches and fetched inputs (``$FOD_CACHE`` or ``data/cache``)."""
    return _env_path("cache") or CACHE_DIR


def orb_vocabulary_path() -> Path | None:
    """The ORB vocabulary named by ``$FOD_ORB_VOCABULARY`` (e.g. the official ``ORBvoc.txt``), if set."""
    return _env_path("orb_vocabulary")


@dataclass(frozen=True)
class InputLocations:
    """Resolved input locations; ``None`` means 'not available locally' (fetch or skip)."""

    archive: Path | None
    kitti_poses: Path | None
    sequences: Path | None
    cache: Path

    def as_dict(self) -> dict[str, str | None]:
        return {k: (str(v) if v is not None else None) for k, v in asdict(self).items()}


def _first_existing(*candidates: Path | None) -> Path | None:
    for candidate in candidates:
        if candidate is not None and candidate.exists():
            return candidate
    return None


def resolve_inputs(archive: str | None = None, kitti_poses: str | None = None,
                   sequences: str | None = None, cache: str | None = None) -> InputLocations:
    """Resolve every input location: explicit argument, then environment variable, then ``shared``."""
    shared = shared_dir()

    def pick(arg: str | None, key: str, shared_sub: str | None) -> Path | None:
        if arg:
            return Path(arg).expanduser().resolve()
        env = _env_path(key)
        if env is not None:
            return env
        if shared is not None and shared_sub is not None:
            return _first_existing(shared / shared_sub)
        return None

    archive_path = pick(archive, "archive", f"archive/{ARCHIVE_NAME}.tar.xz")
    return InputLocations(
        archive=archive_path,
        kitti_poses=pick(kitti_poses, "kitti_poses", "kitti_odometry_poses"),
        sequences=pick(sequences, "sequences", "sequences"),
        cache=Path(cache).expanduser().resolve() if cache else cache_dir(),
    )


def sequence_folder(sequence: str | Path, sequences: str | Path | None = None) -> Path:
    """``sequence`` itself when it is a folder, else ``<sequences>/<sequence>`` (``sequences``, then
    $FOD_SEQUENCES, then ../shared/sequences); a clear error when neither exists."""
    direct = Path(sequence).expanduser()
    if direct.is_dir():
        return direct
    root = resolve_inputs(sequences=str(sequences) if sequences else None).sequences
    if root is None:
        raise FileNotFoundError(f"{sequence}: not a folder, and no sequences folder is configured "
                                f"(pass `sequences` or set $FOD_SEQUENCES)")
    path = root / str(sequence)
    if not path.is_dir():
        raise FileNotFoundError(f"{path}: sequence folder not found")
    return path
