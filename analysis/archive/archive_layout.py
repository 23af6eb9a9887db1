"""The paper's design grid and where each of its runs lies in the authors' archive (run folders, logs, manifests)."""
from __future__ import annotations

import csv
import re
from dataclasses import dataclass, field
from enum import Enum
from pathlib import Path, PurePosixPath

from runners.vocabulary import SEVERITIES, Branch, archive_run_name, family_names, paper_conditions


class Group(str, Enum):
    """Experiment group, as named by the archive's ``Results_Consolidated/<group>`` folders."""

    KITTI_CLEAN = "kitti_clean"
    KITTI_2D = "kitti_2d"
    KITTI_3D = "kitti_3d"
    KITTI_MIXED = "kitti_mixed"
    FOURSEASONS = "fourseasons"


class Method(str, Enum):
    """Tracker, as named by the archive's ``Results_Consolidated/<group>/<method>`` folders."""

    ORB = "orb"
    DPVO = "dpvo"
    DROID = "droid"


GROUP_BRANCH: dict[Group, Branch] = {
    Group.KITTI_CLEAN: Branch.CLEAN,
    Group.KITTI_2D: Branch.IMAGE_SPACE,
    Group.KITTI_3D: Branch.GEOMETRY_AWARE,
    Group.KITTI_MIXED: Branch.COMPOUND,
    Group.FOURSEASONS: Branch.REAL,
}

KITTI_CLEAN_SEQUENCES: tuple[str, ...] = tuple(f"{i:02d}" for i in range(11))
CORRUPTED_SEQUENCE = "00"
# The paper's families per branch (the grid the archive holds), from the one family table.
IMAGE_SPACE_FAMILIES: tuple[str, ...] = family_names(Branch.IMAGE_SPACE, in_paper=True)
GEOMETRY_AWARE_FAMILIES: tuple[str, ...] = family_names(Branch.GEOMETRY_AWARE, in_paper=True)
COMPOUND_FAMILIES: tuple[str, ...] = family_names(Branch.COMPOUND, in_paper=True)
# 4Seasons sequence folder -> condition config string (neighborhood 2 is the reference recording).
FOURSEASONS_CONDITIONS: dict[str, str] = {
    "neighborhood_2_train": "reference",
    "neighborhood_3_train": "rainy",
    "neighborhood_4_train": "winter",
    "neighborhood_6_train": "evening",
}
# vslamlab_exp_log.csv method_name -> Method
EXP_LOG_METHODS: dict[str, Method] = {"orbslam2": Method.ORB, "dpvo": Method.DPVO, "droidslam": Method.DROID}
# group -> (exp log dataset_name, dataset folder inside an experiment folder)
GROUP_DATASET: dict[Group, tuple[str, str]] = {
    Group.KITTI_CLEAN: ("kitti", "KITTI"),
    Group.KITTI_2D: ("kitti_corrupted", "KITTI_CORRUPTED"),
    Group.KITTI_3D: ("kitti_3d_corrupted", "KITTI_3D_CORRUPTED"),
    Group.KITTI_MIXED: ("kitti_3d_corrupted", "KITTI_3D_CORRUPTED"),
    Group.FOURSEASONS: ("4seasons", "4SEASONS"),
}
TOP_FOLDERS = ("VSLAM-LAB-Evaluation/", "Results_File/", "Results_Consolidated/", "VSLAM-LAB-Benchmark/")
TRAJECTORY_NAME = "00000_KeyFrameTrajectory.txt"
STDOUT_NAME = "system_output_00000.txt"
FRAME_LIST_NAME = "rgb_exp.txt"
RUN_TIME_NAME = "log_run_sequence_time.csv"
EXP_LOG_NAME = "vslamlab_exp_log.csv"


@dataclass(frozen=True)
class DesignCell:
    """One configuration of the design grid for one method."""

    group: Group
    method: Method
    sequence: str
    condition: str
    severity: int | None
    condition_folder: str

    @property
    def branch(self) -> Branch:
        return GROUP_BRANCH[self.group]

    @property
    def run_id(self) -> str:
        return f"{self.group.value}/{self.method.value}/{self.condition_folder}"


def design_grid(methods: tuple[Method, ...] = tuple(Method)) -> list[DesignCell]:
    """Every cell of the paper's grid x method (clean KITTI 00-10, 115 corrupted KITTI 00, 4 x 4Seasons)."""
    cells: list[DesignCell] = []
    for method in methods:
        for seq in KITTI_CLEAN_SEQUENCES:
            cells.append(DesignCell(Group.KITTI_CLEAN, method, seq, "clean", None, seq))
        for group in (Group.KITTI_2D, Group.KITTI_3D, Group.KITTI_MIXED):
            for condition in (c for c in paper_conditions(SEVERITIES) if c.branch is GROUP_BRANCH[group]):
                cells.append(DesignCell(group, method, CORRUPTED_SEQUENCE, condition.family, condition.severity,
                                        archive_run_name(condition, CORRUPTED_SEQUENCE)))
        for seq, condition in FOURSEASONS_CONDITIONS.items():
            cells.append(DesignCell(Group.FOURSEASONS, method, seq, condition, None, seq))
    return cells


def strip_cluster_prefix(path: str) -> str:
    """Drop the cluster prefix of a path written on the authors' cluster (keep from the repository's top folder)."""
    hits = [path.find(top) for top in TOP_FOLDERS if path.find(top) >= 0]
    return path[min(hits):] if hits else path


@dataclass(frozen=True)
class ConsolidationEntry:
    """One line ``[STATUS] seq :: src -> dst (how)`` of a ``Results_Consolidated/*/*/manifest.txt``."""

    status: str
    sequence: str
    source: str  # archive-relative path of the trajectory the entry stands for
    link: str  # "symlinked" (this pass made the link), "exists" (a link was there already) or ""
    line_no: int

    @property
    def run_dir(self) -> str:
        return str(PurePosixPath(self.source).parent)


_ENTRY = re.compile(r"^\[(?P<status>[A-Z_]+)\]\s+(?P<seq>\S+)\s+::\s+(?P<src>\S+)"
                    r"(?:\s+->\s+(?P<dst>\S+)\s+\((?P<how>[^)]*)\))?\s*$")


def parse_consolidation_manifest(path: str | Path) -> list[ConsolidationEntry]:
    """Parse a consolidation manifest; raise ``ValueError`` naming the file and line of an unreadable line."""
    entries: list[ConsolidationEntry] = []
    for no, line in enumerate(Path(path).read_text(encoding="utf-8").splitlines(), start=1):
        if not line.strip():
            continue
        match = _ENTRY.match(line.strip())
        if match is None:
            raise ValueError(f"{path}:{no}: not a consolidation manifest line: {line[:120]!r}")
        entries.append(ConsolidationEntry(match["status"], match["seq"], strip_cluster_prefix(match["src"]),
                                          match["how"] or "", no))
    return entries


@dataclass(frozen=True)
class ExpLogRow:
    """One row of a ``vslamlab_exp_log.csv`` (one planned run of an experiment)."""

    log_path: str  # archive-relative
    experiment: str  # experiment folder name
    method: Method | None
    dataset: str
    sequence: str
    status: str  # "completed" or "" (never run)
    success: bool | None
    time_s: float | None
    ram_gb: float | None
    swap_gb: float | None
    comments: str
    line_no: int

    @property
    def executed(self) -> bool:
        return self.status.strip().lower() == "completed"


def _text(value: str | None) -> str:
    """Cell text with pandas' written-out missing marker (``nan``) read as empty."""
    value = (value or "").strip()
    return "" if value.lower() == "nan" else value


def _float_or_none(text: str | None) -> float | None:
    try:
        value = float(text) if text not in (None, "") else None
    except ValueError:
        return None
    return None if value is None or value != value else value


def _bool_or_none(text: str | None) -> bool | None:
    return {"true": True, "false": False}.get((text or "").strip().lower())


def read_exp_log(path: str | Path, archive_root: str | Path) -> list[ExpLogRow]:
    """Read one experiment log as strings (sequence names like ``00`` stay strings)."""
    path, root = Path(path), Path(archive_root)
    rel = path.relative_to(root).as_posix()
    with open(path, newline="", encoding="utf-8") as handle:
        reader = csv.DictReader(handle)
        required = {"method_name", "dataset_name", "sequence_name", "STATUS", "SUCCESS"}
        missing = required - set(reader.fieldnames or [])
        if missing:
            raise ValueError(f"{path}: experiment log lacks columns {sorted(missing)}")
        rows = []
        for no, rec in enumerate(reader, start=2):
            rows.append(ExpLogRow(
                log_path=rel, experiment=path.parent.name, method=EXP_LOG_METHODS.get(rec["method_name"]),
                dataset=rec["dataset_name"], sequence=rec["sequence_name"], status=_text(rec["STATUS"]),
                success=_bool_or_none(rec["SUCCESS"]), time_s=_float_or_none(rec.get("TIME")),
                ram_gb=_float_or_none(rec.get("RAM")), swap_gb=_float_or_none(rec.get("SWAP")),
                comments=_text(rec.get("COMMENTS")), line_no=no))
    return rows


_UNREADABLE = (ValueError, OSError, UnicodeDecodeError, csv.Error)


def read_exp_logs(archive_root: str | Path, problems: dict[str, str] | None = None) -> list[ExpLogRow]:
    """All experiment logs under ``VSLAM-LAB-Evaluation/*/``.

    ``problems``: when given, an unreadable log is recorded there (archive-relative path -> message)
    and skipped instead of raising.
    """
    root = Path(archive_root)
    rows: list[ExpLogRow] = []
    for path in sorted((root / "VSLAM-LAB-Evaluation").glob(f"*/{EXP_LOG_NAME}")):
        try:
            rows.extend(read_exp_log(path, root))
        except _UNREADABLE as exc:
            if problems is None:
                raise
            problems[path.relative_to(root).as_posix()] = f"unreadable experiment log: {exc}"
    return rows


@dataclass
class RunLocation:
    """Where the evidence for one design cell lies; ``run_dir`` is None when no run folder exists."""

    cell: DesignCell
    run_dir: str | None = None
    consolidation_status: str | None = None
    consolidation_manifest: str | None = None
    exp_log: ExpLogRow | None = None
    alternatives: list[dict] = field(default_factory=list)
    notes: list[str] = field(default_factory=list)


def _experiment_of(run_dir: str) -> str | None:
    parts = PurePosixPath(run_dir).parts
    return parts[1] if len(parts) > 2 and parts[0] == "VSLAM-LAB-Evaluation" else None


def _log_rows_for(cell: DesignCell, logs: list[ExpLogRow]) -> list[ExpLogRow]:
    dataset = GROUP_DATASET[cell.group][0]
    return [r for r in logs if r.method is cell.method and r.dataset == dataset
            and r.sequence == cell.condition_folder]


def _exp_log_for_dir(run_dir: str, rows: list[ExpLogRow]) -> ExpLogRow | None:
    """The log row of the experiment the folder belongs to; for moved folders the only executed row."""
    experiment = _experiment_of(run_dir)
    if experiment is not None:
        own = [r for r in rows if r.experiment == experiment]
        executed = [r for r in own if r.executed]
        return (executed or own or [None])[-1]
    executed = [r for r in rows if r.executed]
    return executed[0] if len(executed) == 1 else None


def _pick_entry(entries: list[ConsolidationEntry]) -> ConsolidationEntry | None:
    """The entry the consolidation's link points at: the first that made the link, else the first non-MISSING."""
    present = [e for e in entries if e.status != "MISSING"]
    linked = [e for e in present if e.link == "symlinked"]
    return (linked or present or [None])[0]


def locate_runs(archive_root: str | Path, cells: list[DesignCell] | None = None) -> dict[str, RunLocation]:
    """Map every design cell to its run folder, consolidation status, experiment-log row and alternatives.

    An unreadable experiment log or consolidation manifest never stops the mapping: it is skipped and
    named in the ``notes`` of every run it could concern (same experiment folder, or same group x method).
    """
    root = Path(archive_root)
    cells = design_grid() if cells is None else cells
    log_problems: dict[str, str] = {}
    logs = read_exp_logs(root, log_problems)
    manifests: dict[tuple[str, str], tuple[str, list[ConsolidationEntry]]] = {}
    manifest_problems: dict[tuple[str, str], str] = {}
    for path in sorted((root / "Results_Consolidated").glob("*/*/manifest.txt")):
        group, method = path.parent.parent.name, path.parent.name
        try:
            manifests[(group, method)] = (path.relative_to(root).as_posix(), parse_consolidation_manifest(path))
        except _UNREADABLE as exc:
            manifest_problems[(group, method)] = f"unreadable consolidation manifest: {exc}"
    located: dict[str, RunLocation] = {}
    for cell in cells:
        loc = RunLocation(cell)
        if (cell.group.value, cell.method.value) in manifest_problems:
            loc.notes.append(manifest_problems[(cell.group.value, cell.method.value)])
        manifest_rel, entries = manifests.get((cell.group.value, cell.method.value), (None, []))
        entries = [e for e in entries if e.sequence == cell.condition_folder]
        loc.consolidation_manifest = manifest_rel if entries else None
        rows = _log_rows_for(cell, logs)
        chosen = _pick_entry(entries)
        if chosen is not None:
            loc.run_dir, loc.consolidation_status = chosen.run_dir, chosen.status
        elif entries:
            loc.consolidation_status = "MISSING"
            existing = [e.run_dir for e in entries if (root / e.run_dir).is_dir()]
            if existing:
                loc.run_dir = existing[-1]
        if loc.run_dir is None:
            dataset_folder = GROUP_DATASET[cell.group][1]
            for row in reversed([r for r in rows if r.executed]):
                candidate = f"VSLAM-LAB-Evaluation/{row.experiment}/{dataset_folder}/{cell.condition_folder}"
                if (root / candidate).is_dir():
                    loc.run_dir = candidate
                    break
        if loc.run_dir is not None:
            loc.exp_log = _exp_log_for_dir(loc.run_dir, rows)
        else:
            executed = [r for r in rows if r.executed]
            loc.exp_log = (executed or rows or [None])[-1]
        seen = {loc.run_dir}
        for entry in entries:
            if entry.run_dir not in seen:
                seen.add(entry.run_dir)
                loc.alternatives.append({"run_dir": entry.run_dir, "consolidation_status": entry.status,
                                         "in_archive": (root / entry.run_dir).is_dir()})
        for row in rows:
            if row is loc.exp_log:
                continue
            loc.alternatives.append({"exp_log": f"{row.log_path}:{row.line_no}", "experiment": row.experiment,
                                     "exp_status": row.status or "(empty)", "success": row.success,
                                     "comments": row.comments})
        if loc.run_dir is not None and _experiment_of(loc.run_dir) is not None:
            own_log = f"VSLAM-LAB-Evaluation/{_experiment_of(loc.run_dir)}/{EXP_LOG_NAME}"
            if own_log in log_problems:
                loc.notes.append(log_problems[own_log])
        located[cell.run_id] = loc
    return located
