"""No poisoned archive cache (issue 14, items 4-5): extraction is verified before it becomes the cache, a bad
cache is rebuilt from an intact tarball, killed extractions leave nothing behind for long, and every open
re-hashes the files (a same-size, same-mtime edit is caught). Runs on a small generated archive."""
from __future__ import annotations

import os
import signal
import subprocess
import sys
import tarfile
import time
from pathlib import Path

import pytest

from analysis.archive import archive_source
from analysis.archive.archive_source import ArchiveError, manifest_from_tarball, open_archive
from runners import config

pytestmark = pytest.mark.slow  # real trackers, the whole archive or process kills: outside the fast loop

N_FILES = 40
_REAL_ARCHIVE_FILES = archive_source.archive_files


def _make_tarball(path: Path, files: dict[str, bytes]) -> Path:
    source = path.parent / f"src-{path.name}"
    for rel, data in files.items():
        (source / config.ARCHIVE_NAME / rel).parent.mkdir(parents=True, exist_ok=True)
        (source / config.ARCHIVE_NAME / rel).write_bytes(data)
    with tarfile.open(path, "w:xz") as tar:
        tar.add(source / config.ARCHIVE_NAME, arcname=config.ARCHIVE_NAME)
    return path


@pytest.fixture()
def archive(tmp_path, monkeypatch):
    """An intact tarball (not under the pinned name), its manifest in place of the committed one, a cache."""
    contents = {f"Results/run_{i:02d}/00000_KeyFrameTrajectory.txt": f"{i} 0 0 0 0 0 0 1\n".encode() * (50 + i)
                for i in range(N_FILES)}
    intact = _make_tarball(tmp_path / "copy-of-the-archive.tar.xz", contents)
    manifest = manifest_from_tarball(intact)
    manifest.to_csv(tmp_path / "manifest.tsv", sep="\t", index=False)
    monkeypatch.setattr(archive_source, "archive_files",
                        lambda path=None: _REAL_ARCHIVE_FILES(tmp_path / "manifest.tsv"))
    return {"intact": intact, "contents": contents, "cache": tmp_path / "cache", "tmp": tmp_path}


def _cached(archive) -> Path:
    return archive["cache"] / "archive" / config.ARCHIVE_NAME


def _hidden(archive) -> list[Path]:
    folder = archive["cache"] / "archive"
    return sorted(p for p in folder.iterdir() if p.name.startswith(".")) if folder.is_dir() else []


def test_a_partial_tarball_never_becomes_the_cache_and_the_intact_one_still_opens(archive):
    partial = dict(list(archive["contents"].items())[:13])  # a corrupt copy with 13 of the 40 files
    broken = _make_tarball(archive["tmp"] / "other-name.tar.xz", partial)
    with pytest.raises(ArchiveError, match="nothing was cached") as info:
        open_archive(broken, cache=archive["cache"], progress=False)
    assert "other-name.tar.xz" in str(info.value) and "missing" in str(info.value)
    assert not _cached(archive).exists() and _hidden(archive) == []
    root = open_archive(archive["intact"], cache=archive["cache"], progress=False)
    assert root == _cached(archive) and len(list(root.rglob("*.txt"))) == N_FILES


def test_a_same_size_corruption_inside_the_tarball_is_refused_before_caching(archive):
    contents = dict(archive["contents"])
    victim = sorted(contents)[5]
    contents[victim] = contents[victim].replace(b"0 0 0 1", b"0 0 0 2", 1)
    bad = _make_tarball(archive["tmp"] / "flipped.tar.xz", contents)
    with pytest.raises(ArchiveError, match="sha256") as info:
        open_archive(bad, cache=archive["cache"], progress=False)
    assert victim in str(info.value) and not _cached(archive).exists()


def test_a_cache_that_no_longer_verifies_is_rebuilt_from_the_tarball(archive):
    root = open_archive(archive["intact"], cache=archive["cache"], progress=False)
    victim = root / sorted(archive["contents"])[3]
    victim.unlink()  # what an earlier failed extraction (or a stray delete) left as the cache
    again = open_archive(archive["intact"], cache=archive["cache"], progress=False)
    assert again == root and victim.read_bytes() == archive["contents"][sorted(archive["contents"])[3]]
    assert _hidden(archive) == []


def test_a_same_size_same_mtime_edit_is_caught_on_open(archive):
    root = open_archive(archive["intact"], cache=archive["cache"], progress=False)
    victim = root / sorted(archive["contents"])[7]
    stat = victim.stat()
    data = bytearray(victim.read_bytes())
    data[0] = ord("9")
    victim.write_bytes(bytes(data))
    os.utime(victim, ns=(stat.st_atime_ns, stat.st_mtime_ns))  # size and mtime as before: the stamp matches
    with pytest.raises(ArchiveError, match="sha256"):
        open_archive(root, progress=False)  # the cached tree itself as the source
    rebuilt = open_archive(archive["intact"], cache=archive["cache"], progress=False)  # the tarball rebuilds it
    assert (rebuilt / sorted(archive["contents"])[7]).read_bytes()[0] != ord("9")


def _dead_pid() -> int:
    done = subprocess.run([sys.executable, "-c", "import os; print(os.getpid())"], capture_output=True, text=True)
    return int(done.stdout)


def test_stale_extraction_folders_are_removed_on_the_next_open(archive):
    folder = archive["cache"] / "archive"
    folder.mkdir(parents=True)
    host = os.uname().nodename
    dead = folder / f".extract.tmp-{host}-{_dead_pid()}-abc123"
    alive = folder / f".extract.tmp-{host}-{os.getpid()}-def456"  # an extraction of a live process: kept
    legacy_old, legacy_new = folder / ".extract-k2j4h5", folder / ".extract-q9w8e7"
    for path in (dead, alive, legacy_old, legacy_new):
        (path / "partial").mkdir(parents=True)
        (path / "partial" / "f.txt").write_bytes(b"x" * 1000)
    old = time.time() - 2 * 3600
    os.utime(legacy_old, (old, old))
    open_archive(archive["intact"], cache=archive["cache"], progress=False)
    assert not dead.exists() and not legacy_old.exists() and alive.exists() and legacy_new.exists()


KILLED_EXTRACTION = r'''
import sys, time, tarfile
from pathlib import Path
from analysis.archive import archive_source

manifest, tarball, cache = sys.argv[1:4]
real_files = archive_source.archive_files
archive_source.archive_files = lambda path=None: real_files(manifest)
real_extract = tarfile.TarFile.extract
def slow_extract(self, *args, **kwargs):
    time.sleep(0.1)
    return real_extract(self, *args, **kwargs)
tarfile.TarFile.extract = slow_extract
archive_source.open_archive(tarball, cache=cache, progress=False)
'''


@pytest.mark.timeout(120)
def test_kill_9_during_extraction_leaves_no_cache_and_the_next_open_cleans_up(archive):
    script = archive["tmp"] / "extract.py"
    script.write_text(KILLED_EXTRACTION)
    process = subprocess.Popen([sys.executable, str(script), str(archive["tmp"] / "manifest.tsv"),
                                str(archive["intact"]), str(archive["cache"])], env={**os.environ})
    try:
        deadline = time.monotonic() + 60
        while time.monotonic() < deadline:
            partial = [p for p in _hidden(archive) if list(p.rglob("*.txt"))]
            if partial:
                break
            assert process.poll() is None
            time.sleep(0.05)
        else:
            raise AssertionError("the extraction never started")
        os.kill(process.pid, signal.SIGKILL)
        process.wait(timeout=10)
    finally:
        if process.poll() is None:
            process.kill()
            process.wait()
    assert not _cached(archive).exists() and _hidden(archive)  # a killed extraction: a temp folder, no cache
    root = open_archive(archive["intact"], cache=archive["cache"], progress=False)
    assert root == _cached(archive) and _hidden(archive) == []

