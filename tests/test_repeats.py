"""Byte-identical repeats (same trajectory sha256 on the same input) are detected and counted once."""
from __future__ import annotations

import warnings

import numpy as np
import pytest
from test_live_records import SEQ, _similar_copy

from analysis.live.repeats import distinct_runs, distinct_seeds, mark_identical_repeats, repeat_summary
from runners.run_paths import RunKey, run_dir
from runners.run_record import RunRecord, commit_run, new_staging_dir, write_trajectory
from runners.vocabulary import RunnerStatus


def _commit(root, key: RunKey, poses: np.ndarray, input_dir: str, *, deterministic: bool | None = True,
            status: RunnerStatus = RunnerStatus.OK) -> None:
    staging = new_staging_dir(run_dir(root, key))
    record = RunRecord(key=key, tracker={"name": key.tracker, "deterministic": deterministic},
                       parameters={"seed": key.seed}, status=status, message="",
                       inputs={"n_frames": len(poses), "sequence_dir": input_dir})
    record.trajectory = write_trajectory(staging, poses) if len(poses) else None
    if not len(poses):  # an EMPTY run: the tracker's own 0-byte trajectory, as ORB-SLAM3 leaves it
        (staging / "tracker_output").mkdir()
        (staging / "tracker_output" / "trajectory.tum").write_bytes(b"")
    assert commit_run(staging, run_dir(root, key), record)


@pytest.fixture(scope="module")
def table(tmp_path_factory):
    from analysis.live.live_records import ground_truth_of, load_live_runs
    from runners.synthetic_scene import SceneConfig, write_sequence

    root = tmp_path_factory.mktemp("repeats")
    config = SceneConfig(width=64, height=48, n_frames=20, n_boxes=4, supersample=1, seed=1)
    base = write_sequence(root / SEQ, config, progress=False)
    truth = ground_truth_of(SEQ, base)
    for seed in (0, 1, 2):  # a deterministic tracker: the same bytes for every seed on one input folder
        _commit(root / "runs", RunKey(SEQ, "none", 0, "sparse_vo", seed), _similar_copy(truth.data, 0.5), str(base))
    for seed, noise_seed in ((0, 0), (1, 0), (2, 2)):  # seeds 0 and 1 identical, seed 2 different
        _commit(root / "runs", RunKey(SEQ, "none", 0, "flow_vo", seed),
                _similar_copy(truth.data, 1.0, noise=0.01, seed=noise_seed), str(base))
    for seed in (0, 1):  # a stochastic corruption: each seed its own input folder, identical bytes are no repeat
        _commit(root / "runs", RunKey(SEQ, "fog", 3, "sparse_vo", seed), _similar_copy(truth.data, 0.5),
                str(root / f"fog_repeat{seed}"))
    for seed in (0, 1):  # a multi-threaded tracker, EMPTY twice: byte-identical empty files, still two attempts
        _commit(root / "runs", RunKey(SEQ, "none", 0, "orbslam3", seed), np.empty((0, 8)), str(base),
                deterministic=False, status=RunnerStatus.EMPTY)
    for seed in (0, 1):  # a record that does not say (written before adapters declared it): never collapsed
        _commit(root / "runs", RunKey(SEQ, "none", 0, "old_vo", seed), _similar_copy(truth.data, 0.5), str(base),
                deterministic=None)
    return load_live_runs(root / "runs", {SEQ: truth}, cache=False, progress=False)


def test_identical_repeats_are_marked_against_the_lowest_seed(table):
    marked = mark_identical_repeats(table).set_index("run_id")
    key = lambda tracker, seed, corruption="none", sev=0: RunKey(SEQ, corruption, sev, tracker, seed).run_id  # noqa: E731
    assert marked.loc[key("sparse_vo", 1), "repeat_of"] == key("sparse_vo", 0)
    assert marked.loc[key("sparse_vo", 2), "repeat_of"] == key("sparse_vo", 0)
    assert marked.loc[key("flow_vo", 1), "repeat_of"] == key("flow_vo", 0)
    assert marked[["repeat_of"]].loc[[key("flow_vo", 0), key("flow_vo", 2), key("sparse_vo", 0, "fog", 3),
                                      key("sparse_vo", 1, "fog", 3)]].isna().all().all()
    assert len(distinct_runs(table)) == len(table) - 3
    assert marked.loc[[key("orbslam3", 1), key("old_vo", 1)], "repeat_of"].isna().all()  # not declared deterministic


def test_rate_and_verdict_tables_count_the_same_attempts(table):
    """Two identical EMPTY runs of a non-deterministic tracker: two attempts in the rate and the verdict table."""
    from analysis.core.degeneracy import verdict_counts
    from analysis.live.live_figures import live_page_data

    data = live_page_data(table, "sparse_vo", "flow_vo", n_boot=20)
    rates = data.rates.set_index(["branch", "method"])
    verdicts = verdict_counts(data.table).set_index(["branch", "method"])
    assert rates.loc[("clean", "orbslam3"), "n_attempts"] == 2 == verdicts.loc[("clean", "orbslam3"), "failed"]
    for cell in rates.index:
        assert rates.loc[cell, "n_attempts"] == verdicts.loc[cell, ["tracked", "drifted", "degenerate", "failed",
                                                                   "no verdict"]].sum()


def test_bootstrap_resamples_only_seeds_that_vary(table):
    seeds = distinct_seeds(table, ("sparse_vo", "flow_vo"))
    clean = seeds[seeds["condition"] == "clean"]
    assert sorted(set(clean["seed"])) == [0, 2]  # seed 1 repeats seed 0 for both trackers
    summary = repeat_summary(table).set_index(["branch", "method"])
    assert summary.loc[("clean", "sparse_vo"), ["n_runs", "n_identical_repeats", "n_distinct"]].tolist() == [3, 2, 1]
    assert summary.loc[("geometry_aware", "sparse_vo"), "n_identical_repeats"] == 0


def test_live_page_counts_repeats_once(table):
    from analysis.live.live_figures import findings_markdown, live_page_data

    data = live_page_data(table, "sparse_vo", "flow_vo", n_boot=50)
    rates = data.rates.set_index(["branch", "method"])
    assert rates.loc[("clean", "sparse_vo"), "n_attempts"] == 1 and rates.loc[("clean", "flow_vo"), "n_attempts"] == 2
    assert "3 of 12 runs are byte-identical repeats" in findings_markdown(data)


def test_per_tracker_figures_draw_every_tracker_the_tables_list(table):
    """The rate and coverage panels show each tracker of the rate table (pair first), not only the compared pair."""
    import matplotlib.pyplot as plt

    from analysis.live.live_figures import figure_coverage, figure_failure, live_page_data, page_methods

    data = live_page_data(table, "sparse_vo", "flow_vo", n_boot=20)
    listed = set(data.rates["method"])
    assert page_methods(data)[:2] == ["sparse_vo", "flow_vo"] and set(page_methods(data)) == listed
    assert len(listed) > 2  # the fixture has trackers outside the pair
    import evo.tools.plot  # noqa: F401  (its import makes constrained layout the default, as on the pages)
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        fig = figure_failure(data)
        fig.canvas.draw()
    assert not [w for w in caught if "layout" in str(w.message)]  # no layout-engine warning in a page's output
    assert {t.get_text() for t in fig.axes[2].get_legend().get_texts()} == listed  # the panels' one legend
    assert len(fig.axes[0].patches) == len(listed) * len(set(data.rates["branch"]))  # a bar per tracker and branch
    valid = data.table[data.table["valid"].astype("boolean").fillna(False).astype(bool)]
    drawn = sum(len(c.get_offsets()) for c in fig.axes[1].collections)
    assert drawn == valid["ape_rmse"].notna().sum() > 0  # every valid run of every tracker is a point
    plt.close(fig)
    fig = figure_coverage(data)
    assert {t.get_text() for t in fig.axes[1].get_legend().get_texts()} == listed
    assert sum(len(c.get_offsets()) for c in fig.axes[0].collections) == data.table["time_coverage"].notna().sum()
    plt.close(fig)
