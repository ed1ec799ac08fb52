"""Conversion of joint vectors to the Python floats the float-based hot paths work on."""

from __future__ import annotations

import numpy as np

_FLOAT64 = np.dtype(np.float64)


def four_floats(x) -> list:
    """The four entries of a joint vector, a (4,) array or sequence, as a list of Python floats
    (numpy's conversion rules); ValueError "expected a 4-vector, got shape ..." otherwise."""
    if type(x) is np.ndarray and x.dtype is _FLOAT64 and x.shape == (4,):
        return x.tolist()
    a = np.asarray(x, dtype=float)
    if a.shape != (4,):
        raise ValueError(f"expected a 4-vector, got shape {a.shape}")
    return a.tolist()
