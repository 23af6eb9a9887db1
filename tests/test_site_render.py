"""Report build on a generated demo project: execution records, offline pages, provenance links, Quarto staging."""
from __future__ import annotations

import json
import os
from dataclasses import replace
from pathlib import Path

import nbformat
import pytest
import yaml
from bs4 import BeautifulSoup

from analysis import report_build
from analysis.site import quarto as quarto_site
from analysis.site.demo import DEMO_FIGURE_ID, write_demo_project
from analysis.site.plan import PageStatus, load_navbar, load_plan, nav_hrefs
from analysis.site.quarto_compat import degrade_markdown
from runners.config import PROJECT_ROOT


def _options(demo, **changes) -> report_build.BuildOptions:
    options = report_build.BuildOptions(
        plan=demo.plan, quarto_config=demo.quarto_config, index=demo.index, executed_dir=demo.executed_dir,
        figures_dir=demo.figures_dir, site_dir=demo.site_dir, stage_dir=demo.root / "_build" / "site",
        renderer=quarto_site.Renderer.OFFLINE, archive=str(demo.root / "no-archive-here"))
    return replace(options, **changes)


@pytest.fixture(scope="module")
def built(tmp_path_factory):
    # Pin the source fingerprint so edits to the project's code during the test cannot change cache keys.
    with pytest.MonkeyPatch.context() as patch:
        patch.setattr(report_build, "_source_fingerprint", lambda: "fixed-for-test")
        demo = write_demo_project(tmp_path_factory.mktemp("demo"))
        record = report_build.build(_options(demo))
        yield demo, record


def _soup(path: Path) -> BeautifulSoup:
    return BeautifulSoup(path.read_text(encoding="utf-8"), "html.parser")


def _statuses(record) -> dict[str, str]:
    return {page["stem"]: page["status"] for page in record["pages"]}


def test_every_plan_entry_is_accounted_for(built):
    demo, record = built
    assert _statuses(record) == {"alpha": "ok", "beta": "failed", "gamma": "not present", "delta": "skipped"}
    pages = {page["stem"]: page for page in record["pages"]}
    assert "demo failure" in pages["beta"]["reason"]
    assert "archive not available" in pages["delta"]["reason"]
    assert pages["alpha"]["parameters"] == {"n_points": 7, "label": "demo", "figures_dir": "../figures"}
    assert record["renderer"] == "offline" and record["render_problems"] == []
    assert json.loads((demo.site_dir / "build.json").read_text())["pages"] == record["pages"]
    assert (demo.executed_dir / "alpha.ipynb").is_file() and (demo.executed_dir / "beta.ipynb").is_file()


def test_landing_page_links_every_page_with_status_and_renderer(built):
    demo, record = built
    index = _soup(demo.site_dir / "index.html")
    rows = {tr.find("a").get("href"): tr.get_text(" ", strip=True) for tr in index.select("table tr") if tr.find("a")}
    for stem, status in _statuses(record).items():
        assert f"{stem}.html" in rows and status in rows[f"{stem}.html"]
        assert (demo.site_dir / f"{stem}.html").is_file()
    assert "offline renderer" in index.get_text() and "offline renderer" in index.find("footer").get_text()
    assert index.find("a", href=f"figures/{DEMO_FIGURE_ID}.json") is not None


def test_figures_link_to_their_cell_and_sidecar(built):
    demo, _ = built
    page = _soup(demo.site_dir / "alpha.html")
    sidecar = json.loads((demo.site_dir / "figures" / f"{DEMO_FIGURE_ID}.json").read_text())
    block = page.find(id=DEMO_FIGURE_ID)
    assert block is not None and "A demo line" in block.get_text()
    hrefs = [a["href"] for a in block.find_all("a")]
    assert f"alpha.html#cell-{sidecar['execution_count']}" in hrefs and f"figures/{DEMO_FIGURE_ID}.json" in hrefs
    assert "executed/alpha.ipynb" in hrefs and (demo.site_dir / "executed" / "alpha.ipynb").is_file()
    anchor = page.find("a", id=f"cell-{sidecar['execution_count']}")
    assert anchor is not None and "save_figure" in anchor.find_next_sibling("div").get_text()
    untagged = [d for d in page.select(".fod-provenance") if d.get("id") != DEMO_FIGURE_ID]
    assert len(untagged) == 1 and "alpha.html#cell-5" in [a["href"] for a in untagged[0].find_all("a")]
    assert len(page.select(".jp-OutputArea-output img")) == 2


def test_every_referenced_image_exists_and_nothing_is_fetched_online(built):
    demo, _ = built
    for html_file in demo.site_dir.glob("*.html"):
        page = _soup(html_file)
        for image in page.find_all("img"):
            src = image["src"]
            assert src.startswith("data:") or (demo.site_dir / src).is_file(), f"{html_file.name}: {src}"
        assert not [s for s in page.find_all("script") if s.get("src")], f"{html_file.name} loads remote scripts"
        assert page.find("nav", class_="fod-navbar") is not None


def test_quarto_only_markdown_degrades_offline(built):
    demo, _ = built
    page = _soup(demo.site_dir / "alpha.html")
    text = str(page)
    assert "{{<" not in text and ":::" not in text
    callout = page.select_one(".callout.callout-note")
    assert callout is not None and "About" in callout.get_text() and "This is a callout." in callout.get_text()
    assert page.find("a", href=f"#{DEMO_FIGURE_ID}") is not None, "cross-reference becomes a link"
    embed = page.select_one("figure.fod-embed img")
    assert embed is not None and embed["src"] == f"figures/{DEMO_FIGURE_ID}.png"


def test_failed_and_missing_pages_say_why(built):
    demo, _ = built
    assert "demo failure" in (demo.site_dir / "beta.html").read_text()
    assert "does not exist yet" in _soup(demo.site_dir / "gamma.html").get_text()
    assert "archive not available" in _soup(demo.site_dir / "delta.html").get_text()


def test_rebuild_reuses_up_to_date_pages_and_exits_nonzero_on_failure(built, capsys):
    demo, _ = built
    options = _options(demo, only=("alpha",))
    record = report_build.build(options)
    statuses = _statuses(record)
    assert statuses["alpha"] == PageStatus.CACHED.value
    assert statuses["beta"] == PageStatus.NOT_SELECTED.value
    assert "earlier executed copy" in next(p["reason"] for p in record["pages"] if p["stem"] == "beta")
    argv = ["--plan", str(demo.plan), "--quarto-config", str(demo.quarto_config), "--index", str(demo.index),
            "--executed-dir", str(demo.executed_dir), "--figures-dir", str(demo.figures_dir),
            "--site-dir", str(demo.site_dir), "--renderer", "offline", "--archive", str(demo.root / "none"),
            "--only", "beta"]
    assert report_build.main(argv) == 1
    out = capsys.readouterr().out
    assert "Build FAILED" in out and "offline renderer" in out
    with pytest.raises(SystemExit, match="not in the report plan"):
        report_build.build(_options(demo, only=("nonexistent",)))


def test_quarto_staging_disables_execution(built, monkeypatch):
    demo, record = built
    pages = report_build.site_pages(load_plan(demo.plan), record["pages"])
    stage = quarto_site.stage_quarto_project(demo.root / "stage", demo.quarto_config, pages, "---\ntitle: T\n---\n",
                                             demo.figures_dir)
    config = yaml.safe_load((stage / "_quarto.yml").read_text())
    assert config["execute"]["enabled"] is False
    assert config["project"]["output-dir"] == "_site"
    assert set(config["project"]["render"]) == {"index.qmd", "alpha.ipynb", "beta.ipynb", "gamma.qmd", "delta.qmd"}
    staged = nbformat.read(stage / "alpha.ipynb", as_version=4)
    html_outputs = [o["data"]["text/html"] for c in staged.cells if c.cell_type == "code"
                    for o in c.outputs if "text/html" in o.get("data", {})]
    assert any('id="cell-4"' in h for h in html_outputs) and any(DEMO_FIGURE_ID in h for h in html_outputs)
    assert (stage / "figures" / f"{DEMO_FIGURE_ID}.json").is_file()
    monkeypatch.setattr(quarto_site, "quarto_version", lambda: None)
    assert quarto_site.choose_renderer("auto") is quarto_site.Renderer.OFFLINE
    with pytest.raises(RuntimeError, match="no working `quarto`"):
        quarto_site.choose_renderer("quarto")


def test_degrade_markdown_units():
    assert degrade_markdown("See @fig-a-b, and mail x@fig-c.") == "See [Figure a-b](#fig-a-b), and mail x@fig-c."
    assert degrade_markdown("a {{< pagebreak >}} b") == "a  b"
    missing = degrade_markdown("{{< embed nb.ipynb#fig-z >}}")
    assert "not produced" in missing and 'href="nb.html"' in missing
    nested = degrade_markdown("::: {.callout-warning}\nTake care\n:::\n::: {#fig-q}\nplain\n:::")
    assert 'class="callout callout-warning"' in nested and "plain" in nested and ":::" not in nested


def test_plan_errors_name_the_file(tmp_path):
    bad = tmp_path / "plan.yml"
    bad.write_text("pages:\n  - notebook: a.ipynb\n    requires: [moon]\n")
    with pytest.raises(ValueError, match=r"plan\.yml.*moon"):
        load_plan(bad)
    bad.write_text("pages:\n  - notebook: a.ipynb\n  - notebook: a.ipynb\n")
    with pytest.raises(ValueError, match="listed twice"):
        load_plan(bad)
    bad.write_text("pages: 3\n")
    with pytest.raises(ValueError, match="'pages:' list"):
        load_plan(bad)


def test_project_plan_and_navbar_agree():
    """Every plan page has exactly one navbar entry and every navbar notebook is a plan page (either way round a
    page would be built but unreachable, or linked but never built)."""
    plan = load_plan(PROJECT_ROOT / "notebooks" / "report_plan.yml")
    _, navbar = load_navbar(PROJECT_ROOT / "_quarto.yml")
    documents = [h for h in nav_hrefs(navbar) if h.endswith(".md")]  # docs pages: rendered, not executed
    assert documents and all((PROJECT_ROOT / h).is_file() for h in documents), documents
    hrefs = [Path(h).name for h in nav_hrefs(navbar) if Path(h).name != "index.qmd" and h not in documents]
    linked_twice = sorted({h for h in hrefs if hrefs.count(h) > 1})
    assert not linked_twice, f"_quarto.yml links these pages more than once: {linked_twice}"
    pages = {page.notebook for page in plan.pages}
    assert not pages - set(hrefs), f"plan pages without a navbar entry in _quarto.yml: {sorted(pages - set(hrefs))}"
    assert not set(hrefs) - pages, f"navbar pages not in report_plan.yml: {sorted(set(hrefs) - pages)}"
    assert all(h.endswith(".ipynb") for h in hrefs), f"navbar links that are not notebooks: {hrefs}"
    assert (PROJECT_ROOT / "notebooks" / "inputs.ipynb").is_file()


def test_execution_key_tracks_notebook_and_parameters(tmp_path):
    notebook = tmp_path / "n.ipynb"
    notebook.write_text("{}")
    first = report_build.execution_key(notebook, {"a": 1})
    assert first == report_build.execution_key(notebook, {"a": 1})
    assert first != report_build.execution_key(notebook, {"a": 2})
    notebook.write_text('{"changed": true}')
    assert first != report_build.execution_key(notebook, {"a": 1})


def test_quarto_staging_keeps_quarto_markdown(built):
    demo, record = built
    pages = report_build.site_pages(load_plan(demo.plan), record["pages"])
    stage = quarto_site.stage_quarto_project(demo.root / "stage2", demo.quarto_config, pages, "---\ntitle: T\n---\n",
                                             demo.figures_dir)
    staged = nbformat.read(stage / "alpha.ipynb", as_version=4)
    assert "::: {.callout-note" in staged.cells[0].source and "{{< embed" in staged.cells[0].source


def test_auto_falls_back_to_offline_when_quarto_fails(built, monkeypatch):
    demo, _ = built
    monkeypatch.setattr(report_build, "choose_renderer", lambda requested: quarto_site.Renderer.QUARTO)
    monkeypatch.setattr(report_build, "quarto_version", lambda: "0.0-test")

    def broken_quarto(stage, site_dir):
        raise RuntimeError("quarto render failed (exit 1): simulated")

    monkeypatch.setattr(report_build, "render_quarto", broken_quarto)
    record = report_build.build(_options(demo, renderer=quarto_site.Renderer.AUTO, only=("alpha",)))
    assert record["renderer"] == "offline" and "simulated" in record["quarto_error"]
    assert "Quarto on PATH failed" in (demo.site_dir / "index.html").read_text()
    with pytest.raises(RuntimeError, match="simulated"):
        report_build.build(_options(demo, renderer=quarto_site.Renderer.QUARTO, only=("alpha",)))


def test_quarto_renderer_plumbing_with_a_stand_in_quarto(built, tmp_path, monkeypatch):
    """A stand-in `quarto` on PATH checks the command line the build uses and writes the site Quarto would."""
    demo, _ = built
    bin_dir = tmp_path / "bin"
    bin_dir.mkdir()
    fake = bin_dir / "quarto"
    fake.write_text("#!/bin/sh\n"
                    "if [ \"$1\" = \"--version\" ]; then echo 9.9.9; exit 0; fi\n"
                    "[ \"$1\" = render ] && [ \"$3\" = --no-execute ] || exit 3\n"
                    "grep -q 'enabled: false' \"$2/_quarto.yml\" || exit 4\n"
                    "mkdir -p \"$2/_site\" && echo '<html>quarto</html>' > \"$2/_site/index.html\"\n")
    fake.chmod(0o755)
    monkeypatch.setenv("PATH", f"{bin_dir}{os.pathsep}{os.environ['PATH']}")
    site = tmp_path / "quarto_site"
    record = report_build.build(_options(demo, renderer=quarto_site.Renderer.AUTO, only=("alpha",), site_dir=site,
                                         stage_dir=tmp_path / "stage"))
    assert record["renderer"] == "quarto" and record["renderer_label"] == "Quarto 9.9.9"
    assert (site / "index.html").read_text().strip() == "<html>quarto</html>"
    assert json.loads((site / "build.json").read_text())["renderer"] == "quarto"
    assert "Quarto 9.9.9" in (tmp_path / "stage" / "index.qmd").read_text()
    staged_config = yaml.safe_load((tmp_path / "stage" / "_quarto.yml").read_text())
    assert "Quarto 9.9.9" in staged_config["website"]["page-footer"]["center"]


def test_command_line_inputs_reach_every_kernel_through_the_environment(tmp_path):
    options = report_build.BuildOptions(archive=str(tmp_path / "a.tar.xz"), sequences=str(tmp_path / "seq"))
    env = report_build.input_environment(options)
    assert env == {"FOD_ARCHIVE": str(tmp_path / "a.tar.xz"), "FOD_SEQUENCES": str(tmp_path / "seq")}


def test_one_notebook_can_serve_two_pages_via_source(tmp_path):
    from analysis.core.provenance import page_stem
    from analysis.site.plan import load_plan

    (tmp_path / "study.ipynb").write_text("{}")
    plan_file = tmp_path / "plan.yml"
    plan_file.write_text("pages:\n  - notebook: study.ipynb\n  - notebook: study_kitti.ipynb\n"
                         "    source: study.ipynb\n    parameters: {sequence: kitti}\n")
    plan = load_plan(plan_file)
    first, second = plan.pages
    assert plan.notebook_path(first) == plan.notebook_path(second) == tmp_path / "study.ipynb"
    assert (first.stem, second.stem) == ("study", "study_kitti")
    assert page_stem({"notebook": "notebooks/study.ipynb",
                      "executed_notebook": "data/executed/study_kitti.ipynb"}) == "study_kitti"
    plan_file.write_text("pages:\n  - notebook: a.ipynb\n    source: ../b.ipynb\n")
    with pytest.raises(ValueError, match="source"):
        load_plan(plan_file)


def test_full_grid_overrides_only_the_pages_that_have_one(tmp_path):
    from analysis.site.plan import Grid

    plan_file = tmp_path / "plan.yml"
    plan_file.write_text("pages:\n  - notebook: a.ipynb\n    parameters: {seeds: [0, 1], n: 40}\n"
                         "    full: {seeds: [0, 1, 2]}\n  - notebook: b.ipynb\n    parameters: {n: 3}\n")
    first, second = load_plan(plan_file).pages
    assert first.parameters_for(Grid.DEFAULT) == {"seeds": [0, 1], "n": 40}
    assert first.parameters_for(Grid.FULL) == {"seeds": [0, 1, 2], "n": 40}
    assert second.parameters_for(Grid.FULL) == second.parameters_for(Grid.DEFAULT) == {"n": 3}
    plan_file.write_text("pages:\n  - notebook: a.ipynb\n    full: [1]\n")
    with pytest.raises(ValueError, match="mappings"):
        load_plan(plan_file)


def test_project_plan_parameters_of_both_grids_pass_each_notebooks_check():
    """A typo in a full: override would otherwise surface only in the hour-long --grid full build."""
    from analysis.core.notebook_params import check_values
    from analysis.site.plan import Grid

    plan = load_plan(PROJECT_ROOT / "notebooks" / "report_plan.yml")
    assert any(page.full for page in plan.pages), "the plan documents no heavier grid"
    for page in plan.pages:
        for grid in Grid:
            check_values(plan.notebook_path(page), page.parameters_for(grid))


def test_an_artifact_id_written_by_two_pages_is_named(tmp_path):
    (tmp_path / "a.ipynb").write_text("{}")
    plan_file = tmp_path / "plan.yml"
    plan_file.write_text("pages:\n  - notebook: a.ipynb\n  - notebook: b.ipynb\n    source: a.ipynb\n"
                         "  - notebook: c.ipynb\n    source: a.ipynb\n")
    executed = tmp_path / "executed"
    executed.mkdir()
    for stem, ids in (("a", ["tbl-x", "fig-a"]), ("b", ["tbl-x", "fig-b"]), ("c", ["fig-c"])):
        (executed / f"{stem}.key.json").write_text(json.dumps({"artifacts": {i: {} for i in ids}}))
    assert report_build.shared_artifacts(load_plan(plan_file), executed) == {"tbl-x": ["a", "b"]}


def test_widget_state_is_dropped_so_the_offline_site_loads_nothing_from_a_cdn(tmp_path):
    import nbformat

    from analysis.site.offline import SitePage, render_offline

    nb = nbformat.v4.new_notebook()
    nb.cells = [nbformat.v4.new_markdown_cell("# Widgets"), nbformat.v4.new_code_cell("progress()")]
    nb.cells[1].outputs = [nbformat.v4.new_output("display_data", data={
        "text/plain": "runs: 100%|##########| 3/3",
        "application/vnd.jupyter.widget-view+json": {"model_id": "abc", "version_major": 2, "version_minor": 0}})]
    nb.metadata["widgets"] = {"application/vnd.jupyter.widget-state+json": {"state": {}, "version_major": 2,
                                                                             "version_minor": 0}}
    executed = tmp_path / "widgets.ipynb"
    nbformat.write(nb, executed)
    site = tmp_path / "site"
    render_offline(site, [SitePage("widgets", "Widgets", executed_notebook=executed, source_dir=tmp_path)],
                   landing_title="Home", landing_markdown="# Home\n\n[Widgets](widgets.html)\n", site_title="T",
                   navbar=(), figures_dir=None, renderer_label="offline renderer")
    page = (site / "widgets.html").read_text()
    assert "runs: 100%" in page
    assert "unpkg.com" not in page and "widget-state" not in page


def test_cache_rejects_a_page_whose_figures_changed_behind_its_back(built):
    demo, _ = built
    png = demo.figures_dir / f"{DEMO_FIGURE_ID}.png"
    original = png.read_bytes()
    png.write_bytes(original + b"overwritten by a direct papermill run")
    key = json.loads((demo.executed_dir / f"alpha{report_build.KEY_SUFFIX}").read_text())
    assert DEMO_FIGURE_ID in key["artifacts"]
    assert "changed since this page ran" in report_build.artifact_problem(key["artifacts"], demo.figures_dir)
    record = report_build.build(_options(demo, only=("alpha",)))
    assert _statuses(record)["alpha"] == PageStatus.OK.value  # re-executed, not kept
    assert report_build.artifact_problem(json.loads((demo.executed_dir / f"alpha{report_build.KEY_SUFFIX}")
                                                    .read_text())["artifacts"], demo.figures_dir) is None
    sidecar = json.loads((demo.figures_dir / f"{DEMO_FIGURE_ID}.json").read_text())
    sidecar["parameters"]["n_points"] = 99
    (demo.figures_dir / f"{DEMO_FIGURE_ID}.json").write_text(json.dumps(sidecar))
    assert "parameters changed" in report_build.artifact_problem(
        json.loads((demo.executed_dir / f"alpha{report_build.KEY_SUFFIX}").read_text())["artifacts"], demo.figures_dir)
    report_build.build(_options(demo, only=("alpha",)))  # leave the demo as the other tests expect it


def test_plan_parameters_are_checked_before_a_kernel_starts(built, tmp_path):
    demo, _ = built
    plan = tmp_path / "plan.yml"
    plan.write_text(demo.plan.read_text().replace("  - notebook: beta.ipynb\n",
                                                   "  - notebook: beta.ipynb\n    parameters: {valu: 2}\n"))
    (tmp_path / "beta.ipynb").write_text((demo.notebooks_dir / "beta.ipynb").read_text())
    options = _options(demo, plan=plan, only=("beta",), site_dir=tmp_path / "site", executed_dir=tmp_path / "executed")
    record = report_build.build(options)
    beta = next(p for p in record["pages"] if p["stem"] == "beta")
    assert beta["status"] == PageStatus.FAILED.value and "unknown parameter(s) ['valu']" in beta["reason"]


def test_every_image_alt_text_is_its_caption(built):
    demo, _ = built
    page = _soup(demo.site_dir / "alpha.html")
    alts = [img.get("alt", "") for img in page.select(".jp-OutputArea-output img")]
    assert "A demo line" in alts and not any("No description" in a for a in alts)
    assert any("no caption was saved" in a for a in alts)


def test_code_is_folded_and_parameters_are_a_small_table(built):
    demo, _ = built
    page = _soup(demo.site_dir / "alpha.html")
    folded = page.select("details.fod-code")
    assert folded and all(d.find("summary").get_text() == "Code" for d in folded)
    assert not page.select("div.jp-CodeCell div.jp-Cell-inputWrapper:not(details div)")  # no unfolded code
    assert page.find("h1").find_parent("details") is None, "titles, headings and prose stay visible"
    assert page.find("h1").find("a", class_="anchor-link") is not None, "headings are linkable"
    assert not page.select(".jp-InputPrompt, .jp-OutputPrompt") and "Out[" not in page.get_text()
    parameters = page.select_one("details.fod-parameters")
    assert parameters is not None and parameters.find("table") is not None, "the parameters table is folded"
    table = next(t for t in page.find_all("table") if "Parameter" in t.get_text())
    rows = {tr.find_all("td")[0].get_text(): tr.get_text(" ", strip=True) for tr in table.find_all("tr")[1:]}
    assert "7" in rows["n_points"] and "this page" in rows["n_points"]
    assert "n_points = 3" not in page.get_text()  # the parameters cell is not shown as code


def test_parameter_paths_and_progress_bars_for_a_reader():
    from analysis.site import offline
    v4 = nbformat.v4
    nb = v4.new_notebook(cells=[
        v4.new_code_cell('archive = ""', metadata={"tags": ["parameters"]}),
        v4.new_code_cell(f'archive = "{PROJECT_ROOT.parent / "shared" / "archive.tar.xz"}"',
                         metadata={"tags": ["injected-parameters"]}),
        v4.new_code_cell("work()", outputs=[
            v4.new_output("display_data", data={"text/plain": "corrupting:   0%|          | 0/135",
                                                "application/vnd.jupyter.widget-view+json": {"model_id": "x"}}),
            v4.new_output("stream", name="stderr", text="evaluating: 10%\revaluating: 50%\revaluating: 100%\n"),
            v4.new_output("stream", name="stdout", text="step 1\rstep 2\ndone\n")])])
    offline._drop_frozen_progress(nb)
    offline._parameters_as_table(nb)
    assert "`../shared/archive.tar.xz`" in nb.cells[0].source and "this page" in nb.cells[0].source
    assert str(PROJECT_ROOT) not in nb.cells[0].source and nb.cells[1].source == ""
    outputs = nb.cells[2].outputs
    assert len(outputs) == 1 and outputs[0]["text"] == "step 2\ndone\n", "stderr went to the terminal, not the page"


def test_quarto_staging_carries_the_docs_pages(tmp_path):
    config = tmp_path / "_quarto.yml"
    config.write_text("project:\n  type: website\nwebsite:\n  navbar:\n    left:\n      - href: docs/guide.md\n        text: Guide\n")
    (tmp_path / "docs").mkdir()
    (tmp_path / "docs" / "guide.md").write_text("# Guide\n\nText.\n")
    _, navbar = load_navbar(config)
    stage = quarto_site.stage_quarto_project(tmp_path / "stage", config, [], "---\ntitle: T\n---\n", None,
                                             documents=report_build.document_files(navbar, tmp_path))
    assert (stage / "docs" / "guide.md").read_text() == "# Guide\n\nText.\n"
    assert "docs/guide.md" in yaml.safe_load((stage / "_quarto.yml").read_text())["project"]["render"]


def test_notebook_links_point_to_pages_and_headings_answer_to_lower_case_slugs():
    from analysis.site import offline
    soup = BeautifulSoup('<h2 id="Every-claim">Every claim</h2><a href="paper_ledger.ipynb">ledger</a>'
                         '<a href="paper_ledger.ipynb#Summary">s</a><a href="executed/x.ipynb">raw</a>'
                         '<a href="#every-claim">down</a>', "html.parser")
    offline.link_pages_and_headings(soup)
    assert [a["href"] for a in soup.find_all("a", href=True)] == [
        "paper_ledger.html", "paper_ledger.html#Summary", "executed/x.ipynb", "#every-claim"]
    assert soup.find(id="every-claim") is not None and soup.find(id="Every-claim") is not None


def test_a_document_never_takes_the_name_of_the_notebook_page_it_documents():
    """docs/live_study.md once rendered as live_study.html, over the live study's own page."""
    from analysis.site.offline import page_href
    from analysis.site.plan import document_stem

    assert page_href("live_study.ipynb") == "live_study.html"
    assert page_href("docs/live_study.md") == document_stem("docs/live_study.md") + ".html" == "docs-live_study.html"


def test_a_cell_ending_in_save_figure_shows_the_figure_not_the_sidecar_line(tmp_path):
    """The sidecar's one-line form helps in a notebook; on a page the figure and its provenance links say it."""
    import pandas as pd
    from IPython.lib.pretty import pretty

    from analysis.core import provenance
    from analysis.site import offline

    sidecar = provenance.save_table(pd.DataFrame({"a": [1]}), "tbl-line", notebook="n.ipynb", parameters={},
                                    inputs=[], out_dir=tmp_path)
    v4 = nbformat.v4
    nb = v4.new_notebook(cells=[v4.new_code_cell("save_table(...)", outputs=[
        v4.new_output("execute_result", data={"text/plain": pretty(sidecar)}, execution_count=1),
        v4.new_output("execute_result", data={"text/plain": "<figure of speech>"}, execution_count=2)])])
    offline._drop_frozen_progress(nb)
    assert [o["data"]["text/plain"] for o in nb.cells[0].outputs] == ["<figure of speech>"]


def test_a_document_and_a_notebook_of_one_name_keep_their_own_titles():
    from analysis.site.plan import NavLink, nav_sections, nav_titles

    links = (NavLink("Live", children=(NavLink("Live study: procedural", "live_study.ipynb"),)),
             NavLink("Docs", children=(NavLink("The live study", "docs/live_study.md"),)))
    assert nav_titles(links)["live_study"] == "Live study: procedural"
    assert nav_titles(links)["docs-live_study"] == "The live study"
    assert nav_sections(links) == {"live_study": "Live", "docs-live_study": "Docs"}


def test_a_page_of_the_full_grid_only_is_listed_not_run_by_the_default_build_and_its_inputs_are_not_fetched(tmp_path):
    from analysis.site.plan import Grid

    (tmp_path / "a.ipynb").write_text("{}")
    plan_file = tmp_path / "plan.yml"
    plan_file.write_text("pages:\n  - notebook: a.ipynb\n    requires: [tum_fr1_xyz_head90]\n    grids: [full]\n")
    page = load_plan(plan_file).pages[0]
    assert page.runs_in(Grid.FULL) and not page.runs_in(Grid.DEFAULT)
    options = report_build.BuildOptions(plan=plan_file, executed_dir=tmp_path / "executed", offline=True)
    assert report_build.selected_pages(load_plan(plan_file), options) == []
    assert report_build.selected_pages(load_plan(plan_file), replace(options, grid=Grid.FULL)) == [page]
    record = report_build.run_plan(load_plan(plan_file), options, {}, {})[0]
    assert record["status"] == PageStatus.NOT_SELECTED.value
    assert record["reason"].startswith("runs only with --grid full")
    plan_file.write_text("pages:\n  - notebook: a.ipynb\n    grids: [fast]\n")
    with pytest.raises(ValueError, match="known grids"):
        load_plan(plan_file)


def test_the_long_live_page_runs_only_in_the_full_grid():
    from analysis.site.plan import Grid

    pages = {page.stem: page for page in load_plan(PROJECT_ROOT / "notebooks" / "report_plan.yml").pages}
    assert pages["live_study_long"].grids == (Grid.FULL,)
    assert pages["live_study"].grids == tuple(Grid)
