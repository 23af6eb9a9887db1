"""Run keys carry the branch: one family name in two branches (``fog``) gives two runs; old folders still load."""
from __future__ import annotations

import json

import numpy as np
import pytest

from analysis.live.live_records import branch_and_condition, ground_truth_of, load_live_runs
from runners.run_paths import RunKey, iter_complete_runs, run_dir
from runners.run_record import RUN_RECORD_FILE, RunRecord, commit_run, new_staging_dir, write_trajectory
from runners.synthetic_scene import SceneConfig, write_sequence
from runners.vocabulary import CLEAN_CORRUPTION, Branch, RunnerStatus

CONFIG = SceneConfig(width=64, height=48, n_frames=12, n_boxes=4, supersample=1, seed=3)
SEQ = "yard"


def _commit(root, key: RunKey, poses: np.ndarray | None = None, status: RunnerStatus = RunnerStatus.CRASH) -> None:
    staging = new_staging_dir(run_dir(root, key))
    record = RunRecord(key=key, tracker={"name": key.tracker}, parameters={"seed": key.seed}, status=status,
                       message="by construction", inputs={"n_frames": CONFIG.n_frames})
    if poses is not None:
        record.trajectory = write_trajectory(staging, poses)
    assert commit_run(staging, run_dir(root, key), record)


def test_branch_is_a_path_component_and_round_trips(tmp_path):
    image_fog = RunKey("s", "fog", 3, "t", 0, branch="image_space")
    geometry_fog = RunKey("s", "fog", 3, "t", 0, branch=Branch.GEOMETRY_AWARE)
    assert image_fog.run_id == "seq=s/branch=image_space/corruption=fog/severity=3/tracker=t/seed=0"
    assert geometry_fog.branch == "geometry_aware" and image_fog != geometry_fog
    assert run_dir(tmp_path, image_fog) != run_dir(tmp_path, geometry_fog)
    for key in (image_fog, geometry_fog, RunKey("s", "fog", 3, "t", 0)):
        assert RunKey.from_relative_path(key.relative_path()) == key
    legacy = RunKey.from_relative_path("seq=s/corruption=none/severity=0/tracker=t/seed=1")
    assert legacy.branch == "" and legacy.corruption == CLEAN_CORRUPTION
    assert legacy.run_id == "seq=s/corruption=none/severity=0/tracker=t/seed=1"  # the old folder, unchanged


def test_bad_branches_are_refused():
    with pytest.raises(ValueError, match="not_a_branch"):
        RunKey("s", "fog", 3, "t", 0, branch="not_a_branch")
    with pytest.raises(ValueError, match="clean branch"):
        RunKey("s", "fog", 3, "t", 0, branch="clean")
    with pytest.raises(ValueError, match="clean branch"):
        RunKey("s", CLEAN_CORRUPTION, 0, "t", 0, branch="image_space")
    with pytest.raises(ValueError, match="expected 6 key=value folders"):
        RunKey.from_relative_path("seq=s/corruption=fog/severity=3/tracker=t")


def test_record_without_a_branch_in_its_key_still_loads(tmp_path):
    key = RunKey("s", "fog", 3, "t", 0)
    _commit(tmp_path, key)
    path = run_dir(tmp_path, key) / RUN_RECORD_FILE
    data = json.loads(path.read_text())
    del data["key"]["branch"]  # as written before run keys had a branch
    path.write_text(json.dumps(data))
    assert [k for k, _ in iter_complete_runs(tmp_path)] == [key]


def test_both_fogs_load_as_their_own_branch_and_legacy_folders_beside_them(tmp_path):
    sequence = write_sequence(tmp_path / SEQ, CONFIG, progress=False)
    truth = ground_truth_of(SEQ, sequence)
    runs = tmp_path / "runs"
    _commit(runs, RunKey(SEQ, "fog", 2, "flow_vo", 0, branch="image_space"), truth.data, RunnerStatus.OK)
    _commit(runs, RunKey(SEQ, "fog", 2, "flow_vo", 0, branch="geometry_aware"))
    _commit(runs, RunKey(SEQ, "fog", 2, "sparse_vo", 0))  # an old folder: no branch= component
    _commit(runs, RunKey(SEQ, CLEAN_CORRUPTION, 0, "sparse_vo", 0))  # an old clean folder: corruption=none
    table = load_live_runs(runs, {SEQ: truth}, cache=False, progress=False).set_index("run_id")
    assert table.loc[f"seq={SEQ}/branch=image_space/corruption=fog/severity=2/tracker=flow_vo/seed=0",
                     "branch"] == "image_space"
    assert table.loc[f"seq={SEQ}/branch=geometry_aware/corruption=fog/severity=2/tracker=flow_vo/seed=0",
                     "branch"] == "geometry_aware"
    assert table.loc[f"seq={SEQ}/corruption=fog/severity=2/tracker=sparse_vo/seed=0", "branch"] == "geometry_aware"
    clean = table.loc[f"seq={SEQ}/corruption=none/severity=0/tracker=sparse_vo/seed=0"]
    assert clean["branch"] == "clean" and clean["condition"] == "clean"
    assert table.loc[f"seq={SEQ}/branch=image_space/corruption=fog/severity=2/tracker=flow_vo/seed=0", "valid"]


def test_the_key_branch_wins_over_the_default():
    assert branch_and_condition("fog", {}, "image_space") == ("image_space", "fog")
    assert branch_and_condition("fog", {}) == ("geometry_aware", "fog")


def test_sweep_variants_with_a_branch_get_their_own_keys(tmp_path):
    from runners.adapters.base import TrackerSpec
    from runners.sweep import Variant, build_grid
    from runners.validation import ParameterError

    image_fog = Variant(tmp_path / "a", "s", "fog", 2, "image_space")
    geometry_fog = Variant(tmp_path / "b", "s", "fog", 2, "geometry_aware")
    grid = build_grid([image_fog, geometry_fog], [TrackerSpec("t", "embedded", {"module": "runners.trackers.sparse_vo"})], [0])
    assert [entry.key.run_id for entry in grid] == [
        "seq=s/branch=geometry_aware/corruption=fog/severity=2/tracker=t/seed=0",
        "seq=s/branch=image_space/corruption=fog/severity=2/tracker=t/seed=0"]
    assert Variant(tmp_path / "c", "s", "fog", 2).key_for("t", 0).branch == ""  # spec variants: the old layout
    with pytest.raises(ParameterError, match="variant branch must be a branch that has 'rain', got 'image_space'"):
        Variant(tmp_path / "d", "s", "rain", 2, "image_space")  # named as a spec's field, checked at the door
    with pytest.raises(ParameterError, match="variant branch"):
        Variant(tmp_path / "d", "s", "rain", 2, "weather")
