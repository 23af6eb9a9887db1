"""Quarto detection and rendering of the staged site (executed notebooks, never re-executed)."""
from __future__ import annotations

import enum
import shutil
import subprocess
from pathlib import Path

import nbformat
import yaml

from analysis.core.provenance import load_sidecars
from analysis.site.offline import SITE_EXECUTED, SITE_FIGURES, SitePage, copy_figures, decorate_notebook
from analysis.site.plan import load_quarto_config

STAGED_OUTPUT = "_site"


class Renderer(str, enum.Enum):
    """How the site is rendered; ``auto`` picks Quarto when it is on PATH."""

    AUTO = "auto"
    QUARTO = "quarto"
    OFFLINE = "offline"


def quarto_executable() -> str | None:
    """Path of the ``quarto`` command, if installed."""
    return shutil.which("quarto")


def quarto_version() -> str | None:
    """``quarto --version`` output, or None when Quarto is absent or broken."""
    executable = quarto_executable()
    if executable is None:
        return None
    try:
        done = subprocess.run([executable, "--version"], capture_output=True, text=True, timeout=60)
    except (OSError, subprocess.TimeoutExpired):
        return None
    return done.stdout.strip() if done.returncode == 0 else None


def choose_renderer(requested: Renderer | str) -> Renderer:
    """Resolve ``auto``; asking for Quarto without it installed is an error."""
    requested = Renderer(requested)
    if requested is Renderer.AUTO:
        return Renderer.QUARTO if quarto_version() else Renderer.OFFLINE
    if requested is Renderer.QUARTO and not quarto_version():
        raise RuntimeError("--renderer quarto was asked for but no working `quarto` is on PATH "
                           "(install Quarto or use --renderer offline)")
    return requested


def stage_quarto_project(stage_dir: Path, quarto_config: Path, pages: list[SitePage], landing_qmd: str,
                         figures_dir: Path | None, footer: str = "", documents: dict[str, Path] | None = None) -> Path:
    """Write a Quarto project in ``stage_dir``: config, index.qmd, placeholders and decorated executed notebooks.

    ``documents``: navbar href -> Markdown file (docs/*.md), copied to the same place so the navbar resolves.
    """
    shutil.rmtree(stage_dir, ignore_errors=True)
    stage_dir.mkdir(parents=True)
    config = load_quarto_config(quarto_config)
    project = dict(config.get("project") or {})
    project["output-dir"] = STAGED_OUTPUT  # relative: Quarto joins it to the project folder; moved to site_dir after
    project["render"] = ["index.qmd"] + [f"{page.stem}.{'ipynb' if page.executed_notebook else 'qmd'}" for page in pages] \
        + sorted(documents or {})
    project["resources"] = [f"{SITE_FIGURES}/*", f"{SITE_EXECUTED}/*", "build.json"]
    config["project"] = project
    config["execute"] = {"enabled": False, "freeze": False}
    if footer:
        website = dict(config.get("website") or {})
        website["page-footer"] = {"center": footer}
        config["website"] = website
    (stage_dir / "_quarto.yml").write_text(yaml.safe_dump(config, sort_keys=False, allow_unicode=True), encoding="utf-8")
    (stage_dir / "index.qmd").write_text(landing_qmd, encoding="utf-8")
    for href, source in (documents or {}).items():
        (stage_dir / href).parent.mkdir(parents=True, exist_ok=True)
        if source.is_file():
            shutil.copyfile(source, stage_dir / href)
    figures_present = copy_figures(figures_dir, stage_dir)
    sidecars = load_sidecars(figures_dir) if figures_dir is not None and figures_dir.is_dir() else {}
    for page in pages:
        if page.executed_notebook is None:
            (stage_dir / f"{page.stem}.qmd").write_text(
                f"---\ntitle: {yaml.safe_dump(page.title).strip()}\n---\n\n{page.markdown or ''}", encoding="utf-8")
            continue
        nb = nbformat.read(page.executed_notebook, as_version=4)
        decorated, ordinals = decorate_notebook(nb, page, sidecars, figures_present, degrade=False)
        for cell in decorated.cells:  # Quarto gives cells no ids: anchor each code cell in its first output
            if cell.cell_type == "code" and cell.id in ordinals:
                anchor = nbformat.v4.new_output("display_data", data={
                    "text/html": f'<a id="cell-{ordinals[cell.id]}" class="fod-cell-anchor"></a>'})
                cell.outputs = [anchor, *cell.get("outputs", [])]
        nbformat.write(decorated, stage_dir / f"{page.stem}.ipynb")
        (stage_dir / SITE_EXECUTED).mkdir(exist_ok=True)
        shutil.copyfile(page.executed_notebook, stage_dir / SITE_EXECUTED / f"{page.stem}.ipynb")
    return stage_dir


def render_quarto(stage_dir: Path, site_dir: Path, timeout_s: int = 1800) -> subprocess.CompletedProcess[str]:
    """Run ``quarto render`` on the staged project, then swap its output in as ``site_dir`` (raises on failure)."""
    executable = quarto_executable()
    if executable is None:
        raise RuntimeError("quarto is not on PATH")
    done = subprocess.run([executable, "render", str(stage_dir), "--no-execute"], capture_output=True, text=True,
                          timeout=timeout_s)
    if done.returncode != 0:
        raise RuntimeError(f"quarto render {stage_dir} failed (exit {done.returncode}):\n{done.stderr[-4000:]}")
    rendered = stage_dir / STAGED_OUTPUT
    if not (rendered / "index.html").is_file():
        raise RuntimeError(f"quarto render {stage_dir} produced no {rendered / 'index.html'}")
    previous = site_dir.with_name(f".{site_dir.name}.previous")
    shutil.rmtree(previous, ignore_errors=True)
    if site_dir.exists():
        site_dir.rename(previous)
    shutil.move(str(rendered), str(site_dir))
    shutil.rmtree(previous, ignore_errors=True)
    return done
