"""Tracking metrics of a closed-loop run, computed from sampled time series.

The same functions serve the monolithic run and the co-simulation master, so both report the
same numbers for the same samples. All inputs are sampled at the communication points
t_k = k h; ``tau`` row k is the torque the plant received over the interval ending at t_k
(the recording convention of the co-simulation: a row holds the outputs after the step).

With e = q - q_ref, per joint i, over every sample k of the run (the whole-run window):

    rmse_i          = sqrt(mean_k e_i(t_k)^2)                       [rad]
    max_abs_error_i = max_k |e_i(t_k)|                              [rad]
    iae_i           = integral |e_i| dt (trapezoid)                 [rad s]
    settling_time_i = first sample time after which |e_i| < band until t_grasp  [s]
                      (approach phase only; None if |e_i| >= band at the last approach sample)
    peak_torque_i   = max_k |tau_i(t_k)|                            [N m]

and over the carry window C = {k : t_k >= t_grasp} (from the grasp to the last sample, i.e.
t_grasp <= t <= stop; the approach's exponential transient is left out, the velocity jump of
the reference at t_grasp is in):

    rmse_carry_i               = sqrt(mean_(k in C) e_i(t_k)^2)      [rad]
    max_abs_error_carry_i      = max_(k in C) |e_i(t_k)|             [rad]
    max_abs_error_carry_time_i = the first t_k, k in C, where that maximum is reached  [s]
    peak_torque_carry_i        = max_(k in C) |tau_i(t_k)|           [N m]

each None when C is empty (the run stopped before t_grasp);

and for the whole robot:

    control_effort  = sum_k ||tau(t_k)||^2 h   (exact for the zero-order-hold torque) [N2 m2 s]
    chattering      = sum_i sum_(k>=1) |tau_i(t_k+1) - tau_i(t_k)| / T  (total variation per second,
                      summed over the joints)                                         [N m/s]
    min_slip_margin = min over t >= t_grasp of both hands' slip margins (None without data) [N]

"t >= t_grasp" and the window bounds are the time-event rule of ``timing`` (a sample time within
its tolerance below t_grasp belongs to the carry), the rule by which the plant and the
controllers switch: the windows hold the same samples whatever clock produced the times.
"""

from __future__ import annotations

import numpy as np

from .timing import event_threshold

#: Default settling band on the joint error [rad] (the interface's default).
SETTLING_BAND = 0.005


def settling_time(time: np.ndarray, error: np.ndarray, t_grasp: float,
                  band: float = SETTLING_BAND) -> float | None:
    """First time after which |error| stays below ``band`` until ``t_grasp``.

    Parameters
    ----------
    time : (N,) sample times [s], increasing.
    error : (N,) error of one joint [rad].

    Returns 0.0 when the error never leaves the band, None when it is outside the band at the
    last sample before ``t_grasp`` (it did not settle in the approach phase).
    """
    approach = time < event_threshold(t_grasp)
    t = time[approach]
    outside = np.abs(error[approach]) >= band
    if t.size == 0:
        return None
    if not outside.any():
        return 0.0
    last = int(np.flatnonzero(outside)[-1])
    if last + 1 >= t.size:
        return None
    return float(t[last + 1])


def window_max_abs_error(time: np.ndarray, q: np.ndarray, q_ref: np.ndarray,
                         t_start: float, t_stop: float) -> list:
    """max |q - q_ref| per joint over samples with t_start <= t < t_stop; shape (4,) as list."""
    mask = (time >= event_threshold(t_start)) & (time < event_threshold(t_stop))
    if not mask.any():
        return [None] * q.shape[1]
    return [float(v) for v in np.max(np.abs(q[mask] - q_ref[mask]), axis=0)]


def carry_metrics(time: np.ndarray, e: np.ndarray, tau: np.ndarray, t_grasp: float) -> dict:
    """The carry-window metrics of the module docstring (lists of None without carry samples).

    Parameters
    ----------
    time : (N,) [s]; e : (N, n) joint errors [rad]; tau : (N, n) [N m]; t_grasp : [s].
    """
    carry = time >= event_threshold(t_grasp)
    n_joints = e.shape[1]
    if not carry.any():
        return {key: [None] * n_joints for key in ("rmse_carry", "max_abs_error_carry",
                                                    "max_abs_error_carry_time",
                                                    "peak_torque_carry")}
    t, e, tau = time[carry], e[carry], tau[carry]
    abs_e = np.abs(e)
    worst = np.argmax(abs_e, axis=0)
    return {
        "rmse_carry": [float(v) for v in np.sqrt(np.mean(e * e, axis=0))],
        "max_abs_error_carry": [float(abs_e[k, i]) for i, k in enumerate(worst)],
        "max_abs_error_carry_time": [float(t[k]) for k in worst],
        "peak_torque_carry": [float(v) for v in np.abs(tau).max(axis=0)],
    }


def tracking_metrics(time: np.ndarray, q: np.ndarray, q_ref: np.ndarray, tau: np.ndarray,
                     slip_margin: np.ndarray | None = None, t_grasp: float = 2.0,
                     band: float = SETTLING_BAND) -> dict:
    """All metrics of the module docstring as a JSON-ready dict.

    Parameters
    ----------
    time : (N,) [s]; q, q_ref : (N, 4) [rad]; tau : (N, 4) [N m];
    slip_margin : (N, 2) [N] or None; t_grasp : grasp time [s]; band : settling band [rad].
    """
    time = np.asarray(time, dtype=float)
    e = np.asarray(q, dtype=float) - np.asarray(q_ref, dtype=float)
    tau = np.asarray(tau, dtype=float)
    n_joints = e.shape[1]
    duration = float(time[-1] - time[0]) if time.size > 1 else 0.0
    h = float(np.diff(time).mean()) if time.size > 1 else 0.0
    abs_e = np.abs(e)
    if time.size > 1:
        iae = np.sum(0.5 * (abs_e[1:] + abs_e[:-1]) * np.diff(time)[:, None], axis=0)
    else:
        iae = np.zeros(n_joints)
    # Row 0 holds the controller's output before its first step (no torque was applied yet),
    # so the total variation starts at row 1, like the control effort.
    tv = np.sum(np.abs(np.diff(tau[1:], axis=0)), axis=0) if time.size > 2 else np.zeros(n_joints)
    chattering = tv / duration if duration > 0 else np.zeros(n_joints)
    min_slip = None
    if slip_margin is not None:
        carry = time >= event_threshold(t_grasp)
        if carry.any():
            min_slip = float(np.min(np.asarray(slip_margin)[carry]))
    return {
        "rmse": [float(v) for v in np.sqrt(np.mean(e * e, axis=0))],
        "max_abs_error": [float(v) for v in abs_e.max(axis=0)],
        "settling_time": [settling_time(time, e[:, i], t_grasp, band) for i in range(n_joints)],
        "iae": [float(v) for v in iae],
        "peak_torque": [float(v) for v in np.abs(tau).max(axis=0)],
        **carry_metrics(time, e, tau, t_grasp),
        "control_effort": float(np.sum(tau[1:] ** 2) * h),
        "chattering": float(np.sum(chattering)),
        "chattering_per_joint": [float(v) for v in chattering],
        "min_slip_margin": min_slip,
        "settling_band": band,
    }
