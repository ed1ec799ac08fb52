"""Mamdani fuzzy gain modifier of the FNN-BSMC (spec section 7; the paper's Table 1, Figs 5, 6).

Inputs: e = q1 - q1_ref on [-e_range, e_range] [rad] and de/dt on [-ed_range, ed_range] [rad/s];
inputs outside their universe are clipped to it. Each input has five triangular sets NB NS ZE
PS PB, evenly spaced with peaks at -r, -r/2, 0, r/2, r and half-width r/2; NB and PB are
shoulders (NB = 1 for e <= -r, PB = 1 for e >= r). Because the sets form a partition of unity,
at most two sets of each input (so at most four rules) are active at a time.

Outputs: c1 on [c1_min, c1_max] [1/s] and c2 on [c2_min, c2_max] [N m], each with five
triangles VS S M B VB, peaks at y_k = y_min + k (y_max - y_min)/4 (k = 0..4), half-width one
spacing (VS and VB are therefore half triangles inside the universe).

Inference, per output::

    w_ij      = min(mu_i(e), mu_j(de))                      firing strength (AND = min)
    a_k       = max over rules (i, j) with consequent k of w_ij    (max aggregation)
    mu_out(y) = max_k min(a_k, mu_k(y))                     (min implication = clip, max)
    c         = int y mu_out(y) dy / int mu_out(y) dy       (centroid)

The integrals use the trapezoidal rule on a fixed grid of ``n_grid`` points per output universe
(the grid contains the set vertices when n_grid - 1 is a multiple of 4). The discretisation
error of the centroid is O(dy^2): mu_out is piecewise linear, and only the kinks of the clipping
between grid points and the curvature of y mu_out(y) are not integrated exactly.

Rule table (rows e, columns de, entries (c1, c2)):

    e \\ de   NB      NS      ZE      PS      PB
    NB      VB,VB   VB,VB   B,B     M,M     M,S
    NS      VB,VB   B,B     M,M     M,S     S,S
    ZE      B,B     M,M     M,VS    M,M     B,B
    PS      S,S     M,S     M,M     B,B     VB,VB
    PB      M,S     M,M     B,B     VB,VB   VB,VB
"""

from __future__ import annotations

import numpy as np

from .errors import ParameterError

INPUT_SETS = ("NB", "NS", "ZE", "PS", "PB")
OUTPUT_SETS = ("VS", "S", "M", "B", "VB")

#: RULES[i][j] = (c1 set, c2 set) for e in INPUT_SETS[i], de in INPUT_SETS[j] (spec section 7).
RULES = (
    (("VB", "VB"), ("VB", "VB"), ("B", "B"), ("M", "M"), ("M", "S")),
    (("VB", "VB"), ("B", "B"), ("M", "M"), ("M", "S"), ("S", "S")),
    (("B", "B"), ("M", "M"), ("M", "VS"), ("M", "M"), ("B", "B")),
    (("S", "S"), ("M", "S"), ("M", "M"), ("B", "B"), ("VB", "VB")),
    (("M", "S"), ("M", "M"), ("B", "B"), ("VB", "VB"), ("VB", "VB")),
)


def output_memberships(y: np.ndarray, y_min: float, y_max: float) -> np.ndarray:
    """Membership of the five output sets VS..VB on the points ``y``, shape (5, len(y))."""
    spacing = (y_max - y_min) / 4.0
    peaks = y_min + spacing * np.arange(5)
    return np.clip(1.0 - np.abs(y[None, :] - peaks[:, None]) / spacing, 0.0, 1.0)


def input_memberships(x: float, x_range: float) -> np.ndarray:
    """Membership of the five input sets NB..PB at ``x`` (clipped to the universe), shape (5,)."""
    mu = np.zeros(5)
    i, f = _locate(x, x_range)
    mu[i] = 1.0 - f
    mu[i + 1] = f
    return mu


def _locate(x: float, x_range: float) -> tuple[int, float]:
    """(i, f): x lies between the peaks of sets i and i + 1, mu_i = 1 - f, mu_(i+1) = f."""
    u = (min(max(x, -x_range), x_range) + x_range) * (2.0 / x_range)   # in [0, 4]
    i = min(int(u), 3)
    return i, u - i


class FuzzyGainModifier:
    """Mamdani modifier (e, de/dt) -> (c1, c2), vectorised over a fixed output grid.

    Parameters
    ----------
    params : any object with ``e_range`` [rad], ``ed_range`` [rad/s], ``c1_min``, ``c1_max``
        [1/s], ``c2_min``, ``c2_max`` [N m] (an ``FnnBsmcParams``).
    n_grid : number of grid points per output universe (>= 5).
    """

    def __init__(self, params, n_grid: int = 1001) -> None:
        if int(n_grid) != n_grid or n_grid < 5:
            raise ParameterError(f"n_grid={n_grid!r} is invalid: expected an integer >= 5")
        self.e_range = float(params.e_range)
        self.ed_range = float(params.ed_range)
        self.c1_range = (float(params.c1_min), float(params.c1_max))
        self.c2_range = (float(params.c2_min), float(params.c2_max))
        n = int(n_grid)
        y1 = np.linspace(*self.c1_range, n)
        y2 = np.linspace(*self.c2_range, n)
        self.grids = np.stack([y1, y2])                                   # (2, n)
        # _mf[k, o] = membership of set k (VS..VB) of output o (c1, c2) on that output's grid.
        self._mf = np.stack([output_memberships(y1, *self.c1_range),
                             output_memberships(y2, *self.c2_range)], axis=1)  # (5, 2, n)
        # Trapezoidal weights w (the common factor dy cancels in the centroid ratio); one
        # matmul agg @ _quad gives [sum w mu1, sum w y1 mu1, sum w mu2, sum w y2 mu2].
        w = np.ones(n)
        w[0] = w[-1] = 0.5
        self._quad = np.stack([w, w * y1, w, w * y2], axis=1)             # (n, 4)
        # Consequent set indices (c1, c2) per rule (i, j).
        self._consequents = [[(OUTPUT_SETS.index(c1), OUTPUT_SETS.index(c2))
                              for c1, c2 in row] for row in RULES]
        self._levels = np.zeros((5, 2, 1))
        self._clipped = np.empty_like(self._mf)

    def activations(self, e: float, ed: float) -> np.ndarray:
        """Aggregated firing strength a_k of each output set, shape (5, 2): rows VS..VB,
        columns c1, c2.

        Inputs are clipped to their universes. Only the (at most four) active rules are visited.
        """
        return self._fire(e, ed)[:, :, 0].copy()

    def _fire(self, e: float, ed: float) -> np.ndarray:
        levels = self._levels
        levels[:] = 0.0
        i, fi = _locate(e, self.e_range)
        j, fj = _locate(ed, self.ed_range)
        for ii, mi in ((i, 1.0 - fi), (i + 1, fi)):
            if mi <= 0.0:
                continue
            row = self._consequents[ii]
            for jj, mj in ((j, 1.0 - fj), (j + 1, fj)):
                w = mi if mi < mj else mj
                if w <= 0.0:
                    continue
                k1, k2 = row[jj]
                if w > levels[k1, 0, 0]:
                    levels[k1, 0, 0] = w
                if w > levels[k2, 1, 0]:
                    levels[k2, 1, 0] = w
        return levels

    def gains(self, e: float, ed: float) -> tuple[float, float]:
        """Defuzzified (c1 [1/s], c2 [N m]) for e [rad] and de/dt [rad/s].

        Non-finite inputs are the caller's to reject (the controllers validate their inputs).
        At least one rule fires with strength >= 1/2 (each input has a set with membership
        >= 1/2), so the centroid's denominator is never zero.
        """
        clipped = np.minimum(self._mf, self._fire(e, ed), out=self._clipped)
        agg = clipped.max(axis=0)                                         # (2, n)
        r = agg @ self._quad                                              # (2, 4)
        return float(r[0, 1] / r[0, 0]), float(r[1, 3] / r[1, 2])
