"""How a report page shows a table or a number: the one formatting helper every notebook uses.

A reader sees named columns with their units, numbers rounded to what they mean (lengths in cm or m with three
significant digits, rates as percentages, counts as integers), no 0..N index column, and a table wider than the
page scrolling inside its own frame with the first column fixed (the frame's CSS is the site's,
``analysis.site.offline``). No dict, Series or object repr reaches a page: ``show`` takes a DataFrame, a Series or a
mapping and always returns an HTML table; values a sentence says better go through ``markdown``.

A column's unit comes from its name (a table, not a ladder): a trailing ``_m``/``_s``/``_pct`` token, or a metric
token (``ape``, ``rpe``, ``dape`` are metres unless the name also says ``ratio``); a ``units`` argument overrides it.
"""
from __future__ import annotations

import html
import math
import numbers
import re
from dataclasses import dataclass
from enum import Enum
from typing import Any, Callable, Iterable, Mapping

import pandas as pd

SCROLL_FRAME = "fod-scroll"  # the CSS class of a table's own scroll frame (analysis.site.offline styles it)
MISSING_TEXT = "–"  # a missing value stays visibly missing, never 0
SIGNIFICANT_DIGITS = 3


class Kind(str, Enum):
    """What a column's numbers mean, which decides how they are rounded and labelled."""

    LENGTH = "length"  # metres; shown in cm when every value is below 1 m
    SECONDS = "seconds"
    FRACTION = "fraction"  # 0..1, shown as a percentage
    PERCENT = "percent"  # already in percent (or percentage points)
    COUNT = "count"  # integers
    NUMBER = "number"  # a plain quantity: three significant digits
    TEXT = "text"


# Trailing name token -> (unit label, kind); the token is dropped from the label.
SUFFIX_UNITS: dict[str, tuple[str, Kind]] = {
    "m": ("m", Kind.LENGTH), "s": ("s", Kind.SECONDS), "pct": ("%", Kind.PERCENT), "bytes": ("bytes", Kind.COUNT),
}
# Trailing tokens of a unit that is no plain length or time: the numbers stay as they are, the label says the unit.
COMPOUND_UNITS: dict[tuple[str, ...], str] = {
    ("per", "m"): "1/m", ("per", "m3"): "1/m³", ("m", "s"): "m/s", ("mm", "h"): "mm/h", ("per", "s"): "1/s",
}
PLAIN_UNITS: dict[tuple[str, ...], str] = {("deg",): "°", ("px",): "px", ("mb",): "MB", ("m3",): "m³", ("e",): "e⁻",
                                           ("hz",): "Hz", ("fps",): "frames/s"}
# Tokens anywhere in the name. Dimensionless tokens win over metric tokens ("ape_ratio" is no length).
DIMENSIONLESS_TOKENS = frozenset({"ratio", "rho", "scale", "drift", "absrel", "corr", "correlation", "delta1"})
METRIC_TOKENS = frozenset({"ape", "rpe", "dape", "rmse", "margin"})  # margins between APEs: metres
FRACTION_TOKENS = frozenset({"rate", "share", "fraction", "coverage", "valid_share", "1.25"})
STATISTICS = frozenset({"min", "max", "mean", "median", "std", "sum", "p95"})  # may follow a unit: "dev_s_max"
# How a word of a column name reads in its label.
WORDS = {"ape": "APE", "rpe": "RPE", "rmse": "RMSE", "dape": "dAPE", "ci": "CI", "id": "ID", "gt": "GT",
         "sha256": "SHA-256", "orb": "ORB", "orbslam3": "ORB-SLAM3", "dpvo": "DPVO", "droid": "DROID-SLAM",
         "kitti": "KITTI", "tum": "TUM", "rho": "ρ", "vo": "VO", "abs": "abs.", "diff": "difference",
         "n": "n", "max": "max", "min": "min", "sim3": "Sim(3)", "se3": "SE(3)", "absrel": "AbsRel", "rgb": "RGB",
         "pct": "", "sparse-vo": "sparse_vo", "flow-vo": "flow_vo", "per-frame": "per-frame"}
UNIT_IN_NAME = re.compile(r"\(([^)]*)\)\s*$")  # "APE (m)": the name already states its unit
UNIT_LABEL_KIND = {"m": Kind.LENGTH, "s": Kind.SECONDS, "%": Kind.PERCENT, "cm": Kind.NUMBER}


def significant(value: float, digits: int = SIGNIFICANT_DIGITS) -> str:
    """``16.516186`` -> ``16.5``, ``0.791946`` -> ``0.792``, ``12345.6`` -> ``12,346``: what a reader can use."""
    if value == 0:
        return "0"
    if not math.isfinite(value):
        return str(value)
    magnitude = math.floor(math.log10(abs(value)))
    if magnitude < -3:
        return f"{value:.{digits - 1}e}"  # 2.84e-14: a difference at floating-point noise, not 0.0000000000000284
    if magnitude >= digits - 1:
        return f"{value:,.0f}"
    decimals = digits - 1 - magnitude
    text = f"{value:.{decimals}f}"
    return text.rstrip("0").rstrip(".") if "." in text else text


def duration_text(seconds: float) -> str:
    """``4.2 s``, ``3 min 07 s``: what a newcomer reads at a glance."""
    if seconds < 60:
        return f"{seconds:.1f} s"
    minutes, rest = divmod(int(round(seconds)), 60)
    return f"{minutes} min {rest:02d} s"


IDENTIFIERS = ("sparse_vo", "flow_vo", "per_frame")  # names kept whole in a label (tracker and mode names)


def _tokens(name: str) -> list[str]:
    text = name.strip().lower()
    for identifier in IDENTIFIERS:
        text = text.replace(identifier, identifier.replace("_", "-"))
    return [t for t in re.split(r"[_\s]+", text) if t]


def label_and_kind(name: Any, values: pd.Series, unit: str | Kind | None = None,
                   default: str | Kind | None = None) -> tuple[str, Kind]:
    """A column's label with its unit, and how its values are formatted."""
    text = str(name)
    if not pd.api.types.is_numeric_dtype(values) or pd.api.types.is_bool_dtype(values):
        return _readable(text), Kind.TEXT
    stated = UNIT_IN_NAME.search(text)
    if stated:
        return text, UNIT_LABEL_KIND.get(stated.group(1).strip(), Kind.NUMBER)
    tokens = _tokens(text)
    if len(tokens) > 2 and tokens[-1] in STATISTICS and tokens[-2] in SUFFIX_UNITS:
        tokens = tokens[:-2] + [tokens[-1], tokens[-2]]  # "time_span_s_min" -> "time span min (s)"
    for size, table in ((2, COMPOUND_UNITS), (1, PLAIN_UNITS)):  # "beta_per_m": 1/m, not "beta per" in metres
        tail = tuple(tokens[-size:])
        if len(tokens) > size and tail in table and unit is None:
            return f"{_words(tokens[:-size])} ({table[tail]})", Kind.NUMBER
    kind, suffix = _kind_from_tokens(tokens, values)
    if unit is not None:
        kind = Kind(unit)
    elif default is not None and kind is Kind.NUMBER and not suffix:
        kind = Kind(default)
    words = tokens[:-1] if suffix else tokens
    return _readable(text) if not suffix else _words(words), kind


def _readable(name: str) -> str:
    """A code-style name (``ape_rmse``, ``status``) as a label; a name with capitals was chosen for readers."""
    return _words(_tokens(name)) if name == name.lower() else name


def _kind_from_tokens(tokens: list[str], values: pd.Series) -> tuple[Kind, bool]:
    if tokens and tokens[-1] in SUFFIX_UNITS and len(tokens) > 1:
        return SUFFIX_UNITS[tokens[-1]][1], True
    finite = values.dropna()
    if "pct" in tokens:
        return Kind.PERCENT, False
    if set(tokens) & DIMENSIONLESS_TOKENS:
        return Kind.NUMBER, False
    if set(tokens) & METRIC_TOKENS or ("delta" in tokens and not any(t[:1].isdigit() for t in tokens)):
        return Kind.LENGTH, False  # "delta" is dAPE; "delta_1.25" is the depth-accuracy threshold share
    share_named = bool(set(tokens) & FRACTION_TOKENS) or ("valid" in tokens and "n" not in tokens
                                                          and pd.api.types.is_float_dtype(values))
    if share_named and len(finite) and finite.between(0, 1).all():
        return Kind.FRACTION, False
    if len(finite) and (finite == finite.round()).all():
        return Kind.COUNT, False
    return Kind.NUMBER, False


def _words(tokens: list[str]) -> str:
    text = " ".join(word for word in (WORDS.get(token, token) for token in tokens) if word)
    if tokens and tokens[0].replace("-", "_") in IDENTIFIERS:
        return text  # a tracker's name is written as the tracker is named
    return text[:1].upper() + text[1:] if text[:1].isascii() and text[:1].islower() else text


def _number(scale: float) -> Callable[[float], str]:
    return lambda v: significant(v * scale)


def _percent(scale: float) -> Callable[[float], str]:
    def text(value: float) -> str:
        shown = value * scale
        return f"{shown:.0f}" if abs(shown) >= 99.95 or shown == round(shown) else f"{shown:.1f}"
    return text


def _count(value: float) -> str:
    return f"{int(round(value)):,}"


def _formatter(kind: Kind, values: pd.Series) -> tuple[Callable[[float], str], str]:
    """The value formatter of a numeric column and the unit its label carries."""
    finite = values.dropna().astype(float)
    if kind is Kind.LENGTH:
        in_cm = len(finite) > 0 and (finite.abs() < 1).all()
        return _number(100.0 if in_cm else 1.0), "cm" if in_cm else "m"
    table: dict[Kind, tuple[Callable[[float], str], str]] = {
        Kind.SECONDS: (_number(1.0), "s"), Kind.FRACTION: (_percent(100.0), "%"), Kind.PERCENT: (_percent(1.0), "%"),
        Kind.COUNT: (_count, ""), Kind.NUMBER: (_number(1.0), "")}
    return table[kind]


def _cell_text(value: Any) -> str:
    """A non-numeric cell: containers as readable lists, never a Python repr."""
    if value is None or (isinstance(value, float) and math.isnan(value)) or value is pd.NA or value is pd.NaT:
        return MISSING_TEXT
    if isinstance(value, bool):
        return "yes" if value else "no"
    if isinstance(value, Mapping):
        return "; ".join(f"{k}: {_cell_text(v)}" for k, v in value.items())
    if isinstance(value, (list, tuple, set, frozenset)):
        return ", ".join(_cell_text(v) for v in value)
    if isinstance(value, numbers.Real) and not isinstance(value, bool):
        return significant(float(value)) if value != int(value) else f"{int(value):,}"
    return str(value)


def as_frame(data: Any) -> pd.DataFrame:
    """A DataFrame, Series or mapping as a frame whose meaningful index levels are ordinary columns."""
    if isinstance(data, Mapping):
        data = pd.DataFrame({"item": [str(k) for k in data], "value": list(data.values())})
    elif isinstance(data, pd.Series):
        data = data.to_frame(data.name if data.name is not None else "value")
    if not isinstance(data, pd.DataFrame):
        raise TypeError(f"show() takes a DataFrame, Series or mapping, not {type(data).__name__}")
    frame = data.copy()
    if isinstance(frame.columns, pd.MultiIndex):
        # ("coverage", "median") -> "median coverage": the unit stays at the end of the name, where it is read
        frame.columns = [" ".join(str(level) for level in reversed(col) if str(level)) for col in frame.columns]
    plain_index = isinstance(frame.index, pd.RangeIndex) and frame.index.name is None
    frame = frame.reset_index(drop=plain_index)
    names: list[str] = []
    for column in frame.columns:
        name = str(column) if str(column) != "index" else ""
        names.append(name if name not in names else f"{name} ({names.count(name) + 1})")  # one label, one column
    frame.columns = names
    return frame


@dataclass(frozen=True)
class ShownTable:
    """A formatted table: the page shows its HTML; its plain text (the executed notebook's fallback) is readable."""

    labels: tuple[str, ...]
    rows: tuple[tuple[str, ...], ...]
    numeric: tuple[bool, ...]
    caption: str = ""

    def _repr_html_(self) -> str:
        head = "".join(f'<th class="fod-num">{html.escape(label)}</th>' if num else f"<th>{html.escape(label)}</th>"
                       for label, num in zip(self.labels, self.numeric))
        body = "".join("<tr>" + "".join(
            f'<td class="fod-num">{html.escape(v)}</td>' if num else f"<td>{html.escape(v)}</td>"
            for v, num in zip(row, self.numeric)) + "</tr>" for row in self.rows)
        if not self.rows:
            body = f'<tr><td colspan="{max(len(self.labels), 1)}">none</td></tr>'
        caption = f"<caption>{html.escape(self.caption)}</caption>" if self.caption else ""
        return (f'<div class="{SCROLL_FRAME}"><table class="fod-table">{caption}<thead><tr>{head}</tr></thead>'
                f"<tbody>{body}</tbody></table></div>")

    def __repr__(self) -> str:
        if not self.rows:
            return " | ".join(self.labels) + "\n(no rows)"
        return pd.DataFrame(list(self.rows), columns=list(self.labels)).to_string(index=False)

    def to_frame(self) -> pd.DataFrame:
        return pd.DataFrame(list(self.rows), columns=list(self.labels))


def show(data: Any, *, units: Mapping[str, str | Kind] | None = None, labels: Mapping[str, str] | None = None,
         caption: str = "", columns: Iterable[str] | None = None, max_rows: int | None = None,
         values: str | Kind | None = None) -> ShownTable:
    """``data`` as a reader's table (see the module docstring); ``units`` and ``labels`` override the name's.

    ``values``: the kind of every numeric column whose name states no unit (a pivot whose columns are methods
    and whose cells are APEs: ``values="length"``).
    """
    frame = as_frame(data)
    if columns is not None:
        frame = frame[list(columns)]
    total = len(frame)
    if max_rows is not None and total > max_rows:
        frame = frame.head(max_rows)
        caption = f"{caption} (first {max_rows} of {total} rows)".strip()
    shown_labels, columns_text, numeric = [], [], []
    for name in frame.columns:
        column = frame[name]
        label, kind = label_and_kind(name, frame[name], (units or {}).get(name), values)
        if kind is Kind.TEXT:
            columns_text.append([_cell_text(v) for v in column])
            numeric.append(False)
        else:
            formatter, unit = _formatter(kind, column)
            columns_text.append([MISSING_TEXT if pd.isna(v) else formatter(float(v)) for v in column])
            numeric.append(True)
            if unit and not UNIT_IN_NAME.search(label):
                label = f"{label} ({unit})"
        shown_labels.append((labels or {}).get(name, label))
    rows = tuple(zip(*columns_text)) if columns_text else ()
    return ShownTable(tuple(shown_labels), tuple(tuple(r) for r in rows), tuple(numeric), caption)


@dataclass(frozen=True)
class Prose:
    """Generated sentences: the page renders their Markdown; their plain text (the executed notebook's
    fallback, what papermill and tests read) is the sentences themselves, not an object repr."""

    text: str

    def _repr_markdown_(self) -> str:
        return self.text

    def __repr__(self) -> str:
        return self.text


def markdown(text: str) -> Prose:
    """A generated sentence (or several) as the Markdown output of a cell."""
    return Prose(text)


def counted(counts: Mapping[str, int] | pd.Series, noun: str = "runs") -> str:
    """``52 runs (35 OK, 7 EMPTY)``: a count per category, largest first, in one phrase."""
    items = sorted(((str(k), int(v)) for k, v in dict(counts).items() if int(v)), key=lambda kv: (-kv[1], kv[0]))
    total = sum(v for _, v in items)
    inner = ", ".join(f"{v} {k}" for k, v in items)
    return f"{total} {noun}" + (f" ({inner})" if inner else "")


def run_summary(statuses: Iterable[Any], seconds: float | None = None, noun: str = "runs") -> str:
    """One summary line for long work: ``52 runs (35 OK, 7 EMPTY) in 4 min 47 s``."""
    counts: dict[str, int] = {}
    for status in statuses:
        key = getattr(status, "value", status)
        counts[str(key)] = counts.get(str(key), 0) + 1
    tail = f" in {duration_text(seconds)}" if seconds is not None else ""
    return counted(counts, noun) + tail
