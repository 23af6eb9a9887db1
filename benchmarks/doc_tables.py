"""Measured tables written into the docs between a benchmark's markers (docs quote result files, never typed numbers).

One definition for every benchmark that has a ``--doc`` option: the pipe table and the marker block.
"""
from __future__ import annotations

from pathlib import Path

import pandas as pd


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
