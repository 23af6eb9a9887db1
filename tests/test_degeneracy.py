"""The calibrated verdict: failed, degenerate (no better than the sequence's null), drifted, tracked.

Every estimate is built here from a ground truth (the official KITTI poses where ``../shared`` has them, else
a generated drive) and evaluated like a run; no test is tuned to a threshold's value: each case is one the
verdict must get right whatever the sequence, its length or the threshold's exact default.
"""
from __future__ import annotations

import numpy as np
import pandas as pd
import pytest
from evo.core.trajectory import PoseTrajectory3D
from scipy.spatial.transform import Rotation
from test_live_records import SEQ, _commit, _similar_copy  # noqa: F401 (the live-record fixtures' helpers)

from analysis.core import null_model
from analysis.core.convention import convention_from
from analysis.core.degeneracy import (
    DEGENERACY_COLUMNS,
    RunVerdict,
    VerdictThresholds,
    degenerate_summary,
    informative_only,
    no_information_ape,
    segment_lengths,
    verdict_counts,
    verdicts,
)
from analysis.core.evaluate import evaluate_pair
from analysis.core.null_model import NULL_COLUMNS, attach_nulls, compute_null
from runners.trajectory_io import trajectory_from_array


def trajectory(positions: np.ndarray, stamps: np.ndarray | None = None) -> PoseTrajectory3D:
    stamps = np.arange(len(positions)) * 0.1 if stamps is None else stamps
    quats = np.tile([1.0, 0.0, 0.0, 0.0], (len(positions), 1))
    return PoseTrajectory3D(positions_xyz=np.asarray(positions, float), orientations_quat_wxyz=quats, timestamps=stamps)


def drive(n: int = 90) -> np.ndarray:
    """A curved drive of ~40 m (x forward, y left), z flat."""
    s = np.linspace(0, 1, n)
    return np.column_stack([40 * s, 10 * np.sin(3 * s), 0.5 * np.cos(5 * s)])


def tum_rows(positions: np.ndarray, stamps: np.ndarray | None = None) -> np.ndarray:
    """TUM rows whose orientation follows the direction of travel (yaw), as a vehicle's does."""
    stamps = np.arange(len(positions)) * 0.1 if stamps is None else stamps
    heading = np.gradient(positions[:, :2], axis=0)
    yaw = np.unwrap(np.arctan2(heading[:, 1], heading[:, 0]))
    return np.column_stack([stamps, positions, Rotation.from_euler("z", yaw[:, None]).as_quat()])


@pytest.fixture(scope="module")
def kitti00(shared) -> np.ndarray:
    """KITTI 00's official ground truth as TUM rows (10 Hz stamps), x-z plane as the ground."""
    from analysis.archive.ground_truth import kitti_poses_to_tum, read_kitti_poses

    poses = read_kitti_poses(shared / "kitti_odometry_poses" / "00.txt")
    return kitti_poses_to_tum(poses, np.arange(len(poses)) * 0.1)


def judged(gt: np.ndarray, est_positions: np.ndarray, thresholds: VerdictThresholds = VerdictThresholds(),
           n_draws: int = 200) -> tuple[str, dict]:
    """Evaluate an estimate against ``gt`` like a run, attach the sequence's null, and judge it."""
    result = evaluate_pair(trajectory_from_array(gt), trajectory(est_positions, gt[:, 0]))
    row = {"run_id": "r", "sequence": "s", "valid": True, **{k: result[k] for k in
           ("ape_ratio", "scale_drift", "t_first", "t_last", "local_drift_pct")}}
    table = attach_nulls(pd.DataFrame([row]).astype({"valid": "boolean"}), {"s": gt}, n_draws=n_draws)  # cached per span
    return verdicts(table, thresholds).iloc[0], table.iloc[0].to_dict()


def heading_drift(positions: np.ndarray, total_deg: float) -> np.ndarray:
    """The same steps, each turned by a heading error that grows linearly to ``total_deg`` at the end."""
    steps = np.diff(positions, axis=0)
    angles = np.radians(np.linspace(0, total_deg, len(steps)))
    turned = np.column_stack([np.cos(angles) * steps[:, 0] - np.sin(angles) * steps[:, 2], steps[:, 1],
                              np.sin(angles) * steps[:, 0] + np.cos(angles) * steps[:, 2]])  # about KITTI's y (up)
    return np.vstack([positions[:1], positions[0] + np.cumsum(turned, axis=0)])


def scale_growth(positions: np.ndarray, factor: float) -> np.ndarray:
    steps = np.diff(positions, axis=0) * np.geomspace(1, factor, len(positions) - 1)[:, None]
    return np.vstack([positions[:1], positions[0] + np.cumsum(steps, axis=0)])


def noisy(positions: np.ndarray, sigma: float, seed: int = 0) -> np.ndarray:
    return positions + np.random.default_rng(seed).normal(0, sigma, positions.shape)


# --- the measures ---------------------------------------------------------------------------------------------


def test_no_information_ape_is_the_ape_of_a_constant_estimate():
    gt = drive()
    expected = np.sqrt(np.mean(np.sum((gt - gt.mean(axis=0)) ** 2, axis=1)))
    assert no_information_ape(gt) == pytest.approx(expected)
    blob = np.random.default_rng(0).normal(0, 1e-6, gt.shape)
    result = evaluate_pair(trajectory(gt), trajectory(blob))
    assert result["ape_noinfo"] == pytest.approx(expected)
    assert result["ape_rmse"] <= expected * (1 + 1e-9) and result["ape_ratio"] > 0.99


def test_a_similarity_copy_has_no_scale_drift_and_no_local_error():
    gt = tum_rows(drive())
    turn = Rotation.from_euler("z", 30, degrees=True)
    est = np.column_stack([gt[:, 0], 0.2 * turn.apply(gt[:, 1:4]) + 5.0, (turn * Rotation.from_quat(gt[:, 4:])).as_quat()])
    result = evaluate_pair(trajectory_from_array(gt), trajectory_from_array(est))
    assert result["ape_ratio"] < 1e-9 and result["local_drift_pct"] < 1e-6
    assert result["scale_drift"] == pytest.approx(1.0)
    assert result["path_length_m"] == pytest.approx(np.sum(np.linalg.norm(np.diff(gt[:, 1:4], axis=0), axis=1)))


def test_local_drift_grows_with_a_heading_drift_that_the_global_ratio_hides_less():
    """Locally consistent but globally off: a slow heading drift has a small local error per metre."""
    gt = tum_rows(drive(200))
    drifted = tum_rows(heading_drift(gt[:, [1, 3, 2]], 45.0)[:, [0, 2, 1]])  # turn about z (up in this drive)
    worse = tum_rows(noisy(gt[:, 1:4], 0.5))
    slow, jitter = (evaluate_pair(trajectory_from_array(gt), trajectory_from_array(e)) for e in (drifted, worse))
    assert slow["local_drift_pct"] < jitter["local_drift_pct"]


def test_unassociable_pair_has_the_columns_as_nan():
    result = evaluate_pair(trajectory(drive(10)), trajectory(drive(10), np.arange(10) + 100.0))
    assert not result["associable"] and all(np.isnan(result[c]) for c in DEGENERACY_COLUMNS)


def test_segment_lengths_are_kittis_on_long_routes_and_fractions_on_short_ones():
    assert segment_lengths(3700.0) == (100, 200, 300, 400, 500, 600, 700, 800)
    assert segment_lengths(394.0) == (100, 200, 300)
    assert segment_lengths(40.0) == pytest.approx((4, 8, 12, 16, 20))
    assert segment_lengths(0.0) == ()


def test_the_null_is_evaluated_like_a_run():
    """A null estimate's ratio from the stacked-array path equals evo's evaluation of the same positions."""
    gt = tum_rows(drive(120))
    rng = np.random.default_rng(3)
    route = null_model.Route.of(gt)
    for name, make in null_model.GENERATORS.items():
        positions = make(route, rng)
        expected = evaluate_pair(trajectory_from_array(gt), trajectory(positions, gt[:, 0]))["ape_ratio"]
        if name is not null_model.NullEstimate.STRAIGHT_LINE:  # evo's Umeyama refuses a collinear estimate
            assert null_model.estimate_ratio(gt, gt[:, 0], positions) == pytest.approx(expected, rel=1e-9)


def test_the_null_is_seeded_and_cached_by_the_ground_truth(tmp_path):
    gt = tum_rows(drive(60))
    first = null_model.null_model("s", gt, n_draws=20, cache_root=tmp_path)
    assert null_model.null_model("s", gt, n_draws=20, cache_root=tmp_path) == first
    assert len(list(tmp_path.iterdir())) == 1
    other = gt.copy()
    other[:, 1] *= 1.5
    assert null_model.null_model("s", other, n_draws=20, cache_root=tmp_path).fingerprint != first.fingerprint
    assert len(list(tmp_path.iterdir())) == 2
    assert compute_null("s", gt, n_draws=20, seed=1).draws != first.draws


def test_a_null_is_shared_across_tolerances_only_while_the_ground_truths_stamps_make_it_so(tmp_path):
    """The null's estimates carry the ground truth's own stamps: with increasing stamps every tolerance pairs
    each with itself, so a null computed at 0.01 s is the one at 0.05 s (read back, not recomputed); with a
    repeated stamp the tolerance can change the pairs, and it stays in the key."""
    gt = tum_rows(drive(60))
    tight = null_model.null_model("s", gt, n_draws=20, cache_root=tmp_path)
    loose = null_model.null_model("s", gt, {"max_diff": 0.05}, n_draws=20, cache_root=tmp_path)
    assert loose == tight and len(list(tmp_path.iterdir())) == 1
    assert compute_null("s", gt, convention_from(max_diff=0.05), n_draws=20) == tight
    repeated = gt.copy()
    repeated[1, 0] = repeated[0, 0]
    null_model.null_model("r", repeated, n_draws=20, cache_root=tmp_path)
    null_model.null_model("r", repeated, {"max_diff": 0.05}, n_draws=20, cache_root=tmp_path)
    assert len(list(tmp_path.glob("r--*"))) == 2


def test_shuffled_steps_keep_the_routes_own_step_lengths():
    gt = tum_rows(drive(80))
    positions = null_model._shuffled_steps(null_model.Route.of(gt), np.random.default_rng(0))
    ours = np.sort(np.linalg.norm(np.diff(positions, axis=0), axis=1))
    true = np.sort(np.linalg.norm(np.diff(gt[:, 1:4], axis=0), axis=1))
    assert ours == pytest.approx(true, rel=1e-9)


# --- the verdict on KITTI 00's ground truth ------------------------------------------------------------------------


def test_the_truth_with_small_noise_is_tracked(kitti00):
    verdict, row = judged(kitti00, noisy(kitti00[:, 1:4], 0.5))
    assert verdict == RunVerdict.TRACKED.value and row["null_share"] == 0


@pytest.mark.parametrize("make", [lambda p: heading_drift(p, 90.0), lambda p: scale_growth(p, 5.0)],
                         ids=["90-degree-heading-drift", "x5-scale-growth"])
def test_the_true_shape_with_heavy_drift_is_drifted_not_degenerate(kitti00, make):
    verdict, row = judged(kitti00, make(kitti00[:, 1:4]))
    assert verdict == RunVerdict.DRIFTED.value, row
    assert row["ape_ratio"] < row["null_q01"]  # informative: below the null, whatever the fixed 0.5 line said


@pytest.mark.parametrize("kind", ["random-walk", "shuffled-turns"])
@pytest.mark.parametrize("seed", [101, 102, 103])
def test_estimates_without_information_are_degenerate(kitti00, kind, seed):
    """Built here independently of the null's own code and seeds: plausible motion with no knowledge of the route."""
    rng = np.random.default_rng(seed)
    positions = kitti00[:, 1:4]
    lengths = np.linalg.norm(np.diff(positions, axis=0), axis=1)
    if kind == "random-walk":  # the true step lengths, each in a random direction on KITTI's ground plane (x-z)
        angle = rng.uniform(0, 2 * np.pi, len(lengths))
        steps = np.column_stack([np.cos(angle), np.zeros_like(angle), np.sin(angle)]) * lengths[:, None]
    else:  # the route's own heading changes and step lengths, in shuffled order, driven on the ground plane
        heading = np.unwrap(np.arctan2(np.diff(positions[:, 2]), np.diff(positions[:, 0])))
        turns = rng.permutation(np.diff(heading, prepend=heading[0]))
        angle = heading[0] + np.cumsum(turns)
        steps = np.column_stack([np.cos(angle), np.zeros_like(angle), np.sin(angle)]) * rng.permutation(lengths)[:, None]
    est = np.vstack([positions[:1], positions[0] + np.cumsum(steps, axis=0)])
    verdict, row = judged(kitti00, est)
    assert verdict == RunVerdict.DEGENERATE.value, row


def test_on_a_short_head_a_ratio_below_half_that_the_null_reaches_is_degenerate(kitti00):
    """The fixed 0.5 line's failure: on a short stretch a null draw scores well under 0.5."""
    head = kitti00[:300]
    null = compute_null("head", head, n_draws=200)
    draw = null_model._shuffled_steps(null_model.Route.of(head), np.random.default_rng(11))
    verdict, row = judged(head, draw)
    assert row["ape_ratio"] < 0.5 and null.quantile(0.5) < 0.5
    assert verdict == RunVerdict.DEGENERATE.value


@pytest.mark.parametrize("fraction", [0.1, 0.3, 1.0])
def test_verdicts_keep_their_meaning_when_the_sequence_is_cut(kitti00, fraction):
    gt = kitti00[: int(len(kitti00) * fraction)]
    extent = no_information_ape(gt[:, 1:4])
    assert judged(gt, noisy(gt[:, 1:4], 0.005 * extent))[0] == RunVerdict.TRACKED.value
    # a straight line at constant speed (with a millimetre of jitter: evo cannot align an exactly collinear one)
    along = gt[:, 0] - gt[0, 0]
    line = noisy(np.column_stack([along, np.zeros_like(along), np.zeros_like(along)]), 1e-3)
    assert judged(gt, line)[0] == RunVerdict.DEGENERATE.value
    assert judged(gt, gt[::-1, 1:4].copy())[0] == RunVerdict.DEGENERATE.value


def test_on_a_route_that_revisits_itself_a_close_estimate_is_informative():
    """The null must know nothing about the route. The route played backwards (once among the trivial estimates) is
    made of the true positions: on the long page's figure-eight it lands near the right place at every stamp
    (ratio ~0.004), and called runs a few decimetres off over 90 m degenerate."""
    from runners.synthetic_scene import SceneConfig, groundtruth_rows

    rows = np.array(groundtruth_rows(SceneConfig(width=320, height=240, n_frames=600, seed=0, route="figure_eight")))
    gt = np.column_stack([rows[:, 0] * 1e-9, rows[:, 1:]])
    backwards = judged(gt, gt[::-1, 1:4].copy())[1]["ape_ratio"]
    assert backwards < 0.02  # the route's own positions played backwards: nearly exact on this route
    close = noisy(heading_drift(gt[:, 1:4], 3.0), 0.01)  # a small heading drift, a centimetre of noise
    verdict, row = judged(gt, close)
    assert backwards < row["ape_ratio"] < row["null_q01"], row
    assert verdict == RunVerdict.TRACKED.value, row


def test_a_runaway_scale_is_degenerate_even_with_a_good_ratio():
    gt = tum_rows(drive(120))
    verdict, row = judged(gt, scale_growth(gt[:, 1:4], 1e3), n_draws=50)
    assert max(row["scale_drift"], 1 / row["scale_drift"]) > 10 and verdict == RunVerdict.DEGENERATE.value


# --- tables ------------------------------------------------------------------------------------------------------


def _table(ratios, shares, valid=None):
    n = len(ratios)
    return pd.DataFrame({"group": "g", "branch": "b", "method": "m", "status": "OK",
                         "valid": pd.array(valid if valid is not None else [True] * n, dtype="boolean"),
                         "ape_rmse": ratios, "ape_ratio": ratios, "scale_drift": [1.0] * n,
                         "null_share": shares, "null_trivial_min": [0.9] * n, "null_q01": [0.8] * n})


def test_verdicts_follow_validity_the_null_and_thresholds():
    table = _table([0.05, 0.5, 0.85, np.nan, 0.3], [0.0, 0.0, 0.3, np.nan, np.nan],
                   valid=[True, True, True, False, True])
    assert verdicts(table).tolist()[:4] == ["tracked", "drifted", "degenerate", "failed"]
    assert pd.isna(verdicts(table).iloc[4])  # valid, but no null to compare with: no verdict (never imputed)
    assert verdicts(table, VerdictThresholds(drift_ape_ratio=0.6)).tolist()[1] == "tracked"
    assert verdicts(table, VerdictThresholds(null_quantile=0.4)).tolist()[2] != "degenerate"
    with pytest.raises(ValueError):
        VerdictThresholds(max_scale_drift=0.5)


def test_set_aside_keeps_drifted_runs_and_drops_degenerate_ones():
    table = _table([0.05, 0.5, 0.85], [0.0, 0.0, 0.3])
    summary = degenerate_summary(table).iloc[0]
    assert (summary["n_valid"], summary["n_degenerate"], summary["n_drifted"]) == (3, 1, 1)
    aside = informative_only(table)
    assert aside["valid"].tolist() == [True, True, False] and aside["status"].tolist() == table["status"].tolist()


def test_verdict_counts_list_every_verdict():
    counts = verdict_counts(_table([0.05, 0.5, 0.85, np.nan], [0.0, 0.0, 0.3, np.nan],
                                   valid=[True, True, True, False])).set_index("method")
    assert counts.loc["m", ["tracked", "drifted", "degenerate", "failed", "no verdict"]].tolist() == [1, 1, 1, 1, 0]


def test_live_rows_carry_the_measures_the_null_and_the_verdict(tmp_path):
    from analysis.live.live_records import ground_truth_of, load_live_runs
    from runners.run_paths import RunKey
    from runners.synthetic_scene import SceneConfig, write_sequence
    from runners.vocabulary import RunnerStatus

    config = SceneConfig(width=64, height=48, n_frames=30, n_boxes=4, supersample=1, seed=1)
    truth = ground_truth_of(SEQ, write_sequence(tmp_path / SEQ, config, progress=False))
    good = _similar_copy(truth.data, 0.5)
    blob = good.copy()
    blob[:, 1:4] = np.random.default_rng(1).normal(0, 1e-3, blob[:, 1:4].shape)
    _commit(tmp_path / "runs", RunKey(SEQ, "none", 0, "flow_vo", 0), RunnerStatus.OK, good)
    _commit(tmp_path / "runs", RunKey(SEQ, "none", 0, "sparse_vo", 0), RunnerStatus.OK, blob)
    _commit(tmp_path / "runs", RunKey(SEQ, "fog", 3, "sparse_vo", 0), RunnerStatus.CRASH)
    table = load_live_runs(tmp_path / "runs", {SEQ: truth}, cache=False, progress=False).set_index("method")
    clean = table[table["condition"] == "clean"]
    assert clean.loc["flow_vo", "verdict"] == "tracked" and clean.loc["flow_vo", "ape_ratio"] < 1e-6
    assert clean.loc["sparse_vo", "verdict"] == "degenerate" and clean.loc["sparse_vo", "ape_ratio"] > 0.9
    assert bool(clean.loc["sparse_vo", "valid"])  # valid by the paper's rule, named degenerate beside it
    assert table[table["condition"] == "fog"]["verdict"].tolist() == ["failed"]
    assert clean[list(NULL_COLUMNS)].notna().all().all() and clean["null_q01"].nunique() == 1


def test_cached_records_carry_the_measures_and_are_keyed_by_the_degeneracy_code(tmp_path):
    """Records written before these measures existed have another key (code version): they are recomputed."""
    from analysis.core import evaluate
    from analysis.core.evaluate import EvalTask, evaluate_runs

    assert "analysis/core/degeneracy.py" in evaluate._EVAL_MODULES
    gt = drive(30)
    rows = np.column_stack([np.arange(30) * 0.1, 2.0 * gt, np.tile([0, 0, 0, 1.0], (30, 1))])
    est = tmp_path / "est.tum"
    np.savetxt(est, rows, fmt="%.9f")
    gt_rows = np.column_stack([np.arange(30) * 0.1, gt, np.tile([0, 0, 0, 1.0], (30, 1))])
    task = EvalTask("run", str(est), "sha", "gt", "fp")
    record = evaluate_runs([task], {"gt": gt_rows}, workers=1, cache_root=tmp_path / "cache", progress=False)["run"]
    assert all(name in record["metrics"] for name in DEGENERACY_COLUMNS)
    assert record["metrics"]["scale_drift"] == pytest.approx(1.0) and record["code_version"] == evaluate.code_version()
