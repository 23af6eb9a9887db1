"""Progress bars that show wherever long work runs: plain text on stderr, also inside a notebook kernel.

``tqdm.auto`` draws a widget inside a Jupyter kernel, which papermill stores in the executed notebook but
never shows while the page runs (a one-hour live study looked hung). A text bar on the kernel's stderr is
a stream output: papermill hands it to the terminal as it comes (``analysis.report_build`` passes
``stderr_file``), and it stays readable in the executed notebook. Updates are throttled outside a
terminal so a long run leaves a few hundred lines, not millions.
"""
from __future__ import annotations

import sys
from typing import Any

from tqdm import tqdm as _text_tqdm

NON_TTY_MININTERVAL_S = 10.0  # seconds between updates when stderr is not a terminal (notebook, log file)


def tqdm(*args: Any, **kwargs: Any) -> _text_tqdm:
    """``tqdm.tqdm`` writing text to the current ``sys.stderr`` (throttled when that is no terminal)."""
    stream = kwargs.setdefault("file", sys.stderr)
    if not getattr(stream, "isatty", lambda: False)():
        kwargs.setdefault("mininterval", NON_TTY_MININTERVAL_S)
        kwargs.setdefault("ascii", True)
    return _text_tqdm(*args, **kwargs)
