"""FMI 3.0 unit definitions (pythonfmu3's ``Unit``) of the interface's unit strings.

The exponents are ``dualarm_fmi_core.units``' (the FMI 2.0 glue writes the same definitions).
"""

from __future__ import annotations

from pythonfmu3 import Unit

from dualarm_fmi_core.units import exponents


def unit_definition(unit: str) -> Unit | None:
    """The pythonfmu3 ``Unit`` of ``unit``, or None when it is not a unit expression."""
    powers = exponents(unit)
    return None if powers is None else Unit(unit, **powers)
