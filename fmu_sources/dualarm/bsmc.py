"""Backstepping sliding-mode control, BSMC (spec section 7; the paper's eqs 11-21).

Per joint vector (all (4,), arm 1 then arm 2), with x1 = q, x2 = qd::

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

    tau = -( s (z1' z2) / (s's + sigma) + c2 sw(s) + lam z1_dot + K_hat + M_dot z2 - M alpha_dot )

so that, with K_hat = K and exact M, s_dot = -s z1'z2 / (s's + sigma) - c2 sw(s).
sw = sign (the paper's), tanh(s / eps) or sat(s / eps) = clip(s / eps, -1, 1) (boundary layer).
``mdot_term=False`` drops M_dot z2: the paper-literal eq. (21).

The BSMC's K_hat is the nominal model P(q) F_hat - C(q, qd) - beta qd, with F_hat the grasp forces
of the reference load acceleration a_m(q_ref, qd_ref, qdd_ref) and the nominal load mass, zero
before the grasp time t_g; the disturbance T_d and the true load mass are unknown to it.

Sampling: ``step(t, h, ...)`` evaluates the law at the communication point t from the inputs at
t; the torque is held over [t, t + h) by the caller (zero-order hold). BSMC has no state.
"""

from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np

from . import dynamics, kinematics
from .errors import InputError

#: Grasp-time tolerance [s]: communication times computed as k h may land a hair below t_g.
GRASP_TIME_TOLERANCE = 1e-9

INPUT_NAMES = ("q", "qd", "q_ref", "qd_ref", "qdd_ref")


class ControllerOutput(NamedTuple):
    """Controller outputs at one communication point.

    tau : (4,) joint torques [N m];  s : (4,) sliding variable [N m s];
    c1 [1/s], c2 [N m] : the gains in force.
    """

    tau: np.ndarray
    s: np.ndarray
    c1: float
    c2: float


def switching_function(s: np.ndarray, kind: str, boundary_layer: float) -> np.ndarray:
    """sw(s), shape (4,): sign(s), tanh(s / eps) or clip(s / eps, -1, 1)."""
    if kind == "sign":
        return np.sign(s)
    if kind == "tanh":
        return np.tanh(s / boundary_layer)
    if kind == "sat":
        return np.clip(s / boundary_layer, -1.0, 1.0)
    raise ValueError(f"switching={kind!r} is invalid: expected sign, tanh or sat")


def bsmc_torque(q, qd, q_ref, qd_ref, qdd_ref, K_hat, c1: float, c2: float, lam, sigma: float,
                M: np.ndarray, Mdot: np.ndarray | None, switching: str = "sign",
                boundary_layer: float = 0.01, mdot_term: bool = True
                ) -> tuple[np.ndarray, np.ndarray]:
    """The BSMC law, eqs (11)-(21) with the M-dot z2 term: returns (tau [N m], s [N m s]).

    Parameters
    ----------
    q, qd : (4,) measured state [rad, rad/s].
    q_ref, qd_ref, qdd_ref : (4,) reference [rad, rad/s, rad/s^2].
    K_hat : (4,) estimate of K = P F - C - beta qd - T_d [N m].
    c1 : virtual-control gain [1/s];  c2 : switching gain [N m].
    lam : (4,) diagonal of lambda [N m s/rad];  sigma : regulariser [N^2 m^2 s^2].
    M, Mdot : (4, 4) model mass matrix and its time derivative (Mdot unused, may be None,
        when ``mdot_term`` is False).
    switching, boundary_layer : sw = sign, tanh(s/eps) or sat(s/eps); eps [N m s].
    mdot_term : include M_dot z2 (False: the paper-literal eq. 21).
    """
    z1 = q - q_ref
    z2 = qd - (qd_ref - c1 * z1)                  # z2 = qd - alpha, eq. (11)-(12)
    z1_dot = qd - qd_ref
    alpha_dot = qdd_ref - c1 * z1_dot
    s = lam * z1 + M @ z2                         # eq. (15)
    u = s * (float(z1 @ z2) / (float(s @ s) + sigma)) + c2 * switching_function(
        s, switching, boundary_layer) + lam * z1_dot + K_hat - M @ alpha_dot
    if mdot_term:
        u = u + Mdot @ z2
    if not math.isfinite(float(u.sum())):
        # Only reachable with absurd inputs (|qd| ~ 1e154 overflows qd^2): never publish NaN.
        raise InputError(f"the control law overflows for these inputs (tau={(-u).tolist()})")
    return -u, s                                  # eq. (21)


def nominal_model_term(t: float, q, qd, q_ref, qd_ref, qdd_ref, robot) -> np.ndarray:
    """K_hat = P(q) F_hat - C(q, qd) - beta qd [N m], shape (4,), the BSMC's nominal model.

    F_hat = grasp_forces(a_m_ref, robot.load_mass) with a_m_ref the load acceleration of the
    reference motion, from t >= t_g - GRASP_TIME_TOLERANCE on; F_hat = 0 before.
    """
    K = -dynamics.coriolis(q, qd, robot) - dynamics.friction(qd, robot)
    if t >= robot.t_grasp - GRASP_TIME_TOLERANCE:
        a_m_ref = kinematics.load_acceleration(q_ref, qd_ref, qdd_ref, robot)
        F_hat = dynamics.grasp_forces(a_m_ref, robot.load_mass, robot)
        K += dynamics.force_map(q, robot) @ F_hat
    return K


def validate_inputs(t: float, h: float, q, qd, q_ref, qd_ref, qdd_ref) -> np.ndarray:
    """Check the step inputs; return them stacked as a (5, 4) float array (rows INPUT_NAMES).

    Raises InputError for a non-finite t, h <= 0 or non-finite h, a wrong shape, or a
    non-finite entry (message like "q_ref[3]=nan is not finite", joints numbered from 1).
    """
    if not (math.isfinite(t) and math.isfinite(h) and h > 0.0):
        if not math.isfinite(t):
            raise InputError(f"t={float(t)!r} is not finite")
        raise InputError(f"step size h={float(h)!r} is invalid: must be finite and > 0")
    try:
        x = np.array((q, qd, q_ref, qd_ref, qdd_ref), dtype=float)
    except (ValueError, TypeError):
        x = None
    if x is None or x.shape != (5, 4):
        for name, v in zip(INPUT_NAMES, (q, qd, q_ref, qd_ref, qdd_ref)):
            if np.shape(v) != (4,):
                raise InputError(f"{name} must have shape (4,), got {np.shape(v)}")
        raise InputError("controller inputs must be 4-vectors of numbers")
    if not np.isfinite(x).all():
        row, col = np.argwhere(~np.isfinite(x))[0]
        value = float(x[row, col])
        raise InputError(f"{INPUT_NAMES[row]}[{col + 1}]={value!r} is not finite")
    return x


class BsmcController:
    """BSMC with the nominal model as K_hat and constant gains (stateless).

    Parameters
    ----------
    params : BsmcParams (gains, switching, the nominal robot model ``params.robot``).
    """

    def __init__(self, params) -> None:
        self.params = params
        self._lam = np.array(params.lam, dtype=float)

    def reset(self) -> None:
        """Nothing to reset: the BSMC has no state."""

    def get_state(self) -> dict:
        """The controller state: empty (stateless)."""
        return {}

    def set_state(self, state: dict) -> None:
        """Restore a state from ``get_state`` (nothing to restore)."""
        if state:
            raise InputError(f"BsmcController has no state, got keys {sorted(state)}")

    def step(self, t: float, h: float, q, qd, q_ref, qd_ref, qdd_ref) -> ControllerOutput:
        """Torque at the communication point t from the state and reference at t.

        ``h`` is checked (> 0) but unused: the law is static.
        """
        x = validate_inputs(t, h, q, qd, q_ref, qd_ref, qdd_ref)
        q, qd, q_ref, qd_ref, qdd_ref = x
        p = self.params
        robot = p.robot
        M = dynamics.mass_matrix(q, robot)
        Mdot = dynamics.mass_matrix_derivative(q, qd, robot) if p.mdot_term else None
        K_hat = nominal_model_term(t, q, qd, q_ref, qd_ref, qdd_ref, robot)
        tau, s = bsmc_torque(q, qd, q_ref, qd_ref, qdd_ref, K_hat, p.c1_nominal, p.c2_nominal,
                             self._lam, p.sigma, M, Mdot, p.switching, p.boundary_layer,
                             p.mdot_term)
        return ControllerOutput(tau, s, float(p.c1_nominal), float(p.c2_nominal))
