"""Every report notebook is thin: a papermill-readable `parameters` cell of literals first, no `def` anywhere."""
from __future__ import annotations

import ast
from pathlib import Path

import nbformat
import papermill as pm
import pytest
import yaml

from runners.config import PROJECT_ROOT

NOTEBOOKS = sorted((PROJECT_ROOT / "notebooks").glob("*.ipynb"))


def test_every_planned_notebook_exists():
    plan = yaml.safe_load((PROJECT_ROOT / "notebooks" / "report_plan.yml").read_text())
    planned = {page.get("source") or page["notebook"] for page in plan["pages"]}
    assert planned <= {p.name for p in NOTEBOOKS}, planned - {p.name for p in NOTEBOOKS}


@pytest.mark.parametrize("path", NOTEBOOKS, ids=lambda p: p.stem)
def test_parameters_cell_holds_only_literals_papermill_can_read(path: Path):
    nb = nbformat.read(path, as_version=4)
    code = [c for c in nb.cells if c.cell_type == "code"]
    assert code and "parameters" in code[0].metadata.get("tags", []), f"{path.name}: first code cell untagged"
    assert nb.cells[0].cell_type == "markdown" and nb.cells[0].source.lstrip().startswith("# "), \
        f"{path.name}: the first cell must be a markdown title"
    tree = ast.parse(code[0].source)
    names = []
    for node in tree.body:
        assert isinstance(node, (ast.Assign, ast.AnnAssign)), f"{path.name}: parameters cell has {type(node).__name__}"
        value = node.value
        ast.literal_eval(value)  # raises on anything but a literal
        targets = node.targets if isinstance(node, ast.Assign) else [node.target]
        names += [t.id for t in targets]
    inspected = list(pm.inspect_notebook(str(path)).keys())
    assert inspected == names, f"{path.name}: papermill reads {inspected}, the cell assigns {names}"


@pytest.mark.parametrize("path", NOTEBOOKS, ids=lambda p: p.stem)
def test_no_function_or_class_definitions(path: Path):
    nb = nbformat.read(path, as_version=4)
    for index, cell in enumerate(c for c in nb.cells if c.cell_type == "code"):
        source = "\n".join(line for line in cell.source.splitlines() if not line.lstrip().startswith(("%", "!")))
        for node in ast.walk(ast.parse(source)):
            assert not isinstance(node, (ast.FunctionDef, ast.AsyncFunctionDef, ast.ClassDef, ast.Lambda)), \
                f"{path.name}: code cell {index} defines {type(node).__name__}; move it into a package"


@pytest.mark.parametrize("path", NOTEBOOKS, ids=lambda p: p.name)
def test_every_cell_has_a_unique_stable_id(path):
    """Sidecars name a figure's cell by its id; a cell without one makes nbformat warn on every page."""
    import json

    cells = json.loads(path.read_text(encoding="utf-8"))["cells"]
    ids = [cell.get("id") for cell in cells]
    assert None not in ids, f"{path.name}: cells without an id at {[i for i, c in enumerate(ids) if c is None]}"
    assert len(set(ids)) == len(ids), f"{path.name}: duplicate cell ids"
