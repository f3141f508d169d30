"""Typed fields of the scenario schema and of backend settings: parse, check range, document.

Each field turns a raw TOML value into a checked Python value or raises `FieldError` with a
message that names the expected unit or range. One table of fields is both the validator and the
schema documentation (see `trhbench.spec.schema_markdown`).
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field as dc_field
from typing import Any

from trhbench.spec import units
from trhbench.spec.units import Dim, UnitError

REQUIRED = object()


class FieldError(ValueError):
    """One invalid value: the message says what was expected."""


@dataclass(frozen=True)
class Field:
    """Base field: `default` (or REQUIRED) and a one-line `doc`."""

    default: Any = REQUIRED
    doc: str = ""

    def parse(self, value):
        return value

    def expected(self) -> str:
        return ""

    def show_default(self) -> str:
        if self.default is REQUIRED:
            return "required"
        return "none" if self.default is None else repr(self.default)


@dataclass(frozen=True)
class Quantity(Field):
    """A physical scalar in SI; `gt`/`ge`/`lt`/`le` bound it (SI values).

    `within` = (lo, hi) is the physical range the model is checked for: values outside it (a finger
    1e120 m long, 1e-120 m thick) would overflow or vanish on the way through EI ~ E b h^3.
    """

    dim: Dim = units.NONE
    gt: float | None = None
    ge: float | None = None
    lt: float | None = None
    le: float | None = None
    within: tuple | None = None

    def parse(self, value):
        try:
            x = units.to_si(value, self.dim)
        except UnitError as exc:
            raise FieldError(str(exc)) from None
        if not math.isfinite(x):
            raise FieldError(f"must be finite, {self.expected()}")
        bad = ((self.gt is not None and not x > self.gt) or (self.ge is not None and not x >= self.ge)
               or (self.lt is not None and not x < self.lt) or (self.le is not None and not x <= self.le))
        if bad:
            raise FieldError(f"out of range: expected {self.expected()}")
        if self.within is not None and not self.within[0] <= x <= self.within[1]:
            raise FieldError(f"outside the physical range the model is checked for: expected {self.expected()}")
        return x

    def expected(self) -> str:
        bounds = [f"> {self.gt:g}" if self.gt is not None else "", f">= {self.ge:g}" if self.ge is not None else "",
                  f"< {self.lt:g}" if self.lt is not None else "", f"<= {self.le:g}" if self.le is not None else ""]
        text = " and ".join(b for b in bounds if b)
        span = "" if self.within is None else f", within [{self.within[0]:g}, {self.within[1]:g}]"
        return f"a {units.unit_name(self.dim)}" + (f" {text}" if text else "") + span


@dataclass(frozen=True)
class Integer(Field):
    """An integer in [ge, le]."""

    ge: int | None = None
    le: int | None = None

    def parse(self, value):
        if isinstance(value, bool) or not isinstance(value, int):
            raise FieldError(f"expected {self.expected()}")
        if (self.ge is not None and value < self.ge) or (self.le is not None and value > self.le):
            raise FieldError(f"out of range: expected {self.expected()}")
        return value

    def expected(self) -> str:
        lo = "" if self.ge is None else f" >= {self.ge}"
        hi = "" if self.le is None else f" <= {self.le}"
        return "an integer" + lo + (" and" if lo and hi else "") + hi


@dataclass(frozen=True)
class Choice(Field):
    """One of a fixed set of strings."""

    choices: tuple = ()

    def parse(self, value):
        if value not in self.choices:
            raise FieldError(f"expected {self.expected()}")
        return value

    def expected(self) -> str:
        return "one of " + ", ".join(repr(c) for c in self.choices)


@dataclass(frozen=True)
class Text(Field):
    """A string, optionally matching a regular expression."""

    pattern: str | None = None

    def parse(self, value):
        import re

        if not isinstance(value, str) or (self.pattern and not re.fullmatch(self.pattern, value)):
            raise FieldError(f"expected {self.expected()}")
        return value

    def expected(self) -> str:
        return "a string" + (f" matching {self.pattern}" if self.pattern else "")


@dataclass(frozen=True)
class Flag(Field):
    """A boolean."""

    def parse(self, value):
        if not isinstance(value, bool):
            raise FieldError("expected true or false")
        return value

    def expected(self) -> str:
        return "true or false"


@dataclass(frozen=True)
class Vector(Field):
    """A fixed-length list of quantities of one dimension, each at most `max_abs` in size (SI)."""

    dim: Dim = units.NONE
    length: int = 3
    positive: bool = False
    max_abs: float | None = None

    def parse(self, value):
        if not isinstance(value, list) or len(value) != self.length:
            raise FieldError(f"expected {self.expected()}")
        item = Quantity(dim=self.dim, gt=0.0 if self.positive else None, le=self.max_abs,
                        ge=None if self.max_abs is None or self.positive else -self.max_abs)
        try:
            return tuple(item.parse(v) for v in value)
        except FieldError:
            raise FieldError(f"expected {self.expected()}") from None

    def expected(self) -> str:
        sign = "positive " if self.positive else ""
        bound = "" if self.max_abs is None else f" of size <= {self.max_abs:g}"
        return f"a list of {self.length} {sign}values, each a {units.unit_name(self.dim)}{bound}"


@dataclass(frozen=True)
class Extents(Field):
    """A list of 1 to `most` positive lengths [m] (a body's size: how many depends on its shape),
    each within `within` (SI)."""

    most: int = 3
    within: tuple = (1e-5, 100.0)

    def parse(self, value):
        if not isinstance(value, list) or not 1 <= len(value) <= self.most:
            raise FieldError(f"expected {self.expected()}")
        item = Quantity(dim=units.LENGTH, gt=0.0, within=self.within)
        try:
            return tuple(item.parse(v) for v in value)
        except FieldError:
            raise FieldError(f"expected {self.expected()}") from None

    def expected(self) -> str:
        return (f"a list of 1 to {self.most} lengths [m], each within [{self.within[0]:g}, {self.within[1]:g}]")


@dataclass(frozen=True)
class Table(Field):
    """A sub-table of keys of another section (`of`, e.g. "finger"), parsed where it is merged."""

    of: str = ""

    def parse(self, value):
        if not isinstance(value, dict):
            raise FieldError(f"expected {self.expected()}")
        return value

    def expected(self) -> str:
        return f"a table of [{self.of}] keys"


@dataclass(frozen=True)
class Schedule(Field):
    """A constant or a piecewise-linear `{times = [...], values = [...]}` (times in s, increasing).

    Values lie in [ge, le]; times in [0, max_time]; at most `max_points` knots (each knot costs the
    reference a solve, so a schedule of 10^5 knots is refused here rather than hanging a run).
    """

    dim: Dim = units.NONE
    ge: float | None = None
    le: float | None = None
    max_points: int = 10_000
    max_time: float = 1e6

    def parse(self, value):
        item = Quantity(dim=self.dim, ge=self.ge, le=self.le)
        if not isinstance(value, dict):
            return ((0.0,), (item.parse(value),))
        extra = set(value) - {"times", "values"}
        if extra or not isinstance(value.get("times"), list) or not isinstance(value.get("values"), list):
            raise FieldError(f"expected {self.expected()}")
        if max(len(value["times"]), len(value["values"])) > self.max_points:
            raise FieldError(f"{len(value['times'])} times: expected at most {self.max_points} knots")
        times = tuple(Quantity(dim=units.TIME, ge=0.0, le=self.max_time).parse(t) for t in value["times"])
        values = tuple(item.parse(v) for v in value["values"])
        if not times or len(times) != len(values):
            raise FieldError("times and values must be non-empty lists of the same length")
        if any(b <= a for a, b in zip(times, times[1:])):
            raise FieldError(f"times must be strictly increasing, got {_shown(times)}")
        return times, values

    def expected(self) -> str:
        bound = " and ".join(b for b in (f">= {self.ge:g}" if self.ge is not None else "",
                                          f"<= {self.le:g}" if self.le is not None else "") if b)
        return (f"a {units.unit_name(self.dim)}{' ' + bound if bound else ''}, or {{times = [...] (s, increasing, "
                f"<= {self.max_time:g}), values = [...]}} (piecewise linear, held after the last time; "
                f"at most {self.max_points} knots)")


def _shown(values, limit: int = 8) -> str:
    """A list for a message, shortened: a bad schedule of 10^4 knots is still one readable line."""
    items = [f"{v:g}" for v in values[:limit]]
    return "[" + ", ".join(items) + (f", ... ({len(values)} in all)" if len(values) > limit else "") + "]"


MAX_PROBLEMS = 50  # lines of problems reported; the rest are counted (8 million lines of unknown keys took 959 MB)


@dataclass
class Problems:
    """Collects one line per invalid value: 'FILE: FIELD = VALUE: expected ...'; past MAX_PROBLEMS
    lines, one last line counts the others."""

    source: str
    lines: list = dc_field(default_factory=list)
    more: int = 0

    def add(self, where: str, value, message: str) -> None:
        if len(self.lines) >= MAX_PROBLEMS:
            self.more += 1
            self.lines[MAX_PROBLEMS:] = [f"{self.source}: and {self.more} more problem(s) (the first {MAX_PROBLEMS} are shown)"]
            return
        shown = "" if value is REQUIRED else f" = {_short_repr(value)}"
        self.lines.append(f"{self.source}: {where}{shown}: {message}")


def _short_repr(value, limit: int = 120) -> str:
    """repr of a value on one line, cut at `limit` characters (a bad table may hold 10^5 numbers)."""
    try:
        text = repr(value)
    except RecursionError:
        return "<nested too deeply>"
    text = text.replace("\n", "\\n")
    return text if len(text) <= limit else text[:limit] + f"... ({len(text)} characters)"


def parse_overrides(table: dict, fields: dict, where: str, problems: Problems) -> dict:
    """The keys of `table` that are set, parsed against `fields` (no defaults filled in: the rest
    is inherited); unknown keys and bad values go to `problems`, and a bad value is left out."""
    known = {k: f for k, f in fields.items() if k in table}
    for key in table:
        if key not in fields:
            problems.add(f"{where}.{key}", REQUIRED, f"unknown key; expected one of {', '.join(fields)}")
    parsed = parse_table({k: table[k] for k in known}, known, where, problems)
    return {k: v for k, v in parsed.items() if v is not None}


def parse_table(table: dict, fields: dict, where: str, problems: Problems) -> dict:
    """Parse `table` against `fields`; unknown keys and bad values go to `problems`."""
    if not isinstance(table, dict):
        problems.add(where, table, "expected a table")
        return {}
    out = {}
    for key in table:
        if key not in fields:
            problems.add(f"{where}.{key}", REQUIRED, f"unknown key; expected one of {', '.join(fields)}")
    for key, spec in fields.items():
        name = f"{where}.{key}" if where else key
        if key not in table:
            if spec.default is REQUIRED:
                problems.add(name, REQUIRED, f"missing; expected {spec.expected()}")
            out[key] = None if spec.default is REQUIRED else spec.default
            continue
        try:
            out[key] = spec.parse(table[key])
        except FieldError as exc:
            problems.add(name, table[key], str(exc))
            out[key] = None
    return out
