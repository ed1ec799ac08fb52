"""Backstepping sliding-mode control, BSMC (spec section 7.1; the paper's eqs 11-21).

The law is the sliding-mode law of ``sliding_mode`` (eq. 21 with the M-dot z2 term the paper
drops; ``mdot_term=False`` gives the paper-literal eq. 21), with constant gains c1, c2 and::

    K_hat = P(q) F_hat - C(q, qd) - beta qd,

the nominal model (``sliding_mode.NominalModel``): F_hat the grasp forces of the reference load
acceleration a_m(q_ref, qd_ref, qdd_ref) and the nominal load mass, zero before the grasp time
t_g (the time-event rule of ``timing``); the disturbance T_d and the true load mass are unknown
to it.

``bsmc_torque`` and ``nominal_model_term`` are the array interfaces of the float code. The names
of the shared core (``ControllerOutput``, ``NominalModel``, ``validate_inputs``,
``switching_function``, ``matrix_blocks``, ``INPUT_NAMES``, ``Blocks``) are also importable from
here, where they were defined before ``sliding_mode`` existed.

Sampling: ``step(t, h, ...)`` evaluates the law at the communication point t from the inputs at
t; the torque is held over [t, t + h) by the caller (zero-order hold). BSMC has no state.
"""

from __future__ import annotations

import numpy as np

from .errors import InputError
from .sliding_mode import (INPUT_NAMES, Blocks, ControllerOutput, NominalModel,  # noqa: F401
                           checked_inputs, controller_output, matrix_blocks, saturated,
                           sliding_mode_law, switching_function, validate_inputs)
from .vectors import four_floats


def bsmc_torque(q, qd, q_ref, qd_ref, qdd_ref, K_hat, c1: float, c2: float, lam, sigma: float,
                M, Mdot, switching: str = "sign", boundary_layer: float = 0.01,
                mdot_term: bool = True) -> tuple[np.ndarray, np.ndarray]:
    """The sliding-mode law, eqs (11)-(21) with the M-dot z2 term, on arrays: returns
    (tau [N m], s [N m s]), each shape (4,) (``sliding_mode.sliding_mode_law``).

    Parameters
    ----------
    q, qd : (4,) measured state [rad, rad/s].
    q_ref, qd_ref, qdd_ref : (4,) reference [rad, rad/s, rad/s^2].
    K_hat : (4,) estimate of K = P F - C - beta qd - T_d [N m].
    c1 : virtual-control gain [1/s];  c2 : switching gain [N m].
    lam : (4,) diagonal of lambda [N m s/rad];  sigma : regulariser [N^2 m^2 s^2].
    M, Mdot : (4, 4) model mass matrix and its time derivative, block diagonal and symmetric
        like every M of this robot (Mdot unused, may be None, when ``mdot_term`` is False).
    switching, boundary_layer : sw = sign, tanh(s/eps) or sat(s/eps); eps [N m s].
    mdot_term : include M_dot z2 (False: the paper-literal eq. 21).
    """
    tau, s = sliding_mode_law(
        four_floats(q), four_floats(qd), four_floats(q_ref), four_floats(qd_ref),
        four_floats(qdd_ref), four_floats(K_hat), float(c1), float(c2), four_floats(lam),
        float(sigma), matrix_blocks(M), matrix_blocks(Mdot) if mdot_term else None, switching,
        boundary_layer)
    return np.array(tau), np.array(s)


def nominal_model_term(t: float, q, qd, q_ref, qd_ref, qdd_ref, robot) -> np.ndarray:
    """K_hat = P(q) F_hat - C(q, qd) - beta qd [N m], shape (4,), the BSMC's nominal model.

    F_hat = grasp_forces(a_m_ref, robot.load_mass) with a_m_ref the load acceleration of the
    reference motion, from the grasp time t_g on (``timing.event_reached``); F_hat = 0 before.
    """
    return np.array(NominalModel(robot).k_hat(float(t), four_floats(q), four_floats(qd),
                                              four_floats(q_ref), four_floats(qd_ref),
                                              four_floats(qdd_ref)))


class BsmcController:
    """BSMC with the nominal model as K_hat and constant gains (stateless).

    Parameters
    ----------
    params : BsmcParams (gains, switching, the nominal robot model ``params.robot``).
    """

    def __init__(self, params) -> None:
        self.params = params
        self._lam = [float(v) for v in params.lam]
        self._model = NominalModel(params.robot)
        self._c1 = float(params.c1_nominal)
        self._c2 = float(params.c2_nominal)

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
        return controller_output(self.step_values(t, h, q, qd, q_ref, qd_ref, qdd_ref))

    def step_values(self, t: float, h: float, q, qd, q_ref, qd_ref, qdd_ref) -> tuple:
        """``step`` as ten floats, tau (4), s (4), c1, c2: one tuple for an FMU's output
        buffer."""
        q, qd, q_ref, qd_ref, qdd_ref = checked_inputs(t, h, q, qd, q_ref, qd_ref, qdd_ref)
        p = self.params
        model = self._model
        tau, s = sliding_mode_law(q, qd, q_ref, qd_ref, qdd_ref,
                                  model.k_hat(float(t), q, qd, q_ref, qd_ref, qdd_ref), self._c1,
                                  self._c2, self._lam, p.sigma, model.mass_blocks(q),
                                  model.mass_derivative_blocks(q, qd) if p.mdot_term else None,
                                  p.switching, p.boundary_layer, t)
        tau = saturated(tau, p.tau_max, p.tau_limit, t)
        return (tau[0], tau[1], tau[2], tau[3], s[0], s[1], s[2], s[3], self._c1, self._c2)
