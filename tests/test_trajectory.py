"""Reference trajectory against an independent Cartesian path, forward kinematics and finite
differences (spec section 4; paper eqs 32-37)."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

from dualarm.errors import InputError, UnreachableError
from dualarm.params import FnnBsmcParams, TrajectoryParams
from dualarm.trajectory import Reference

P = TrajectoryParams()
SCALINGS = ("constant", "quintic")
APPROACH_TIMES = (0.0, 0.05, 0.118, 0.3, 0.7, 1.2, 1.999)
CARRY_TIMES = (2.0, 2.4, 3.141, 4.0, 5.0, 5.9, 7.3, 7.999, 8.0)
#: Fine grid over the whole scenario, shared by the path-wide checks.
GRID = np.linspace(0.0, 8.0, 8001)


@pytest.fixture(scope="module", params=SCALINGS)
def ref(request) -> Reference:
    return Reference(dataclasses.replace(P, time_scaling=request.param))


@pytest.fixture(scope="module")
def default_ref() -> Reference:
    return Reference(P)


@pytest.fixture(scope="module")
def path(default_ref):
    """q_ref, qd_ref on GRID for the default reference, shapes (8001, 4)."""
    points = [default_ref.evaluate(t) for t in GRID]
    return np.array([pt.q_ref for pt in points]), np.array([pt.qd_ref for pt in points])


def fk(q, p=P):
    """Hands (2, 2) and elbows (2, 2), written out independently of dualarm.kinematics."""
    l1, l2, l3, l4 = p.l
    e1 = (p.d2 / 2 + l1 * math.cos(q[0]), l1 * math.sin(q[0]))
    e2 = (-p.d2 / 2 + l3 * math.cos(q[2]), l3 * math.sin(q[2]))
    h1 = (e1[0] + l2 * math.cos(q[0] + q[1]), e1[1] + l2 * math.sin(q[0] + q[1]))
    h2 = (e2[0] + l4 * math.cos(q[2] + q[3]), e2[1] + l4 * math.sin(q[2] + q[3]))
    return np.array([h1, h2]), np.array([e1, e2])


def expected_hands(t, p=P):
    """The path of spec section 4, written from the formulas: hand positions (2, 2)."""
    start = np.array(p.q0) + np.array(p.dq_offset)
    if t < p.t_grasp:
        xi = fk(start, p)[0]
        xf = np.array([[p.x0 - p.r_m + p.d1 / 2, p.y0], [p.x0 - p.r_m - p.d1 / 2, p.y0]])
        return xf + (xi - xf) * math.exp(-p.approach_rate * t**2)
    duration = math.pi / p.phi
    if p.time_scaling == "constant":
        theta = -math.pi + p.phi * min(t - p.t_grasp, duration)
    else:
        tau = min((t - p.t_grasp) / duration, 1.0)
        theta = -math.pi + math.pi * (10 * tau**3 - 15 * tau**4 + 6 * tau**5)
    centre = np.array([p.x0 + p.r_m * math.cos(theta), p.y0 + p.r_m * math.sin(theta)])
    return np.array([centre + (p.d1 / 2, 0.0), centre - (p.d1 / 2, 0.0)])


@pytest.mark.parametrize("offset", [P.dq_offset, (0.0,) * 4, (-0.2, 0.3, 0.1, 0.2)])
def test_starts_at_q0_plus_offset(offset):
    ref = Reference(dataclasses.replace(P, dq_offset=offset))
    point = ref.evaluate(0.0)
    # IK of FK: a few roundings of O(1) angles, so 1e-12 rad.
    np.testing.assert_allclose(point.q_ref, np.array(P.q0) + offset, rtol=0, atol=1e-12)
    # exp(-a t^2) has zero slope at t = 0.
    np.testing.assert_allclose(point.qd_ref, 0.0, rtol=0, atol=1e-12)


@pytest.mark.parametrize("t", APPROACH_TIMES + CARRY_TIMES + (9.5,))
def test_forward_kinematics_reproduces_the_path(ref, t):
    point = ref.evaluate(t)
    hands = fk(point.q_ref, ref.params)[0]
    # FK(IK(x)): rounding of O(1) m lengths only, so 1e-12 m.
    np.testing.assert_allclose(hands, expected_hands(t, ref.params), rtol=0, atol=1e-12)
    centre = hands.mean(axis=0)
    assert point.x_load_ref == pytest.approx(centre[0], abs=1e-12)
    assert point.y_load_ref == pytest.approx(centre[1], abs=1e-12)


@pytest.mark.parametrize("t", CARRY_TIMES)
def test_carry_holds_the_load_on_the_lower_semicircle(ref, t):
    hands = fk(ref.evaluate(t).q_ref)[0]
    # Hands at load centre +- (d1/2, 0): FK rounding, 1e-12 m.
    np.testing.assert_allclose(hands[0] - hands[1], (P.d1, 0.0), rtol=0, atol=1e-12)
    centre = hands.mean(axis=0)
    assert math.dist(centre, (P.x0, P.y0)) == pytest.approx(P.r_m, abs=1e-12)
    assert centre[1] <= P.y0 + 1e-12       # lower half: theta in [-pi, 0]


def test_grasp_is_reached_at_t_grasp(default_ref):
    """The approach ends on the grasp points: the residual exp(-a t_g^2) = 4e-18 is below
    rounding, so the position is continuous across t_g."""
    before = fk(default_ref.evaluate(math.nextafter(P.t_grasp, 0.0)).q_ref)[0]
    after = fk(default_ref.evaluate(P.t_grasp).q_ref)[0]
    np.testing.assert_allclose(before, after, rtol=0, atol=1e-12)


# Central differences, step h = 1e-5 s: truncation error h^2/6 |d^3 q/dt^3| with |q'''| <= 150
# rad/s^3 on this path (2.5e-9 rad/s), and h^2/6 |q''''| with |q''''| ~ 1.3e3 rad/s^4 (2e-8
# rad/s^2); rounding eps |q| / h ~ 1e-10. Measured: 1.8e-9 and 2.2e-8, and both shrink 100x
# when h shrinks 10x (the h^2 law). The times avoid t = 0 (clamped), t_g and t_end (kinks).
FD_STEP = 1e-5


@pytest.mark.parametrize("t", (0.01, 0.118, 0.3, 0.7, 1.5, 1.99, 2.01, 3.141, 5.0, 7.99))
def test_rates_match_finite_differences(ref, t):
    h = FD_STEP
    lo, mid, hi = ref.evaluate(t - h), ref.evaluate(t), ref.evaluate(t + h)
    np.testing.assert_allclose((hi.q_ref - lo.q_ref) / (2 * h), mid.qd_ref, rtol=0, atol=1e-7)
    np.testing.assert_allclose((hi.qd_ref - lo.qd_ref) / (2 * h), mid.qdd_ref, rtol=0,
                               atol=1e-6)


def test_angles_are_continuous(path):
    """No 2 pi jumps: by the mean-value theorem a grid step is at most max|qd| dt; 1.01 leaves
    room for the rounding of the samples. A wrap would be a step of ~6.28 rad."""
    q, qd = path
    dt = GRID[1] - GRID[0]
    steps = np.abs(np.diff(q, axis=0))
    assert np.all(steps <= 1.01 * np.abs(qd).max(axis=0) * dt)
    assert steps.max() < 0.01


def test_elbow_branch_and_distance_from_singularity(path):
    """docs/model.md §4: elbow branch of q(0) (q2 > 0, q4 < 0), |sin q2|, |sin q4| >= 0.75.
    Measured on the default path: min |sin q2| = 0.7564, min |sin q4| = 0.7947."""
    q, _ = path
    assert np.all(q[:, 1] > 0.0) and np.all(q[:, 3] < 0.0)
    assert np.abs(np.sin(q[:, 1])).min() == pytest.approx(0.7564, abs=1e-4)
    assert np.abs(np.sin(q[:, 3])).min() == pytest.approx(0.7947, abs=1e-4)
    assert np.abs(np.sin(q[:, [1, 3]])).min() >= 0.75


def _segment_distance(p, a, b):
    ab = b - a
    s = np.clip(np.dot(p - a, ab) / np.dot(ab, ab), 0.0, 1.0)
    return float(np.linalg.norm(p - (a + s * ab)))


def test_load_keeps_its_distance_from_the_obstacle(default_ref):
    """docs/model.md §4: the load keeps 0.2 m from the obstacle point (x0, y0). True for the
    load as a segment of length d1 (equality at both ends of the semicircle, where it lies on
    y = y0); its centre stays at r_m = 0.3 m."""
    obstacle = np.array([P.x0, P.y0])
    times = GRID[GRID >= P.t_grasp]
    d = np.array([_segment_distance(obstacle, *fk(default_ref.evaluate(t).q_ref)[0][::-1])
                  for t in times])
    assert d.min() == pytest.approx(0.2, abs=1e-12)   # FK rounding
    assert times[d.argmin()] in (P.t_grasp, P.t_end)


def test_hand_1_passes_close_to_the_obstacle_during_the_approach(default_ref):
    """Not a claim of the model (docs/model.md §4 only notes it), measured: with dq_offset the
    reference starts hand 1 0.0415 m from the obstacle point, and it comes to 0.0293 m at
    t = 0.118 s. (The load is not yet held.)"""
    obstacle = np.array([P.x0, P.y0])
    times = GRID[GRID < P.t_grasp]
    d = np.array([np.linalg.norm(fk(default_ref.evaluate(t).q_ref)[0][0] - obstacle)
                  for t in times])
    assert d[0] == pytest.approx(0.0415, abs=1e-4)
    assert d.min() == pytest.approx(0.0293, abs=1e-4)


def test_the_arms_never_cross(path):
    """docs/model.md §4: the links never cross. Closest approach of the two arms' links:
    0.2 m (= d1, the hands at the ends of the load)."""
    def cross(o, a, b):
        return (a[0] - o[0]) * (b[1] - o[1]) - (a[1] - o[1]) * (b[0] - o[0])

    q, _ = path
    closest = math.inf
    for qk in q[::10]:
        hands, elbows = fk(qk)
        bases = np.array([[P.d2 / 2, 0.0], [-P.d2 / 2, 0.0]])
        links1 = [(bases[0], elbows[0]), (elbows[0], hands[0])]
        links2 = [(bases[1], elbows[1]), (elbows[1], hands[1])]
        for a, b in links1:
            for c, d in links2:
                assert not (cross(a, b, c) * cross(a, b, d) < 0
                            and cross(c, d, a) * cross(c, d, b) < 0)
                closest = min(closest, _segment_distance(a, c, d), _segment_distance(b, c, d),
                              _segment_distance(c, a, b), _segment_distance(d, a, b))
    assert closest == pytest.approx(0.2, abs=1e-6)


@pytest.mark.parametrize("t", (P.t_grasp, math.nextafter(P.t_end, 0.0)))
def test_quintic_starts_and_stops_at_rest(t):
    """At the carry start and just inside its end (the last instant before the hold)."""
    ref = Reference(dataclasses.replace(P, time_scaling="quintic"))
    # s' and s'' vanish at tau = 0 and 1; at tau = 1 - 1e-16 their polynomials round to
    # ~60 eps, i.e. ~1e-14 after the scaling by r_m pi / T: tolerance 1e-13.
    _, vel, acc = ref.hand_reference(t)
    np.testing.assert_allclose(vel, 0.0, rtol=0, atol=1e-13)
    np.testing.assert_allclose(acc, 0.0, rtol=0, atol=1e-13)
    # J^-1 of a 1e-13 m/s velocity, |J^-1| < 10 1/m here.
    np.testing.assert_allclose(ref.evaluate(t).qd_ref, 0.0, rtol=0, atol=1e-12)


def test_constant_scaling_jumps_by_r_phi_at_t_grasp():
    ref = Reference(P)
    # Before: outside the time-event tolerance (1e-9 t_g, dualarm.timing); the float just
    # below t_g counts as at the grasp, as an accumulating host clock needs.
    _, before, _ = ref.hand_reference(P.t_grasp * (1 - 2e-9))
    _, after, _ = ref.hand_reference(P.t_grasp)
    _, just_below, _ = ref.hand_reference(math.nextafter(P.t_grasp, 0.0))
    np.testing.assert_array_equal(just_below, after)
    np.testing.assert_allclose(before, 0.0, rtol=0, atol=1e-15)   # 2 a t_g e^{-40} ~ 1e-16
    # theta = -pi: the load moves straight down at r_m phi.
    np.testing.assert_allclose(after, [[0.0, -P.r_m * P.phi]] * 2, rtol=0, atol=1e-15)


def test_holds_after_the_end_and_clamps_before_zero(ref):
    end = ref.evaluate(P.t_end)
    late = ref.evaluate(P.t_end + 3.0)
    np.testing.assert_allclose(late.q_ref, end.q_ref, rtol=0, atol=1e-12)
    np.testing.assert_array_equal(late.qd_ref, 0.0)
    np.testing.assert_array_equal(late.qdd_ref, 0.0)
    early, zero = ref.evaluate(-1.0), ref.evaluate(0.0)
    for a, b in zip(early, zero):
        np.testing.assert_array_equal(a, b)


def test_evaluate_is_pure(default_ref):
    first = default_ref.evaluate(3.3)
    for t in (7.0, 0.2, -4.0, 12.0):
        default_ref.evaluate(t)
    again = default_ref.evaluate(3.3)
    for a, b in zip(first, again):
        np.testing.assert_array_equal(a, b)


@pytest.mark.parametrize("t", (math.nan, math.inf, -math.inf))
def test_non_finite_time_is_rejected(default_ref, t):
    with pytest.raises(InputError, match="time must be finite"):
        default_ref.evaluate(t)


@pytest.mark.parametrize("change", [{"r_m": 2.0}, {"x0": 1.5}, {"l": (0.3, 0.3, 0.5, 0.5)}])
def test_unreachable_path_names_the_time_and_the_arm(change):
    with pytest.raises(UnreachableError, match=r"t=[-0-9.e]+ s: arm [12] "):
        Reference(dataclasses.replace(P, **change))


def test_q_ref_range_and_the_rbf_centre(path, default_ref):
    q, _ = path
    lo, hi = default_ref.q_ref_range()
    # The constructor's 1 ms grid equals GRID here (plus t_g, t_end, both on it).
    np.testing.assert_allclose(lo, q.min(axis=0), rtol=0, atol=1e-12)
    np.testing.assert_allclose(hi, q.max(axis=0), rtol=0, atol=1e-12)
    # params.py holds the mid-range rounded to 6 decimals (0.5e-6), the grid misses the true
    # extremum by |qdd| dt^2 / 8 <= 2e-6 rad.
    np.testing.assert_allclose(FnnBsmcParams().z_centre, (lo + hi) / 2, rtol=0, atol=3e-6)


def test_the_path_check_memo_neither_shares_arrays_nor_remembers_failures():
    # A second Reference with equal parameters reuses the memoised check: equal ranges, and
    # the caller's copies are its own.
    a, b = Reference(P), Reference(dataclasses.replace(P))
    lo_a, _ = a.q_ref_range()
    lo_a[:] = 99.0
    np.testing.assert_array_equal(b.q_ref_range()[0], a.q_ref_range()[0])
    assert (b.q_ref_range()[0] != 99.0).all()
    # An unreachable path raises on every construction, not only on the first.
    bad = dataclasses.replace(P, r_m=3.0)
    for _ in range(2):
        with pytest.raises(UnreachableError):
            Reference(bad)
