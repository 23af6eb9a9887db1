"""Fetching the catalogue's inputs from a loopback mirror of their official sources (no internet).

The mirror (tests/loopback_mirror.py) serves the official formats (raw files, the poses zip, the TUM .tgz),
built in the test from ``../shared`` so the bytes verified are the real ones; ``$FOD_MIRROR`` points the
catalogue at it and ``$FOD_SHARED`` at an empty folder, as on a clone with no ``../shared`` beside it.
"""
from __future__ import annotations

import hashlib
import json
import os
import subprocess
import sys
import time
from pathlib import Path

import pytest

from analysis import report_build
from analysis.archive.archive_source import ArchiveError, open_archive
from analysis.site.build_inputs import CATALOGUED, resolve_build_inputs
from analysis.site.demo import write_demo_project
from analysis.site.plan import Requirement
from runners import inputs
from runners.config import ENV_VARS, PROJECT_ROOT, resolve_input
from runners.fetch import TIMEOUT_ENV, VerificationError, fetch_input
from tests.loopback_mirror import EXTRA_DEPTH, EXTRA_RGB, Faults, MirrorServer, build_mirror, poses_zip, timed

SMALL = ("kitti_poses", "tum_fr1_xyz_head90", "corruption_samples")


@pytest.fixture(scope="module")
def mirror_root(shared, tmp_path_factory):
    return build_mirror(tmp_path_factory.mktemp("mirror"), shared)


def test_cold_fetch_verifies_and_caches_every_small_input(mirror_root, no_shared, monkeypatch, shared, capfd):
    with MirrorServer(mirror_root) as server:
        monkeypatch.setenv(inputs.MIRROR_ENV, server.url)
        for name in SMALL:
            resolved, seconds = timed(resolve_input, name, fetcher=fetch_input)
            assert resolved.origin == "fetched", resolved
            assert resolved.path == no_shared / inputs.CATALOGUE[name].cache_path
            assert inputs.verify_folder(name, resolved.path) == []
            print(f"{name}: {seconds:.2f} s cold from the loopback mirror")
        asked = len(server.requests)
        assert all(resolve_input(name, fetcher=fetch_input).origin == "cache" for name in SMALL)
        assert len(server.requests) == asked  # a verified cache is used without a request
    err = capfd.readouterr().err
    assert f"fetching kitti_poses (KITTI odometry ground-truth poses 00-10): about 4 MB from {inputs.KITTI_POSES_ZIP}" in err
    assert "448.2 MB" in err and server.url in err
    head = no_shared / "sequences" / "tum_fr1_xyz_head90"
    laid_out = sorted(p.relative_to(head).as_posix() for p in head.rglob("*") if p.is_file())
    assert laid_out == sorted(e.path for e in inputs.files("tum_fr1_xyz_head90"))
    assert EXTRA_RGB[1] not in laid_out and EXTRA_DEPTH[1] not in laid_out  # the frame after the head is not taken
    for name in ("rgb.txt", "depth.txt"):
        assert (head / name).read_bytes() == (shared / "sequences" / "tum_fr1_xyz_head90" / name).read_bytes()
    assert not list((no_shared / "downloads").glob("*"))  # containers are dropped once their files verified
    assert resolve_input("kitti_07_head160", fetcher=fetch_input).reason.startswith(
        "provide DIR/kitti_07_head160/ (pass --sequences DIR")


def test_a_killed_download_resumes_with_a_range_request(mirror_root, no_shared, monkeypatch):
    faults = Faults(slow_bytes_per_s={"data_odometry_poses.zip": 400_000})
    part = no_shared / "downloads" / "data_odometry_poses.zip.part"
    with MirrorServer(mirror_root, faults) as server:
        monkeypatch.setenv(inputs.MIRROR_ENV, server.url)
        child = subprocess.Popen([sys.executable, "-m", "runners.fetch", "kitti_poses"], cwd=PROJECT_ROOT,
                                 env={**os.environ, "PYTHONPATH": str(PROJECT_ROOT)},
                                 stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
        deadline = time.monotonic() + 60
        while child.poll() is None and time.monotonic() < deadline and \
                (not part.is_file() or part.stat().st_size < 150_000):
            time.sleep(0.02)
        child.kill()
        child.wait(timeout=10)
        size = part.stat().st_size
        faults.slow_bytes_per_s.clear()
        folder = fetch_input("kitti_poses", no_shared, progress=False)
    zip_bytes = (mirror_root / "s3.eu-central-1.amazonaws.com/avg-kitti/data_odometry_poses.zip").stat().st_size
    assert 0 < size < zip_bytes, "the child was not killed mid-way"
    assert server.requests[-1] == ("/s3.eu-central-1.amazonaws.com/avg-kitti/data_odometry_poses.zip",
                                   f"bytes={size}-")
    assert inputs.verify_folder("kitti_poses", folder) == [] and not part.exists()


def _one_wrong_digit(data: bytes) -> bytes:
    at = data.index(b"e-01") - 1  # the last mantissa digit of the first such number
    wrong = bytearray(data)
    wrong[at] = ord("1") if data[at] != ord("1") else ord("2")
    return bytes(wrong)


def test_a_wrong_byte_is_refused_and_kept_aside(mirror_root, no_shared, monkeypatch, shared):
    good = (shared / "kitti_odometry_poses" / "05.txt").read_bytes()
    bad = _one_wrong_digit(good)
    faults = Faults(replace={"data_odometry_poses.zip": poses_zip(shared, {"05.txt": bad})})
    with MirrorServer(mirror_root, faults) as server:
        monkeypatch.setenv(inputs.MIRROR_ENV, server.url)
        with pytest.raises(VerificationError) as refused:
            fetch_input("kitti_poses", no_shared, progress=False)
        resolved = resolve_input("kitti_poses", fetcher=fetch_input)
        sample = inputs.files("corruption_samples")[3]
        sample_bytes = (shared / "corruption_samples" / sample.path).read_bytes()
        faults.replace = {sample.path: sample_bytes[:-1] + bytes([sample_bytes[-1] ^ 1])}
        with pytest.raises(VerificationError, match=sample.path):
            fetch_input("corruption_samples", no_shared, progress=False)
        samples = resolve_input("corruption_samples")
    message = str(refused.value)
    expected = next(e.sha256 for e in inputs.files("kitti_poses") if e.path == "05.txt")
    assert "kitti_poses" in message and "05.txt" in message
    assert expected in message and hashlib.sha256(bad).hexdigest() in message
    assert not (no_shared / "kitti_odometry_poses").exists()  # nothing of the refused zip is used
    aside = list((no_shared / "rejected" / "kitti_poses").iterdir())
    assert [p.name for p in aside] == [f"05.txt.REJECTED-sha256-mismatch-expected-{expected[:12]}-found-"
                                       f"{hashlib.sha256(bad).hexdigest()[:12]}"] and aside[0].read_bytes() == bad
    assert resolved.path is None and "05.txt" in resolved.reason
    assert not (no_shared / "corruption_samples" / sample.path).exists()  # the other samples are, this one not
    assert samples.path is None and samples.origin == "offline"  # an incomplete cache is never used


def test_poses_that_differ_only_in_formatting_are_accepted(mirror_root, no_shared, monkeypatch, shared):
    """../shared's poses come from a mirror: a fetch is verified by its poses' values, not only its bytes."""
    crlf = (shared / "kitti_odometry_poses" / "03.txt").read_bytes().replace(b"\n", b"\r\n")
    faults = Faults(replace={"data_odometry_poses.zip": poses_zip(shared, {"03.txt": crlf})})
    with MirrorServer(mirror_root, faults) as server:
        monkeypatch.setenv(inputs.MIRROR_ENV, server.url)
        folder = fetch_input("kitti_poses", no_shared, progress=False)
    assert (folder / "03.txt").read_bytes() == crlf and inputs.verify_folder("kitti_poses", folder) == []


def test_a_cached_file_that_went_bad_is_set_aside_and_fetched_again(mirror_root, no_shared, monkeypatch):
    with MirrorServer(mirror_root) as server:
        monkeypatch.setenv(inputs.MIRROR_ENV, server.url)
        for name, rel in (("kitti_poses", "07.txt"), ("corruption_samples", inputs.files("corruption_samples")[0].path)):
            folder = fetch_input(name, no_shared, progress=False)
            (folder / rel).write_bytes(b"edited")
            again = resolve_input(name, fetcher=fetch_input)
            assert again.origin == "fetched" and inputs.verify_folder(name, again.path) == []
            aside = [p.name for p in (no_shared / "rejected" / name).iterdir()]
            assert len(aside) == 1 and aside[0].startswith(rel.replace("/", "__") + ".REJECTED-sha256-mismatch-expected-")
            assert aside[0].endswith(hashlib.sha256(b"edited").hexdigest()[:12])


def _plan(demo, pages: dict[str, str]) -> None:
    lines = ["pages:"] + [f"  - notebook: {stem}.ipynb\n    source: delta.ipynb\n    requires: [{needs}]"
                          for stem, needs in pages.items()]
    demo.plan.write_text("\n".join(lines) + "\n", encoding="utf-8")


def test_404_and_a_hang_skip_only_the_pages_of_their_input(mirror_root, no_shared, monkeypatch, tmp_path):
    faults = Faults(missing={"rgbd_dataset_freiburg1_xyz.tgz"}, hang={"data_odometry_poses.zip"})
    monkeypatch.setenv(TIMEOUT_ENV, "3")  # the hang times out; the samples, served at once, do not even on a busy machine
    demo = write_demo_project(tmp_path / "demo")
    _plan(demo, {"needs_tum": "tum_fr1_xyz_head90", "needs_poses": "kitti_poses", "needs_samples": "corruption_samples"})
    options = report_build.BuildOptions(
        plan=demo.plan, quarto_config=demo.quarto_config, index=demo.index, executed_dir=demo.executed_dir,
        figures_dir=demo.figures_dir, site_dir=demo.site_dir, stage_dir=demo.root / "_build",
        renderer=report_build.Renderer.OFFLINE)
    with MirrorServer(mirror_root, faults) as server:
        monkeypatch.setenv(inputs.MIRROR_ENV, server.url)
        record = report_build.build(options)
    pages = {p["stem"]: p for p in record["pages"]}
    assert pages["needs_tum"]["status"] == "skipped" and "HTTP 404" in pages["needs_tum"]["reason"]
    assert pages["needs_poses"]["status"] == "skipped" and "timed out" in pages["needs_poses"]["reason"]
    assert pages["needs_samples"]["status"] == "ok"
    assert record["input_origins"]["corruption_samples"] == "fetched"
    assert record["input_origins"]["archive"] == "not needed"  # nothing is fetched that no selected page needs
    landing = (demo.site_dir / "index.html").read_text(encoding="utf-8")
    assert "tum_fr1_xyz_head90 not available" in landing and "HTTP 404" in landing and "timed out" in landing


def test_sequences_from_two_places_are_given_to_the_pages_as_one_folder(mirror_root, no_shared, monkeypatch, tmp_path):
    """KITTI 07 provided by the user, the TUM head fetched: the pages get one folder holding both (links)."""
    mine = tmp_path / "my-sequences"
    (mine / "kitti_07_head160" / "image_0").mkdir(parents=True)
    with MirrorServer(mirror_root) as server:
        monkeypatch.setenv(inputs.MIRROR_ENV, server.url)
        options, found = resolve_build_inputs(report_build.parse_args(["--sequences", str(mine)]),
                                              {Requirement.TUM_FR1_XYZ, Requirement.KITTI_07})
    assert found.resolved["kitti_07_head160"].origin == "argument"
    assert found.resolved["tum_fr1_xyz_head90"].origin == "fetched"
    root = found.locations[Requirement.SEQUENCES]
    assert options.sequences == root and root != str(mine)
    assert (Path(root) / "kitti_07_head160").resolve() == (mine / "kitti_07_head160").resolve()
    assert (Path(root) / "tum_fr1_xyz_head90").resolve() == no_shared / "sequences" / "tum_fr1_xyz_head90"


def test_offline_never_touches_the_network(mirror_root, no_shared, monkeypatch):
    everything = set(CATALOGUED)
    with MirrorServer(mirror_root) as server:
        monkeypatch.setenv(inputs.MIRROR_ENV, server.url)
        _, flagged = resolve_build_inputs(report_build.parse_args(["--offline"]), everything)
        monkeypatch.setenv(ENV_VARS["offline"], "1")
        _, by_env = resolve_build_inputs(report_build.parse_args([]), everything)
        with pytest.raises(ArchiveError, match=ENV_VARS["offline"]):
            open_archive(progress=False)  # the archive's own downloader obeys it too
        cli = subprocess.run([sys.executable, "-m", "runners.fetch", "kitti_poses"], cwd=PROJECT_ROOT,
                             env={**os.environ, "PYTHONPATH": str(PROJECT_ROOT)}, capture_output=True, text=True,
                             timeout=120)
    assert server.requests == []
    for inputs_of in (flagged, by_env):
        assert inputs_of.locations[Requirement.ARCHIVE] is None
        assert "offline" in inputs_of.problems[Requirement.KITTI_POSES]
    assert cli.returncode == 1 and "not fetched: offline" in cli.stdout


@pytest.mark.slow
def test_a_clone_without_shared_builds_the_archive_inputs_page(shared, no_shared, monkeypatch, tmp_path_factory,
                                                               tmp_path):
    """The main command on a clone with no ../shared, against the loopback mirror: fetch, verify, build."""
    mirror = build_mirror(tmp_path_factory.mktemp("mirror-with-archive"), shared, archive=True)
    notebooks = tmp_path / "notebooks"
    notebooks.mkdir()
    (notebooks / "inputs.ipynb").write_bytes((PROJECT_ROOT / "notebooks" / "inputs.ipynb").read_bytes())
    (notebooks / "report_plan.yml").write_text(
        f"pages:\n  - notebook: inputs.ipynb\n    requires: [archive, kitti_poses]\n"
        f"    parameters: {{figures_dir: {tmp_path / 'figures'}}}\n", encoding="utf-8")
    with MirrorServer(mirror) as server:
        started = time.monotonic()
        build = subprocess.run(
            [sys.executable, "-m", "analysis.report_build", "--plan", str(notebooks / "report_plan.yml"),
             "--renderer", "offline", "--executed-dir", str(tmp_path / "executed"),
             "--figures-dir", str(tmp_path / "figures"), "--site-dir", str(tmp_path / "site")],
            cwd=PROJECT_ROOT, env={**os.environ, "PYTHONPATH": str(PROJECT_ROOT), inputs.MIRROR_ENV: server.url},
            capture_output=True, text=True, timeout=600)
        seconds = time.monotonic() - started
    assert build.returncode == 0, build.stdout[-3000:] + build.stderr[-3000:]
    record = json.loads((tmp_path / "site" / "build.json").read_text(encoding="utf-8"))
    assert [p["status"] for p in record["pages"]] == ["ok"]
    assert record["input_origins"]["archive"] == "fetched" and record["input_origins"]["kitti_poses"] == "fetched"
    assert "fetching archive" in build.stderr and "fetching kitti_poses" in build.stderr
    assert (tmp_path / "figures" / "tbl-inputs-ground-truth.csv").is_file()
    print(f"build of the inputs page with a cold fetch from the loopback mirror: {seconds:.1f} s")


def test_the_pinned_kitti_poses_agree_with_the_authors_archive(shared):
    """The pinned poses are third-party copies: their row counts equal the frame lists (KITTI times.txt) of the
    authors' clean runs for all 11 sequences, and 00's positions equal the archive's own 00 ground truth."""
    import re
    import tarfile

    import numpy as np

    from analysis.archive.ground_truth import read_kitti_poses

    frames, truth_00 = {}, None
    with tarfile.open(shared / "archive" / f"{inputs.ARCHIVE_NAME}.tar.xz", "r:xz") as tar:
        for member in tar:
            found = re.search(r"kitti_clean[^/]*/KITTI/(\d\d)/rgb_exp\.txt$", member.name)
            if found and member.isfile():
                frames.setdefault(found.group(1), set()).add(len(tar.extractfile(member).read().splitlines()))
            if member.name.endswith("far_focus_00_1/vslamlab_evaluation/00000_gt.tum"):
                truth_00 = np.loadtxt(tar.extractfile(member), skiprows=1)
    poses = {f"{n:02d}": read_kitti_poses(shared / "kitti_odometry_poses" / f"{n:02d}.txt") for n in range(11)}
    assert frames == {seq: {len(rows)} for seq, rows in poses.items()}
    assert np.abs(truth_00[:, 1:4] - poses["00"][:, [3, 7, 11]]).max() < 1e-9
    assert [e.path for e in inputs.files("kitti_poses")] == [f"{n:02d}.txt" for n in range(11)]
