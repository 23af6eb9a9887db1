"""Figures and tables for the corruption-samples page: clean vs every family, and the paper's samples vs ours."""
from __future__ import annotations

import re
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Callable, Iterable

import numpy as np
import pandas as pd

from analysis.core import record_cache
from runners.atomic_io import atomic_write_bytes, sha256_bytes, sha256_file
from runners.config import cache_dir
from runners.corruptions.code_version import corruption_code_version
from runners.corruptions.depth import default_provider
from runners.corruptions.generate import corrupt_single_frame
from runners.corruptions.image_space import apply_image_space
from runners.sequence_io import Sequence, SequenceError, encode_png, load_sequence, read_image
from runners.vocabulary import Branch, Condition, archive_run_name, conditions_for, paper_conditions

PAPER_SAMPLE_FOLDERS = {Branch.IMAGE_SPACE: "KITTI_CORRUPTED_2D", Branch.GEOMETRY_AWARE: "KITTI_CORRUPTED_3D",
                        Branch.COMPOUND: "KITTI_MIXED"}
PAPER_CLEAN_FRAME = Path("KITTI_CLEAN") / "00" / "00_clean_00_000000.png"


@dataclass
class SampleRow:
    """One family on one frame: the corrupted image per severity, or the reason it is missing."""

    branch: Branch
    family: str
    images: dict[int, np.ndarray] = field(default_factory=dict)
    missing: dict[int, str] = field(default_factory=dict)



def _finish_image_grid(fig, axes, title: str):
    """Hide the ticks of an image grid and give it a title, leaving room for it."""
    for ax in axes.ravel():
        ax.set_xticks([])
        ax.set_yticks([])
    fig.suptitle(title, fontsize=9)
    fig.tight_layout(rect=(0, 0, 1, 1 - 0.45 / fig.get_figheight()))  # room for the title
    return fig

def slug(text: str) -> str:
    """Lower-case figure-id fragment: letters and digits joined by single hyphens."""
    return re.sub(r"[^a-z0-9]+", "-", text.lower()).strip("-")


def thumbnail(image: np.ndarray, max_width: int = 320) -> np.ndarray:
    """A display copy no wider than ``max_width`` (area averaging), so page figures stay small."""
    import cv2

    if image.shape[1] <= max_width:
        return image
    height = max(1, round(image.shape[0] * max_width / image.shape[1]))
    return cv2.resize(image, (max_width, height), interpolation=cv2.INTER_AREA)


def sample_cache_dir() -> Path:
    """Where the pages' corrupted sample frames are cached (``<cache>/samples``), one PNG per content key."""
    return cache_dir() / "samples"


def cached_frame(parts: dict[str, Any], compute: Callable[[], np.ndarray],
                 cache_root: str | Path | None = None) -> np.ndarray:
    """``compute()``, or the frame cached under the content key of ``parts`` and the corruption code.

    ``parts`` must name everything the frame depends on (input hashes, family, severity, seed, backend); the
    PNG is lossless, written atomically, and an unreadable one is recomputed. A failing ``compute`` is not
    cached (its reason is shown again on the next run)."""
    key = record_cache.content_key({**parts, "code": corruption_code_version()})
    path = Path(cache_root if cache_root is not None else sample_cache_dir()) / f"{key[:40]}.png"
    if path.is_file():
        try:
            return read_image(path, "unchanged")
        except SequenceError:  # truncated or undecodable: recompute
            pass
    image = compute()
    atomic_write_bytes(path, encode_png(image, path))
    return image


def sequence_digest(sequence: Sequence) -> str:
    """sha256 over a sequence's frames, depth maps and metadata files: what a corrupted frame can depend on."""
    files = list(sequence.frame_paths) + [p for p in (sequence.depth_paths or []) if p is not None]
    files += list(sequence.metadata_files)
    return sha256_bytes("".join(f"{Path(f).name}:{sha256_file(f)}" for f in files).encode())


def _depth_identity(provider: Any) -> dict[str, Any] | None:
    if provider is None:
        return None
    parameters = provider.parameters() if hasattr(provider, "parameters") else {}
    return {"provider": getattr(provider, "name", type(provider).__name__), "parameters": parameters}


def sample_rows(sequence: Sequence, conditions: list[Condition], frame_index: int, *, depth_provider: Any = None,
                backend: str = "fast", cache: bool = True) -> list[SampleRow]:
    """Corrupt one frame under every condition (the same seeds as generation); failures kept as reasons.
    ``cache``: frames are read from / written to the content-addressed sample cache (:func:`cached_frame`)."""
    rows: dict[tuple[Branch, str], SampleRow] = {}
    digest = sequence_digest(sequence) if cache else ""
    for condition in conditions:
        row = rows.setdefault((condition.branch, condition.family), SampleRow(condition.branch, condition.family))
        provider = depth_provider if condition.branch is not Branch.IMAGE_SPACE else None

        def compute(condition: Condition = condition, provider: Any = provider) -> np.ndarray:
            return corrupt_single_frame(sequence, condition.family, condition.severity, frame_index,
                                        branch=condition.branch, backend=backend, depth_provider=provider)
        parts = {"kind": "sequence_sample", "sequence": sequence.name, "inputs": digest, "frame": frame_index,
                 "branch": condition.branch.value, "family": condition.family, "severity": condition.severity,
                 "backend": backend, "depth": _depth_identity(provider)}
        try:
            row.images[condition.severity] = cached_frame(parts, compute) if cache else compute()
        except Exception as error:  # noqa: BLE001 - shown on the page as the reason this tile is missing
            row.missing[condition.severity] = f"{type(error).__name__}: {error}"
    return list(rows.values())


def plot_sample_grid(clean: np.ndarray, rows: list[SampleRow], severities: Iterable[int], title: str):
    """Rows = families, columns = clean + each severity; missing tiles say why."""
    import matplotlib.pyplot as plt

    severities = list(severities)
    aspect = clean.shape[0] / clean.shape[1]
    fig, axes = plt.subplots(len(rows), len(severities) + 1, squeeze=False,
                             figsize=(2.4 * (len(severities) + 1), 2.4 * aspect * len(rows) + 0.8))
    for r, row in enumerate(rows):
        axes[r, 0].imshow(thumbnail(clean), cmap="gray" if clean.ndim == 2 else None, vmin=0, vmax=255)
        axes[r, 0].set_ylabel(row.family.replace("_", "\n", 1), fontsize=6)
        for c, severity in enumerate(severities, start=1):
            ax = axes[r, c]
            if severity in row.images:
                ax.imshow(thumbnail(row.images[severity]), vmin=0, vmax=255)
            else:
                ax.text(0.5, 0.5, "missing:\n" + row.missing.get(severity, "not computed")[:80], ha="center",
                        va="center", fontsize=5, wrap=True, transform=ax.transAxes)
            if r == 0:
                ax.set_title(f"severity {severity}", fontsize=8)
        if r == 0:
            axes[r, 0].set_title("clean", fontsize=8)
    return _finish_image_grid(fig, axes, title)


def _paper_frame(clean: np.ndarray, condition: Condition, backend: str) -> np.ndarray:
    """Ours for one paper sample: the condition on the lone clean KITTI 00 frame, seed 0 (no depth, no poses)."""
    if condition.branch is Branch.IMAGE_SPACE:
        return apply_image_space(clean, condition.family, condition.severity, seed=0, backend=backend)
    if condition.branch is Branch.GEOMETRY_AWARE:
        from runners.corruptions.geometry_aware import apply_geometry

        return apply_geometry(condition.family, np.stack([clean] * 3, -1), condition.severity, None, 0)
    from runners.corruptions.compound import apply_compound

    return apply_compound(condition.family, np.stack([clean] * 3, -1), condition.severity, None, 0, backend=backend)


def paper_sample_table(samples_dir: Path, *, backend: str = "library",
                       cache: bool = True) -> tuple[pd.DataFrame, list[dict[str, Any]]]:
    """Every paper sample of KITTI 00 frame 0 beside ours (same clean frame); stats per sample.

    Ours is computed when the family needs no depth (a single KITTI 00 frame has no depth and no poses here);
    otherwise the row says why it is missing. Returns (table, tiles for plotting).
    """
    samples_dir = Path(samples_dir)
    clean = read_image(samples_dir / PAPER_CLEAN_FRAME, "gray")
    clean_sha = sha256_file(samples_dir / PAPER_CLEAN_FRAME)
    records, tiles = [], []
    for condition in paper_conditions():  # every severity (vocabulary.SEVERITIES)
        folder = samples_dir / PAPER_SAMPLE_FOLDERS[condition.branch] / archive_run_name(condition)
        files = sorted(folder.glob("*.png")) if folder.is_dir() else []
        if not files:
            continue
        published = read_image(files[0], "rgb")
        ours, reason = None, ""
        parts = {"kind": "paper_sample", "clean": clean_sha, "branch": condition.branch.value,
                 "family": condition.family, "severity": condition.severity, "seed": 0, "backend": backend}
        try:
            ours = cached_frame(parts, lambda c=condition: _paper_frame(clean, c, backend)) if cache else \
                _paper_frame(clean, condition, backend)
        except LookupError as error:  # MissingDepthError: a lone KITTI 00 frame has no depth and no poses
            reason = f"needs depth, and KITTI 00 frame 0 alone has neither depth nor poses ({error})"
        except Exception as error:  # noqa: BLE001 - reported in the table
            reason = f"{type(error).__name__}: {error}"
        record = {"branch": condition.branch.value, "family": condition.family, "severity": condition.severity,
                  "paper_sample": files[0].name,
                  "paper_mean_abs_change": float(np.abs(published.astype(float) - clean[..., None]).mean())}
        if ours is not None:
            diff = np.abs(ours.astype(int) - published.astype(int))
            record.update(ours_mean_abs_change=float(np.abs(ours.astype(float) - clean[..., None]).mean()),
                          identical_fraction=float(np.mean(diff == 0)), max_abs_diff=int(diff.max()),
                          missing_reason="")
        else:
            record.update(ours_mean_abs_change=np.nan, identical_fraction=np.nan, max_abs_diff=np.nan,
                          missing_reason=reason)
        records.append(record)
        tiles.append({"label": condition.label, "paper": published, "ours": ours, "reason": reason})
    return pd.DataFrame.from_records(records), tiles


def plot_paper_comparison(tiles: list[dict[str, Any]], title: str):
    """Columns: the paper's sample, ours, |difference| (amplified x4); one row per sample."""
    import matplotlib.pyplot as plt

    aspect = tiles[0]["paper"].shape[0] / tiles[0]["paper"].shape[1] if tiles else 0.3
    fig, axes = plt.subplots(max(len(tiles), 1), 3, squeeze=False, figsize=(11, 3.7 * aspect * len(tiles) + 0.8))
    for r, tile in enumerate(tiles):
        axes[r, 0].imshow(thumbnail(tile["paper"]))
        axes[r, 0].set_ylabel(tile["label"], fontsize=6)
        if tile["ours"] is not None:
            axes[r, 1].imshow(thumbnail(tile["ours"]))
            diff = np.abs(tile["ours"].astype(int) - tile["paper"].astype(int)).max(axis=2)
            axes[r, 2].imshow(thumbnail(np.clip(diff * 4, 0, 255).astype(np.uint8)), cmap="magma", vmin=0, vmax=255)
        else:
            axes[r, 1].text(0.5, 0.5, "ours missing:\n" + tile["reason"][:90], ha="center", va="center",
                            fontsize=5, wrap=True, transform=axes[r, 1].transAxes)
        if r == 0:
            for ax, name in zip(axes[0], ("paper sample", "ours (same clean frame)", "|ours - paper| x4")):
                ax.set_title(name, fontsize=8)
    return _finish_image_grid(fig, axes, title)


def sample_pages(sequence_paths: Iterable[str | Path], families: list[str] | None, severities: Iterable[int],
                 frame_index: int, *, backend: str = "fast") -> list[dict[str, Any]]:
    """One figure per (sequence, branch): clean beside each family at each severity. Returns figure records."""
    severities = list(severities)
    pages = []
    for path in sequence_paths:
        sequence = load_sequence(path)
        conditions = conditions_for(families, severities)
        needs_depth = any(c.branch is not Branch.IMAGE_SPACE for c in conditions)
        provider = default_provider(sequence) if needs_depth else None
        rows = sample_rows(sequence, conditions, frame_index, depth_provider=provider, backend=backend)
        clean = sequence.read_frame(frame_index, "rgb")
        for branch, branch_rows in rows_by_branch(rows):
            title = f"{sequence.name} frame {frame_index}: {branch.value} families"
            depth_note = "" if branch is Branch.IMAGE_SPACE or provider is None else \
                f"; depth from {getattr(provider, 'name', type(provider).__name__)}"
            pages.append(grid_page(f"fig-samples-{slug(sequence.name)}-{slug(branch.value)}", clean, branch_rows,
                                   severities, title,
                                   caption=f"{title}, severities {severities} (seeds as in generation{depth_note}).",
                                   inputs=[sequence.frame_paths[frame_index]] + list(sequence.metadata_files)))
    return pages


def rows_by_branch(rows: Iterable[SampleRow]) -> list[tuple[Branch, list[SampleRow]]]:
    """The rows of each branch that has any, in the report's branch order."""
    rows = list(rows)
    grouped = [(b, [r for r in rows if r.branch is b]) for b in (Branch.IMAGE_SPACE, Branch.GEOMETRY_AWARE,
                                                                 Branch.COMPOUND)]
    return [(branch, branch_rows) for branch, branch_rows in grouped if branch_rows]


def grid_page(figure_id: str, clean: np.ndarray, rows: list[SampleRow], severities: list[int], title: str, *,
              caption: str, inputs: list[Path]) -> dict[str, Any]:
    """A figure record for :func:`save_pages`: the grid of ``rows`` and the reason of every missing tile."""
    return {"figure_id": figure_id, "figure": plot_sample_grid(clean, rows, severities, title), "caption": caption,
            "inputs": inputs,
            "missing": {f"{row.family}/s{s}": why for row in rows for s, why in row.missing.items()}}


def save_pages(pages: list[dict[str, Any]], *, notebook: str, parameters: dict[str, Any],
               dpi: int = 80) -> pd.DataFrame:
    """Save every page figure through analysis.core.provenance.save_figure; a table of what was written."""
    from analysis.core.provenance import save_figure

    rows = []
    for page in pages:
        save_figure(page["figure"], page["figure_id"], notebook=notebook, parameters=parameters,
                    inputs=page["inputs"], caption=page["caption"], dpi=dpi)
        rows.append({"figure": page["figure_id"], "missing_tiles": len(page.get("missing", {})),
                     "missing_detail": "; ".join(f"{k}: {v}" for k, v in page.get("missing", {}).items())[:300]})
    return pd.DataFrame(rows)


def resolve_page_inputs(sequences: str, sequence_names: list[str], samples: str) -> tuple[list[Path], Path | None]:
    """Sequence folders (from ``sequences`` or the configured location) and the paper-samples folder, if any."""
    from runners.config import resolve_input, sequence_folder

    paths = [sequence_folder(name, sequences) for name in sequence_names]
    # "" : $FOD_CORRUPTION_SAMPLES, ../shared/corruption_samples or a verified fetched copy in the cache (no download)
    samples_dir = Path(samples) if samples else resolve_input("corruption_samples").path
    return paths, (samples_dir if samples_dir is not None and samples_dir.is_dir() else None)


def paper_comparison(samples_dir: Path | None, *, backend: str = "library") -> tuple[pd.DataFrame, list[dict]]:
    """The comparison table and one figure per branch; empty (with a reason row) when no samples are present."""
    if samples_dir is None:
        return pd.DataFrame([{"missing_reason": "the paper's corruption_samples folder is not available"}]), []
    table, tiles = paper_sample_table(samples_dir, backend=backend)
    pages = []
    for branch in (Branch.IMAGE_SPACE, Branch.GEOMETRY_AWARE, Branch.COMPOUND):
        branch_tiles = [t for t in tiles if t["label"].startswith(branch.value + "/")]
        if not branch_tiles:
            continue
        title = f"KITTI 00 frame 0: the paper's {branch.value} samples beside ours"
        pages.append({"figure_id": f"fig-paper-samples-{slug(branch.value)}",
                      "figure": plot_paper_comparison(branch_tiles, title),
                      "caption": f"{title} (ours from the paper's clean frame, seed 0, {backend} backend).",
                      "inputs": [samples_dir / PAPER_CLEAN_FRAME, samples_dir / PAPER_SAMPLE_FOLDERS[branch]],
                      "missing": {t["label"]: t["reason"] for t in branch_tiles if t["ours"] is None}})
    return table, pages


def temporal_behaviour_table() -> pd.DataFrame:
    """Per image-space family: stochastic or not, and what the fixed and evolving temporal modes do."""
    from runners.corruptions.fast_paths import FAST_PATHS
    from runners.corruptions.registry import (
        EVOLVING_TEMPORAL_BEHAVIOUR,
        FIXED_TEMPORAL_BEHAVIOUR,
        PAPER_IMAGE_SPACE,
        STOCHASTIC,
        Family,
    )

    return pd.DataFrame([{"family": f.value, "in_paper": f in PAPER_IMAGE_SPACE, "stochastic": f in STOCHASTIC,
                          "fast_path": f.value in FAST_PATHS, "temporal_fixed": FIXED_TEMPORAL_BEHAVIOUR[f],
                          "temporal_evolving": EVOLVING_TEMPORAL_BEHAVIOUR[f]}
                         for f in Family])
