"""The one place that says where inputs are looked for and where outputs land.

Every location can be overridden with an environment variable (listed in ``ENV_VARS``);
notebooks take the same values as papermill parameters and pass them to ``resolve_inputs``.
``resolve_input`` resolves one input of the catalogue (``runners.inputs``) in this order: argument, environment
variable, ``../shared``, cache (verified), fetch (``runners.fetch.fetch_input``, passed in by the caller).
"""
from __future__ import annotations

import os
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Callable

from runners import inputs
from runners.errors import ProjectError
from runners.inputs import (  # noqa: F401 - the pins are defined with the catalogue; re-exported for callers
    ARCHIVE_COMMIT,
    ARCHIVE_NAME,
    ARCHIVE_REPO,
    ARCHIVE_TARBALL_SHA256,
    KITTI_POSES_COMMIT,
    KITTI_POSES_REPO,
)

PROJECT_ROOT = Path(__file__).resolve().parent.parent
DATA_DIR = PROJECT_ROOT / "data"
CACHE_DIR = DATA_DIR / "cache"
MANIFEST_DIR = inputs.MANIFEST_DIR
FIGURES_DIR = PROJECT_ROOT / "figures"
EXECUTED_DIR = DATA_DIR / "executed"
SITE_DIR = PROJECT_ROOT / "_site"

ENV_VARS = {
    "shared": "FOD_SHARED",          # folder laid out like ../shared (archive/, sequences/, ...)
    "archive": "FOD_ARCHIVE",        # tarball or extracted tree of the authors' archive
    "kitti_poses": "FOD_KITTI_POSES",  # folder with KITTI odometry NN.txt pose files
    "sequences": "FOD_SEQUENCES",    # folder with VSLAM-LAB / KITTI / TUM sequences
    "cache": "FOD_CACHE",            # where extracted / downloaded inputs and caches live
    "orb_vocabulary": "FOD_ORB_VOCABULARY",  # a DBoW2 ORB vocabulary (the official ORBvoc.txt) for ORB-SLAM3
    "corruption_samples": "FOD_CORRUPTION_SAMPLES",  # the paper's corruption_samples folder
    "offline": "FOD_OFFLINE",        # 1: never touch the network (local copies and the cache only)
    "mirror": inputs.MIRROR_ENV,     # base URL replacing every catalogue host (<mirror>/<host>/<path>)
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
    cache_root = Path(cache).expanduser().resolve() if cache else cache_dir()
    poses = pick(kitti_poses, "kitti_poses", "kitti_odometry_poses")
    if poses is None and not kitti_poses and _env_path("kitti_poses") is None:
        poses = _verified_cache("kitti_poses", cache_root)  # fetched earlier by runners.fetch (the report build)
    seqs = pick(sequences, "sequences", "sequences")
    if seqs is None and not sequences and _env_path("sequences") is None and (cache_root / "sequences").is_dir():
        seqs = cache_root / "sequences"
    return InputLocations(archive=archive_path, kitti_poses=poses, sequences=seqs, cache=cache_root)


def _verified_cache(name: str, cache: Path) -> Path | None:
    """The cached copy of catalogue input ``name`` when every one of its files verifies, else None."""
    folder = cache / inputs.CATALOGUE[name].cache_path
    return folder if folder.is_dir() and not inputs.verify_folder(name, folder) else None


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


def offline() -> bool:
    """Whether ``$FOD_OFFLINE`` forbids every download (``1``, ``true``, ``yes``)."""
    return os.environ.get(ENV_VARS["offline"], "").strip().lower() in {"1", "true", "yes"}


@dataclass(frozen=True)
class ResolvedInput:
    """Where an input was found (``origin``: argument, environment, shared, cache, fetched) or, with ``path``
    None, why it is not available (``reason``)."""

    name: str
    path: Path | None
    origin: str
    reason: str = ""


def _local_candidates(spec: inputs.InputSpec, argument: str | None) -> list[tuple[str, Path, bool]]:
    """(origin, path, explicit) in resolution order; an explicit copy that is not there is not looked past
    (except inside a sequences folder, which is a collection: another may hold the sequence)."""
    found = []
    given = [("argument", Path(argument).expanduser().resolve() if argument else None),
             ("environment", _env_path(spec.env))]
    for origin, path in given:
        if path is not None:
            found.append((origin, path / spec.name if spec.under_sequences else path, not spec.under_sequences))
    shared = shared_dir()
    if shared is not None:
        found.append(("shared", shared / spec.shared_path, False))
    return found


def resolve_input(name: str, argument: str | None = None, *, cache: Path | None = None,
                  fetcher: Callable[..., Path] | None = None) -> ResolvedInput:
    """Resolve input ``name``: argument, environment variable, ``../shared``, the cache (only when every file
    verifies), then ``fetcher(name, cache)`` (None: offline, nothing is downloaded)."""
    spec = inputs.CATALOGUE[name]
    for origin, path, explicit in _local_candidates(spec, argument):
        if path.exists():
            return ResolvedInput(name, path, origin)
        if explicit:
            return ResolvedInput(name, None, origin, f"{path} does not exist")
    cache = cache or cache_dir()
    cached = _verified_cache(name, cache) if spec.fetch is not inputs.Fetch.NONE else None
    if cached is not None:
        return ResolvedInput(name, cached, "cache")
    if spec.fetch is inputs.Fetch.NONE:
        return ResolvedInput(name, None, "unavailable", spec.provide)
    if fetcher is None:
        return ResolvedInput(name, None, "offline", f"not fetched: offline (--offline or {ENV_VARS['offline']}=1); "
                                                    f"{spec.size_text()} from {spec.sources[0].url}")
    try:
        return ResolvedInput(name, fetcher(name, cache), "fetched")
    except (ProjectError, OSError) as error:
        return ResolvedInput(name, None, "fetch failed", str(error))
