"""Tables and figures for the generation page: what was written, read back from disk and checked frame by frame."""
from __future__ import annotations

import json
from pathlib import Path
from typing import Any, Iterable

import numpy as np
import pandas as pd

from analysis.core import record_cache
from analysis.live.corruption_samples import SampleRow, grid_page, rows_by_branch, sequence_digest, slug
from runners.atomic_io import sha256_file
from runners.config import cache_dir
from runners.corruptions.code_version import corruption_code_version
from runners.corruptions.generate import MANIFEST_NAME, GenerationResult, corrupt_single_frame
from runners.corruptions.variant_plan import GenerationPlan
from runners.sequence_io import output_frame_path, read_image
from runners.vocabulary import Branch

READBACK_SCHEMA = "readback-v1"
VERDICT_COLUMNS = ("recomputed_alone_identical", "note")

FIGURE_PREFIX = "fig-generated"
TABLE_PREFIX = "tbl-generated-variants"


def table_id(plan) -> str:
    """The generation table's artifact id, per sequence: two pages of one notebook (KITTI, TUM) writing one id
    would overwrite each other's table, and each build would re-execute one of them to restore its own."""
    return f"{TABLE_PREFIX}-{slug(plan.sequence.name)}"


def plan_table(plan: GenerationPlan) -> pd.DataFrame:
    """One row per planned variant: condition and output folder (relative to the plan's root)."""
    return pd.DataFrame([{"branch": c.branch.value, "family": c.family, "severity": c.severity,
                          "folder": str(Path(spec.out_dir).relative_to(plan.output_root))}
                         for c, spec in zip(plan.conditions, plan.specs)])


def plan_summary(plan: GenerationPlan) -> pd.DataFrame:
    """One row per branch: its families, severities and number of planned variants."""
    table = plan_table(plan)
    return (table.groupby("branch", sort=False)
            .agg(families=("family", lambda f: ", ".join(dict.fromkeys(f))),
                 severities=("severity", lambda s: ", ".join(map(str, sorted(set(s))))),
                 variants=("folder", "count"))
            .assign(frames_per_variant=len(plan.sequence)).reset_index())


def generation_summary(generation: pd.DataFrame) -> pd.DataFrame:
    """Per branch: variants by status, frames written, whether all are complete, and the depth sources used."""
    counts = generation.pivot_table(index="branch", columns="status", values="family", aggfunc="count",
                                    fill_value=0, sort=False)
    totals = generation.groupby("branch", sort=False).agg(
        frames_written=("frames_written", "sum"), all_complete=("complete", "all"),
        depth_sources=("depth_source", lambda d: ", ".join(sorted({x for x in d if x})) or "none"),
        elapsed_s=("elapsed_s", "max"))
    return counts.join(totals).reset_index()


def generation_table(plan: GenerationPlan, results: list[GenerationResult]) -> pd.DataFrame:
    """One row per variant: what generation did, frames written, speed, and the manifest's key facts."""
    rows = []
    for condition, result in zip(plan.conditions, results):
        manifest = json.loads(result.manifest_path.read_text(encoding="utf-8"))
        depth = manifest["parameters"].get("depth_source") or {}
        rows.append({"branch": condition.branch.value, "family": condition.family, "severity": condition.severity,
                     "status": result.status, "frames_written": result.frames_written,
                     "frames": result.frames_total, "complete": bool(manifest.get("complete")),
                     "depth_source": depth.get("provider", ""), "temporal": manifest["parameters"]["temporal"],
                     "elapsed_s": round(result.elapsed_s, 2),
                     "manifest": str(result.manifest_path.relative_to(plan.output_root))})
    return pd.DataFrame(rows)


def _written_frame(plan: GenerationPlan, spec_index: int, frame_index: int) -> np.ndarray:
    spec = plan.specs[spec_index]
    return read_image(output_frame_path(plan.sequence, Path(spec.out_dir), frame_index), "rgb")


def readback_cache_dir() -> Path:
    """Where the recomputation verdicts of :func:`readback_check` live (``<cache>/readback``)."""
    return cache_dir() / "readback"


def readback_check(plan: GenerationPlan, frame_indices: Iterable[int], *, cache: bool = True,
                   cache_root: str | Path | None = None) -> pd.DataFrame:
    """For each variant and frame: does the file on disk match its manifest hash, and does recomputing that frame
    alone (:func:`corrupt_single_frame`, same seed) give the same pixels? Stateful temporal modes of the
    geometry-aware and compound families depend on earlier frames, so they are reported as not recomputable.

    The recomputation is a pure function of the variant's parameters, its inputs (frames, depth maps,
    calibration), the frame on disk and the corruption code, so its verdict is cached under their content key
    (``record_cache``): an unchanged re-run reads it (the hash check is always redone), a changed frame, input
    or corruption recomputes it.
    """
    folder = Path(cache_root) if cache_root is not None else readback_cache_dir()
    version = corruption_code_version() if cache else ""
    inputs = sequence_digest(plan.sequence) if cache else ""  # frames, depth maps and calibration as read now
    rows = []
    for number, (condition, spec) in enumerate(zip(plan.conditions, plan.specs)):
        out = Path(spec.out_dir)
        manifest = json.loads((out / MANIFEST_NAME).read_text(encoding="utf-8"))
        hashes = manifest.get("output_sha256") or []
        for index in frame_indices:
            path = output_frame_path(plan.sequence, out, index)
            on_disk = sha256_file(path)
            row: dict[str, Any] = {"branch": condition.branch.value, "family": condition.family,
                                   "severity": condition.severity, "frame": index,
                                   "hash_matches_manifest": index < len(hashes) and on_disk == hashes[index]}
            key = record_cache.content_key({"parameters": manifest.get("parameters"), "frame": index,
                                            "input": (manifest.get("input") or {}).get("digest"), "inputs": inputs,
                                            "on_disk": on_disk, "code": version})
            name = slug(f"{condition.branch.value}-{condition.family}-s{condition.severity}-frame{index}")
            record_path = record_cache.record_file(folder, name, key)
            cached = record_cache.read_record(record_path, key, READBACK_SCHEMA) if cache else None
            verdict = cached["verdict"] if cached is not None else _recompute(plan, number, condition, index)
            if cache and cached is None:
                record_cache.write_record(record_path, {"schema": READBACK_SCHEMA, "key": key, "verdict": verdict})
            rows.append({**row, **{column: verdict[column] for column in VERDICT_COLUMNS}})
    return pd.DataFrame(rows)


def _recompute(plan: GenerationPlan, number: int, condition: Any, index: int) -> dict[str, Any]:
    """Whether frame ``index`` of variant ``number``, recomputed alone, equals the file (None: not recomputable)."""
    try:
        alone = corrupt_single_frame(plan.sequence, condition.family, condition.severity, index,
                                     branch=condition.branch, temporal=plan.temporal, repeat=plan.repeat,
                                     depth_provider=plan.depth_provider
                                     if condition.branch is not Branch.IMAGE_SPACE else None)
    except ValueError as error:
        return {"recomputed_alone_identical": None, "note": str(error)}
    return {"recomputed_alone_identical": bool(np.array_equal(alone, _written_frame(plan, number, index))),
            "note": ""}


def readback_failures(check: pd.DataFrame) -> pd.DataFrame:
    """The rows of :func:`readback_check` where the file or its recomputation disagrees (empty: all agree)."""
    recomputed = check["recomputed_alone_identical"]
    return check[~check["hash_matches_manifest"].astype(bool) | (recomputed.notna() & (recomputed != True))]  # noqa: E712


def readback_pages(plan: GenerationPlan, frame_index: int) -> list[dict[str, Any]]:
    """One figure per branch: the clean frame beside every family and severity, as read back from the written
    folders (what a tracker will see). Returns figure records for ``corruption_samples.save_pages``."""
    severities = sorted({c.severity for c in plan.conditions})
    rows: dict[tuple[Branch, str], SampleRow] = {}
    for number, condition in enumerate(plan.conditions):
        row = rows.setdefault((condition.branch, condition.family), SampleRow(condition.branch, condition.family))
        try:
            row.images[condition.severity] = _written_frame(plan, number, frame_index)
        except Exception as error:  # noqa: BLE001 - the tile says why it is missing
            row.missing[condition.severity] = f"{type(error).__name__}: {error}"
    clean = plan.sequence.read_frame(frame_index, "rgb")
    pages = []
    for branch, branch_rows in rows_by_branch(rows.values()):
        title = f"{plan.sequence.name}, generated folders, frame {frame_index}: {branch.value}"
        pages.append(grid_page(f"{FIGURE_PREFIX}-{slug(plan.sequence.name)}-{slug(branch.value)}", clean, branch_rows,
                               severities, title,
                               caption=f"{title} (read back from disk, temporal mode {plan.temporal.value}).",
                               inputs=[output_frame_path(plan.sequence, Path(s.out_dir), frame_index)
                                       for c, s in zip(plan.conditions, plan.specs) if c.branch is branch]))
    return pages
