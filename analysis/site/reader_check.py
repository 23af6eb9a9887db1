"""The reader's view of a built site, in real Chromium: what a person sees on each page without clicking.

``check_site`` (``analysis.site.browser_check``) asks whether pages, images and links load; this asks whether a
page reads as a report. Per page it fails when the page's h1 is not visible without a click, fewer than
``MIN_PROSE_WORDS`` words of prose come before the first table or figure, visible text shows a Python repr or a
progress bar (``FORBIDDEN_TEXT``; text inside ``code`` elements, where a document may quote such a pattern, is
not a page's output), a stderr output area is present, an image has no alt text, or a table overflows
the viewport outside a scroll frame. It saves one full-page screenshot per page under ``<site>/screens/`` so a
person can page through the whole report in a minute.

Run it on any built site: ``python -m analysis.site.reader_check _site`` (exit status 1 on a problem).
"""
from __future__ import annotations

import base64
import json
import re
import sys
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from analysis.site.browser_check import HeadlessChromium
from runners.atomic_io import atomic_write_bytes

SCREENS_DIR = "screens"
PAGE_TIMEOUT_S = 120.0  # a long page on a loaded 2-core machine can take a minute to load and capture
MIN_PROSE_WORDS = 30
VIEWPORT = (1280, 900)  # a laptop browser window, CSS pixels
SCREENSHOT_TILE = 8000  # px per capture (Chromium's limit for one capture is near 16k)
MAX_SCREENSHOT_HEIGHT = 60000  # a longer page's screenshot is cut there (and the report says so)
# Visible text that means raw Python output reached the page: label -> pattern.
FORBIDDEN_TEXT = {
    "a pandas dtype line (`dtype:`)": re.compile(r"dtype:"),
    "a pandas Series footer (`Name: `)": re.compile(r"\bName: "),
    "a Python dict repr (`{'`)": re.compile(r"\{'"),
    "an output prompt (`Out[`)": re.compile(r"Out\["),
    "an object repr (`object>`)": re.compile(r"object>"),
    "a tqdm progress bar": re.compile(r"\d+%\|[^|\n]*\|\s*\d+/\d+|\d+/\d+ \[\d\d:\d\d<"),
}

READER_JS = r"""(() => {
  const folded = e => { const d = e.closest('details:not([open])'); return !!d && !e.closest('summary'); };
  const visible = e => !!e && !folded(e) && e.getClientRects().length > 0 && getComputedStyle(e).visibility !== 'hidden';
  const h1 = document.querySelector('main h1, body h1');
  const root = document.querySelector('main') || document.body;
  let words = 0, first = null;
  const walker = document.createTreeWalker(root, NodeFilter.SHOW_ELEMENT);
  for (let node = walker.currentNode; node; node = walker.nextNode()) {
    if (!visible(node) || node.closest('nav, footer')) continue;
    if (node.tagName === 'TABLE' || node.tagName === 'IMG') { first = node.tagName.toLowerCase(); break; }
    if (['P', 'LI', 'BLOCKQUOTE', 'DD'].includes(node.tagName) && !node.querySelector('p, li'))
      words += (node.innerText.match(/[A-Za-z0-9][^\s]*/g) || []).length;
  }
  const shownText = () => {  // visible text outside inline/quoted code (where a doc may name a pattern)
    const parts = [], tw = document.createTreeWalker(document.body, NodeFilter.SHOW_TEXT);
    for (let n = tw.nextNode(); n; n = tw.nextNode()) {
      const e = n.parentElement;
      if (e && !e.closest('code, script, style') && visible(e)) parts.push(n.textContent);
    }
    return parts.join(' ');
  };
  const vw = document.documentElement.clientWidth;
  const scrolls = e => ['auto', 'scroll', 'hidden'].includes(getComputedStyle(e).overflowX);
  const overflowing = Array.from(document.querySelectorAll('table')).filter(visible).filter(t => {
    if (t.getBoundingClientRect().right <= vw + 1) return false;
    for (let a = t.parentElement; a; a = a.parentElement)
      if (scrolls(a) && a !== document.body && a !== document.documentElement) return a.getBoundingClientRect().right > vw + 1;
    return true;
  }).length;
  return JSON.stringify({
    h1: h1 ? h1.textContent.replace('¶', '').trim() : null, h1Visible: visible(h1),
    proseWords: words, firstBlock: first, text: shownText(),
    stderr: Array.from(document.querySelectorAll('[data-mime-type="application/vnd.jupyter.stderr"]')).filter(e => !e.closest('.fod-error')).length,
    errors: document.querySelectorAll('.fod-error').length,
    noAlt: Array.from(document.images).filter(i => !(i.getAttribute('alt') || '').trim()).map(i => (i.getAttribute('src') || '').slice(0, 60)),
    overflowing: overflowing,
    height: Math.ceil(document.documentElement.scrollHeight)
  });
})()"""


@dataclass
class ReaderReport:
    """What a reader sees on one page, and the problems that makes."""

    page: str
    h1: str | None = None
    prose_words: int = 0
    first_block: str | None = None
    screenshot: Path | None = None
    problems: list[str] = field(default_factory=list)
    notes: list[str] = field(default_factory=list)  # worth saying, not a reader problem


def reader_problems(facts: dict[str, Any]) -> list[str]:
    """The problems of one page's facts (as READER_JS gathers them); pure, so it is tested without a browser."""
    problems = []
    if not facts.get("h1"):
        problems.append("no h1 title")
    elif not facts.get("h1Visible"):
        problems.append(f"h1 {facts['h1']!r} not visible without a click")
    if facts.get("firstBlock") and facts.get("proseWords", 0) < MIN_PROSE_WORDS:
        problems.append(f"{facts['proseWords']} words of prose before the first {facts['firstBlock']} "
                        f"(at least {MIN_PROSE_WORDS})")
    text = facts.get("text", "")
    for label, pattern in FORBIDDEN_TEXT.items():
        found = pattern.search(text)
        if found:
            context = text[max(0, found.start() - 30):found.end() + 30].replace("\n", " ")
            problems.append(f"shows {label}: …{context}…")
    if facts.get("stderr"):
        problems.append(f"{facts['stderr']} stderr output area(s)")
    if facts.get("errors"):
        problems.append(f"the page failed: {facts['errors']} error traceback(s) shown")
    problems += [f"image {src!r} has no alt text" for src in facts.get("noAlt", [])]
    if facts.get("overflowing"):
        problems.append(f"{facts['overflowing']} table(s) overflow the viewport outside a scroll frame")
    return problems


def _screenshot(browser: HeadlessChromium, session: str, height: int, target: Path) -> None:
    """The whole page as one PNG, captured in tiles (Chromium caps one capture near 16k px) and stacked.

    Why no ``optimize=True``: on a report's tall pages it made the PNG encoder most of the reader view's time
    (5x zlib's default level, for files about 2 % smaller); the pixels are the same either way. A page that fits
    one tile is Chromium's PNG as it came.
    """
    import io

    from PIL import Image
    width, _ = VIEWPORT
    height = min(max(height, 1), MAX_SCREENSHOT_HEIGHT)
    tiles = []
    for top in range(0, height, SCREENSHOT_TILE):
        tile_height = min(SCREENSHOT_TILE, height - top)
        shot = browser.call("Page.captureScreenshot", {
            "format": "png", "captureBeyondViewport": True,
            "clip": {"x": 0, "y": top, "width": width, "height": tile_height, "scale": 1}}, session=session)
        tiles.append((top, base64.b64decode(shot["data"])))
    if len(tiles) == 1:
        data = tiles[0][1]
    else:
        page = Image.new("RGB", (width, height), "white")
        for top, png in tiles:
            page.paste(Image.open(io.BytesIO(png)), (0, top))
        buffer = io.BytesIO()
        page.save(buffer, format="PNG")
        data = buffer.getvalue()
    target.parent.mkdir(parents=True, exist_ok=True)
    atomic_write_bytes(target, data, durable=False)


def site_pages(site: Path) -> list[Path]:
    """index.html and every .html page of the site's top folder (every page, linked or not)."""
    return [site / "index.html"] + sorted(p for p in site.glob("*.html") if p.name != "index.html")


def check_reader_view(site_dir: str | Path, executable: str | None = None,
                      screens: bool = True, timeout_s: float = PAGE_TIMEOUT_S) -> list[ReaderReport]:
    """Load every page of a built site at a laptop's width; one report per page (screenshots under screens/)."""
    site = Path(site_dir).resolve()
    if not (site / "index.html").is_file():
        return [ReaderReport(page="index.html", problems=[f"{site / 'index.html'} does not exist"])]
    reports = []
    with HeadlessChromium(executable, timeout_s=timeout_s) as browser:
        session = browser.session
        width, height = VIEWPORT
        browser.call("Emulation.setDeviceMetricsOverride", {"width": width, "height": height,
                                                            "deviceScaleFactor": 1, "mobile": False}, session=session)
        for page in site_pages(site):
            loaded = browser.load(page.as_uri())
            report = ReaderReport(page=page.name)
            if loaded.failed_requests and not loaded.title:
                report.problems += [f"did not load: {r}" for r in loaded.failed_requests]
                reports.append(report)
                continue
            facts = json.loads(browser.call("Runtime.evaluate", {"expression": READER_JS, "returnByValue": True},
                                            session=session)["result"]["value"])
            report.h1, report.prose_words, report.first_block = facts["h1"], facts["proseWords"], facts["firstBlock"]
            report.problems = reader_problems(facts)
            if screens:
                report.screenshot = site / SCREENS_DIR / f"{page.stem}.png"
                _screenshot(browser, session, facts["height"], report.screenshot)
                if facts["height"] > MAX_SCREENSHOT_HEIGHT:
                    report.notes.append(f"page is {facts['height']} px tall: screenshot cut at "
                                        f"{MAX_SCREENSHOT_HEIGHT} px")
            reports.append(report)
    return reports


def summary_lines(reports: list[ReaderReport], site_dir: str | Path) -> list[str]:
    """What the check prints: one line per page with a problem, then the count and where the screenshots are."""
    lines = [f"  READER {r.page}: {problem}" for r in reports for problem in r.problems]
    lines += [f"  note {r.page}: {note}" for r in reports for note in r.notes]
    bad = sum(1 for r in reports if r.problems)
    screens = Path(site_dir) / SCREENS_DIR
    lines.append(f"reader view: {len(reports)} page(s), {bad} with problems; screenshots: {screens}/")
    return lines


def main(argv: list[str] | None = None) -> int:
    """``python -m analysis.site.reader_check [SITE]``: every page of SITE (default _site) as a reader sees it."""
    args = list(sys.argv[1:] if argv is None else argv)
    site = Path(args[0]) if args else Path("_site")
    reports = check_reader_view(site)
    print("\n".join(summary_lines(reports, site)))
    return 1 if any(r.problems for r in reports) else 0


if __name__ == "__main__":
    sys.exit(main())
