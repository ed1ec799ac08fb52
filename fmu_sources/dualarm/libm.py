"""The C library's functions that the typed modules call: ``sin``, ``cos``, ``tanh``, ``exp``,
``sqrt``, ``atan2`` and ``isfinite``, as the ``math`` module has them.

A module whose ``.pxd`` types its hot path imports them with ``from .libm import *``. On the
pure path they are then ``math``'s. In the compiled build the module's ``.pxd`` cimports
the C twins declared in ``libm.pxd`` under the same names: inline C functions that call the
same C library function that ``math`` calls (so the doubles are the same) and raise ``math``'s
``ValueError("math domain error")`` where ``math`` raises it (sin and cos of an infinity, the
square root of a negative number; ``OverflowError("math range error")`` for an ``exp`` beyond the
largest double), so that errors are the same too. A call of ``math.sin``
from compiled code boxes the argument, looks the name up and calls through Python. The import
is a star import because Cython refuses a named Python import of a name its ``.pxd`` declares.
"""

from __future__ import annotations

from math import atan2, cos, exp, isfinite, sin, sqrt, tanh

__all__ = ["atan2", "cos", "exp", "isfinite", "sin", "sqrt", "tanh"]
