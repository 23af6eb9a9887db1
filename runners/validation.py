"""Parameters checked at the door: each check names the field, what it accepts and what it got.

A sweep spec, a live-study plan or a run's limits are validated when they are read, so a wrong value never
reaches a run (a negative timeout would otherwise record every run as TIMEOUT, and ``int()`` would quietly
turn ``"012"`` into seeds 0, 1, 2 or 1.7 into 1). Booleans are rejected where numbers are expected (``True``
is an ``int`` in Python, never a meaningful timeout or seed).
"""
from __future__ import annotations

import math
import numbers
from typing import Any, Iterable

from runners.errors import ProjectError


class ParameterError(ProjectError, ValueError):
    """A parameter has the wrong type or value; ``field`` names it, ``accepts`` says what it takes."""

    def __init__(self, field: str, accepts: str, value: Any, origin: str = "", got: str | None = None):
        self.field, self.accepts, self.value, self.got = field, accepts, value, got
        where = f"{origin}: " if origin else ""
        super().__init__(f"{where}{field} must be {accepts}, got {got or describe(value)}")


def describe(value: Any) -> str:
    """A value as a message shows it: plain numbers (never ``np.float64(...)``), quoted strings, the type."""
    if isinstance(value, bool) or value is None:
        return repr(value)
    if isinstance(value, numbers.Integral):
        return f"{int(value)}"
    if isinstance(value, numbers.Real):
        return format_float(float(value))
    if isinstance(value, str):
        return f"{value!r} (a string)"
    return f"{value!r} ({type(value).__name__})"


def format_float(value: float) -> str:
    """A float for a message: up to 6 significant digits, ``inf``/``nan`` spelled out, no numpy repr."""
    return f"{float(value):.6g}"


def _is_number(value: Any) -> bool:
    return isinstance(value, numbers.Real) and not isinstance(value, bool)


def positive_number(field: str, value: Any, *, optional: bool = True, origin: str = "") -> float | None:
    """A finite number > 0 (or None when ``optional``): timeouts, memory limits, intervals."""
    if value is None and optional:
        return None
    accepts = "a finite number > 0" + (" or null" if optional else "")
    if not _is_number(value) or not math.isfinite(float(value)) or float(value) <= 0:
        raise ParameterError(field, accepts, value, origin)
    return float(value)


def count(field: str, value: Any, *, minimum: int = 0, optional: bool = False, origin: str = "") -> int | None:
    """An integer >= ``minimum`` (never a float such as 1.7, a bool or a string such as ``"5"``)."""
    if value is None and optional:
        return None
    accepts = f"an integer >= {minimum}" + (" or null" if optional else "")
    if isinstance(value, bool) or not isinstance(value, numbers.Integral) or int(value) < minimum:
        raise ParameterError(field, accepts, value, origin)
    return int(value)


def seed_list(field: str, value: Any, *, origin: str = "") -> list[int]:
    """A non-empty list of integers >= 0 (a string such as ``"012"`` is not a list of seeds)."""
    accepts = "a non-empty list of integers >= 0, e.g. [0, 1, 2]"
    if isinstance(value, (str, bytes, dict)) or not isinstance(value, Iterable):
        raise ParameterError(field, accepts, value, origin)
    values = list(value)
    if not values:
        raise ParameterError(field, accepts, value, origin)
    for item in values:
        if isinstance(item, bool) or not isinstance(item, numbers.Integral) or int(item) < 0:
            raise ParameterError(f"{field} item", "an integer >= 0", item, origin)
    return [int(item) for item in values]


def text(field: str, value: Any, *, optional: bool = False, origin: str = "") -> str | None:
    """A non-empty string (or None when ``optional``)."""
    if value is None and optional:
        return None
    if not isinstance(value, str) or not value:
        raise ParameterError(field, "a non-empty string" + (" or null" if optional else ""), value, origin)
    return value


def choice(field: str, value: Any, allowed: Iterable[str], origin: str = "") -> str:
    """One of ``allowed`` (the message lists them)."""
    allowed = sorted(allowed)
    if not isinstance(value, str) or value not in allowed:
        raise ParameterError(field, f"one of {', '.join(allowed)}", value, origin)
    return value


def known_keys(field: str, data: Any, allowed: Iterable[str], origin: str = "") -> dict:
    """``data`` is a mapping whose keys are all in ``allowed`` (a typo is an error, not a silent default)."""
    allowed = sorted(allowed)
    if not isinstance(data, dict):
        raise ParameterError(field, f"an object with keys {', '.join(allowed)}", data, origin)
    unknown = sorted(set(data) - set(allowed))
    if unknown:
        raise ParameterError(field, f"an object with keys among {', '.join(allowed)}", data, origin,
                             got=f"unknown key(s) {', '.join(map(repr, unknown))}")
    return data
