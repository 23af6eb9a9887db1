"""Rewrite Quarto-only markdown (shortcodes, callouts, fenced divs, cross-refs) into plain markdown/HTML for the offline renderer."""
from __future__ import annotations

import html
import re
from pathlib import Path
from typing import Callable

EMBED_PATTERN = re.compile(r"\{\{<\s*embed\s+([^\s>]+?)(?:#([A-Za-z0-9_-]+))?(?:\s+[^>]*)?\s*>\}\}")
SHORTCODE_PATTERN = re.compile(r"\{\{<.*?>\}\}", re.DOTALL)
DIV_OPEN_PATTERN = re.compile(r"^\s*:{3,}\s*\{(?P<attrs>[^}]*)\}\s*$|^\s*:{3,}\s*(?P<bare>[A-Za-z][\w-]*)\s*$")
DIV_CLOSE_PATTERN = re.compile(r"^\s*:{3,}\s*$")
CALLOUT_CLASS_PATTERN = re.compile(r"\.callout-(note|tip|warning|important|caution)")
TITLE_PATTERN = re.compile(r"title\s*=\s*\"([^\"]*)\"|title\s*=\s*'([^']*)'")
XREF_PATTERN = re.compile(r"(?<![\w@/])@((?:fig|tbl|sec|eq)-[A-Za-z0-9_-]*[A-Za-z0-9])")
XREF_NAMES = {"fig": "Figure", "tbl": "Table", "sec": "Section", "eq": "Equation"}


def _page_href(notebook: str) -> str:
    return Path(notebook).with_suffix(".html").name


def embed_html(notebook: str, figure_id: str | None, figure_exists: Callable[[str], bool]) -> str:
    """HTML standing in for ``{{< embed notebook#id >}}``: the saved figure with links to its page and sidecar."""
    page = html.escape(_page_href(notebook))
    if not figure_id:
        return f'<p class="fod-embed">See <a href="{page}">{html.escape(Path(notebook).stem)}</a>.</p>'
    safe_id = html.escape(figure_id)
    if not figure_exists(figure_id):
        return (f'<p class="fod-embed fod-missing">Figure {safe_id} was not produced in this build; '
                f'see <a href="{page}">{html.escape(Path(notebook).stem)}</a>.</p>')
    return (f'<figure class="fod-embed" id="embed-{safe_id}"><img src="figures/{safe_id}.png" alt="{safe_id}">'
            f'<figcaption>{safe_id}: made in <a href="{page}#{safe_id}">{html.escape(Path(notebook).name)}</a> · '
            f'<a href="figures/{safe_id}.json">provenance (JSON)</a></figcaption></figure>')


def _rewrite_divs(text: str) -> str:
    lines_out: list[str] = []
    stack: list[bool] = []  # True for a callout opened as <div>, False for a dropped plain fence
    for line in text.split("\n"):
        opening = DIV_OPEN_PATTERN.match(line)
        if opening:
            attrs = opening.group("attrs") or f".{opening.group('bare')}"
            callout = CALLOUT_CLASS_PATTERN.search(attrs)
            if callout:
                kind = callout.group(1)
                title_match = TITLE_PATTERN.search(attrs)
                title = next((g for g in title_match.groups() if g), "") if title_match else ""
                heading = kind.capitalize() + (f": {title}" if title else "")
                lines_out += [f'<div class="callout callout-{kind}">', "",
                              f"<p class=\"callout-title\"><strong>{html.escape(heading)}</strong></p>", ""]
                stack.append(True)
            else:
                stack.append(False)
            continue
        if DIV_CLOSE_PATTERN.match(line) and stack:
            if stack.pop():
                lines_out += ["", "</div>", ""]
            continue
        lines_out.append(line)
    while stack:  # unclosed fences: close callouts so the page HTML stays balanced
        if stack.pop():
            lines_out += ["", "</div>", ""]
    return "\n".join(lines_out)


def _rewrite_xref(match: re.Match[str]) -> str:
    label = match.group(1)
    kind = label.split("-", 1)[0]
    return f"[{XREF_NAMES[kind]} {label.split('-', 1)[1]}](#{label})"


def degrade_markdown(text: str, figure_exists: Callable[[str], bool] = lambda _id: False) -> str:
    """Markdown with Quarto-only syntax rewritten so plain markdown renderers show something sensible."""
    text = EMBED_PATTERN.sub(lambda m: embed_html(m.group(1), m.group(2), figure_exists), text)
    text = SHORTCODE_PATTERN.sub("", text)
    text = _rewrite_divs(text)
    return XREF_PATTERN.sub(_rewrite_xref, text)


def strip_front_matter(text: str) -> tuple[dict[str, str], str]:
    """Split a .qmd/.md text into (simple front-matter fields, body)."""
    if not text.startswith("---"):
        return {}, text
    end = text.find("\n---", 3)
    if end < 0:
        return {}, text
    import yaml
    try:
        fields = yaml.safe_load(text[3:end]) or {}
    except yaml.YAMLError:
        fields = {}
    body = text[end + 4:].lstrip("\n")
    return ({str(k): str(v) for k, v in fields.items()} if isinstance(fields, dict) else {}), body
