"""The sliding-mode core both controllers share: the law, its inputs, its nominal model.

Per joint vector (all (4,), arm 1 then arm 2), with x1 = q, x2 = qd (spec section 7; the
paper's eqs 11-21)::

    z1 = q - q_ref                                   error
    alpha = -c1 z1 + qd_ref                          virtual control, eq. (11)
    z2 = qd - alpha                                  eq. (12): z1_dot = z2 - c1 z1
    s = lam z1 + M z2                                sliding surface, eq. (15)
    z1_dot = qd - qd_ref
    alpha_dot = -c1 z1_dot + qdd_ref

With M qdd = K + tau, K = P F - C - beta qd - T_d (eq. 10; G = 0 in the horizontal plane), the
derivative of s is (eq. 16 with the M-dot term the paper drops; M depends on q)::

    s_dot = lam z1_dot + M_dot z2 + K + tau - M alpha_dot

The Lyapunov functions V1 = z1'z1 / 2 (13), V2 = V1 + s's / 2 (17) lead (18-20) to the law,
eq. (21) with sigma > 0 regularising s'z1'z2 / s's near s = 0::

    tau = -( s (z1' z2) / (s's + sigma) + c2 sw(s) + lam z1_dot + K_hat + M_dot z2
             - M alpha_dot )

so that, with K_hat = K and exact M, s_dot = -s z1'z2 / (s's + sigma) - c2 sw(s).
sw = sign (the paper's), tanh(s / eps) or sat(s / eps) = clip(s / eps, -1, 1) (boundary layer).
``mdot_term=False`` drops M_dot z2: the paper-literal eq. (21).

K_hat is what sets the controllers apart: the BSMC's nominal model (``bsmc``), the FNN-BSMC's
RBF estimate (``fnn_bsmc``, eq. 26, with fuzzy c1, c2).

Contents: ``sliding_mode_law`` (the law on Python floats), ``saturated`` (the torque bound
``tau_max``), ``switching_values`` /
``switching_function``, ``checked_inputs`` / ``validate_inputs`` (the step inputs, checked),
``ControllerOutput``, ``matrix_blocks`` and ``NominalModel`` (the controllers' nominal robot
model: M, dM/dt, and the BSMC's K_hat).

Implementation: the law and the nominal model run on Python floats with scalar ``math`` on the
2x2 blocks of the block-diagonal M (numpy costs about 1 us per call on arrays this small, more
than the arithmetic). ``NominalModel`` evaluates the model terms through the block-form
functions of ``dynamics`` and ``kinematics`` (the ones behind their matrix functions).
"""

from __future__ import annotations

import math

from typing import NamedTuple, Sequence

import numpy as np

from . import dynamics, kinematics
from .errors import DivergenceError, InputError
from .libm import *  # noqa: F403 - the C library's functions (libm.py)
from .timing import check_step_size, event_threshold

INPUT_NAMES = ("q", "qd", "q_ref", "qd_ref", "qdd_ref")

_FLOAT64 = np.dtype(np.float64)

#: A block-diagonal symmetric 4x4 matrix as its 2x2 blocks, (b11, b12, b22, b33, b34, b44):
#: rows/columns 1-2 are arm 1, 3-4 arm 2 (M and dM/dt have this form).
Blocks = tuple


class ControllerOutput(NamedTuple):
    """Controller outputs at one communication point.

    tau : (4,) joint torques [N m];  s : (4,) sliding variable [N m s];
    c1 [1/s], c2 [N m] : the gains in force.
    """

    tau: np.ndarray
    s: np.ndarray
    c1: float
    c2: float


def controller_output(values: tuple) -> ControllerOutput:
    """The ControllerOutput of a controller's ``step_values``: ten floats tau (4) [N m],
    s (4) [N m s], c1 [1/s], c2 [N m], as (4,) arrays and floats."""
    return ControllerOutput(np.array(values[0:4]), np.array(values[4:8]), values[8], values[9])


def switching_values(s: Sequence[float], kind: str, boundary_layer: float) -> list:
    """sw(s) for four floats: sign(s), tanh(s / eps) or clip(s / eps, -1, 1)."""
    _check_switching(kind, boundary_layer)
    return [_switch(v, kind, boundary_layer) for v in s]


#: The switching functions sw of the law, by name.
SWITCHINGS = ("sign", "tanh", "sat")


def _switch(v: float, kind: str, boundary_layer: float) -> float:
    """sw(v) of one float (``switching_values``)."""
    if kind == "sign":
        return 1.0 if v > 0.0 else (-1.0 if v < 0.0 else 0.0)
    if kind == "tanh":
        return tanh(v / boundary_layer)
    if kind == "sat":
        return max(-1.0, min(1.0, v / boundary_layer))
    _bad_switching(kind)


def _check_switching(kind, boundary_layer: float) -> None:
    """ValueError for an unknown switching function, or eps = 0 where sw divides by it (the
    one check before ``_switch`` runs, so that both paths raise the same error)."""
    if kind not in SWITCHINGS:
        _bad_switching(kind)
    if boundary_layer == 0.0 and kind != "sign":
        raise ValueError(f"boundary_layer=0.0 is invalid for switching={kind!r}: "
                         "sw(s) = tanh(s / eps) or sat(s / eps) needs eps != 0")


def _bad_switching(kind) -> None:
    raise ValueError(f"switching={kind!r} is invalid: expected sign, tanh or sat")


def switching_function(s, kind: str, boundary_layer: float) -> np.ndarray:
    """sw(s), shape of s (4,): sign(s), tanh(s / eps) or clip(s / eps, -1, 1); eps [N m s]."""
    a = np.asarray(s, dtype=float)
    return np.array(switching_values(a.ravel().tolist(), kind, boundary_layer)).reshape(a.shape)


def sliding_mode_law(q, qd, q_ref, qd_ref, qdd_ref, K_hat, c1: float, c2: float, lam,
                     sigma: float, M: Blocks, Mdot: Blocks | None, switching: str,
                     boundary_layer: float, t: float | None = None) -> tuple[list, list]:
    """The sliding-mode law, eq. (21), on Python floats (the hot path of both controllers).

    Vector arguments are sequences of four floats, M and Mdot ``Blocks`` (Mdot None drops the
    M-dot z2 term); ``bsmc.bsmc_torque`` is its array interface. Returns (tau [N m], s [N m s])
    as lists of four floats. Written out joint by joint: with 2x2 blocks this is several times
    faster than numpy on (4,) arrays.
    """
    m11, m12, m22, m33, m34, m44 = M
    # z1 = q - q_ref;  z1_dot = qd - qd_ref;  z2 = qd - alpha, alpha = -c1 z1 + qd_ref (11)-(12)
    q1, q2, q3, q4 = q
    v1, v2, v3, v4 = qd
    r1, r2, r3, r4 = q_ref
    p1, p2, p3, p4 = qd_ref
    a1, a2, a3, a4 = qdd_ref
    e1, e2, e3, e4 = q1 - r1, q2 - r2, q3 - r3, q4 - r4
    d1, d2, d3, d4 = v1 - p1, v2 - p2, v3 - p3, v4 - p4
    z1, z2, z3, z4 = v1 - (p1 - c1 * e1), v2 - (p2 - c1 * e2), v3 - (p3 - c1 * e3), v4 - (
        p4 - c1 * e4)
    # alpha_dot = -c1 z1_dot + qdd_ref
    g1, g2, g3, g4 = a1 - c1 * d1, a2 - c1 * d2, a3 - c1 * d3, a4 - c1 * d4
    l1, l2, l3, l4 = lam
    s1 = l1 * e1 + (m11 * z1 + m12 * z2)                                # eq. (15)
    s2 = l2 * e2 + (m12 * z1 + m22 * z2)
    s3 = l3 * e3 + (m33 * z3 + m34 * z4)
    s4 = l4 * e4 + (m34 * z3 + m44 * z4)
    ratio = ((e1 * z1 + e2 * z2) + (e3 * z3 + e4 * z4)) / (
        ((s1 * s1 + s2 * s2) + (s3 * s3 + s4 * s4)) + sigma)         # z1'z2 / (s's + sigma)
    _check_switching(switching, boundary_layer)
    k1, k2, k3, k4 = K_hat
    u1 = s1 * ratio + c2 * _switch(s1, switching, boundary_layer) + l1 * d1 + k1 - (
        m11 * g1 + m12 * g2)
    u2 = s2 * ratio + c2 * _switch(s2, switching, boundary_layer) + l2 * d2 + k2 - (
        m12 * g1 + m22 * g2)
    u3 = s3 * ratio + c2 * _switch(s3, switching, boundary_layer) + l3 * d3 + k3 - (
        m33 * g3 + m34 * g4)
    u4 = s4 * ratio + c2 * _switch(s4, switching, boundary_layer) + l4 * d4 + k4 - (
        m34 * g3 + m44 * g4)
    if Mdot is not None:
        n11, n12, n22, n33, n34, n44 = Mdot
        u1 = u1 + (n11 * z1 + n12 * z2)
        u2 = u2 + (n12 * z1 + n22 * z2)
        u3 = u3 + (n33 * z3 + n34 * z4)
        u4 = u4 + (n34 * z3 + n44 * z4)
    if not isfinite(u1 + u2 + u3 + u4):
        # Only reachable with absurd inputs (|qd| ~ 1e154 overflows qd^2): never publish NaN.
        # (A sum that overflows with four finite torques is no failure.)
        u = [u1, u2, u3, u4]
        for j, v in enumerate(u):
            if not isfinite(v):
                at = "" if t is None else f" at t={float(t)!r} s"
                raise InputError(f"torque tau[{j + 1}]={-v!r} N m{at} is not finite: the control "
                                 f"law overflows for these inputs (tau={[-v for v in u]})")
    return [-u1, -u2, -u3, -u4], [s1, s2, s3, s4]                     # eq. (21)


def saturated(tau: list, tau_max: float, tau_limit: float = math.inf, t=None) -> list:
    """Each joint's torque clipped to [-tau_max, tau_max] [N m]; ``tau`` itself when tau_max
    is inf (the default: no bound, the torque unchanged bit for bit).

    A torque beyond ``tau_limit`` (before the bound) raises DivergenceError naming the joint,
    the value and the time ``t`` [s]: a controller that computes 1e240 N m (a plant unlike
    its nominal model, a step far too long) has lost the loop, and publishing the number, or
    its saturated copy, as an OK step would hide that."""
    for j, v in enumerate(tau):
        if not -tau_limit <= v <= tau_limit:
            at = "" if t is None else f" at t={float(t)!r} s"
            raise DivergenceError(f"torque tau[{j + 1}]={v!r} N m{at} is beyond "
                                  f"tau_limit={tau_limit!r} N m: the control loop diverged")
    if tau_max == math.inf:
        return tau
    return [min(max(v, -tau_max), tau_max) for v in tau]


def matrix_blocks(A) -> Blocks:
    """The ``Blocks`` of a block-diagonal symmetric (4, 4) matrix; ValueError for any other."""
    A = np.asarray(A, dtype=float)
    if A.shape != (4, 4) or A[:2, 2:].any() or A[2:, :2].any() or (A != A.T).any():
        raise ValueError("expected a block-diagonal symmetric (4, 4) matrix (2x2 block per arm)")
    return (A[0, 0], A[0, 1], A[1, 1], A[2, 2], A[2, 3], A[3, 3])


class NominalModel:
    """The controllers' nominal robot model on Python floats, for the hot path of ``step``.

    Thin: the terms are ``dynamics.mass_blocks``, ``mass_derivative_blocks``,
    ``coriolis_values``, ``friction_values``, ``external_torques`` and ``grasp_force_values``
    and ``kinematics.load_acceleration_xy`` / ``arm_jacobian_entries`` (the block forms behind
    the matrix functions), with the constants of ``robot`` computed once here.

    Parameters
    ----------
    robot : RobotParams, the nominal model.
    """

    def __init__(self, robot) -> None:
        self.robot = robot
        self._c = dynamics.constants(robot)
        self._l = tuple(float(v) for v in robot.l)
        self._grasp = (float(robot.load_mass), float(robot.mu), float(robot.g))
        self._grasp_from = event_threshold(robot.t_grasp)     # F_hat acts for t >= this

    def mass_blocks(self, q: Sequence[float]) -> Blocks:
        """M(q) [kg m^2] as ``Blocks``; q: four floats [rad]."""
        return dynamics.mass_blocks(q, self._c)

    def mass_derivative_blocks(self, q: Sequence[float], qd: Sequence[float]) -> Blocks:
        """dM/dt [kg m^2/s] along (q [rad], qd [rad/s]) as ``Blocks``."""
        return dynamics.mass_derivative_blocks(q, qd, self._c)

    def k_hat(self, t: float, q, qd, q_ref, qd_ref, qdd_ref) -> list:
        """K_hat = P(q) F_hat - C(q, qd) - beta qd [N m], four floats (``nominal_model_term``).

        Arguments are floats: t [s] and four floats each for q, qd, q_ref, qd_ref, qdd_ref.
        """
        C = dynamics.coriolis_values(q, qd, self._c)
        B = dynamics.friction_values(qd, self._c)
        K = [-C[0] - B[0], -C[1] - B[1], -C[2] - B[2], -C[3] - B[3]]
        if t < self._grasp_from:
            return K
        l1, l2, l3, l4 = self._l
        # a_m of the reference motion: the mean of the hands' J qdd + dJ/dt qd
        ax, ay = kinematics.load_acceleration_xy(q_ref, qd_ref, qdd_ref, self.robot)
        F = dynamics.grasp_force_values(ax, ay, *self._grasp)
        # P F through the hand Jacobians at the measured q
        P_F = dynamics.external_torques(kinematics.arm_jacobian_entries(q[0], q[1], l1, l2),
                                        kinematics.arm_jacobian_entries(q[2], q[3], l3, l4), F)
        return [K[0] + P_F[0], K[1] + P_F[1], K[2] + P_F[2], K[3] + P_F[3]]


def checked_inputs(t: float, h: float, q, qd, q_ref, qd_ref, qdd_ref) -> tuple:
    """Check the step inputs as ``validate_inputs`` does; return them as five lists of four
    floats (q, qd, q_ref, qd_ref, qdd_ref), the form ``sliding_mode_law`` takes."""
    if not (math.isfinite(t) and math.isfinite(h) and h > 0.0):
        if not math.isfinite(t):
            raise InputError(f"t={float(t)!r} is not finite")
        check_step_size(h, "step size h")           # raises TimingError (an InputError)
    vectors = (q, qd, q_ref, qd_ref, qdd_ref)
    # The common case, (4,) float64 arrays, without numpy calls; anything else is converted
    # by numpy's rules (lists, int arrays, ...) with the shape checks and messages below.
    rows = []
    for v in vectors:
        if type(v) is not np.ndarray or v.dtype is not _FLOAT64 or v.shape != (4,):
            break
        rows.append(v.tolist())
    if len(rows) != 5:
        try:
            x = np.array(vectors, dtype=float)
        except (ValueError, TypeError):
            x = None
        if x is None or x.shape != (5, 4):
            for name, v in zip(INPUT_NAMES, vectors):
                if np.shape(v) != (4,):
                    raise InputError(f"{name} must have shape (4,), got {np.shape(v)}")
            raise InputError("controller inputs must be 4-vectors of numbers")
        rows = x.tolist()
    # One sum is finite if every entry is (it can also overflow for huge finite entries: then
    # the entries are checked one by one and pass).
    if not math.isfinite(sum(rows[0] + rows[1] + rows[2] + rows[3] + rows[4])):
        for name, row in zip(INPUT_NAMES, rows):
            for col, value in enumerate(row):
                if not math.isfinite(value):
                    raise InputError(f"{name}[{col + 1}]={value!r} is not finite")
    return tuple(rows)


def validate_inputs(t: float, h: float, q, qd, q_ref, qd_ref, qdd_ref) -> np.ndarray:
    """Check the step inputs; return them stacked as a (5, 4) float array (rows INPUT_NAMES).

    Raises InputError for a non-finite t, h <= 0 or non-finite h, a wrong shape, or a
    non-finite entry (message like "q_ref[3]=nan is not finite", joints numbered from 1).
    """
    return np.array(checked_inputs(t, h, q, qd, q_ref, qd_ref, qdd_ref))
