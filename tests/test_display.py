"""The one table helper: units from names, numbers rounded to what they mean, no index, no repr; and the pages'
generated findings say the numbers of the tables they are given."""
from __future__ import annotations

import numpy as np
import pandas as pd
import pytest
from bs4 import BeautifulSoup

from analysis.core import display
from analysis.site import findings


def _cells(shown) -> dict[str, list[str]]:
    soup = BeautifulSoup(shown._repr_html_(), "html.parser")
    labels = [th.get_text() for th in soup.find_all("th")]
    rows = [[td.get_text() for td in tr.find_all("td")] for tr in soup.find("tbody").find_all("tr")]
    return {label: [row[i] for row in rows] for i, label in enumerate(labels)}


def test_units_rounding_and_labels_from_column_names():
    frame = pd.DataFrame({"method": ["dpvo", "droid"], "ape_rmse": [16.516186, 0.791946], "rpe_median": [0.0123, 0.02],
                          "valid_rate": [0.791946, 1.0], "n_runs": [12.0, np.nan], "elapsed_s": [3.14159, 120.5],
                          "ape_ratio": [0.512345, 0.25], "coverage_pct": [45.678, 100.0]})
    cells = _cells(display.show(frame))
    assert cells["Method"] == ["dpvo", "droid"]
    assert cells["APE RMSE (m)"] == ["16.5", "0.792"], "metres, three significant digits"
    assert cells["RPE median (cm)"] == ["1.23", "2"], "a column below 1 m throughout reads in cm"
    assert cells["Valid rate (%)"] == ["79.2", "100"], "a rate as a percentage"
    assert cells["N runs"] == ["12", "–"], "a count as an integer; missing stays visibly missing"
    assert cells["Elapsed (s)"] == ["3.14", "120"]
    assert cells["APE ratio"] == ["0.512", "0.25"], "a ratio of APEs is no length"
    assert cells["Coverage (%)"] == ["45.7", "100"]


def test_no_plain_index_but_a_meaningful_one_becomes_a_column():
    assert list(_cells(display.show(pd.DataFrame({"x_m": [1.0, 2.0]})))) == ["X (m)"]
    counts = pd.Series({"OK": 106, "EMPTY": 14}, name="count").rename_axis("status")
    cells = _cells(display.show(counts))
    assert cells == {"Status": ["OK", "EMPTY"], "Count": ["106", "14"]}
    grouped = pd.DataFrame({"group": ["a", "a", "b"], "method": ["x", "y", "x"], "ape": [1.0, 2.0, 3.0]}) \
        .groupby(["group", "method"])[["ape"]].agg(["min", "max"])
    assert list(_cells(display.show(grouped))) == ["Group", "Method", "Min APE (m)", "Max APE (m)"]


def test_no_repr_reaches_the_table():
    frame = pd.DataFrame({"meta": [{"width": 192}, [1, 3, 5]], "ok": [True, False]})
    shown = display.show(frame)
    text = shown._repr_html_() + repr(shown)
    assert "{'" not in text and "dtype" not in text and "[1" not in text
    assert _cells(shown)["Meta"] == ["width: 192", "1, 3, 5"] and _cells(shown)["Ok"] == ["yes", "no"]
    assert _cells(display.show({"base_s": 0.298, "total_s": 145.8})) == {"Item": ["base_s", "total_s"],
                                                                       "Value": ["0.298", "146"]}
    with pytest.raises(TypeError, match="DataFrame, Series or mapping"):
        display.show([1, 2])


def test_every_table_sits_in_its_scroll_frame_and_empty_says_none():
    html = display.show(pd.DataFrame(columns=["a_m"]))._repr_html_()
    soup = BeautifulSoup(html, "html.parser")
    assert soup.find("div")["class"] == [display.SCROLL_FRAME] and "none" in soup.find("tbody").get_text()


@pytest.mark.parametrize("value, text", [(16.516186, "16.5"), (0.791946, "0.792"), (12345.6, "12,346"),
                                         (2.842171e-14, "2.84e-14"), (0.0, "0"), (-3.14159, "-3.14")])
def test_significant_digits(value, text):
    assert display.significant(value) == text


def test_run_summary_line():
    assert display.run_summary(["OK"] * 35 + ["EMPTY"] * 7 + ["CRASH"] * 10, 287) == \
        "52 runs (35 OK, 10 CRASH, 7 EMPTY) in 4 min 47 s"
    assert display.run_summary([], None) == "0 runs"


def test_statistics_findings_say_the_win_counts_and_rates():
    rates = pd.DataFrame({"branch": ["image_space"] * 3 + ["geometry_aware"], "method": ["orb", "dpvo", "droid", "orb"],
                          "rate": [0.5, 1.0, 0.9, 0.2], "n_valid": [30, 60, 54, 7], "n_attempts": [60, 60, 60, 35]})
    wins = pd.DataFrame({"branch": ["clean", "image_space", "geometry_aware"], "n_paired": [11, 43, 33],
                         "dpvo_wins": [8, 30, 0], "droid_wins": [3, 13, 33]})
    text = findings.statistics_findings(rates, wins)
    assert "50 % for ORB-SLAM2, 100 % for DPVO and 90 % for DROID-SLAM" in text
    assert "ORB-SLAM2's on geometry-aware input (7 of 35)" in text
    assert "DPVO in 30 of 43 image-space settings and DROID-SLAM in 33 of 33 geometry-aware settings" in text
    assert "clean" not in text.split("lower APE")[-1]


def test_run_table_findings_count_statuses_and_state_the_agreement():
    table = pd.DataFrame({"method": ["orb", "dpvo"] * 3, "group": ["kitti_2d"] * 4 + ["kitti_clean"] * 2,
                          "status": ["OK", "OK", "EMPTY", "OK", "OK", "MISSING"],
                          "coverage": [0.1, 0.3, np.nan, 0.5, 1.0, np.nan]})
    agreement = pd.DataFrame({"n_compared": [2, 2], "max_ape_abs_diff": [1e-14, 3e-14], "max_rpe_abs_diff": [0.0, 1e-15]})
    text = findings.run_table_findings(table, agreement)
    assert "6 configurations (3 per method for DPVO and ORB-SLAM2): 6 runs (4 OK, 1 EMPTY, 1 MISSING)" in text
    assert "within 3e-14 m" in text and "over the 4 runs compared" in text
    assert "lowest for the kitti_2d runs (median 30 %" in text


def test_coherence_and_sweep_findings():
    comparison = pd.DataFrame({"delta_per_frame": [1.0, -1.0, np.nan], "delta_coherent": [-2.0, -1.0, 1.0],
                               "winner_changes": [True, False, False], "valid_a_per_frame": [1.0, 0.5, 1.0],
                               "valid_a_coherent": [0.5, 0.5, 0.5]})
    text = findings.coherence_findings(comparison, "fixed", "a", "b")
    assert "changes in 1 of the 2 settings" in text and "a 83 % per-frame and 50 % coherent" in text
    sweep = pd.DataFrame({"status": ["OK", "OK", "EMPTY"], "action": ["ran", "skipped", "ran"]})
    assert findings.sweep_findings(sweep) == "The sweep has 3 runs (2 OK, 1 EMPTY). 3 runs (2 ran, 1 skipped) " \
                                             "by what this execution did with them."


def test_inputs_and_generation_findings():
    verification = pd.DataFrame({"files": [10, 10], "bytes": [2e6, 2e6], "present": [10, 10], "size_ok": [10, 10],
                                 "sha256_ok": [10, 9]}, index=pd.Index(["trajectory", "all files"], name="role"))
    folders = pd.DataFrame({"configurations": [390], "run_folders": [362], "empty_trajectories": [38]},
                           index=pd.MultiIndex.from_tuples([("total", "")], names=["group", "method"]))
    truth = pd.DataFrame({"configurations": [390], "with_ground_truth": [381], "without_ground_truth": [9]},
                         index=pd.MultiIndex.from_tuples([("total", "")]))
    text = findings.inputs_findings(verification, folders, truth)
    assert "Only 9 of the 10 listed files" in text and "362 run folders for the 390" in text and "381 of the 390" in text
    generation = pd.DataFrame({"status": ["generated", "generated", "reused"]})
    check = pd.DataFrame({"hash_matches_manifest": [True, True, False, True],
                          "recomputed_alone_identical": [True, None, True, True]})
    text = findings.generation_findings("seq", generation, check)
    assert text.startswith("3 corrupted folders (2 generated, 1 reused) of seq are on disk.")
    assert "3 of the 4 frames read back" in text and "3 of the 3 frames that can be recomputed alone" in text


def test_numbers_findings_count_agreement_and_verdicts():
    claims = pd.DataFrame({"holds_as_published": [True, True, False, None],
                           "verdict": ["holds", "holds", "not reproduced: the archive contradicts it", "holds"]})
    text = findings.numbers_findings(claims)
    assert text.startswith("Of the 4 numbers the paper prints, 2 agree") and "1 do not; 1 cannot be decided" in text
    assert "correction: holds 3; not reproduced: the archive contradicts it 1." in text


def test_compound_units_are_labels_not_lengths():
    frame = pd.DataFrame({"beta_per_m": [0.02, 0.3], "fall_speed_m_s": [4.88, 5.6], "rain_rate_mm_h": [2, 50],
                          "wind_angle_deg": [5, 17]})
    assert _cells(display.show(frame)) == {"Beta (1/m)": ["0.02", "0.3"], "Fall speed (m/s)": ["4.88", "5.6"],
                                           "Rain rate (mm/h)": ["2", "50"], "Wind angle (°)": ["5", "17"]}


def test_a_statistic_after_the_unit_keeps_the_unit():
    assert list(_cells(display.show(pd.DataFrame({"time_span_s_min": [360.2]})))) == ["Time span min (s)"]
