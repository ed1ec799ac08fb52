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

The grip forces F(a_m) and the slip margins (eqs 2-8) are those of ``grasp``, re-exported here.

The implicit plant. The arms are not constrained to each other, so a_m is defined as the mean
of the hands' accelerations, a_m = 0.5 [(J_a qdd_a + dJ_a qd_a) + (J_b qdd_b + dJ_b qd_b)].
F depends on qdd through a_m, which makes eq. (9) implicit in qdd. With qdd0 = M^-1 (tau - C -
beta qd - tau_dist) the load-free solution and W_a = J_a M_a^-1 J_a^T, W_b = J_b M_b^-1 J_b^T
(inverse operational-space inertias), eq. (9) is equivalent to the two equations in a = a_m

    g(a) = a - a0 - 0.5 W_a (F1, -F_sy) - 0.5 W_b (-F2, -F_sy) = 0,   a0 = a_m(qdd0),

after which qdd = qdd0 + M^-1 P F. ``grasp.solve_grasp`` solves them in closed form (see there;
one quadratic per branch of the kink of F, no iteration).

Paper-literal variant (``RobotParams(paper_literal=True)``), for comparison only: the paper's
M omits m12 = m21 (it does list m34 = m43 = A5 + A6 c4, which is kept), its Coriolis terms lack
the factor 2 (C1 = -A3 s2 (qd1 qd2 + qd2^2), C3 likewise), and it counts viscous friction twice
(in C and in beta), so ``friction`` returns 2 b qd. The paper's typos "b2 q2" and "b2 qd4" in C
are not reproduced: literal here means b_i qd_i in both places.

Speed: the plant calls the forward dynamics 17 times per 1 ms communication step (4 RK4
substeps and the outputs), so the hot path (``forward_dynamics_values``, and ``forward_scalars``
beneath it, which the plant's RK4 stages call with scalars) works on Python floats with scalar
``math`` on the 2x2 blocks (numpy costs about 1 us per call on arrays this small); the
matrix-valued functions are for controllers and tests. ``dynamics.pxd`` beside this file types
its locals as C doubles for the compiled build (compile_math.py at the repository root); this
file stays plain Python, and the compiled module gives the same doubles.
"""

from __future__ import annotations

import math
from typing import NamedTuple, Sequence

import numpy as np

from . import kinematics
from .grasp import (grasp_force_jacobian, grasp_force_values, grasp_forces,  # noqa: F401
                    slip_margin_values, slip_margins, solve_grasp)
from .libm import *  # noqa: F403 - the C library's functions (libm.py)
from .vectors import four_floats

def inertia_constants(p) -> tuple:
    """(A1, ..., A6) [kg m^2] of the two arms from the link parameters of ``p``."""
    m1, m2, m3, m4 = p.m
    l1, _, l3, _ = p.l
    k1, k2, k3, k4 = p.k
    i1, i2, i3, i4 = p.I
    return (m1 * k1 * k1 + m2 * l1 * l1 + i1, m2 * k2 * k2 + i2, m2 * l1 * k2,
            m3 * k3 * k3 + m4 * l3 * l3 + i3, m4 * k4 * k4 + i4, m4 * l3 * k4)


class ModelConstants:
    """The parameter-derived numbers of the hot path, as plain floats (``constants``).

    ``values`` holds them as one tuple in the order of ``forward_dynamics_values``' unpacking
    (one attribute load instead of eighteen per call).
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


def constants(p) -> ModelConstants:
    """Precompute the hot-path constants of ``p`` (for ``solve_forward_dynamics``,
    ``forward_dynamics_values`` and the block-form functions)."""
    return ModelConstants(p)


# --- the model terms: block form on floats (the definitions), matrices for tests --------------
# A block-diagonal symmetric 4x4 matrix travels as its 2x2 blocks (b11, b12, b22, b33, b34,
# b44): rows/columns 1-2 are arm 1, 3-4 arm 2 (M and dM/dt have this form). The controllers'
# nominal model calls these functions; the matrix functions below build numpy arrays from them;
# ``forward_dynamics_values`` has the same expressions inline (the plant's hot path; tests
# check it against them).


def mass_blocks(q, c: ModelConstants) -> tuple:
    """M(q) [kg m^2] as its 2x2 blocks (m11, m12, m22, m33, m34, m44); q: four floats [rad]."""
    h2, h4 = c.a3 * math.cos(q[1]), c.a6 * math.cos(q[3])
    m12 = c.a2 + h2 if c.coupling else 0.0          # paper-literal: no m12 = m21
    return (c.a1 + c.a2 + 2.0 * h2, m12, c.a2, c.a4 + c.a5 + 2.0 * h4, c.a5 + h4, c.a5)


def mass_derivative_blocks(q, qd, c: ModelConstants) -> tuple:
    """dM/dt along (q [rad], qd [rad/s]) [kg m^2/s] as 2x2 blocks, like ``mass_blocks``."""
    d2 = -c.a3 * math.sin(q[1]) * qd[1]
    d4 = -c.a6 * math.sin(q[3]) * qd[3]
    return (2.0 * d2, d2 if c.coupling else 0.0, 0.0, 2.0 * d4, d4, 0.0)


def coriolis_values(q, qd, c: ModelConstants) -> tuple:
    """Coriolis/centrifugal torques C(q, qd) [N m] as four floats (no friction)."""
    qd1, qd2, qd3, qd4 = qd
    h2 = c.a3 * math.sin(q[1])
    h4 = c.a6 * math.sin(q[3])
    k = c.cor
    return (-h2 * (k * qd1 * qd2 + qd2 * qd2), h2 * qd1 * qd1,
            -h4 * (k * qd3 * qd4 + qd4 * qd4), h4 * qd3 * qd3)


def friction_values(qd, c: ModelConstants) -> tuple:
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
    return _block_matrix(mass_blocks(q, ModelConstants(p)))


def mass_matrix_derivative(q, qd, p) -> np.ndarray:
    """Time derivative dM/dt along the motion (q, qd), shape (4, 4) [kg m^2/s]."""
    return _block_matrix(mass_derivative_blocks(q, qd, ModelConstants(p)))


def coriolis(q, qd, p) -> np.ndarray:
    """Coriolis/centrifugal torques C(q, qd), shape (4,) [N m]; friction is not included."""
    return np.array(coriolis_values(q, qd, ModelConstants(p)))


def friction(qd, p) -> np.ndarray:
    """Viscous friction torques beta qd, shape (4,) [N m] (2 beta qd when paper-literal)."""
    return np.array(friction_values(qd, ModelConstants(p)))


def force_map(q, p) -> np.ndarray:
    """P(q), shape (4, 4) [m]: joint torques tau_ext = P F, F = [F1, F_s1y, F2, F_s2y].

    Equals the paper's listed 4x4 matrix "J": rows 1-2 are J_a^T diag(1, -1), rows 3-4 are
    J_b^T diag(-1, -1). Column k is ``external_torques`` of the k-th unit force.
    """
    l1, l2, l3, l4 = p.l
    ja = kinematics.arm_jacobian_entries(q[0], q[1], l1, l2)
    jb = kinematics.arm_jacobian_entries(q[2], q[3], l3, l4)
    return np.array([external_torques(ja, jb, e) for e in np.eye(4).tolist()]).T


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
                           qdd_guess=None,
                           consts: ModelConstants | None = None) -> ForwardSolution:
    """As ``forward_dynamics``, also reporting the number of branches tried.

    ``consts`` (from ``constants(p)``) skips recomputing the parameter constants.
    """
    c = consts if consts is not None else ModelConstants(p)
    guess = None if qdd_guess is None else four_floats(qdd_guess)
    u = [a - b for a, b in zip(four_floats(tau), four_floats(tau_dist))]
    qdd, F, n = forward_dynamics_values(c.values, four_floats(q), four_floats(qd), u,
                                        float(load_mass), bool(grasped), guess)
    return ForwardSolution(np.array(qdd), np.array(F), n)


def forward_dynamics_values(k: tuple, q: Sequence[float], qd: Sequence[float],
                            u: Sequence[float], m: float, grasped: bool,
                            guess: Sequence[float] | None) -> tuple[tuple, tuple, int]:
    """``solve_forward_dynamics`` on Python floats, the plant's hot path: (qdd, F, branches
    tried), qdd and F as tuples of four floats.

    k : ``constants(p).values``;  q, qd : four floats each [rad, rad/s];  u = tau - tau_dist
    [N m] (four floats);  m : the load mass [kg];  grasped : whether F acts;  guess : the warm
    start qdd (four floats) or None. Raises DivergenceError as ``forward_dynamics`` does.
    """
    q1, q2, q3, q4 = q
    qd1, qd2, qd3, qd4 = qd
    w1, w2, w3, w4 = u
    guessed = guess is not None
    e1, e2, e3, e4 = guess if guessed else (0.0, 0.0, 0.0, 0.0)
    r = forward_scalars(k, q1, q2, q3, q4, qd1, qd2, qd3, qd4, w1, w2, w3, w4, m, grasped,
                        guessed, e1, e2, e3, e4)
    return (r[0], r[1], r[2], r[3]), (r[4], r[5], r[6], r[7]), r[8]


def forward_scalars(k: tuple, q1: float, q2: float, q3: float, q4: float, qd1: float,
                    qd2: float, qd3: float, qd4: float, w1: float, w2: float, w3: float,
                    w4: float, m: float, grasped: bool, guessed: bool, e1: float, e2: float,
                    e3: float, e4: float) -> tuple:
    """``forward_dynamics_values`` on scalars: q, qd, u = w and, when ``guessed``, the warm
    start qdd = e; returns (qdd1, ..., qdd4, F1, F_s1y, F2, F_s2y, branches tried), flat, so
    that the compiled build passes and returns C values (dynamics.pxd)."""
    a1, a2, a3, a4, a5, a6, l1, l2, l3, l4, b1, b2, b3, b4, mu, grav, coupling, cor = k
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
    r1 = w1 + g2 * (cor * qd1 * qd2 + qd2 * qd2) - b1 * qd1
    r2 = w2 - g2 * qd1 * qd1 - b2 * qd2
    r3 = w3 + g4 * (cor * qd3 * qd4 + qd4 * qd4) - b3 * qd3
    r4 = w4 - g4 * qd3 * qd3 - b4 * qd4
    u1 = ia11 * r1 + ia12 * r2
    u2 = ia12 * r1 + ia22 * r2
    u3 = ib11 * r3 + ib12 * r4
    u4 = ib12 * r3 + ib22 * r4

    if not grasped or m == 0.0:
        return u1, u2, u3, u4, 0.0, 0.0, 0.0, 0.0, 0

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
    if not guessed:
        gx, gy = a0x, a0y
    else:
        gx = 0.5 * (ja11 * e1 + ja12 * e2 + jb11 * e3 + jb12 * e4 + vx)
        gy = 0.5 * (ja21 * e1 + ja22 * e2 + jb21 * e3 + jb22 * e4 + vy)

    f1, fs, f2, n = solve_grasp(a0x, a0y, gx, gy, wa11, wa12, wa22, wb11, wb12, wb22, m, mu,
                                grav)
    # qdd = qdd0 + M^-1 P F: force on hand 1 (F1, -F_s1y), on hand 2 (-F2, -F_s2y)
    return (u1 + xa11 * f1 - xa12 * fs, u2 + xa21 * f1 - xa22 * fs,
            u3 - xb11 * f2 - xb12 * fs, u4 - xb21 * f2 - xb22 * fs, f1, fs, f2, fs, n)

