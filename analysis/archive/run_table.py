"""The run table: one row per design-grid cell x method, with status, evidence, evo metrics and archived values."""
from __future__ import annotations

import io
import json
from pathlib import Path

import numpy as np
import pandas as pd

from analysis.archive.archive_layout import (
    FRAME_LIST_NAME,
    RUN_TIME_NAME,
    STDOUT_NAME,
    TRAJECTORY_NAME,
    Group,
    RunLocation,
    locate_runs,
)
from analysis.archive.ground_truth import FOURSEASONS_REFERENCE, GroundTruth, load_ground_truths
from analysis.archive.run_status import RunStatus, Verdict, execution_verdict, validity
from analysis.core.convention import EvaluationConvention, convention_from
from analysis.core.degeneracy import DEGENERACY_COLUMNS, VERDICT_COLUMN, VERDICT_REASON_COLUMN, verdict_columns
from analysis.core.evaluate import EvalTask, evaluate_runs
from analysis.core.null_model import NULL_COLUMNS, attach_nulls
from runners.atomic_io import atomic_write_bytes, sha256_file
from runners.config import cache_dir, resolve_inputs, shared_dir
from runners.trajectory_io import EmptyTrajectoryError, TrajectoryFormatError, read_frame_list, read_tum_array

COLUMNS = [
    "run_id", "group", "branch", "method", "sequence", "condition", "severity", "status", "status_message",
    "valid", "ape_rmse", "rpe_rmse", "metric_source", "n_est", "n_gt", "n_assoc", "coverage", "t_first", "t_last",
    "time_span_s", "archived_ape", "archived_rpe", "archived_coverage_pct", "run_dir", "est_path", "gt_path",
    "source_files",
    # extra evidence columns (after the agreed schema)
    "archived_status", "consolidation_status", "exp_log", "alternatives", "n_frames", "frame_times_max_dev_s",
    "gt_source", "evidence_notes",
    # failure or drift (analysis.core.degeneracy): no-information APE, APE ratio, thirds' scales, path length, local
    # drift, the run's null (analysis.core.null_model) and the verdict with its reason
    *DEGENERACY_COLUMNS, *NULL_COLUMNS, VERDICT_COLUMN, VERDICT_REASON_COLUMN,
]
FLOAT_COLUMNS = ["ape_rmse", "rpe_rmse", "coverage", "t_first", "t_last", "time_span_s", "archived_ape",
                 "archived_rpe", "archived_coverage_pct", "frame_times_max_dev_s", *DEGENERACY_COLUMNS, *NULL_COLUMNS]
INT_COLUMNS = ["severity", "n_est", "n_gt", "n_assoc", "n_frames"]
SUMMARY_GLOB = "Results_Consolidated/*/*/summary.csv"


def run_table_path() -> Path:
    """Where ``build_run_table(cache=True)`` leaves the table as CSV."""
    return cache_dir() / "run_table" / "run_table.csv"


def manifest_checksums(manifest: pd.DataFrame | str | Path | None = None) -> dict[str, str] | None:
    """Archive-relative path -> sha256 from the archive manifest (project manifest, else ``shared``'s)."""
    if isinstance(manifest, pd.DataFrame):
        table = manifest
    elif manifest is not None:
        table = pd.read_csv(manifest, sep="\t", dtype=str)
    else:
        from analysis.archive.archive_source import ArchiveError, archive_files
        try:
            table = archive_files()
        except ArchiveError:
            shared = shared_dir()
            fallback = shared / "archive" / "MANIFEST.tsv" if shared else None
            if fallback is None or not fallback.is_file():
                return None
            table = pd.read_csv(fallback, sep="\t", dtype=str)
    return dict(zip(table["path"], table["sha256"]))


SUMMARY_COLUMNS = {"group", "method", "sequence", "status", "ape_rmse", "rpe_rmse", "coverage_pct"}


def read_archived_summaries(archive_root: str | Path,
                            problems: dict[tuple[str, str], str] | None = None) -> dict[tuple[str, str, str], dict]:
    """Archived metrics of every ``summary.csv`` row, by (group, method, sequence folder).

    ``problems``: when given, an unreadable summary is recorded there by (group, method) and skipped.
    """
    root = Path(archive_root)
    out: dict[tuple[str, str, str], dict] = {}
    for path in sorted(root.glob(SUMMARY_GLOB)):
        rel = path.relative_to(root).as_posix()
        try:
            table = pd.read_csv(path, dtype={"sequence": str, "kitti_seq": str, "status": str})
            missing = SUMMARY_COLUMNS - set(table.columns)
            if missing:
                raise ValueError(f"{rel}: summary lacks columns {sorted(missing)}")
            for col in ("ape_rmse", "rpe_rmse", "coverage_pct"):
                table[col] = pd.to_numeric(table[col], errors="raise")
        except (ValueError, OSError, pd.errors.ParserError, UnicodeDecodeError) as exc:
            if problems is None:
                raise
            problems[(path.parent.parent.name, path.parent.name)] = f"unreadable archived summary {rel}: {exc}"
            continue
        for rec in table.to_dict("records"):
            out[(rec["group"], rec["method"], rec["sequence"])] = {**rec, "summary_path": rel}
    return out


class _Hasher:
    """sha256 of archive files, each hashed once per build."""

    def __init__(self, root: Path):
        self.root, self.memo = root, {}

    def __call__(self, rel: str) -> str:
        if rel not in self.memo:
            self.memo[rel] = sha256_file(self.root / rel)
        return self.memo[rel]


def _source_files(loc: RunLocation, root: Path, summary_path: str | None) -> list[tuple[str, str]]:
    """(archive-relative path, role) of every existing file this run's row rests on."""
    files: list[tuple[str, str]] = []
    if loc.run_dir is not None:
        for name, role in ((TRAJECTORY_NAME, "trajectory"), (FRAME_LIST_NAME, "input_frame_list"),
                           (STDOUT_NAME, "run_stdout"), (RUN_TIME_NAME, "run_time")):
            if (root / loc.run_dir / name).is_file():
                files.append((f"{loc.run_dir}/{name}", role))
    if loc.exp_log is not None:
        files.append((loc.exp_log.log_path, "exp_log"))
    if loc.consolidation_manifest is not None:
        files.append((loc.consolidation_manifest, "consolidation_manifest"))
    if summary_path is not None:
        files.append((summary_path, "reference_metrics"))
    return [(rel, role) for rel, role in files if (root / rel).is_file()]


def _integrity_verdict(loc: RunLocation, hashed: list[dict], expected: dict[str, str] | None) -> Verdict | None:
    """CHECKSUM_MISMATCH for a changed file, INPUT_MISSING for a manifest-listed run file that is absent."""
    if expected is None:
        return None
    bad = [f for f in hashed if f["path"] in expected and expected[f["path"]] != f["sha256"]]
    if bad:
        f = bad[0]
        return Verdict(RunStatus.CHECKSUM_MISMATCH, f"{f['path']}: sha256 {f['sha256'][:12]}… differs from the "
                                                    f"archive manifest's {expected[f['path']][:12]}…"
                       + (f" (and {len(bad) - 1} more file(s))" if len(bad) > 1 else ""))
    if loc.run_dir is not None:
        present = {f["path"] for f in hashed}
        prefix = loc.run_dir + "/"
        absent = sorted(p for p in expected if p.startswith(prefix) and "/" not in p[len(prefix):]
                        and p not in present)
        if absent:
            return Verdict(RunStatus.INPUT_MISSING, f"{absent[0]}: expected file absent (listed in the archive "
                                                    "manifest)" + (f"; {len(absent) - 1} more" if len(absent) > 1 else ""))
    return None


def _frame_list_facts(root: Path, loc: RunLocation, gt: GroundTruth | None) -> dict:
    """Frames given to the tracker (``rgb_exp.txt``) and, when their count equals the GT's, the largest
    |frame timestamp - GT timestamp| by frame index (large values explain low time-association coverage)."""
    facts = {"n_frames": None, "frame_times_max_dev_s": float("nan")}
    if loc.run_dir is None:
        return facts
    try:
        stamps = read_frame_list(root / loc.run_dir / FRAME_LIST_NAME)
    except (FileNotFoundError, TrajectoryFormatError):
        return facts
    facts["n_frames"] = len(stamps)
    if gt is not None and gt.available and len(stamps) == len(gt.data):
        facts["frame_times_max_dev_s"] = float(np.max(np.abs(stamps - gt.data[:, 0])))
    return facts


def _base_row(loc: RunLocation) -> dict:
    cell = loc.cell
    return {"run_id": cell.run_id, "group": cell.group.value, "branch": cell.branch.value,
            "method": cell.method.value, "sequence": cell.sequence, "condition": cell.condition,
            "severity": cell.severity, "run_dir": loc.run_dir, "metric_source": "none",
            "consolidation_status": loc.consolidation_status,
            "exp_log": f"{loc.exp_log.log_path}:{loc.exp_log.line_no}" if loc.exp_log else None,
            "alternatives": json.dumps(loc.alternatives, default=str)}


def _archived_fields(summary: dict | None) -> dict:
    if summary is None:
        return {"archived_ape": np.nan, "archived_rpe": np.nan, "archived_coverage_pct": np.nan,
                "archived_status": None}
    return {"archived_ape": summary["ape_rmse"], "archived_rpe": summary["rpe_rmse"],
            "archived_coverage_pct": summary["coverage_pct"], "archived_status": summary["status"]}


def build_run_table(archive_root: str | Path | None = None, kitti_poses: str | Path | None = None,
                    workers: int | None = None, cache: bool = True, *,
                    manifest: pd.DataFrame | str | Path | None = None, progress: bool = True,
                    cache_root: str | Path | None = None,
                    convention: EvaluationConvention | dict | None = None) -> pd.DataFrame:
    """Build the run table from the archive (default: ``analysis.archive.archive_source.open_archive()``).

    ``convention`` (``analysis.core.convention``; default the archive's): association, alignment and RPE of the
    recomputed metrics. The cached table file is written only under the default convention.

    One row per design cell x method; never raises for a bad run: its status and message say what is wrong.
    ``cache``: reuse/write per-run evaluation records and leave the table at ``run_table_path()``.
    """
    convention = convention_from(convention)
    if archive_root is None:
        from analysis.archive.archive_source import open_archive
        archive_root = open_archive(progress=progress)
    root = Path(archive_root)
    if kitti_poses is None:
        kitti_poses = resolve_inputs().kitti_poses
    locations = locate_runs(root)
    truths = load_ground_truths(root, kitti_poses, locations, cache=cache)
    summary_problems: dict[tuple[str, str], str] = {}
    summaries = read_archived_summaries(root, summary_problems)
    expected = manifest_checksums(manifest)
    hasher = _Hasher(root)
    rows: dict[str, dict] = {}
    tasks: list[EvalTask] = []
    for run_id, loc in locations.items():
        cell = loc.cell
        summary = summaries.get((cell.group.value, cell.method.value, cell.condition_folder))
        row = {**_base_row(loc), **_archived_fields(summary)}
        hashed = [{"path": rel, "sha256": hasher(rel), "role": role}
                  for rel, role in _source_files(loc, root, summary["summary_path"] if summary else None)]
        gt = truths.get(cell.sequence)
        verdict = _integrity_verdict(loc, hashed, expected) or execution_verdict(loc, root)
        est_rel = f"{loc.run_dir}/{TRAJECTORY_NAME}" if loc.run_dir else None
        if est_rel and (root / est_rel).is_file():
            row["est_path"] = est_rel
        row.update(_frame_list_facts(root, loc, gt))
        if verdict.status is None and gt is not None and gt.available:
            hashed += [f for f in gt.files]
            row.update(gt_path=gt.path, gt_source=gt.source.value)
            tasks.append(EvalTask(run_id, str(root / est_rel), hasher(est_rel), cell.sequence, gt.fingerprint))
        elif verdict.status is None and cell.group is Group.FOURSEASONS and cell.sequence != FOURSEASONS_REFERENCE:
            verdict = _archived_verdict(root / est_rel, summary, row)
        elif verdict.status is None:
            problem = gt.problem if gt is not None else f"no ground truth known for sequence {cell.sequence}"
            malformed = gt is not None and gt.malformed
            verdict = Verdict(RunStatus.MALFORMED if malformed else RunStatus.INPUT_MISSING,
                              f"ground truth {'unreadable' if malformed else 'unavailable'}: {problem}")
        if verdict.status is not None:
            row.update(status=verdict.status.value, status_message=verdict.message)
        notes = loc.notes + ([summary_problems[key]] if (key := (cell.group.value, cell.method.value))
                             in summary_problems else [])
        row["evidence_notes"] = "; ".join(notes)
        row["source_files"] = json.dumps(hashed)
        rows[run_id] = row
    records = evaluate_runs(tasks, {k: gt.data for k, gt in truths.items() if gt.available}, workers=workers,
                            cache=cache, cache_root=cache_root, progress=progress, convention=convention)
    for run_id, record in records.items():
        row = rows[run_id]
        apply_evaluation(row, record)
        deviation = row.get("frame_times_max_dev_s", np.nan)
        if row["status"] == RunStatus.UNASSOCIABLE.value and deviation > convention.max_diff:
            row["status_message"] += (f"; note: this run's frame times ({FRAME_LIST_NAME}) deviate up to "
                                      f"{deviation:.4g} s from the ground truth's, by frame index")
    for row in rows.values():  # messages name files relative to the archive root
        row["status_message"] = (row.get("status_message") or "").replace(f"{root}/", "")
    table = _to_frame(list(rows.values()), {k: gt.data for k, gt in truths.items() if gt.available}, convention,
                      cache)
    if cache and convention.is_default:
        buffer = io.StringIO()
        table.to_csv(buffer, index=False)
        atomic_write_bytes(run_table_path(), buffer.getvalue().encode())
    return table


def _archived_verdict(est_path: Path, summary: dict | None, row: dict) -> Verdict:
    """4Seasons 3/4/6 (no ground truth here): validate the trajectory, then take the archived metrics."""
    try:
        data = read_tum_array(est_path)
    except EmptyTrajectoryError as exc:
        return Verdict(RunStatus.EMPTY, str(exc))
    except TrajectoryFormatError as exc:
        return Verdict(RunStatus.MALFORMED, str(exc))
    row["n_est"] = len(data)
    if summary is None or summary["status"] != "OK":
        return Verdict(RunStatus.INPUT_MISSING, "no ground truth here and no archived OK metrics in summary.csv")
    n_gt, n_sync = summary.get("gt_total"), summary.get("n_synced")
    row.update(ape_rmse=summary["ape_rmse"], rpe_rmse=summary["rpe_rmse"], metric_source="archived",
               n_gt=n_gt, n_assoc=n_sync, coverage=(n_sync / n_gt) if n_gt else np.nan,
               gt_path=f"(not in archive; archived metrics from {summary['summary_path']})")
    return Verdict(RunStatus.OK, f"ground truth not available here: metrics taken from {summary['summary_path']}")


def apply_evaluation(row: dict, evaluation: dict) -> None:
    """Put one evaluation record (``analysis.core.evaluate``) into a run-table row: its association counts, and
    the status with APE/RPE (OK: the row keeps its message unless the evaluation gives one) or the reason."""
    outcome, message = evaluation["outcome"], evaluation.get("message", "")
    metrics = evaluation.get("metrics") or {}
    for key in ("n_est", "n_gt", "n_assoc", "coverage", "t_first", "t_last", "time_span_s", *DEGENERACY_COLUMNS):
        if key in metrics:
            row[key] = metrics[key]
    if outcome == RunStatus.OK.value:
        row.update(status=RunStatus.OK.value, status_message=message or row.get("status_message", ""),
                   ape_rmse=metrics["ape_rmse"], rpe_rmse=metrics["rpe_rmse"], metric_source="recomputed")
    else:
        row.update(status=RunStatus(outcome).value, status_message=message)


def _to_frame(rows: list[dict], gt_arrays: dict[str, np.ndarray], convention: EvaluationConvention,
              cache: bool) -> pd.DataFrame:
    table = pd.DataFrame(rows).reindex(columns=COLUMNS)
    table["status_message"] = table["status_message"].fillna("")
    table["evidence_notes"] = table["evidence_notes"].fillna("")
    table["valid"] = pd.array([validity(RunStatus(s)) for s in table["status"]], dtype="boolean")
    table = _coerce(attach_nulls(_coerce(table), gt_arrays, convention, cache=cache))
    table[[VERDICT_COLUMN, VERDICT_REASON_COLUMN]] = verdict_columns(table)
    return table


def _coerce(table: pd.DataFrame) -> pd.DataFrame:
    for col in FLOAT_COLUMNS:
        table[col] = pd.to_numeric(table[col], errors="coerce").astype("float64")
    for col in INT_COLUMNS:
        table[col] = pd.to_numeric(table[col], errors="coerce").astype("Int64")
    table["valid"] = table["valid"].astype("boolean")
    for name in (VERDICT_COLUMN, VERDICT_REASON_COLUMN):
        if name in table:
            table[name] = table[name].astype("string")
    return table


def load_run_table(path: str | Path | None = None) -> pd.DataFrame:
    """The table last written by ``build_run_table(cache=True)``, with its dtypes restored."""
    path = Path(path) if path else run_table_path()
    if not path.is_file():
        raise FileNotFoundError(f"{path}: no cached run table; build it with analysis.archive.run_table.build_run_table()")
    table = pd.read_csv(path, dtype={"sequence": str, "status_message": str, "evidence_notes": str},
                        keep_default_na=True)
    missing = set(COLUMNS) - set(table.columns)
    if missing:
        raise ValueError(f"{path}: cached run table lacks columns {sorted(missing)}; rebuild it")
    table["status_message"] = table["status_message"].fillna("")
    table["evidence_notes"] = table["evidence_notes"].fillna("")
    return _coerce(table[COLUMNS])


def status_counts(table: pd.DataFrame) -> pd.DataFrame:
    """Runs per status for each group x method (columns: statuses, in enum order)."""
    counts = pd.crosstab([table["group"], table["method"]], table["status"])
    return counts.reindex(columns=[s.value for s in RunStatus if s.value in counts.columns])


def odd_rows(table: pd.DataFrame) -> pd.DataFrame:
    """Rows that are not a plain recomputed OK (or whose evidence had a problem), with their messages."""
    odd = table[(table["status"] != RunStatus.OK.value) | (table["metric_source"] != "recomputed")
                | (table["evidence_notes"] != "")]
    return odd[["run_id", "status", "metric_source", "status_message", "evidence_notes"]].reset_index(drop=True)


def archived_agreement(table: pd.DataFrame) -> pd.DataFrame:
    """Recomputed vs archived APE/RPE per group x method: number compared and max absolute difference."""
    both = table[(table["metric_source"] == "recomputed") & table["archived_ape"].notna()].copy()
    both["ape_abs_diff"] = (both["ape_rmse"] - both["archived_ape"]).abs()
    both["rpe_abs_diff"] = (both["rpe_rmse"] - both["archived_rpe"]).abs()
    both["coverage_pct_abs_diff"] = (100 * both["coverage"] - both["archived_coverage_pct"]).abs()
    return both.groupby(["group", "method"]).agg(
        n_compared=("run_id", "size"), max_ape_abs_diff=("ape_abs_diff", "max"),
        max_rpe_abs_diff=("rpe_abs_diff", "max"), max_coverage_pct_abs_diff=("coverage_pct_abs_diff", "max"))
