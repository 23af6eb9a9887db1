"""Save figures and tables with a JSON sidecar saying how each was made (notebook, cell, inputs, code, command)."""
from __future__ import annotations

import base64
import io
import json
import os
import re
import shlex
import sys
from datetime import datetime, timezone
from functools import lru_cache
from pathlib import Path
from typing import Any, Iterable, Mapping

from analysis.core.notebook_params import NotebookParameterError, declared_parameters, resolve_notebook
from runners.atomic_io import atomic_write_bytes, atomic_write_json, sha256_bytes, sha256_file
from runners.code_version import git_code_version
from runners.config import EXECUTED_DIR, FIGURES_DIR, PROJECT_ROOT

SIDECAR_SCHEMA = "failure-or-drift/provenance/1"
# Set by analysis.report_build for the kernel it starts, so a sidecar knows the executed copy's path.
EXECUTED_NOTEBOOK_ENV = "FOD_EXECUTED_NOTEBOOK"
PROVENANCE_METADATA_KEY = "fod_provenance"  # output-metadata key the site renderer looks for
FIGURE_ID_PATTERN = re.compile(r"^fig-[a-z0-9]+(?:-[a-z0-9]+)*$")
TABLE_ID_PATTERN = re.compile(r"^tbl-[a-z0-9]+(?:-[a-z0-9]+)*$")
PACKAGE_NAME = "failure-or-drift"


class Sidecar(dict):
    """A provenance record (a plain dict) that shows as one line when a notebook cell ends with it."""

    def _repr_pretty_(self, printer: Any, cycle: bool) -> None:
        outputs = ", ".join(f"{fmt} {Path(o['path']).name}" for fmt, o in self.get("outputs", {}).items())
        printer.text(f"<{self.get('kind')} {self.get('id')} saved: {outputs}; provenance {self.get('id')}.json>")


def _check_id(artifact_id: str, pattern: re.Pattern[str], kind: str) -> None:
    if not isinstance(artifact_id, str) or not pattern.match(artifact_id):
        prefix = "fig-" if kind == "figure" else "tbl-"
        raise ValueError(
            f"{kind} id {artifact_id!r} is not a Quarto label: use lower-case words joined by '-', "
            f"starting with {prefix!r} (e.g. {prefix}validity); it is also the file stem")


def current_cell_id(notebook: str | os.PathLike) -> str | None:
    """Stable id (nbformat ``cell.id``) of the running cell in the notebook's source file, else None.

    The execution count shifts with papermill's injected cell; the id does not. The running cell is the
    last input in IPython's history; it is found in the source notebook by its code.
    """
    try:
        import nbformat
        from IPython import get_ipython
    except ImportError:  # pragma: no cover
        return None
    shell = get_ipython()
    history = getattr(getattr(shell, "history_manager", None), "input_hist_raw", None) if shell else None
    if not history:
        return None
    running = history[-1].strip()
    try:
        cells = nbformat.read(str(resolve_notebook(notebook)), as_version=4).cells
    except (OSError, ValueError):
        return None
    return next((c.get("id") for c in cells if c.cell_type == "code" and c.source.strip() == running), None)


def current_cell() -> int | None:
    """Execution count of the running IPython cell (= code-cell ordinal under papermill), else None."""
    try:
        from IPython import get_ipython
    except ImportError:  # pragma: no cover - IPython is a dependency of the kernel stack
        return None
    shell = get_ipython()
    if shell is None:
        return None
    count = getattr(shell, "execution_count", None)
    # IPython (>= 7) advances the counter as a cell starts, so the running cell's number is one less.
    return int(count) - 1 if isinstance(count, int) and count > 1 else None


@lru_cache(maxsize=1)
def code_version() -> dict[str, Any]:
    """Git commit and dirty flag of the project tree (``runners.code_version``); the package version when git is
    unavailable."""
    git = git_code_version()
    if git["commit"]:
        return {"source": "git", **git}
    try:
        from importlib.metadata import version
        package_version = version(PACKAGE_NAME)
    except Exception:  # noqa: BLE001 - metadata absent when not installed
        package_version = None
    return {"source": "package", "version": package_version, "commit": None, "dirty": None}


_HASH_CACHE: dict[tuple[str, int, int], str] = {}


def _hash_cached(path: Path) -> str:
    stat = path.stat()
    key = (str(path), stat.st_size, stat.st_mtime_ns)
    if key not in _HASH_CACHE:
        _HASH_CACHE[key] = sha256_file(path)
    return _HASH_CACHE[key]


def _display_path(path: Path) -> str:
    try:
        return str(path.relative_to(PROJECT_ROOT))
    except ValueError:
        return str(path)


def hash_inputs(inputs: Iterable[str | os.PathLike]) -> list[dict[str, Any]]:
    """One record per input: files get their sha256; folders list every file under them with its sha256."""
    records: list[dict[str, Any]] = []
    for raw in inputs:
        path = Path(raw).expanduser().resolve()
        if path.is_file():
            records.append({"path": _display_path(path), "kind": "file", "bytes": path.stat().st_size,
                            "sha256": _hash_cached(path)})
        elif path.is_dir():
            files = sorted(p for p in path.rglob("*") if p.is_file())
            entries = [{"path": str(p.relative_to(path)), "bytes": p.stat().st_size, "sha256": _hash_cached(p)}
                       for p in files]
            tree_digest = sha256_bytes("".join(f"{e['sha256']}  {e['path']}\n" for e in entries).encode())
            records.append({"path": _display_path(path), "kind": "folder", "files": entries,
                            "n_files": len(entries), "bytes": sum(e["bytes"] for e in entries),
                            "sha256": tree_digest})
        else:
            raise FileNotFoundError(f"provenance input {path} does not exist (neither a file nor a folder)")
    return records


def _kernel_relative(value: str, kernel_cwd: Path) -> str:
    """An absolute path parameter as seen from the kernel's working folder (so the command has no build path)."""
    path = Path(value)
    if path.is_absolute() and path.exists():
        return os.path.relpath(path, kernel_cwd)
    return value


def _cli_value(value: Any, kernel_cwd: Path | None = None) -> tuple[str, str]:
    """Papermill flag and text for one parameter: strings with -r, numbers/bools/None with -p, rest -y."""
    if isinstance(value, str):
        return "-r", _kernel_relative(value, kernel_cwd) if kernel_cwd is not None else value
    if value is None or isinstance(value, (bool, int, float)):
        return "-p", "None" if value is None else str(value)
    return "-y", json.dumps(value)


def page_stem(sidecar: Mapping[str, Any]) -> str:
    """The report page an artifact belongs to: its executed notebook's stem (a notebook may serve several pages)."""
    return Path(sidecar.get("executed_notebook") or sidecar.get("notebook") or "").stem


PAPERMILL_MODULE = "analysis.site.run_notebook"  # papermill's CLI with the report build's kernel settings


def papermill_command(notebook: str | os.PathLike, parameters: Mapping[str, Any],
                      executed: str | os.PathLike | None = None) -> str:
    """The one papermill command line that re-executes ``notebook`` with ``parameters``.

    It runs as written from the project root in a plain shell: the project's interpreter by its relative
    path, papermill through ``analysis.site.run_notebook`` (papermill's arguments, the build's quiet IPC kernel), paths
    relative to the project root, and path parameters relative to the kernel's folder (``--cwd``).
    """
    source = resolve_notebook(notebook)
    output = Path(executed) if executed is not None else EXECUTED_DIR / source.name
    kernel_cwd = source.resolve().parent
    parts = [_interpreter(), "-m", PAPERMILL_MODULE, _display_path(source.resolve()), _display_path(output.resolve()),
             "--cwd", _display_path(kernel_cwd)]
    for name in sorted(parameters):
        flag, text = _cli_value(parameters[name], kernel_cwd)
        if flag == "-y":
            parts += [flag, f"{name}: {text}"]
        else:
            parts += [flag, name, text]
    return " ".join(shlex.quote(p) for p in parts)


def _interpreter() -> str:
    """This interpreter as the project names it (``.venv/bin/python``), not its resolved symlink target."""
    venv = PROJECT_ROOT / ".venv" / "bin" / "python"
    if venv.exists():
        return ".venv/bin/python"
    return _display_path(Path(sys.executable))


def _executed_path(notebook: str) -> str:
    explicit = os.environ.get(EXECUTED_NOTEBOOK_ENV, "").strip()
    return _display_path(Path(explicit).resolve()) if explicit else _display_path(EXECUTED_DIR / Path(notebook).name)


def build_sidecar(artifact_id: str, kind: str, *, notebook: str, parameters: Mapping[str, Any],
                  inputs: Iterable[str | os.PathLike], caption: str, outputs: Mapping[str, Path],
                  cell: int | None = None) -> Sidecar:
    """The provenance record of one figure or table (the sidecar JSON's content)."""
    notebook_path = _display_path(resolve_notebook(notebook))
    executed = _executed_path(notebook)
    return Sidecar({
        "schema": SIDECAR_SCHEMA,
        "id": artifact_id,
        "kind": kind,
        "caption": caption,
        "notebook": notebook_path,
        "executed_notebook": executed,
        "cell": current_cell_id(notebook),  # the stable id of the cell in notebooks/*.ipynb
        "execution_count": cell if cell is not None else current_cell(),
        "parameters": json.loads(json.dumps(dict(parameters), default=str)),
        "inputs": hash_inputs(inputs),
        "outputs": {fmt: {"path": _display_path(path), "sha256": sha256_file(path)} for fmt, path in outputs.items()},
        "code_version": code_version(),
        "command": papermill_command(notebook, parameters, PROJECT_ROOT / executed),
        "command_cwd": "project root (relative paths in the command are relative to it)",
        "rebuild_command": f"python -m analysis.report_build --only {Path(notebook).stem}",
        "created": datetime.now(timezone.utc).isoformat(timespec="seconds"),
    })


RUNS_SUBDIR = "runs"
# Parameters that say where inputs are or outputs go: they do not change an artifact's content.
LOCATION_PARAMETERS = frozenset({"archive", "kitti_poses", "sequences", "samples", "figures_dir", "live_root",
                                 "output_root", "runs_root", "workers"})


def changed_parameters(notebook: str | os.PathLike, parameters: Mapping[str, Any]) -> dict[str, Any]:
    """The parameters that differ from the notebook's declared defaults (locations and workers excepted)."""
    try:
        defaults = {name: spec.default for name, spec in declared_parameters(resolve_notebook(notebook)).items()}
    except (OSError, ValueError, NotebookParameterError):
        return {}
    canonical = lambda v: json.dumps(v, sort_keys=True, default=str)  # noqa: E731
    return {k: v for k, v in parameters.items() if k not in LOCATION_PARAMETERS and k in defaults
            and canonical(v) != canonical(defaults[k])}


def artifact_dir(notebook: str | os.PathLike, parameters: Mapping[str, Any],
                 out_dir: str | os.PathLike | None = None) -> Path:
    """Where an artifact goes: ``out_dir`` if the caller chose one, else ``figures/``, except for a run
    outside the report build with non-default parameters: ``figures/runs/<parameter hash>/``, so such a run
    never overwrites the report's own figures and sidecars."""
    if out_dir is not None and Path(out_dir).resolve() != Path(FIGURES_DIR).resolve():
        return Path(out_dir)
    if os.environ.get(EXECUTED_NOTEBOOK_ENV, "").strip():
        return Path(FIGURES_DIR)  # the report build's own kernel
    changed = changed_parameters(notebook, parameters)
    if not changed:
        return Path(FIGURES_DIR)
    digest = sha256_bytes(json.dumps({"notebook": Path(notebook).name, "parameters": changed}, sort_keys=True,
                                     default=str).encode())
    return Path(FIGURES_DIR) / RUNS_SUBDIR / digest[:12]


def _display_in_kernel(png: bytes, sidecar: Mapping[str, Any]) -> None:
    """Show the saved PNG as this cell's output, tagged with its id so the site can link it."""
    try:
        from IPython import get_ipython
        from IPython.display import display
    except ImportError:  # pragma: no cover
        return
    if get_ipython() is None:
        return
    tag = {"id": sidecar["id"], "sidecar": f"{sidecar['id']}.json", "caption": sidecar["caption"],
           "cell": sidecar["cell"], "execution_count": sidecar["execution_count"], "notebook": sidecar["notebook"]}
    display({"image/png": base64.b64encode(png).decode("ascii"), "text/plain": f"<{sidecar['id']}>"},
            raw=True, metadata={PROVENANCE_METADATA_KEY: tag})


def save_figure(fig: Any, figure_id: str, *, notebook: str, parameters: Mapping[str, Any],
                inputs: Iterable[str | os.PathLike], caption: str = "", out_dir: str | os.PathLike | None = None,
                dpi: int = 150, display: bool = True) -> dict[str, Any]:
    """Write ``<figure_id>.png``, ``.svg`` and the ``.json`` sidecar atomically; return the sidecar.

    In a kernel the PNG is also displayed once (with the id in the output metadata) and the figure is
    closed in pyplot so the inline backend does not show it a second time.
    """
    _check_id(figure_id, FIGURE_ID_PATTERN, "figure")
    inputs = list(inputs)
    target = artifact_dir(notebook, parameters, out_dir)
    png_buffer, svg_buffer = io.BytesIO(), io.BytesIO()
    fig.savefig(png_buffer, format="png", dpi=dpi, bbox_inches="tight", metadata={"Software": None})
    fig.savefig(svg_buffer, format="svg", bbox_inches="tight", metadata={"Date": None})
    png_path = atomic_write_bytes(target / f"{figure_id}.png", png_buffer.getvalue())
    svg_path = atomic_write_bytes(target / f"{figure_id}.svg", svg_buffer.getvalue())
    sidecar = build_sidecar(figure_id, "figure", notebook=notebook, parameters=parameters, inputs=inputs,
                            caption=caption, outputs={"png": png_path, "svg": svg_path})
    atomic_write_json(target / f"{figure_id}.json", sidecar)
    if display:
        _display_in_kernel(png_buffer.getvalue(), sidecar)
        try:
            import matplotlib.pyplot as plt
            plt.close(fig)
        except Exception:  # noqa: BLE001 - a figure not managed by pyplot needs no closing
            pass
    return sidecar


def save_table(df: Any, table_id: str, *, notebook: str, parameters: Mapping[str, Any],
               inputs: Iterable[str | os.PathLike], caption: str = "", out_dir: str | os.PathLike | None = None,
               index: bool = False) -> dict[str, Any]:
    """Write ``<table_id>.csv`` and its ``.json`` sidecar atomically; return the sidecar."""
    _check_id(table_id, TABLE_ID_PATTERN, "table")
    inputs = list(inputs)
    target = artifact_dir(notebook, parameters, out_dir)
    csv_path = atomic_write_bytes(target / f"{table_id}.csv", df.to_csv(index=index, lineterminator="\n").encode())
    sidecar = build_sidecar(table_id, "table", notebook=notebook, parameters=parameters, inputs=inputs,
                            caption=caption, outputs={"csv": csv_path})
    atomic_write_json(target / f"{table_id}.json", sidecar)
    return sidecar


def load_sidecars(folder: str | os.PathLike = FIGURES_DIR) -> dict[str, dict[str, Any]]:
    """Every provenance sidecar in ``folder`` keyed by id (other JSON files are ignored)."""
    found: dict[str, dict[str, Any]] = {}
    for path in sorted(Path(folder).glob("*.json")):
        try:
            record = json.loads(path.read_text(encoding="utf-8"))
        except (OSError, json.JSONDecodeError) as error:
            raise ValueError(f"sidecar {path} is not readable JSON: {error}") from error
        if isinstance(record, dict) and record.get("schema") == SIDECAR_SCHEMA:
            found[record["id"]] = record
    return found
