"""Live run records -> run-table rows: status mapping, evo metrics, time coverage, missing stays missing."""
from __future__ import annotations

import numpy as np
import pandas as pd
import pytest
from scipy.spatial.transform import Rotation

from analysis.archive.run_table import COLUMNS
from analysis.live.live_records import LIVE_COLUMNS, branch_and_condition, ground_truth_of, load_live_runs
from runners.atomic_io import atomic_write_text
from runners.run_paths import RunKey, run_dir
from runners.run_record import TRACKER_OUTPUT_DIR, RunRecord, commit_run, new_staging_dir, write_trajectory
from runners.synthetic_scene import SceneConfig, write_sequence
from runners.vocabulary import RunnerStatus

CONFIG = SceneConfig(width=64, height=48, n_frames=20, n_boxes=4, supersample=1, seed=1)
SEQ = "courtyard"


@pytest.fixture(scope="module")
def sequence(tmp_path_factory):
    return write_sequence(tmp_path_factory.mktemp("seq") / SEQ, CONFIG, progress=False)


def _similar_copy(gt: np.ndarray, scale: float, noise: float = 0.0, seed: int = 0) -> np.ndarray:
    """The ground truth moved by a similarity transform (what a monocular tracker may return), plus noise."""
    rotation = Rotation.from_euler("xyz", [10, -20, 35], degrees=True)
    positions = scale * rotation.apply(gt[:, 1:4]) + np.array([1.0, -2.0, 0.5])
    positions += np.random.default_rng(seed).normal(0, noise, positions.shape)
    quats = (rotation * Rotation.from_quat(gt[:, 4:8])).as_quat()
    return np.column_stack([gt[:, 0], positions, quats])


def _commit(root, key: RunKey, status: RunnerStatus, poses: np.ndarray | None = None, raw_empty: bool = False,
            parameters: dict | None = None) -> None:
    staging = new_staging_dir(run_dir(root, key))
    record = RunRecord(key=key, tracker={"name": key.tracker}, parameters={"seed": key.seed, **(parameters or {})},
                       status=status, message=f"{status.value} by construction", inputs={"n_frames": CONFIG.n_frames},
                       wall_time_s=1.5, peak_rss_bytes=1000)
    if poses is not None:
        record.trajectory = write_trajectory(staging, poses)
    if raw_empty:
        atomic_write_text(staging / TRACKER_OUTPUT_DIR / "trajectory.tum", "")
    assert commit_run(staging, run_dir(root, key), record)


@pytest.fixture(scope="module")
def table(sequence, tmp_path_factory):
    runs = tmp_path_factory.mktemp("runs")
    truth = ground_truth_of(SEQ, sequence)
    gt = truth.data
    _commit(runs, RunKey(SEQ, "none", 0, "sparse_vo", 0), RunnerStatus.OK, _similar_copy(gt, 0.1))
    _commit(runs, RunKey(SEQ, "none", 0, "flow_vo", 0), RunnerStatus.OK, _similar_copy(gt, 3.0, noise=0.05))
    _commit(runs, RunKey(SEQ, "gaussian_noise", 5, "sparse_vo", 0), RunnerStatus.EMPTY, raw_empty=True)
    _commit(runs, RunKey(SEQ, "gaussian_noise", 5, "flow_vo", 0), RunnerStatus.OK, _similar_copy(gt[:10], 2.0))
    _commit(runs, RunKey(SEQ, "fog", 3, "sparse_vo", 1), RunnerStatus.CRASH)
    _commit(runs, RunKey(SEQ, "fog", 3, "flow_vo", 1), RunnerStatus.TIMEOUT, _similar_copy(gt[:5], 1.0))
    _commit(runs, RunKey(SEQ, "rain+contrast", 2, "sparse_vo", 0), RunnerStatus.SETUP_ERROR)
    _commit(runs, RunKey(SEQ, "rain+contrast", 2, "flow_vo", 0), RunnerStatus.OK, _similar_copy(gt[[0, 19]], 1.0))
    _commit(runs, RunKey(SEQ, "snow", 1, "flow_vo", 2), RunnerStatus.KILLED_MEMORY)
    return load_live_runs(runs, {SEQ: truth}, workers=1, cache=False, progress=False).set_index("run_id")


def _row(table, corruption, severity, tracker, seed):
    return table.loc[RunKey(SEQ, corruption, severity, tracker, seed).run_id]


def test_schema_is_the_archive_run_table_plus_live_columns(table):
    assert list(table.reset_index().columns) == list(COLUMNS) + [c for c in LIVE_COLUMNS if c not in COLUMNS]
    assert len(table) == 9  # one row per complete record; cells never run have none


def test_evaluated_runs_match_evo_exactly(table):
    clean = _row(table, "none", 0, "sparse_vo", 0)
    assert clean["status"] == "OK" and clean["valid"] and clean["metric_source"] == "recomputed"
    assert clean["ape_rmse"] < 1e-6 and clean["rpe_rmse"] < 1e-6  # a similarity copy aligns perfectly
    assert (clean["n_est"], clean["n_gt"], clean["n_assoc"], clean["coverage"]) == (20, 20, 20, 1.0)
    noisy = _row(table, "none", 0, "flow_vo", 0)
    assert 0.001 < noisy["ape_rmse"] < 0.05  # 5 cm noise at scale 3 is ~1.7 cm after Sim(3) alignment
    assert (noisy["branch"], noisy["condition"], pd.isna(noisy["severity"])) == ("clean", "clean", True)


def test_status_mapping_and_validity(table):
    expected = {("gaussian_noise", 5, "sparse_vo", 0): ("EMPTY", False),
                ("fog", 3, "sparse_vo", 1): ("CRASH", False),
                ("fog", 3, "flow_vo", 1): ("KILLED", False),
                ("snow", 1, "flow_vo", 2): ("KILLED", False),
                ("rain+contrast", 2, "flow_vo", 0): ("UNASSOCIABLE", False)}
    for key, (status, valid) in expected.items():
        row = _row(table, *key)
        assert (row["status"], bool(row["valid"])) == (status, valid), key
    setup = _row(table, "rain+contrast", 2, "sparse_vo", 0)
    assert setup["status"] == "MISSING" and pd.isna(setup["valid"]) and pd.isna(setup["time_coverage"])
    assert _row(table, "fog", 3, "flow_vo", 1)["run_status"] == "TIMEOUT"
    empty = _row(table, "gaussian_noise", 5, "sparse_vo", 0)
    assert str(empty["est_path"]).endswith(f"{TRACKER_OUTPUT_DIR}/trajectory.tum") and empty["n_est"] == 0


def test_branches_and_time_coverage(table):
    assert _row(table, "fog", 3, "flow_vo", 1)["branch"] == "geometry_aware"
    assert _row(table, "gaussian_noise", 5, "flow_vo", 0)["branch"] == "image_space"
    assert _row(table, "rain+contrast", 2, "flow_vo", 0)["branch"] == "compound"
    half = _row(table, "gaussian_noise", 5, "flow_vo", 0)  # poses for frames 0-9 of 0-19
    assert half["valid"] and half["time_coverage"] == pytest.approx(9 / 19)
    assert half["tail_gap_s"] == pytest.approx(1.0) and half["longest_untracked_share"] == pytest.approx(10 / 19)
    ends = _row(table, "rain+contrast", 2, "flow_vo", 0)  # first and last frame only
    assert ends["time_coverage"] == pytest.approx(1.0) and ends["longest_gap_frames"] == pytest.approx(19.0)
    crash = _row(table, "fog", 3, "sparse_vo", 1)
    assert crash["time_coverage"] == 0.0 and crash["longest_untracked_share"] == 1.0
    assert _row(table, "none", 0, "sparse_vo", 0)["seed"] == 0 and _row(table, "snow", 1, "flow_vo", 2)["seed"] == 2


def test_branch_resolution_and_errors(sequence, tmp_path):
    assert branch_and_condition("none", {}) == ("clean", "clean")
    assert branch_and_condition("fog", {}) == ("geometry_aware", "fog")
    assert branch_and_condition("fog", {"branch": "image_space"}) == ("image_space", "fog")
    with pytest.raises(ValueError, match="unknown corruption family"):
        branch_and_condition("not_a_family", {})
    _commit(tmp_path, RunKey("other_seq", "none", 0, "sparse_vo", 0), RunnerStatus.CRASH)
    with pytest.raises(KeyError, match="other_seq"):
        load_live_runs(tmp_path, {SEQ: ground_truth_of(SEQ, sequence)}, cache=False, progress=False)
    assert load_live_runs(tmp_path / "absent", {}, progress=False).empty


def test_malformed_trajectory_has_no_verdict(sequence, tmp_path):
    truth = ground_truth_of(SEQ, sequence)
    key = RunKey(SEQ, "snow", 2, "flow_vo", 0)
    _commit(tmp_path, key, RunnerStatus.OK, _similar_copy(truth.data, 1.0))
    path = run_dir(tmp_path, key) / "trajectory.tum"
    path.write_text(path.read_text().splitlines()[0] + "\n" + path.read_text())  # a duplicated timestamp
    row = load_live_runs(tmp_path, {SEQ: truth}, cache=False, progress=False).iloc[0]
    assert row["status"] == "MALFORMED" and pd.isna(row["valid"]) and "duplicate" in row["status_message"]


def test_only_planned_runs_are_loaded(sequence, tmp_path):
    truth = ground_truth_of(SEQ, sequence)
    keep, other = RunKey(SEQ, "none", 0, "flow_vo", 0), RunKey(SEQ, "none", 0, "flow_vo", 5)
    for key in (keep, other):
        _commit(tmp_path, key, RunnerStatus.OK, _similar_copy(truth.data, 1.0))
    table = load_live_runs(tmp_path, {SEQ: truth}, cache=False, progress=False, run_ids={keep.run_id, "never/run"})
    assert table["run_id"].tolist() == [keep.run_id]
