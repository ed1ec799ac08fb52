"""The grip of the load: grasp forces, slip margins, and the closed-form solve of the implicit
grasp equation (spec section 3; the paper's eqs 2-8).

Grasp forces, eqs (2)-(8) merged into one formula (a_m = (ax, ay) the load acceleration,
m the load mass, mu the grip friction coefficient)::

    F_min = (1/mu) sqrt((m ay / 2)^2 + (m g / 2)^2)
    F1 = F_min + m max(-ax, 0)     F2 = F_min + m max(ax, 0)     F_s1y = F_s2y = m ay / 2

so that m ax = F2 - F1 (eq. 2) and m ay = F_s1y + F_s2y (eq. 3). Slip margins, eqs (5)-(6):
``mu F_i - sqrt(F_siy^2 + (m g / 2)^2)``, which must stay >= 0 (it is 0 by construction on the
side that does not accelerate the load).

The implicit grasp equation. F depends on the joint accelerations through the load acceleration
a_m, so the forward dynamics (``dynamics``) reduce eq. (9) to two equations in a = a_m::

    g(a) = a - a0 - 0.5 W_a (F1, -F_sy) - 0.5 W_b (-F2, -F_sy) = 0,   a0 = a_m(qdd0),

with qdd0 the load-free accelerations and W_a = J_a M_a^-1 J_a^T, W_b = J_b M_b^-1 J_b^T.
``solve_grasp`` solves these two equations in closed form: on each branch of the kink (ax >= 0:
F1 = F_min, F2 = F_min + m ax; ax < 0: F1 = F_min - m ax, F2 = F_min) the x equation is linear
in ax, and eliminating ax leaves

    A ay - B = c sqrt(ay^2 + g^2)        (F_min = (m / 2 mu) sqrt(ay^2 + g^2))

whose squared form is a quadratic in ay; the root with the sign of c is the solution. When
A > |c| (the usual case) there is exactly one; otherwise there may be none (DivergenceError "no
solution": the grip force grows with |ay| faster than the arms can follow) or two, of which the
one nearest to the warm start is taken. The branch tried first is the warm start's (the sign of
its ax); the other is tried when the first one's ax has the wrong sign. This gives the same
solution as Newton's method on qdd with the Jacobian M - P (dF/da) (da_m/dqdd) (used before, at
1e-12 relative tolerance and 1-6 iterations), without iterating. Plain fixed-point iteration on
qdd diverges for load masses above about 0.65 kg with the nominal parameters (the load's
inertia fed back through W has a loop gain above 1).

``solve_grasp`` is on the plant's hot path (``dynamics.forward_dynamics_values``): plain floats
and scalar ``math``.
"""

from __future__ import annotations

import math
from typing import Sequence

import numpy as np

from .errors import DivergenceError
from .libm import *  # noqa: F403 - the C library's functions (libm.py)


def grasp_forces(a_m, load_mass: float, p) -> np.ndarray:
    """Grasp forces F = [F1, F_s1y, F2, F_s2y], shape (4,) [N], from a_m = (ax, ay) [m/s^2]."""
    return np.array(grasp_force_values(float(a_m[0]), float(a_m[1]), float(load_mass),
                                       float(p.mu), float(p.g)))


def grasp_force_values(ax: float, ay: float, m: float, mu: float, g: float) -> tuple:
    """``grasp_forces`` on floats: (F1, F_s1y, F2, F_s2y) [N] for a_m = (ax, ay) [m/s^2], load
    mass m [kg], friction coefficient mu [1] and gravity g [m/s^2]."""
    # F_min = (1/mu) sqrt((m ay / 2)^2 + (m g / 2)^2), in the form solve_grasp uses
    fmin = (0.5 * m / mu) * math.sqrt(ay * ay + g * g)
    fs = 0.5 * m * ay
    return (fmin + m * max(-ax, 0.0), fs, fmin + m * max(ax, 0.0), fs)


def grasp_force_jacobian(a_m, load_mass: float, p) -> np.ndarray:
    """dF/da_m, shape (4, 2) [kg]. At ax = 0 (the kink) the ax >= 0 branch, eq. (7), is used."""
    ax, ay = float(a_m[0]), float(a_m[1])
    m = float(load_mass)
    dmin = _dfmin_day(ay, m, float(p.mu), float(p.g))
    return np.array([[-m if ax < 0.0 else 0.0, dmin],
                     [0.0, 0.5 * m],
                     [m if ax >= 0.0 else 0.0, dmin],
                     [0.0, 0.5 * m]])


def _dfmin_day(ay: float, m: float, mu: float, g: float) -> float:
    root = math.sqrt(ay * ay + g * g)
    return (0.5 * m / mu) * ay / root if root > 0.0 else 0.0


def slip_margins(F, load_mass: float, p) -> np.ndarray:
    """Slip margins mu F_i - sqrt(F_siy^2 + (m g / 2)^2), shape (2,) [N], eqs (5)-(6)."""
    return np.array(slip_margin_values([float(f) for f in F], float(load_mass), float(p.mu),
                                       float(p.g)))


def slip_margin_values(F: Sequence[float], m: float, mu: float, g: float) -> list:
    """``slip_margins`` on floats: [hand 1, hand 2] [N] for F = (F1, F_s1y, F2, F_s2y) [N],
    load mass m [kg], friction coefficient mu [1] and gravity g [m/s^2]."""
    w2 = (0.5 * m * g) ** 2
    return [mu * F[0] - math.sqrt(F[1] * F[1] + w2), mu * F[2] - math.sqrt(F[3] * F[3] + w2)]


def solve_grasp(a0x: float, a0y: float, gx: float, gy: float, wa11: float, wa12: float,
                wa22: float, wb11: float, wb12: float, wb22: float, m: float, mu: float,
                grav: float) -> tuple[float, float, float, int]:
    """Solve g(a) = 0 (module docstring) in closed form: (F1, F_sy, F2, branches tried).

    (a0x, a0y) is a_m of the load-free accelerations, (wa11, wa12, wa22) and (wb11, wb12, wb22)
    the symmetric W_a, W_b; m, mu, grav as in ``grasp_force_values``.

    (gx, gy) is the warm start: its ax picks the branch tried first, and its ay the root where
    a branch has two. The forces are those of ``grasp_force_values`` at the solution, computed here
    from its intermediate terms (the hot path).
    """
    half_m = 0.5 * m
    # x equation: D ax = a0x + 0.5 dx F_min - 0.5 sx F_sy;  y: ay = a0y + 0.5 dy F_min
    # - 0.5 sy F_sy - 0.5 m wy ax, with (D, wy) of the branch, F_sy = m ay / 2.
    dx, sx = wa11 - wb11, wa12 + wb12
    dy, sy = wa12 - wb12, wa22 + wb22
    kf = half_m / mu                                   # F_min = kf sqrt(ay^2 + g^2)
    g2 = grav * grav
    positive = gx >= 0.0
    for n in (1, 2):
        wx, wy = (wb11, wb12) if positive else (wa11, wa12)
        d = 1.0 + half_m * wx
        e = half_m * wy / d
        # A ay - B = c sqrt(ay^2 + g^2)
        A = 1.0 + 0.5 * half_m * (sy - e * sx)
        B = a0y - e * a0x
        c = 0.5 * kf * (dy - e * dx)
        root = grasp_root(A, B, c, g2, gy)
        if root is not None:
            ay = root
            fmin = kf * sqrt(ay * ay + g2)
            fs = half_m * ay
            ax = (a0x + 0.5 * dx * fmin - 0.5 * sx * fs) / d
            if (ax >= 0.0) == positive:
                if not isfinite(ax + ay):
                    break
                # grasp_force_values: F1 = F_min + m max(-ax, 0), F2 = F_min + m max(ax, 0)
                if positive:
                    return fmin, fs, fmin + m * ax, n
                return fmin - m * ax, fs, fmin, n
        positive = not positive
    if not all(map(math.isfinite, (a0x, a0y, gx, gy, wa11, wa12, wa22, wb11, wb12, wb22))):
        raise DivergenceError(
            f"forward dynamics: non-finite load acceleration terms (a0 = ({a0x!r}, {a0y!r}) "
            f"m/s^2) with load mass {m!r} kg")
    raise DivergenceError(
        f"forward dynamics: eq. (9) has no solution here (load mass {m!r} kg): the grip force "
        f"grows with |ay| faster than the arms can follow (loop gain above 1)")


def grasp_root(A: float, B: float, c: float, g2: float, near: float) -> float | None:
    """The ay with A ay - B = c sqrt(ay^2 + g2) nearest to ``near``, or None if there is none.

    Squared: (A^2 - c^2) ay^2 - 2 A B ay + B^2 - c^2 g2 = 0; a root is valid when A ay - B has
    the sign of c. For A > |c| the left side minus the right is increasing in ay: one root,
    ay = (A B + c S) / (A^2 - c^2) with S = sqrt(B^2 + g2 (A^2 - c^2)), computed in the form
    without cancellation.
    """
    if c == 0.0:
        return B / A if A != 0.0 else None
    q2 = A * A - c * c
    if A > 0.0 and q2 > 0.0:
        S = sqrt(B * B + g2 * q2)
        if (A * B >= 0.0) == (c > 0.0):
            return (A * B + c * S) / q2
        return (B * B - c * c * g2) / (A * B - c * S)
    # The general case: zero, one or two valid roots (rare; not reached by the default runs).
    roots = []
    if q2 == 0.0:
        if A * B != 0.0:
            roots.append((B * B - c * c * g2) / (2.0 * A * B))
    else:
        disc = c * c * (B * B + g2 * q2)
        if disc >= 0.0:
            S = sqrt(disc)
            roots += [(A * B + S) / q2, (A * B - S) / q2]
    valid = [r for r in roots if (A * r - B) * c >= 0.0 and isfinite(r)]
    if not valid:
        return None
    best = valid[0]                     # the first of the nearest, as min(..., key=) gives
    for r in valid[1:]:
        if abs(r - near) < abs(best - near):
            best = r
    return best
