"""Measured tables written into the docs between a benchmark's markers (docs quote result files, never typed numbers).

One definition for every benchmark that has a ``--doc`` option: the pipe table and the marker block.
"""
from __future__ import annotations

import argparse
import json
from pathlib import Path
from typing import Callable

import pandas as pd

from runners.atomic_io import atomic_write_json


def markdown_table(table: pd.DataFrame, decimals: int = 3) -> str:
    """A pipe table (floats to ``decimals``), without a dependency on ``tabulate``."""
    cells = [[f"{v:.{decimals}f}" if isinstance(v, float) else str(v) for v in row]
             for row in table.itertuples(index=False)]
    lines = ["| " + " | ".join(map(str, table.columns)) + " |", "|" + "---|" * len(table.columns)]
    return "\n".join(lines + ["| " + " | ".join(row) + " |" for row in cells])


def write_between(doc: Path, start_marker: str, end_marker: str, text: str) -> None:
    """Replace ``doc``'s block from ``start_marker`` to ``end_marker`` (inclusive) by ``text``, which must end with
    ``end_marker`` again; a doc without the block is an error (a table is never appended somewhere unexpected)."""
    content = doc.read_text(encoding="utf-8")
    start, end = content.find(start_marker), content.find(end_marker)
    if start < 0 or end < start:
        raise SystemExit(f"{doc}: no {start_marker!r} ... {end_marker!r} block to write the table into")
    doc.write_text(content[:start] + text + content[end + len(end_marker):], encoding="utf-8")


def publish(result: dict, out: Path, doc: Path | None, start_marker: str, end_marker: str,
            block: Callable[[dict], str]) -> None:
    """Write a benchmark's result file (atomically) and, given ``doc``, its table into the doc's markers."""
    atomic_write_json(Path(out), result)
    print(f"written: {out}")
    if doc:
        write_between(doc, start_marker, end_marker, block(result))
        print(f"wrote the table into {doc}")


def add_result_arguments(parser: argparse.ArgumentParser, result: Path) -> None:
    """``--out`` (the result file, default ``result``), ``--doc`` and ``--doc-only``: the same three options on every
    benchmark that writes a doc table."""
    parser.add_argument("--out", default=str(result), help="JSON result file")
    parser.add_argument("--doc", type=Path, default=None, help="write the table into this doc's markers")
    parser.add_argument("--doc-only", action="store_true", help="only write --doc from the existing --out result")


def write_doc_only(args: argparse.Namespace, start_marker: str, end_marker: str,
                   block: Callable[[dict], str]) -> bool:
    """With ``--doc-only``, rewrite ``--doc``'s table from the existing ``--out`` result (no measurement); whether
    it did."""
    if not args.doc_only:
        return False
    write_between(args.doc, start_marker, end_marker, block(json.loads(Path(args.out).read_text(encoding="utf-8"))))
    return True
