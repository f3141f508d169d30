"""Quantity strings ("100 mm", "60 kPa", "1.15 g/cm^3") to SI floats, with a dimension check.

Dimensions are exponent triples over (metre, kilogram, second); angles are dimensionless.
"""
from __future__ import annotations

import math
import re

Dim = tuple[int, int, int]

LENGTH: Dim = (1, 0, 0)
MASS: Dim = (0, 1, 0)
TIME: Dim = (0, 0, 1)
NONE: Dim = (0, 0, 0)
PRESSURE: Dim = (-1, 1, -2)
FORCE: Dim = (1, 1, -2)
MOMENT: Dim = (2, 1, -2)
DENSITY: Dim = (-3, 1, 0)
VISCOSITY: Dim = (-1, 1, -1)
ACCELERATION: Dim = (1, 0, -2)
STIFFNESS: Dim = (0, 1, -2)
VELOCITY: Dim = (1, 0, -1)

DIM_NAMES = {
    LENGTH: ("length", "m"), MASS: ("mass", "kg"), TIME: ("time", "s"), NONE: ("number", "1"),
    PRESSURE: ("pressure", "Pa"), FORCE: ("force", "N"), MOMENT: ("moment", "N*m"),
    DENSITY: ("density", "kg/m^3"), VISCOSITY: ("dynamic viscosity", "Pa*s"),
    ACCELERATION: ("acceleration", "m/s^2"), STIFFNESS: ("stiffness", "N/m"),
    VELOCITY: ("velocity", "m/s"),
}

_UNITS: dict[str, tuple[float, Dim]] = {
    "m": (1.0, LENGTH), "g": (1e-3, MASS), "s": (1.0, TIME), "N": (1.0, FORCE),
    "Pa": (1.0, PRESSURE), "bar": (1e5, PRESSURE), "rad": (1.0, NONE),
    "deg": (math.pi / 180.0, NONE), "%": (0.01, NONE),
}
_PREFIXES = {"n": 1e-9, "u": 1e-6, "µ": 1e-6, "m": 1e-3, "c": 1e-2, "k": 1e3, "M": 1e6, "G": 1e9}
_NUMBER = re.compile(r"^\s*([-+]?(?:\d+\.?\d*|\.\d+)(?:[eE][-+]?\d+)?)\s*(.*?)\s*$")
_TOKEN = re.compile(r"^(.+?)(?:(?:\^|\*\*)([-+]?\d+))?$")


class UnitError(ValueError):
    """A quantity string that cannot be read or has the wrong dimension."""


def unit_name(dim: Dim) -> str:
    """Readable name and SI unit of a dimension, e.g. 'pressure [Pa]'."""
    name, unit = DIM_NAMES.get(dim, (f"dimension {dim}", "SI"))
    return f"{name} [{unit}]"


def _unit_factor(token: str) -> tuple[float, Dim]:
    match = _TOKEN.match(token)
    base, power = match.group(1), int(match.group(2) or 1)
    if base in _UNITS:
        factor, dim = _UNITS[base]
    elif base[0] in _PREFIXES and base[1:] in _UNITS:
        factor, dim = _UNITS[base[1:]]
        factor *= _PREFIXES[base[0]]
    else:
        raise UnitError(f"unknown unit {base!r}")
    return factor**power, (dim[0] * power, dim[1] * power, dim[2] * power)


def parse_unit(text: str) -> tuple[float, Dim]:
    """SI factor and dimension of a unit expression such as 'kg/m^3', 'N*m' or 'mPa s'."""
    factor, dim = 1.0, NONE
    parts = re.split(r"(/)|\*(?!\*)|·|\s+", text.replace("**", "^"))
    divide = False
    for part in parts:
        if part is None or part == "":
            continue
        if part == "/":
            divide = True
            continue
        f, d = _unit_factor(part)
        sign = -1 if divide else 1
        factor *= f**sign
        dim = tuple(a + sign * b for a, b in zip(dim, d))
        divide = False
    return factor, dim


def to_si(value, dim: Dim) -> float:
    """A number (taken as SI) or a quantity string, converted to SI and checked against `dim`."""
    if isinstance(value, bool) or not isinstance(value, (int, float, str)):
        raise UnitError(f"expected a {unit_name(dim)} as a number or a string like '1.5 {DIM_NAMES.get(dim, ('', 'SI'))[1]}'")
    if not isinstance(value, str):
        return float(value)
    match = _NUMBER.match(value)
    if not match:
        raise UnitError(f"cannot read {value!r} as a number with a unit")
    number, unit = float(match.group(1)), match.group(2)
    factor, got = parse_unit(unit) if unit else (1.0, NONE)
    if got != dim:
        raise UnitError(f"{unit or 'a plain number'!r} is a {unit_name(got)}, expected a {unit_name(dim)}")
    return number * factor
