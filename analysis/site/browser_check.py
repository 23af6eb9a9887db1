"""Load a rendered site in headless Chromium (DevTools over a pipe); report broken pages, images, links, anchors."""
from __future__ import annotations

import json
import os
import select
import shutil
import subprocess
import sys
import tempfile
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any
from urllib.parse import unquote, urlsplit

CHROMIUM_CANDIDATES = ("chromium", "chromium-browser", "google-chrome", "google-chrome-stable")
CHROMIUM_FLAGS = ("--headless", "--no-sandbox", "--disable-gpu", "--disable-quic", "--no-first-run",
                  "--disable-background-networking", "--disable-component-update", "--disable-sync",
                  "--remote-debugging-pipe")
PAGE_FACTS_JS = """JSON.stringify({
  title: document.title,
  hasNavbar: !!document.querySelector('nav'),
  images: Array.from(document.images).map(i => ({src: i.getAttribute('src') || '', loaded: i.complete && i.naturalWidth > 0})),
  links: Array.from(document.querySelectorAll('a[href]')).map(a => a.getAttribute('href')),
  ids: Array.from(document.querySelectorAll('[id]')).map(e => e.id)
})"""


def find_chromium() -> str | None:
    """Path of a Chromium/Chrome executable, or None."""
    for name in CHROMIUM_CANDIDATES:
        found = shutil.which(name)
        if found:
            return found
    return None


@dataclass
class PageReport:
    """What one page load showed."""

    url: str
    title: str = ""
    has_navbar: bool = False
    images: list[dict[str, Any]] = field(default_factory=list)
    links: list[str] = field(default_factory=list)
    ids: set[str] = field(default_factory=set)
    exceptions: list[str] = field(default_factory=list)
    failed_requests: list[str] = field(default_factory=list)
    console_errors: list[str] = field(default_factory=list)


class HeadlessChromium:
    """A headless Chromium driven through ``--remote-debugging-pipe`` (no Python dependency beyond the stdlib)."""

    def __init__(self, executable: str | None = None, timeout_s: float = 30.0) -> None:
        self.executable = executable or find_chromium()
        if self.executable is None:
            raise FileNotFoundError(f"no Chromium found on PATH (looked for {', '.join(CHROMIUM_CANDIDATES)})")
        self.timeout_s = timeout_s
        self._buffer = b""
        self._next_id = 0
        self._events: list[dict[str, Any]] = []

    def __enter__(self) -> "HeadlessChromium":
        self._profile = tempfile.mkdtemp(prefix="fod-chromium-")
        to_browser_read, self._to_browser = os.pipe()
        self._from_browser, from_browser_write = os.pipe()

        def wire_pipes() -> None:  # runs in the child: the protocol expects fds 3 (in) and 4 (out)
            read_copy, write_copy = os.dup(to_browser_read), os.dup(from_browser_write)
            os.dup2(read_copy, 3)
            os.dup2(write_copy, 4)

        self._process = subprocess.Popen([self.executable, *CHROMIUM_FLAGS, f"--user-data-dir={self._profile}",
                                          "about:blank"], preexec_fn=wire_pipes, close_fds=False,
                                         stdin=subprocess.DEVNULL, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
        os.close(to_browser_read)
        os.close(from_browser_write)
        target = self.call("Target.createTarget", {"url": "about:blank"})["targetId"]
        self._session = self.call("Target.attachToTarget", {"targetId": target, "flatten": True})["sessionId"]
        for domain in ("Page", "Runtime", "Log", "Network"):
            self.call(f"{domain}.enable", session=self._session)
        return self

    def __exit__(self, *exc_info: object) -> None:
        try:
            self._send("Browser.close")
            self._process.wait(timeout=10)
        except Exception:  # noqa: BLE001 - make sure the browser goes away whatever happened
            self._process.kill()
            self._process.wait(timeout=10)
        finally:
            os.close(self._to_browser)
            os.close(self._from_browser)
            shutil.rmtree(self._profile, ignore_errors=True)

    @property
    def session(self) -> str:
        """The DevTools session of the page this browser drives (for commands beyond ``load``)."""
        return self._session

    def _send(self, method: str, params: dict[str, Any] | None = None, session: str | None = None) -> int:
        self._next_id += 1
        message: dict[str, Any] = {"id": self._next_id, "method": method, "params": params or {}}
        if session:
            message["sessionId"] = session
        os.write(self._to_browser, json.dumps(message).encode() + b"\0")
        return self._next_id

    def _pump(self, wait_s: float) -> list[dict[str, Any]]:
        ready, _, _ = select.select([self._from_browser], [], [], wait_s)
        if ready:
            chunk = os.read(self._from_browser, 1 << 20)
            if not chunk:
                raise RuntimeError(f"Chromium closed the DevTools pipe (exit code {self._process.poll()})")
            self._buffer += chunk
        messages = []
        while b"\0" in self._buffer:
            raw, self._buffer = self._buffer.split(b"\0", 1)
            messages.append(json.loads(raw))
        return messages

    def call(self, method: str, params: dict[str, Any] | None = None, session: str | None = None) -> dict[str, Any]:
        """Send one command and return its result (events that arrive meanwhile are kept)."""
        wanted = self._send(method, params, session)
        deadline = time.monotonic() + self.timeout_s
        while time.monotonic() < deadline:
            for message in self._pump(0.2):
                if message.get("id") == wanted:
                    if "error" in message:
                        raise RuntimeError(f"DevTools {method} failed: {message['error']}")
                    return message.get("result", {})
                self._events.append(message)
        raise TimeoutError(f"DevTools {method}: no answer within {self.timeout_s} s")

    def load(self, url: str) -> PageReport:
        """Navigate to ``url``, wait for its load event, and report errors and the page's images/links/ids."""
        self._events.clear()
        navigation = self.call("Page.navigate", {"url": url}, session=self._session)
        report = PageReport(url=url)
        if navigation.get("errorText"):
            report.failed_requests.append(f"{url}: {navigation['errorText']}")
            return report
        deadline = time.monotonic() + self.timeout_s
        while not any(e.get("method") == "Page.loadEventFired" for e in self._events):
            if time.monotonic() > deadline:
                report.failed_requests.append(f"{url}: no load event within {self.timeout_s} s")
                return report
            self._events.extend(self._pump(0.2))
        facts = json.loads(self.call("Runtime.evaluate", {"expression": PAGE_FACTS_JS, "returnByValue": True},
                                     session=self._session)["result"]["value"])
        report.title, report.has_navbar = facts["title"], facts["hasNavbar"]
        report.images, report.links, report.ids = facts["images"], facts["links"], set(facts["ids"])
        for event in self._events:
            params = event.get("params", {})
            if event.get("method") == "Runtime.exceptionThrown":
                details = params.get("exceptionDetails", {})
                report.exceptions.append(details.get("exception", {}).get("description") or details.get("text", ""))
            elif event.get("method") == "Network.loadingFailed" and not params.get("canceled"):
                report.failed_requests.append(f"{params.get('requestId')}: {params.get('errorText')}")
            elif event.get("method") == "Log.entryAdded" and params.get("entry", {}).get("level") == "error":
                report.console_errors.append(params["entry"].get("text", ""))
        return report


def _local_target(page: Path, href: str) -> tuple[Path | None, str]:
    parts = urlsplit(href)
    if parts.scheme or parts.netloc:
        return None, ""
    target = page if not parts.path else (page.parent / unquote(parts.path)).resolve()
    return target, parts.fragment


def check_site(site_dir: str | Path, executable: str | None = None) -> tuple[list[PageReport], list[str]]:
    """Load index.html and every local page it links to; return the reports and the problems found."""
    site = Path(site_dir).resolve()
    index = site / "index.html"
    if not index.is_file():
        return [], [f"{index} does not exist"]
    problems: list[str] = []
    reports: dict[Path, PageReport] = {}
    with HeadlessChromium(executable) as browser:
        reports[index] = browser.load(index.as_uri())
        pages = [index]
        for href in reports[index].links:
            target, _ = _local_target(index, href)
            if target is not None and target.suffix == ".html" and target not in pages and target.is_file():
                pages.append(target)
        for page in pages[1:]:
            reports[page] = browser.load(page.as_uri())
    for page, report in reports.items():
        name = page.relative_to(site)
        if not report.has_navbar:
            problems.append(f"{name}: no navbar")
        problems += [f"{name}: failed request {r}" for r in report.failed_requests]
        problems += [f"{name}: script exception {e}" for e in report.exceptions]
        problems += [f"{name}: console error {e}" for e in report.console_errors]
        problems += [f"{name}: image {i['src'][:60]!r} did not load" for i in report.images if not i["loaded"]]
        for href in report.links:
            target, fragment = _local_target(page, href)
            if target is None:
                continue
            if not target.exists():
                problems.append(f"{name}: link {href!r} points to a missing file")
            elif fragment and target in reports and not {fragment, unquote(fragment)} & reports[target].ids:
                problems.append(f"{name}: link {href!r} points to a missing anchor")
    return list(reports.values()), problems


def main(argv: list[str] | None = None) -> int:
    """``python -m analysis.site.browser_check [--reader] [SITE]``; ``--reader`` runs the reader's view instead
    (``python -m analysis.site.reader_check SITE``, which builds on this module, so it is started by name)."""
    args = list(sys.argv[1:] if argv is None else argv)
    if "--reader" in args:
        import subprocess
        rest = [a for a in args if a != "--reader"]
        return subprocess.run([sys.executable, "-m", "analysis.site.reader_check", *rest]).returncode
    site = Path(args[0]) if args else Path("_site")
    reports, problems = check_site(site)
    print(f"checked {len(reports)} page(s) of {site} in headless Chromium")
    for problem in problems:
        print(f"  PROBLEM {problem}")
    return 1 if problems else 0


if __name__ == "__main__":
    sys.exit(main())
