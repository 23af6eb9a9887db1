"""Figure content from small hand-made run tables: points, markers, labels, win counts, input files."""
from __future__ import annotations

import json

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
import pandas as pd  # noqa: E402
import pytest  # noqa: E402
from matplotlib.colors import to_rgba  # noqa: E402

from analysis.archive import paper_figures as pf  # noqa: E402
from analysis.archive import statistics as st  # noqa: E402


def _row(branch, method, condition, severity, ape, status="OK", sequence="00"):
    return {"run_id": f"{branch}/{method}/{condition}/{severity}/{sequence}", "branch": branch, "method": method,
            "sequence": sequence, "condition": condition, "severity": severity, "status": status,
            "valid": status == "OK", "ape_rmse": ape if status == "OK" else np.nan, "est_path": "x"}


@pytest.fixture()
def table():
    rows = []
    for seq, (orb, dpvo, droid) in {"00": (8.0, 122.0, 116.0), "01": (518.0, 11.0, 92.0),
                                    "02": (29.0, 132.0, 134.0)}.items():
        rows += [_row("clean", "orb", "clean", None, orb, sequence=seq),
                 _row("clean", "dpvo", "clean", None, dpvo, sequence=seq),
                 _row("clean", "droid", "clean", None, droid, sequence=seq)]
    for k in range(1, 6):
        rows += [_row("image_space", "dpvo", "brightness", k, 89.5 + k), _row("image_space", "droid", "brightness", k, 95.0),
                 _row("image_space", "orb", "brightness", k, 5.0 if k < 3 else np.nan, "OK" if k < 3 else "EMPTY"),
                 _row("geometry_aware", "dpvo", "rain", k, 125.0 + k), _row("geometry_aware", "droid", "rain", k, 112.0 - 5 * k),
                 _row("geometry_aware", "dpvo", "low_light", k, 121.0 - k), _row("geometry_aware", "droid", "low_light", k, 115.0 - 0.1 * k),
                 _row("compound", "dpvo", "rain+contrast", k, 126.0 - k), _row("compound", "droid", "rain+contrast", k, 110.0 - k),
                 _row("compound", "dpvo", "brightness+contrast", k, 122.0 - k), _row("compound", "droid", "brightness+contrast", k, 111.0 + k)]
    rows += [_row("real", "dpvo", "rainy", None, 121.0, sequence="n3"), _row("real", "droid", "rainy", None, 104.6, sequence="n3"),
             _row("real", "dpvo", "evening", None, 96.3, sequence="n6"), _row("real", "droid", "evening", None, 107.2, sequence="n6")]
    frame = pd.DataFrame(rows)
    frame["severity"] = frame["severity"].astype("Int64")
    frame["valid"] = frame["valid"].astype("boolean")
    return frame


def _n_points(ax) -> int:
    return sum(len(c.get_offsets()) for c in ax.collections)


def test_figure_failure_panels(table):
    rates, per_seq, paired = st.valid_run_rate(table), st.clean_per_sequence(table), st.paired_delta(table)
    fig = pf.figure_failure(rates, per_seq, paired)
    ax_a, ax_b, ax_c = fig.axes[:3]
    assert ax_a.get_ylabel() == "valid-run rate"
    assert len(ax_a.patches) == 3 * 4 - 2  # 3 methods x 4 branches; ORB has no geometry-aware/compound runs here
    assert "2/5" in [t.get_text() for t in ax_a.texts]  # ORB image-space: 2 valid of 5 attempts
    assert ax_b.get_ylabel() == "conditional APE [m]" and ax_b.get_yscale() == "log"
    assert _n_points(ax_b) == 9  # 3 methods x 3 sequences
    diamonds = [c for c in ax_b.collections if len(c.get_offsets()) == 1]
    assert len(diamonds) == 3  # sequence 00 drawn apart (diamond) for each method
    assert sorted(float(c.get_offsets()[0][1]) for c in diamonds) == [8.0, 116.0, 122.0]
    n_paired_synthetic = int(paired["branch"].isin(pf.CORRUPTED_BRANCHES).sum())
    assert _n_points(ax_c) == 2 * n_paired_synthetic
    plt.close(fig)


def test_figure_selection_points_colors_and_win_counts(table):
    paired = st.paired_delta(table)
    fig = pf.figure_selection(paired, st.win_counts(paired))
    ax = fig.axes[0]
    assert _n_points(ax) == int(paired["branch"].isin(pf.CORRUPTED_BRANCHES).sum()) == 25
    labels = [t.get_text() for t in ax.get_xticklabels()]
    assert "DPVO 5/5" in labels[0]  # image-space brightness: DPVO lower at every severity
    assert "DROID 10/10" in labels[2]
    assert "APE" in ax.get_ylabel()
    image = ax.collections[0]
    blue = np.array(to_rgba(pf.METHOD_COLOR["dpvo"]))
    assert len(image.get_facecolors()) == 5 and all(np.allclose(c[:3], blue[:3]) for c in image.get_facecolors())
    plt.close(fig)


def test_figure_transfer_ladder_and_rho_markers(table):
    paired = st.paired_delta(table)
    rhos = st.severity_correlations(table, pairs={"low_light": "brightness+contrast", "rain": "rain+contrast"})
    fig = pf.figure_transfer(st.proxy_ladder(paired), rhos)
    ax_a, ax_b = fig.axes[:2]
    assert len(ax_a.lines) == 3 + 1  # rainy, winter, evening + the zero line
    evening = [ln for ln in ax_a.lines if ln.get_label().startswith("evening")][0]
    ys = evening.get_ydata()
    assert np.isclose(ys[3], 96.3 - 107.2) and np.isclose(ys[2], np.mean([(122 - k) - (111 + k) for k in range(1, 6)]))
    assert np.isclose(ys[1], np.mean([(121 - k) - (115 - 0.1 * k) for k in range(1, 6)]))  # low-light rung
    assert np.isclose(ys[0], np.mean([(89.5 + k) - 95.0 for k in range(1, 6)]))  # brightness rung
    winter = [ln for ln in ax_a.lines if ln.get_label().startswith("winter")][0]
    assert np.isnan(winter.get_ydata()[:3]).all()  # no contrast/fog runs here: those rungs stay missing
    assert len(ax_b.collections) == 2
    dpvo, droid = ax_b.collections
    assert np.allclose(dpvo.get_facecolors()[0], to_rgba("tab:blue"))
    assert np.allclose(droid.get_facecolors()[0], to_rgba("tab:orange"))
    assert [t.get_text() for t in ax_b.get_legend().get_texts()] == ["DPVO", "DROID-SLAM"]
    assert len(dpvo.get_offsets()) == 2 and "Spearman" in ax_b.get_ylabel()
    plt.close(fig)


def test_run_input_files_roles_containers_and_missing(tmp_path):
    (tmp_path / "run").mkdir()
    (tmp_path / "run" / "traj.txt").write_text("0 0 0 0 0 0 0 1\n")
    (tmp_path / "gt.zip").write_bytes(b"zip")
    records = [{"path": "run/traj.txt", "role": "trajectory"}, {"path": "run/stdout.txt", "role": "run_stdout"},
               {"path": "gt.zip", "role": "ground_truth_container"}, {"path": "gt.zip!member.tum", "role": "ground_truth"}]
    rows = pd.DataFrame([{"run_id": "a", "source_files": json.dumps(records), "metric_source": "recomputed"}])
    files = pf.run_input_files(rows, tmp_path)
    assert [p.name for p in files] == ["gt.zip", "traj.txt"]  # stdout not an input, member covered by container
    missing = pd.DataFrame([{"run_id": "b", "metric_source": "recomputed",
                             "source_files": json.dumps([{"path": "run/none.txt", "role": "trajectory"}])}])
    with pytest.raises(FileNotFoundError, match="run b"):
        pf.run_input_files(missing, tmp_path)


def test_figures_a_reader_can_read(table):
    paired = st.paired_delta(table)
    fig = pf.figure_selection(paired, st.win_counts(paired))
    legend = fig.axes[0].get_legend()
    assert legend is not None and any("DROID-SLAM lower APE" in t.get_text() for t in legend.get_texts())
    plt.close(fig)
    fig = pf.figure_failure(st.valid_run_rate(table), st.clean_per_sequence(table), paired)
    assert min(t.get_fontsize() for t in fig.axes[0].texts) >= 8  # n/N labels readable
    plt.close(fig)
    ladder = pd.DataFrame({"real_condition": ["rainy", "winter"], "rung": ["image_space", "image_space"],
                           "condition": ["contrast", "contrast"], "margin": [-2.68, -2.68], "n": [5, 5]})
    rhos = st.severity_correlations(table, pairs={"low_light": "brightness+contrast"})
    fig = pf.figure_transfer(ladder, rhos)
    ax_a, ax_b = fig.axes[:2]
    xs = {ln.get_label().split(":")[0]: ln.get_xdata()[0] for ln in ax_a.lines if ":" in ln.get_label()}
    assert xs["rainy"] != xs["winter"]  # the shared contrast rung: the rainy marker is not hidden under winter
    ticks = [t.get_text() for t in ax_b.get_xticklabels()]
    assert ticks == ["low light\nvs brightness + contrast"] and not any("_" in t for t in ticks)
    plt.close(fig)
