"""Landing page source (index.qmd): the intro text plus generated lists of pages, build status and figures."""
from __future__ import annotations

from typing import Any, Iterable, Mapping

from analysis.core.provenance import page_stem
from analysis.site.plan import Grid, PageStatus
from analysis.site.quarto_compat import strip_front_matter

PLACEHOLDER_TEXT = {
    PageStatus.SKIPPED: "This page was not built: {reason}.",
    PageStatus.NOT_PRESENT: "This page's notebook `{notebook}` does not exist yet in this checkout.",
    PageStatus.NOT_SELECTED: "This page was not selected for this build (`--only`, or a page of another grid: `--grid full`) and has no earlier executed copy.",
}


GRID_NOTE = {Grid.DEFAULT: "the live pages on reduced grids that still draw every figure; "
                        "`python -m analysis.report_build --grid full` runs the heavier grids of notebooks/report_plan.yml",
             Grid.FULL: "every page with its full: parameters from notebooks/report_plan.yml"}


def _cell(text: Any) -> str:
    return str(text if text is not None else "").replace("|", "\\|").replace("\n", " ")


def placeholder_markdown(title: str, record: Mapping[str, Any]) -> str:
    """Body of the page standing in for a notebook that was not executed, saying why."""
    status = PageStatus(record["status"])
    template = PLACEHOLDER_TEXT.get(status, "This page has no executed notebook ({reason}).")
    return f"# {title}\n\n" + template.format(reason=record.get("reason") or status.value,
                                              notebook=record.get("notebook", "")) + "\n"


def page_table(records: Iterable[Mapping[str, Any]]) -> str:
    """Markdown table: one row per plan entry with section, link, status and notes."""
    rows = ["| Section | Page | Status | Notes |", "|---|---|---|---|"]
    for record in records:
        link = f"[{_cell(record['title'])}]({record['stem']}.html)"
        notes = record.get("reason") or ""
        if record.get("duration_s") is not None:
            notes = f"{notes} ({record['duration_s']:.1f} s)".strip()
        rows.append(f"| {_cell(record.get('section'))} | {link} | {_cell(record['status'])} | {_cell(notes)} |")
    return "\n".join(rows)


def figure_table(sidecars: Mapping[str, Mapping[str, Any]], rendered_stems: set[str]) -> str:
    """Markdown table of every saved figure/table with links to the cell that made it and its sidecar."""
    if not sidecars:
        return "No figure or table was saved with a provenance sidecar in this build."
    rows = ["| Id | Kind | Caption | Made by | Files |", "|---|---|---|---|---|"]
    for artifact_id, sidecar in sorted(sidecars.items()):
        stem = page_stem(sidecar)
        cell = sidecar.get("execution_count", sidecar.get("cell"))
        made_by = (f"[{stem}, cell {cell}]({stem}.html#cell-{cell})" if stem in rendered_stems
                   else f"{stem}, cell {cell} (page not rendered)")
        files = " · ".join(f"[{fmt}](figures/{artifact_id}.{fmt})" for fmt in sidecar.get("outputs", {}))
        files = f"{files} · [provenance](figures/{artifact_id}.json)"
        rows.append(f"| {artifact_id} | {_cell(sidecar.get('kind'))} | {_cell(sidecar.get('caption'))} | "
                    f"{made_by} | {files} |")
    return "\n".join(rows)


NO_FINDINGS = ("The claims ledger has not been built in this site yet (page `paper_ledger`, which needs the "
               "authors' archive), so no finding is summarised here.")


def trackers_markdown(sidecars: Mapping[str, Mapping[str, Any]]) -> str:
    """Which trackers ran on which live page, read from the figures' sidecars (what actually ran, not a plan)."""
    pages: dict[str, set[str]] = {}
    for sidecar in sidecars.values():
        trackers = (sidecar.get("parameters") or {}).get("trackers")
        if isinstance(trackers, (list, tuple)) and trackers:
            pages.setdefault(page_stem(sidecar), set()).update(str(t) for t in trackers)
    if not pages:
        return "- Trackers: no live page in this build\n"
    lines = "".join(f"  - `{page}`: {', '.join(sorted(names))}\n" for page, names in sorted(pages.items()))
    return f"- Trackers run on the live pages:\n{lines}"


def landing_markdown(intro_qmd: str, records: list[Mapping[str, Any]], sidecars: Mapping[str, Mapping[str, Any]],
                     build: Mapping[str, Any], findings: str | None = None) -> tuple[str, str, str]:
    """(title, markdown body without front matter, full .qmd text) of the landing page.

    ``findings``: the summary of which of the paper's conclusions hold (``analysis.archive.ledger.findings_markdown``),
    shown first; the build dashboard follows it.
    """
    fields, intro = strip_front_matter(intro_qmd)
    title = fields.get("title", "Report")
    counts: dict[str, int] = {}
    for record in records:
        counts[record["status"]] = counts.get(record["status"], 0) + 1
    summary = ", ".join(f"{n} {status}" for status, n in sorted(counts.items())) or "no pages"
    version = build.get("code_version") or {}
    code = version.get("commit") or f"package {version.get('version')}"
    if version.get("dirty"):
        code += " (with uncommitted changes)"
    rendered = {r["stem"] for r in records if r.get("executed")}
    problems = build.get("input_problems") or {}
    inputs = "".join(f"  - {name}: {f'`{where}`' if where else '**not available** (pages that need it are skipped)'}"
                     f"{': ' + _cell(problems[name]) if not where and problems.get(name) else ''}\n"
                     for name, where in sorted((build.get("inputs") or {}).items()))
    body = (f"{intro.rstrip()}\n\n## Findings\n\n{findings or NO_FINDINGS}\n\n## Build\n\n"
            f"- Renderer: **{build['renderer_label']}**\n- Built: {build['finished']}\n- Code version: {code}\n"
            f"- Pages: {summary}\n- Command: `{build['command']}`\n"
            f"- Grid: **{build.get('grid', Grid.DEFAULT.value)}** ({GRID_NOTE[Grid(build.get('grid', Grid.DEFAULT.value))]})\n"
            f"- Inputs found for this build:\n{inputs}{trackers_markdown(sidecars)}\n"
            f"## Pages\n\n{page_table(records)}\n\n## Figures and tables\n\n{figure_table(sidecars, rendered)}\n")
    qmd = f"---\ntitle: \"{title}\"\n---\n\n{body}"
    return title, f"# {title}\n\n{body}", qmd
