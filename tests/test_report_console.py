"""What the main command prints: one line per page as it finishes, no kernel transport warnings, where the site is."""
from __future__ import annotations

import re

import pytest

from analysis import report_build
from analysis.site.demo import write_demo_project
from analysis.site.plan import PageStatus

PAGE_LINE = re.compile(r"^\[(\d+)/(\d+)\] (\S+)\s+(ok|cached|failed|skipped|not present|not selected)\s+"
                       r"(\d+\.\d s|\d+ min \d\d s)(  .*)?$")


@pytest.fixture(scope="module")
def console(tmp_path_factory):
    """The demo project (alpha ok, beta failed, gamma absent, delta skipped) built by ``main``, fd-level output."""
    demo = write_demo_project(tmp_path_factory.mktemp("console"))
    argv = ["--plan", str(demo.plan), "--quarto-config", str(demo.quarto_config), "--index", str(demo.index),
            "--executed-dir", str(demo.executed_dir), "--figures-dir", str(demo.figures_dir),
            "--site-dir", str(demo.site_dir), "--renderer", "offline", "--archive", str(demo.root / "none")]
    return demo, argv


def _run(console, capfd, *extra):
    demo, argv = console
    code = report_build.main(argv + list(extra))
    out, err = capfd.readouterr()
    return demo, code, out, err


def test_one_line_per_page_in_plan_order_with_status_and_time(console, capfd):
    demo, code, out, _ = _run(console, capfd, "--force")
    assert code == 1  # beta fails on purpose
    lines = [m for m in map(PAGE_LINE.match, out.splitlines()) if m]
    assert [(m[3], m[4]) for m in lines] == [("alpha", "ok"), ("beta", "failed"), ("gamma", "not present"),
                                             ("delta", "skipped")]
    assert [int(m[1]) for m in lines] == [1, 2, 3, 4] and {m[2] for m in lines} == {"4"}
    by_name = {m[3]: m for m in lines}
    assert "demo failure" in by_name["beta"][6] and "archive not available" in by_name["delta"][6]
    assert by_name["alpha"][6] is None  # a page that ran fine needs no explanation


def test_ends_with_where_the_site_is_and_how_to_open_it(console, capfd):
    demo, _, out, _ = _run(console, capfd, "--only", "alpha")
    tail = out.strip().splitlines()[-5:]
    index = demo.site_dir / "index.html"
    assert index.is_file()
    assert tail[0].startswith("4 pages (") and "cached" in tail[0] and "offline renderer" in tail[0]
    assert tail[1] == f"Site: {index}"
    assert tail[2] == f"Open it:  xdg-open {index}"
    assert tail[3].startswith(f"or serve it:  python -m http.server -d {demo.site_dir}")
    assert tail[4].startswith("Screens: ") and str(demo.site_dir / "screens") in tail[4]
    assert PageStatus.CACHED.value in next(line for line in out.splitlines() if "] alpha" in line)


def test_no_kernel_transport_warning_reaches_the_terminal(console, capfd):
    # The kernel is a subprocess writing to the inherited stderr: only fd-level capture (capfd) sees it.
    _, _, out, err = _run(console, capfd, "--force", "--only", "alpha")
    assert "] alpha" in out and "ok" in next(line for line in out.splitlines() if "] alpha" in line)
    assert "without encryption" not in out + err
    assert "Kernel is running over TCP" not in out + err
    # the interrupt jupyter_client sends every kernel at shutdown is not an error of the page
    assert "KeyboardInterrupt caught in kernel" not in out + err


def test_kernels_start_with_the_quiet_log_level(tmp_path):
    """The shutdown interrupt's log line is silenced by an argument that must reach the kernel's command line."""
    import json

    import papermill

    notebook = tmp_path / "argv.ipynb"
    notebook.write_text(json.dumps({"cells": [{"cell_type": "code", "execution_count": None, "id": "a1", "metadata": {},
                                               "outputs": [], "source": ["import sys; print(sys.argv)"]}],
                                    "metadata": {"kernelspec": {"name": "python3", "display_name": "Python 3",
                                                                "language": "python"}},
                                    "nbformat": 4, "nbformat_minor": 5}))
    papermill.execute_notebook(str(notebook), str(tmp_path / "out.ipynb"), kernel_name="python3", progress_bar=False,
                               extra_arguments=list(report_build.KERNEL_ARGUMENTS))
    printed = json.loads((tmp_path / "out.ipynb").read_text())["cells"][0]["outputs"][0]["text"]
    assert all(argument in "".join(printed) for argument in report_build.KERNEL_ARGUMENTS)


def test_kernel_manager_uses_ipc_transport():
    from jupyter_client.manager import KernelManager

    assert KernelManager(config=report_build.kernel_manager_config()).transport == "ipc"


def test_page_line_and_durations():
    record = {"stem": "audit", "status": "failed", "reason": "ValueError in cell 3: bad"}
    assert report_build.page_line(3, 17, record, 287.4) == (
        "[ 3/17] audit                    failed         4 min 47 s  ValueError in cell 3: bad")
    assert report_build.page_line(12, 17, {"stem": "x", "status": "ok", "reason": ""}, 4.24).endswith("4.2 s")
