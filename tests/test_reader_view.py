"""The reader's view in real Chromium: a built site whose pages read as a report passes; each way a page can
read as a notebook dump (title folded, no prose first, raw reprs, prompts, progress bars, stderr, missing alt text,
a table wider than the window) is caught, and every page gets a full-page screenshot under screens/."""
from __future__ import annotations

import shutil

import nbformat
import pytest
from bs4 import BeautifulSoup

from analysis import report_build
from analysis.site import reader_check
from analysis.site.browser_check import find_chromium
from analysis.site.quarto import Renderer

CHROMIUM = find_chromium()
needs_chromium = pytest.mark.skipif(CHROMIUM is None, reason="headless Chromium not installed "
                                    "(scripts/setup_env.sh installs Debian's `chromium`)")

QUARTO_YML = """\
project:
  type: website
website:
  title: Reader demo
  navbar:
    left:
      - href: index.qmd
        text: Home
      - {href: study.ipynb, text: Study}
      - text: Docs
        menu:
          - {href: docs/guide.md, text: Guide}
"""
GUIDE = ("# Guide\n\nA documentation page in docs/, rendered by the site from its Markdown and linked from the navbar, "
         "so that reference material lives beside the report and not in a long README that nobody reads.\n\n"
         "| Option | Meaning |\n|---|---|\n| `--grid full` | the heavier grids |\n")
PLAN_YML = "pages:\n  - notebook: study.ipynb\n    parameters: {n_runs: 6}\n"
INTRO = ("# A small study\n\nThis generated page stands for a report page: its title first, then what it finds "
         "in a few generated sentences, then its key figure and the details below it, with the code folded away.")


def _study_notebook() -> nbformat.NotebookNode:
    """A page in the report's anatomy that also does what made pages unreadable: a progress bar, a warning,
    a wide table and a Series, all routed through the project's helpers."""
    v4 = nbformat.v4
    nb = v4.new_notebook(cells=[
        v4.new_markdown_cell(INTRO),
        v4.new_code_cell("n_runs = 3\nfigures_dir = ''", metadata={"tags": ["parameters"]}),
        v4.new_code_cell(
            "import time, warnings\nimport pandas as pd\nimport matplotlib.pyplot as plt\n"
            "from analysis.core.display import show, markdown, run_summary\n"
            "from analysis.core.provenance import save_figure\nfrom runners.progress import tqdm\n"
            "started = time.monotonic()\nstatuses = [('OK' if i % 3 else 'EMPTY') for i in tqdm(range(n_runs), desc='runs')]\n"
            "warnings.warn('a library warning')\n"
            "table = pd.DataFrame({'tracker': ['a', 'b'] * (n_runs // 2), 'ape_rmse': [0.0123 * (i + 1) for i in range(n_runs)]})"),
        v4.new_code_cell("markdown(f'The study ran {run_summary(statuses, time.monotonic() - started)}. Tracker a has '\n"
                         "         f'the lower median APE in this toy grid, which is all this page exists to show.')"),
        v4.new_code_cell("fig, ax = plt.subplots(figsize=(3, 2))\nax.plot(table['ape_rmse'])\n"
                         "save_figure(fig, 'fig-study', notebook='study.ipynb', parameters={'n_runs': n_runs}, "
                         "inputs=[], caption='APE per run', out_dir=figures_dir or '../figures');"),
        v4.new_markdown_cell("## Details\n\nEvery run, then the runs per status."),
        v4.new_code_cell("wide = pd.DataFrame({f'column_{i}_with_a_long_name_m': [1.234567 * i] for i in range(40)})\n"
                         "show(wide)"),
        v4.new_code_cell("show(pd.Series(statuses, name='status').value_counts())"),
    ])
    nb.metadata["kernelspec"] = {"name": "python3", "display_name": "Python 3", "language": "python"}
    return nb


@pytest.fixture(scope="module")
def site(tmp_path_factory):
    root = tmp_path_factory.mktemp("reader_site")
    notebooks = root / "notebooks"
    notebooks.mkdir()
    (root / "_quarto.yml").write_text(QUARTO_YML)
    (root / "index.qmd").write_text("---\ntitle: Reader demo\n---\n\n" + " ".join(["Words of the landing page."] * 12))
    (notebooks / "report_plan.yml").write_text(PLAN_YML)
    (root / "docs").mkdir()
    (root / "docs" / "guide.md").write_text(GUIDE)
    nbformat.write(_study_notebook(), notebooks / "study.ipynb")
    options = report_build.BuildOptions(
        plan=notebooks / "report_plan.yml", quarto_config=root / "_quarto.yml", index=root / "index.qmd",
        executed_dir=root / "executed", figures_dir=root / "figures", site_dir=root / "_site",
        stage_dir=root / "_build", renderer=Renderer.OFFLINE, archive=str(root / "no-archive"))
    record = report_build.build(options)
    assert [p["status"] for p in record["pages"]] == ["ok"], record["pages"]
    executed = nbformat.read(root / "executed" / "study.ipynb", as_version=4)
    streams = [o.get("name") for c in executed.cells for o in c.get("outputs", []) if o.output_type == "stream"]
    assert "stderr" in streams, "the warning reached the executed notebook, so the renderer is what drops it"
    return root / "_site"


@needs_chromium
def test_a_page_in_the_report_anatomy_passes_and_is_screenshotted(site):
    reports = {r.page: r for r in reader_check.check_reader_view(site, CHROMIUM)}
    assert set(reports) == {"index.html", "study.html", "docs-guide.html"}
    assert reports["docs-guide.html"].problems == [] and reports["docs-guide.html"].h1 == "Guide"
    assert 'href="docs-guide.html"' in (site / "study.html").read_text(), "the navbar links the docs page"
    study = reports["study.html"]
    assert study.problems == []
    assert study.h1 == "A small study" and study.first_block == "img" and study.prose_words >= 30
    for report in reports.values():
        assert report.screenshot.is_file() and report.screenshot.read_bytes()[:4] == b"\x89PNG"
        assert report.screenshot.parent == site / reader_check.SCREENS_DIR
    page = BeautifulSoup((site / "study.html").read_text(), "html.parser")
    outputs = " ".join(area.get_text(" ") for area in page.select(".jp-OutputArea"))
    assert "runs:" not in outputs and "a library warning" not in outputs, "no progress bar, no warning on the page"
    assert "6 runs (4 OK, 2 EMPTY) in" in outputs
    assert "Out[" not in page.get_text() and "In [" not in page.get_text()


@needs_chromium
def test_a_page_taller_than_one_capture_is_stacked_whole(site, tmp_path):
    """A page over SCREENSHOT_TILE px is captured in tiles: the screenshot must be the page's height, with the
    last tile's content at its bottom (a lost or misplaced tile leaves white there)."""
    from PIL import Image

    copy = tmp_path / "tall"
    shutil.copytree(site, copy)
    tall = reader_check.SCREENSHOT_TILE + 1500
    (copy / "tall.html").write_text(
        "<html><body style='margin:0'><main><h1>Tall</h1><p>" + "Prose of a tall page. " * 20 + "</p>"
        f"<div style='height:{tall - 400}px;background:#fff'></div>"
        "<div style='height:300px;background:rgb(200,0,0)'></div></main></body></html>", encoding="utf-8")
    report = next(r for r in reader_check.check_reader_view(copy, CHROMIUM) if r.page == "tall.html")
    with Image.open(report.screenshot) as image:
        assert image.width == reader_check.VIEWPORT[0] and image.height >= tall
        red = [y for y in range(reader_check.SCREENSHOT_TILE, image.height, 50)
               if image.convert("RGB").getpixel((10, y)) == (200, 0, 0)]
    assert red, "the second tile's red block is in the stacked screenshot"


def _broken(site, tmp_path, old: str, new: str) -> list[str]:
    copy = tmp_path / "site"
    shutil.copytree(site, copy)
    page = copy / "study.html"
    text = page.read_text(encoding="utf-8")
    assert old in text, old
    page.write_text(text.replace(old, new, 1), encoding="utf-8")
    reports = {r.page: r for r in reader_check.check_reader_view(copy, CHROMIUM, screens=False)}
    return reports["study.html"].problems


@needs_chromium
@pytest.mark.parametrize("old, new, expected", [
    ("<h1 ", "<details><summary>Code</summary><h1 ", "not visible without a click"),
    ("This generated page stands for a report page:", "<table><tr><td>x</td></tr></table>", "words of prose before"),
    ("<h2 ", "<pre>status\nOK 4\nName: count, dtype: int64</pre><h2 ", "pandas dtype line"),
    ("<h2 ", "<pre>{'base_s': 0.2982020229999307}</pre><h2 ", "Python dict repr"),
    ("<h2 ", "<div>Out[4]:</div><h2 ", "output prompt"),
    ("<h2 ", "<div>&lt;IPython.core.display.Markdown object&gt;</div><h2 ", "object repr"),
    ("<h2 ", "<pre>runs:  13%|#3        | 6/45 [00:01&lt;00:09,  4.2it/s]</pre><h2 ", "tqdm progress bar"),
    ("<h2 ", '<div data-mime-type="application/vnd.jupyter.stderr">warning</div><h2 ', "stderr output area"),
    ('alt="', 'data-alt="', "has no alt text"),
    ("<footer", "<table><tr>" + "<td>a&nbsp;wide&nbsp;table&nbsp;cell</td>" * 40 + "</tr></table><footer",
     "overflow the viewport outside a scroll frame"),
])
def test_each_unreadable_feature_is_caught(site, tmp_path, old, new, expected):
    problems = _broken(site, tmp_path, old, new)
    assert any(expected in p for p in problems), problems


def test_problems_from_page_facts_without_a_browser():
    clean = {"h1": "T", "h1Visible": True, "proseWords": 31, "firstBlock": "table", "text": "A sentence.",
             "stderr": 0, "noAlt": [], "overflowing": 0}
    assert reader_check.reader_problems(clean) == []
    assert reader_check.reader_problems({**clean, "firstBlock": None, "proseWords": 3}) == [], \
        "a page with no table or figure has nothing prose must precede"
    assert reader_check.reader_problems({**clean, "h1": None}) == ["no h1 title"]
    assert len(reader_check.reader_problems({**clean, "text": "Name: count\ndtype: int64"})) == 2


@pytest.fixture(scope="module")
def project_pages_site(tmp_path_factory):
    """Two of the project's own pages, built by the report build into a temporary site: the inputs page (the
    archive) and the tracker sweep (a shared sequence), each writing only under the temporary folder."""
    from runners.config import PROJECT_ROOT, shared_dir
    shared = shared_dir()
    if shared is None or not (shared / "sequences").is_dir():
        pytest.skip("needs ../shared (the archive and the sequences); set FOD_SHARED")
    root = tmp_path_factory.mktemp("project_pages")
    notebooks = root / "notebooks"
    notebooks.mkdir()
    for name in ("inputs.ipynb", "sweep.ipynb"):
        shutil.copyfile(PROJECT_ROOT / "notebooks" / name, notebooks / name)
    (notebooks / "report_plan.yml").write_text(
        "pages:\n  - notebook: inputs.ipynb\n    requires: [archive]\n    parameters: {figures_dir: %s}\n"
        "  - notebook: sweep.ipynb\n    requires: [sequences]\n    parameters: {runs_root: %s}\n"
        % (root / "figures", root / "runs"))
    (root / "_quarto.yml").write_text("website:\n  title: Project pages\n  navbar:\n    left:\n"
                                      "      - {href: inputs.ipynb, text: Inputs}\n      - {href: sweep.ipynb, text: Sweep}\n")
    (root / "index.qmd").write_text("---\ntitle: Project pages\n---\n\n" + "A landing page of the project's pages. " * 8)
    options = report_build.BuildOptions(
        plan=notebooks / "report_plan.yml", quarto_config=root / "_quarto.yml", index=root / "index.qmd",
        executed_dir=root / "executed", figures_dir=root / "figures", site_dir=root / "_site",
        stage_dir=root / "_build", renderer=Renderer.OFFLINE)
    record = report_build.build(options)
    assert {p["stem"]: p["status"] for p in record["pages"]} == {"inputs": "ok", "sweep": "ok"}, record["pages"]
    return root / "_site"


@needs_chromium
@pytest.mark.slow
def test_the_projects_own_pages_read_as_a_report(project_pages_site):
    reports = {r.page: r for r in reader_check.check_reader_view(project_pages_site, CHROMIUM)}
    assert {page: report.problems for page, report in reports.items()} == {
        "index.html": [], "inputs.html": [], "sweep.html": []}
    assert reports["inputs.html"].h1 == "Inputs: the authors' archive" and reports["inputs.html"].prose_words >= 30
