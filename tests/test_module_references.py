"""Every module path the docs, notebooks and docstrings name exists (``analysis.core.evaluate``, ``runners/x.py``).

Modules move (``analysis/`` was split into ``core/``, ``archive/`` and ``live/``); a stale name in a README
command, a notebook import or a docstring is found here, not by a reader. Text only: nothing is imported.
"""
from __future__ import annotations

import json
import re
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
DOTTED = re.compile(r"(?<![\w./-])((?:analysis|runners)(?:\.[A-Za-z_]\w*)+)")
SLASHED = re.compile(r"(?<![\w./-])((?:analysis|runners)/[\w/]+\.py)\b")


def _resolves(dotted: str, root: Path = ROOT) -> bool:
    """``pkg.sub.module[.attr...]`` names a module or package, or a name its package's __init__ defines."""
    parts = dotted.split(".")
    path = root / parts[0]
    for name in parts[1:]:
        if (path / name).is_dir():
            path = path / name
        elif (path / f"{name}.py").is_file():
            return True
        else:
            init = path / "__init__.py"
            return init.is_file() and re.search(rf"\b{re.escape(name)}\b", init.read_text(encoding="utf-8")) is not None
    return True


def _texts() -> dict[Path, str]:
    files = [*ROOT.glob("*.md"), *ROOT.glob("docs/*.md"), *ROOT.glob("*/README.md"), *ROOT.glob("*.yml"), *ROOT.glob("notebooks/*.yml"),
             *ROOT.glob("scripts/*.sh"), *ROOT.glob("notebooks/*.ipynb"),
             *(p for pkg in ("analysis", "runners", "tests", "benchmarks") for p in (ROOT / pkg).rglob("*.py"))]
    texts = {}
    for path in files:
        if path.resolve() == Path(__file__).resolve():
            continue
        text = path.read_text(encoding="utf-8")
        if path.suffix == ".ipynb":
            text = "\n".join("".join(cell["source"]) for cell in json.loads(text)["cells"])
        texts[path] = text
    return texts


def _stale(text: str, root: Path = ROOT) -> list[str]:
    return ([m.group(1) for m in DOTTED.finditer(text) if not _resolves(m.group(1), root)]
            + [m.group(1) for m in SLASHED.finditer(text) if not (root / m.group(1)).is_file()])


def test_every_named_module_exists():
    stale = {str(path.relative_to(ROOT)): sorted(set(found)) for path, text in _texts().items()
             if (found := _stale(text))}
    assert not stale, f"names of modules that do not exist (moved or renamed?): {stale}"


@pytest.mark.parametrize("text, stale", [
    ("see ``analysis.run_table.build_run_table``", ["analysis.run_table.build_run_table"]),
    ("python -m runners.archive_source", ["runners.archive_source"]),
    ("analysis/live_records.py", ["analysis/live_records.py"]),
    ("``analysis.archive.run_table.build_run_table`` and analysis/core/evaluate.py", []),
    ("from runners.corruptions.registry import x; runners.config.cache_dir()", []),
])
def test_the_check_finds_a_moved_module(text, stale):
    assert _stale(text) == stale
