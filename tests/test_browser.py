"""The offline site loads in headless Chromium: every linked page, image, local link and #anchor resolves."""
from __future__ import annotations

import shutil

import pytest

from analysis import report_build
from analysis.site.browser_check import check_site, find_chromium
from analysis.site.demo import DEMO_FIGURE_ID, write_demo_project
from analysis.site.quarto import Renderer

pytestmark = [pytest.mark.browser, pytest.mark.slow]

CHROMIUM = find_chromium()
needs_chromium = pytest.mark.skipif(CHROMIUM is None, reason="headless Chromium not installed "
                                    "(CI installs Debian's `chromium`; apt-get install chromium)")


@pytest.fixture(scope="module")
def site(tmp_path_factory):
    demo = write_demo_project(tmp_path_factory.mktemp("browser_demo"))
    report_build.build(report_build.BuildOptions(
        plan=demo.plan, quarto_config=demo.quarto_config, index=demo.index, executed_dir=demo.executed_dir,
        figures_dir=demo.figures_dir, site_dir=demo.site_dir, stage_dir=demo.root / "_build",
        renderer=Renderer.OFFLINE, archive=str(demo.root / "no-archive")))
    return demo.site_dir


@needs_chromium
def test_every_linked_page_loads_with_its_images_links_and_anchors(site):
    reports, problems = check_site(site, CHROMIUM)
    assert problems == []
    loaded = {report.url.rsplit("/", 1)[-1]: report for report in reports}
    assert set(loaded) == {"index.html", "alpha.html", "beta.html", "gamma.html", "delta.html"}
    alpha = loaded["alpha.html"]
    assert alpha.title == "Alpha" and alpha.has_navbar
    assert len(alpha.images) == 4 and all(image["loaded"] for image in alpha.images)
    assert f"figures/{DEMO_FIGURE_ID}.json" in alpha.links and "cell-4" in alpha.ids


@needs_chromium
def test_checker_reports_broken_images_links_and_anchors(site, tmp_path):
    broken = tmp_path / "site"
    shutil.copytree(site, broken)
    (broken / "figures" / f"{DEMO_FIGURE_ID}.png").unlink()
    (broken / "figures" / f"{DEMO_FIGURE_ID}.json").unlink()
    alpha = broken / "alpha.html"
    alpha.write_text(alpha.read_text(encoding="utf-8").replace('id="cell-4"', 'id="cell-four"'), encoding="utf-8")
    _, problems = check_site(broken, CHROMIUM)
    text = "\n".join(problems)
    assert f"image 'figures/{DEMO_FIGURE_ID}.png' did not load" in text
    assert f"figures/{DEMO_FIGURE_ID}.json' points to a missing file" in text
    assert "alpha.html#cell-4' points to a missing anchor" in text
