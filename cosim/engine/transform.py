"""What a connection does to a value on its way (SSP 1.0's order), written once.

A unit is defined by value_SI = f * value + o. ``converted`` takes a value from the source's
unit (f_s, o_s) to the destination's (f_d, o_d): ((f_s x + o_s) - o_d) / f_d; ``linear`` then
applies ``ssc:LinearTransformation``, factor x + offset. Both work on a float or on a numpy
array alike, with the same operations in the same order, so the master's arrays and a single
value (Connection.value, the SSP reader's parameter values) give the same doubles.
"""

from __future__ import annotations


def converted(x, f_s, o_s, f_d, o_d):
    """``x`` in the destination's unit: ((f_s x + o_s) - o_d) / f_d."""
    return (x * f_s + o_s - o_d) / f_d


def linear(x, factor, offset):
    """``x`` through the linear transformation: factor x + offset."""
    return x * factor + offset


def transformed(x: float, conversion: tuple | None, factor: float = 1.0,
                offset: float = 0.0) -> float:
    """One value through a connection: the unit conversion (f_s, o_s, f_d, o_d) if any, then
    the linear transformation unless it is the identity (so that an untransformed value,
    -0.0 included, arrives unchanged)."""
    if conversion is not None:
        x = converted(x, *conversion)
    if factor != 1.0 or offset != 0.0:
        x = linear(x, factor, offset)
    return x
