"""Depth errors and frame labels shared by the depth providers (``depth``, ``plane_sweep``).

Its own module so the plane sweep can raise them without importing ``runners.corruptions.depth``, which
itself chooses the plane sweep as the default provider.
"""
from __future__ import annotations

from typing import Any

from runners.errors import ProjectError


class MissingDepthError(ProjectError, LookupError):
    """A family that needs metric depth got none for a frame (the message names the frame)."""


class MissingWeightsError(ProjectError, FileNotFoundError):
    """A learned depth model was asked for but its user-supplied weights file is absent (nothing is downloaded)."""


def frame_label(sequence: Any, frame_index: int) -> str:
    """How a message names a frame: the sequence, the index and, when known, the file."""
    name = getattr(sequence, "name", "<sequence>")
    paths = getattr(sequence, "frame_paths", None)
    where = f" ({paths[frame_index]})" if paths is not None and 0 <= frame_index < len(paths) else ""
    return f"sequence {name!r} frame {frame_index}{where}"
