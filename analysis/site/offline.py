"""Offline site renderer: executed notebooks -> HTML pages (nbconvert) with navbar, cell anchors and figure provenance links."""
from __future__ import annotations

import copy
import hashlib
import html
import re
import shutil
from dataclasses import dataclass
from datetime import datetime, timezone
from pathlib import Path
from typing import Any, Iterable

import nbformat
from bs4 import BeautifulSoup
from nbconvert import HTMLExporter
from nbconvert.filters.markdown_mistune import markdown2html_mistune

from analysis.core.provenance import PROVENANCE_METADATA_KEY, load_sidecars, page_stem
from analysis.site.plan import DOCUMENT_SUFFIX, NavLink, document_stem
from analysis.site.quarto_compat import degrade_markdown

TEMPLATES_DIR = Path(__file__).resolve().parent / "templates"
IMAGE_MIME_TYPES = ("image/png", "image/jpeg", "image/svg+xml", "image/gif")
SITE_FIGURES = "figures"
SITE_EXECUTED = "executed"
SITE_ASSETS = "assets"
FIGURE_SUFFIXES = {".png", ".svg", ".json", ".csv"}
SCROLL_FRAME = "fod-scroll"  # a table's own horizontal scroll frame (analysis.core.display writes tables in one)

SITE_CSS = """
.fod-navbar{position:sticky;top:0;z-index:10;background:#1f3a5f;color:#fff;padding:.4em 1em;font-family:sans-serif;
  display:flex;flex-wrap:wrap;align-items:center;gap:1.2em}
.fod-navbar a{color:#fff;text-decoration:none}.fod-navbar a:hover{text-decoration:underline}
.fod-navbar .fod-brand{font-weight:bold}
.fod-navbar ul{list-style:none;margin:0;padding:0;display:flex;gap:1.2em;flex-wrap:wrap}
.fod-navbar li{position:relative}
.fod-navbar li ul{display:none;position:absolute;background:#1f3a5f;padding:.5em;min-width:14em;flex-direction:column;gap:.3em}
.fod-navbar li:hover ul,.fod-navbar li:focus-within ul{display:flex}
.fod-nav-missing{opacity:.55}
.fod-footer{margin-top:3em;padding:1em;border-top:1px solid #ccc;font-size:.85em;color:#555;font-family:sans-serif}
.fod-provenance{font-size:.85em;color:#444;margin:.3em 0 1em 0;font-family:sans-serif}
.fod-page{max-width:72em;margin:1em auto;padding:0 1em;font-family:sans-serif}
.callout{border-left:4px solid #5b8def;background:#f3f6fc;padding:.2em 1em;margin:1em 0}
.callout-warning,.callout-caution{border-color:#e0a800;background:#fdf8e6}
.callout-important{border-color:#d9534f;background:#fcefee}
.callout-tip{border-color:#3c9a5f;background:#eef8f1}
a.anchor-link{visibility:hidden;text-decoration:none;margin-left:.2em}
h1:hover a.anchor-link,h2:hover a.anchor-link,h3:hover a.anchor-link{visibility:visible}
table{border-collapse:collapse}th,td{border:1px solid #ddd;padding:.2em .5em}
.fod-scroll{overflow-x:auto;max-width:100%;margin:.5em 0}
/* doubled class: outranks JupyterLab's ":not(.jp-RenderedMarkdown).jp-RenderedHTMLCommon td" (right-aligns all) */
.fod-scroll th:first-child,.fod-scroll td:first-child{position:sticky;left:0;background:#fff;z-index:1}
div.fod-scroll.fod-scroll td,div.fod-scroll.fod-scroll th{text-align:left}
div.fod-scroll.fod-scroll td.fod-num,div.fod-scroll.fod-scroll th.fod-num{text-align:right;font-variant-numeric:tabular-nums}
.fod-scroll th{background:#f3f5f8}
details.fod-code>summary,details.fod-parameters>summary{cursor:pointer;color:#555;font-size:.85em;font-family:sans-serif}
"""


@dataclass(frozen=True)
class SitePage:
    """A page to render: an executed notebook, or a markdown placeholder saying why there is none."""

    stem: str
    title: str
    executed_notebook: Path | None = None
    source_dir: Path | None = None  # where the notebook's relative links (e.g. ../figures/x.png) point from
    markdown: str | None = None

    @property
    def href(self) -> str:
        return f"{self.stem}.html"


def page_href(href: str) -> str:
    """Site-relative HTML file for a navbar href (``x.ipynb``/``x.qmd`` -> ``x.html``; a document
    ``docs/x.md`` -> ``docs-x.html``, ``analysis.site.plan.document_stem``)."""
    path = Path(href)
    if path.suffix == DOCUMENT_SUFFIX:
        return f"{document_stem(href)}.html"
    return path.with_suffix(".html").name if path.suffix in {".ipynb", ".qmd"} else href


def navbar_html(title: str, links: Iterable[NavLink], rendered: set[str]) -> str:
    """The site navbar; entries whose page is not part of this site are shown without a link."""
    def item(link: NavLink) -> str:
        if link.children:
            inner = "".join(item(child) for child in link.children)
            return f'<li><span class="fod-section">{html.escape(link.text)} ▾</span><ul>{inner}</ul></li>'
        target = page_href(link.href or "")
        if target in rendered:
            return f'<li><a href="{html.escape(target)}">{html.escape(link.text)}</a></li>'
        return f'<li><span class="fod-nav-missing" title="not part of this build">{html.escape(link.text)}</span></li>'
    entries = "".join(item(link) for link in links)
    return (f'<nav class="fod-navbar"><span class="fod-brand"><a href="index.html">{html.escape(title)}</a></span>'
            f"<ul>{entries}</ul></nav>")


def footer_html(renderer_label: str, created: str) -> str:
    return (f'<footer class="fod-footer">Rendered by <strong>{html.escape(renderer_label)}</strong> on '
            f'{html.escape(created)} · <a href="index.html">all pages</a> · '
            f'<a href="build.json">build record (JSON)</a></footer>')


def figure_alt(sidecar: dict[str, Any] | None, page: SitePage, cell: int, figure_id: str | None) -> str:
    """A figure's alt text: its caption, else its id, else where it was made."""
    if figure_id is None:
        return f"Figure made by {page.stem}.ipynb, cell {cell} (no caption was saved)"
    return (sidecar or {}).get("caption") or figure_id


def _provenance_links(sidecar: dict[str, Any] | None, page: SitePage, cell: int, figure_id: str | None) -> str:
    cell_link = f'<a href="{page.href}#cell-{cell}">{html.escape(page.stem)}.ipynb, cell {cell}</a>'
    executed = f'<a href="{SITE_EXECUTED}/{page.stem}.ipynb">executed notebook</a>'
    alt = html.escape(figure_alt(sidecar, page, cell, figure_id), quote=True)
    if figure_id is None:
        return (f'<div class="fod-provenance" data-alt="{alt}">Made by {cell_link} ({executed}); '
                f"no provenance sidecar was saved for this image.</div>")
    safe_id = html.escape(figure_id)
    caption = html.escape(sidecar.get("caption", "")) if sidecar else ""
    extra = (f' · <a href="{SITE_FIGURES}/{safe_id}.json">provenance (JSON)</a>'
             f' · <a href="{SITE_FIGURES}/{safe_id}.svg">SVG</a>') if sidecar else " · sidecar missing from figures/"
    return (f'<div class="fod-provenance" id="{safe_id}" data-alt="{alt}"><strong>{safe_id}</strong>'
            f'{": " + caption if caption else ""} — made by {cell_link} ({executed}){extra}</div>')


def _parse_time(text: Any) -> datetime | None:
    try:
        parsed = datetime.fromisoformat(str(text))
    except ValueError:
        return None
    return parsed if parsed.tzinfo else parsed.replace(tzinfo=timezone.utc)


def current_sidecars(sidecars: dict[str, dict[str, Any]], nb: nbformat.NotebookNode) -> dict[str, dict[str, Any]]:
    """Sidecars written during this executed notebook's run (older ones may name cells that have since moved)."""
    started = _parse_time((nb.metadata.get("papermill") or {}).get("start_time"))
    if started is None:
        return sidecars
    floor = started.replace(microsecond=0)
    return {i: s for i, s in sidecars.items() if (_parse_time(s.get("created")) or floor) >= floor}


def _table_links(sidecar: dict[str, Any], page: SitePage, cell: int) -> str:
    safe_id = html.escape(sidecar["id"])
    caption = html.escape(sidecar.get("caption", ""))
    return (f'<div class="fod-provenance" id="{safe_id}"><strong>{safe_id}</strong>{": " + caption if caption else ""}'
            f' — saved by <a href="{page.href}#cell-{cell}">{html.escape(page.stem)}.ipynb, cell {cell}</a> · '
            f'<a href="{SITE_FIGURES}/{safe_id}.csv">CSV</a> · '
            f'<a href="{SITE_FIGURES}/{safe_id}.json">provenance (JSON)</a></div>')


def decorate_notebook(nb: nbformat.NotebookNode, page: SitePage, sidecars: dict[str, dict[str, Any]],
                      figures_present: set[str], degrade: bool = True) -> tuple[nbformat.NotebookNode, dict[str, int]]:
    """Copy of ``nb`` with a provenance line after every image output (and Quarto-only markdown degraded).

    Returns the copy and the map cell id -> code-cell ordinal (the ``#cell-<n>`` anchor; under papermill
    the ordinal equals the execution count a sidecar records).
    """
    nb = copy.deepcopy(nb)
    nb.nbformat, nb.nbformat_minor = 4, max(5, nb.get("nbformat_minor", 0))
    # Widget state (tqdm progress bars) makes nbconvert load a widget manager from a CDN; the offline site
    # must not reach the network, so drop the state: the outputs' text/plain form is shown instead.
    nb.metadata.pop("widgets", None)
    for cell in nb.cells:
        for output in cell.get("outputs", []):
            output.get("data", {}).pop("application/vnd.jupyter.widget-view+json", None)
    _drop_frozen_progress(nb)
    _parameters_as_table(nb)
    sidecars = current_sidecars(sidecars, nb)
    by_cell = {(page_stem(s), s.get("execution_count", s.get("cell"))): i for i, s in sidecars.items() if s.get("kind") == "figure"}
    tables_by_cell: dict[tuple[str, Any], list[str]] = {}
    for table_id, sidecar in sorted(sidecars.items()):
        if sidecar.get("kind") == "table":
            tables_by_cell.setdefault((page_stem(sidecar), sidecar.get("execution_count", sidecar.get("cell"))), []).append(table_id)
    ordinals: dict[str, int] = {}
    code_ordinal = 0
    for index, cell in enumerate(nb.cells):
        if not cell.get("id"):
            cell["id"] = f"fod-cell-{index}"
        if cell.get("metadata", {}).get(PARAMETERS_TABLE_KEY):
            code_ordinal += 1  # was a code cell (execution counts include it): keep the anchors aligned
            continue
        if cell.cell_type == "markdown" and degrade:
            cell.source = degrade_markdown(cell.source, lambda fid: fid in figures_present)
            continue
        if cell.cell_type != "code":
            continue
        code_ordinal += 1
        ordinals[cell.id] = code_ordinal
        decorated: list[Any] = []
        for output in cell.get("outputs", []):
            decorated.append(output)
            data = output.get("data", {}) if output.get("output_type") in {"display_data", "execute_result"} else {}
            if not any(mime in data for mime in IMAGE_MIME_TYPES):
                continue
            tag = (output.get("metadata") or {}).get(PROVENANCE_METADATA_KEY) or {}
            figure_id = tag.get("id") or by_cell.get((page.stem, code_ordinal))
            links = _provenance_links(sidecars.get(figure_id) if figure_id else None, page, code_ordinal, figure_id)
            alt = figure_alt(sidecars.get(figure_id) if figure_id else None, page, code_ordinal, figure_id)
            for mime in IMAGE_MIME_TYPES:  # the template writes it (nbconvert would otherwise warn per image)
                if mime in data:
                    output.setdefault("metadata", {}).setdefault(mime, {})["alt"] = alt
            decorated.append(nbformat.v4.new_output("display_data", data={"text/html": links}))
        for table_id in tables_by_cell.get((page.stem, code_ordinal), []):
            decorated.append(nbformat.v4.new_output("display_data", data={
                "text/html": _table_links(sidecars[table_id], page, code_ordinal)}))
        cell.outputs = decorated
    return nb, ordinals


SAVED_LINE = re.compile(r"<(figure|table) [a-z0-9-]+ saved: .*; provenance [a-z0-9-]+\.json>")
PARAMETERS_TABLE_KEY = "fod_parameters_table"
PARAMETERS_TITLE = "Parameters of this page"
PARAMETER_TAGS = ("parameters", "injected-parameters")


def _is_saved_line(output: Any) -> bool:
    """The one-line form of a provenance sidecar (``analysis.core.provenance.Sidecar``) and nothing else."""
    data = output.get("data", {}) if output.get("output_type") == "execute_result" else {}
    text = "".join(data.get("text/plain", ""))
    return set(data) == {"text/plain"} and SAVED_LINE.fullmatch(text.strip()) is not None


def _drop_frozen_progress(nb: nbformat.NotebookNode) -> None:
    """No progress on a page: a widget's text form is its first state (0 %), so drop it; stderr (progress bars,
    warnings) went to the build's terminal live, so drop it; a stdout line rewritten with carriage returns keeps
    its last state."""
    for cell in nb.cells:
        kept = []
        for output in cell.get("outputs", []):
            if "application/vnd.jupyter.widget-view+json" in output.get("data", {}):
                continue
            if output.get("output_type") == "stream" and output.get("name") == "stderr":
                continue  # progress bars and warnings reached the build's terminal while the page ran
            if _is_saved_line(output):
                continue  # a cell ending in save_figure/save_table: the artifact and its provenance links are shown
            if output.get("output_type") == "stream" and "\r" in output.get("text", ""):
                output["text"] = "\n".join(line.rsplit("\r", 1)[-1] for line in output["text"].split("\n"))
            kept.append(output)
        if cell.cell_type == "code":
            cell.outputs = kept


def _shown_value(value: Any) -> str:
    """A parameter value for a reader: absolute paths relative to the project (no build machine paths)."""
    import os

    from runners.config import PROJECT_ROOT
    if isinstance(value, str) and os.path.isabs(value):
        return os.path.relpath(value, PROJECT_ROOT)
    if isinstance(value, str):
        return value or '""'
    if not isinstance(value, (dict, list, tuple)):
        return repr(value)
    import json
    try:
        return json.dumps(value)  # {"width": 192}: a container in JSON, no Python dict repr on a page
    except TypeError:
        return str(value)


def _assignments(source: str) -> dict[str, Any]:
    import ast
    values: dict[str, Any] = {}
    try:
        tree = ast.parse(source)
    except SyntaxError:
        return values
    for node in tree.body:
        target = node.targets[0] if isinstance(node, ast.Assign) else getattr(node, "target", None)
        if isinstance(target, ast.Name) and getattr(node, "value", None) is not None:
            try:
                values[target.id] = ast.literal_eval(node.value)
            except ValueError:
                values[target.id] = ast.unparse(node.value)
    return values


def _parameters_as_table(nb: nbformat.NotebookNode) -> None:
    """The parameters cell and papermill's injected cell shown as one small table instead of code."""
    defaults: dict[str, Any] = {}
    given: dict[str, Any] = {}
    first = None
    for cell in nb.cells:
        tags = cell.get("metadata", {}).get("tags", [])
        if cell.cell_type != "code" or not any(t in tags for t in PARAMETER_TAGS):
            continue
        (given if "injected-parameters" in tags else defaults).update(_assignments(cell.source))
        cell.cell_type, cell.source = "markdown", ""
        cell.pop("outputs", None)
        cell.pop("execution_count", None)
        cell.metadata[PARAMETERS_TABLE_KEY] = True
        first = first or cell
    if first is None:
        return
    rows = ["| Parameter | Value | Set by |", "|---|---|---|"]
    for name in list(defaults) + [n for n in given if n not in defaults]:
        value = given.get(name, defaults.get(name))
        rows.append(f"| `{name}` | `{_shown_value(value)}` | {'this page' if name in given else 'default'} |")
    first.source = f"**{PARAMETERS_TITLE}**\n\n" + "\n".join(rows)


def _copy_asset(source: Path, site_root: Path) -> str:
    digest = hashlib.sha256(source.read_bytes()).hexdigest()[:12]
    relative = f"{SITE_ASSETS}/{digest}-{source.name}"
    target = site_root / relative
    target.parent.mkdir(parents=True, exist_ok=True)
    if not target.exists():
        shutil.copyfile(source, target)
    return relative


def finish_html(text: str, page: SitePage, ordinals: dict[str, int], site_root: Path) -> tuple[str, list[str]]:
    """Add ``#cell-<n>`` anchors and make every local ``<img src>`` point to a file inside the site."""
    soup = BeautifulSoup(text, "html.parser")
    for cell_id, ordinal in ordinals.items():
        node = soup.find(id=f"cell-id={cell_id}")
        if node is not None:
            anchor = soup.new_tag("a", id=f"cell-{ordinal}")
            anchor["class"] = "fod-cell-anchor"
            node.insert_before(anchor)
    for wrapper in soup.select("div.jp-CodeCell div.jp-Cell-inputWrapper"):  # code (only code) folded, one click away
        _fold(soup, wrapper, "Code", "fod-code")
    for marker in soup.select("div.jp-MarkdownCell strong"):  # the parameters table: details, folded
        if marker.get_text() == PARAMETERS_TITLE:
            _fold(soup, marker.find_parent("div", class_="jp-Cell-inputWrapper"), PARAMETERS_TITLE, "fod-parameters")
    for prompt in soup.select(".jp-InputPrompt, .jp-OutputPrompt"):  # no In [n]: / Out[n]: on a report page
        prompt.decompose()
    frame_tables(soup)
    link_pages_and_headings(soup)
    for line in soup.select("div.fod-provenance[data-alt]"):  # every figure's alt text is its caption
        image = line.find_previous("img")
        if image is not None:
            image["alt"] = line["data-alt"]
    problems: list[str] = []
    for image in soup.find_all("img"):
        src = image.get("src", "")
        if not src or src.startswith(("data:", "http://", "https://")):
            continue
        if (site_root / src).is_file():
            continue
        candidate = (page.source_dir / src).resolve() if page.source_dir else None
        if candidate is not None and candidate.is_file():
            image["src"] = _copy_asset(candidate, site_root)
        else:
            problems.append(f"{page.stem}: image {src!r} not found")
    return str(soup), problems


def link_pages_and_headings(soup: BeautifulSoup) -> None:
    """A markdown link to a notebook (``x.ipynb``) points to its page; a heading also answers to its lower-case
    slug (``#every-claim`` for nbconvert's ``Every-claim``), the form Quarto and GitHub give headings."""
    for link in soup.find_all("a", href=True):
        href = link["href"]
        path, _, fragment = href.partition("#")
        if path.endswith(".ipynb") and "/" not in path and ":" not in path:
            link["href"] = page_href(path) + (f"#{fragment}" if fragment else "")
    taken = {node["id"] for node in soup.find_all(id=True)}
    for heading in soup.find_all(["h1", "h2", "h3", "h4", "h5", "h6"], id=True):
        slug = heading["id"].lower()
        if slug not in taken:
            alias = soup.new_tag("a", id=slug)
            alias["class"] = "fod-heading-alias"
            heading.insert(0, alias)
            taken.add(slug)


def frame_tables(soup: BeautifulSoup) -> None:
    """Every table in its own scroll frame: a wide table scrolls inside it, its first column fixed (SITE_CSS)."""
    for table in soup.find_all("table"):
        if table.find_parent(class_=SCROLL_FRAME) is None:
            frame = soup.new_tag("div")
            frame["class"] = SCROLL_FRAME
            table.wrap(frame)


def _fold(soup: BeautifulSoup, node: Any, label: str, css_class: str) -> None:
    if node is None:
        return
    details = soup.new_tag("details")
    details["class"] = css_class
    summary = soup.new_tag("summary")
    summary.string = label
    node.wrap(details)
    details.insert(0, summary)


def _shell(title: str, body_html: str, navbar: str, footer: str) -> str:
    return (f'<!DOCTYPE html>\n<html lang="en"><head><meta charset="utf-8"><meta name="viewport" '
            f'content="width=device-width, initial-scale=1.0"><title>{html.escape(title)}</title>'
            f'<style>{SITE_CSS}</style></head><body>{navbar}<main class="fod-page">{body_html}</main>{footer}</body></html>\n')


def markdown_page(title: str, markdown: str, navbar: str, footer: str, figures_present: set[str]) -> str:
    """A standalone HTML page from (Quarto-flavoured) markdown."""
    body = BeautifulSoup(markdown2html_mistune(degrade_markdown(markdown, lambda fid: fid in figures_present)),
                         "html.parser")
    frame_tables(body)
    return _shell(title, str(body), navbar, footer)


def copy_figures(figures_dir: Path | None, site_root: Path) -> set[str]:
    """Copy figures/tables and their sidecars into the site; return the ids whose PNG exists."""
    present: set[str] = set()
    if figures_dir is None or not figures_dir.is_dir():
        return present
    target = site_root / SITE_FIGURES
    target.mkdir(parents=True, exist_ok=True)
    for path in sorted(figures_dir.iterdir()):
        if path.is_file() and path.suffix in FIGURE_SUFFIXES:
            shutil.copyfile(path, target / path.name)
            if path.suffix == ".png":
                present.add(path.stem)
    return present


def render_offline(site_dir: Path, pages: list[SitePage], *, landing_title: str, landing_markdown: str,
                   site_title: str, navbar: tuple[NavLink, ...], figures_dir: Path | None,
                   renderer_label: str) -> list[str]:
    """Render the site into ``site_dir`` (built beside it, then swapped in); return problems found."""
    site_dir = Path(site_dir)
    staging = site_dir.with_name(f".{site_dir.name}.rendering")
    shutil.rmtree(staging, ignore_errors=True)
    staging.mkdir(parents=True)
    created = datetime.now(timezone.utc).isoformat(timespec="seconds")
    rendered = {"index.html"} | {page.href for page in pages}
    nav = navbar_html(site_title, navbar, rendered)
    footer = footer_html(renderer_label, created)
    figures_present = copy_figures(figures_dir, staging)
    sidecars = load_sidecars(figures_dir) if figures_dir is not None and figures_dir.is_dir() else {}
    exporter = HTMLExporter(template_name="lab", extra_template_paths=[str(TEMPLATES_DIR)])
    exporter.template_file = "fod_page.html.j2"
    problems: list[str] = []
    for page in pages:
        if page.executed_notebook is None:
            text = markdown_page(page.title, page.markdown or f"# {page.title}\n", nav, footer, figures_present)
            (staging / page.href).write_text(text, encoding="utf-8")
            continue
        try:
            nb = nbformat.read(page.executed_notebook, as_version=4)
        except Exception as error:  # noqa: BLE001 - a corrupt executed copy must not stop the other pages
            problems.append(f"{page.stem}: executed notebook {page.executed_notebook} unreadable ({error})")
            text = markdown_page(page.title, f"# {page.title}\n\nThe executed notebook could not be read: "
                                 f"`{error}`.\n", nav, footer, figures_present)
            (staging / page.href).write_text(text, encoding="utf-8")
            continue
        executed_copy = staging / SITE_EXECUTED / f"{page.stem}.ipynb"
        executed_copy.parent.mkdir(parents=True, exist_ok=True)
        shutil.copyfile(page.executed_notebook, executed_copy)
        decorated, ordinals = decorate_notebook(nb, page, sidecars, figures_present)
        decorated.metadata["title"] = page.title
        body, _ = exporter.from_notebook_node(decorated, resources={
            "fod_site_css": SITE_CSS, "fod_navbar_html": nav, "fod_footer_html": footer})
        text, page_problems = finish_html(body, page, ordinals, staging)
        problems += page_problems
        (staging / page.href).write_text(text, encoding="utf-8")
    (staging / "index.html").write_text(markdown_page(landing_title, landing_markdown, nav, footer, figures_present),
                                        encoding="utf-8")
    previous = site_dir.with_name(f".{site_dir.name}.previous")
    shutil.rmtree(previous, ignore_errors=True)
    if site_dir.exists():
        site_dir.rename(previous)
    staging.rename(site_dir)
    shutil.rmtree(previous, ignore_errors=True)
    return problems
