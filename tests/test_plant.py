"""RobotPlant: RK4 order, energy balance, outputs, grasp switching, state round trip, errors."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

from dualarm import dynamics as dyn
from dualarm import kinematics as kin
from dualarm.errors import DivergenceError, InputError, ParameterError
from dualarm.params import RobotParams
from dualarm.plant import RobotPlant

P = RobotParams()
ZERO = np.zeros(4)
TAU = np.array([1.0, -0.5, 0.8, 0.3])


def _run(plant, t0, h, n, tau=TAU, tau_dist=ZERO, load_mass=0.5):
    """n steps from t0 on the integer clock t_k = t0 + k h."""
    for k in range(n):
        plant.step(t0 + k * h, h, tau, tau_dist, load_mass)
    return plant


def _kinetic_energy(plant, p):
    qd = plant.qd
    return 0.5 * qd @ dyn.mass_matrix(plant.q, p) @ qd


# --- outputs ---------------------------------------------------------------------------------

def test_reset_outputs():
    plant = RobotPlant(P)
    np.testing.assert_array_equal(plant.q, P.q0)
    np.testing.assert_array_equal(plant.qd, P.qd0)
    assert plant.t == 0.0 and not plant.grasped
    qdd, _ = dyn.forward_dynamics(P.q0, P.qd0, ZERO, ZERO, P.load_mass, False, P)
    np.testing.assert_array_equal(plant.qdd, qdd)
    assert not plant.F.any() and not plant.slip_margin.any()
    np.testing.assert_array_equal(plant.load_position, kin.load_centre(np.array(P.q0), P))


def test_initialize_after_grasp_time_reports_forces_and_slip():
    plant = RobotPlant(P)
    tau_dist = np.array([0.1, 0.2, -0.1, 0.0])
    plant.initialize(2.5, TAU, tau_dist, 0.5)
    assert plant.t == 2.5 and plant.grasped
    np.testing.assert_array_equal(plant.q, P.q0)      # the state is not touched
    qdd, F = dyn.forward_dynamics(P.q0, P.qd0, TAU, tau_dist, 0.5, True, P)
    # the same closed-form solve with different warm starts: equal to rounding
    np.testing.assert_allclose(plant.qdd, qdd, rtol=0, atol=1e-10)
    np.testing.assert_allclose(plant.F, F, rtol=0, atol=1e-10)
    np.testing.assert_allclose(plant.slip_margin, dyn.slip_margins(F, 0.5, P), rtol=0,
                               atol=1e-10)
    assert plant.F[0] > 0.0 and plant.F[2] > 0.0


@pytest.mark.parametrize("t0, grasped", [(0.5, False), (2.5, True)])
def test_step_outputs_are_evaluated_at_the_end_with_the_held_inputs(t0, grasped):
    plant = RobotPlant(P)
    tau_dist = np.array([0.3, -0.2, 0.1, 0.4])
    plant.step(t0, 1e-3, TAU, tau_dist, 0.7)
    assert plant.t == t0 + 1e-3 and plant.grasped == grasped
    qdd, F = dyn.forward_dynamics(plant.q, plant.qd, TAU, tau_dist, 0.7, grasped, P)
    np.testing.assert_allclose(plant.qdd, qdd, rtol=0, atol=1e-10)   # warm starts differ
    np.testing.assert_allclose(plant.F, F, rtol=0, atol=1e-10)
    expected_slip = dyn.slip_margins(F, 0.7, P) if grasped else np.zeros(2)
    np.testing.assert_allclose(plant.slip_margin, expected_slip, rtol=0, atol=1e-10)
    np.testing.assert_array_equal(plant.load_position, kin.load_centre(plant.q, P))
    assert plant.q.shape == plant.qd.shape == plant.qdd.shape == plant.F.shape == (4,)


def test_grasp_starts_at_a_clock_value_a_hair_below_t_grasp():
    # an accumulated clock lands 1.1e-13 s below t_g: the step must count as grasped, and
    # (the plant being autonomous apart from the grasp switch) be bit-identical to t = 2.0
    t_acc = sum([1e-3] * 2000)
    assert t_acc < 2.0
    a, b, c = RobotPlant(P), RobotPlant(P), RobotPlant(P)
    a.step(t_acc, 1e-3, TAU, ZERO, 0.5)
    b.step(2.0, 1e-3, TAU, ZERO, 0.5)
    c.step(2.0 - 1e-3, 1e-3, TAU, ZERO, 0.5)        # the step before: load-free, output grasped
    np.testing.assert_array_equal(a.q, b.q)
    np.testing.assert_array_equal(a.qd, b.qd)
    assert c.grasped and not np.array_equal(a.qd, c.qd)


def test_grasp_is_decided_per_substep():
    # [1.9995, 2.0005) with 4 substeps = two load-free then two grasped substeps, the same as
    # two steps of 2 substeps split at t_g (hs identical). Only the warm starts differ.
    one = _run(RobotPlant(P, n_substeps=4), 1.9995, 1e-3, 1)
    two = RobotPlant(P, n_substeps=2)
    two.step(1.9995, 5e-4, TAU, ZERO, 0.5)
    two.step(2.0, 5e-4, TAU, ZERO, 0.5)
    np.testing.assert_allclose(one.qd, two.qd, rtol=0, atol=1e-14)
    never = RobotPlant(dataclasses.replace(P, t_grasp=100.0), n_substeps=4)
    never.step(1.9995, 1e-3, TAU, ZERO, 0.5)
    assert np.abs(never.qd - one.qd).max() > 1e-6   # the load does act in the last substeps


# --- accuracy -------------------------------------------------------------------------------

def test_rk4_converges_with_order_four():
    # load-free (before t_g), torque-driven: a smooth ODE. Halving the substep divides the
    # global error by 2^4.
    h, n_steps, t_end = 0.05, 8, 0.4

    def final(n_sub):
        plant = _run(RobotPlant(P, n_substeps=n_sub), 0.0, h, n_steps)
        assert plant.t == pytest.approx(t_end)
        return np.concatenate([plant.q, plant.qd])

    reference = final(64)
    errors = [np.abs(final(n) - reference).max() for n in (1, 2, 4)]
    orders = [math.log2(errors[i] / errors[i + 1]) for i in range(2)]
    # the observed order approaches 4 as h -> 0; +-0.4 allows the asymptotic regime not yet
    # being reached at hs = h while still excluding order 3 or 5
    assert orders == pytest.approx([4.0, 4.0], abs=0.4)
    assert errors[-1] < 1e-6


@pytest.fixture(scope="module")
def free_motion():
    """tau = 0, no disturbance, before the grasp: kinetic energy at every 1 ms step."""
    p = dataclasses.replace(P, qd0=(2.0, -1.5, 1.0, 2.0))
    plant = RobotPlant(p)
    energy, power = [_kinetic_energy(plant, p)], [plant.qd @ (np.array(p.b) * plant.qd)]
    for k in range(400):
        plant.step(k * 1e-3, 1e-3, ZERO, ZERO, 0.5)
        energy.append(_kinetic_energy(plant, p))
        power.append(plant.qd @ (np.array(p.b) * plant.qd))
    return np.array(energy), np.array(power), 1e-3


def test_kinetic_energy_decreases_monotonically(free_motion):
    energy, _, _ = free_motion
    assert np.all(np.diff(energy) < 0.0)


def test_kinetic_energy_loss_equals_friction_dissipation(free_motion):
    energy, power, h = free_motion
    # composite Simpson on the 1 ms grid: error ~ h^4 |P''''| T / 180 ~ 1e-13 J; RK4 with
    # 0.25 ms substeps ~ 1e-13 J. 1e-9 relative is far above both, far below a wrong term.
    dissipated = h / 3.0 * (power[0] + power[-1] + 4.0 * power[1:-1:2].sum()
                            + 2.0 * power[2:-1:2].sum())
    loss = energy[0] - energy[-1]
    assert loss == pytest.approx(dissipated, rel=1e-9)
    assert loss > 0.1 * energy[0]     # the test is not vacuous


def test_energy_is_conserved_without_friction():
    p = dataclasses.replace(P, b=(0.0,) * 4, qd0=(2.0, -1.5, 1.0, 2.0))
    plant = RobotPlant(p)
    e0 = _kinetic_energy(plant, p)
    _run(plant, 0.0, 1e-3, 300, tau=ZERO)
    # RK4 energy drift ~ hs^4 per unit time: ~1e-14 relative; 1e-10 catches any missing
    # Coriolis factor (an O(1) energy error within the first steps)
    assert _kinetic_energy(plant, p) == pytest.approx(e0, rel=1e-10)


# --- state ----------------------------------------------------------------------------------

def test_get_set_state_round_trip_is_bit_for_bit():
    plant = _run(RobotPlant(P), 1.990, 1e-3, 15, load_mass=1.0)      # crosses t_g
    state = plant.get_state()
    later = _run(plant, 2.005, 1e-3, 10, load_mass=1.0)
    first = later.get_state()
    fresh = RobotPlant(P)
    fresh.set_state(state)
    second = _run(fresh, 2.005, 1e-3, 10, load_mass=1.0).get_state()
    for key in first:
        assert np.array_equal(first[key], second[key]), key


def test_get_state_returns_copies():
    plant = RobotPlant(P)
    state = plant.get_state()
    state["q"][:] = 99.0
    plant.q[:] = 99.0
    np.testing.assert_array_equal(plant.q, P.q0)


def test_set_state_rejects_a_wrong_shape():
    plant = RobotPlant(P)
    state = plant.get_state()
    state["qd"] = np.zeros(3)
    with pytest.raises(InputError, match="qd must have 4 entries"):
        plant.set_state(state)


# --- errors ---------------------------------------------------------------------------------

@pytest.mark.parametrize("name, index, value, message", [
    ("tau", 2, math.nan, r"tau\[3\]=nan is not finite"),
    ("tau", 0, math.inf, r"tau\[1\]=inf is not finite"),
    ("tau_dist", 3, -math.inf, r"tau_dist\[4\]=-inf is not finite"),
    ("load_mass", None, math.nan, r"load_mass=nan is not finite"),
    ("load_mass", None, -0.1, r"load_mass=-0.1 is invalid"),
])
@pytest.mark.parametrize("call", ["step", "initialize"])
def test_bad_inputs_raise_input_error_naming_them(name, index, value, message, call):
    plant = RobotPlant(P)
    before = plant.get_state()
    args = {"tau": TAU.copy(), "tau_dist": ZERO.copy(), "load_mass": 0.5}
    if index is None:
        args[name] = value
    else:
        args[name][index] = value
    with pytest.raises(InputError, match=message):
        if call == "step":
            plant.step(0.0, 1e-3, **args)
        else:
            plant.initialize(0.0, **args)
    after = plant.get_state()
    assert all(np.array_equal(before[k], after[k]) for k in before)


@pytest.mark.parametrize("h", [0.0, -1e-3, math.nan, math.inf])
def test_bad_step_size_raises_input_error_with_the_value(h):
    with pytest.raises(InputError, match=f"h={h!r}"):
        RobotPlant(P).step(0.0, h, TAU, ZERO, 0.5)


def test_wrong_input_length_raises():
    with pytest.raises(InputError, match="tau must have 4 entries, got 3"):
        RobotPlant(P).step(0.0, 1e-3, np.zeros(3), ZERO, 0.5)


@pytest.mark.parametrize("n_substeps", [0, 2.5, True])
def test_bad_substep_count_raises(n_substeps):
    with pytest.raises(ParameterError, match="n_substeps"):
        RobotPlant(P, n_substeps=n_substeps)


def test_overspeed_raises_divergence_error_and_keeps_the_state():
    plant = RobotPlant(dataclasses.replace(P, max_joint_speed=5.0))
    before = plant.get_state()
    with pytest.raises(DivergenceError, match=r"joint \d: speed qd\[\d\]=.* exceeds "
                                              r"max_joint_speed=5.0 rad/s at t=0.01"):
        plant.step(0.0, 0.01, np.array([0.0, 0.0, 0.0, 200.0]), ZERO, 0.5)
    assert np.array_equal(plant.get_state()["qd"], before["qd"])


def test_non_finite_state_raises_divergence_error():
    # a torque of 1e300 N m overflows the integration to inf/nan
    plant = RobotPlant(P)
    with pytest.raises(DivergenceError, match="is not finite at t=0.001"):
        plant.step(0.0, 1e-3, np.array([1e300, 0.0, 0.0, 0.0]), ZERO, 0.5)


def test_overflow_inside_a_step_is_divergence_not_a_math_error():
    """A state that overflows inside the RK4 stages (math.cos(inf)) is reported as divergence,
    with the step's time, never as a bare ValueError or as NaN outputs."""
    from dualarm.errors import DivergenceError
    plant = RobotPlant(RobotParams(max_joint_speed=1e300))
    plant.reset()
    plant.initialize(0.0, np.zeros(4), np.zeros(4), 0.5)
    with pytest.raises(DivergenceError, match=r"plant step from t="):
        for k in range(100):
            plant.step(float(k), 1.0, np.full(4, 1e200), np.zeros(4), 0.5)
    assert np.isfinite(plant.q).all() and np.isfinite(plant.qdd).all()
