"""Kinematics against finite differences and its own inverse (spec section 1)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from dualarm import kinematics as kin
from dualarm.errors import UnreachableError
from dualarm.params import RobotParams

P = RobotParams()
# an asymmetric geometry, so that swapped link lengths or arms cannot pass unnoticed
P_ODD = RobotParams(l=(0.55, 0.4, 0.45, 0.6), k=(0.2, 0.2, 0.2, 0.2), d1=0.25, d2=0.35)
SEEDS = range(6)


def _random_state(seed: int):
    rng = np.random.default_rng(seed)
    return (rng.uniform(-math.pi, math.pi, 4), rng.normal(0.0, 1.5, 4),
            rng.normal(0.0, 5.0, 4))


@pytest.mark.parametrize("p", [P, P_ODD], ids=["nominal", "odd"])
@pytest.mark.parametrize("seed", SEEDS)
@pytest.mark.parametrize("arm", [1, 2])
@pytest.mark.parametrize("elbow", [1.0, -1.0])
def test_ik_then_fk_round_trip(p, seed, arm, elbow):
    rng = np.random.default_rng(seed)
    la, lb = p.l[2 * arm - 2], p.l[2 * arm - 1]
    base_x = 0.5 * p.d2 if arm == 1 else -0.5 * p.d2
    # a reachable point, away from the singular inner and outer circles
    qb = elbow * rng.uniform(0.2, math.pi - 0.2)
    qa = rng.uniform(-math.pi, math.pi)
    x = base_x + la * math.cos(qa) + lb * math.cos(qa + qb)
    y = la * math.sin(qa) + lb * math.sin(qa + qb)
    qa_ik, qb_ik = kin.arm_inverse_kinematics(x, y, base_x, la, lb, elbow, arm)
    q = np.zeros(4)
    q[2 * arm - 2], q[2 * arm - 1] = qa_ik, qb_ik
    hand = kin.hand_positions(q, p)[arm - 1]
    # a few roundings of O(1) trig values: 1e-12 m is ~1e4 ulp of 0.5 m, ample and still tight
    assert hand == pytest.approx([x, y], abs=1e-12)
    assert math.sin(qb_ik) * elbow > 0.0
    # same angles modulo 2 pi (well-conditioned away from the singularity: 1e-9 rad)
    assert math.remainder(qa_ik - qa, 2 * math.pi) == pytest.approx(0.0, abs=1e-9)
    assert math.remainder(qb_ik - qb, 2 * math.pi) == pytest.approx(0.0, abs=1e-9)


@pytest.mark.parametrize("arm", [1, 2])
def test_unreachable_point_names_the_arm(arm):
    la, lb = P.l[0], P.l[1]
    with pytest.raises(UnreachableError, match=f"arm {arm} cannot reach"):
        kin.arm_inverse_kinematics(2.0, 0.5, 0.15, la, lb, 1.0, arm)


def test_singular_point_raises():
    # fully stretched arm: on the outer boundary, sin q_b = 0
    with pytest.raises(UnreachableError, match="arm 2 is singular"):
        kin.arm_inverse_kinematics(-0.15 + 1.0, 0.0, -0.15, 0.5, 0.5, -1.0, 2)


@pytest.mark.parametrize("p", [P, P_ODD], ids=["nominal", "odd"])
@pytest.mark.parametrize("seed", SEEDS)
def test_hand_jacobians_vs_central_differences(p, seed):
    q, _, _ = _random_state(seed)
    ja, jb = kin.hand_jacobians(q, p)
    jac = np.zeros((4, 4))
    jac[0:2, 0:2], jac[2:4, 2:4] = ja, jb
    h = 1e-6
    fd = np.zeros((4, 4))
    for j in range(4):
        dq = np.zeros(4)
        dq[j] = h
        fd[:, j] = ((kin.hand_positions(q + dq, p) - kin.hand_positions(q - dq, p)) / (2 * h)
                    ).ravel()
    # central difference: truncation h^2 |f'''| / 6 ~ 2e-13, rounding eps |f| / h ~ 1e-10
    np.testing.assert_allclose(jac, fd, rtol=0, atol=1e-8)


@pytest.mark.parametrize("p", [P, P_ODD], ids=["nominal", "odd"])
@pytest.mark.parametrize("seed", SEEDS)
def test_jacobian_derivatives_vs_central_differences(p, seed):
    q, qd, _ = _random_state(seed)
    jda, jdb = kin.hand_jacobian_derivatives(q, qd, p)
    h = 1e-6
    plus, minus = kin.hand_jacobians(q + h * qd, p), kin.hand_jacobians(q - h * qd, p)
    # along q(t) = q + qd t; truncation h^2 |qd|^3 ~ 1e-11, rounding eps / h ~ 1e-10
    np.testing.assert_allclose(jda, (plus[0] - minus[0]) / (2 * h), rtol=0, atol=1e-8)
    np.testing.assert_allclose(jdb, (plus[1] - minus[1]) / (2 * h), rtol=0, atol=1e-8)


@pytest.mark.parametrize("seed", SEEDS)
def test_load_acceleration_vs_second_difference(seed):
    q, qd, qdd = _random_state(seed)
    h = 1e-4

    def centre(t):
        return kin.load_centre(q + qd * t + 0.5 * qdd * t * t, P)

    fd = (centre(h) - 2.0 * centre(0.0) + centre(-h)) / (h * h)
    # second difference: truncation h^2 |f''''| / 12 ~ 1e-7, rounding 4 eps |f| / h^2 ~ 1e-7
    np.testing.assert_allclose(kin.load_acceleration(q, qd, qdd, P), fd, rtol=0, atol=2e-6)


def test_load_centre_at_a_grasp_posture():
    # hands placed exactly d1 apart: both estimates of the load centre coincide
    xm, ym = 0.1, 0.7
    q1, q2 = kin.arm_inverse_kinematics(xm + 0.1, ym, 0.15, 0.5, 0.5, 1.0, 1)
    q3, q4 = kin.arm_inverse_kinematics(xm - 0.1, ym, -0.15, 0.5, 0.5, -1.0, 2)
    q = np.array([q1, q2, q3, q4])
    hands = kin.hand_positions(q, P)
    assert hands[0] - [0.5 * P.d1, 0.0] == pytest.approx(hands[1] + [0.5 * P.d1, 0.0], abs=1e-12)
    assert kin.load_centre(q, P) == pytest.approx([xm, ym], abs=1e-12)
