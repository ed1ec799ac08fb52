"""The SI exponents of the interface's unit strings ("N m s/rad", "kg m2", "1/s2"), for the
UnitDefinitions of both FMI versions (FMI 2.0 and 3.0 both count rad as a base unit).

A unit string is a product of symbols with optional integer powers ("m2"), a "/" starting the
denominator. Each symbol is an SI base unit, rad, or N, Hz. A
string that is not of this form (a parameter that lists several units, "rad, rad/s, rad/s2")
gets no unit attribute: its description still says it.
"""

from __future__ import annotations

import re

_BASE = ("kg", "m", "s", "A", "K", "mol", "cd", "rad")
_DERIVED = {"N": {"kg": 1, "m": 1, "s": -2}, "Hz": {"s": -1}}
_TOKEN = re.compile(r"([A-Za-z]+)(-?\d+)?")


def exponents(unit: str) -> dict | None:
    """{base unit: power} of ``unit`` ({} for "1"), None when it is not a unit expression."""
    numerator, _, denominator = unit.partition("/")
    powers: dict = {}
    for part, sign in ((numerator, 1), (denominator, -1)):
        for token in part.split():
            if token == "1":
                continue
            m = _TOKEN.fullmatch(token)
            if m is None:
                return None
            symbol, power = m.group(1), sign * int(m.group(2) or 1)
            if symbol in _BASE:
                powers[symbol] = powers.get(symbol, 0) + power
            elif symbol in _DERIVED:
                for base, p in _DERIVED[symbol].items():
                    powers[base] = powers.get(base, 0) + power * p
            else:
                return None
    return {k: v for k, v in powers.items() if v}


def unit_of(description: str) -> str | None:
    """The unit in brackets at the end of a description ("joint angle [rad]" -> "rad")."""
    m = re.search(r"\[([^\[\]]*)\]\s*$", description)
    return m.group(1) if m else None
