"""One parameter check for every notebook: declared names, declared types, allowed values, checked at the door.

A notebook declares its parameters in its ``parameters`` cell, one literal per line, typed by an annotation
(``workers: "Optional[int]" = None``: quoted, so the kernel need not import typing, and a form
papermill's parser reads) or by the literal's own type (``max_diff = 0.01`` is a float). Papermill
only warns about a parameter the notebook does not declare and casts values by their text, so a wrong name
or type used to run on with defaults or fail deep inside. :func:`check_parameters` (the first line of the
cell after the parameters, so it also guards a direct papermill run) and :func:`check_values` (used by
``analysis.report_build`` before it executes a page) reject them at once, naming the parameter and what it
accepts.
"""
from __future__ import annotations

import ast
import os
from dataclasses import dataclass
from pathlib import Path
from types import ModuleType
from typing import Any, Mapping

import nbformat

from analysis.core.convention import (
    DEFAULT_CONVENTION,
    METRIC_COLUMNS,
    Alignment,
    ConventionError,
    RpeUnit,
    convention_from,
)
from runners.config import PROJECT_ROOT
from runners.errors import ProjectError


class NotebookParameterError(ProjectError, ValueError):
    """A notebook parameter that is not declared, has the wrong type or a value outside the allowed ones."""


_TYPES: dict[str, tuple[type, ...]] = {"str": (str,), "int": (int,), "float": (float, int), "bool": (bool,),
                                       "list": (list, tuple), "dict": (dict,), "None": (type(None),)}
# Parameters whose value must be one of a fixed set (wherever a notebook declares them).
CHOICES: dict[str, tuple[str, ...]] = {
    "metric": METRIC_COLUMNS,
    "alignment": tuple(a.value for a in Alignment),
    "rpe_unit": tuple(u.value for u in RpeUnit) + ("meters",),
}
# List parameters whose every element must be one of a fixed set.
ELEMENT_CHOICES: dict[str, tuple[str, ...]] = {"sensitivity_alignments": CHOICES["alignment"]}
CONVENTION_NAMES: tuple[str, ...] = tuple(DEFAULT_CONVENTION.as_dict())
# Names a kernel defines before any cell runs (never parameters).
KERNEL_NAMES = frozenset({"In", "Out", "get_ipython", "exit", "quit", "open"})


@dataclass(frozen=True)
class ParamSpec:
    """One declared parameter: its name, the type names it accepts and its default literal."""

    name: str
    types: tuple[str, ...]
    default: Any

    def accepts(self, value: Any) -> bool:
        for name in self.types:
            allowed = _TYPES[name]
            if isinstance(value, bool) and bool not in allowed:
                continue  # True is an int to Python, not to a notebook
            if isinstance(value, allowed):
                return True
        return False

    @property
    def described(self) -> str:
        choices = CHOICES.get(self.name)
        if choices:
            return "one of " + ", ".join(repr(c) for c in choices)
        return " or ".join(self.types)


def _annotation_types(node: ast.expr, where: str) -> tuple[str, ...]:
    """``int``, ``Optional[int]`` or ``Union[int, str]`` (the forms papermill's parser reads) as type names."""
    text = node.value if isinstance(node, ast.Constant) and isinstance(node.value, str) else ast.unparse(node)
    inner = text
    for wrapper, extra in (("Optional[", ", None"), ("Union[", "")):
        if text.startswith(wrapper) and text.endswith("]"):
            inner = text[len(wrapper):-1] + extra
    names = tuple(part.strip() for part in inner.replace("|", ",").split(","))
    unknown = [n for n in names if n not in _TYPES]
    if unknown:
        raise NotebookParameterError(f"{where}: annotation {text!r} uses {unknown}; declare with {sorted(_TYPES)}")
    return names


def _literal_type(value: Any) -> tuple[str, ...]:
    if isinstance(value, bool):
        return ("bool",)
    if value is None:
        return ("None",)
    for name, kind in (("int", int), ("float", float), ("str", str), ("list", (list, tuple)), ("dict", dict)):
        if isinstance(value, kind):
            return (name,)
    return ()


def parameters_cell(notebook: str | os.PathLike) -> str:
    """Source of the notebook's cell tagged ``parameters``."""
    nb = nbformat.read(str(notebook), as_version=4)
    for cell in nb.cells:
        if cell.cell_type == "code" and "parameters" in cell.metadata.get("tags", []):
            return cell.source
    raise NotebookParameterError(f"{notebook}: no cell tagged 'parameters'")


def declared_parameters(notebook: str | os.PathLike) -> dict[str, ParamSpec]:
    """The parameters a notebook declares, with the types each accepts."""
    specs: dict[str, ParamSpec] = {}
    for node in ast.parse(parameters_cell(notebook)).body:
        where = f"{Path(notebook).name}, parameters cell line {node.lineno}"
        if isinstance(node, ast.AnnAssign) and isinstance(node.target, ast.Name):
            default = ast.literal_eval(node.value) if node.value is not None else None
            specs[node.target.id] = ParamSpec(node.target.id, _annotation_types(node.annotation, where), default)
        elif isinstance(node, ast.Assign) and len(node.targets) == 1 and isinstance(node.targets[0], ast.Name):
            default = ast.literal_eval(node.value)
            types = _literal_type(default)
            if types == ("None",):
                raise NotebookParameterError(f"{where}: {node.targets[0].id} = None needs a type annotation "
                                     f"(e.g. {node.targets[0].id}: \"Optional[str]\" = None)")
            if types == ("int",) and node.targets[0].id in CONVENTION_NAMES:
                types = ("float",)
            specs[node.targets[0].id] = ParamSpec(node.targets[0].id, types, default)
    return specs


def _resolve(notebook: str | os.PathLike) -> Path:
    return resolve_notebook(notebook)


def resolve_notebook(notebook: str | os.PathLike) -> Path:
    """The notebook's file: as given (absolute or from the working directory), else from the project root.

    Papermill runs a kernel in the notebook's own folder, so ``notebooks/x.ipynb`` written in a notebook
    must not become ``notebooks/notebooks/x.ipynb``.
    """
    path = Path(notebook).expanduser()
    if path.is_absolute():
        return path.resolve()
    for candidate in (Path.cwd() / path, PROJECT_ROOT / path, PROJECT_ROOT / "notebooks" / path.name):
        if candidate.is_file():
            return candidate.resolve()
    return (Path.cwd() / path).resolve()


def check_values(notebook: str | os.PathLike, values: Mapping[str, Any]) -> None:
    """Raise ``NotebookParameterError`` listing every unknown, mistyped or disallowed parameter in ``values``."""
    path = _resolve(notebook)
    specs = declared_parameters(path)
    problems: list[str] = []
    unknown = sorted(set(values) - set(specs))
    if unknown:
        problems.append(f"unknown parameter(s) {unknown}; {path.name} accepts: {', '.join(sorted(specs))}")
    for name, value in values.items():
        spec = specs.get(name)
        if spec is None:
            continue
        if not spec.accepts(value):
            problems.append(f"{name}={value!r} is a {type(value).__name__}; {name} accepts {spec.described}")
        elif name in CHOICES and value not in CHOICES[name]:
            problems.append(f"{name}={value!r} is not allowed; {name} accepts {spec.described}")
        elif name in ELEMENT_CHOICES and any(v not in ELEMENT_CHOICES[name] for v in value):
            allowed = ", ".join(repr(c) for c in ELEMENT_CHOICES[name])
            problems.append(f"{name}={value!r} is not allowed; each element must be one of {allowed}")
    if not problems:
        convention = {k: values.get(k, specs[k].default) for k in CONVENTION_NAMES if k in specs}
        try:
            convention_from(convention)
        except ConventionError as error:
            problems.append(str(error))
    if problems:
        raise NotebookParameterError(f"{path.name}: " + "; ".join(problems))


def _user_values(namespace: Mapping[str, Any]) -> dict[str, Any]:
    return {name: value for name, value in namespace.items()
            if not name.startswith("_") and name not in KERNEL_NAMES and not callable(value)
            and not isinstance(value, ModuleType)}


def check_parameters(notebook: str | os.PathLike, namespace: Mapping[str, Any]) -> dict[str, Any]:
    """Check the parameters now defined in a kernel (``globals()``) against the notebook's declarations.

    Call it first in the cell after the parameters cell: at that point every non-private value in the
    namespace came from the parameters cell or papermill's injected cell. Returns the parameters.
    """
    values = _user_values(namespace)
    check_values(notebook, values)
    return values
