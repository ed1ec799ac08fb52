"""Dynamics against an independent sympy Lagrangian derivation, structural properties, the
paper's listed force matrix, the grasp-force formulas and the closed-form solve of the implicit eq. (9)."""

from __future__ import annotations

import math

import numpy as np
import pytest
import sympy as sp

from dualarm import dynamics as dyn
from dualarm import kinematics as kin
from dualarm.errors import DivergenceError
from dualarm.grasp import grasp_root
from dualarm.params import RobotParams

P = RobotParams()
# distinct values per link, so that a swapped index cannot pass unnoticed
P_ODD = RobotParams(m=(1.2, 0.8, 1.5, 0.6), l=(0.5, 0.4, 0.45, 0.55),
                    k=(0.2, 0.15, 0.3, 0.25), I=(0.02, 0.011, 0.03, 0.017),
                    b=(0.1, 0.2, 0.3, 0.4), mu=0.5, d1=0.25, d2=0.35)
PARAMS = [pytest.param(P, id="nominal"), pytest.param(P_ODD, id="odd")]
SEEDS = range(5)
ZERO = np.zeros(4)


# --- the oracle: Lagrange's equations of one planar 2-link arm, derived by sympy -------------

@pytest.fixture(scope="module")
def lagrange_arm():
    """Functions M(qa, qb, *par), C(qa, qb, qda, qdb, *par), N(...) of one arm.

    par = (m_a, m_b, l_a, k_a, k_b, I_a, I_b). Kinetic energy from the links' centre-of-mass
    velocities and their rotational inertias; C = d/dt(dT/dqd) - dT/dq - M qdd; N is the
    Christoffel-symbol Coriolis matrix, C = N qd.
    """
    qa, qb, qda, qdb = sp.symbols("qa qb qda qdb", real=True)
    par = sp.symbols("m_a m_b l_a k_a k_b I_a I_b", positive=True)
    m_a, m_b, l_a, k_a, k_b, i_a, i_b = par
    q, qd = sp.Matrix([qa, qb]), sp.Matrix([qda, qdb])
    com1 = sp.Matrix([k_a * sp.cos(qa), k_a * sp.sin(qa)])
    com2 = sp.Matrix([l_a * sp.cos(qa) + k_b * sp.cos(qa + qb),
                      l_a * sp.sin(qa) + k_b * sp.sin(qa + qb)])
    v1, v2 = com1.jacobian(q) * qd, com2.jacobian(q) * qd
    kinetic = (m_a * v1.dot(v1) + i_a * qda**2 + m_b * v2.dot(v2) + i_b * (qda + qdb)**2) / 2
    mass = sp.simplify(sp.hessian(kinetic, [qda, qdb]))
    momentum = sp.Matrix([sp.diff(kinetic, v) for v in (qda, qdb)])
    # d/dt of the momentum without its qdd part, minus dT/dq
    cor = sp.simplify(momentum.jacobian(q) * qd - sp.Matrix([sp.diff(kinetic, v) for v in q]))
    n_mat = sp.zeros(2, 2)
    for k in range(2):
        for j in range(2):
            n_mat[k, j] = sum(
                (sp.diff(mass[k, j], q[i]) + sp.diff(mass[k, i], q[j])
                 - sp.diff(mass[i, j], q[k])) / 2 * qd[i] for i in range(2))
    args_m, args_c = (qa, qb, *par), (qa, qb, qda, qdb, *par)
    return (sp.lambdify(args_m, mass, "numpy"), sp.lambdify(args_c, cor, "numpy"),
            sp.lambdify(args_c, n_mat, "numpy"))


def _arm_par(p, arm):
    i, j = 2 * arm - 2, 2 * arm - 1
    return (p.m[i], p.m[j], p.l[i], p.k[i], p.k[j], p.I[i], p.I[j])


def _oracle(lagrange_arm, q, qd, p):
    """(M, C, N) of the whole robot from the sympy derivation: block diagonal."""
    f_m, f_c, f_n = lagrange_arm
    mass, cor, n_mat = np.zeros((4, 4)), np.zeros(4), np.zeros((4, 4))
    for arm in (1, 2):
        s = slice(2 * arm - 2, 2 * arm)
        par = _arm_par(p, arm)
        mass[s, s] = f_m(*q[s], *par)
        cor[s] = np.asarray(f_c(*q[s], *qd[s], *par), dtype=float).ravel()
        n_mat[s, s] = f_n(*q[s], *qd[s], *par)
    return mass, cor, n_mat


def _state(seed, speed=1.5):
    rng = np.random.default_rng(seed)
    return rng.uniform(-math.pi, math.pi, 4), rng.normal(0.0, speed, 4)


# Tolerance of the oracle comparisons: the same trigonometric values combined in a different
# order differ by a few ulp of the largest term; 1e-12 relative to the largest entry is ~5000
# ulp, ample for rounding and far below any modelling error (a missing term is O(1)).
RTOL_ORACLE = 1e-12


@pytest.mark.parametrize("p", PARAMS)
@pytest.mark.parametrize("seed", SEEDS)
def test_mass_matrix_and_coriolis_match_lagrange(lagrange_arm, p, seed):
    q, qd = _state(seed)
    mass, cor, _ = _oracle(lagrange_arm, q, qd, p)
    np.testing.assert_allclose(dyn.mass_matrix(q, p), mass, rtol=0,
                               atol=RTOL_ORACLE * np.abs(mass).max())
    np.testing.assert_allclose(dyn.coriolis(q, qd, p), cor, rtol=0,
                               atol=RTOL_ORACLE * max(np.abs(cor).max(), 1.0))


@pytest.mark.parametrize("p", PARAMS)
def test_inertia_constants(p):
    a = dyn.inertia_constants(p)
    m, l, k, i = p.m, p.l, p.k, p.I
    assert a == pytest.approx((m[0] * k[0]**2 + m[1] * l[0]**2 + i[0], m[1] * k[1]**2 + i[1],
                               m[1] * l[0] * k[1], m[2] * k[2]**2 + m[3] * l[2]**2 + i[2],
                               m[3] * k[3]**2 + i[3], m[3] * l[2] * k[3]), rel=1e-15)


@pytest.mark.parametrize("p", PARAMS)
@pytest.mark.parametrize("seed", SEEDS)
def test_mass_matrix_symmetric_positive_definite(p, seed):
    q, _ = _state(seed)
    mass = dyn.mass_matrix(q, p)
    assert np.array_equal(mass, mass.T)
    assert np.linalg.eigvalsh(mass).min() > 0.0


@pytest.mark.parametrize("p", PARAMS)
@pytest.mark.parametrize("seed", SEEDS)
def test_mdot_minus_2n_is_skew_symmetric(lagrange_arm, p, seed):
    q, qd = _state(seed)
    _, _, n_mat = _oracle(lagrange_arm, q, qd, p)
    # our C is N qd with the Christoffel N, and dM/dt - 2 N is skew: x'(dM/dt - 2N)x = 0
    scale = max(np.abs(n_mat).max(), 1.0)
    np.testing.assert_allclose(dyn.coriolis(q, qd, p), n_mat @ qd, rtol=0,
                               atol=RTOL_ORACLE * scale * np.abs(qd).max())
    skew = dyn.mass_matrix_derivative(q, qd, p) - 2.0 * n_mat
    np.testing.assert_allclose(skew + skew.T, 0.0, rtol=0, atol=RTOL_ORACLE * scale)
    x = np.random.default_rng(seed + 100).normal(size=4)
    assert x @ skew @ x == pytest.approx(0.0, abs=RTOL_ORACLE * scale * (x @ x))


@pytest.mark.parametrize("p", PARAMS)
@pytest.mark.parametrize("seed", SEEDS)
def test_mass_matrix_derivative_vs_central_differences(p, seed):
    q, qd = _state(seed)
    h = 1e-5
    fd = (dyn.mass_matrix(q + h * qd, p) - dyn.mass_matrix(q - h * qd, p)) / (2 * h)
    # truncation h^2 |qd|^3 A3 / 6 ~ 1e-10, rounding eps |M| / h ~ 1e-11
    np.testing.assert_allclose(dyn.mass_matrix_derivative(q, qd, p), fd, rtol=0, atol=1e-8)


@pytest.mark.parametrize("p", PARAMS)
def test_friction_once(p):
    qd = np.array([1.0, -2.0, 3.0, -4.0])
    np.testing.assert_array_equal(dyn.friction(qd, p), np.array(p.b) * qd)


def test_paper_literal_variant():
    lit = RobotParams(paper_literal=True)
    q, qd = _state(0)
    a1, a2, a3, a4, a5, a6 = dyn.inertia_constants(lit)
    mass = dyn.mass_matrix(q, lit)
    # the paper lists m34 = A5 + A6 c4 but no m12
    assert mass[0, 1] == mass[1, 0] == 0.0
    assert mass[2, 3] == pytest.approx(a5 + a6 * math.cos(q[3]), rel=1e-15)
    s2, s4 = math.sin(q[1]), math.sin(q[3])
    expected = [-a3 * s2 * (qd[0] * qd[1] + qd[1]**2), a3 * s2 * qd[0]**2,
                -a6 * s4 * (qd[2] * qd[3] + qd[3]**2), a6 * s4 * qd[2]**2]
    assert dyn.coriolis(q, qd, lit) == pytest.approx(expected, rel=1e-14)
    np.testing.assert_array_equal(dyn.friction(qd, lit), 2.0 * np.array(lit.b) * qd)
    # the forward dynamics uses the same literal terms
    tau = np.array([1.0, -1.0, 0.5, 0.2])
    qdd, _ = dyn.forward_dynamics(q, qd, tau, ZERO, 0.0, False, lit)
    rhs = tau - dyn.coriolis(q, qd, lit) - dyn.friction(qd, lit)
    np.testing.assert_allclose(qdd, np.linalg.solve(mass, rhs), rtol=1e-12)


# --- force map and grasp forces ---------------------------------------------------------------

def _paper_j(q, p):
    """The paper's listed 4x4 matrix J, entry by entry (with L_i = l_i)."""
    l1, l2, l3, l4 = p.l
    q1, q2, q3, q4 = q
    j = np.zeros((4, 4))
    j[0, 0] = -l1 * math.sin(q1) - l2 * math.sin(q1 + q2)
    j[0, 1] = -l1 * math.cos(q1) - l2 * math.cos(q1 + q2)
    j[1, 0] = -l2 * math.sin(q1 + q2)
    j[1, 1] = -l2 * math.cos(q1 + q2)
    j[2, 2] = l3 * math.sin(q3) + l4 * math.sin(q3 + q4)
    j[2, 3] = -l3 * math.cos(q3) - l4 * math.cos(q3 + q4)
    j[3, 2] = l4 * math.sin(q3 + q4)
    j[3, 3] = -l4 * math.cos(q3 + q4)
    return j


@pytest.mark.parametrize("p", PARAMS)
@pytest.mark.parametrize("seed", SEEDS)
def test_force_map_is_the_papers_matrix(p, seed):
    q, _ = _state(seed)
    pmat = dyn.force_map(q, p)
    # identical formulas: exact up to the order of one addition
    np.testing.assert_allclose(pmat, _paper_j(q, p), rtol=0, atol=1e-15)
    # and it is the virtual-work map of the hand forces (F1, -F_s1y) and (-F2, -F_s2y)
    ja, jb = kin.hand_jacobians(q, p)
    F = np.array([3.0, 0.7, 2.0, 0.7])
    expected = np.concatenate([ja.T @ [F[0], -F[1]], jb.T @ [-F[2], -F[3]]])
    np.testing.assert_allclose(pmat @ F, expected, rtol=0, atol=1e-14)


@pytest.mark.parametrize("a_m", [(2.0, 3.0), (-1.5, -4.0), (0.0, 0.0), (5.0, -0.3)])
@pytest.mark.parametrize("mass", [0.5, 1.0])
def test_grasp_forces_satisfy_the_load_equations(a_m, mass):
    F = dyn.grasp_forces(a_m, mass, P)
    # eqs (2), (3): a few roundings of O(10) N
    assert mass * a_m[0] == pytest.approx(F[2] - F[0], abs=1e-13)
    assert F[1] == F[3] == pytest.approx(0.5 * mass * a_m[1], rel=1e-15)
    f_min = math.hypot(0.5 * mass * a_m[1], 0.5 * mass * P.g) / P.mu
    assert min(F[0], F[2]) == pytest.approx(f_min, rel=1e-15)
    margins = dyn.slip_margins(F, mass, P)
    # the hand that does not accelerate the load grips exactly at the slip limit (5), (6)
    assert margins.min() == pytest.approx(0.0, abs=1e-13)
    assert margins.max() == pytest.approx(P.mu * mass * abs(a_m[0]), abs=1e-13)


@pytest.mark.parametrize("a_m", [(2.0, 3.0), (-1.5, -4.0), (0.7, 0.0), (-5.0, 0.3)])
@pytest.mark.parametrize("mass", [0.5, 2.0])
def test_grasp_force_jacobian_vs_central_differences(a_m, mass):
    a = np.array(a_m)
    h = 1e-6    # |ax| >= 0.7 >> h: both evaluations stay on one side of the ax = 0 kink
    fd = np.column_stack([(dyn.grasp_forces(a + e, mass, P) - dyn.grasp_forces(a - e, mass, P))
                          / (2 * h) for e in (np.array([h, 0.0]), np.array([0.0, h]))])
    # truncation h^2 |F'''| ~ 1e-12, rounding eps |F| / h ~ 1e-9
    np.testing.assert_allclose(dyn.grasp_force_jacobian(a, mass, P), fd, rtol=0, atol=1e-7)


# --- the implicit forward dynamics --------------------------------------------------------------

def _carry_state(seed):
    """A posture on the carry path (load centre on the semicircle, hands d1 apart), random
    joint speeds and torques of the size the controllers produce."""
    rng = np.random.default_rng(seed)
    theta = rng.uniform(-math.pi, 0.0)
    xm, ym = 0.2 + 0.3 * math.cos(theta), 0.7 + 0.3 * math.sin(theta)
    q1, q2 = kin.arm_inverse_kinematics(xm + 0.1, ym, 0.15, 0.5, 0.5, 1.0, 1)
    q3, q4 = kin.arm_inverse_kinematics(xm - 0.1, ym, -0.15, 0.5, 0.5, -1.0, 2)
    return (np.array([q1, q2, q3, q4]), rng.normal(0.0, 0.5, 4), rng.normal(0.0, 3.0, 4),
            rng.normal(0.0, 1.0, 4))


def _residual(q, qd, qdd, tau, tau_dist, mass, p):
    """Eq. (9) residual with a_m from the kinematics module, and the size of its terms."""
    a_m = kin.load_acceleration(q, qd, qdd, p)
    terms = [dyn.mass_matrix(q, p) @ qdd, dyn.coriolis(q, qd, p), dyn.friction(qd, p), -tau,
             -dyn.force_map(q, p) @ dyn.grasp_forces(a_m, mass, p), tau_dist]
    return sum(terms), max(np.abs(t).max() for t in terms)


@pytest.mark.parametrize("seed", SEEDS)
@pytest.mark.parametrize("mass", [0.1, 0.5, 1.0, 2.0])
def test_grasp_solve_satisfies_eq9(seed, mass):
    q, qd, tau, tau_dist = _carry_state(seed)
    sol = dyn.solve_forward_dynamics(q, qd, tau, tau_dist, mass, True, P)
    res, scale = _residual(q, qd, sol.qdd, tau, tau_dist, mass, P)
    # The closed-form solve is exact up to rounding; mapped back through P dF/da and summed
    # with terms of ~10 N m, the residual is a few 1e-14 relative. 1e-10 leaves room for the
    # conditioning of M - P dF/da while catching any wrong term (O(1)).
    assert np.abs(res).max() <= 1e-10 * scale
    assert sol.branches_tried in (1, 2)     # the kink's branches: at most both
    F_again = dyn.grasp_forces(kin.load_acceleration(q, qd, sol.qdd, P), mass, P)
    np.testing.assert_allclose(sol.F, F_again, rtol=0, atol=1e-10 * scale)


@pytest.mark.parametrize("seed", SEEDS)
def test_warm_start_from_the_solution_picks_its_branch_first(seed):
    q, qd, tau, tau_dist = _carry_state(seed)
    first = dyn.solve_forward_dynamics(q, qd, tau, tau_dist, 1.0, True, P)
    again = dyn.solve_forward_dynamics(q, qd, tau, tau_dist, 1.0, True, P,
                                       qdd_guess=first.qdd)
    assert again.branches_tried == 1
    np.testing.assert_allclose(again.qdd, first.qdd, rtol=0, atol=1e-10)


@pytest.mark.parametrize("p", PARAMS)
@pytest.mark.parametrize("seed", SEEDS)
@pytest.mark.parametrize("grasped, mass", [(False, 0.5), (True, 0.0)])
def test_load_free_forward_dynamics_is_a_linear_solve(p, seed, grasped, mass):
    q, qd = _state(seed)
    tau, tau_dist = np.random.default_rng(seed).normal(0.0, 3.0, (2, 4))
    qdd, F = dyn.forward_dynamics(q, qd, tau, tau_dist, mass, grasped, p)
    rhs = tau - tau_dist - dyn.coriolis(q, qd, p) - dyn.friction(qd, p)
    # explicit 2x2 inverses vs LAPACK: rounding of a well-conditioned solve (cond(M) ~ 50)
    np.testing.assert_allclose(qdd, np.linalg.solve(dyn.mass_matrix(q, p), rhs), rtol=0,
                               atol=1e-12 * max(np.abs(qdd).max(), 1.0))
    assert not F.any()


def test_fixed_point_iteration_diverges_where_the_solve_succeeds():
    """Why not fixed-point iteration: qdd <- M^-1 (tau - C - beta qd - tau_dist + P F(a_m(qdd))) does not converge
    for a 1 kg load at this state (loop gain |B dF/da| = 1.76 > 1): started a hair off the
    solution it is repelled (x1.5 per sweep), started from the load-free qdd it ends in a
    2-cycle tens of rad/s^2 away; the closed-form solve finds the solution."""
    q, qd, tau, tau_dist = _carry_state(0)
    mass = 1.0
    sol = dyn.solve_forward_dynamics(q, qd, tau, tau_dist, mass, True, P)
    mmat, pmat = dyn.mass_matrix(q, P), dyn.force_map(q, P)
    rhs = tau - tau_dist - dyn.coriolis(q, qd, P) - dyn.friction(qd, P)

    def sweep(qdd):
        F = dyn.grasp_forces(kin.load_acceleration(q, qd, qdd, P), mass, P)
        return np.linalg.solve(mmat, rhs + pmat @ F)

    qdd = sol.qdd + 1e-9
    for _ in range(30):
        qdd = sweep(qdd)
    assert np.abs(qdd - sol.qdd).max() > 1e-4        # grown more than 1e5-fold: unstable
    qdd = np.linalg.solve(mmat, rhs)
    errors = []
    for _ in range(40):
        qdd = sweep(qdd)
        errors.append(np.abs(qdd - sol.qdd).max())
    assert min(errors) > 1.0                          # never comes near the solution
    res, scale = _residual(q, qd, sol.qdd, tau, tau_dist, mass, P)
    assert np.abs(res).max() <= 1e-10 * scale


def test_no_solution_raises_divergence_error():
    # Near q(0), fast and with 2 kg, the grip force needed grows with |ay| faster than the arms
    # can follow: eq. (9) has no solution (g_y(a) stays below zero), the solve must say so.
    rng = np.random.default_rng(0)
    q = np.array(P.q0) + rng.normal(size=4) * 0.1
    qd, tau = rng.normal(size=4), rng.normal(size=4) * 3.0
    with pytest.raises(DivergenceError, match="no solution"):
        dyn.forward_dynamics(q, qd, tau, ZERO, 2.0, True, P)


def test_non_finite_input_raises_divergence_error():
    q, qd, tau, _ = _carry_state(1)
    with pytest.raises(DivergenceError, match="non-finite"):
        dyn.forward_dynamics(q, qd, tau, np.array([0.0, math.nan, 0.0, 0.0]), 0.5, True, P)


# --- the closed-form root of the reduced grasp equation ----------------------------------------

def _root_residual(A, B, c, g2, r):
    return A * r - B - c * math.sqrt(r * r + g2)


@pytest.mark.parametrize("A, c, ay", [(1.3, 0.4, 2.0), (1.3, -0.4, -7.5), (2.0, 1e-9, 0.3),
                                      (1.0, 0.99, 40.0), (5.0, -4.9, -0.01)])
def test_grasp_root_unique_case_is_exact(A, c, ay):
    # A > |c|: one root. Build B from a chosen root and get it back to rounding.
    g2 = 9.81 ** 2
    B = A * ay - c * math.sqrt(ay * ay + g2)
    r = grasp_root(A, B, c, g2, near=0.0)
    assert r == pytest.approx(ay, rel=1e-12, abs=1e-12)


def test_grasp_root_two_roots_takes_the_one_nearest_the_warm_start():
    # |c| > A > 0: h(ay) = A ay - B - c sqrt(ay^2 + g^2) with c < 0 is convex with two zeros
    # when B is large enough; both are valid (A r - B has the sign of c), the nearer is taken.
    A, c, g2 = 0.5, -2.0, 1.0
    B = 5.0
    roots = []
    for near in (-100.0, 100.0):
        r = grasp_root(A, B, c, g2, near)
        assert abs(_root_residual(A, B, c, g2, r)) <= 1e-12 * (abs(B) + abs(A * r) + 1.0)
        roots.append(r)
    assert roots[0] < roots[1]          # two distinct solutions, each picked by its warm start
    # and no solution at all when B is too small for h to reach zero
    assert grasp_root(A, -5.0, c, g2, 0.0) is None


def test_grasp_root_degenerate_cases():
    g2 = 4.0
    assert grasp_root(2.0, 3.0, 0.0, g2, 0.0) == 1.5                      # c = 0: linear
    assert grasp_root(0.0, 3.0, 0.0, g2, 0.0) is None                     # 0 ay = 3
    # A = |c|: the squared equation is linear; its root checked against the unsquared one
    A, c, B = 1.0, -1.0, 3.0
    r = grasp_root(A, B, c, g2, 0.0)
    assert r is not None and abs(_root_residual(A, B, c, g2, r)) <= 1e-12
