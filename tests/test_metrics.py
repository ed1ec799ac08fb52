"""Metrics against closed-form values on synthetic signals."""

import math

import numpy as np
import pytest

from dualarm.metrics import settling_time, tracking_metrics, window_max_abs_error

H = 1e-3
TIME = np.arange(0, 4001) * H          # 0 .. 4 s


def _signals():
    """Joint i error = a_i exp(-t / T_i): settling when a exp(-t/T) = band."""
    a = np.array([0.1, 0.05, 0.0, -0.2])
    T = np.array([0.1, 0.2, 1.0, 0.05])
    e = a * np.exp(-TIME[:, None] / T)
    q_ref = np.zeros((TIME.size, 4))
    return e, q_ref, a, T


def test_settling_time_matches_the_exponential_crossing():
    e, q_ref, a, T = _signals()
    m = tracking_metrics(TIME, e, q_ref, np.zeros_like(e), t_grasp=2.0, band=0.005)
    for i in range(4):
        if a[i] == 0:
            assert m["settling_time"][i] == 0.0
            continue
        exact = T[i] * math.log(abs(a[i]) / 0.005)
        # Sampled at 1 ms: the first sample inside the band lies within one step after the
        # exact crossing.
        assert exact <= m["settling_time"][i] <= exact + H


def test_settling_time_none_when_still_outside_at_grasp():
    e = np.full(TIME.size, 0.01)
    assert settling_time(TIME, e, 2.0) is None


def test_rmse_iae_and_max_against_closed_forms():
    e, q_ref, a, T = _signals()
    m = tracking_metrics(TIME, e, q_ref, np.zeros_like(e), t_grasp=2.0)
    for i in range(4):
        assert m["max_abs_error"][i] == pytest.approx(abs(a[i]), abs=0)
        iae = abs(a[i]) * T[i] * (1 - math.exp(-4.0 / T[i]))
        # Trapezoid rule error ~ h^2/12 * max|e''| * duration: far below 1e-6 here.
        assert m["iae"][i] == pytest.approx(iae, abs=1e-6)
        rms = math.sqrt(a[i] ** 2 * T[i] / 2 * (1 - math.exp(-8.0 / T[i])) / 4.0)
        # Mean over samples vs the integral mean: O(h / T) relative, here < 2 %.
        assert m["rmse"][i] == pytest.approx(rms, rel=2e-2, abs=1e-12)


def test_effort_and_chattering_of_a_square_wave():
    tau = np.zeros((TIME.size, 4))
    tau[:, 0] = np.where((np.arange(TIME.size) % 2) == 0, 1.0, -1.0)   # switches every step
    m = tracking_metrics(TIME, np.zeros((TIME.size, 4)), np.zeros((TIME.size, 4)), tau)
    # |tau| = 1 on 4000 intervals of 1 ms: effort 4 N^2 m^2 s (up to the float sum of h).
    assert m["control_effort"] == pytest.approx(4.0, rel=1e-9)
    # Rows 1..4000 carry applied torques: 3999 jumps of 2 N m over 4 s (row 0 is the
    # controller's output before its first step and is not counted).
    assert m["chattering"] == pytest.approx(3999 * 2 / 4.0, rel=1e-12)
    assert m["peak_torque"] == [1.0, 0.0, 0.0, 0.0]


def test_min_slip_margin_only_counts_the_carry():
    slip = np.where(TIME[:, None] < 2.0, -5.0, 1.0 + TIME[:, None]) * np.ones((1, 2))
    m = tracking_metrics(TIME, np.zeros((TIME.size, 4)), np.zeros((TIME.size, 4)),
                         np.zeros((TIME.size, 4)), slip_margin=slip, t_grasp=2.0)
    assert m["min_slip_margin"] == pytest.approx(3.0)


def test_window_max():
    e, q_ref, a, T = _signals()
    w = window_max_abs_error(TIME, e, q_ref, 1.0, 2.0)
    assert w[0] == pytest.approx(0.1 * math.exp(-10.0))
