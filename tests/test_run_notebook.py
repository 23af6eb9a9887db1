"""A page executed by hand (``python -m analysis.site.run_notebook``, papermill's CLI) runs its kernel like the build:
over IPC, so ipykernel prints no "running over TCP without encryption" warning; plain papermill does print it."""
from __future__ import annotations

import os
import subprocess
import sys

import nbformat

from runners.config import PROJECT_ROOT

TCP_WARNING = "without encryption"


def _notebook(path):
    v4 = nbformat.v4
    nb = v4.new_notebook(cells=[v4.new_code_cell("seq = '00'", metadata={"tags": ["parameters"]}),
                                v4.new_code_cell("print(repr(seq))")])
    nb.metadata["kernelspec"] = {"name": "python3", "display_name": "Python 3", "language": "python"}
    nbformat.write(nb, path)


def _run(module, tmp_path):
    source, executed = tmp_path / "page.ipynb", tmp_path / f"{module}.ipynb"
    _notebook(source)
    env = {**os.environ, "PYTHONPATH": str(PROJECT_ROOT)}
    done = subprocess.run([sys.executable, "-m", module, str(source), str(executed), "-r", "seq", "05"],
                          capture_output=True, text=True, timeout=120, cwd=PROJECT_ROOT, env=env)
    return done, executed


def test_direct_run_is_quiet_and_runs_the_page(tmp_path):
    done, executed = _run("analysis.site.run_notebook", tmp_path)
    assert done.returncode == 0, done.stderr
    assert TCP_WARNING not in done.stderr + done.stdout
    outputs = nbformat.read(executed, as_version=4).cells[-1].outputs
    assert [o.get("text") for o in outputs] == ["'05'\n"], "papermill's arguments pass through (-r keeps '05')"


def test_plain_papermill_prints_the_warning_the_wrapper_avoids(tmp_path):
    done, _ = _run("papermill", tmp_path)
    assert done.returncode == 0, done.stderr
    assert TCP_WARNING in done.stderr


def test_wrapper_exit_status_follows_papermill(tmp_path):
    done = subprocess.run([sys.executable, "-m", "analysis.site.run_notebook", str(tmp_path / "absent.ipynb"),
                           str(tmp_path / "out.ipynb")], capture_output=True, text=True, timeout=120,
                          cwd=PROJECT_ROOT, env={**os.environ, "PYTHONPATH": str(PROJECT_ROOT)})
    assert done.returncode != 0 and "absent.ipynb" in done.stderr
