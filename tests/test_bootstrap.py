"""Seed bootstrap on synthetic run tables whose answers are known."""
from __future__ import annotations

import numpy as np
import pandas as pd
import pytest

from analysis.live.bootstrap import (
    delta_intervals,
    resample_cells,
    rho_intervals,
    seed_aggregated_table,
    win_count_intervals,
)

METHODS = ("sparse_vo", "flow_vo")


def _table(values: dict[tuple[str, str, int, str], list[float | None]]) -> pd.DataFrame:
    """Rows from {(branch, condition, severity, method): per-seed APE (None = invalid run)}."""
    rows = []
    for (branch, condition, severity, method), apes in values.items():
        for seed, ape in enumerate(apes):
            rows.append({"branch": branch, "condition": condition, "severity": severity, "sequence": "synthetic",
                         "method": method, "seed": seed, "valid": ape is not None,
                         "status": "OK" if ape is not None else "EMPTY",
                         "ape_rmse": np.nan if ape is None else float(ape)})
    return pd.DataFrame(rows)


def test_identical_seeds_give_a_degenerate_interval():
    table = _table({("image_space", "fog", 1, "sparse_vo"): [3.0] * 4, ("image_space", "fog", 1, "flow_vo"): [1.0] * 4})
    boot = resample_cells(table, METHODS, n_boot=200)
    delta = delta_intervals(boot, *METHODS).iloc[0]
    assert delta["delta"] == delta["delta_ci_low"] == delta["delta_ci_high"] == 2.0
    assert delta["share_b_better"] == 1.0


def test_interval_of_a_mean_matches_the_normal_theory():
    rng = np.random.default_rng(1)
    sample = rng.normal(10.0, 2.0, size=400)
    table = _table({("image_space", "noise", 1, "sparse_vo"): list(sample),
                    ("image_space", "noise", 1, "flow_vo"): [0.0] * 400})
    delta = delta_intervals(resample_cells(table, METHODS, n_boot=4000, rng_seed=5), *METHODS).iloc[0]
    half_width = 1.96 * sample.std(ddof=1) / np.sqrt(len(sample))
    assert delta["delta"] == pytest.approx(sample.mean())
    assert delta["delta_ci_high"] - delta["delta_ci_low"] == pytest.approx(2 * half_width, rel=0.1)
    assert delta["delta_ci_low"] < sample.mean() < delta["delta_ci_high"]


def test_two_seed_bootstrap_distribution_is_exact():
    """Seeds {0, 1}: replicate means are 0, 0.5, 1 with probabilities 1/4, 1/2, 1/4."""
    table = _table({("compound", "rain+contrast", 2, "sparse_vo"): [0.0, 1.0],
                    ("compound", "rain+contrast", 2, "flow_vo"): [0.0, 0.0]})
    boot = resample_cells(table, METHODS, n_boot=20000, rng_seed=3)
    reps = boot.replicates[:, 0, 0]
    assert np.mean(reps == 0.5) == pytest.approx(0.5, abs=0.02)
    assert np.mean(reps == 0.0) == pytest.approx(0.25, abs=0.02)
    delta = delta_intervals(boot, *METHODS).iloc[0]
    assert (delta["delta_ci_low"], delta["delta_ci_high"]) == (0.0, 1.0)
    assert delta["share_b_better"] == pytest.approx(0.75, abs=0.02)


def test_pairing_by_seed_cancels_common_noise():
    rng = np.random.default_rng(2)
    common = rng.normal(50.0, 20.0, size=6)  # the corrupted input of each seed shifts both trackers alike
    table = _table({("geometry_aware", "rain", 3, "sparse_vo"): list(common + 5.0),
                    ("geometry_aware", "rain", 3, "flow_vo"): list(common)})
    delta = delta_intervals(resample_cells(table, METHODS, n_boot=500), *METHODS).iloc[0]
    assert delta["delta_ci_low"] == pytest.approx(5.0) and delta["delta_ci_high"] == pytest.approx(5.0)


def test_invalid_seeds_are_excluded_not_imputed():
    table = _table({("image_space", "snow", 5, "sparse_vo"): [None, None, 4.0],
                    ("image_space", "snow", 5, "flow_vo"): [2.0, 2.0, 2.0],
                    ("image_space", "snow", 4, "sparse_vo"): [None, None, None],
                    ("image_space", "snow", 4, "flow_vo"): [1.0, 1.0, 1.0]})
    boot = resample_cells(table, METHODS, n_boot=3000, rng_seed=0)
    delta = delta_intervals(boot, *METHODS)
    assert delta["severity"].tolist() == [5]  # severity 4 has no valid sparse_vo seed: unpaired
    row = delta.iloc[0]
    assert row["value_a"] == 4.0 and row["n_valid_a"] == 1 and row["delta"] == 2.0
    # a replicate drawing only the two invalid seeds leaves the cell unpaired: (2/3)^3 of replicates
    sparse_reps = boot.replicates[:, list(boot.cells["severity"]).index(5), 0]
    assert np.mean(np.isnan(sparse_reps)) == pytest.approx((2 / 3) ** 3, abs=0.03)
    wins = win_count_intervals(boot, *METHODS).iloc[0]
    assert (wins["n_paired"], wins["wins_b"]) == (1, 1)
    assert (wins["n_paired_ci_low"], wins["n_paired_ci_high"]) == (0.0, 1.0)


def test_win_counts_certain_and_uncertain_cells():
    rng = np.random.default_rng(4)
    values = {}
    for severity in range(1, 6):  # flow_vo clearly better at every severity of fog
        values[("geometry_aware", "fog", severity, "sparse_vo")] = list(20 + rng.normal(0, 0.5, 5))
        values[("geometry_aware", "fog", severity, "flow_vo")] = list(10 + rng.normal(0, 0.5, 5))
    values[("image_space", "contrast", 1, "sparse_vo")] = [1.0, 3.0, 1.0, 3.0]  # a coin flip
    values[("image_space", "contrast", 1, "flow_vo")] = [3.0, 1.0, 3.0, 1.0]
    wins = win_count_intervals(resample_cells(_table(values), METHODS, n_boot=2000), *METHODS).set_index("branch")
    fog = wins.loc["geometry_aware"]
    assert (fog["n_paired"], fog["wins_b"], fog["wins_b_ci_low"], fog["wins_b_ci_high"]) == (5, 5, 5.0, 5.0)
    contrast = wins.loc["image_space"]
    assert contrast["ties"] == 1 and contrast["wins_a_ci_low"] == 0.0 and contrast["wins_a_ci_high"] == 1.0


def test_rho_intervals_for_monotone_and_noisy_curves():
    rng = np.random.default_rng(7)
    values = {}
    for severity in range(1, 6):
        for method, slope in (("sparse_vo", 1.0), ("flow_vo", -1.0)):
            values[("geometry_aware", "rain", severity, method)] = list(10 * severity + rng.normal(0, 0.1, 3))
            values[("compound", "rain+contrast", severity, method)] = list(10 * slope * severity + rng.normal(0, 0.1, 3))
            values[("geometry_aware", "fog", severity, method)] = list(rng.normal(0, 1, 3))
            values[("compound", "fog+contrast", severity, method)] = list(rng.normal(0, 1, 3))
    boot = resample_cells(_table(values), METHODS, n_boot=300, rng_seed=11)
    rho = rho_intervals(boot, {"rain": "rain+contrast", "fog": "fog+contrast"}).set_index(["method", "geometry_condition"])
    assert rho.loc[("sparse_vo", "rain"), ["rho", "rho_ci_low", "rho_ci_high"]].tolist() == pytest.approx([1, 1, 1])
    assert rho.loc[("flow_vo", "rain"), ["rho", "rho_ci_high"]].tolist() == pytest.approx([-1, -1])
    fog = rho.loc[("sparse_vo", "fog")]
    assert fog["n_severities"] == 5 and fog["rho_ci_high"] - fog["rho_ci_low"] > 0.5


def test_rho_needs_three_common_severities():
    values = {("geometry_aware", "rain", s, "sparse_vo"): [float(s)] for s in (1, 2)}
    values.update({("compound", "rain+contrast", s, "sparse_vo"): [float(s)] for s in (1, 2)})
    rho = rho_intervals(resample_cells(_table(values), METHODS, n_boot=10), {"rain": "rain+contrast"})
    assert rho.set_index("method").loc["sparse_vo", "n_severities"] == 2
    assert np.isnan(rho.set_index("method").loc["sparse_vo", "rho"])


def test_deterministic_given_the_rng_seed():
    rng = np.random.default_rng(0)
    table = _table({("image_space", "blur", 1, m): list(rng.normal(5, 1, 4)) for m in METHODS})
    first = resample_cells(table, METHODS, n_boot=100, rng_seed=9).replicates
    assert np.array_equal(first, resample_cells(table, METHODS, n_boot=100, rng_seed=9).replicates)
    assert not np.array_equal(first, resample_cells(table, METHODS, n_boot=100, rng_seed=10).replicates)


def test_seed_aggregated_table_and_errors():
    table = _table({("image_space", "snow", 5, "sparse_vo"): [None, 3.0, 5.0],
                    ("image_space", "snow", 5, "flow_vo"): [None, None, None]})
    agg = seed_aggregated_table(table).set_index("method")
    assert agg.loc["sparse_vo", "ape_rmse"] == 4.0 and agg.loc["sparse_vo", "n_valid_seeds"] == 2
    assert not agg.loc["flow_vo", "valid"] and np.isnan(agg.loc["flow_vo", "ape_rmse"])
    assert agg.loc["flow_vo", "status"] == "EMPTY" and agg.loc["sparse_vo", "status"] == "OK"
    with pytest.raises(ValueError, match="several rows"):
        resample_cells(pd.concat([table, table]), METHODS)
    with pytest.raises(ValueError, match="lacks column"):
        resample_cells(table.drop(columns="seed"), METHODS)


def test_point_estimates_equal_the_paper_functions_reparameterised():
    """The bootstrap's point dAPE / wins / rho equal analysis.archive.statistics run through live_figures' adapter."""
    from analysis.live.live_figures import paired_delta_live, severity_correlations_live, win_counts_live

    rng = np.random.default_rng(12)
    values = {("clean", "clean", None, m): list(rng.uniform(1, 2, 3)) for m in METHODS}
    for severity in range(1, 6):
        for method in METHODS:
            values[("image_space", "snow", severity, method)] = [None if rng.random() < 0.3 else v
                                                                 for v in rng.uniform(1, 9, 3)]
            values[("geometry_aware", "rain", severity, method)] = list(rng.uniform(1, 9, 3))
            values[("compound", "rain+contrast", severity, method)] = list(rng.uniform(1, 9, 3))
    table = _table(values)
    boot = resample_cells(table, METHODS, n_boot=50)
    aggregated = seed_aggregated_table(table)
    paired = paired_delta_live(aggregated, *METHODS)
    mine = delta_intervals(boot, *METHODS)
    keys = ["branch", "condition", "severity"]
    merged = paired.merge(mine, on=keys, how="outer", indicator=True)
    assert (merged["_merge"] == "both").all() and len(merged) >= 12
    assert np.allclose(merged["delta_x"], merged["delta_y"])
    assert set(paired.columns) >= {"ape_sparse_vo", "ape_flow_vo", "winner"}
    wins = win_counts_live(paired, *METHODS).set_index("branch")
    for row in win_count_intervals(boot, *METHODS).itertuples():
        assert (wins.loc[row.branch, "n_paired"], wins.loc[row.branch, "sparse_vo_wins"],
                wins.loc[row.branch, "flow_vo_wins"]) == (row.n_paired, row.wins_a, row.wins_b)
    rho = severity_correlations_live(aggregated, *METHODS).set_index(["method", "geometry_condition"])
    mine_rho = rho_intervals(boot, {"rain": "rain+contrast"}).set_index(["method", "geometry_condition"])
    for method in METHODS:
        assert rho.loc[(method, "rain"), "rho"] == pytest.approx(mine_rho.loc[(method, "rain"), "rho"])


def test_coherence_pages_of_two_modes_have_distinct_ids():
    from analysis.core.provenance import FIGURE_ID_PATTERN, TABLE_ID_PATTERN
    from analysis.live.live_figures import coherence_ids, live_ids

    fixed, evolving = coherence_ids("synthetic_courtyard", "fixed"), coherence_ids("synthetic_courtyard", "evolving")
    assert fixed == live_ids("synthetic") and evolving["coherence"] == "fig-live-synthetic-evolving-coherence"
    assert not set(fixed.values()) & set(evolving.values())
    assert all(FIGURE_ID_PATTERN.match(v) or TABLE_ID_PATTERN.match(v) for v in evolving.values())
    with pytest.raises(ValueError):
        coherence_ids("synthetic_courtyard", "sometimes")


def test_a_setting_with_one_seed_has_no_interval_rather_than_a_zero_width_one():
    """One seed resampled is that seed every time: a [x, x] interval would read as certainty. The point estimates
    stay; every interval that rests on such a cell is missing (NaN), and a branch's win counts too."""
    one = {("geometry_aware", "fog", s, m): [v + s] for s in (1, 3, 5) for m, v in (("sparse_vo", 3.0), ("flow_vo", 1.0))}
    one.update({("compound", "fog+contrast", s, m): [v + 2 * s] for s in (1, 3, 5)
                for m, v in (("sparse_vo", 3.0), ("flow_vo", 1.0))})
    boot = resample_cells(_table(one), METHODS, n_boot=100)
    delta = delta_intervals(boot, *METHODS)
    assert (delta["delta"] == 2.0).all() and delta["delta_ci_low"].isna().all() and delta["delta_ci_high"].isna().all()
    wins = win_count_intervals(boot, *METHODS).set_index("branch")
    assert wins.loc["geometry_aware", "wins_b"] == 3 and np.isnan(wins.loc["geometry_aware", "wins_b_ci_low"])
    rho = rho_intervals(boot, {"fog": "fog+contrast"}).set_index("method")
    assert rho.loc["sparse_vo", "rho"] == pytest.approx(1.0) and np.isnan(rho.loc["sparse_vo", "rho_ci_low"])


def test_a_branch_with_one_single_seed_setting_among_repeated_ones_has_no_win_interval():
    """Resampling the other settings only would understate the branch's uncertainty."""
    table = _table({("image_space", "fog", 1, "sparse_vo"): [3.0, 2.0], ("image_space", "fog", 1, "flow_vo"): [1.0, 1.5],
                    ("image_space", "snow", 1, "sparse_vo"): [3.0], ("image_space", "snow", 1, "flow_vo"): [1.0]})
    boot = resample_cells(table, METHODS, n_boot=100)
    delta = delta_intervals(boot, *METHODS).set_index("condition")
    assert np.isfinite(delta.loc["fog", "delta_ci_low"]) and np.isnan(delta.loc["snow", "delta_ci_low"])
    assert np.isnan(win_count_intervals(boot, *METHODS).iloc[0]["wins_b_ci_low"])


def test_coherence_comparison_with_no_paired_setting_under_one_mode_keeps_the_other():
    """Every coherent run failed (nothing paired): the page compares against nothing, it does not crash on the empty
    table's untyped key columns (pandas refuses to merge float keys with strings)."""
    from analysis.live.live_figures import coherence_comparison

    values = {("image_space", "snow", s, m): [v * s, v * s + 1] for s in (1, 3) for m, v in (("sparse_vo", 3.0), ("flow_vo", 1.0))}
    failed = {key: [None, None] for key in values}
    tables = {name: _table(v) for name, v in (("per_frame", values), ("coherent", failed))}
    data = {}
    for name, table in tables.items():
        boot = resample_cells(table, METHODS, n_boot=20)
        data[name] = _page_data(table, delta_intervals(boot, *METHODS))
    assert data["coherent"].delta_ci.empty
    comparison = coherence_comparison(data["per_frame"], data["coherent"])
    assert len(comparison) == 2 and comparison["delta_per_frame"].notna().all()
    assert comparison["delta_coherent"].isna().all() and not comparison["winner_changes"].any()
    assert (comparison["valid_sparse_vo_coherent"] == 0).all()
    nothing = tables["per_frame"].iloc[0:0].astype({"branch": float, "condition": float, "severity": float})
    empty = coherence_comparison(data["per_frame"], _page_data(nothing, data["coherent"].delta_ci))
    assert empty.empty, "no coherent run at all: nothing to compare, and no crash"


def _page_data(table: pd.DataFrame, delta_ci: pd.DataFrame):
    """A LivePageData holding what coherence_comparison reads (the run table and the dAPE intervals)."""
    from analysis.live.live_figures import LivePageData

    empty = pd.DataFrame()
    return LivePageData(table=table, aggregated=empty, rates=empty, conditional=empty, paired=empty, wins=empty,
                        rho=empty, delta_ci=delta_ci, wins_ci=empty, rho_ci=empty, coverage=empty,
                        method_a=METHODS[0], method_b=METHODS[1])
