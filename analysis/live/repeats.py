"""Byte-identical repeats: detected from the trajectory's sha256 on the same input, counted once.

A deterministic tracker run twice on the same input folder writes the same trajectory, byte for byte:
the second run is no new attempt and no new evidence. Counting it would double attempt counts and give
zero-width seed-bootstrap intervals that look like certainty. So a run whose (tracker, input folder,
status, trajectory sha256) equals an earlier seed's is marked ``repeat_of`` that run: the statistics
count the distinct runs only (``distinct_runs``), and the bootstrap resamples only seeds that differ in
at least one tracker's run (``distinct_seeds``), i.e. over what does vary (the corruption seeds, or a
stochastic tracker's draws). A run without a trajectory file (a crash) is never called a repeat: nothing
proves it identical. Nor is a run of a tracker that does not declare itself deterministic (the run record's
``tracker.deterministic``, from its adapter): two byte-identical EMPTY runs of ORB-SLAM3 are two attempts.
"""
from __future__ import annotations

import json
from pathlib import Path

import pandas as pd

from analysis.live.bootstrap import CELL_KEYS
from runners.atomic_io import sha256_file
from runners.run_paths import RUN_RECORD_FILE

REPEAT_COLUMNS: tuple[str, ...] = ("trajectory_sha256", "input_dir", "repeat_of")


def _sha(path) -> str | None:
    return sha256_file(Path(path)) if isinstance(path, str) and Path(path).is_file() else None


def _input_dir(run_dir) -> str | None:
    """The input folder a run read (its record's ``inputs.sequence_dir``), None when unknown."""
    if not isinstance(run_dir, str):
        return None
    try:
        record = json.loads((Path(run_dir) / RUN_RECORD_FILE).read_text(encoding="utf-8"))
    except (OSError, ValueError):
        return None
    return (record.get("inputs") or {}).get("sequence_dir")


def mark_identical_repeats(table: pd.DataFrame) -> pd.DataFrame:
    """A copy with ``trajectory_sha256``, ``input_dir`` and ``repeat_of`` (run id of the first identical run, lowest
    seed first; NA for a run that is no repeat)."""
    out = table.copy()
    if "trajectory_sha256" not in out:
        out["trajectory_sha256"] = [_sha(p) for p in out.get("est_path", pd.Series(None, index=out.index))]
    if "input_dir" not in out:
        out["input_dir"] = [_input_dir(d) for d in out.get("run_dir", pd.Series(None, index=out.index))]
    out["repeat_of"] = pd.Series(pd.NA, index=out.index, dtype="string")
    declared = out["deterministic"].astype("boolean").fillna(False) if "deterministic" in out else False
    known = out["trajectory_sha256"].notna() & out["input_dir"].notna() & declared
    keys = ["method", "input_dir", "status", "trajectory_sha256", *CELL_KEYS]
    ordered = out[known].assign(_severity=out["severity"].astype("Int64")).sort_values(["seed", "run_id"])
    ordered["severity"] = ordered["_severity"]
    first = ordered.groupby(keys, dropna=False, sort=False)["run_id"].transform("first")
    repeats = first[first != ordered["run_id"]]
    out.loc[repeats.index, "repeat_of"] = repeats.astype("string")
    return out


def distinct_runs(table: pd.DataFrame) -> pd.DataFrame:
    """The runs that are no byte-identical repeat of another (marks them first if needed)."""
    marked = table if "repeat_of" in table else mark_identical_repeats(table)
    return marked[marked["repeat_of"].isna()].reset_index(drop=True)


def distinct_seeds(table: pd.DataFrame, methods: tuple[str, ...]) -> pd.DataFrame:
    """Per cell, only the seeds whose runs of ``methods`` differ from every earlier seed's (for the bootstrap).

    A seed whose every tracker's run repeats an earlier seed's run adds no variation; a seed with any
    distinct run (or a run not provably identical) is kept with all its rows.
    """
    marked = table if "repeat_of" in table else mark_identical_repeats(table)
    rows = marked[marked["method"].isin(methods)]
    redundant = rows.groupby([*CELL_KEYS, "seed"], dropna=False)["repeat_of"].transform(lambda r: r.notna().all())
    return rows[~redundant.astype(bool)].reset_index(drop=True)


def repeat_summary(table: pd.DataFrame) -> pd.DataFrame:
    """Per branch and tracker: runs, byte-identical repeats among them, distinct runs."""
    marked = table if "repeat_of" in table else mark_identical_repeats(table)
    grouped = marked.groupby(["branch", "method"], observed=True)
    out = pd.DataFrame({"n_runs": grouped.size(), "n_identical_repeats": grouped["repeat_of"].count()})
    out["n_distinct"] = out["n_runs"] - out["n_identical_repeats"]
    return out.reset_index()
