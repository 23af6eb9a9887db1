"""The seam between producer and consumer: ``runners/`` never imports ``analysis/``, and no import cycles.

Imports are read from the source (every ``import`` statement, including the ones inside functions), so a
lazy import that runs upward or closes a cycle is caught as surely as a module-level one.
"""
from __future__ import annotations

import ast
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
PACKAGES = ("runners", "analysis")


def _module_name(path: Path) -> str:
    parts = list(path.relative_to(ROOT).with_suffix("").parts)
    return ".".join(parts[:-1] if parts[-1] == "__init__" else parts)


def _modules() -> dict[str, Path]:
    return {_module_name(p): p for pkg in PACKAGES for p in sorted((ROOT / pkg).rglob("*.py"))}


def _imports(path: Path, known: set[str]) -> set[str]:
    """Project modules ``path`` imports (``from a.b import c`` counts a.b.c when c is a module)."""
    found: set[str] = set()
    tree = ast.parse(path.read_text(encoding="utf-8"))
    for node in ast.walk(tree):
        if _is_main_guard(node):  # runs only as a script: ``python -m pkg.mod`` imports pkg.mod afresh
            node.body = []
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            names = [alias.name for alias in node.names]
        elif isinstance(node, ast.ImportFrom) and node.module and node.level == 0:
            names = [f"{node.module}.{alias.name}" for alias in node.names] + [node.module]
        else:
            continue
        for name in names:
            while name and name not in known:
                name = name.rpartition(".")[0]
            if name and name.split(".")[0] in PACKAGES:
                found.add(name)
    return found


def _is_main_guard(node: ast.AST) -> bool:
    return (isinstance(node, ast.If) and isinstance(node.test, ast.Compare)
            and isinstance(node.test.left, ast.Name) and node.test.left.id == "__name__"
            and any(isinstance(c, ast.Constant) and c.value == "__main__" for c in node.test.comparators))


def _graph() -> dict[str, set[str]]:
    modules = _modules()
    known = set(modules)
    graph = {}
    for name, path in modules.items():
        # a package's __init__ is imported with any of its modules: it is not an edge back from them
        graph[name] = {m for m in _imports(path, known) if m != name and not name.startswith(m + ".")}
    return graph


def test_runners_never_import_analysis():
    offenders = {name: sorted(m for m in deps if m.split(".")[0] == "analysis")
                 for name, deps in _graph().items() if name.split(".")[0] == "runners"}
    offenders = {k: v for k, v in offenders.items() if v}
    assert not offenders, f"runners/ imports analysis/ (the consumer): {offenders}"


def _cycle(graph: dict[str, set[str]]) -> list[str] | None:
    state: dict[str, int] = {}
    stack: list[str] = []

    def visit(node: str) -> list[str] | None:
        state[node] = 1
        stack.append(node)
        for dep in sorted(graph.get(node, ())):
            if state.get(dep) == 1:
                return stack[stack.index(dep):] + [dep]
            if dep not in state and (found := visit(dep)):
                return found
        stack.pop()
        state[node] = 2
        return None

    for start in sorted(graph):
        if start not in state and (found := visit(start)):
            return found
    return None


def test_no_import_cycles_lazy_imports_included():
    cycle = _cycle(_graph())
    assert cycle is None, "import cycle: " + " -> ".join(cycle)


def test_the_checker_finds_a_planted_cycle_and_an_upward_import():
    assert _cycle({"a": {"b"}, "b": {"c"}, "c": {"a"}}) == ["a", "b", "c", "a"]
    assert _cycle({"a": {"b"}, "b": set()}) is None
    tree = _imports(ROOT / "tests" / "test_architecture.py", set(_modules()))
    assert tree == set()  # this file imports no project module


# analysis/ by kind, bottom to top: a module imports only its own layer or those below it, so the tree tells
# a reader where the paper reproduction ends (archive) and the live study begins (live).
ANALYSIS_LAYERS = {"analysis.core": 0, "analysis.archive": 1, "analysis.live": 2,
                   "analysis.site": 3, "analysis.report_build": 3}


def _layer(module: str) -> int | None:
    return next((rank for prefix, rank in ANALYSIS_LAYERS.items()
                 if module == prefix or module.startswith(prefix + ".")), None)


def _downward_offenders(graph: dict[str, set[str]]) -> dict[str, list[str]]:
    offenders = {}
    for name, deps in graph.items():
        rank = _layer(name)
        if rank is None:
            continue
        upward = sorted(d for d in deps if (other := _layer(d)) is not None and other > rank)
        if upward:
            offenders[name] = upward
    return offenders


def test_analysis_subpackages_import_only_downward():
    offenders = _downward_offenders(_graph())
    assert not offenders, f"analysis/ imports a layer above its own (core < archive < live < site): {offenders}"


def test_every_analysis_module_sits_in_a_layer():
    unplaced = sorted(m for m in _modules() if m.startswith("analysis.") and _layer(m) is None)
    assert not unplaced, f"analysis modules outside core/, archive/, live/, site/: {unplaced}"


def test_the_layer_check_finds_an_upward_import():
    planted = {"analysis.core.evaluate": {"analysis.archive.run_table"}}
    assert _downward_offenders(planted) == {"analysis.core.evaluate": ["analysis.archive.run_table"]}
    assert _downward_offenders({"analysis.live.live_records": {"analysis.archive.run_table", "analysis.core.evaluate"}}) == {}


def _pool_constructions(path: Path) -> list[int]:
    """Lines of ``path`` that build a process pool themselves (``ProcessPoolExecutor(...)``, ``Pool(...)``)."""
    tree = ast.parse(path.read_text(encoding="utf-8"))
    return [node.lineno for node in ast.walk(tree) if isinstance(node, ast.Call)
            and getattr(node.func, "attr", getattr(node.func, "id", "")) in ("ProcessPoolExecutor", "Pool")]


def test_every_process_pool_is_the_one_helper():
    """Pools elsewhere would not die with their creator (runners.worker_pool's guarantees)."""
    helper = ROOT / "runners" / "worker_pool.py"
    offenders = {str(p.relative_to(ROOT)): lines for p in _modules().values() if p != helper
                 and (lines := _pool_constructions(p))}
    assert not offenders, f"build process pools with runners.worker_pool.worker_pool: {offenders}"
    assert _pool_constructions(helper), "the checker no longer finds the helper's own pool"
