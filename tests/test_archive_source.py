"""The archive is found, extracted, verified file by file, and downloaded (from a loopback server) when absent."""
from __future__ import annotations

import functools
import http.server
import shutil
import threading
from pathlib import Path

import pandas as pd
import pytest

from analysis.archive import archive_source
from analysis.archive.archive_source import ArchiveError, archive_files, open_archive, verify_tree
from runners import config

pytestmark = pytest.mark.slow  # real trackers, the whole archive or process kills: outside the fast loop


@pytest.fixture(scope="module")
def tarball(shared) -> Path:
    path = shared / "archive" / f"{config.ARCHIVE_NAME}.tar.xz"
    if not path.is_file():
        pytest.skip(f"archive tarball absent from {path.parent}")
    return path


@pytest.fixture(scope="module")
def extracted(tarball, tmp_path_factory) -> Path:
    cache = tmp_path_factory.mktemp("cache")
    return open_archive(tarball, cache=cache, progress=False)


def test_committed_manifest_matches_the_shared_manifest(shared):
    ours = archive_files()
    theirs = pd.read_csv(shared / "archive" / "MANIFEST.tsv", sep="\t")
    merged = ours.merge(theirs, on="path", how="outer", suffixes=("", "_shared"), indicator=True)
    assert (merged["_merge"] == "both").all(), merged.loc[merged["_merge"] != "both", "path"].tolist()
    assert (merged["sha256"] == merged["sha256_shared"]).all()
    assert (merged["bytes"] == merged["bytes_shared"]).all()
    assert (merged["role"] == merged["role_shared"]).all(), merged.loc[
        merged["role"] != merged["role_shared"], ["path", "role", "role_shared"]]


def test_manifest_regenerates_identically_from_the_tarball(tarball, tmp_path):
    out = archive_source.write_manifest(tarball, tmp_path / "m.tsv")
    fresh = pd.read_csv(out, sep="\t")
    committed = pd.read_csv(archive_source.MANIFEST_PATH, sep="\t")
    pd.testing.assert_frame_equal(fresh, committed)


def test_open_archive_extracts_and_verifies(extracted):
    assert extracted.name == config.ARCHIVE_NAME
    assert (extracted / "ape_results.zip").is_file()
    assert (extracted / archive_source.STAMP_NAME).is_file()
    # the tree itself (and a folder holding it) is accepted as a source
    assert open_archive(extracted, progress=False) == extracted
    assert open_archive(extracted.parent, progress=False) == extracted


def test_corrupt_and_missing_files_are_named(extracted, tmp_path):
    copy = tmp_path / config.ARCHIVE_NAME
    shutil.copytree(extracted, copy)
    files = archive_files()
    victim = files.loc[files["role"] == "trajectory", "path"].iloc[0]
    data = bytearray((copy / victim).read_bytes() or b"x")
    data[0] = (data[0] + 1) % 256
    (copy / victim).write_bytes(bytes(data))
    with pytest.raises(ArchiveError, match="sha256") as info:
        verify_tree(copy, files, progress=False, use_stamp=False)
    assert victim in str(info.value)
    gone = files.loc[files["role"] == "exp_log", "path"].iloc[0]
    (copy / gone).unlink()
    with pytest.raises(ArchiveError, match="missing") as info:
        verify_tree(copy, files, progress=False)
    assert gone in str(info.value) and config.ENV_VARS["archive"] in str(info.value)


def test_nonexistent_source_says_how_to_provide_it(tmp_path):
    with pytest.raises(ArchiveError, match=config.ENV_VARS["archive"]):
        open_archive(tmp_path / "nope.tar.xz", progress=False)


def test_truncated_tarball_is_reported(tarball, tmp_path):
    broken = tmp_path / "broken.tar.xz"
    broken.write_bytes(tarball.read_bytes()[: 200_000])
    with pytest.raises(ArchiveError, match="broken.tar.xz"):
        open_archive(broken, cache=tmp_path / "cache", progress=False)


def test_download_resumes_and_verifies(extracted, tmp_path, monkeypatch):
    files = archive_files().head(12)
    handler = functools.partial(http.server.SimpleHTTPRequestHandler, directory=str(extracted))
    handler.log_message = lambda *a, **k: None
    server = http.server.ThreadingHTTPServer(("127.0.0.1", 0), handler)
    thread = threading.Thread(target=server.serve_forever, daemon=True)
    thread.start()
    try:
        monkeypatch.setattr(archive_source, "RAW_URL", f"http://127.0.0.1:{server.server_port}/{{path}}")
        root = archive_source.download_archive(tmp_path, files, progress=False, timeout=10)
        assert all((root / p).is_file() for p in files["path"])
        # a file that went bad is fetched again, the others are kept
        bad = root / files["path"].iloc[0]
        bad.write_bytes(b"garbage")
        kept = root / files["path"].iloc[1]
        mtime = kept.stat().st_mtime_ns
        archive_source.download_archive(tmp_path, files, progress=False, timeout=10)
        assert bad.read_bytes() != b"garbage" and kept.stat().st_mtime_ns == mtime
        # an unreachable origin reports an incomplete download and how to proceed
        monkeypatch.setattr(archive_source, "RAW_URL", "http://127.0.0.1:9/{path}")
        bad.unlink()
        with pytest.raises(ArchiveError, match="incomplete"):
            archive_source.download_archive(tmp_path, files, progress=False, timeout=2)
    finally:
        server.shutdown()
