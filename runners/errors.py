"""The project's one exception root: every error the project raises on purpose derives from it.

Callers decide by exception type (``except ProjectError``, or a subclass), never by matching message
text. Subclasses also derive from the closest built-in (``ValueError``, ``FileNotFoundError`` …) so code
that predates the root, and library callers, keep working.
"""
from __future__ import annotations


class ProjectError(Exception):
    """Root of every error this project raises deliberately (as evo's ``EvoException``)."""


class SequenceError(ProjectError, ValueError):
    """A sequence file is missing, unreadable, truncated or inconsistent (the message names the file)."""


class SetupError(ProjectError, RuntimeError):
    """The run cannot start: bad input or the tracker is not installed. The message says what to fix."""


class OutputError(ProjectError, OSError):
    """An output folder cannot be written (not a folder, read-only, on a full or missing disk): named, before work."""
