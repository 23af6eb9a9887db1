"""Progress bars on the terminal of whoever runs the work, never on a report page.

Chosen in one place (``progress_stream``): a plain process writes its bars to ``sys.stderr``; inside a Jupyter
kernel (a page executed by papermill or ``analysis.report_build``) ``sys.stderr`` is the page's stderr output
area, so the bars go to the kernel process's own stderr file descriptor instead, which the kernel inherited
from the command that started it (the build's terminal, or papermill's). ipykernel also forwards fd 2 into
the page, so the descriptor used is the copy ipykernel keeps of the original. The page keeps one summary line
(e.g. ``runners.live_study.run_summary``). Updates are throttled outside a terminal so a long run leaves a
few hundred lines, not millions.
"""
from __future__ import annotations

import io
import os
import sys
from typing import Any, TextIO

from tqdm import tqdm as _text_tqdm

NON_TTY_MININTERVAL_S = 10.0  # seconds between updates when stderr is not a terminal (log file, pipe)
_KERNEL_STREAMS: dict[int, TextIO] = {}  # ipykernel's copy of the original fd -> one text stream on it


def progress_stream() -> TextIO:
    """The stream progress bars write to: the terminal's stderr, also from inside a notebook kernel."""
    stream = sys.stderr
    original_fd = getattr(stream, "_original_stdstream_copy", None)  # ipykernel.iostream.OutStream
    if original_fd is not None:
        if original_fd not in _KERNEL_STREAMS:
            _KERNEL_STREAMS[original_fd] = io.TextIOWrapper(io.FileIO(os.dup(original_fd), "w"),
                                                            write_through=True, errors="replace")
        return _KERNEL_STREAMS[original_fd]
    if type(stream).__module__.startswith("ipykernel") and sys.__stderr__ is not None:
        return sys.__stderr__  # a kernel that does not capture fd output: fd 2 is still the terminal
    return stream


def tqdm(*args: Any, **kwargs: Any) -> _text_tqdm:
    """``tqdm.tqdm`` writing text to ``progress_stream()`` (throttled when that is no terminal)."""
    stream = kwargs.setdefault("file", progress_stream())
    if not getattr(stream, "isatty", lambda: False)():
        kwargs.setdefault("mininterval", NON_TTY_MININTERVAL_S)
        kwargs.setdefault("ascii", True)
    return _text_tqdm(*args, **kwargs)
