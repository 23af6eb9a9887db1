"""The report plan (which notebooks to execute, with which parameters) and the site navigation from _quarto.yml."""
from __future__ import annotations

import enum
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import yaml


class Requirement(str, enum.Enum):
    """Inputs a page may need; a page whose requirement is unavailable is skipped with the reason."""

    ARCHIVE = "archive"
    SHARED = "shared"
    KITTI_POSES = "kitti_poses"
    SEQUENCES = "sequences"
    # inputs of the catalogue (runners/inputs.py): found locally, else fetched from their public source
    TUM_FR1_XYZ = "tum_fr1_xyz_head90"
    TUM_FR1_XYZ_WHOLE = "tum_fr1_xyz"  # the whole sequence (798 frames; only the full grid's page needs it)
    KITTI_07 = "kitti_07_head160"
    CORRUPTION_SAMPLES = "corruption_samples"


class Grid(str, enum.Enum):
    """Which parameter set a build executes: the default build is sized for a newcomer's first run
    (the live pages on reduced grids that still draw every figure); ``full`` adds each page's
    ``full:`` overrides from the plan (the heavier grids: more seeds, severities, families)."""

    DEFAULT = "default"
    FULL = "full"


class PageStatus(str, enum.Enum):
    """What happened to a plan entry during a build."""

    OK = "ok"                    # executed without error
    CACHED = "cached"            # executed copy up to date, not re-executed
    FAILED = "failed"            # execution raised; the executed copy shows the error
    SKIPPED = "skipped"          # a required input was not available
    NOT_PRESENT = "not present"  # the notebook file does not exist (yet)
    NOT_SELECTED = "not selected"  # excluded by --only, or a page of another grid (PageSpec.grids)


@dataclass(frozen=True)
class PageSpec:
    """One plan entry."""

    notebook: str
    parameters: dict[str, Any] = field(default_factory=dict)
    requires: tuple[Requirement, ...] = ()
    source: str | None = None  # the notebook file executed for this page, when one notebook serves several pages
    full: dict[str, Any] = field(default_factory=dict)  # parameter overrides of the full grid (Grid.FULL)
    grids: tuple["Grid", ...] = tuple(Grid)  # the grids that execute this page (a page too slow for the default
    #                                          build lists only full; other builds list it as not selected)

    def runs_in(self, grid: "Grid") -> bool:
        """Whether a build of ``grid`` executes this page."""
        return Grid(grid) in self.grids

    @property
    def stem(self) -> str:
        return Path(self.notebook).stem

    def parameters_for(self, grid: "Grid") -> dict[str, Any]:
        """The page's parameters under ``grid``: the plan's ``parameters``, then (full) its ``full:`` overrides."""
        return {**self.parameters, **(self.full if Grid(grid) is Grid.FULL else {})}

    @property
    def source_notebook(self) -> str:
        """The notebook file in the plan's folder that is executed (``notebook`` unless ``source`` is set)."""
        return self.source or self.notebook


@dataclass(frozen=True)
class ReportPlan:
    """The plan file's content and where its notebooks live."""

    path: Path
    notebooks_dir: Path
    pages: tuple[PageSpec, ...]

    def notebook_path(self, page: PageSpec) -> Path:
        return self.notebooks_dir / page.source_notebook


def _fail(path: Path, problem: str) -> ValueError:
    return ValueError(f"report plan {path}: {problem}")


def load_plan(path: str | Path) -> ReportPlan:
    """Read and validate a report plan YAML file (see notebooks/report_plan.yml)."""
    plan_path = Path(path).resolve()
    if not plan_path.is_file():
        raise FileNotFoundError(f"report plan {plan_path} does not exist")
    try:
        content = yaml.safe_load(plan_path.read_text(encoding="utf-8")) or {}
    except yaml.YAMLError as error:
        raise _fail(plan_path, f"not valid YAML ({error})") from error
    entries = content.get("pages") if isinstance(content, dict) else None
    if not isinstance(entries, list):
        raise _fail(plan_path, "needs a top-level 'pages:' list")
    pages: list[PageSpec] = []
    seen: set[str] = set()
    for number, entry in enumerate(entries, start=1):
        if not isinstance(entry, dict) or not isinstance(entry.get("notebook"), str):
            raise _fail(plan_path, f"page {number} needs a 'notebook:' file name")
        notebook = entry["notebook"]
        if not notebook.endswith(".ipynb") or "/" in notebook:
            raise _fail(plan_path, f"page {number}: notebook {notebook!r} must be a .ipynb file name in the plan's folder")
        if notebook in seen:
            raise _fail(plan_path, f"notebook {notebook!r} is listed twice")
        seen.add(notebook)
        unknown = set(entry) - {"notebook", "parameters", "requires", "source", "full", "grids"}
        if unknown:
            raise _fail(plan_path, f"page {notebook}: unknown keys {sorted(unknown)}")
        parameters = entry.get("parameters") or {}
        full = entry.get("full") or {}
        if not isinstance(parameters, dict) or not isinstance(full, dict):
            raise _fail(plan_path, f"page {notebook}: 'parameters' and 'full' must be mappings")
        try:
            requires = tuple(Requirement(r) for r in entry.get("requires") or [])
        except ValueError as error:
            raise _fail(plan_path, f"page {notebook}: {error}; known: {[r.value for r in Requirement]}") from error
        source = entry.get("source")
        if source is not None and (not isinstance(source, str) or not source.endswith(".ipynb") or "/" in source):
            raise _fail(plan_path, f"page {notebook}: source {source!r} must be a .ipynb file name in the plan's folder")
        try:
            grids = tuple(Grid(g) for g in entry.get("grids") or [g.value for g in Grid])
        except ValueError as error:
            raise _fail(plan_path, f"page {notebook}: {error}; known grids: {[g.value for g in Grid]}") from error
        pages.append(PageSpec(notebook=notebook, parameters=parameters, requires=requires, source=source,
                              full=full, grids=grids))
    return ReportPlan(path=plan_path, notebooks_dir=plan_path.parent, pages=tuple(pages))


@dataclass(frozen=True)
class NavLink:
    """A navbar entry: a link, or a section (text with child links)."""

    text: str
    href: str | None = None
    children: tuple["NavLink", ...] = ()


def _nav_item(item: Any, config: Path) -> NavLink:
    if isinstance(item, str):
        return NavLink(text=Path(item).stem, href=item)
    if not isinstance(item, dict):
        raise ValueError(f"{config}: navbar entry {item!r} is neither a file name nor a mapping")
    text = str(item.get("text") or Path(str(item.get("href", ""))).stem)
    if "menu" in item:
        return NavLink(text=text, children=tuple(_nav_item(child, config) for child in item["menu"] or []))
    if "href" not in item:
        raise ValueError(f"{config}: navbar entry {item!r} has neither 'href' nor 'menu'")
    return NavLink(text=text, href=str(item["href"]))


def load_quarto_config(path: str | Path) -> dict[str, Any]:
    """The parsed _quarto.yml."""
    config = Path(path)
    try:
        content = yaml.safe_load(config.read_text(encoding="utf-8"))
    except (OSError, yaml.YAMLError) as error:
        raise ValueError(f"{config}: cannot read the Quarto config ({error})") from error
    if not isinstance(content, dict):
        raise ValueError(f"{config}: the Quarto config is not a mapping")
    return content


def load_navbar(path: str | Path) -> tuple[str, tuple[NavLink, ...]]:
    """Site title and navbar entries (``website.navbar.left`` then ``right``) of a _quarto.yml."""
    config = Path(path)
    website = load_quarto_config(config).get("website") or {}
    navbar = website.get("navbar") or {}
    items = list(navbar.get("left") or []) + list(navbar.get("right") or [])
    return str(website.get("title") or "Report"), tuple(_nav_item(item, config) for item in items)


def nav_hrefs(links: tuple[NavLink, ...]) -> list[str]:
    """Every href in the navbar, in order."""
    found: list[str] = []
    for link in links:
        if link.href:
            found.append(link.href)
        found.extend(nav_hrefs(link.children))
    return found


DOCUMENT_SUFFIX = ".md"  # a navbar entry naming a Markdown file is a documentation page (docs/*.md)


def document_stem(href: str) -> str:
    """A documentation page's site name: its path without suffix, folders joined by '-' (``docs/live_study.md`` ->
    ``docs-live_study``), so a document never takes the name of the notebook page it documents."""
    return "-".join(Path(href).with_suffix("").parts)


def page_stem(href: str) -> str:
    """The site name of a navbar href: a notebook's stem, a document's ``document_stem`` (never the same)."""
    return document_stem(href) if Path(href).suffix == DOCUMENT_SUFFIX else Path(href).stem


def nav_titles(links: tuple[NavLink, ...]) -> dict[str, str]:
    """Navbar text keyed by page stem (page titles for the landing page)."""
    titles: dict[str, str] = {}
    for link in links:
        if link.href:
            titles[page_stem(link.href)] = link.text
        titles.update(nav_titles(link.children))
    return titles


def nav_sections(links: tuple[NavLink, ...]) -> dict[str, str]:
    """Navbar section name keyed by page stem."""
    sections: dict[str, str] = {}
    for link in links:
        for child in link.children:
            if child.href:
                sections[page_stem(child.href)] = link.text
    return sections


def nav_documents(links: tuple[NavLink, ...], root: Path) -> list[tuple[str, str, Path]]:
    """(stem, title, file) of every navbar entry that names a Markdown document under ``root``, in order."""
    found: list[tuple[str, str, Path]] = []
    for link in links:
        if link.href and Path(link.href).suffix == DOCUMENT_SUFFIX:
            found.append((document_stem(link.href), link.text, root / link.href))
        found += nav_documents(link.children, root)
    return found
