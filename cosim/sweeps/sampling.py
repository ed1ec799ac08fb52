"""How a sweep draws its random axes (docs/sweeps.md, "Sampling"): ``sampling = "random"``
(the default: numpy's generator per sample, cosim.sweeps.spec), ``"lhs"`` (a Latin hypercube)
or ``"sobol"`` (a scrambled Sobol' sequence), both scipy.stats.qmc's.

A design is drawn per grid point g: ``unit_design(kind, seed, g, n, d)`` is an (n, d) array in
the open unit cube, row k the unit coordinates of draw k, column i those of the i-th random
axis in spec order, from ``numpy.random.default_rng([seed, g])`` (so a sample depends on the
seed, its grid point, its index and the number of draws n, never on the executor). ``from_unit``
maps one coordinate u to an axis's value by its inverse CDF:

- ``uniform(lo, hi)``: lo + u (hi - lo); of an Integer variable, the k-th of the m whole numbers
  of [lo, hi], k = floor(u m);
- ``relative(r)``: the factor 1 + (2u - 1) r;
- ``normal(mu, sigma)``: mu + sigma Phi^-1(u) (scipy.stats.norm.ppf);
- ``choice([v1, ..., vm])``: v_k, k = floor(u m).

The Latin hypercube puts exactly one of the n draws in each of the n equal slices of every
axis (stratification); Sobol' points fill the cube more evenly than random ones and are best
with n a power of two (scipy warns otherwise).
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np
from scipy.stats import norm, qmc

SAMPLINGS = ("random", "lhs", "sobol")
#: u is kept within [TINY, 1 - TINY]: normal's inverse CDF is finite there.
_TINY = 2.0 ** -53

__all__ = ["SAMPLINGS", "unit_design", "from_unit"]


def unit_design(kind: str, seed: int, grid_point: int, n: int, d: int) -> np.ndarray:
    """The (n, d) unit design of grid point ``grid_point`` (module docstring)."""
    rng = np.random.default_rng([seed, grid_point])
    if d == 0:
        return np.zeros((n, 0))
    if kind == "lhs":
        engine = qmc.LatinHypercube(d, rng=rng) if _has_rng(qmc.LatinHypercube) else \
            qmc.LatinHypercube(d, seed=rng)
    elif kind == "sobol":
        engine = qmc.Sobol(d, scramble=True, rng=rng) if _has_rng(qmc.Sobol) else \
            qmc.Sobol(d, scramble=True, seed=rng)
    else:
        raise ValueError(f"sampling {kind!r} has no unit design (one of lhs, sobol)")
    with np.errstate(all="ignore"):
        import warnings
        with warnings.catch_warnings():     # Sobol's "balance properties" note for n != 2^k
            warnings.simplefilter("ignore", UserWarning)
            return np.clip(engine.random(n), _TINY, 1.0 - _TINY)


def _has_rng(cls) -> bool:
    """scipy >= 1.15 names the generator ``rng``; older ones ``seed``."""
    import inspect
    return "rng" in inspect.signature(cls).parameters


def from_unit(axis, u: float, integer: bool = False) -> Any:
    """The value of ``axis`` (a cosim.sweeps.spec.Axis) at unit coordinate ``u``; relative
    gives the factor, as ``Axis.draw`` does."""
    a, u = axis.args, float(u)
    if axis.kind == "choice":
        return a[0][min(int(u * len(a[0])), len(a[0]) - 1)]
    if axis.kind == "normal":
        return float(a[0] + a[1] * norm.ppf(u))
    if axis.kind == "relative":
        return 1.0 + (2.0 * u - 1.0) * a[0]
    if integer:
        lo, hi = math.ceil(a[0]), math.floor(a[1])
        return int(lo + min(int(u * (hi - lo + 1)), hi - lo))
    return float(a[0] + u * (a[1] - a[0]))
