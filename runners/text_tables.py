"""Strict readers of a sequence's text tables (rgb.txt, depth.txt, times.txt, poses, rgb.csv): every row counts.

A header is accepted only where the formats put one: the first non-comment line (TUM's column names, the
VSLAM-LAB CSV header) and ``#`` comment lines anywhere. Any other row that does not parse is refused with a
``SequenceError`` naming the file, the line and what is accepted. Before this reader a line whose first field
was not a number was taken for a header wherever it stood: a timestamp typo (``1305031102.24321l``) dropped that
frame, a UTF-8 byte-order mark dropped the first one, and one bad row of KITTI's ``times.txt`` put every later
frame on the next row's time. Files are read as ``utf-8-sig`` (a BOM is no data).
"""
from __future__ import annotations

import csv
import io
import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from runners.errors import SequenceError


@dataclass(frozen=True)
class Row:
    """One data row: its 1-based line number in the file and its fields."""

    line: int
    fields: list[str]


def read_text(path: Path) -> str:
    """The file's text without a byte-order mark, or a SequenceError naming it (missing, unreadable, not UTF-8)."""
    try:
        return Path(path).read_text(encoding="utf-8-sig")
    except FileNotFoundError as error:
        raise SequenceError(f"{path}: file is missing") from error
    except (OSError, UnicodeDecodeError) as error:
        raise SequenceError(f"{path}: cannot read ({error})") from error


def _number(token: str) -> float | None:
    try:
        value = float(token)
    except ValueError:
        return None
    return value


def numeric_rows(path: Path, *, accepts: str, min_fields: int = 1, max_fields: int | None = None,
                 maxsplit: int = -1, header: bool = True) -> list[Row]:
    """Whitespace-separated rows whose first field is a finite number, each with ``min_fields``..``max_fields``
    fields (``maxsplit``: the last field keeps its spaces, e.g. a frame name with a space).

    ``header``: the first non-comment line may be column names (its first field is not a number). Blank and
    ``#`` lines are skipped anywhere. ``accepts`` says in the error what a row must be.
    """
    rows: list[Row] = []
    first = True
    for number, line in enumerate(read_text(path).splitlines(), start=1):
        stripped = line.strip()
        if not stripped or stripped.startswith("#"):
            continue
        fields = stripped.split(None, maxsplit)
        value = _number(fields[0])
        if value is None and first and header:
            first = False
            continue  # the column names
        first = False
        if value is None:
            raise SequenceError(f"{path}: line {number}: {fields[0]!r} is not a number; accepted: {accepts} "
                                f"(a header only on the first line, comments start with '#')")
        if not math.isfinite(value):
            raise SequenceError(f"{path}: line {number}: {fields[0]!r} is not finite; accepted: {accepts}")
        if len(fields) < min_fields or (max_fields is not None and len(fields) > max_fields):
            raise SequenceError(f"{path}: line {number}: {len(fields)} field(s); accepted: {accepts}")
        rows.append(Row(number, fields))
    return rows


def floats_of(path: Path, row: Row, accepts: str) -> list[float]:
    """Every field of ``row`` as a finite float, else a SequenceError naming the line."""
    values = [_number(field) for field in row.fields]
    bad = next((field for field, value in zip(row.fields, values) if value is None or not math.isfinite(value)),
               None)
    if bad is not None:
        raise SequenceError(f"{path}: line {row.line}: {bad!r} is not a finite number; accepted: {accepts}")
    return [float(v) for v in values]  # type: ignore[arg-type]


def check_increasing(path: Path, stamps: np.ndarray, lines: list[int]) -> None:
    """Timestamps strictly increasing (a duplicate or a step back names both lines)."""
    steps = np.diff(np.asarray(stamps, dtype=np.float64))
    if steps.size and (steps <= 0).any():
        bad = int(np.argmax(steps <= 0)) + 1
        kind = "repeats" if steps[bad - 1] == 0 else "is before"
        raise SequenceError(f"{path}: line {lines[bad]}: timestamp {stamps[bad]!r} {kind} line {lines[bad - 1]}'s "
                            f"{stamps[bad - 1]!r}; accepted: strictly increasing timestamps")


def csv_rows(path: Path, required: dict[str, tuple[str, ...]],
             may_be_empty: tuple[str, ...] = ()) -> tuple[list[str], dict[str, int], list[Row]]:
    """A CSV table with its header on the first line: the header, the column index of each ``required`` role
    found (any of its accepted names; a unit suffix such as `` (ns)`` is allowed) and every non-empty row,
    each exactly as wide as the header, its role columns non-empty (but those of ``may_be_empty``)."""
    reader = csv.reader(io.StringIO(read_text(path)))
    header = [name.strip() for name in next(reader, [])]
    if not header:
        raise SequenceError(f"{path}: empty file; accepted: a header line, then one row per frame")
    columns = {role: found for role, names in required.items()
               if (found := next((i for i, name in enumerate(header) if name.split(" ")[0] in names), None))
               is not None}
    rows = []
    for fields in reader:
        if not any(field.strip() for field in fields):
            continue
        if len(fields) != len(header):
            raise SequenceError(f"{path}: line {reader.line_num}: {len(fields)} field(s), the header "
                                f"({','.join(header)}) has {len(header)}")
        empty = [header[i] for role, i in columns.items() if role not in may_be_empty and not fields[i].strip()]
        if empty:
            raise SequenceError(f"{path}: line {reader.line_num}: empty {', '.join(empty)}")
        rows.append(Row(reader.line_num, [field.strip() for field in fields]))
    return header, columns, rows
