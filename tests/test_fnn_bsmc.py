"""The FNN-BSMC controller (dualarm.fnn_bsmc): sampling, adaptation, gain filter, state."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

from dualarm import dynamics
from dualarm.bsmc import bsmc_torque
from dualarm.errors import InputError
from dualarm.fnn_bsmc import FnnBsmcController
from dualarm.fuzzy import FuzzyGainModifier
from dualarm.params import FnnBsmcParams

P = FnnBsmcParams()
ROBOT = P.robot
LAM = np.array(P.lam)
H_STEP = 1e-3


def _inputs(seed):
    rng = np.random.default_rng(seed)
    q = np.array(ROBOT.q0) + rng.normal(0, 0.2, 4)
    return (q, rng.normal(0, 0.5, 4), q + rng.normal(0, 0.05, 4), rng.normal(0, 0.5, 4),
            rng.normal(0, 2.0, 4))


def _hand_H(Z):
    """Activations written out with scalar arithmetic (centres on the diagonal, eta = 3)."""
    out = []
    for j in range(P.n_neurons):
        level = -1.0 + 2.0 * j / (P.n_neurons - 1)
        total = 0.0
        for i in range(12):
            centre = P.z_centre[i] if i < 4 else 0.0
            total += ((Z[i] - centre) / P.z_scale[i // 4] - level) ** 2
        out.append(math.exp(-total / P.eta ** 2))
    return np.array(out)


def _law(args, K_hat, c1, c2):
    q, qd = args[0], args[1]
    return bsmc_torque(*args, K_hat, c1, c2, LAM, P.sigma, dynamics.mass_matrix(q, ROBOT),
                       dynamics.mass_matrix_derivative(q, qd, ROBOT))


def test_first_step_has_zero_estimate_and_raw_gains():
    ctrl = FnnBsmcController(P)
    args = _inputs(0)
    out = ctrl.step(0.5, H_STEP, *args)
    c1, c2 = FuzzyGainModifier(P).gains(args[0][0] - args[2][0], args[1][0] - args[3][0])
    assert (out.c1, out.c2) == (c1, c2)              # the filter starts at the raw value
    tau, s = _law(args, np.zeros(4), c1, c2)         # W_hat(0) = 0
    np.testing.assert_array_equal(out.tau, tau)      # the same functions: bit for bit
    np.testing.assert_array_equal(out.s, s)


def test_one_adaptation_step_by_hand():
    ctrl = FnnBsmcController(P)
    a0, a1 = _inputs(1), _inputs(2)
    out0 = ctrl.step(0.0, H_STEP, *a0)
    H0 = _hand_H(np.concatenate([a0[0], a0[1], a0[4]]))
    # Euler with H and s of t_0, W_0 = 0: W_1 = h Gamma H_0 s_0'.
    W1 = H_STEP * P.gamma * np.outer(H0, out0.s)
    # H by hand vs the module: ~1e-13 relative; W ~ 0.1: 1e-14 absolute.
    np.testing.assert_allclose(ctrl.W, W1, rtol=1e-12, atol=1e-14)
    out1 = ctrl.step(H_STEP, H_STEP, *a1)
    H1 = _hand_H(np.concatenate([a1[0], a1[1], a1[4]]))
    # tau_1 uses W_1 (the estimate before this step's update): K_hat = W_1' H_1.
    tau1, s1 = _law(a1, W1.T @ H1, out1.c1, out1.c2)
    np.testing.assert_allclose(out1.tau, tau1, rtol=0, atol=1e-12)   # rounding of K_hat
    W2 = W1 + H_STEP * P.gamma * (np.outer(H1, s1) - P.delta * W1)
    np.testing.assert_allclose(ctrl.W, W2, rtol=1e-12, atol=1e-14)


def test_gain_filter_exact_discretisation():
    ctrl = FnnBsmcController(P)
    fm = FuzzyGainModifier(P)
    a0, a1 = _inputs(3), _inputs(4)
    out0 = ctrl.step(0.0, H_STEP, *a0)
    out1 = ctrl.step(H_STEP, H_STEP, *a1)
    raw1 = fm.gains(a1[0][0] - a1[2][0], a1[1][0] - a1[3][0])
    k = 1.0 - math.exp(-H_STEP / P.fuzzy_time_constant)
    assert out1.c1 == pytest.approx(out0.c1 + k * (raw1[0] - out0.c1), abs=1e-14)  # rounding
    assert out1.c2 == pytest.approx(out0.c2 + k * (raw1[1] - out0.c2), abs=1e-14)
    assert abs(out1.c1 - raw1[0]) > 1e-3 or abs(out1.c2 - raw1[1]) > 1e-3  # filter acts


def test_zero_time_constant_means_no_filter():
    ctrl = FnnBsmcController(dataclasses.replace(P, fuzzy_time_constant=0.0))
    fm = FuzzyGainModifier(P)
    ctrl.step(0.0, H_STEP, *_inputs(3))
    a1 = _inputs(4)
    out = ctrl.step(H_STEP, H_STEP, *a1)
    assert (out.c1, out.c2) == fm.gains(a1[0][0] - a1[2][0], a1[1][0] - a1[3][0])


def test_fuzzy_off_uses_nominal_gains():
    ctrl = FnnBsmcController(dataclasses.replace(P, fuzzy=False, c1_nominal=7.0,
                                                 c2_nominal=2.0))
    for k in range(3):
        out = ctrl.step(k * H_STEP, H_STEP, *_inputs(k))
        assert (out.c1, out.c2) == (7.0, 2.0)


def test_gains_stay_in_universes_along_a_run():
    ctrl = FnnBsmcController(P)
    rng = np.random.default_rng(5)
    q, qd, q_ref, qd_ref, qdd_ref = _inputs(5)
    for k in range(50):
        out = ctrl.step(k * H_STEP, H_STEP, q + rng.normal(0, 0.1, 4), qd, q_ref, qd_ref,
                        qdd_ref)
        # The filter is a convex combination of values inside the universes.
        assert P.c1_min <= out.c1 <= P.c1_max and P.c2_min <= out.c2 <= P.c2_max


def _run(ctrl, k0, n):
    outs = []
    for k in range(k0, k0 + n):
        outs.append(ctrl.step(k * H_STEP, H_STEP, *_inputs(100 + k)))
    return outs


def test_state_round_trip_bit_for_bit():
    ctrl = FnnBsmcController(P)
    _run(ctrl, 0, 5)
    saved = ctrl.get_state()
    first = _run(ctrl, 5, 5)
    # get_state hands out copies: stepping on did not change the saved W.
    assert not np.array_equal(saved["W"], ctrl.W)
    ctrl.set_state(saved)
    again = _run(ctrl, 5, 5)
    for a, b in zip(first, again):
        np.testing.assert_array_equal(a.tau, b.tau)
        np.testing.assert_array_equal(a.s, b.s)
        assert (a.c1, a.c2) == (b.c1, b.c2)


def test_state_restored_into_a_fresh_instance():
    ctrl = FnnBsmcController(P)
    _run(ctrl, 0, 3)
    saved = ctrl.get_state()
    other = FnnBsmcController(P)
    other.set_state(saved)
    saved["W"][:] = 0.0            # set_state copied: mutating the dict afterwards is harmless
    for a, b in zip(_run(ctrl, 3, 3), _run(other, 3, 3)):
        np.testing.assert_array_equal(a.tau, b.tau)


def test_first_step_flag_is_part_of_the_state():
    ctrl = FnnBsmcController(P)
    fresh = ctrl.get_state()
    _run(ctrl, 0, 3)
    ctrl.set_state(fresh)          # as after reset: the filter restarts at the raw value
    out = ctrl.step(0.0, H_STEP, *_inputs(100))
    reference = FnnBsmcController(P).step(0.0, H_STEP, *_inputs(100))
    np.testing.assert_array_equal(out.tau, reference.tau)
    assert (out.c1, out.c2) == (reference.c1, reference.c2)


def test_reset():
    ctrl = FnnBsmcController(P)
    first = _run(ctrl, 0, 3)
    ctrl.reset()
    np.testing.assert_array_equal(ctrl.W, np.zeros((P.n_neurons, 4)))
    for a, b in zip(first, _run(ctrl, 0, 3)):
        np.testing.assert_array_equal(a.tau, b.tau)


@pytest.mark.parametrize("state, match", [
    ({"c1": 1.0, "c2": 1.0, "first_step": False}, "lacks 'W'"),
    ({"W": np.zeros((3, 4)), "c1": 1.0, "c2": 1.0, "first_step": False}, "shape"),
])
def test_bad_state_raises(state, match):
    with pytest.raises(InputError, match=match):
        FnnBsmcController(P).set_state(state)


def test_paper_literal_option_differs_by_mdot_z2():
    args = _inputs(6)
    q, qd, q_ref, qd_ref, _ = args
    out = FnnBsmcController(P).step(0.0, H_STEP, *args)
    lit = FnnBsmcController(dataclasses.replace(P, mdot_term=False)).step(0.0, H_STEP, *args)
    z2 = qd - (-out.c1 * (q - q_ref) + qd_ref)
    # One rounding of the final sum (|tau| ~ 10 N m).
    np.testing.assert_allclose(lit.tau - out.tau,
                               dynamics.mass_matrix_derivative(q, qd, ROBOT) @ z2,
                               rtol=0, atol=1e-13)


@pytest.mark.parametrize("row, name", [(0, "q"), (2, "q_ref"), (4, "qdd_ref")])
def test_non_finite_input_raises_naming_it(row, name):
    args = [a.copy() for a in _inputs(7)]
    args[row][1] = math.nan
    ctrl = FnnBsmcController(P)
    with pytest.raises(InputError, match=rf"^{name}\[2\]=nan is not finite"):
        ctrl.step(0.0, H_STEP, *args)
    np.testing.assert_array_equal(ctrl.W, 0.0)   # a rejected step leaves the state alone


def test_bad_step_size_raises():
    with pytest.raises(InputError, match="step size h="):
        FnnBsmcController(P).step(0.0, 0.0, *_inputs(8))
