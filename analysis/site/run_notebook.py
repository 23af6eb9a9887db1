"""papermill's command line, with the kernel settings of the report build: ``python -m analysis.site.run_notebook``.

A direct ``papermill`` run starts its kernel over TCP on localhost, and ipykernel prints "Kernel is running over
TCP without encryption" for it; papermill reads no Jupyter config file that could change that (its kernel manager
takes its config only from the caller). This wrapper takes exactly papermill's arguments and runs the kernel the
way ``analysis.report_build`` does (one definition, imported from there): over Unix sockets (IPC), with the
kernel's shutdown log quiet and matplotlib's inline backend, so that a page executed by hand prints what a page of
the build prints. Example (``-r`` keeps ``05`` a string)::

    .venv/bin/python -m analysis.site.run_notebook notebooks/live_study.ipynb data/executed/live_study_mine.ipynb \\
        --cwd notebooks -r sequence kitti_07_head160 -p n_frames 30
"""
from __future__ import annotations

import functools
import os
import sys
from typing import Any, Callable

PROG = "python -m analysis.site.run_notebook"


def quiet_execute(execute: Callable[..., Any]) -> Callable[..., Any]:
    """``execute`` (papermill.execute_notebook) with the build's kernel manager config and kernel arguments."""
    from analysis.report_build import KERNEL_ARGUMENTS, kernel_manager_config

    @functools.wraps(execute)
    def run(*args: Any, **kwargs: Any) -> Any:
        kwargs.setdefault("config", kernel_manager_config())
        kwargs.setdefault("extra_arguments", list(KERNEL_ARGUMENTS))
        return execute(*args, **kwargs)
    return run


def main(argv: list[str] | None = None) -> int:
    import papermill.cli as cli

    from analysis.report_build import KERNEL_ENV

    os.environ.update(KERNEL_ENV)
    cli.execute_notebook = quiet_execute(cli.execute_notebook)
    try:
        cli.papermill.main(args=list(sys.argv[1:] if argv is None else argv), prog_name=PROG, standalone_mode=False)
    except SystemExit as stop:
        return int(stop.code or 0)
    except Exception as error:  # noqa: BLE001 - papermill's own errors: its message, exit status 1 (as its CLI)
        print(f"{PROG}: {type(error).__name__}: {error}", file=sys.stderr)
        return 1
    return 0


if __name__ == "__main__":
    sys.exit(main())
