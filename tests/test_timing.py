"""The shared time-grid rules of ``dualarm.timing``: the step count and the time-event rule.

The time events are checked on the math objects (no FMI) against three clocks a host may use:
the step count t_k = k h (our master, the monolithic run), libcosim's integer nanoseconds
t_k = k h_ns / 1e9 with h_k = t_(k+1) - t_k, and the accumulated t_(k+1) = t_k + h (Ecos,
CoFmuPy). Each component sees two kinds of time at communication point k: t_k itself (the
controller's ``step(t_k, h_k)``, the plant's first substep) and t_(k-1) + h_(k-1), the float an
FMU computes for its outputs after ``doStep(t_(k-1), h_(k-1))`` (the sources, the plant's
outputs). Every event must fire at the same k with every clock and both kinds of time: at the
point of the event time when it is on the grid, else at the first point after it.
"""

from __future__ import annotations

import dataclasses
import math
from fractions import Fraction

import numpy as np
import pytest

from dualarm.bsmc import BsmcController, NominalModel
from dualarm.disturbance import DisturbanceSource
from dualarm.errors import InputError, TimingError
from dualarm.params import BsmcParams, DisturbanceParams, RobotParams, TrajectoryParams
from dualarm.plant import RobotPlant
from dualarm.trajectory import Reference
from dualarm.timing import (EVENT_TIME_TOLERANCE, check_step_size, event_reached,
                            event_threshold, step_count)


# --- the whole-number-of-steps rule -----------------------------------------------------------

@pytest.mark.parametrize("stop, h, n", [
    (8.0, 1e-3, 8000), (8, 1e-3, 8000), (1.0, 1e-4, 10000), (0.3, 0.1, 3), (2.3, 1e-3, 2300),
    (1e-3, 1e-3, 1), (8.0 + 1e-13, 1e-3, 8000), (500.0, 1e-4, 5_000_000), (7.0, 0.5, 14)])
def test_step_count_accepts_whole_numbers_of_steps(stop, h, n):
    assert step_count(stop, h) == n
    assert step_count(stop, h, start_time=1.25) == n      # the start only has to be finite


@pytest.mark.parametrize("stop, h, message", [
    (8.0005, 1e-3, "stop_time=8.0005 is not a whole number of steps of step_size=0.001 "
                   "(8000.5 steps)"),
    (0.01, 0.003, "stop_time=0.01 is not a whole number of steps of step_size=0.003 "
                  "(3.33333 steps)"),
    (1e-4, 1e-3, "stop_time=0.0001 is not a whole number of steps of step_size=0.001 (0.1 "),
    (1.0 + 1e-8, 1e-3, "is not a whole number of steps"),
    (0.0, 1e-3, "stop_time=0.0 is invalid: expected a finite number > 0"),
    (-1.0, 1e-3, "stop_time=-1.0 is invalid: expected a finite number > 0"),
    (math.inf, 1e-3, "stop_time=inf is invalid: expected a finite number > 0"),
    (math.nan, 1e-3, "stop_time=nan is invalid: expected a finite number > 0"),
    (True, 1e-3, "stop_time=True is invalid: expected a finite number > 0"),
    ("8", 1e-3, "stop_time='8' is invalid: expected a finite number > 0"),
    (1.0, 0.0, "step_size=0.0 is invalid: expected a finite number > 0"),
    (1.0, -1e-3, "step_size=-0.001 is invalid: expected a finite number > 0"),
    (1.0, math.nan, "step_size=nan is invalid: expected a finite number > 0"),
    (1.0, math.inf, "step_size=inf is invalid: expected a finite number > 0")])
def test_step_count_refuses_with_a_message_naming_the_option(stop, h, message):
    with pytest.raises(TimingError) as info:
        step_count(stop, h)
    assert message in str(info.value)
    assert isinstance(info.value, ValueError)


def test_step_count_refuses_a_start_time_that_is_not_finite():
    with pytest.raises(TimingError, match=r"^start_time=nan is not finite$"):
        step_count(1.0, 1e-3, start_time=math.nan)


@pytest.mark.parametrize("h", [0.0, -1e-3, math.nan, math.inf, -math.inf, True, "x", None])
def test_check_step_size_refuses_naming_the_label(h):
    with pytest.raises(TimingError, match=r"^step_size=.* is invalid: expected a finite "
                                          r"number > 0$"):
        check_step_size(h, "step_size")
    with pytest.raises(InputError, match="^h="):      # TimingError is an InputError
        check_step_size(h)


def test_check_step_size_returns_a_float():
    assert check_step_size(1e-3) == 1e-3 and type(check_step_size(1)) is float


# --- the time-event rule ----------------------------------------------------------------------

def test_event_rule_counts_a_hair_below_as_at_the_event():
    for t_e in (2.0, 3.0, 4.0, 5.0, 500.0, 0.0, 0.5, -1.0):
        below = t_e - 0.5 * EVENT_TIME_TOLERANCE * max(1.0, abs(t_e))
        assert event_reached(t_e, t_e) and event_reached(below, t_e)
        assert event_reached(math.nextafter(t_e, -math.inf), t_e)
        assert not event_reached(t_e - 2.0 * EVENT_TIME_TOLERANCE * max(1.0, abs(t_e)), t_e)
        assert event_reached(t_e, t_e) == (t_e >= event_threshold(t_e))


def test_event_threshold_is_far_inside_a_step():
    # 1e-9 of the event time: 2 ns at the default times, 0.5 us at 500 s; 1 % of a 0.1 ms
    # step up to |t_e| = 1e3 s.
    assert 2.0 - event_threshold(2.0) == pytest.approx(2e-9, rel=1e-6)
    assert 1e3 - event_threshold(1e3) <= 0.01 * 1e-4


def _clock(kind: str, h: str, n: int) -> tuple[list, list]:
    """(t_k for k = 0..n, h_k for k = 0..n-1) of one host clock; h a decimal string [s]."""
    hf = float(h)
    if kind == "step-count":
        return [k * hf for k in range(n + 1)], [hf] * n
    if kind == "libcosim":
        h_ns = round(Fraction(h) * 10**9)
        t = [k * h_ns / 1e9 for k in range(n + 1)]
        return t, [t[k + 1] - t[k] for k in range(n)]
    t, acc = [0.0], 0.0
    for _ in range(n):
        acc += hf
        t.append(acc)
    return t, [hf] * n


CLOCKS = ("step-count", "libcosim", "accumulate")
STEPS = ("0.001", "0.0001")


def _first_index(t_event: str, h: str) -> int:
    """The exact grid's answer: the first k with k h >= t_event (decimal, exact arithmetic)."""
    return math.ceil(Fraction(t_event) / Fraction(h))


def _assert_fires_at(probe, t_event: str, h: str, clock: str, times=None) -> None:
    """``probe(t)`` (the component's event seen at time t) is off at point k - 1 and on at
    point k, for both kinds of time, k the exact grid's index; likewise one point further on."""
    k = _first_index(t_event, h)
    t, hk = times if times is not None else _clock(clock, h, k + 1)
    for j, expected in ((k - 1, False), (k, True), (k + 1, True)):
        at_point = t[j]
        from_previous = t[j - 1] + hk[j - 1]
        for time in (at_point, from_previous):
            seen = "on" if not expected else "off"
            assert probe(time) is expected, (
                f"{clock} clock, h={h}: event at {t_event} s seen {seen} at k={j} "
                f"(t={time!r}); the exact grid switches at k={k}")


# Events: the defaults (2 s grasp, 3 s and 5 s torque steps, 4 s mass step) and times between
# two communication points, near one end of the step or in its middle.
def _event_times(base: str, h: str) -> list:
    step = Fraction(h)
    return [base] + [str(float(Fraction(base) + f * step)) for f in (Fraction(1, 2),
                                                                     Fraction(1, 10),
                                                                     Fraction(9, 10))]


# --- each component ---------------------------------------------------------------------------

ROBOT = RobotParams()
_TAU = np.array([0.3, -0.2, 0.1, 0.4])
_ZERO = np.zeros(4)


def _trajectory_probes(t_grasp: float):
    """(carry started, hold started) at t, seen through the reference's hand velocity: the
    approach is at rest to 1e-16 m/s from 1.5 s on, the carry moves at r_m phi, the hold rests."""
    p = TrajectoryParams(t_grasp=t_grasp)
    ref = Reference(p)
    speed = p.r_m * p.phi

    def carry(t):
        return bool(ref.hand_reference(t)[1][0, 1] < -0.5 * speed)

    def hold(t):
        return bool(np.all(ref.evaluate(t).qd_ref == 0.0))

    return carry, hold


def _plant_probes(t_grasp: float, h: float):
    """(outputs grasped at t, first substep from t grasped): the plant's ``grasped`` after
    ``initialize(t)``; a one-substep step from t against one of a plant that never grasps."""
    robot = dataclasses.replace(ROBOT, t_grasp=t_grasp)
    plant = RobotPlant(robot)
    stepper = RobotPlant(robot, n_substeps=1)
    never = RobotPlant(dataclasses.replace(ROBOT, t_grasp=1e6), n_substeps=1)
    never.step(0.0, h, _TAU, _ZERO, 0.5)

    def outputs(t):
        plant.initialize(t, _TAU, _ZERO, 0.5)
        return plant.grasped

    def substep(t):
        stepper.reset()
        stepper.step(t, h, _TAU, _ZERO, 0.5)
        return not np.array_equal(stepper.qd, never.qd)

    return outputs, substep


_STATE = (np.array([0.6, 1.6, 3.0, -2.0]), np.array([0.1, -0.2, 0.3, 0.1]),
          np.array([0.62, 1.58, 3.01, -2.02]), np.array([0.0, -0.1, 0.2, 0.05]),
          np.array([0.5, -0.3, 0.2, 0.1]))


def _controller_probes(t_grasp: float):
    """(nominal model has its grasp forces at t, BSMC torque uses them): K_hat against the
    load-free model, and the controller's torque against that of one that never grasps."""
    robot = dataclasses.replace(ROBOT, t_grasp=t_grasp)
    model = NominalModel(robot)
    lists = [v.tolist() for v in _STATE]
    free = NominalModel(dataclasses.replace(robot, t_grasp=1e6)).k_hat(0.0, *lists)
    ctrl = BsmcController(BsmcParams(robot=robot))
    ctrl_free = BsmcController(BsmcParams(robot=dataclasses.replace(robot, t_grasp=1e6)))
    tau_free = ctrl_free.step(0.0, 1e-3, *_STATE).tau

    def k_hat(t):
        return model.k_hat(t, *lists) != free

    def torque(t):
        return not np.array_equal(ctrl.step(t, 1e-3, *_STATE).tau, tau_free)

    return k_hat, torque


def _disturbance_probes(step_time: tuple, mass_step_time: float):
    """(torque step i on at t for i = 1..4, load mass stepped at t), against a source whose
    steps are zero (the sinusoids are the same floats in both)."""
    p = DisturbanceParams(scenario=2, step=(1.0, 1.0, 1.0, 1.0), step_time=step_time,
                          mass_step_time=mass_step_time)
    source = DisturbanceSource(p)
    flat = DisturbanceSource(dataclasses.replace(p, step=(0.0, 0.0, 0.0, 0.0)))

    def joint(i):
        return lambda t: bool(source.evaluate(t)[0][i] - flat.evaluate(t)[0][i] > 0.5)

    def mass(t):
        return source.evaluate(t)[1] == p.load_mass_final

    return [joint(i) for i in range(4)], mass


@pytest.mark.parametrize("clock", CLOCKS)
@pytest.mark.parametrize("h", STEPS)
def test_the_grasp_fires_at_the_same_step_in_every_component_and_clock(clock, h):
    for t_event in _event_times("2", h):
        t_g = float(t_event)
        carry, _ = _trajectory_probes(t_g)
        outputs, substep = _plant_probes(t_g, float(h))
        k_hat, torque = _controller_probes(t_g)
        for probe in (carry, outputs, substep, k_hat, torque):
            _assert_fires_at(probe, t_event, h, clock)


@pytest.mark.parametrize("clock", CLOCKS)
@pytest.mark.parametrize("h", STEPS)
def test_the_end_of_the_carry_fires_at_the_same_step_in_every_clock(clock, h):
    # t_end = t_g + pi / phi = 8 s for the defaults; off the grid for t_g between points.
    for t_event in _event_times("8", h):
        _, hold = _trajectory_probes(float(Fraction(t_event) - 6))
        assert TrajectoryParams(t_grasp=float(Fraction(t_event) - 6)).t_end == float(t_event)
        _assert_fires_at(hold, t_event, h, clock)


@pytest.mark.parametrize("clock", CLOCKS)
@pytest.mark.parametrize("h", STEPS)
def test_the_disturbance_steps_fire_at_the_same_step_in_every_clock(clock, h):
    default = DisturbanceParams()
    joints, mass = _disturbance_probes(default.step_time, default.mass_step_time)
    _assert_fires_at(joints[0], "3", h, clock)          # T_d1 += 1 from 3 s
    _assert_fires_at(joints[2], "5", h, clock)          # T_d3 += 1 from 5 s
    _assert_fires_at(mass, "4", h, clock)               # 0.5 -> 1.0 kg at 4 s
    for base in ("3", "4", "5"):
        for t_event in _event_times(base, h):
            joints, mass = _disturbance_probes((float(t_event),) * 4, float(t_event))
            for probe in (*joints, mass):
                _assert_fires_at(probe, t_event, h, clock)


@pytest.mark.parametrize("h", STEPS)
def test_a_long_accumulated_run_still_fires_on_time(h):
    """500 s accumulated (5e5 steps at 1 ms, 5e6 at 0.1 ms): the clock is 4.9e-9 s and 5.4e-8 s
    below 500 s, beyond the 1e-9 s tolerance of the past; the rule's 5e-7 s covers it."""
    k = _first_index("500", h)
    times = _clock("accumulate", h, k + 2)
    assert times[0][k] < 500.0 - 1e-9                   # the old absolute tolerance would fail
    carry, hold = _trajectory_probes(500.0)
    outputs, substep = _plant_probes(500.0, float(h))
    k_hat, torque = _controller_probes(500.0)
    joints, mass = _disturbance_probes((500.0,) * 4, 500.0)
    for probe in (carry, outputs, substep, k_hat, torque, *joints, mass):
        _assert_fires_at(probe, "500", h, "accumulate", times)
    for t_event in _event_times("500", h)[1:]:          # between points, near 500 s
        joints, mass = _disturbance_probes((float(t_event),) * 4, float(t_event))
        for probe in (*joints, mass):
            _assert_fires_at(probe, t_event, h, "accumulate", times)
