"""Dynamics of the dual-arm robot holding a load (spec sections 2-3; the paper's eqs 2-9).

Equation of motion, eq. (9) corrected::

    M(q) qdd + C(q, qd) + beta qd = tau + P(q) F - tau_dist          G(q) = 0 (horizontal plane)

Inertia constants (links 1, 2 = arm 1; links 3, 4 = arm 2; k_i joint to centre of mass)::

    A1 = m1 k1^2 + m2 l1^2 + I1    A2 = m2 k2^2 + I2    A3 = m2 l1 k2
    A4 = m3 k3^2 + m4 l3^2 + I3    A5 = m4 k4^2 + I4    A6 = m4 l3 k4

M is block diagonal with 2x2 blocks::

    m11 = A1 + A2 + 2 A3 c2   m12 = m21 = A2 + A3 c2   m22 = A2
    m33 = A4 + A5 + 2 A6 c4   m34 = m43 = A5 + A6 c4   m44 = A5

Coriolis/centrifugal vector (no friction in it)::

    C1 = -A3 s2 (2 qd1 qd2 + qd2^2)   C2 = A3 s2 qd1^2
    C3 = -A6 s4 (2 qd3 qd4 + qd4^2)   C4 = A6 s4 qd3^2

Viscous friction beta qd = (b1 qd1, ..., b4 qd4), once.

External joint torque tau_ext = P(q) F with F = [F1, F_s1y, F2, F_s2y] and the hand Jacobians
J_a = d(hand 1)/d(q1, q2), J_b = d(hand 2)/d(q3, q4) (see kinematics)::

    P F = [J_a^T (F1, -F_s1y);  J_b^T (-F2, -F_s2y)]

P is the paper's listed 4x4 matrix "J" itself (it maps F to torques directly, not via a
transpose): the load pushes hand 1 to +x and hand 2 to -x, and the grip friction loads both
hands by -F_sy.

Grasp forces, eqs (2)-(8) merged into one formula (a_m = (ax, ay) the load acceleration,
m the load mass, mu the grip friction coefficient)::

    F_min = (1/mu) sqrt((m ay / 2)^2 + (m g / 2)^2)
    F1 = F_min + m max(-ax, 0)     F2 = F_min + m max(ax, 0)     F_s1y = F_s2y = m ay / 2

so that m ax = F2 - F1 (eq. 2) and m ay = F_s1y + F_s2y (eq. 3). Slip margins, eqs (5)-(6):
``mu F_i - sqrt(F_siy^2 + (m g / 2)^2)``, which must stay >= 0 (it is 0 by construction on the
side that does not accelerate the load).

The implicit plant. The arms are not constrained to each other, so a_m is defined as the mean
of the hands' accelerations, a_m = 0.5 [(J_a qdd_a + dJ_a qd_a) + (J_b qdd_b + dJ_b qd_b)].
F depends on qdd through a_m, which makes eq. (9) implicit in qdd. It is solved by Newton's
method on qdd with the Jacobian M - P (dF/da) (da_m/dqdd). The Newton step is computed in the
reduced (Schur-complement) form: with qdd0 = M^-1 (tau - C - beta qd - tau_dist) the load-free
solution and W_a = J_a M_a^-1 J_a^T, W_b = J_b M_b^-1 J_b^T (inverse operational-space
inertias), eq. (9) is equivalent to the two equations

    g(a) = a - a0 - 0.5 W_a (F1, -F_sy) - 0.5 W_b (-F2, -F_sy) = 0,   a0 = a_m(qdd0),

and Newton on g from a_m(qdd_guess) produces exactly the iterates of Newton on qdd (a_m is
affine in qdd), at the cost of 2x2 instead of 4x4 solves. Plain fixed-point iteration on
qdd diverges for load masses above about 0.65 kg with the nominal parameters (the load's
inertia fed back through W has a loop gain above 1), so it is not used.

Paper-literal variant (``RobotParams(paper_literal=True)``), for comparison only: the paper's
M omits m12 = m21 (it does list m34 = m43 = A5 + A6 c4, which is kept), its Coriolis terms lack
the factor 2 (C1 = -A3 s2 (qd1 qd2 + qd2^2), C3 likewise), and it counts viscous friction twice
(in C and in beta), so ``friction`` returns 2 b qd. The paper's typos "b2 q2" and "b2 qd4" in C
are not reproduced: literal here means b_i qd_i in both places.

Speed: the plant calls the forward dynamics about 16 times per 1 ms communication step, so the
hot path (``solve_forward_dynamics`` and the internal ``_solve``) works on Python floats with
scalar ``math`` on the 2x2 blocks; the matrix-valued functions are for controllers and tests.
"""

from __future__ import annotations

import math
from typing import NamedTuple, Sequence

import numpy as np

from . import kinematics
from .errors import DivergenceError

#: Newton stops when |g(a)| <= NEWTON_RTOL * (scale of the terms of g) [relative].
NEWTON_RTOL = 1e-12
#: Newton iterations before DivergenceError (2-4 are typical, 6 at most in the tests).
NEWTON_MAX_ITER = 20


def inertia_constants(p) -> tuple:
    """(A1, ..., A6) [kg m^2] of the two arms from the link parameters of ``p``."""
    m1, m2, m3, m4 = p.m
    l1, _, l3, _ = p.l
    k1, k2, k3, k4 = p.k
    i1, i2, i3, i4 = p.I
    return (m1 * k1 * k1 + m2 * l1 * l1 + i1, m2 * k2 * k2 + i2, m2 * l1 * k2,
            m3 * k3 * k3 + m4 * l3 * l3 + i3, m4 * k4 * k4 + i4, m4 * l3 * k4)


class _Constants:
    """The parameter-derived numbers of the hot path, as plain floats."""

    __slots__ = ("a1", "a2", "a3", "a4", "a5", "a6", "l1", "l2", "l3", "l4",
                 "b1", "b2", "b3", "b4", "mu", "g", "coupling", "cor")

    def __init__(self, p) -> None:
        self.a1, self.a2, self.a3, self.a4, self.a5, self.a6 = (
            float(v) for v in inertia_constants(p))
        self.l1, self.l2, self.l3, self.l4 = (float(v) for v in p.l)
        fric = 2.0 if p.paper_literal else 1.0
        self.b1, self.b2, self.b3, self.b4 = (fric * float(v) for v in p.b)
        self.mu = float(p.mu)
        self.g = float(p.g)
        # paper-literal: no m12 (arm 1 only); Coriolis cross term without the factor 2
        self.coupling = 0.0 if p.paper_literal else 1.0
        self.cor = 1.0 if p.paper_literal else 2.0


def constants(p) -> _Constants:
    """Precompute the hot-path constants of ``p`` (for callers of ``solve_forward_dynamics``)."""
    return _Constants(p)


def _floats(x) -> list:
    return x.tolist() if isinstance(x, np.ndarray) else [float(v) for v in x]


# --- matrices for controllers and tests ----------------------------------------------------


def mass_matrix(q, p) -> np.ndarray:
    """Mass matrix M(q), shape (4, 4) [kg m^2]; block diagonal, symmetric positive definite."""
    a1, a2, a3, a4, a5, a6 = inertia_constants(p)
    c2, c4 = math.cos(q[1]), math.cos(q[3])
    m12 = 0.0 if p.paper_literal else a2 + a3 * c2
    m34 = a5 + a6 * c4
    return np.array([[a1 + a2 + 2.0 * a3 * c2, m12, 0.0, 0.0],
                     [m12, a2, 0.0, 0.0],
                     [0.0, 0.0, a4 + a5 + 2.0 * a6 * c4, m34],
                     [0.0, 0.0, m34, a5]])


def mass_matrix_derivative(q, qd, p) -> np.ndarray:
    """Time derivative dM/dt along the motion (q, qd), shape (4, 4) [kg m^2/s]."""
    _, _, a3, _, _, a6 = inertia_constants(p)
    d2 = -a3 * math.sin(q[1]) * qd[1]
    d4 = -a6 * math.sin(q[3]) * qd[3]
    d12 = 0.0 if p.paper_literal else d2
    return np.array([[2.0 * d2, d12, 0.0, 0.0],
                     [d12, 0.0, 0.0, 0.0],
                     [0.0, 0.0, 2.0 * d4, d4],
                     [0.0, 0.0, d4, 0.0]])


def coriolis(q, qd, p) -> np.ndarray:
    """Coriolis/centrifugal torques C(q, qd), shape (4,) [N m]; friction is not included."""
    _, _, a3, _, _, a6 = inertia_constants(p)
    k = 1.0 if p.paper_literal else 2.0
    qd1, qd2, qd3, qd4 = qd
    h2 = a3 * math.sin(q[1])
    h4 = a6 * math.sin(q[3])
    return np.array([-h2 * (k * qd1 * qd2 + qd2 * qd2), h2 * qd1 * qd1,
                     -h4 * (k * qd3 * qd4 + qd4 * qd4), h4 * qd3 * qd3])


def friction(qd, p) -> np.ndarray:
    """Viscous friction torques beta qd, shape (4,) [N m] (2 beta qd when paper-literal)."""
    k = 2.0 if p.paper_literal else 1.0
    return np.array([k * b * v for b, v in zip(p.b, qd)])


def force_map(q, p) -> np.ndarray:
    """P(q), shape (4, 4) [m]: joint torques tau_ext = P F, F = [F1, F_s1y, F2, F_s2y].

    Equals the paper's listed 4x4 matrix "J": rows 1-2 are J_a^T diag(1, -1), rows 3-4 are
    J_b^T diag(-1, -1).
    """
    ja, jb = kinematics.hand_jacobians(q, p)
    out = np.zeros((4, 4))
    out[0:2, 0] = ja[0, :]
    out[0:2, 1] = -ja[1, :]
    out[2:4, 2] = -jb[0, :]
    out[2:4, 3] = -jb[1, :]
    return out


def grasp_forces(a_m, load_mass: float, p) -> np.ndarray:
    """Grasp forces F = [F1, F_s1y, F2, F_s2y], shape (4,) [N], from a_m = (ax, ay) [m/s^2]."""
    return np.array(_grasp_forces(float(a_m[0]), float(a_m[1]), float(load_mass),
                                  float(p.mu), float(p.g)))


def _grasp_forces(ax: float, ay: float, m: float, mu: float, g: float) -> tuple:
    fmin = math.sqrt((0.5 * m * ay) ** 2 + (0.5 * m * g) ** 2) / mu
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
    root = math.sqrt((0.5 * m * ay) ** 2 + (0.5 * m * g) ** 2)
    return 0.25 * m * m * ay / (mu * root) if root > 0.0 else 0.0


def slip_margins(F, load_mass: float, p) -> np.ndarray:
    """Slip margins mu F_i - sqrt(F_siy^2 + (m g / 2)^2), shape (2,) [N], eqs (5)-(6)."""
    return np.array(_slip_margins([float(f) for f in F], float(load_mass), float(p.mu),
                                  float(p.g)))


def _slip_margins(F: Sequence[float], m: float, mu: float, g: float) -> list:
    w2 = (0.5 * m * g) ** 2
    return [mu * F[0] - math.sqrt(F[1] * F[1] + w2), mu * F[2] - math.sqrt(F[3] * F[3] + w2)]


# --- forward dynamics ------------------------------------------------------------------------


class ForwardSolution(NamedTuple):
    """Result of ``solve_forward_dynamics``: qdd (4,) [rad/s^2], F (4,) [N], Newton iterations."""

    qdd: np.ndarray
    F: np.ndarray
    iterations: int


def forward_dynamics(q, qd, tau, tau_dist, load_mass: float, grasped: bool, p,
                     qdd_guess=None) -> tuple[np.ndarray, np.ndarray]:
    """Joint accelerations and grasp forces from eq. (9).

    Parameters
    ----------
    q, qd : (4,) joint angles [rad] and speeds [rad/s].
    tau, tau_dist : (4,) control and disturbance torques [N m].
    load_mass : load mass m [kg] (>= 0).
    grasped : whether the grasp forces act (t >= t_g). Not grasped, or m = 0: F = 0 and the
        solve is direct.
    p : RobotParams.
    qdd_guess : (4,) Newton warm start [rad/s^2]; default the load-free solution.

    Returns
    -------
    qdd : (4,) [rad/s^2];  F : (4,) [N], [F1, F_s1y, F2, F_s2y].

    Raises
    ------
    DivergenceError
        Newton did not converge within NEWTON_MAX_ITER iterations, or produced a non-finite value.
    """
    sol = solve_forward_dynamics(q, qd, tau, tau_dist, load_mass, grasped, p, qdd_guess)
    return sol.qdd, sol.F


def solve_forward_dynamics(q, qd, tau, tau_dist, load_mass: float, grasped: bool, p,
                           qdd_guess=None, consts: _Constants | None = None) -> ForwardSolution:
    """As ``forward_dynamics``, also reporting the Newton iteration count.

    ``consts`` (from ``constants(p)``) skips recomputing the parameter constants.
    """
    c = consts if consts is not None else _Constants(p)
    guess = None if qdd_guess is None else _floats(qdd_guess)
    qdd, F, n = _solve(c, _floats(q), _floats(qd), _floats(tau), _floats(tau_dist),
                       float(load_mass), bool(grasped), guess)
    return ForwardSolution(np.array(qdd), np.array(F), n)


def _solve(c: _Constants, q: Sequence[float], qd: Sequence[float], tau: Sequence[float],
           tau_dist: Sequence[float], m: float, grasped: bool,
           guess: Sequence[float] | None) -> tuple[list, list, int]:
    """Hot path of the forward dynamics on Python floats: (qdd, F, iterations)."""
    q1, q2, q3, q4 = q
    qd1, qd2, qd3, qd4 = qd
    l1, l2, l3, l4 = c.l1, c.l2, c.l3, c.l4
    s1, c1 = math.sin(q1), math.cos(q1)
    s2, c2 = math.sin(q2), math.cos(q2)
    s3, c3 = math.sin(q3), math.cos(q3)
    s4, c4 = math.sin(q4), math.cos(q4)

    # M blocks and their inverses (explicit 2x2)
    h2, h4 = c.a3 * c2, c.a6 * c4
    ma11, ma12, ma22 = c.a1 + c.a2 + 2.0 * h2, (c.a2 + h2) * c.coupling, c.a2
    mb11, mb12, mb22 = c.a4 + c.a5 + 2.0 * h4, c.a5 + h4, c.a5
    da = 1.0 / (ma11 * ma22 - ma12 * ma12)
    db = 1.0 / (mb11 * mb22 - mb12 * mb12)
    ia11, ia12, ia22 = ma22 * da, -ma12 * da, ma11 * da
    ib11, ib12, ib22 = mb22 * db, -mb12 * db, mb11 * db

    # r0 = tau - C - beta qd - tau_dist
    g2, g4 = c.a3 * s2, c.a6 * s4
    r1 = tau[0] + g2 * (c.cor * qd1 * qd2 + qd2 * qd2) - c.b1 * qd1 - tau_dist[0]
    r2 = tau[1] - g2 * qd1 * qd1 - c.b2 * qd2 - tau_dist[1]
    r3 = tau[2] + g4 * (c.cor * qd3 * qd4 + qd4 * qd4) - c.b3 * qd3 - tau_dist[2]
    r4 = tau[3] - g4 * qd3 * qd3 - c.b4 * qd4 - tau_dist[3]
    u1 = ia11 * r1 + ia12 * r2
    u2 = ia12 * r1 + ia22 * r2
    u3 = ib11 * r3 + ib12 * r4
    u4 = ib12 * r3 + ib22 * r4

    if not grasped or m == 0.0:
        return [u1, u2, u3, u4], [0.0, 0.0, 0.0, 0.0], 0

    # hand Jacobians J = [[j11, j12], [j21, j22]] and dJ/dt qd
    s12, c12 = math.sin(q1 + q2), math.cos(q1 + q2)
    s34, c34 = math.sin(q3 + q4), math.cos(q3 + q4)
    a11, a12, a21, a22 = -l1 * s1 - l2 * s12, -l2 * s12, l1 * c1 + l2 * c12, l2 * c12
    b11, b12, b21, b22 = -l3 * s3 - l4 * s34, -l4 * s34, l3 * c3 + l4 * c34, l4 * c34
    w12, w34 = qd1 + qd2, qd3 + qd4
    # dJ_a qd_a = -(l1 (c1, s1) qd1^2 + l2 (c12, s12) w12^2)
    va_x = -l1 * c1 * qd1 * qd1 - l2 * c12 * w12 * w12
    va_y = -l1 * s1 * qd1 * qd1 - l2 * s12 * w12 * w12
    vb_x = -l3 * c3 * qd3 * qd3 - l4 * c34 * w34 * w34
    vb_y = -l3 * s3 * qd3 * qd3 - l4 * s34 * w34 * w34

    # X = M^-1 J^T per arm (2x2), W = J X = J M^-1 J^T (symmetric)
    xa11, xa12 = ia11 * a11 + ia12 * a12, ia11 * a21 + ia12 * a22
    xa21, xa22 = ia12 * a11 + ia22 * a12, ia12 * a21 + ia22 * a22
    xb11, xb12 = ib11 * b11 + ib12 * b12, ib11 * b21 + ib12 * b22
    xb21, xb22 = ib12 * b11 + ib22 * b12, ib12 * b21 + ib22 * b22
    wa11 = a11 * xa11 + a12 * xa21
    wa12 = a11 * xa12 + a12 * xa22
    wa22 = a21 * xa12 + a22 * xa22
    wb11 = b11 * xb11 + b12 * xb21
    wb12 = b11 * xb12 + b12 * xb22
    wb22 = b21 * xb12 + b22 * xb22

    # a0 = a_m(qdd0)
    a0x = 0.5 * (a11 * u1 + a12 * u2 + va_x + b11 * u3 + b12 * u4 + vb_x)
    a0y = 0.5 * (a21 * u1 + a22 * u2 + va_y + b21 * u3 + b22 * u4 + vb_y)
    if guess is None:
        ax, ay = a0x, a0y
    else:
        e1, e2, e3, e4 = guess
        ax = 0.5 * (a11 * e1 + a12 * e2 + va_x + b11 * e3 + b12 * e4 + vb_x)
        ay = 0.5 * (a21 * e1 + a22 * e2 + va_y + b21 * e3 + b22 * e4 + vb_y)

    mu, grav = c.mu, c.g
    half_m = 0.5 * m
    n = 0
    while True:
        f1, fs, f2, _ = _grasp_forces(ax, ay, m, mu, grav)
        # load-induced acceleration 0.5 W_a (f1, -fs) + 0.5 W_b (-f2, -fs)
        px = 0.5 * (wa11 * f1 - wa12 * fs - wb11 * f2 - wb12 * fs)
        py = 0.5 * (wa12 * f1 - wa22 * fs - wb12 * f2 - wb22 * fs)
        gx = ax - a0x - px
        gy = ay - a0y - py
        scale = 1.0 + abs(a0x) + abs(a0y) + abs(px) + abs(py)
        if abs(gx) + abs(gy) <= NEWTON_RTOL * scale:
            break
        if not (math.isfinite(gx) and math.isfinite(gy)):
            raise DivergenceError(
                f"forward dynamics: non-finite Newton residual ({gx!r}, {gy!r}) with load "
                f"mass {m!r} kg")
        if n >= NEWTON_MAX_ITER:
            raise DivergenceError(
                f"forward dynamics: Newton did not converge in {NEWTON_MAX_ITER} iterations "
                f"(residual {abs(gx) + abs(gy):.3g} m/s^2, load mass {m!r} kg); eq. (9) may "
                f"have no solution here: the grip force grows with |ay| faster than the arms "
                f"can follow (loop gain above 1)")
        # dF/da: F1 = (d1x, dmin), F2 = (d2x, dmin), F_sy = (0, m/2)
        dmin = _dfmin_day(ay, m, mu, grav)
        d1x = -m if ax < 0.0 else 0.0
        d2x = m if ax >= 0.0 else 0.0
        # Jacobian of g: I - 0.5 [W_a (dF1, -dFs) + W_b (-dF2, -dFs)]
        k11 = 1.0 - 0.5 * (wa11 * d1x - wb11 * d2x)
        k12 = -0.5 * (wa11 * dmin - wa12 * half_m - wb11 * dmin - wb12 * half_m)
        k21 = -0.5 * (wa12 * d1x - wb12 * d2x)
        k22 = 1.0 - 0.5 * (wa12 * dmin - wa22 * half_m - wb12 * dmin - wb22 * half_m)
        det = k11 * k22 - k12 * k21
        ax -= (k22 * gx - k12 * gy) / det
        ay -= (k11 * gy - k21 * gx) / det
        n += 1

    # qdd = qdd0 + M^-1 P F at the converged forces
    ta1, ta2 = f1, -fs          # force on hand 1: (F1, -F_s1y)
    tb1, tb2 = -f2, -fs         # force on hand 2: (-F2, -F_s2y)
    qdd = [u1 + xa11 * ta1 + xa12 * ta2, u2 + xa21 * ta1 + xa22 * ta2,
           u3 + xb11 * tb1 + xb12 * tb2, u4 + xb21 * tb1 + xb22 * tb2]
    return qdd, [f1, fs, f2, fs], n
