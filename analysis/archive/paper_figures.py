"""The paper's Figures 1-3 drawn from the run table's statistics, and the input files each figure uses."""
from __future__ import annotations

import json
import os
from pathlib import Path
from typing import Iterable

import matplotlib

matplotlib.use(os.environ.get("MPLBACKEND", "Agg"))
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
import pandas as pd  # noqa: E402
from matplotlib.figure import Figure  # noqa: E402
from matplotlib.lines import Line2D  # noqa: E402

from analysis.archive.ground_truth import KITTI_POSES_LABEL  # noqa: E402
from analysis.core.figure_style import BRANCH_LABEL, jitter  # noqa: E402
from runners.config import resolve_inputs  # noqa: E402

METHOD_LABEL = {"orb": "ORB-SLAM2", "dpvo": "DPVO", "droid": "DROID-SLAM"}
METHOD_COLOR = {"orb": "tab:green", "dpvo": "tab:blue", "droid": "tab:orange"}
METHOD_MARKER = {"orb": "s", "dpvo": "o", "droid": "D"}
CORRUPTED_BRANCHES = ("image_space", "geometry_aware", "compound")


def condition_label(condition: str) -> str:
    """A family identifier as a reader writes it (``low_light`` -> ``low light``, ``fog+contrast`` -> ``fog + contrast``)."""
    return str(condition).replace("_", " ").replace("+", " + ")
REFERENCE_SEQUENCE = "00"


def draw_valid_rate(ax: plt.Axes, rates: pd.DataFrame,
                    branches: tuple[str, ...] = ("clean",) + CORRUPTED_BRANCHES) -> None:
    """Figure 1a: valid-run rate per branch and method, bars labelled with n_valid/n_attempts."""
    methods = [m for m in METHOD_LABEL if m in set(rates["method"])]
    width = 0.8 / max(len(methods), 1)
    for i, method in enumerate(methods):
        sub = rates[rates["method"] == method].set_index("branch").reindex(list(branches))
        x = np.arange(len(branches)) + (i - (len(methods) - 1) / 2) * width
        have = sub["n_attempts"].notna().to_numpy()
        bars = ax.bar(x[have], sub["rate"].to_numpy()[have], width, color=METHOD_COLOR[method],
                      label=METHOD_LABEL[method])
        for bar, (_, row) in zip(bars, sub[have].iterrows()):
            ax.annotate(f"{int(row['n_valid'])}/{int(row['n_attempts'])}", (bar.get_x() + bar.get_width() / 2,
                        bar.get_height()), ha="center", va="bottom", fontsize=9, rotation=90,
                        xytext=(0, 2), textcoords="offset points")
    ax.set_xticks(np.arange(len(branches)), [BRANCH_LABEL[b] for b in branches], rotation=20)
    ax.set_ylim(0, 1.4)
    ax.set_yticks(np.linspace(0, 1, 6))
    ax.set_ylabel("valid-run rate")
    ax.set_title("(a) valid runs / archived attempts")
    ax.legend(fontsize=7, loc="upper center", ncol=3)


def draw_clean_ape(ax: plt.Axes, per_sequence: pd.DataFrame) -> None:
    """Figure 1b: clean conditional APE per sequence and method; sequence 00 drawn as a diamond."""
    sequences = list(per_sequence.index.astype(str))
    x_of = {s: i for i, s in enumerate(sequences)}
    offsets = {"orb": -0.2, "dpvo": 0.0, "droid": 0.2}
    for method in [m for m in METHOD_LABEL if m in per_sequence.columns]:
        values = per_sequence[method].dropna()
        seqs = values.index.astype(str)
        regular = [s != REFERENCE_SEQUENCE for s in seqs]
        xs = np.array([x_of[s] + offsets[method] for s in seqs])
        ys = values.to_numpy()
        mask = np.array(regular, dtype=bool)
        ax.scatter(xs[mask], ys[mask], color=METHOD_COLOR[method], marker="o", s=18, label=METHOD_LABEL[method])
        ax.scatter(xs[~mask], ys[~mask], color=METHOD_COLOR[method], marker="D", s=40, edgecolor="black",
                   linewidth=0.6)
    ax.set_xticks(range(len(sequences)), sequences)
    ax.set_yscale("log")
    ax.set_xlabel("KITTI sequence (diamond: 00)")
    ax.set_ylabel("conditional APE [m]")
    ax.set_title("(b) clean KITTI")
    ax.legend(fontsize=7)


def draw_paired_ape(ax: plt.Axes, paired: pd.DataFrame, branches: tuple[str, ...] = CORRUPTED_BRANCHES) -> None:
    """Figure 1c: conditional APE of DPVO and DROID on the paired settings of each corrupted branch."""
    for j, (method, column, shift) in enumerate((("dpvo", "ape_dpvo", -0.18), ("droid", "ape_droid", 0.18))):
        xs, ys = [], []
        for i, branch in enumerate(branches):
            values = paired.loc[paired["branch"] == branch, column].to_numpy()
            xs.append(i + shift + jitter(len(values), 0.08, seed=i * 2 + j))
            ys.append(values)
        ax.scatter(np.concatenate(xs) if xs else [], np.concatenate(ys) if ys else [], s=12, alpha=0.8,
                   color=METHOD_COLOR[method], marker=METHOD_MARKER[method], label=METHOD_LABEL[method])
    counts = paired.groupby("branch").size()
    ax.set_xticks(range(len(branches)),
                  [f"{BRANCH_LABEL[b]}\n(n={int(counts.get(b, 0))})" for b in branches], fontsize=7)
    ax.set_ylabel("conditional APE [m]")
    ax.set_title("(c) paired DPVO / DROID-SLAM settings")
    ax.legend(fontsize=7)


def figure_failure(rates: pd.DataFrame, per_sequence: pd.DataFrame, paired: pd.DataFrame) -> Figure:
    """Figure 1 (fig-failure): valid-run rates, clean APE per sequence, paired conditional APE."""
    fig, axes = plt.subplots(1, 3, figsize=(14, 4.4), constrained_layout=True)
    draw_valid_rate(axes[0], rates)
    draw_clean_ape(axes[1], per_sequence)
    draw_paired_ape(axes[2], paired)
    return fig


def figure_selection(paired: pd.DataFrame, wins: pd.DataFrame,
                     branches: tuple[str, ...] = CORRUPTED_BRANCHES) -> Figure:
    """Figure 2 (fig-selection): dAPE = APE_DPVO - APE_DROID per paired setting, by branch, with win counts."""
    fig, ax = plt.subplots(figsize=(7, 4), constrained_layout=True)
    wins = wins.set_index("branch")
    for i, branch in enumerate(branches):
        rows = paired[paired["branch"] == branch]
        colors = np.where(rows["delta"] > 0, METHOD_COLOR["droid"], METHOD_COLOR["dpvo"])
        ax.scatter(i + jitter(len(rows), 0.15, seed=i), rows["delta"], c=list(colors), s=16, alpha=0.85)
    ax.axhline(0.0, color="black", linewidth=0.8)
    labels = []
    for branch in branches:
        if branch in wins.index:
            w = wins.loc[branch]
            labels.append(f"{BRANCH_LABEL[branch]}\nDPVO {int(w['dpvo_wins'])}/{int(w['n_paired'])}, "
                          f"DROID {int(w['droid_wins'])}/{int(w['n_paired'])}")
        else:
            labels.append(f"{BRANCH_LABEL[branch]}\n(no paired settings)")
    ax.set_xticks(range(len(branches)), labels, fontsize=8)
    ax.legend(handles=[Line2D([], [], marker="o", linestyle="", color=METHOD_COLOR["droid"],
                              label=r"DROID-SLAM lower APE ($\Delta$APE > 0)"),
                       Line2D([], [], marker="o", linestyle="", color=METHOD_COLOR["dpvo"],
                              label=r"DPVO lower APE ($\Delta$APE < 0)")], fontsize=7, loc="best", title="point colour",
              title_fontsize=7)
    ax.set_ylabel(r"$\Delta$APE = APE$_{DPVO}$ - APE$_{DROID}$ [m]  (>0 favors DROID-SLAM)")
    ax.set_title("Paired settings: lower APE per branch")
    return fig


LADDER_ORDER = ("image_space", "geometry_aware", "compound", "real")
LADDER_STYLE = {"rainy": ("tab:cyan", "o"), "winter": ("tab:purple", "s"), "evening": ("tab:red", "^")}


def draw_ladder(ax: plt.Axes, ladder: pd.DataFrame) -> None:
    """Figure 3a: severity-averaged dAPE along image-space -> geometry-aware -> compound -> real."""
    groups = list(ladder.groupby("real_condition", sort=False))
    for i, (real, rows) in enumerate(groups):
        rows = rows.set_index("rung").reindex(list(LADDER_ORDER))
        color, marker = LADDER_STYLE.get(real, ("gray", "o"))
        chain = " / ".join(condition_label(c) for c in rows["condition"].fillna("-"))
        # dodge each condition sideways: rainy and winter share the contrast rung and would hide each other
        shift = (i - (len(groups) - 1) / 2) * 0.08
        ax.plot(np.arange(len(LADDER_ORDER)) + shift, rows["margin"].to_numpy(dtype=float), marker=marker,
                color=color, markersize=7, markerfacecolor="none" if i % 2 else color, label=f"{real}: {chain}")
    ax.axhline(0.0, color="black", linewidth=0.8)
    ax.set_xticks(range(len(LADDER_ORDER)), [BRANCH_LABEL[r] for r in LADDER_ORDER], rotation=15)
    ax.set_ylabel(r"mean $\Delta$APE [m] (>0 favors DROID-SLAM)")
    ax.set_title("(a) margin along the proxy ladder")
    ax.legend(fontsize=6)


def draw_correlations(ax: plt.Axes, rhos: pd.DataFrame) -> None:
    """Figure 3b: Spearman rho per method and condition (DPVO blue circles, DROID orange diamonds)."""
    conditions = list(dict.fromkeys(rhos["geometry_condition"]))
    for method, shift in (("dpvo", -0.1), ("droid", 0.1)):
        rows = rhos[rhos["method"] == method].set_index("geometry_condition").reindex(conditions)
        ax.scatter(np.arange(len(conditions)) + shift, rows["rho"], color=METHOD_COLOR[method],
                   marker=METHOD_MARKER[method], s=45, label=METHOD_LABEL[method])
    pairs = rhos.drop_duplicates("geometry_condition").set_index("geometry_condition")["compound_condition"]
    ax.set_xticks(range(len(conditions)), [f"{condition_label(c)}\nvs {condition_label(pairs[c])}" for c in conditions],
                  fontsize=8)
    ax.axhline(0.0, color="black", linewidth=0.8)
    ax.set_ylim(-1.1, 1.1)
    ax.set_ylabel(r"Spearman $\rho$ (geometry-aware vs compound)")
    ax.set_title("(b) severity-curve agreement")
    ax.legend(fontsize=7)


def figure_transfer(ladder: pd.DataFrame, rhos: pd.DataFrame) -> Figure:
    """Figure 3 (fig-transfer): the proxy-ladder margins and the Spearman correlations."""
    fig, axes = plt.subplots(1, 2, figsize=(11, 4), constrained_layout=True)
    draw_ladder(axes[0], ladder)
    draw_correlations(axes[1], rhos)
    return fig


FIGURE_INPUT_ROLES: tuple[str, ...] = ("trajectory", "ground_truth", "ground_truth_container",
                                       "ground_truth_timestamps")


def run_input_files(rows: pd.DataFrame, root: str | os.PathLike | None = None,
                    roles: Iterable[str] = FIGURE_INPUT_ROLES, archived_metric_role: str = "reference_metrics",
                    kitti_poses: str | os.PathLike | None = None) -> list[Path]:
    """The trajectory and ground-truth files of the given runs, from the run table's ``source_files``.

    ``source_files`` is the JSON list of ``{path, sha256, role}`` records; relative paths are taken relative
    to ``root`` (the archive's top folder), except ``kitti_odometry_poses/NN.txt``, taken from ``kitti_poses``
    (default ``runners.config.resolve_inputs().kitti_poses``); ``container!member`` entries are covered by their container. A
    run whose metrics are archived (``metric_source == "archived"``) also lists its ``reference_metrics``
    table. A listed file that does not exist raises ``FileNotFoundError`` naming the run.
    """
    wanted = set(roles)
    found: dict[str, Path] = {}
    poses_dir = Path(kitti_poses) if kitti_poses else None
    for _, row in rows.iterrows():
        records = row.get("source_files")
        if not isinstance(records, str) or not records:
            continue
        take = wanted | ({archived_metric_role} if row.get("metric_source") == "archived" else set())
        for record in json.loads(records):
            text = str(record.get("path", ""))
            if record.get("role") not in take or not text or "!" in text:
                continue
            path = Path(text)
            if not path.is_absolute() and path.parts[0] == KITTI_POSES_LABEL:
                if poses_dir is None:
                    poses_dir = resolve_inputs().kitti_poses
                if poses_dir is None:
                    raise FileNotFoundError(f"run {row.get('run_id', '?')}: {text} needs the KITTI poses folder "
                                            f"(set $FOD_KITTI_POSES or pass kitti_poses)")
                path = Path(poses_dir).joinpath(*path.parts[1:])
            elif not path.is_absolute() and root is not None:
                path = Path(root) / path
            if not path.is_file():
                raise FileNotFoundError(f"run {row.get('run_id', '?')}: input file {path} does not exist")
            found[str(path.resolve())] = path.resolve()
    return [found[k] for k in sorted(found)]


def rows_of_paired(table: pd.DataFrame, paired: pd.DataFrame) -> pd.DataFrame:
    """The learned-method run-table rows behind a ``paired_delta`` frame (for a figure's inputs)."""
    keys = ["branch", "condition", "severity", "sequence"]
    left = table.assign(severity=table["severity"].astype("Int64"), sequence=table["sequence"].astype(str))
    chosen = left[left["method"].isin(["dpvo", "droid"])].merge(paired[keys].drop_duplicates(), on=keys, how="inner")
    return chosen
