"""Top-down trajectories, the picture a SLAM reader looks at first: estimates against ground truth (evo's plotting).

A panel draws the ground truth of one sequence and any number of estimates, each already associated and
aligned the way the page evaluates it (``aligned_by_time``: evo's nearest-time association and the
convention's alignment; the audit's frame-index association lives in ``analysis.archive.reevaluation``).
An estimate that does not exist (an empty, crashed or unassociable run) is drawn as an explicit
"no trajectory" line in its panel, never left out. The view plane is the ground truth's own two principal
axes among x, y, z (KITTI: x-z; TUM: whichever the motion spans), so every sequence is seen from above.
"""
from __future__ import annotations

import os
from dataclasses import dataclass, field

import matplotlib

matplotlib.use(os.environ.get("MPLBACKEND", "Agg"))
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
from evo.core import sync  # noqa: E402
from evo.core.geometry import GeometryException  # noqa: E402
from evo.core.trajectory import PosePath3D  # noqa: E402
from evo.tools import plot as evo_plot  # noqa: E402
from matplotlib.figure import Figure  # noqa: E402

from analysis.core.convention import DEFAULT_CONVENTION, EvaluationConvention, align_trajectory  # noqa: E402
from runners.trajectory_io import trajectory_from_array  # noqa: E402

VERDICT_COLOR = {"tracked": "tab:green", "drifted": "tab:orange", "degenerate": "tab:red", "failed": "tab:gray"}
_MODES = {(0, 1): evo_plot.PlotMode.xy, (0, 2): evo_plot.PlotMode.xz, (1, 2): evo_plot.PlotMode.yz}


def path_of(positions: np.ndarray) -> PosePath3D:
    """Positions as an evo path (orientations are not drawn)."""
    positions = np.asarray(positions, dtype=float)
    return PosePath3D(positions_xyz=positions, orientations_quat_wxyz=np.tile([1.0, 0, 0, 0], (len(positions), 1)))


def top_down_mode(positions: np.ndarray) -> evo_plot.PlotMode:
    """evo's plot mode of the two axes along which the ground truth spreads most."""
    spread = np.ptp(np.asarray(positions, dtype=float), axis=0)
    return _MODES[tuple(sorted(np.argsort(spread)[-2:].tolist()))]


def aligned_by_time(gt: np.ndarray, est: np.ndarray,
                    convention: EvaluationConvention = DEFAULT_CONVENTION) -> np.ndarray | None:
    """The estimate's associated positions after the convention's alignment (evo), None when it cannot be."""
    try:
        gt_sync, est_sync = sync.associate_trajectories(trajectory_from_array(gt), trajectory_from_array(est),
                                                        max_diff=convention.max_diff)
        align_trajectory(est_sync, gt_sync, convention.alignment)
    except (sync.SyncException, GeometryException, ValueError, np.linalg.LinAlgError):
        return None
    positions = est_sync.positions_xyz
    return positions if np.all(np.isfinite(positions)) else None


@dataclass(frozen=True)
class Estimate:
    """One drawn estimate: its label, colour and aligned positions (None: the run returned no trajectory)."""

    label: str
    positions: np.ndarray | None
    color: str = "tab:blue"
    note: str = ""


@dataclass(frozen=True)
class Panel:
    """One small multiple: a sequence's ground truth and the estimates drawn against it."""

    title: str
    ground_truth: np.ndarray  # (n, 3) positions
    estimates: tuple[Estimate, ...] = field(default_factory=tuple)
    subtitle: str = ""


def draw_panel(ax: plt.Axes, panel: Panel, mode: evo_plot.PlotMode) -> None:
    evo_plot.traj(ax, mode, path_of(panel.ground_truth), style="--", color="black", label="ground truth")
    missing = []
    for estimate in panel.estimates:
        if estimate.positions is None or len(estimate.positions) == 0:
            missing.append(f"{estimate.label}: no trajectory" + (f" ({estimate.note})" if estimate.note else ""))
            continue
        evo_plot.traj(ax, mode, path_of(estimate.positions), color=estimate.color, label=estimate.label)
    if missing:
        ax.text(0.02, 0.02, "\n".join(missing), transform=ax.transAxes, fontsize=7, va="bottom",
                bbox={"facecolor": "white", "alpha": 0.8, "edgecolor": "0.7"})
    ax.set_title(panel.title + (f"\n{panel.subtitle}" if panel.subtitle else ""), fontsize=8)
    ax.set_aspect("equal", adjustable="datalim")
    ax.tick_params(labelsize=7)
    ax.xaxis.label.set_size(8)
    ax.yaxis.label.set_size(8)
    if ax.get_legend() is not None:
        ax.get_legend().remove()


def small_multiples(panels: list[Panel], ncols: int = 4, panel_size: float = 3.2, suptitle: str = "") -> Figure:
    """A grid of top-down panels sharing one legend; an empty list gives one panel that says so."""
    if not panels:
        fig, ax = plt.subplots(figsize=(4, 2))
        ax.axis("off")
        ax.text(0.5, 0.5, "no runs to draw", ha="center", va="center")
        return fig
    ncols = max(1, min(ncols, len(panels)))
    nrows = -(-len(panels) // ncols)
    fig = plt.figure(figsize=(panel_size * ncols, panel_size * nrows + 0.6), layout="constrained")
    handles: dict[str, object] = {}
    for index, panel in enumerate(panels):
        mode = top_down_mode(panel.ground_truth)
        ax = fig.add_subplot(nrows, ncols, index + 1)
        ax.set_xlabel(f"{mode.value[0]} (m)")
        ax.set_ylabel(f"{mode.value[1]} (m)")
        draw_panel(ax, panel, mode)
        for handle, label in zip(*ax.get_legend_handles_labels()):
            handles.setdefault(label, handle)
    fig.legend(list(handles.values()), list(handles.keys()), loc="outside lower center", ncol=min(len(handles), 6),
               fontsize=8, frameon=False)
    if suptitle:
        fig.suptitle(suptitle, fontsize=11)
    return fig
