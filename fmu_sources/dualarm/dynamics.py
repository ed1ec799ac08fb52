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
F depends on qdd through a_m, which makes eq. (9) implicit in qdd. With qdd0 = M^-1 (tau - C -
beta qd - tau_dist) the load-free solution and W_a = J_a M_a^-1 J_a^T, W_b = J_b M_b^-1 J_b^T
(inverse operational-space inertias), eq. (9) is equivalent to the two equations in a = a_m

    g(a) = a - a0 - 0.5 W_a (F1, -F_sy) - 0.5 W_b (-F2, -F_sy) = 0,   a0 = a_m(qdd0),

after which qdd = qdd0 + M^-1 P F. These two equations are solved in closed form
(``_solve_grasp``): on each branch of the kink (ax >= 0: F1 = F_min, F2 = F_min + m ax; ax < 0:
F1 = F_min - m ax, F2 = F_min) the x equation is linear in ax, and eliminating ax leaves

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

Paper-literal variant (``RobotParams(paper_literal=True)``), for comparison only: the paper's
M omits m12 = m21 (it does list m34 = m43 = A5 + A6 c4, which is kept), its Coriolis terms lack
the factor 2 (C1 = -A3 s2 (qd1 qd2 + qd2^2), C3 likewise), and it counts viscous friction twice
(in C and in beta), so ``friction`` returns 2 b qd. The paper's typos "b2 q2" and "b2 qd4" in C
are not reproduced: literal here means b_i qd_i in both places.

Speed: the plant calls the forward dynamics 17 times per 1 ms communication step (4 RK4
substeps and the outputs), so the hot path (``_solve``) works on Python floats with scalar
``math`` on the 2x2 blocks (numpy costs about 1 us per call on arrays this small); the
matrix-valued functions are for controllers and tests.
"""

from __future__ import annotations

import math
from math import cos, sin, sqrt
from typing import NamedTuple, Sequence

import numpy as np

from . import kinematics
from .errors import DivergenceError

def inertia_constants(p) -> tuple:
    """(A1, ..., A6) [kg m^2] of the two arms from the link parameters of ``p``."""
    m1, m2, m3, m4 = p.m
    l1, _, l3, _ = p.l
    k1, k2, k3, k4 = p.k
    i1, i2, i3, i4 = p.I
    return (m1 * k1 * k1 + m2 * l1 * l1 + i1, m2 * k2 * k2 + i2, m2 * l1 * k2,
            m3 * k3 * k3 + m4 * l3 * l3 + i3, m4 * k4 * k4 + i4, m4 * l3 * k4)


class _Constants:
    """The parameter-derived numbers of the hot path, as plain floats.

    ``values`` holds them as one tuple in the order of ``_solve``'s unpacking (one attribute
    load instead of eighteen per call).
    """

    __slots__ = ("a1", "a2", "a3", "a4", "a5", "a6", "l1", "l2", "l3", "l4",
                 "b1", "b2", "b3", "b4", "mu", "g", "coupling", "cor", "values")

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
        self.values = (self.a1, self.a2, self.a3, self.a4, self.a5, self.a6,
                       self.l1, self.l2, self.l3, self.l4, self.b1, self.b2, self.b3, self.b4,
                       self.mu, self.g, self.coupling, self.cor)


def constants(p) -> _Constants:
    """Precompute the hot-path constants of ``p`` (for callers of ``solve_forward_dynamics``)."""
    return _Constants(p)


def _floats(x) -> list:
    return x.tolist() if isinstance(x, np.ndarray) else [float(v) for v in x]


# --- the model terms: block form on floats (the definitions), matrices for tests --------------
# A block-diagonal symmetric 4x4 matrix travels as its 2x2 blocks (b11, b12, b22, b33, b34,
# b44): rows/columns 1-2 are arm 1, 3-4 arm 2 (M and dM/dt have this form). The controllers'
# nominal model calls these functions; the matrix functions below build numpy arrays from them;
# ``_solve`` has the same expressions inline (the plant's hot path; tests check it against them).


def mass_blocks(q, c: _Constants) -> tuple:
    """M(q) [kg m^2] as its 2x2 blocks (m11, m12, m22, m33, m34, m44); q: four floats [rad]."""
    h2, h4 = c.a3 * math.cos(q[1]), c.a6 * math.cos(q[3])
    m12 = c.a2 + h2 if c.coupling else 0.0          # paper-literal: no m12 = m21
    return (c.a1 + c.a2 + 2.0 * h2, m12, c.a2, c.a4 + c.a5 + 2.0 * h4, c.a5 + h4, c.a5)


def mass_derivative_blocks(q, qd, c: _Constants) -> tuple:
    """dM/dt along (q [rad], qd [rad/s]) [kg m^2/s] as 2x2 blocks, like ``mass_blocks``."""
    d2 = -c.a3 * math.sin(q[1]) * qd[1]
    d4 = -c.a6 * math.sin(q[3]) * qd[3]
    return (2.0 * d2, d2 if c.coupling else 0.0, 0.0, 2.0 * d4, d4, 0.0)


def coriolis_values(q, qd, c: _Constants) -> tuple:
    """Coriolis/centrifugal torques C(q, qd) [N m] as four floats (no friction)."""
    qd1, qd2, qd3, qd4 = qd
    h2 = c.a3 * math.sin(q[1])
    h4 = c.a6 * math.sin(q[3])
    k = c.cor
    return (-h2 * (k * qd1 * qd2 + qd2 * qd2), h2 * qd1 * qd1,
            -h4 * (k * qd3 * qd4 + qd4 * qd4), h4 * qd3 * qd3)


def friction_values(qd, c: _Constants) -> tuple:
    """Viscous friction torques beta qd [N m] as four floats (2 beta qd when paper-literal)."""
    return (c.b1 * qd[0], c.b2 * qd[1], c.b3 * qd[2], c.b4 * qd[3])


def external_torques(ja: Sequence[float], jb: Sequence[float], F: Sequence[float]) -> tuple:
    """tau_ext = P F [N m] as four floats, from the hand Jacobians' entries (j11, j12, j21,
    j22) of ``kinematics.arm_jacobian_entries`` and F = [F1, F_s1y, F2, F_s2y] [N]:
    [J_a^T (F1, -F_s1y); J_b^T (-F2, -F_s2y)]."""
    f1, fs1, f2, fs2 = F
    return (ja[0] * f1 - ja[2] * fs1, ja[1] * f1 - ja[3] * fs1,
            -jb[0] * f2 - jb[2] * fs2, -jb[1] * f2 - jb[3] * fs2)


def _block_matrix(b: tuple) -> np.ndarray:
    b11, b12, b22, b33, b34, b44 = b
    return np.array([[b11, b12, 0.0, 0.0], [b12, b22, 0.0, 0.0],
                     [0.0, 0.0, b33, b34], [0.0, 0.0, b34, b44]])


def mass_matrix(q, p) -> np.ndarray:
    """Mass matrix M(q), shape (4, 4) [kg m^2]; block diagonal, symmetric positive definite."""
    return _block_matrix(mass_blocks(q, _Constants(p)))


def mass_matrix_derivative(q, qd, p) -> np.ndarray:
    """Time derivative dM/dt along the motion (q, qd), shape (4, 4) [kg m^2/s]."""
    return _block_matrix(mass_derivative_blocks(q, qd, _Constants(p)))


def coriolis(q, qd, p) -> np.ndarray:
    """Coriolis/centrifugal torques C(q, qd), shape (4,) [N m]; friction is not included."""
    return np.array(coriolis_values(q, qd, _Constants(p)))


def friction(qd, p) -> np.ndarray:
    """Viscous friction torques beta qd, shape (4,) [N m] (2 beta qd when paper-literal)."""
    return np.array(friction_values(qd, _Constants(p)))


def force_map(q, p) -> np.ndarray:
    """P(q), shape (4, 4) [m]: joint torques tau_ext = P F, F = [F1, F_s1y, F2, F_s2y].

    Equals the paper's listed 4x4 matrix "J": rows 1-2 are J_a^T diag(1, -1), rows 3-4 are
    J_b^T diag(-1, -1). Column k is ``external_torques`` of the k-th unit force.
    """
    l1, l2, l3, l4 = p.l
    ja = kinematics.arm_jacobian_entries(q[0], q[1], l1, l2)
    jb = kinematics.arm_jacobian_entries(q[2], q[3], l3, l4)
    return np.array([external_torques(ja, jb, e) for e in np.eye(4).tolist()]).T


def grasp_forces(a_m, load_mass: float, p) -> np.ndarray:
    """Grasp forces F = [F1, F_s1y, F2, F_s2y], shape (4,) [N], from a_m = (ax, ay) [m/s^2]."""
    return np.array(grasp_force_values(float(a_m[0]), float(a_m[1]), float(load_mass),
                                       float(p.mu), float(p.g)))


def grasp_force_values(ax: float, ay: float, m: float, mu: float, g: float) -> tuple:
    """``grasp_forces`` on floats: (F1, F_s1y, F2, F_s2y) [N] for a_m = (ax, ay) [m/s^2], load
    mass m [kg], friction coefficient mu [1] and gravity g [m/s^2]."""
    # F_min = (1/mu) sqrt((m ay / 2)^2 + (m g / 2)^2), in the form _solve_grasp uses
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
    return np.array(_slip_margins([float(f) for f in F], float(load_mass), float(p.mu),
                                  float(p.g)))


def _slip_margins(F: Sequence[float], m: float, mu: float, g: float) -> list:
    w2 = (0.5 * m * g) ** 2
    return [mu * F[0] - math.sqrt(F[1] * F[1] + w2), mu * F[2] - math.sqrt(F[3] * F[3] + w2)]


# --- forward dynamics ------------------------------------------------------------------------


class ForwardSolution(NamedTuple):
    """Result of ``solve_forward_dynamics``: qdd (4,) [rad/s^2], F (4,) [N], and the number of
    grasp-force branches tried (0: load-free, direct solve; 1 or 2, see the module docstring)."""

    qdd: np.ndarray
    F: np.ndarray
    branches_tried: int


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
    qdd_guess : (4,) warm start [rad/s^2]: picks the branch tried first and, where eq. (9) has
        two solutions, the one taken; default the load-free solution.

    Returns
    -------
    qdd : (4,) [rad/s^2];  F : (4,) [N], [F1, F_s1y, F2, F_s2y].

    Raises
    ------
    DivergenceError
        Eq. (9) has no solution at this state ("no solution"), or an input is not finite.
    """
    sol = solve_forward_dynamics(q, qd, tau, tau_dist, load_mass, grasped, p, qdd_guess)
    return sol.qdd, sol.F


def solve_forward_dynamics(q, qd, tau, tau_dist, load_mass: float, grasped: bool, p,
                           qdd_guess=None, consts: _Constants | None = None) -> ForwardSolution:
    """As ``forward_dynamics``, also reporting the number of branches tried.

    ``consts`` (from ``constants(p)``) skips recomputing the parameter constants.
    """
    c = consts if consts is not None else _Constants(p)
    guess = None if qdd_guess is None else _floats(qdd_guess)
    u = [a - b for a, b in zip(_floats(tau), _floats(tau_dist))]
    qdd, F, n = _solve(c.values, _floats(q), _floats(qd), u, float(load_mass), bool(grasped),
                       guess)
    return ForwardSolution(np.array(qdd), np.array(F), n)


def _solve(k: tuple, q: Sequence[float], qd: Sequence[float], u: Sequence[float], m: float,
           grasped: bool, guess: Sequence[float] | None) -> tuple[tuple, tuple, int]:
    """Hot path of the forward dynamics on Python floats: (qdd, F, branches tried).

    k : ``_Constants.values``;  u = tau - tau_dist [N m] (4 floats); m the load mass [kg].
    """
    a1, a2, a3, a4, a5, a6, l1, l2, l3, l4, b1, b2, b3, b4, mu, grav, coupling, cor = k
    q1, q2, q3, q4 = q
    qd1, qd2, qd3, qd4 = qd
    s2, c2 = sin(q2), cos(q2)
    s4, c4 = sin(q4), cos(q4)

    # M blocks and their inverses (explicit 2x2)
    h2, h4 = a3 * c2, a6 * c4
    ma11, ma12 = a1 + a2 + 2.0 * h2, (a2 + h2) * coupling
    mb11, mb12 = a4 + a5 + 2.0 * h4, a5 + h4
    da = 1.0 / (ma11 * a2 - ma12 * ma12)
    db = 1.0 / (mb11 * a5 - mb12 * mb12)
    ia11, ia12, ia22 = a2 * da, -ma12 * da, ma11 * da
    ib11, ib12, ib22 = a5 * db, -mb12 * db, mb11 * db

    # r0 = tau - tau_dist - C - beta qd, qdd0 = M^-1 r0
    g2, g4 = a3 * s2, a6 * s4
    r1 = u[0] + g2 * (cor * qd1 * qd2 + qd2 * qd2) - b1 * qd1
    r2 = u[1] - g2 * qd1 * qd1 - b2 * qd2
    r3 = u[2] + g4 * (cor * qd3 * qd4 + qd4 * qd4) - b3 * qd3
    r4 = u[3] - g4 * qd3 * qd3 - b4 * qd4
    u1 = ia11 * r1 + ia12 * r2
    u2 = ia12 * r1 + ia22 * r2
    u3 = ib11 * r3 + ib12 * r4
    u4 = ib12 * r3 + ib22 * r4

    if not grasped or m == 0.0:
        return (u1, u2, u3, u4), (0.0, 0.0, 0.0, 0.0), 0

    # hand Jacobians J = [[j11, j12], [j21, j22]] and dJ/dt qd
    s1, c1 = sin(q1), cos(q1)
    s3, c3 = sin(q3), cos(q3)
    s12, c12 = sin(q1 + q2), cos(q1 + q2)
    s34, c34 = sin(q3 + q4), cos(q3 + q4)
    e12, e34 = l2 * s12, l4 * s34
    f12, f34 = l2 * c12, l4 * c34
    ja11, ja12, ja21, ja22 = -l1 * s1 - e12, -e12, l1 * c1 + f12, f12
    jb11, jb12, jb21, jb22 = -l3 * s3 - e34, -e34, l3 * c3 + f34, f34
    w12, w34 = qd1 + qd2, qd3 + qd4
    v1, v12, v3, v34 = qd1 * qd1, w12 * w12, qd3 * qd3, w34 * w34
    # dJ qd of both hands, summed: -(l1 (c1, s1) qd1^2 + l2 (c12, s12) w12^2) + (arm 2 alike)
    vx = -l1 * c1 * v1 - f12 * v12 - l3 * c3 * v3 - f34 * v34
    vy = -l1 * s1 * v1 - e12 * v12 - l3 * s3 * v3 - e34 * v34

    # X = M^-1 J^T per arm (2x2), W = J X = J M^-1 J^T (symmetric)
    xa11, xa12 = ia11 * ja11 + ia12 * ja12, ia11 * ja21 + ia12 * ja22
    xa21, xa22 = ia12 * ja11 + ia22 * ja12, ia12 * ja21 + ia22 * ja22
    xb11, xb12 = ib11 * jb11 + ib12 * jb12, ib11 * jb21 + ib12 * jb22
    xb21, xb22 = ib12 * jb11 + ib22 * jb12, ib12 * jb21 + ib22 * jb22
    wa11 = ja11 * xa11 + ja12 * xa21
    wa12 = ja11 * xa12 + ja12 * xa22
    wa22 = ja21 * xa12 + ja22 * xa22
    wb11 = jb11 * xb11 + jb12 * xb21
    wb12 = jb11 * xb12 + jb12 * xb22
    wb22 = jb21 * xb12 + jb22 * xb22

    # a0 = a_m(qdd0), and the warm start's a_m
    a0x = 0.5 * (ja11 * u1 + ja12 * u2 + jb11 * u3 + jb12 * u4 + vx)
    a0y = 0.5 * (ja21 * u1 + ja22 * u2 + jb21 * u3 + jb22 * u4 + vy)
    if guess is None:
        gx, gy = a0x, a0y
    else:
        e1, e2, e3, e4 = guess
        gx = 0.5 * (ja11 * e1 + ja12 * e2 + jb11 * e3 + jb12 * e4 + vx)
        gy = 0.5 * (ja21 * e1 + ja22 * e2 + jb21 * e3 + jb22 * e4 + vy)

    f1, fs, f2, n = _solve_grasp(a0x, a0y, gx, gy, wa11, wa12, wa22, wb11, wb12, wb22, m, mu,
                                 grav)
    # qdd = qdd0 + M^-1 P F: force on hand 1 (F1, -F_s1y), on hand 2 (-F2, -F_s2y)
    return ((u1 + xa11 * f1 - xa12 * fs, u2 + xa21 * f1 - xa22 * fs,
             u3 - xb11 * f2 - xb12 * fs, u4 - xb21 * f2 - xb22 * fs), (f1, fs, f2, fs), n)


def _solve_grasp(a0x: float, a0y: float, gx: float, gy: float, wa11: float, wa12: float,
                 wa22: float, wb11: float, wb12: float, wb22: float, m: float, mu: float,
                 grav: float) -> tuple[float, float, float, int]:
    """Solve g(a) = 0 (module docstring) in closed form: (F1, F_sy, F2, branches tried).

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
        ay = _grasp_root(A, B, c, g2, gy)
        if ay is not None:
            fmin = kf * sqrt(ay * ay + g2)
            fs = half_m * ay
            ax = (a0x + 0.5 * dx * fmin - 0.5 * sx * fs) / d
            if (ax >= 0.0) == positive:
                if not math.isfinite(ax + ay):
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


def _grasp_root(A: float, B: float, c: float, g2: float, near: float) -> float | None:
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
    valid = [r for r in roots if (A * r - B) * c >= 0.0 and math.isfinite(r)]
    if not valid:
        return None
    return min(valid, key=lambda r: abs(r - near))
