"""Quantities given as SI numbers or as strings with a unit ("0.77 mH", "60 Hz").

pint is imported only when a string has to be converted, so that loading a
spec written in plain SI numbers stays fast.
"""

from __future__ import annotations

import math
from functools import lru_cache

# kind -> (pint unit to convert to, human unit for messages and report headers)
KINDS: dict[str, tuple[str, str]] = {
    "voltage": ("volt", "V"),
    "angular_frequency": ("radian / second", "rad/s"),
    "resistance": ("ohm", "ohm"),
    "inductance": ("henry", "H"),
    "capacitance": ("farad", "F"),
    "angle": ("radian", "rad"),
    "power": ("watt", "W"),
    "reactive_power": ("var", "var"),
    "apparent_power": ("volt_ampere", "VA"),
    "droop_m": ("radian / second / watt", "rad/s/W"),
    "droop_n": ("volt / var", "V/var"),
    "rate": ("1 / second", "1/s"),
    "time": ("second", "s"),
    "dimensionless": ("dimensionless", "-"),
}


# kind -> (smallest, largest) magnitude of a non-zero value, SI. Wide enough for every real LV
# microgrid and for sweeps far past it (a droop gain of 1e6 rad/s/W is swept in README), narrow
# enough that 1e-300 or 1e300 -- which overflow or underflow the eigenvalue problem into a zero or
# non-finite spectrum -- are refused with this range in the message.
RANGES: dict[str, tuple[float, float]] = {
    "voltage": (1e-3, 1e7),
    "angular_frequency": (1e-3, 1e8),
    "resistance": (1e-9, 1e9),
    "inductance": (1e-12, 1e4),
    "capacitance": (1e-15, 1e3),
    "angle": (1e-12, 10.0),
    "power": (1e-6, 1e12),
    "reactive_power": (1e-6, 1e12),
    "apparent_power": (1e-6, 1e12),
    "droop_m": (1e-12, 1e9),
    "droop_n": (1e-12, 1e9),
    "rate": (1e-9, 1e7),
    "time": (1e-9, 1e6),
    "dimensionless": (1e-12, 1e6),
}


def in_range(value: float, kind: str) -> float:
    """``value`` if it is finite and zero or within :data:`RANGES` in magnitude, else ``ValueError``."""
    if not math.isfinite(value):
        raise ValueError(f"must be a finite number, got {value!r}")
    lo, hi = RANGES.get(kind, (0.0, math.inf))      # a kind without a range: finite is enough
    if value != 0 and not lo <= abs(value) <= hi:
        unit = KINDS[kind][1]
        raise ValueError(f"{value:g} {unit} is outside the accepted magnitude {lo:g} .. {hi:g} {unit} "
                         "(or 0 where the field allows it)")
    return value


@lru_cache(maxsize=1)
def registry():
    import pint

    ureg = pint.UnitRegistry()
    # Reactive power: pint has no 'var'; it is dimensionally a volt-ampere.
    ureg.define("var = volt_ampere = VAr")
    return ureg


def to_si(value: object, kind: str) -> float:
    """Convert a number or a unit string to the SI value of ``kind``.

    Numbers are taken as SI already. For an angular frequency a frequency in
    hertz is turned into rad/s (``"60 Hz"`` -> 2*pi*60), because pint treats
    radians as dimensionless and would otherwise return 60.

    Raises
    ------
    ValueError
        With a message saying what unit was expected.
    """
    return in_range(_to_si(value, kind), kind)


def _expected(kind: str) -> str:
    unit = KINDS[kind][1]
    return "expected a number" + (f" in {unit}" if unit != "-" else "")


def _to_si(value: object, kind: str) -> float:
    if isinstance(value, bool):
        raise ValueError(f"{_expected(kind)}, got {value!r}")
    if isinstance(value, int | float):
        try:
            return float(value)
        except OverflowError:
            raise ValueError(f"{_expected(kind)}, got an integer of about "
                             f"{int(value.bit_length() * 0.30103)} digits") from None
    if not isinstance(value, str):
        from .errors import short_repr

        raise ValueError(f"{_expected(kind)}, got {type(value).__name__} {short_repr(value)}")
    text = value.strip()
    if len(text) > 200:
        raise ValueError(f"{_expected(kind)}, got a string of {len(text)} characters")
    try:
        return float(text)
    except ValueError:
        pass
    import pint

    ureg = registry()
    target, human = KINDS[kind]
    try:
        q = ureg.Quantity(text)
    except (pint.errors.PintError, SyntaxError, ValueError, TypeError, AttributeError) as exc:
        raise ValueError(f"cannot read {value!r} as a quantity in {human} ({exc})") from None
    if not isinstance(q, ureg.Quantity):  # plain number parsed by pint
        return float(q)
    try:
        if kind == "angular_frequency" and "radian" not in str(q.units):
            if q.check("[frequency]"):
                return float(2.0 * math.pi * q.to("hertz").magnitude)
        return float(q.to(target).magnitude)
    except pint.errors.DimensionalityError:
        raise ValueError(f"{value!r} is not a quantity of {kind.replace('_', ' ')} (expected {human})") from None
