"""Property-based tests of the math package (hypothesis): finiteness, eq. (9), bounds.

Each property holds for every input drawn from the stated domain. The physical domain is the
workspace around q(0) = [pi/6, pi/2, pi, -2pi/3]: q within +-0.5 rad of q(0), |qd| <= 3 rad/s,
|tau| <= 20 N m, |tau_dist| <= 5 N m, load mass in [0, 1.5] kg, grasped or not. Wider domains
("any finite input") are used where the property is claimed for them.

Reproducibility: every test is ``derandomize=True`` (the examples are a fixed function of the test)
and the Monte Carlo census uses a fixed numpy seed, so CI sees the same inputs on every run.
``deadline=None``: the timings of single examples vary with the machine and are not the subject.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import HealthCheck, example, given, settings
from hypothesis import strategies as st

from dualarm import dynamics as dyn
from dualarm import kinematics as kin
from dualarm.bsmc import BsmcController, nominal_model_term
from dualarm.disturbance import NOISE_TERMS, DisturbanceSource
from dualarm.errors import DivergenceError, InputError
from dualarm.fnn_bsmc import FnnBsmcController
from dualarm.fuzzy import FuzzyGainModifier
from dualarm.params import (BsmcParams, DisturbanceParams, FnnBsmcParams, RobotParams,
                            TrajectoryParams)
from dualarm.rbf import input_normalisation, rbf_activations, rbf_centres
from dualarm.trajectory import Reference

P = RobotParams()
Q0 = np.array(P.q0)
FNN = FnnBsmcParams()
FUZZY = FuzzyGainModifier(FNN)
REFERENCES = {"constant": Reference(TrajectoryParams()),
              "quintic": Reference(TrajectoryParams(time_scaling="quintic"))}

#: eq. (9) residual bound, relative to the size of its terms (see test_forward_dynamics_eq9).
EQ9_RTOL = 1e-10


def _settings(n: int):
    return settings(max_examples=n, deadline=None, derandomize=True,
                    suppress_health_check=[HealthCheck.too_slow])


def _vec(lo: float, hi: float):
    return st.lists(st.floats(lo, hi, allow_nan=False, allow_infinity=False),
                    min_size=4, max_size=4).map(np.array)


def _near_q0(half_width: float = 0.5):
    return _vec(-half_width, half_width).map(lambda d: Q0 + d)


finite = st.floats(allow_nan=False, allow_infinity=False)


# --- forward dynamics, eq. (9) ----------------------------------------------------------------

def _eq9_residual(q, qd, qdd, tau, tau_dist, m, grasped):
    """(residual (4,), scale) of M qdd + C + beta qd - tau - P F(a_m(qdd)) + tau_dist.

    F is recomputed from the returned qdd with the matrix-valued functions (not the solver's
    scalar hot path), so the check is independent of the solver's internal forces.
    """
    mq = dyn.mass_matrix(q, P) @ qdd
    c = dyn.coriolis(q, qd, P)
    b = dyn.friction(qd, P)
    if grasped and m > 0.0:
        F = dyn.grasp_forces(kin.load_acceleration(q, qd, qdd, P), m, P)
        pf = dyn.force_map(q, P) @ F
    else:
        pf = np.zeros(4)
    res = mq + c + b - tau - pf + tau_dist
    scale = 1.0 + sum(float(np.abs(v).sum()) for v in (mq, c, b, tau, pf, tau_dist))
    return res, scale


@_settings(400)
@given(q=_near_q0(), qd=_vec(-3.0, 3.0), tau=_vec(-20.0, 20.0), tau_dist=_vec(-5.0, 5.0),
       m=st.floats(0.0, 1.5), grasped=st.booleans())
def test_forward_dynamics_eq9_or_divergence_error(q, qd, tau, tau_dist, m, grasped):
    # Tolerance EQ9_RTOL = 1e-10 of the terms' size [N m]. The closed-form grasp solve is exact
    # up to rounding in the reduced variable a (a few 1e-16 relative, more where the quadratic
    # is ill-conditioned); carried to torques it is multiplied by |P dF/da| <= (l1 + l2)(m +
    # m / (2 mu)) ~ 3.4 N m s^2/m at 1.5 kg, and the acceleration scale is at most ~16x the
    # torque scale (|J M^-1| with the smallest eigenvalue of an arm's M, ~0.06 kg m^2).
    # Observed: < 1e-14. (The Newton solve used before stopped at 1e-12 relative, ~5e-11 here.)
    try:
        qdd, F = dyn.forward_dynamics(q, qd, tau, tau_dist, m, grasped, P)
    except DivergenceError as exc:
        # Only the implicit (grasped, loaded) equation can lack a solution.
        assert grasped and m > 0.0
        assert "no solution" in str(exc)
        return
    assert np.isfinite(qdd).all() and np.isfinite(F).all()
    res, scale = _eq9_residual(q, qd, qdd, tau, tau_dist, m, grasped)
    assert np.abs(res).max() <= EQ9_RTOL * scale
    if not (grasped and m > 0.0):
        assert (F == 0.0).all()


def test_divergence_error_census():
    """How often eq. (9) has no solution in the physical domain (uniform Monte Carlo, seed 0).

    Hypothesis biases its draws towards the domain's corners, so its failure count is no
    estimate of the rate; this census samples the same box uniformly, always grasped.
    A DivergenceError must be a genuine absence of a solution: the closed-form solve examines
    both branches of the kink and every root of each, and it fails on exactly the 80 draws on
    which the Newton solve used before failed (checked when it replaced Newton); here the rate
    and the mass threshold are pinned.
    """
    rng = np.random.default_rng(0)
    n, failures, failed_masses = 4000, 0, []
    worst = 0.0
    for _ in range(n):
        q = Q0 + rng.uniform(-0.5, 0.5, 4)
        qd, tau = rng.uniform(-3.0, 3.0, 4), rng.uniform(-20.0, 20.0, 4)
        tau_dist, m = rng.uniform(-5.0, 5.0, 4), rng.uniform(0.0, 1.5)
        try:
            qdd, _ = dyn.forward_dynamics(q, qd, tau, tau_dist, m, True, P)
        except DivergenceError:
            failures += 1
            failed_masses.append(m)
            continue
        res, scale = _eq9_residual(q, qd, qdd, tau, tau_dist, m, True)
        worst = max(worst, float(np.abs(res).max() / scale))
    rate = failures / n
    print(f"DivergenceError in {failures}/{n} = {100 * rate:.2f} % of uniform draws; "
          f"lightest failing load {min(failed_masses, default=math.nan):.3f} kg; "
          f"worst relative eq. (9) residual {worst:.2e}")
    # Pinned from the census (2.1 % for 20000 draws, none below 1.07 kg): it changes only if
    # the model or the solver does.
    assert 0.005 <= rate <= 0.05
    assert min(failed_masses) > 1.0         # Case 2's 1.0 kg always has a solution here
    assert worst <= EQ9_RTOL


# --- controllers ------------------------------------------------------------------------------

def _controllers(fuzzy: bool = True, **limits):
    return (BsmcController(BsmcParams(**limits)),
            FnnBsmcController(FnnBsmcParams(fuzzy=fuzzy, **limits), n_grid=201))


@_settings(150)
@given(t=st.floats(0.0, 10.0), q=_near_q0(), qd=_vec(-50.0, 50.0), q_ref=_near_q0(),
       qd_ref=_vec(-5.0, 5.0), qdd_ref=_vec(-100.0, 100.0))
def test_controller_torque_finite_in_physical_range(t, q, qd, q_ref, qd_ref, qdd_ref):
    # |qd| up to max_joint_speed (50 rad/s), the plant's divergence bound.
    for ctrl in _controllers():
        for k in range(3):                  # three steps: the FNN's weights become non-zero
            out = ctrl.step(t + k * 1e-3, 1e-3, q, qd, q_ref, qd_ref, qdd_ref)
            assert np.isfinite(out.tau).all() and np.isfinite(out.s).all()
            assert FNN.c1_min <= out.c1 <= FNN.c1_max or isinstance(ctrl, BsmcController)
            assert FNN.c2_min <= out.c2 <= FNN.c2_max or isinstance(ctrl, BsmcController)


@_settings(100)
@given(t=st.floats(0.0, 10.0), x=st.lists(st.floats(-1e50, 1e50), min_size=20, max_size=20))
def test_controller_torque_finite_for_any_large_finite_input(t, x):
    # Any finite input up to 1e50 in magnitude: the law's products have at most three input
    # factors (C ~ qd^2, s z1'z2 / s's ~ x^3 / x^2), far below the float range (1.8e308).
    # (Beyond ~1e150, qd^2 sin q and s's overflow and the torque is inf or nan; the plant then
    # rejects it with an InputError. The review reports that.) The law's arithmetic is what is
    # checked, so without the torque limit; with the default limit such a torque is refused.
    q, qd, q_ref, qd_ref, qdd_ref = np.array(x).reshape(5, 4)
    for free, limited in zip(_controllers(tau_limit=math.inf), _controllers()):
        out = free.step(t, 1e-3, q, qd, q_ref, qd_ref, qdd_ref)
        assert np.isfinite(out.tau).all()
        if np.abs(out.tau).max() > limited.params.tau_limit:
            with pytest.raises(DivergenceError, match="beyond tau_limit"):
                limited.step(t, 1e-3, q, qd, q_ref, qd_ref, qdd_ref)
        else:
            assert list(limited.step(t, 1e-3, q, qd, q_ref, qd_ref, qdd_ref).tau) == \
                list(out.tau)


@_settings(150)
@given(t=st.floats(0.0, 10.0), q_ref=_near_q0(), qd_ref=_vec(-5.0, 5.0),
       qdd_ref=_vec(-100.0, 100.0))
def test_controller_torque_at_s_exactly_zero(t, q_ref, qd_ref, qdd_ref):
    # q = q_ref, qd = qd_ref: z1 = 0 and z2 = qd - qd_ref + c1 z1 = 0 exactly, so s = 0 exactly,
    # s's + sigma = sigma > 0, sign(0) = 0, and the law reduces to tau = M qdd_ref - K_hat.
    # Tolerance 1e-12 relative: the same terms summed in another order.
    for ctrl in _controllers():
        out = ctrl.step(t, 1e-3, q_ref, qd_ref, q_ref, qd_ref, qdd_ref)
        assert (out.s == 0.0).all()
        assert np.isfinite(out.tau).all()
        robot = ctrl.params.robot
        m_qdd = dyn.mass_matrix(q_ref, robot) @ qdd_ref
        k_hat = (nominal_model_term(t, q_ref, qd_ref, q_ref, qd_ref, qdd_ref, robot)
                 if isinstance(ctrl, BsmcController) else np.zeros(4))   # W_hat(0) = 0
        expected = m_qdd - k_hat
        scale = 1.0 + np.abs(m_qdd).sum() + np.abs(k_hat).sum()
        assert np.abs(out.tau - expected).max() <= 1e-12 * scale


@_settings(150)
@given(t=st.floats(0.0, 10.0), q_ref=_near_q0(), z1=_vec(-0.5, 0.5), qd_ref=_vec(-5.0, 5.0),
       qdd_ref=_vec(-100.0, 100.0))
def test_controller_torque_finite_at_s_round_off_zero(t, q_ref, z1, qd_ref, qdd_ref):
    # z1 != 0 and z2 = -M^-1 lam z1: s vanishes up to round-off while z1'z2 does not, the case
    # where sigma = 0 would divide by s's ~ 1e-30. With sigma the first term is bounded by
    # |s| |z1'z2| / sigma. Fuzzy off in the FNN so that c1 is known before the step.
    q = q_ref + z1
    for ctrl in _controllers(fuzzy=False):
        p = ctrl.params
        M = dyn.mass_matrix(q, p.robot)
        z2 = -np.linalg.solve(M, np.array(p.lam) * z1)
        qd = z2 + qd_ref - p.c1_nominal * z1
        out = ctrl.step(t, 1e-3, q, qd, q_ref, qd_ref, qdd_ref)
        assert np.isfinite(out.tau).all()
        # |s| at round-off of |lam z1| + |M z2| (~3 inputs of 0.5 N m s): 1e-13 is generous.
        assert np.abs(out.s).max() <= 1e-13 * (1.0 + np.abs(z1).sum() * 5.0)


# --- RBF activations ----------------------------------------------------------------------------

CENTRES = rbf_centres(FNN.n_neurons)
Z_C, Z_S = input_normalisation(FNN.z_centre, FNN.z_scale)


@_settings(300)
@given(q=_near_q0(), qd=_vec(-3.0, 3.0), qdd_ref=_vec(-50.0, 50.0))
def test_rbf_activations_in_open_closed_unit_interval(q, qd, qdd_ref):
    # In the physical range ||z_bar - mu_j||^2 / eta^2 <= ~23, so h >= e^-23 > 0: no underflow.
    H = rbf_activations(np.concatenate((q, qd, qdd_ref)), CENTRES, Z_C, Z_S, FNN.eta)
    assert H.shape == (FNN.n_neurons,)
    assert ((H > 0.0) & (H <= 1.0)).all()


@_settings(200)
@given(Z=st.lists(st.floats(-1e300, 1e300), min_size=12, max_size=12).map(np.array))
def test_rbf_activations_never_nan_for_any_finite_input(Z):
    # Far from the box (||z_bar - mu|| > eta sqrt(745) ~ 82) exp underflows to 0: [0, 1], no nan.
    with np.errstate(over="ignore"):
        H = rbf_activations(Z, CENTRES, Z_C, Z_S, FNN.eta)
    assert ((H >= 0.0) & (H <= 1.0)).all()


@pytest.mark.parametrize("j", [0, 12, 24])
def test_rbf_activation_is_one_at_its_centre(j):
    H = rbf_activations(Z_C + Z_S * CENTRES[j], CENTRES, Z_C, Z_S, FNN.eta)
    assert H[j] == pytest.approx(1.0, abs=1e-15)     # exp(-(round-off)^2)
    assert H.max() == H[j]


# --- fuzzy modifier -----------------------------------------------------------------------------

@_settings(400)
@given(e=finite, ed=finite)
@example(e=1e308, ed=-1e308)
@example(e=0.0, ed=0.0)
@example(e=-0.1, ed=1.0)
def test_fuzzy_outputs_inside_universes_for_any_finite_input(e, ed):
    c1, c2 = FUZZY.gains(e, ed)
    assert FNN.c1_min <= c1 <= FNN.c1_max
    assert FNN.c2_min <= c2 <= FNN.c2_max
    # outside its universe an input counts as its end point (shoulders): bit-identical result
    clip_e = min(max(e, -FNN.e_range), FNN.e_range)
    clip_ed = min(max(ed, -FNN.ed_range), FNN.ed_range)
    assert (c1, c2) == FUZZY.gains(clip_e, clip_ed)


@_settings(200)
@given(e=st.floats(-0.2, 0.2), ed=st.floats(-2.0, 2.0))
def test_fuzzy_rule_table_is_centrally_symmetric(e, ed):
    # The rule table maps (e, de) and (-e, -de) to the same cell contents, so the gains agree.
    # Tolerance 1e-12 of the universe: the memberships of -x are computed with another rounding.
    c1, c2 = FUZZY.gains(e, ed)
    d1, d2 = FUZZY.gains(-e, -ed)
    assert abs(c1 - d1) <= 1e-12 * (FNN.c1_max - FNN.c1_min)
    assert abs(c2 - d2) <= 1e-12 * (FNN.c2_max - FNN.c2_min)


# --- reference ------------------------------------------------------------------------------

@_settings(300)
@given(t=st.floats(-1.0, 20.0), scaling=st.sampled_from(sorted(REFERENCES)))
@example(t=2.0, scaling="constant")
@example(t=REFERENCES["constant"].t_end, scaling="constant")
def test_reference_finite_and_on_its_hand_path(t, scaling):
    ref = REFERENCES[scaling]
    pt = ref.evaluate(t)
    for v in (pt.q_ref, pt.qd_ref, pt.qdd_ref):
        assert v.shape == (4,) and np.isfinite(v).all()
    assert math.isfinite(pt.x_load_ref) and math.isfinite(pt.y_load_ref)
    pos, vel, _ = ref.hand_reference(t)
    # FK(IK(x)) = x to 1e-12 m: coordinates <= 1 m, |sin q_elbow| >= 0.75 on the path, so the
    # IK's round-off (~1e-16 rad) is not amplified by more than a few.
    np.testing.assert_allclose(kin.hand_positions(pt.q_ref, ref.params), pos, rtol=0,
                               atol=1e-12)
    ja, jb = kin.hand_jacobians(pt.q_ref, ref.params)
    np.testing.assert_allclose(np.array([ja @ pt.qd_ref[:2], jb @ pt.qd_ref[2:]]), vel,
                               rtol=0, atol=1e-12)


# --- disturbance ----------------------------------------------------------------------------

@_settings(300)
@given(t=finite, scenario=st.sampled_from([1, 2]), noise_std=st.floats(0.0, 2.0),
       seed=st.integers(0, 3))
@example(t=1e300, scenario=2, noise_std=0.5, seed=0)
@example(t=1e307, scenario=2, noise_std=0.5, seed=0)     # 2 pi f t overflows in the noise
@example(t=1e308, scenario=2, noise_std=0.0, seed=0)     # omega t overflows in the sinusoid
def test_disturbance_finite_and_bounded_for_any_finite_t(t, scenario, noise_std, seed):
    p = DisturbanceParams(scenario=scenario, noise_std=noise_std, noise_seed=seed)
    source = DisturbanceSource(p)
    try:
        tau_dist, load_mass = source.evaluate(t)
    except InputError as exc:
        # Only for times whose phase omega t overflows (|t| > ~5e306 s): rejected, not nan.
        assert abs(t) > 1e300 and "overflow" in str(exc)
        return
    assert np.isfinite(tau_dist).all() and math.isfinite(load_mass)
    if scenario == 1:
        assert (tau_dist == 0.0).all()
        return
    # |A sin| + |S| + N a per joint, N a = noise_std sqrt(2 N) the noise's peak bound;
    # 1e-12 relative for the round-off of summing N = 32 terms.
    bound = (np.abs(p.amplitude) + np.abs(p.step)
             + NOISE_TERMS * source.noise_amplitude * (1.0 if noise_std > 0 else 0.0))
    assert (np.abs(tau_dist) <= bound * (1.0 + 1e-12)).all()
    assert load_mass in (p.load_mass_initial, p.load_mass_final)
