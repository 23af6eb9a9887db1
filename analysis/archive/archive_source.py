"""Obtain the authors' run archive: a local tarball or tree, else a download; verified file by file.

The archive is the public repository ``abhaythomas/master_thesis_vslamlab_robustness`` at a pinned commit.
Which files belong to it, with their sizes and sha256, is recorded in ``data/manifests/archive_files.tsv``
(written by ``python -m analysis.archive.archive_source --write-manifest TARBALL``). ``open_archive()`` returns the
extracted top folder after every listed file has been checked against that manifest.
"""
from __future__ import annotations

import argparse
import io
import json
import os
import shutil
import tarfile
import tempfile
import time
import uuid
from enum import Enum
from pathlib import Path, PurePosixPath

import pandas as pd

from runners import config, fetch, inputs
from runners.atomic_io import atomic_write_bytes, atomic_write_json, sha256_bytes, sha256_file
from runners.errors import ProjectError
from runners.progress import tqdm
from runners.run_record import is_stale_temp_name, temp_prefix

MANIFEST_PATH = config.MANIFEST_DIR / "archive_files.tsv"
STAMP_NAME = ".fod_verified.json"
RAW_URL = "https://raw.githubusercontent.com/{repo}/{commit}/{path}"


class ArchiveError(ProjectError, RuntimeError):
    """The archive is missing, incomplete or corrupt; the message says what and how to provide it."""


class FileRole(str, Enum):
    """What an archive file is for, from its name and place."""

    TRAJECTORY = "trajectory"
    INPUT_FRAME_LIST = "input_frame_list"
    RUN_STDOUT = "run_stdout"
    RUN_TIME = "run_time"
    EXP_LOG = "exp_log"
    GROUND_TRUTH = "ground_truth"
    GROUND_TRUTH_CONTAINER = "ground_truth_container"
    CONSOLIDATION_MANIFEST = "consolidation_manifest"
    REFERENCE_METRICS = "reference_metrics"


_ROLE_BY_NAME = {
    "00000_KeyFrameTrajectory.txt": FileRole.TRAJECTORY,
    "rgb_exp.txt": FileRole.INPUT_FRAME_LIST,
    "system_output_00000.txt": FileRole.RUN_STDOUT,
    "log_run_sequence_time.csv": FileRole.RUN_TIME,
    "vslamlab_exp_log.csv": FileRole.EXP_LOG,
    "00000_gt.tum": FileRole.GROUND_TRUTH,
    "ape_results.zip": FileRole.GROUND_TRUTH_CONTAINER,
}


def file_role(path: str) -> FileRole:
    """Classify an archive-relative path into a ``FileRole``."""
    p = PurePosixPath(path)
    if p.name == "manifest.txt" and p.parts[0] == "Results_Consolidated":
        return FileRole.CONSOLIDATION_MANIFEST
    role = _ROLE_BY_NAME.get(p.name)
    # A stray rgb_exp.txt outside a run folder (no trajectory beside it) is still a frame list.
    return role if role is not None else FileRole.REFERENCE_METRICS


def archive_files(manifest: str | Path | None = None) -> pd.DataFrame:
    """The archive's file list: ``path``, ``bytes``, ``sha256`` and ``role`` (one row per file)."""
    path = Path(manifest) if manifest else MANIFEST_PATH
    if not path.is_file():
        raise ArchiveError(f"archive manifest {path} is missing; regenerate it with "
                           "`python -m analysis.archive.archive_source --write-manifest TARBALL`")
    table = pd.read_csv(path, sep="\t", dtype={"path": str, "bytes": "int64", "sha256": str})
    missing = {"path", "bytes", "sha256"} - set(table.columns)
    if missing:
        raise ArchiveError(f"archive manifest {path} lacks columns {sorted(missing)}")
    table["role"] = [file_role(p).value for p in table["path"]]
    return table


def manifest_from_tarball(tarball: str | Path) -> pd.DataFrame:
    """List every regular file of an archive tarball (path relative to its top folder, bytes, sha256)."""
    rows = []
    with tarfile.open(tarball, "r:*") as tar:
        for member in tar:
            if not member.isfile():
                continue
            rel = PurePosixPath(member.name)
            if len(rel.parts) < 2:
                continue
            data = tar.extractfile(member).read()
            rows.append({"path": str(PurePosixPath(*rel.parts[1:])), "bytes": len(data),
                         "sha256": sha256_bytes(data)})
    return pd.DataFrame(rows).sort_values("path").reset_index(drop=True)


def write_manifest(tarball: str | Path, out: str | Path = MANIFEST_PATH) -> Path:
    """Write ``archive_files.tsv`` from a tarball (run once by maintainers when the pin changes)."""
    table = manifest_from_tarball(tarball)
    buffer = io.StringIO()
    table.to_csv(buffer, sep="\t", index=False)
    return atomic_write_bytes(out, buffer.getvalue().encode())


def _manifest_digest(files: pd.DataFrame) -> str:
    return sha256_bytes("\n".join(f"{p}\t{b}\t{s}" for p, b, s in
                                  zip(files["path"], files["bytes"], files["sha256"])).encode())


def verify_tree(root: str | Path, files: pd.DataFrame | None = None, *, progress: bool = True,
                use_stamp: bool = True) -> Path:
    """Check every manifest file under ``root`` (size and sha256); raise ``ArchiveError`` listing problems.

    A successful full check leaves a stamp (manifest digest + sizes and mtimes); later calls with an
    unchanged tree trust the stamp instead of re-hashing. ``use_stamp=False`` always re-hashes.
    """
    root = Path(root)
    files = archive_files() if files is None else files
    digest = _manifest_digest(files)
    stamp_path = root / STAMP_NAME
    observed = {}
    problems: list[str] = []
    for rel, size in zip(files["path"], files["bytes"]):
        target = root / rel
        if not target.is_file():
            problems.append(f"missing: {rel}")
            continue
        stat = target.stat()
        if stat.st_size != size:
            problems.append(f"size {stat.st_size} != {size} bytes: {rel}")
        observed[rel] = [stat.st_size, stat.st_mtime_ns]
    if problems:
        raise ArchiveError(_problem_message(root, problems))
    if use_stamp and stamp_path.is_file():
        try:
            stamp = json.loads(stamp_path.read_text())
        except (OSError, json.JSONDecodeError):
            stamp = {}
        if stamp.get("manifest_digest") == digest and stamp.get("files") == observed:
            return root
    rows = list(zip(files["path"], files["sha256"]))
    for rel, expected in tqdm(rows, desc="verifying archive (sha256)", unit="file", disable=not progress):
        actual = sha256_file(root / rel)
        if actual != expected:
            problems.append(f"sha256 {actual[:12]}… != {expected[:12]}…: {rel}")
    if problems:
        raise ArchiveError(_problem_message(root, problems))
    try:
        atomic_write_json(stamp_path, {"manifest_digest": digest, "files": observed})
    except OSError:
        pass  # a read-only tree is still verified; it is simply re-hashed next time
    return root


def _problem_message(root: Path, problems: list[str]) -> str:
    shown = "\n  ".join(problems[:20])
    more = f"\n  … and {len(problems) - 20} more" if len(problems) > 20 else ""
    return (f"archive at {root} does not match data/manifests/archive_files.tsv "
            f"({len(problems)} problem(s)):\n  {shown}{more}\n"
            f"Provide an intact copy: set {config.ENV_VARS['archive']}=/path/to/"
            f"{config.ARCHIVE_NAME}.tar.xz (or its extracted folder), or delete the folder to re-download.")


_LEGACY_EXTRACT_PREFIX = ".extract-"  # temp folders of the extraction before issue 14 (no owner pid in the name)
_LEGACY_MAX_AGE_S = 3600.0


def remove_stale_extractions(folder: Path) -> list[Path]:
    """Delete temp folders of extractions killed mid-way (owner process gone; old-style ones after an hour)."""
    removed = []
    if not folder.is_dir():
        return removed
    for path in folder.iterdir():
        legacy = path.name.startswith(_LEGACY_EXTRACT_PREFIX) and time.time() - path.stat().st_mtime > _LEGACY_MAX_AGE_S
        if path.is_dir() and (is_stale_temp_name(path.name) or legacy):
            shutil.rmtree(path, ignore_errors=True)
            removed.append(path)
    return removed


def _discard(tree: Path) -> None:
    """Move a cache tree that fails verification out of the way atomically, then delete it."""
    aside = tree.parent / f"{temp_prefix('discarded')}{uuid.uuid4().hex[:8]}"
    os.rename(tree, aside)
    shutil.rmtree(aside, ignore_errors=True)


def _extract_tarball(tarball: Path, cache: Path, files: pd.DataFrame, progress: bool) -> Path:
    """Extract into a temp folder, verify every file against the manifest, and only then rename it into the
    cache: a corrupt or foreign tarball never becomes the cache, and a cache that no longer verifies (an
    earlier failed extraction, an edit) is rebuilt from the tarball instead of refusing it for ever."""
    dest = cache / "archive" / config.ARCHIVE_NAME
    dest.parent.mkdir(parents=True, exist_ok=True)
    remove_stale_extractions(dest.parent)
    if dest.is_dir():
        try:
            return verify_tree(dest, files, progress=progress, use_stamp=False)
        except ArchiveError:
            _discard(dest)
    tmp = Path(tempfile.mkdtemp(prefix=temp_prefix("extract"), dir=dest.parent))
    try:
        with tarfile.open(tarball, "r:*") as tar:
            members = [m for m in tar.getmembers() if m.isfile() or m.isdir()]
            for member in tqdm(members, desc=f"extracting {tarball.name}", unit="file", disable=not progress):
                tar.extract(member, tmp, filter="data")
        tops = [p for p in tmp.iterdir() if p.is_dir()]
        if len(tops) != 1:
            raise ArchiveError(f"{tarball}: expected one top folder, found {[p.name for p in tops]}")
        try:
            verify_tree(tops[0], files, progress=progress, use_stamp=False)
        except ArchiveError as exc:
            raise ArchiveError(f"{tarball}: the extracted files do not match the manifest, nothing was "
                               f"cached.\n{exc}") from exc
        try:
            os.rename(tops[0], dest)
        except OSError:
            if not dest.is_dir():  # else another process cached a verified copy first: use it
                raise
    except (tarfile.TarError, EOFError, OSError) as exc:
        raise ArchiveError(f"{tarball}: cannot extract ({exc}); the file may be truncated or corrupt") from exc
    finally:
        shutil.rmtree(tmp, ignore_errors=True)
    return dest


def _tree_root(path: Path) -> Path:
    """Accept either the archive's top folder or a folder that contains it."""
    nested = path / config.ARCHIVE_NAME
    return nested if nested.is_dir() else path


def download_archive(cache: Path | None = None, files: pd.DataFrame | None = None, *,
                     progress: bool = True, timeout: float = 60.0) -> Path:
    """Download every manifest file from the public repository at the pinned commit, verifying each.

    The download itself is ``runners.fetch.fetch_raw_files`` (the catalogue's raw-file fetcher, also used by the
    report build): files already present with the right sha256 are kept, so an interrupted download resumes, and
    a file whose bytes differ is kept aside under ``<cache>/rejected/archive/`` and never used.
    """
    files = archive_files() if files is None else files
    cache = cache or config.cache_dir()
    dest = cache / "archive" / config.ARCHIVE_NAME
    entries = tuple(inputs.FileEntry(rel, int(size), sha, rel)
                    for rel, size, sha in zip(files["path"], files["bytes"], files["sha256"]))
    url_of = lambda entry: inputs.mirrored(RAW_URL.format(repo=config.ARCHIVE_REPO,  # noqa: E731
                                                          commit=config.ARCHIVE_COMMIT, path=entry.path))
    result = fetch.fetch_raw_files("archive", entries, dest, cache, timeout=timeout, progress=progress, url_of=url_of)
    failures = [f"{m.message()} (kept aside as {aside})" for m, aside in result.refused] + result.failed
    if failures:
        raise ArchiveError(f"download of the archive into {dest} is incomplete ({len(failures)} file(s)), "
                           f"e.g. {failures[0]}. Re-run to resume, or set {config.ENV_VARS['archive']} "
                           "to a local tarball or extracted tree.")
    return verify_tree(dest, files, progress=progress)


def open_archive(source: str | Path | None = None, *, cache: str | Path | None = None,
                 download: bool = True, progress: bool = True) -> Path:
    """Return the verified top folder of the archive.

    ``source``: tarball or extracted tree; default from ``runners.config.resolve_inputs()`` (``$FOD_ARCHIVE``,
    then ``../shared/archive``). A tarball is extracted once into the cache. With no local source and
    ``download=True`` the files are fetched from the public repository at the pinned commit.

    Every open re-hashes every manifest file (sha256; about 0.6 s for the 218 MB tree with a warm page
    cache), so an edit that keeps a file's size and mtime is caught here, not only by the run table's
    per-file hashes; the size+mtime stamp is never trusted on this path.
    """
    locations = config.resolve_inputs(archive=str(source) if source else None,
                                      cache=str(cache) if cache else None)
    files = archive_files()
    download = download and not config.offline()  # $FOD_OFFLINE=1: never touch the network
    path = locations.archive
    if path is not None and not path.exists():
        raise ArchiveError(f"archive source {path} does not exist; set {config.ENV_VARS['archive']} to the "
                           f"{config.ARCHIVE_NAME}.tar.xz tarball or its extracted folder")
    if path is None:
        cached = locations.cache / "archive" / config.ARCHIVE_NAME
        if cached.is_dir():
            try:
                return verify_tree(cached, files, progress=progress, use_stamp=False)
            except ArchiveError:
                if not download:
                    raise
        if not download:
            raise ArchiveError(f"no archive found: set {config.ENV_VARS['archive']} to the "
                               f"{config.ARCHIVE_NAME}.tar.xz tarball or its extracted folder, "
                               f"or allow the download from the public repository (unset {config.ENV_VARS['offline']})")
        return download_archive(locations.cache, files, progress=progress)
    if path.is_dir():
        return verify_tree(_tree_root(path), files, progress=progress, use_stamp=False)
    if path.name == f"{config.ARCHIVE_NAME}.tar.xz" and sha256_file(path) != config.ARCHIVE_TARBALL_SHA256:
        raise ArchiveError(f"{path}: sha256 differs from the pinned {config.ARCHIVE_TARBALL_SHA256[:16]}…; "
                           "the tarball is corrupt or a different release")
    return _extract_tarball(path, locations.cache, files, progress)  # verified there, before and after caching


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--write-manifest", metavar="TARBALL", help="regenerate data/manifests/archive_files.tsv")
    parser.add_argument("--source", help="tarball or extracted tree (default: configured location)")
    parser.add_argument("--no-download", action="store_true")
    args = parser.parse_args(argv)
    if args.write_manifest:
        print(write_manifest(args.write_manifest))
        return 0
    print(open_archive(args.source, download=not args.no_download))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
