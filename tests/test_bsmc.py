"""The BSMC law and controller (dualarm.bsmc) against hand computations and the plant."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

from dualarm import dynamics, kinematics
from dualarm.bsmc import (BsmcController, ControllerOutput, NominalModel,
                          bsmc_torque, nominal_model_term, validate_inputs)
from dualarm.errors import InputError
from dualarm.params import BsmcParams, RobotParams
from dualarm.timing import EVENT_TIME_TOLERANCE as GRASP_TIME_TOLERANCE

P = BsmcParams()
ROBOT = RobotParams()
LAM = np.array(P.lam)


def _state(seed):
    """A generic state and reference near the initial posture."""
    rng = np.random.default_rng(seed)
    q = np.array(ROBOT.q0) + rng.normal(0, 0.2, 4)
    return (q, rng.normal(0, 0.5, 4), q + rng.normal(0, 0.05, 4), rng.normal(0, 0.5, 4),
            rng.normal(0, 2.0, 4))


def _independent_law(q, qd, q_ref, qd_ref, qdd_ref, K, c1, c2, lam, sigma, M, Mdot, sw):
    """Eqs (11)-(21) + M-dot z2, written out joint by joint with Python floats."""
    z1 = [q[i] - q_ref[i] for i in range(4)]
    alpha = [-c1 * z1[i] + qd_ref[i] for i in range(4)]
    z2 = [qd[i] - alpha[i] for i in range(4)]
    s = [lam[i] * z1[i] + sum(M[i][j] * z2[j] for j in range(4)) for i in range(4)]
    z1_dot = [qd[i] - qd_ref[i] for i in range(4)]
    alpha_dot = [-c1 * z1_dot[i] + qdd_ref[i] for i in range(4)]
    z1z2 = sum(z1[i] * z2[i] for i in range(4))
    ss = sum(v * v for v in s)
    tau = [-(s[i] * z1z2 / (ss + sigma) + c2 * sw(s[i]) + lam[i] * z1_dot[i] + K[i]
             + sum(Mdot[i][j] * z2[j] for j in range(4))
             - sum(M[i][j] * alpha_dot[j] for j in range(4))) for i in range(4)]
    return np.array(tau), np.array(s)


SWITCHING = {
    "sign": lambda v: float(v > 0) - float(v < 0),
    "tanh": lambda v: math.tanh(v / 0.01),
    "sat": lambda v: max(-1.0, min(1.0, v / 0.01)),
}


def test_law_by_hand_at_a_small_state():
    # q - q_ref = (0.1, 0, 0, 0), qd = qd_ref = qdd_ref = 0, K = 0, M = I, M_dot = 0, c1 = 10,
    # c2 = 3, lam = 5, sigma = 1e-3: z1 = (0.1, 0, 0, 0), alpha = (-1, 0, 0, 0),
    # z2 = (1, 0, 0, 0), s = 5 * 0.1 + 1 = (1.5, 0, 0, 0), z1'z2 = 0.1, s's = 2.25,
    # z1_dot = alpha_dot = 0: tau_1 = -(1.5 * 0.1 / 2.251 + 3 * 1), tau_2..4 = 0.
    z = np.zeros(4)
    tau, s = bsmc_torque(np.array([0.1, 0, 0, 0]), z, z, z, z, z, 10.0, 3.0, np.full(4, 5.0),
                         1e-3, np.eye(4), np.zeros((4, 4)))
    np.testing.assert_allclose(s, [1.5, 0, 0, 0], rtol=1e-15, atol=1e-15)   # rounding only
    np.testing.assert_allclose(tau, [-(0.15 / 2.251 + 3.0), 0, 0, 0], rtol=1e-14, atol=1e-15)


@pytest.mark.parametrize("switching", ["sign", "tanh", "sat"])
@pytest.mark.parametrize("seed", [0, 1, 2])
def test_law_matches_independent_formula(seed, switching):
    q, qd, q_ref, qd_ref, qdd_ref = _state(seed)
    K = np.random.default_rng(seed + 10).normal(0, 2, 4)
    M = dynamics.mass_matrix(q, ROBOT)
    Mdot = dynamics.mass_matrix_derivative(q, qd, ROBOT)
    tau, s = bsmc_torque(q, qd, q_ref, qd_ref, qdd_ref, K, 12.0, 2.5, LAM, 1e-3, M, Mdot,
                         switching, 0.01)
    tau_ref, s_ref = _independent_law(q, qd, q_ref, qd_ref, qdd_ref, K, 12.0, 2.5, LAM, 1e-3,
                                      M, Mdot, SWITCHING[switching])
    # Same terms summed in a different order; |tau| ~ 10 N m: 1e-12 is ~100 ulps.
    np.testing.assert_allclose(s, s_ref, rtol=0, atol=1e-13)
    np.testing.assert_allclose(tau, tau_ref, rtol=0, atol=1e-12)


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_paper_literal_differs_by_mdot_z2(seed):
    q, qd, q_ref, qd_ref, qdd_ref = _state(seed)
    K = np.zeros(4)
    M = dynamics.mass_matrix(q, ROBOT)
    Mdot = dynamics.mass_matrix_derivative(q, qd, ROBOT)
    tau, _ = bsmc_torque(q, qd, q_ref, qd_ref, qdd_ref, K, 10.0, 3.0, LAM, 1e-3, M, Mdot)
    tau_lit, _ = bsmc_torque(q, qd, q_ref, qd_ref, qdd_ref, K, 10.0, 3.0, LAM, 1e-3, M, None,
                             mdot_term=False)
    z2 = qd - (-10.0 * (q - q_ref) + qd_ref)
    # tau = -(u + M_dot z2) vs tau_lit = -u: one rounding of the final sum.
    np.testing.assert_allclose(tau_lit - tau, Mdot @ z2, rtol=0, atol=1e-13)
    assert np.max(np.abs(Mdot @ z2)) > 1e-3        # the term is not trivially zero here


# --- the nominal model term -------------------------------------------------------------------

def test_nominal_model_before_grasp_has_no_forces():
    q, qd, q_ref, qd_ref, qdd_ref = _state(3)
    K = nominal_model_term(1.0, q, qd, q_ref, qd_ref, qdd_ref, ROBOT)
    np.testing.assert_array_equal(K, -dynamics.coriolis(q, qd, ROBOT)
                                  - dynamics.friction(qd, ROBOT))


@pytest.mark.parametrize("dt, grasped", [(0.0, True), (-0.5 * GRASP_TIME_TOLERANCE, True),
                                         (-1e-6, False), (1.0, True)])
def test_nominal_model_grasp_forces_from_reference(dt, grasped):
    q, qd, q_ref, qd_ref, qdd_ref = _state(4)
    K = nominal_model_term(ROBOT.t_grasp + dt, q, qd, q_ref, qd_ref, qdd_ref, ROBOT)
    base = -dynamics.coriolis(q, qd, ROBOT) - dynamics.friction(qd, ROBOT)
    if grasped:
        a_ref = kinematics.load_acceleration(q_ref, qd_ref, qdd_ref, ROBOT)
        F = dynamics.grasp_forces(a_ref, ROBOT.load_mass, ROBOT)
        # P F added to the same base: one rounding of the sum.
        np.testing.assert_allclose(K, base + dynamics.force_map(q, ROBOT) @ F, rtol=0,
                                   atol=1e-13)
        assert np.max(np.abs(K - base)) > 0.1      # the forces matter (m g / (2 mu) ~ 6 N)
    else:
        np.testing.assert_array_equal(K, base)


# --- the sliding identity through the plant ---------------------------------------------------

def _rk4(q, qd, tau, tau_dist, dt):
    def f(x):
        qdd, _ = dynamics.forward_dynamics(x[:4], x[4:], tau, tau_dist, 0.0, False, ROBOT)
        return np.concatenate([x[4:], qdd])
    x = np.concatenate([q, qd])
    k1 = f(x)
    k2 = f(x + 0.5 * dt * k1)
    k3 = f(x + 0.5 * dt * k2)
    k4 = f(x + dt * k3)
    x = x + dt / 6.0 * (k1 + 2 * k2 + 2 * k3 + k4)
    return x[:4], x[4:]


def _polynomial_reference(t):
    """q_ref = a + b t + c t^2 / 2 + d t^3 / 6 with analytic rates."""
    a = np.array(ROBOT.q0) + np.array([0.05, -0.03, 0.02, 0.04])
    b, c, d = np.array([0.3, -0.2, 0.1, 0.4]), np.array([1.0, -2.0, 0.5, 1.5]), \
        np.array([-3.0, 2.0, 1.0, -1.0])
    return (a + b * t + c * t ** 2 / 2 + d * t ** 3 / 6, b + c * t + d * t ** 2 / 2, c + d * t)


@pytest.mark.parametrize("switching", ["sign", "tanh"])
def test_sliding_identity_with_true_model(switching):
    # Before the grasp (F = 0) the plant's K = -C - beta qd - T_d is known exactly. With
    # K_hat = K and the exact M the law gives s_dot = -s z1'z2 / (s's + sigma) - c2 sw(s).
    # s(t) = lam z1 + M(q) z2 is differenced centrally over +-dt with tau held at tau(t0).
    t0, dt, c1, c2, sigma = 0.3, 1e-4, 10.0, 3.0, 1e-3
    q = np.array(ROBOT.q0)
    qd = np.array([0.4, -0.3, 0.2, 0.5])
    tau_dist = np.array([0.7, -0.4, 0.3, 0.2])
    q_ref, qd_ref, qdd_ref = _polynomial_reference(t0)
    K = -dynamics.coriolis(q, qd, ROBOT) - dynamics.friction(qd, ROBOT) - tau_dist
    M = dynamics.mass_matrix(q, ROBOT)
    Mdot = dynamics.mass_matrix_derivative(q, qd, ROBOT)
    tau, s0 = bsmc_torque(q, qd, q_ref, qd_ref, qdd_ref, K, c1, c2, LAM, sigma, M, Mdot,
                          switching, 0.01)

    def s_at(sign):
        qn, qdn = _rk4(q, qd, tau, tau_dist, sign * dt)
        qr, qdr, _ = _polynomial_reference(t0 + sign * dt)
        z1 = qn - qr
        z2 = qdn - (-c1 * z1 + qdr)
        return LAM * z1 + dynamics.mass_matrix(qn, ROBOT) @ z2

    s_dot = (s_at(+1) - s_at(-1)) / (2 * dt)
    z1 = q - q_ref
    z2 = qd - (-c1 * z1 + qd_ref)
    sw = np.sign(s0) if switching == "sign" else np.tanh(s0 / 0.01)
    expected = -s0 * (z1 @ z2) / (s0 @ s0 + sigma) - c2 * sw
    # Central difference: truncation dt^2 |s'''| / 6, measured 3.1e-6 N m here (it scales as
    # dt^2: 1.3e-5 at dt = 2e-4, 7.9e-7 at 5e-5, so |s'''| ~ 2e3); RK4 error ~dt^5 and
    # rounding ~1e-16 / dt = 1e-12 are negligible. Dropping M_dot z2 (0.05-0.23 N m here)
    # would fail by four orders of magnitude: 1e-5 N m.
    np.testing.assert_allclose(s_dot, expected, rtol=0, atol=1e-5)
    assert np.min(np.abs(expected)) > 0.1          # a non-trivial identity


# --- the controller ---------------------------------------------------------------------------

@pytest.mark.parametrize("t", [0.5, 3.0])
def test_controller_step_is_law_plus_nominal_model(t):
    q, qd, q_ref, qd_ref, qdd_ref = _state(5)
    out = BsmcController(P).step(t, 1e-3, q, qd, q_ref, qd_ref, qdd_ref)
    assert isinstance(out, ControllerOutput)
    K = nominal_model_term(t, q, qd, q_ref, qd_ref, qdd_ref, ROBOT)
    tau, s = bsmc_torque(q, qd, q_ref, qd_ref, qdd_ref, K, P.c1_nominal, P.c2_nominal, LAM,
                         P.sigma, dynamics.mass_matrix(q, ROBOT),
                         dynamics.mass_matrix_derivative(q, qd, ROBOT))
    np.testing.assert_array_equal(out.tau, tau)      # the same functions: bit for bit
    np.testing.assert_array_equal(out.s, s)
    assert (out.c1, out.c2) == (P.c1_nominal, P.c2_nominal)


def test_controller_paper_literal_option():
    q, qd, q_ref, qd_ref, qdd_ref = _state(6)
    out = BsmcController(P).step(3.0, 1e-3, q, qd, q_ref, qd_ref, qdd_ref)
    lit = BsmcController(dataclasses.replace(P, mdot_term=False)).step(
        3.0, 1e-3, q, qd, q_ref, qd_ref, qdd_ref)
    z2 = qd - (-P.c1_nominal * (q - q_ref) + qd_ref)
    # One rounding of the final sum (|tau| ~ 10 N m).
    np.testing.assert_allclose(lit.tau - out.tau,
                               dynamics.mass_matrix_derivative(q, qd, ROBOT) @ z2,
                               rtol=0, atol=1e-13)


def test_controller_is_stateless():
    ctrl = BsmcController(P)
    args = _state(7)
    first = ctrl.step(3.0, 1e-3, *args)
    assert ctrl.get_state() == {}
    ctrl.set_state({})
    ctrl.reset()
    np.testing.assert_array_equal(ctrl.step(3.0, 1e-3, *args).tau, first.tau)


@pytest.mark.parametrize("bad", [math.nan, math.inf, -math.inf])
@pytest.mark.parametrize("row, name", list(enumerate(["q", "qd", "q_ref", "qd_ref",
                                                       "qdd_ref"])))
@pytest.mark.parametrize("joint", [0, 2])
def test_non_finite_input_raises_naming_it(row, name, joint, bad):
    args = [a.copy() for a in _state(8)]
    args[row][joint] = bad
    with pytest.raises(InputError, match=rf"^{name}\[{joint + 1}\]={bad!r} is not finite"):
        BsmcController(P).step(3.0, 1e-3, *args)


@pytest.mark.parametrize("h", [0.0, -1e-3, math.nan, math.inf])
def test_bad_step_size_raises(h):
    with pytest.raises(InputError, match="step size h="):
        BsmcController(P).step(3.0, h, *_state(9))


def test_non_finite_time_raises():
    with pytest.raises(InputError, match="t=nan"):
        validate_inputs(math.nan, 1e-3, *_state(9))


def test_wrong_shape_raises():
    q, qd, q_ref, qd_ref, qdd_ref = _state(9)
    with pytest.raises(InputError, match=r"qd_ref must have shape \(4,\)"):
        BsmcController(P).step(3.0, 1e-3, q, qd, q_ref, qd_ref[:3], qdd_ref)


# --- the scalar block form of the nominal model -----------------------------------------------

@pytest.mark.parametrize("literal", [False, True])
@pytest.mark.parametrize("seed", range(5))
def test_nominal_model_blocks_equal_the_dynamics_matrices(seed, literal):
    # NominalModel is the 2x2-block form of the dynamics/kinematics functions on floats: the same
    # expressions, so equal to rounding (1e-13 for entries of size ~1-10).
    robot = RobotParams(paper_literal=literal)
    model = NominalModel(robot)
    q, qd, q_ref, qd_ref, qdd_ref = _state(seed)
    m11, m12, m22, m33, m34, m44 = model.mass_blocks(q.tolist())
    M = np.zeros((4, 4))
    M[:2, :2] = [[m11, m12], [m12, m22]]
    M[2:, 2:] = [[m33, m34], [m34, m44]]
    np.testing.assert_allclose(M, dynamics.mass_matrix(q, robot), rtol=0, atol=1e-13)
    n11, n12, n22, n33, n34, n44 = model.mass_derivative_blocks(q.tolist(), qd.tolist())
    Mdot = np.zeros((4, 4))
    Mdot[:2, :2] = [[n11, n12], [n12, n22]]
    Mdot[2:, 2:] = [[n33, n34], [n34, n44]]
    np.testing.assert_allclose(Mdot, dynamics.mass_matrix_derivative(q, qd, robot), rtol=0,
                               atol=1e-13)
    args = [v.tolist() for v in (q, qd, q_ref, qd_ref, qdd_ref)]
    # Before the grasp: -C - beta qd; after it P(q) F_hat is added, F_hat from the reference's
    # load acceleration (kinematics) and dynamics.grasp_forces.
    np.testing.assert_allclose(model.k_hat(1.0, *args), -dynamics.coriolis(q, qd, robot)
                               - dynamics.friction(qd, robot), rtol=0, atol=1e-13)
    a_ref = kinematics.load_acceleration(q_ref, qd_ref, qdd_ref, robot)
    expected = (-dynamics.coriolis(q, qd, robot) - dynamics.friction(qd, robot)
                + dynamics.force_map(q, robot) @ dynamics.grasp_forces(a_ref, robot.load_mass,
                                                                        robot))
    np.testing.assert_allclose(model.k_hat(3.0, *args), expected, rtol=0, atol=1e-13)


def test_law_rejects_a_mass_matrix_that_is_not_block_diagonal():
    q, qd, q_ref, qd_ref, qdd_ref = _state(0)
    M = np.eye(4)
    M[0, 2] = M[2, 0] = 0.1
    with pytest.raises(ValueError, match="block-diagonal"):
        bsmc_torque(q, qd, q_ref, qd_ref, qdd_ref, np.zeros(4), 10.0, 3.0, LAM, 1e-3, M,
                    np.zeros((4, 4)))


def test_list_inputs_give_the_array_result():
    # The fast path (float64 arrays) and numpy's conversion of other inputs agree bit for bit.
    args = _state(10)
    a = BsmcController(P).step(3.0, 1e-3, *args)
    b = BsmcController(P).step(3.0, 1e-3, *[v.tolist() for v in args])
    np.testing.assert_array_equal(a.tau, b.tau)
    np.testing.assert_array_equal(validate_inputs(3.0, 1e-3, *args), np.array(args))
