"""Corruption-parameters page: plane-sweep depth accuracy on TUM, temporal statements, fog contrast by image row."""
from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Any, Iterable

import cv2
import matplotlib.pyplot as plt
import numpy as np
import pandas as pd
from scipy import stats

from runners.config import resolve_input, resolve_inputs
from runners.corruptions.depth import CachedDepth, DatasetDepth, MissingDepthError, depth_errors
from runners.corruptions.geometry_aware import apply_geometry
from runners.corruptions.geometry_params import TEMPORAL_BEHAVIOUR
from runners.corruptions.plane_sweep import PlaneSweepDepth
from runners.corruptions.registry import (
    EVOLVING_TEMPORAL_BEHAVIOUR,
    FIXED_TEMPORAL_BEHAVIOUR,
    PAPER_IMAGE_SPACE,
    Family,
)
from runners.progress import tqdm
from runners.vocabulary import Branch

TUM_SEQUENCE = "tum_fr1_xyz_head90"
KITTI_SEQUENCE = "kitti_07_head160"
SAMPLE_FRAME = "000000"  # the paper's samples are KITTI 00 frame 0
DELTA_THRESHOLD = 1.25


@dataclass(frozen=True)
class PageInputs:
    """Resolved locations of the page's inputs (every one checked to exist)."""

    tum: Path
    kitti: Path
    samples: Path


def _existing(path: str | Path, what: str) -> Path:
    resolved = Path(path).expanduser().resolve()
    if not resolved.exists():
        raise FileNotFoundError(f"{what} {resolved} does not exist")
    return resolved


def resolve_page_inputs(sequences: str | None = None, tum_sequence: str | None = None,
                        kitti_sequence: str | None = None, samples: str | None = None) -> PageInputs:
    """Explicit paths win; ``None`` (or "") resolves: sequences via ``resolve_inputs()``, samples from ../shared."""
    folder = resolve_inputs(sequences=sequences or None).sequences
    if (not tum_sequence or not kitti_sequence) and folder is None:
        raise FileNotFoundError("no sequences folder: pass sequences= (or tum_sequence= and kitti_sequence=) or set "
                                "$FOD_SEQUENCES / provide ../shared/sequences")
    tum = _existing(tum_sequence or folder / TUM_SEQUENCE, "TUM sequence")
    kitti = _existing(kitti_sequence or folder / KITTI_SEQUENCE, "KITTI sequence")
    if not samples:  # $FOD_CORRUPTION_SAMPLES, ../shared/corruption_samples or a verified copy in the cache
        samples = resolve_input("corruption_samples").path
        if samples is None:
            raise FileNotFoundError("no corruption_samples folder: pass samples=, set $FOD_CORRUPTION_SAMPLES, "
                                    "provide ../shared or fetch it (python -m runners.fetch corruption_samples)")
    return PageInputs(tum=tum, kitti=kitti, samples=_existing(samples, "corruption samples folder"))


# --- temporal coherence ----------------------------------------------------------------------------------------

def temporal_coherence_table() -> pd.DataFrame:
    """One line per family and temporal option of what it does (geometry-aware: ``temporal_state``; image-space:
    ``TemporalMode.FIXED`` and ``TemporalMode.EVOLVING``); the default of both branches is an independent draw per
    frame from the seed."""
    rows = [{"branch": Branch.GEOMETRY_AWARE.value, "family": f.value, "option": "temporal_state (+ camera_pose)",
             "what it does": text} for f, text in TEMPORAL_BEHAVIOUR.items()]
    image_space = list(PAPER_IMAGE_SPACE) + [f for f in Family if f not in PAPER_IMAGE_SPACE]
    for option, statements in (("temporal=fixed", FIXED_TEMPORAL_BEHAVIOUR),
                               ("temporal=evolving", EVOLVING_TEMPORAL_BEHAVIOUR)):
        rows += [{"branch": Branch.IMAGE_SPACE.value, "family": f.value, "option": option,
                  "what it does": statements[f]} for f in image_space]
    return pd.DataFrame(rows)


# --- plane-sweep depth accuracy --------------------------------------------------------------------------------

@dataclass
class DepthPair:
    """True and estimated depth [m] of one frame (``estimate`` None with ``missing`` saying why)."""

    frame: int
    truth: np.ndarray | None
    estimate: np.ndarray | None
    missing: str | None = None


def plane_sweep_provider(depth_range_m: tuple[float, float] | None = None, cache_root: str | Path | None = None,
                         **settings: Any) -> CachedDepth:
    """The plane sweep (optionally with a scene depth range) behind the per-frame disk cache."""
    if depth_range_m is not None:
        settings = {"depth_min_m": float(depth_range_m[0]), "depth_max_m": float(depth_range_m[1]), **settings}
    return CachedDepth(PlaneSweepDepth(**settings), root=cache_root)


def depth_pairs(sequence: Any, frames: Iterable[int], provider: Any) -> list[DepthPair]:
    """Dataset depth and the provider's estimate per frame; a frame either cannot give stays missing, with why."""
    truth_provider = DatasetDepth()
    pairs = []
    for frame in tqdm(list(frames), desc=f"{provider.name} depth on {sequence.name}"):
        if not 0 <= int(frame) < len(sequence):
            raise ValueError(f"frame {frame} is outside sequence {sequence.name!r} ({len(sequence)} frames)")
        try:
            truth = truth_provider.depth(sequence, int(frame))
            estimate = provider.depth(sequence, int(frame))
        except MissingDepthError as error:
            pairs.append(DepthPair(int(frame), None, None, str(error)))
            continue
        pairs.append(DepthPair(int(frame), truth, estimate))
    return pairs


def accuracy_table(pairs: list[DepthPair]) -> pd.DataFrame:
    """Per frame: AbsRel, RMSE, delta<1.25 and coverage of the estimate, and of the oracle constant baseline
    (every estimated pixel set to the frame's true median depth) on the same pixels; missing frames keep NaN."""
    rows = []
    for pair in pairs:
        row: dict[str, Any] = {"frame": pair.frame, "missing": pair.missing}
        if pair.estimate is not None:
            row.update(depth_errors(pair.estimate, pair.truth))
            constant = np.where(np.isfinite(pair.estimate), np.nanmedian(np.where(pair.truth > 0, pair.truth, np.nan)),
                                np.nan)
            baseline = depth_errors(constant, pair.truth)
            row.update({"baseline_abs_rel": baseline["abs_rel"], "baseline_delta_1.25": baseline["delta_1.25"]})
        rows.append(row)
    columns = ["frame", "abs_rel", "rmse_m", "delta_1.25", "coverage", "pixels", "baseline_abs_rel",
               "baseline_delta_1.25", "missing"]
    return pd.DataFrame(rows).reindex(columns=columns)


def accuracy_summary(table: pd.DataFrame) -> pd.DataFrame:
    """Mean and median over evaluated frames, and how many frames were evaluated or missing."""
    metrics = ["abs_rel", "rmse_m", "delta_1.25", "coverage", "baseline_abs_rel", "baseline_delta_1.25"]
    evaluated = table[table["missing"].isna()]
    summary = evaluated[metrics].agg(["mean", "median"]).T
    summary["frames evaluated"] = len(evaluated)
    summary["frames missing"] = int(table["missing"].notna().sum())
    return summary


def relative_errors(pairs: list[DepthPair]) -> np.ndarray:
    """Signed relative errors (estimate - truth) / truth over every pixel valid in both maps of every pair."""
    chunks = []
    for pair in pairs:
        if pair.estimate is None:
            continue
        both = np.isfinite(pair.estimate) & (pair.estimate > 0) & np.isfinite(pair.truth) & (pair.truth > 0)
        chunks.append((pair.estimate[both] - pair.truth[both]) / pair.truth[both])
    return np.concatenate(chunks) if chunks else np.empty(0)


def plot_depth_example(sequence: Any, pair: DepthPair):
    """RGB, true depth, plane-sweep depth (same colour scale) and the relative error of one frame."""
    if pair.estimate is None:
        raise ValueError(f"frame {pair.frame} has no estimate ({pair.missing}); choose another example frame")
    truth = np.where(pair.truth > 0, pair.truth, np.nan)
    low, high = np.nanquantile(truth, [0.02, 0.98])
    error = (pair.estimate - truth) / truth
    fig, axes = plt.subplots(1, 4, figsize=(16, 3.4), constrained_layout=True)
    axes[0].imshow(sequence.read_frame(pair.frame, "rgb"))
    axes[0].set_title(f"{sequence.name} frame {pair.frame}")
    for ax, data, title in ((axes[1], truth, "true depth (Kinect) [m]"), (axes[2], pair.estimate,
                                                                           "plane-sweep depth [m]")):
        shown = ax.imshow(data, cmap="viridis", vmin=low, vmax=high)
        ax.set_title(title)
        fig.colorbar(shown, ax=ax, shrink=0.8)
    shown = axes[3].imshow(error, cmap="coolwarm", vmin=-0.5, vmax=0.5)
    axes[3].set_title("relative error (est - true) / true")
    fig.colorbar(shown, ax=axes[3], shrink=0.8)
    for ax in axes:
        ax.set_axis_off()
    return fig


def plot_error_histogram(pairs: list[DepthPair]):
    """Histogram of signed relative depth error over all evaluated frames, with the delta<1.25 bounds marked."""
    errors = relative_errors(pairs)
    if errors.size == 0:
        raise ValueError("no frame has both true and estimated depth: nothing to plot")
    fig, ax = plt.subplots(figsize=(7, 3.6), constrained_layout=True)
    ax.hist(np.clip(errors, -1.0, 1.0), bins=100, range=(-1.0, 1.0), color="tab:blue")
    for bound in (1 / DELTA_THRESHOLD - 1, DELTA_THRESHOLD - 1):
        ax.axvline(bound, color="black", linestyle="--", linewidth=1)
    frames = sum(p.estimate is not None for p in pairs)
    ax.set_xlabel("relative error (estimate - truth) / truth (clipped to +-1; dashed: delta < 1.25)")
    ax.set_ylabel("pixels")
    ax.set_title(f"plane-sweep depth error, {errors.size} pixels over {frames} frames")
    return fig


# --- fog: contrast retained by image-row band ------------------------------------------------------------------

def row_band_contrast(clean_gray: np.ndarray, corrupted_gray: np.ndarray, bands: int,
                      depth_m: np.ndarray | None = None) -> pd.DataFrame:
    """Per horizontal band (top to bottom): grey-level std of the corrupted over the clean image (contrast
    retained), and the band's median depth and depth coverage when a depth map is given."""
    if clean_gray.shape != corrupted_gray.shape:
        raise ValueError(f"clean {clean_gray.shape} and corrupted {corrupted_gray.shape} images differ in size")
    if not 1 <= bands <= clean_gray.shape[0]:
        raise ValueError(f"bands must be in 1..{clean_gray.shape[0]}, got {bands}")
    edges = np.linspace(0, clean_gray.shape[0], bands + 1).round().astype(int)
    rows = []
    for band, (top, bottom) in enumerate(zip(edges[:-1], edges[1:])):
        clean = clean_gray[top:bottom].astype(np.float64)
        corrupted = corrupted_gray[top:bottom].astype(np.float64)
        row = {"band": band, "row_start": int(top), "row_end": int(bottom),
               "contrast_retained": float(corrupted.std() / clean.std()) if clean.std() > 0 else np.nan}
        if depth_m is not None:
            part = depth_m[top:bottom]
            valid = np.isfinite(part) & (part > 0)
            row["median_depth_m"] = float(np.median(part[valid])) if valid.any() else np.nan
            row["depth_coverage"] = float(valid.mean())
        rows.append(row)
    return pd.DataFrame(rows)


def _read_gray(path: Path) -> np.ndarray:
    image = cv2.imread(str(path), cv2.IMREAD_GRAYSCALE)
    if image is None:
        raise ValueError(f"{path}: not a readable image")
    return image


def paper_fog_paths(samples_dir: Path, severity: int) -> tuple[Path, Path]:
    """(clean, fog) sample paths of KITTI 00 frame 0 in the authors' corruption_samples layout."""
    clean = samples_dir / "KITTI_CLEAN" / "00" / f"00_clean_00_{SAMPLE_FRAME}.png"
    fog = samples_dir / "KITTI_CORRUPTED_3D" / f"fog_00_{severity}" / f"fog_00_{severity}_00_{SAMPLE_FRAME}.png"
    for path in (clean, fog):
        if not path.is_file():
            raise FileNotFoundError(f"paper sample {path} does not exist (expected the corruption_samples layout)")
    return clean, fog


def paper_fog_bands(samples_dir: Path, severities: Iterable[int], bands: int) -> pd.DataFrame:
    """Contrast retained per row band by the paper's fog samples (KITTI 00 frame 0; no depth is known for it)."""
    tables = []
    for severity in severities:
        clean, fog = paper_fog_paths(Path(samples_dir), int(severity))
        table = row_band_contrast(_read_gray(clean), _read_gray(fog), bands)
        tables.append(table.assign(source="paper (KITTI 00 frame 0)", severity=int(severity)))
    return pd.concat(tables, ignore_index=True)


def our_fog(sequence: Any, frame: int, severities: Iterable[int], provider: Any, seed: int = 0):
    """Our fog on a frame with the provider's depth: (clean RGB, depth, {severity: fogged RGB})."""
    depth = provider.depth(sequence, frame)
    clean = sequence.read_frame(frame, "rgb")
    fogged = {int(s): apply_geometry("fog", clean, int(s), depth, seed, frame_index=frame,
                                     intrinsics=sequence.intrinsics) for s in severities}
    return clean, depth, fogged


def our_fog_bands(sequence: Any, frame: int, severities: Iterable[int], bands: int, provider: Any) -> pd.DataFrame:
    """Contrast retained per row band by our fog, with the band's median estimated depth."""
    clean, depth, fogged = our_fog(sequence, frame, severities, provider)
    gray = cv2.cvtColor(clean, cv2.COLOR_RGB2GRAY)
    tables = [row_band_contrast(gray, cv2.cvtColor(out, cv2.COLOR_RGB2GRAY), bands, depth)
              .assign(source=f"ours ({sequence.name} frame {frame}, {provider.name} depth)", severity=s)
              for s, out in fogged.items()]
    return pd.concat(tables, ignore_index=True)


def fog_depth_trend(bands_table: pd.DataFrame) -> pd.DataFrame:
    """Per source and severity: how retained contrast changes down the image (toward the near road in a street
    scene), Spearman correlations with row and (where known) depth, and the verdict they imply."""
    rows = []
    for (source, severity), group in bands_table.groupby(["source", "severity"], sort=False):
        by_row = stats.spearmanr(group["band"], group["contrast_retained"]).statistic
        row = {"source": source, "severity": severity,
               "top band retained": group["contrast_retained"].iloc[0],
               "bottom band retained": group["contrast_retained"].iloc[-1],
               "spearman(row downward, retained)": by_row}
        if "median_depth_m" in group and group["median_depth_m"].notna().sum() >= 3:
            known = group.dropna(subset=["median_depth_m"])
            row["spearman(band depth, retained)"] = stats.spearmanr(known["median_depth_m"],
                                                                   known["contrast_retained"]).statistic
            row["spearman(row downward, band depth)"] = stats.spearmanr(known["band"],
                                                                       known["median_depth_m"]).statistic
        if np.isnan(by_row):
            row["verdict"] = "undetermined (constant contrast across rows)"
        elif by_row > 0:
            row["verdict"] = "near (lower) rows keep more contrast: haze grows with distance"
        else:
            row["verdict"] = "near (lower) rows lose more contrast: haze shrinks with distance"
        rows.append(row)
    return pd.DataFrame(rows)


def plot_fog_bands(bands_table: pd.DataFrame):
    """Contrast retained against image row (band centre), one line per source and severity."""
    fig, ax = plt.subplots(figsize=(7, 4.2), constrained_layout=True)
    for (source, severity), group in bands_table.groupby(["source", "severity"], sort=False):
        centre = (group["row_start"] + group["row_end"]) / 2 / group["row_end"].max()
        style = "-" if source.startswith("paper") else "--"
        ax.plot(group["contrast_retained"], centre, style, marker="o", label=f"{source}, severity {severity}")
    ax.invert_yaxis()
    ax.set_ylabel("band centre, fraction of height (top far, bottom near)")
    ax.set_xlabel("contrast retained (std fog / std clean)")
    ax.legend(fontsize=7, loc="best")
    return fig


def plot_fog_samples(samples_dir: Path, sequence: Any, frame: int, severities: list[int], provider: Any):
    """The paper's clean and fog samples (KITTI 00, top) above ours (clean, estimated depth, fog; bottom)."""
    clean, depth, fogged = our_fog(sequence, frame, severities, provider)
    columns = len(severities) + 2
    fig, axes = plt.subplots(2, columns, figsize=(4.2 * columns, 3.0), constrained_layout=True)
    axes[0, 0].imshow(_read_gray(paper_fog_paths(Path(samples_dir), severities[0])[0]), cmap="gray", vmin=0, vmax=255)
    axes[0, 0].set_title("paper: clean KITTI 00 frame 0", fontsize=9)
    axes[0, 1].text(0.5, 0.5, "no depth published\nfor this frame", ha="center", va="center", fontsize=9)
    axes[1, 0].imshow(clean)
    axes[1, 0].set_title(f"ours: clean {sequence.name} frame {frame}", fontsize=9)
    shown = axes[1, 1].imshow(depth, cmap="viridis")
    axes[1, 1].set_title(f"ours: {provider.name} depth [m] (blank: rejected)", fontsize=9)
    fig.colorbar(shown, ax=axes[1, 1], shrink=0.8)
    for column, severity in enumerate(severities, start=2):
        axes[0, column].imshow(_read_gray(paper_fog_paths(Path(samples_dir), severity)[1]), cmap="gray",
                               vmin=0, vmax=255)
        axes[0, column].set_title(f"paper: fog severity {severity}", fontsize=9)
        axes[1, column].imshow(fogged[int(severity)])
        axes[1, column].set_title(f"ours: fog severity {severity}", fontsize=9)
    for ax in axes.ravel():
        ax.set_axis_off()
    return fig


def fog_bands_table(samples_dir: Path, sequence: Any, frame: int, severities: Iterable[int], bands: int,
                    provider: Any) -> pd.DataFrame:
    """The paper's fog samples and ours, contrast retained per row band, in one long table."""
    severities = [int(s) for s in severities]
    return pd.concat([paper_fog_bands(samples_dir, severities, bands),
                      our_fog_bands(sequence, frame, severities, bands, provider)], ignore_index=True)


def fog_inputs(inputs: PageInputs, severities: Iterable[int]) -> list[Path]:
    """Files and folders the fog comparison reads (for the figure sidecars)."""
    paths: list[Path] = [inputs.kitti]
    for severity in severities:
        clean, fog = paper_fog_paths(inputs.samples, int(severity))
        paths += [clean] if clean not in paths else []
        paths.append(fog)
    return paths
