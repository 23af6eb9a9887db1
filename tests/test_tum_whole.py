"""TUM fr1_xyz whole: its catalogue entry, its fetch from a loopback mirror of the TUM .tgz (no internet) and its
full-grid page, skipped with the reason where the sequence is not available."""
from __future__ import annotations

import io
import tarfile
from dataclasses import replace

import cv2
import numpy as np
import pytest

from analysis import report_build
from analysis.site.build_inputs import CATALOGUED, resolve_build_inputs
from analysis.site.plan import Grid, PageStatus, Requirement, load_plan
from runners import inputs
from runners.config import PROJECT_ROOT, resolve_input
from runners.fetch import FETCHERS, VerificationError, fetch_input
from tests.loopback_mirror import MirrorServer, mirror_path

WHOLE, HEAD = inputs.TUM_WHOLE, inputs.TUM_HEAD


def test_the_whole_sequence_is_catalogued_fetched_from_the_heads_tgz_and_verified_by_its_pins():
    spec = inputs.CATALOGUE[WHOLE]
    assert spec.sources == inputs.CATALOGUE[HEAD].sources and spec.fetch in FETCHERS
    assert spec.under_sequences and spec.cache_path == f"sequences/{WHOLE}"
    pinned = {e.path for e in inputs.files(WHOLE)}
    head = {e.path for e in inputs.files(HEAD)}
    assert pinned == head - set(inputs.TUM_LISTS)          # the head's frames, ground truth and camera files
    assert "groundtruth.txt" in pinned and sum(p.startswith("rgb/") for p in pinned) == inputs.TUM_HEAD_FRAMES
    assert CATALOGUED[Requirement.TUM_FR1_XYZ_WHOLE] == (WHOLE, "sequences")


def _whole_tgz(shared, n_frames: int) -> bytes:
    """The TUM .tgz as served (one top folder), holding the shared head and, after it, ``n_frames`` - 90 more RGB
    frames (tiny stand-ins, named by their own time stamps) listed in a whole rgb.txt."""
    head = shared / "sequences" / HEAD
    top = inputs.TUM_TOP
    rgb = (head / "rgb.txt").read_bytes()
    last = float(rgb.splitlines()[-1].split()[0])
    extra = [f"{last + 0.033 * (k + 1):.6f}" for k in range(n_frames - inputs.TUM_HEAD_FRAMES)]
    rgb += "".join(f"{t} rgb/{t}.png\n" for t in extra).encode()
    buffer = io.BytesIO()
    with tarfile.open(fileobj=buffer, mode="w:gz", compresslevel=1) as tar:
        def add(name: str, data: bytes) -> None:
            info = tarfile.TarInfo(f"{top}/{name}")
            info.size = len(data)
            tar.addfile(info, io.BytesIO(data))
        add("rgb.txt", rgb)
        for path in sorted(p for p in head.rglob("*") if p.is_file() and p.name != "rgb.txt"
                           and p.relative_to(head).as_posix() not in inputs.TUM_INTRINSICS):
            add(path.relative_to(head).as_posix(), path.read_bytes())
        frame = cv2.imencode(".png", np.zeros((2, 2, 3), np.uint8))[1].tobytes()  # the list is what is checked
        for t in extra:
            add(f"rgb/{t}.png", frame)
    return buffer.getvalue()


def _mirror(root, shared, n_frames: int):
    tgz = mirror_path(root, inputs.TUM_FR1_XYZ_TGZ)
    tgz.parent.mkdir(parents=True, exist_ok=True)
    tgz.write_bytes(_whole_tgz(shared, n_frames))
    for rel, repo_path in inputs.TUM_INTRINSICS.items():
        target = mirror_path(root, inputs._raw(inputs.ORB_SLAM2_REPO, inputs.ORB_SLAM2_COMMIT, repo_path))
        target.parent.mkdir(parents=True, exist_ok=True)
        target.write_bytes((shared / "sequences" / HEAD / rel).read_bytes())
    return root


def test_the_whole_sequence_is_fetched_with_every_frame_and_a_short_one_is_refused(shared, no_shared, monkeypatch,
                                                                                   tmp_path):
    with MirrorServer(_mirror(tmp_path / "mirror", shared, inputs.TUM_WHOLE_FRAMES)) as server:
        monkeypatch.setenv(inputs.MIRROR_ENV, server.url)
        resolved = resolve_input(WHOLE, fetcher=fetch_input)
    assert resolved.origin == "fetched", resolved
    assert len(list((resolved.path / "rgb").glob("*.png"))) == inputs.TUM_WHOLE_FRAMES
    assert inputs.verify_folder(WHOLE, resolved.path) == []
    with MirrorServer(_mirror(tmp_path / "short", shared, inputs.TUM_WHOLE_FRAMES - 1)) as server:
        monkeypatch.setenv(inputs.MIRROR_ENV, server.url)
        with pytest.raises(VerificationError, match=f"lists {inputs.TUM_WHOLE_FRAMES - 1} frames"):
            fetch_input(WHOLE, no_shared / "other")


def test_the_whole_tum_page_runs_only_in_the_full_grid_and_is_skipped_with_the_reason_when_absent(no_shared,
                                                                                                 tmp_path):
    plan = load_plan(PROJECT_ROOT / "notebooks" / "report_plan.yml")
    page = next(p for p in plan.pages if p.stem == "live_study_tum_whole")
    assert page.requires == (Requirement.TUM_FR1_XYZ_WHOLE,) and page.grids == (Grid.FULL,)
    assert page.parameters_for(Grid.FULL)["sequence"] == WHOLE
    only = replace(plan, pages=(page,))
    options = report_build.BuildOptions(plan=plan.path, executed_dir=tmp_path / "executed", offline=True,
                                        grid=Grid.FULL)
    _, build_inputs = resolve_build_inputs(options, {Requirement.TUM_FR1_XYZ_WHOLE})
    record = report_build.run_plan(only, options, {}, {}, build_inputs)[0]
    assert record["status"] == PageStatus.SKIPPED.value
    assert record["reason"].startswith(f"{WHOLE} not available") and "offline" in record["reason"]
