"""Download the catalogue's inputs from their public sources, verify every file, and only then cache them.

What comes from where is ``runners.inputs``; where a local copy is looked for first is ``runners.config``.
Here: an HTTP download that resumes (``Range``) from the ``.part`` a killed run left, a progress bar with an
estimate, and one function per source kind (raw files, zip members, the head of a ``.tgz``). Files are
extracted into a temporary folder and renamed into the cache only after every one of them matches the
catalogue; a file that does not is never used: it is kept aside under ``<cache>/rejected/<input>/`` with a
name that says why, and the error names the input, the file, the expected and the found sha256.

``python -m runners.fetch [NAME ...]`` fetches into ``$FOD_CACHE`` (``--list`` prints the catalogue).
"""
from __future__ import annotations

import argparse
import os
import shutil
import sys
import tarfile
import tempfile
import urllib.error
import urllib.request
import zipfile
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass, field
from pathlib import Path
from typing import Callable

from runners import config, inputs
from runners.atomic_io import atomic_write_bytes, atomic_write_json, sha256_bytes
from runners.errors import ProjectError
from runners.progress import tqdm
from runners.run_record import is_stale_temp_name, temp_prefix

TIMEOUT_ENV = "FOD_FETCH_TIMEOUT_S"  # seconds without a byte before a download counts as failed
DEFAULT_TIMEOUT_S = 60.0
CHUNK = 1 << 20
RAW_WORKERS = 8  # parallel GETs for the many small raw files


class FetchError(ProjectError, RuntimeError):
    """An input could not be downloaded (unreachable, refused, timed out); the message says which and why."""


class VerificationError(FetchError):
    """Downloaded files do not match the catalogue; none of them was used (they are kept aside)."""


def timeout_s() -> float:
    value = os.environ.get(TIMEOUT_ENV, "").strip()
    return float(value) if value else DEFAULT_TIMEOUT_S


def download(url: str, dest: Path, *, timeout: float, progress: bool = True, desc: str = "") -> Path:
    """GET ``url`` into ``dest``; a ``dest.part`` left by an interrupted run is continued with an HTTP Range request
    (a server that ignores it sends the whole file, which then replaces the part)."""
    dest.parent.mkdir(parents=True, exist_ok=True)
    part = dest.with_name(dest.name + ".part")
    offset = part.stat().st_size if part.is_file() else 0
    request = urllib.request.Request(url, headers={"Range": f"bytes={offset}-"} if offset else {})
    try:
        response = urllib.request.urlopen(request, timeout=timeout)
    except urllib.error.HTTPError as error:
        if error.code == 416 and offset:  # the part is already whole
            os.replace(part, dest)
            return dest
        raise FetchError(f"{url}: HTTP {error.code} {error.reason}") from error
    except (urllib.error.URLError, OSError) as error:
        raise FetchError(f"{url}: {getattr(error, 'reason', error)}") from error
    with response:
        resumed = offset and response.status == 206
        length = response.headers.get("Content-Length")
        total = (offset if resumed else 0) + int(length) if length else None
        try:
            with open(part, "ab" if resumed else "wb") as handle, \
                    tqdm(total=total, initial=offset if resumed else 0, unit="B", unit_scale=True,
                         desc=desc or dest.name, disable=not progress) as bar:
                while chunk := response.read(CHUNK):
                    handle.write(chunk)
                    bar.update(len(chunk))
        except OSError as error:  # timeouts, resets: the part stays for the next run to resume
            raise FetchError(f"{url}: interrupted after {part.stat().st_size} bytes ({error}); "
                             "run again to resume") from error
    if total is not None and part.stat().st_size != total:
        raise FetchError(f"{url}: {part.stat().st_size} of {total} bytes received; run again to resume")
    os.replace(part, dest)
    return dest


def _get_bytes(url: str, timeout: float) -> bytes:
    try:
        with urllib.request.urlopen(url, timeout=timeout) as response:
            return response.read()
    except urllib.error.HTTPError as error:
        raise FetchError(f"{url}: HTTP {error.code} {error.reason}") from error
    except (urllib.error.URLError, OSError) as error:
        raise FetchError(f"{url}: {getattr(error, 'reason', error)}") from error


def reject(cache: Path, mismatch: inputs.Mismatch, data: bytes | None = None, path: Path | None = None) -> Path:
    """Keep a file that failed verification aside, under a name that says why; return where it went."""
    name = mismatch.path.replace("/", "__")
    aside = (cache / "rejected" / mismatch.input /
             f"{name}.REJECTED-sha256-mismatch-expected-{mismatch.expected[:12]}-found-{mismatch.found[:12]}")
    aside.parent.mkdir(parents=True, exist_ok=True)
    if path is not None:
        os.replace(path, aside)
    elif data is not None:
        atomic_write_bytes(aside, data, durable=False)
    return aside


def _refuse(name: str, problems: list[tuple[inputs.Mismatch, Path]]) -> VerificationError:
    shown = "\n  ".join(f"{m.message()} (kept aside as {aside})" for m, aside in problems[:10])
    more = f"\n  ... and {len(problems) - 10} more" if len(problems) > 10 else ""
    return VerificationError(f"{name}: {len(problems)} downloaded file(s) do not match the catalogue "
                             f"(runners/inputs.py); nothing of it is used:\n  {shown}{more}")


@dataclass
class RawResult:
    """What one raw-file pass did: files fetched, kept (already verified), refused and failed."""

    fetched: int = 0
    kept: int = 0
    refused: list[tuple[inputs.Mismatch, Path]] = field(default_factory=list)
    failed: list[str] = field(default_factory=list)


def fetch_raw_files(name: str, entries: tuple[inputs.FileEntry, ...], dest: Path, cache: Path, *,
                    timeout: float, progress: bool = True, url_of: Callable[[inputs.FileEntry], str] | None = None
                    ) -> RawResult:
    """Fetch each entry's raw URL into ``dest/<path>`` when the file there is not already the pinned one.

    Each file is checked before it is written, so ``dest`` only ever holds verified files and a re-run resumes
    by keeping them. ``url_of`` overrides the URL (default: the entry's origin, through the mirror)."""
    result = RawResult()
    url_of = url_of or (lambda entry: inputs.mirrored(entry.origin))

    def one(entry: inputs.FileEntry) -> None:
        target = dest / entry.path
        if target.is_file():
            accepted, found = inputs.check_bytes(name, entry, target.read_bytes())
            if accepted:
                result.kept += 1
                return
            reject(cache, inputs.Mismatch(name, entry.path, entry.sha256, found), path=target)  # kept aside
        try:
            data = _get_bytes(url_of(entry), timeout)
        except FetchError as error:
            result.failed.append(f"{entry.path}: {error}")
            return
        accepted, found = inputs.check_bytes(name, entry, data)
        if not accepted:
            mismatch = inputs.Mismatch(name, entry.path, entry.sha256, found)
            result.refused.append((mismatch, reject(cache, mismatch, data=data)))
            return
        atomic_write_bytes(target, data, durable=False)
        result.fetched += 1

    with tqdm(total=sum(e.bytes for e in entries), unit="B", unit_scale=True, desc=f"{name} (raw files)",
              disable=not progress) as bar, ThreadPoolExecutor(RAW_WORKERS) as pool:
        for entry, _ in zip(entries, pool.map(one, entries)):
            bar.update(entry.bytes)
    return result


def _raw_input(name: str, cache: Path, timeout: float, progress: bool) -> Path:
    spec = inputs.CATALOGUE[name]
    dest = cache / spec.cache_path
    result = fetch_raw_files(name, inputs.files(name), dest, cache, timeout=timeout, progress=progress)
    if result.refused:
        raise _refuse(name, result.refused)
    if result.failed:
        raise FetchError(f"{name}: {len(result.failed)} of {len(inputs.files(name))} file(s) not downloaded, "
                         f"e.g. {result.failed[0]}; run again to resume")
    return dest


def _staging(cache: Path, spec: inputs.InputSpec) -> Path:
    """A fresh temporary folder beside the input's cache folder (those of killed fetches are removed first)."""
    final = cache / spec.cache_path
    final.parent.mkdir(parents=True, exist_ok=True)
    for folder in final.parent.iterdir():
        if folder.is_dir() and folder.name.startswith(".fetch-") and is_stale_temp_name(folder.name):
            shutil.rmtree(folder, ignore_errors=True)
    return Path(tempfile.mkdtemp(prefix=temp_prefix(f"fetch-{spec.name}"), dir=final.parent))


def _set_aside_bad_cache(name: str, folder: Path, cache: Path) -> None:
    """Files of an earlier cached copy that no longer verify are kept aside (named why), not silently replaced."""
    for mismatch in inputs.verify_folder(name, folder) if folder.is_dir() else []:
        if mismatch.found:
            reject(cache, mismatch, path=folder / mismatch.path)


def _install(name: str, staging: Path, cache: Path) -> Path:
    """Verify every file in ``staging``; move mismatches aside and refuse, else rename it into the cache."""
    spec = inputs.CATALOGUE[name]
    problems = [(m, reject(cache, m, path=staging / m.path) if m.found else staging / m.path)
                for m in inputs.verify_folder(name, staging)]
    if problems:
        raise _refuse(name, problems)
    final = cache / spec.cache_path
    if final.exists():
        _set_aside_bad_cache(name, final, cache)
        shutil.rmtree(final)
    os.replace(staging, final)
    return final


def _zip_input(name: str, cache: Path, timeout: float, progress: bool) -> Path:
    spec = inputs.CATALOGUE[name]
    url = inputs.mirrored(spec.sources[0].url)
    container = download(url, cache / "downloads" / Path(spec.sources[0].url).name, timeout=timeout,
                         progress=progress, desc=name)
    staging = _staging(cache, spec)
    try:
        try:
            with zipfile.ZipFile(container) as archive:
                present = set(archive.namelist())
                for entry in inputs.files(name):
                    if entry.origin in present:
                        atomic_write_bytes(staging / entry.path, archive.read(entry.origin), durable=False)
        except (zipfile.BadZipFile, OSError) as error:
            container.unlink(missing_ok=True)
            raise FetchError(f"{name}: {url} is not a readable zip ({error}); deleted, run again") from error
        final = _install(name, staging, cache)
    finally:
        shutil.rmtree(staging, ignore_errors=True)
    container.unlink(missing_ok=True)
    return final


def _head_lists(rgb: bytes, depth: bytes, frames: int) -> tuple[bytes, bytes]:
    """rgb.txt trimmed to its first ``frames`` frames, depth.txt to the frames before the next RGB frame."""
    def split(text: bytes) -> tuple[list[bytes], list[bytes]]:
        lines = text.splitlines(keepends=True)
        return [ln for ln in lines if ln.startswith(b"#")], [ln for ln in lines if ln.strip() and not ln.startswith(b"#")]
    rgb_head, rgb_rows = split(rgb)
    depth_head, depth_rows = split(depth)
    end = float(rgb_rows[frames].split()[0]) if len(rgb_rows) > frames else float("inf")
    kept = [row for row in depth_rows if float(row.split()[0]) < end]
    return b"".join(rgb_head + rgb_rows[:frames]), b"".join(depth_head + kept)


def _catalogued_member(name: str):
    """The head: only the members the catalogue pins (member name -> path in the input's folder)."""
    wanted = {e.origin: e.path for e in inputs.files(name) if not e.origin.startswith("http")}
    return wanted.get


def _top_folder_member(name: str):
    """The whole sequence: every file of the archive's top folder, at its path below it."""
    top = inputs.TUM_TOP + "/"
    return lambda member: member[len(top):] if member.startswith(top) and len(member) > len(top) else None


# Which members of the .tgz an input takes, per fetch kind (member name -> path in its folder, or None: skipped).
TGZ_MEMBERS: dict[inputs.Fetch, Callable[[str], Callable[[str], str | None]]] = {
    inputs.Fetch.TGZ_HEAD: _catalogued_member, inputs.Fetch.TGZ_WHOLE: _top_folder_member}


def _tgz_input(name: str, cache: Path, timeout: float, progress: bool) -> Path:
    """Download the .tgz, read it once as a stream, write the members the input takes (``TGZ_MEMBERS``; the head
    trims the frame lists to its frames), fetch the camera files, verify, install."""
    spec = inputs.CATALOGUE[name]
    url = inputs.mirrored(spec.sources[0].url)
    container = download(url, cache / "downloads" / Path(spec.sources[0].url).name, timeout=timeout,
                         progress=progress, desc=name)
    entries = inputs.files(name)
    take = TGZ_MEMBERS[spec.fetch](name)
    head = spec.fetch is inputs.Fetch.TGZ_HEAD
    lists: dict[str, bytes] = {}
    staging = _staging(cache, spec)
    try:
        try:
            with tarfile.open(container, "r|gz") as stream:
                for member in stream:
                    rel = take(member.name) if member.isfile() else None
                    if rel is None:
                        continue
                    data = stream.extractfile(member).read()
                    if head and rel in inputs.TUM_LISTS:
                        lists[rel] = data
                    else:
                        atomic_write_bytes(staging / rel, data, durable=False)
        except (tarfile.TarError, EOFError, OSError) as error:
            container.unlink(missing_ok=True)
            raise FetchError(f"{name}: {url} is not a readable .tgz ({error}); deleted, run again") from error
        if set(lists) == set(inputs.TUM_LISTS):
            rgb, depth = _head_lists(lists["rgb.txt"], lists["depth.txt"], inputs.TUM_HEAD_FRAMES)
            atomic_write_bytes(staging / "rgb.txt", rgb, durable=False)
            atomic_write_bytes(staging / "depth.txt", depth, durable=False)
        raw = tuple(e for e in entries if e.origin.startswith("http"))
        result = fetch_raw_files(name, raw, staging, cache, timeout=timeout, progress=False)
        if result.failed:
            raise FetchError(f"{name}: camera file(s) not downloaded, e.g. {result.failed[0]}")
        final = _install(name, staging, cache)
    finally:
        shutil.rmtree(staging, ignore_errors=True)
    container.unlink(missing_ok=True)  # 448 MB: the verified folder is what is kept
    return final


def _not_fetchable(name: str, cache: Path, timeout: float, progress: bool) -> Path:
    raise FetchError(f"{name}: no small official download; {inputs.CATALOGUE[name].provide}")


FETCHERS: dict[inputs.Fetch, Callable[[str, Path, float, bool], Path]] = {
    inputs.Fetch.RAW_FILES: _raw_input, inputs.Fetch.ZIP_MEMBERS: _zip_input,
    inputs.Fetch.TGZ_HEAD: _tgz_input, inputs.Fetch.TGZ_WHOLE: _tgz_input, inputs.Fetch.NONE: _not_fetchable}


def announce(name: str) -> str:
    """The line printed before a download: input, size, source (and the mirror it is read from)."""
    spec = inputs.CATALOGUE[name]
    url = spec.sources[0].url
    via = f" via {inputs.mirrored(url)}" if inputs.mirrored(url) != url else ""
    return f"fetching {name} ({spec.title}): {spec.size_text()} from {url}{via} [{spec.sources[0].format}]"


def fetch_input(name: str, cache: Path | None = None, *, progress: bool = True, timeout: float | None = None,
                log: Callable[[str], None] | None = None) -> Path:
    """Fetch input ``name`` into the cache and return its verified folder; ``FetchError`` when that fails."""
    cache = cache or config.cache_dir()
    spec = inputs.CATALOGUE[name]
    if spec.fetch is not inputs.Fetch.NONE:
        (log or (lambda line: print(line, file=sys.stderr, flush=True)))(announce(name))
    path = FETCHERS[spec.fetch](name, cache, timeout or timeout_s(), progress)
    atomic_write_json(cache / "inputs" / f"{name}.json",
                      {"input": name, "path": str(path), "files": len(inputs.files(name)),
                       "manifest_sha256": sha256_bytes("\n".join(e.sha256 for e in inputs.files(name)).encode())})
    return path


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("names", nargs="*", help=f"inputs to fetch (default: all of {sorted(inputs.CATALOGUE)})")
    parser.add_argument("--list", action="store_true", help="print the catalogue and exit")
    parser.add_argument("--offline", action="store_true", help="only report what is available locally")
    args = parser.parse_args(argv)
    if args.list:
        print("\n".join(inputs.catalogue_lines()))
        return 0
    failed = 0
    for name in args.names or list(inputs.CATALOGUE):
        resolved = config.resolve_input(name, fetcher=None if args.offline or config.offline() else fetch_input)
        print(f"{name}: {resolved.path or 'not available'} ({resolved.origin}{': ' + resolved.reason if resolved.reason else ''})")
        failed += resolved.path is None
    return 1 if failed else 0


if __name__ == "__main__":
    raise SystemExit(main())
