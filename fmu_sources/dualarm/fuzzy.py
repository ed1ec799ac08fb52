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

How the trapezoid sums are computed: not point by point, but per range of grid indices. In the
index n of the grid y_n = y_min + n dy, set k is the triangle max(0, 1 - |n / m - k|) with
m = (n_grid - 1) / 4 grid steps per set spacing. Between the peaks of sets k and k + 1 only
those two are non-zero, and mu_out = max(min(a_k, mu_k), min(a_(k+1), mu_(k+1))) equals set
k's clipped function up to the crossing t* (t = n / m - k; t* = min(a_k, 1/2) if a_k <= a_(k+1),
else 1 - min(a_(k+1), 1/2)) and set k + 1's after it. So on its own index range [n_left,
n_right) between the crossings with its neighbours, mu_out is set k's rising side mu_k, the
level a_k, then its falling side mu_k again (each possibly empty), and the sums over the grid
are sums over at most three index ranges per active set::

    sum_n w_n mu_out(y_n) (1, y_n) = sum over active k of  [Q_k]_(n_left)^(n_rise)
        + a_k [Q]_(n_rise)^(n_fall) + [Q_k]_(n_fall)^(n_right)

with the prefix sums Q_k(n) = sum_(j<n) w_j mu_k(y_j) (1, y_j) and Q(n) = sum_(j<n) w_j (1, y_j)
of the trapezoid weights w (1/2 at both ends), tabulated once per universe with compensated
(Neumaier) summation, [Q]_a^b = Q(b) - Q(a), and the index boundaries n = ceil(m u) of the
breakpoints u = n / m: the crossings, k - 1 + a_k (n_rise) and k + 1 - a_k (n_fall). A grid
point on a breakpoint gets the same value from either side up to round-off (mu_out is
continuous). These are the grid values of the point-by-point
rule, grouped differently: equal up to round-off (a few ulps of the sums), at a cost independent
of n_grid.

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
    """(i, f): x lies between the peaks of sets i and i + 1, mu_i = 1 - f, mu_(i+1) = f.

    ValueError for a NaN x (which no set contains)."""
    if x != x:
        raise ValueError(f"fuzzy input {x!r} is not a number")
    if x < -x_range:
        x = -x_range
    elif x > x_range:
        x = x_range
    u = (x + x_range) * (2.0 / x_range)                              # in [0, 4]
    i = int(u)
    if i > 3:
        i = 3
    return i, u - i


def _ceil(x: float) -> int:
    """math.ceil(x) for the centroid's finite breakpoints (|x| < 2^31), in a form fuzzy.pxd
    types as C (int(x) truncates toward zero: the ceiling for x <= 0, the floor for x > 0)."""
    n = int(x)
    return n + 1 if n < x else n


def _prefix_sums(values) -> list:
    """[0, v0, v0 + v1, ...] (len(values) + 1 entries), each within about one ulp of the exact
    partial sum (Neumaier's compensated summation)."""
    out = [0.0]
    total = compensation = 0.0
    for v in values:
        t = total + v
        if abs(total) >= abs(v):
            compensation += (total - t) + v
        else:
            compensation += (v - t) + total
        total = t
        out.append(total + compensation)
    return out


class _Universe:
    """One output universe: its grid and the prefix sums of the centroid's trapezoid sums."""

    def __init__(self, y_min: float, y_max: float, n: int) -> None:
        y = np.linspace(y_min, y_max, n)
        w = np.ones(n)                   # trapezoid weights (the common factor dy cancels)
        w[0] = w[-1] = 0.5
        self.grid = y
        self.m = (n - 1) / 4.0           # grid steps per set spacing
        self.n = n
        # Q(n) = sum_(j<n) w_j (1, y_j) and Q_k(n) = sum_(j<n) w_j mu_k(y_j) (1, y_j), k = VS..VB
        self.q0, self.q1 = _prefix_sums(w.tolist()), _prefix_sums((w * y).tolist())
        mf = output_memberships(y, y_min, y_max)
        self.qk0 = [_prefix_sums((w * mf[k]).tolist()) for k in range(5)]
        self.qk1 = [_prefix_sums((w * y * mf[k]).tolist()) for k in range(5)]

    def centroid(self, levels: list) -> float:
        """Trapezoidal centroid of mu_out = max_k min(levels[k], mu_k), in y's unit.

        levels : the five aggregated strengths a_VS .. a_VB, each in [0, 1], not all zero.
        """
        return _centroid(levels, self.m, self.n, self.q0, self.q1, self.qk0, self.qk1)


def _centroid(levels: list, m: float, n: int, q0: list, q1: list, qk0: list,
              qk1: list) -> float:
    """``_Universe.centroid`` on the universe's tables: m grid steps per set spacing, n grid
    points, the prefix sums Q (q0, q1) and Q_k (qk0[k], qk1[k]) (a function, so that
    fuzzy.pxd can type it)."""
    s0 = s1 = 0.0
    n_left = 0                           # first index of set k's range
    for k in range(5):
        a = levels[k]
        if k < 4:
            b = levels[k + 1]
            if a == 0.0 and b == 0.0:
                continue                 # neither set covers any of this stretch
            # The crossing t* with set k + 1 ends set k's range (module docstring).
            if a <= b:
                t = a if a < 0.5 else 0.5
            else:
                t = 0.5 if b > 0.5 else 1.0 - b
            n_right = _ceil(m * (k + t))
        else:
            n_right = n
        if a > 0.0:
            # The rising side up to n / m = k - 1 + a, the level a, the falling side from
            # n / m = k + 1 - a on.
            n_rise = _ceil(m * (k - 1 + a))
            if n_rise < n_left:
                n_rise = n_left
            n_fall = _ceil(m * (k + 1 - a))
            if n_fall > n_right:
                n_fall = n_right
            p0, p1 = qk0[k], qk1[k]
            s0 += (p0[n_rise] - p0[n_left]) + (p0[n_right] - p0[n_fall]) + a * (
                q0[n_fall] - q0[n_rise])
            s1 += (p1[n_rise] - p1[n_left]) + (p1[n_right] - p1[n_fall]) + a * (
                q1[n_fall] - q1[n_rise])
        n_left = n_right
    return s1 / s0


class FuzzyGainModifier:
    """Mamdani modifier (e, de/dt) -> (c1, c2), centroids by the trapezoidal rule on a fixed
    output grid (summed per index range from prefix sums, see the module docstring).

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
        self._universes = (_Universe(*self.c1_range, n), _Universe(*self.c2_range, n))
        # The grids the trapezoidal rule is defined on, shape (2, n_grid).
        self.grids = np.stack([u.grid for u in self._universes])
        # Consequent set indices of c1 and of c2 per rule (i, j), at 5 i + j.
        self._sets1 = tuple(OUTPUT_SETS.index(c1) for row in RULES for c1, _ in row)
        self._sets2 = tuple(OUTPUT_SETS.index(c2) for row in RULES for _, c2 in row)

    def activations(self, e: float, ed: float) -> np.ndarray:
        """Aggregated firing strength a_k of each output set, shape (5, 2): rows VS..VB,
        columns c1, c2.

        Inputs are clipped to their universes. Only the (at most four) active rules are visited.
        """
        return np.array(self._fire(e, ed)).T.copy()

    def _fire(self, e: float, ed: float) -> tuple[list, list]:
        """(a_VS..a_VB of c1, a_VS..a_VB of c2), two lists of five floats."""
        return _fire(e, ed, self.e_range, self.ed_range, self._sets1, self._sets2)

    def gains(self, e: float, ed: float) -> tuple[float, float]:
        """Defuzzified (c1 [1/s], c2 [N m]) for e [rad] and de/dt [rad/s].

        Non-finite inputs are the caller's to reject (the controllers validate their inputs).
        At least one rule fires with strength >= 1/2 (each input has a set with membership
        >= 1/2), so the centroid's denominator is never zero.
        """
        levels1, levels2 = _fire(e, ed, self.e_range, self.ed_range, self._sets1, self._sets2)
        u1, u2 = self._universes
        return (_centroid(levels1, u1.m, u1.n, u1.q0, u1.q1, u1.qk0, u1.qk1),
                _centroid(levels2, u2.m, u2.n, u2.q0, u2.q1, u2.qk0, u2.qk1))


def _fire(e: float, ed: float, e_range: float, ed_range: float, sets1: tuple,
          sets2: tuple) -> tuple[list, list]:
    """``FuzzyGainModifier._fire``: the levels a_VS..a_VB of c1 and of c2 (two lists of five
    floats) for the inputs e, ed with their ranges and the consequents sets1[5 i + j],
    sets2[5 i + j] of rule (i, j)."""
    levels1 = [0.0] * 5
    levels2 = [0.0] * 5
    i, fi = _locate(e, e_range)
    j, fj = _locate(ed, ed_range)
    gi, gj = 1.0 - fi, 1.0 - fj
    r = 5 * i + j
    # The four rules (i or i + 1, j or j + 1), strength w = min(mu_e, mu_de); a rule with
    # w = 0 changes nothing (the levels start at 0).
    _aggregate(levels1, levels2, sets1[r], sets2[r], gi if gi < gj else gj)
    _aggregate(levels1, levels2, sets1[r + 1], sets2[r + 1], gi if gi < fj else fj)
    _aggregate(levels1, levels2, sets1[r + 5], sets2[r + 5], fi if fi < gj else gj)
    _aggregate(levels1, levels2, sets1[r + 6], sets2[r + 6], fi if fi < fj else fj)
    return levels1, levels2


def _aggregate(levels1: list, levels2: list, k1: int, k2: int, w: float) -> None:
    """Max aggregation of one rule of strength w into the levels of its consequents k1, k2."""
    if w > levels1[k1]:
        levels1[k1] = w
    if w > levels2[k2]:
        levels2[k2] = w
