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
    "dimensionless": ("dimensionless", "-"),
}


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
    if isinstance(value, bool):
        raise ValueError(f"expected a number in {KINDS[kind][1]}, got {value!r}")
    if isinstance(value, int | float):
        return float(value)
    if not isinstance(value, str):
        raise ValueError(f"expected a number in {KINDS[kind][1]}, got {value!r}")
    text = value.strip()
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
