"""Statistics over small hand-made run tables: denominators, pairing, correlations, margins, no imputation."""
from __future__ import annotations

import math

import numpy as np
import pandas as pd
import pytest

from analysis.archive import statistics as st


def row(branch, method, condition, severity, ape, status="OK", sequence="00", est=True):
    valid = {"OK": True, "EMPTY": False, "CRASH": False, "KILLED": False, "UNASSOCIABLE": False}.get(status)
    return {"run_id": f"{branch}/{method}/{condition}/{severity}/{sequence}", "branch": branch, "method": method,
            "sequence": sequence, "condition": condition, "severity": severity, "status": status,
            "valid": valid, "ape_rmse": ape if status == "OK" else np.nan,
            "est_path": f"runs/{branch}/{method}/{condition}_{severity}.txt" if est else None}


def frame(rows):
    table = pd.DataFrame(rows)
    table["severity"] = table["severity"].astype("Int64")
    table["valid"] = table["valid"].astype("boolean")
    return table


@pytest.fixture()
def small_table():
    rows = [
        # clean: three sequences per method
        row("clean", "orb", "clean", None, 5.0, sequence="00"), row("clean", "orb", "clean", None, 500.0, sequence="01"),
        row("clean", "orb", "clean", None, 7.0, sequence="02"),
        row("clean", "dpvo", "clean", None, 120.0, sequence="00"), row("clean", "dpvo", "clean", None, 10.0, sequence="01"),
        row("clean", "dpvo", "clean", None, 60.0, sequence="02"),
        row("clean", "droid", "clean", None, 110.0, sequence="00"), row("clean", "droid", "clean", None, 90.0, sequence="01"),
        row("clean", "droid", "clean", None, 80.0, sequence="02"),
        # image-space brightness: DPVO wins s1, s2; s3 DROID missing (never run) -> not paired
        row("image_space", "dpvo", "brightness", 1, 90.0), row("image_space", "droid", "brightness", 1, 95.0),
        row("image_space", "dpvo", "brightness", 2, 91.0), row("image_space", "droid", "brightness", 2, 92.0),
        row("image_space", "dpvo", "brightness", 3, 93.0), row("image_space", "droid", "brightness", 3, None, "MISSING", est=False),
        row("image_space", "orb", "brightness", 1, 5.0), row("image_space", "orb", "brightness", 2, None, "EMPTY"),
        row("image_space", "orb", "snow", 1, None, "EMPTY"), row("image_space", "orb", "snow", 2, None, "UNASSOCIABLE"),
        row("image_space", "orb", "snow", 3, None, "CRASH", est=False),
        row("image_space", "orb", "snow", 4, None, "MISSING", est=False),
    ]
    # geometry-aware rain and compound rain+contrast over five severities
    dpvo_rain = [125.5, 125.4, 127.9, 128.6, 129.2]
    droid_rain = [111.9, 111.8, 107.8, 97.0, 87.9]
    dpvo_rc = [126.1, 125.1, 125.9, 127.2, 123.5]
    droid_rc = [110.7, 111.2, 107.8, 103.5, 104.8]
    for k in range(5):
        rows += [row("geometry_aware", "dpvo", "rain", k + 1, dpvo_rain[k]),
                 row("geometry_aware", "droid", "rain", k + 1, droid_rain[k]),
                 row("compound", "dpvo", "rain+contrast", k + 1, dpvo_rc[k]),
                 row("compound", "droid", "rain+contrast", k + 1, droid_rc[k])]
    rows += [row("real", "dpvo", "rainy", None, 121.0, sequence="n3"),
             row("real", "droid", "rainy", None, 104.6, sequence="n3"),
             row("real", "dpvo", "reference", None, 103.4, sequence="n2"),
             row("real", "droid", "reference", None, 100.5, sequence="n2")]
    return frame(rows)


def test_valid_rate_denominators_exclude_missing_and_count_crashes_only_when_asked(small_table):
    paper = st.valid_run_rate(small_table).set_index(["branch", "method"])
    orb = paper.loc[("image_space", "orb")]
    # archived attempts: brightness s1 (OK), s2 (EMPTY), snow s1 (EMPTY), s2 (UNASSOCIABLE); crash and missing excluded
    assert (orb["n_valid"], orb["n_attempts"], orb["n_excluded"]) == (1, 4, 2)
    assert orb["rate"] == pytest.approx(0.25)
    alt = st.valid_run_rate(small_table, st.Denominator.INCLUDING_CRASHES).set_index(["branch", "method"])
    assert (alt.loc[("image_space", "orb"), "n_attempts"], alt.loc[("image_space", "orb"), "n_valid"]) == (5, 1)
    # the never-run DROID brightness s3 is in no denominator
    assert paper.loc[("image_space", "droid"), "n_attempts"] == 2


def test_never_valid_families(small_table):
    assert st.never_valid_conditions(small_table, "orb", "image_space") == ["snow"]


def test_clean_medians_and_worst_sequence(small_table):
    med = st.clean_medians(small_table).set_index("method")
    assert med.loc["orb", "median"] == 7.0 and med.loc["orb", "max"] == 500.0
    assert med.loc["orb", "max_sequence"] == "01"
    assert med.loc["dpvo", "median"] == 60.0 and med.loc["droid", "median"] == 90.0


def test_paired_delta_uses_only_settings_where_both_are_valid(small_table):
    paired = st.paired_delta(small_table)
    image = paired[paired["branch"] == "image_space"]
    assert list(image["severity"]) == [1, 2]  # s3 has no DROID run: not paired, not imputed
    assert image["delta"].tolist() == pytest.approx([-5.0, -1.0])
    wins = st.win_counts(paired).set_index("branch")
    assert wins.loc["image_space", ["n_paired", "dpvo_wins", "droid_wins"]].tolist() == [2, 2, 0]
    assert wins.loc["geometry_aware", ["n_paired", "droid_wins"]].tolist() == [5, 5]
    assert st.conditions_always_won(paired, "image_space", "dpvo") == ["brightness"]
    assert st.reversals(paired, "geometry_aware").empty


def test_paired_delta_rejects_duplicate_rows(small_table):
    doubled = pd.concat([small_table, small_table.iloc[[9]]], ignore_index=True)
    with pytest.raises(ValueError, match="several valid DPVO rows"):
        st.paired_delta(doubled)


def test_spearman_matches_hand_ranks_and_drops_unpaired_severities(small_table):
    rho = st.severity_correlations(small_table, pairs={"rain": "rain+contrast"})
    by_method = rho.set_index("method")
    # DPVO ranks rain [2,1,3,4,5] vs rain+contrast [4,2,3,5,1]: d^2 = 4+1+0+1+16 = 22 -> 1 - 6*22/120 = -0.1
    assert by_method.loc["dpvo", "rho"] == pytest.approx(-0.1)
    # DROID ranks rain [5,4,3,2,1] vs [4,5,3,1,2]: d^2 = 1+1+0+1+1 = 4 -> 0.8
    assert by_method.loc["droid", "rho"] == pytest.approx(0.8)
    fewer = small_table[~((small_table["condition"] == "rain+contrast") & (small_table["severity"] >= 3)
                          & (small_table["method"] == "dpvo"))]
    short = st.severity_correlations(fewer, pairs={"rain": "rain+contrast"}).set_index("method")
    assert short.loc["dpvo", "n_severities"] == 2 and math.isnan(short.loc["dpvo", "rho"])


def test_transfer_margin_is_the_severity_mean_against_the_real_condition(small_table):
    paired = st.paired_delta(small_table)
    margins = st.transfer_margins(paired, {"rain+contrast": "rainy", "clean": "reference"}).set_index("synthetic_condition")
    expected = np.mean(np.array([126.1, 125.1, 125.9, 127.2, 123.5]) - np.array([110.7, 111.2, 107.8, 103.5, 104.8]))
    assert margins.loc["rain+contrast", "synthetic_margin"] == pytest.approx(expected)
    assert margins.loc["rain+contrast", "real_margin"] == pytest.approx(16.4)
    assert margins.loc["rain+contrast", "n_synthetic"] == 5 and bool(margins.loc["rain+contrast", "same_sign"])
    assert margins.loc["clean", "synthetic_margin"] == pytest.approx(10.0)  # sequence 00 only
    ladder = st.proxy_ladder(paired, {"rainy": {st.Branch.GEOMETRY_AWARE: "rain", st.Branch.REAL: "rainy",
                                                st.Branch.IMAGE_SPACE: "fog"}})
    assert ladder.set_index("rung").loc["image_space", "n"] == 0  # absent rung stays NaN, not zero
    assert math.isnan(ladder.set_index("rung").loc["image_space", "margin"])


def test_rain_severity_example(small_table):
    rain = st.rain_severity_example(small_table)
    assert rain.loc[1, "droid"] == 111.9 and rain.loc[5, "droid"] == 87.9
    assert rain["dpvo"].min() == 125.4 and rain["dpvo"].max() == 129.2


def test_missing_columns_are_named():
    with pytest.raises(ValueError, match="valid"):
        st.valid_run_rate(pd.DataFrame({"branch": [], "method": [], "status": []}))
