"""The time-grid rules every component and every master share, written once.

Step counts
-----------
``step_count(stop_time, step_size)``: a run of ``stop_time`` seconds in steps of ``step_size``
must be a whole number of steps: the ratio stop_time / step_size may differ from its nearest
integer n >= 1 by at most STEP_COUNT_TOLERANCE * max(1, n) steps (a relative test in steps, so
it means the same at any step size: 8.0005 s at 1 ms, 8000.5 steps, is refused at once).
``check_step_size(h)``: a step size is a finite number > 0.

Time events
-----------
A time event is an instant t_e at which a component switches (the grasp t_g of the plant, the
reference and the controllers' nominal model; the end of the carry; the disturbance steps
T_i; the load-mass step). The rule, for a (communication) time t::

    reached  <=>  t >= t_e - EVENT_TIME_TOLERANCE * max(1 s, |t_e|)

so a time a hair below t_e counts as at the event. ``event_threshold(t_e)`` is that bound,
computed once (the hot paths keep one float compare, ``t >= threshold``);
``event_reached(t, t_e)`` is the same test in one call.

Why a tolerance. FMI hosts compute their communication points differently: our master and the
monolithic run use t_k = k h; libcosim an integer-nanosecond clock, k h_ns / 1e9 (correctly
rounded, within half an ulp); Ecos, CoFmuPy and others accumulate t_(k+1) = t_k + h in floating
point. At h = 1 ms the last gives t_2000 = 1.9999999999998905, t_3000 = 2.9999999999997806,
t_4000 = 3.9999999999996705, t_5000 = 5.000000000000004: with a bare ``t >= t_e`` the carry,
the torque step and the load change would start one step late in such a host, and only there.

Why relative to the event time, not absolute and not relative to the step. Each addition of
an accumulated clock rounds by at most half an ulp of t, i.e. by at most t 2^-53, so after N
steps to time T the clock is off by at most N T 2^-53: the error *relative to T* is bounded by
the number of steps, N 1.1e-16, whatever the step size. A tolerance relative to t_e therefore
covers a fixed number of steps at every step size. (Measured: 4.9e-9 s at T = 500 s with
h = 1 ms, 5.4e-8 s with h = 0.1 ms, i.e. 1e-11 and 1.1e-10 of T; an absolute 1e-9 s is
already exceeded at 500 s and 1 ms.) A tolerance relative to the step is not available: the
sources are pure functions of t (``Reference.evaluate(t)``, ``DisturbanceSource.evaluate(t)``),
evaluated by the monolithic run and by every FMU with t alone. The floor of 1 s keeps the
tolerance at 1e-9 s for events near t = 0.

Why 1e-9. It must be far above the clock error and far below the step:
- clock error: N 2^-53 <= 1e-9 for N <= 9.0e6 steps (the worst-case bound; real clocks stay
  far inside it, 1.1e-10 of T after the 5e6 steps of 500 s at 0.1 ms);
- deliberate events: an event t_e that lies between two communication points still fires at
  the first point after it, unless it lies less than 1e-9 |t_e| after a point, where it counts
  as at that point. That window is at most 1 % of the step while |t_e| <= 1e7 h: 10^4 s at
  1 ms, 10^3 s at 0.1 ms, 100 s at 10 us (the plant's RK4 substeps h / n decide the grasp by
  the same rule: the same bound holds with h / n).
Limits, therefore: runs up to 9e6 steps with any clock above; steps h >= 1e-7 |t_e| for events
between points to be placed to 1 % of a step. On the grid t_k = k h every event of the
defaults (2, 3, 4, 5, 8 s at 1 ms or 0.1 ms) is hit exactly, so the decisions there are those
of a bare ``t >= t_e``.
"""

from __future__ import annotations

import math

from .errors import TimingError

#: Relative tolerance of the time-event rule (see the module docstring): a time t counts as
#: at or after the event t_e when t >= t_e - EVENT_TIME_TOLERANCE * max(1, |t_e|) [s].
EVENT_TIME_TOLERANCE = 1e-9

#: Relative tolerance, in steps, of the whole-number-of-steps rule of ``step_count``.
STEP_COUNT_TOLERANCE = 1e-9


def event_threshold(t_event: float) -> float:
    """The earliest time [s] that counts as at or after the event ``t_event`` [s].

    ``t >= event_threshold(t_event)`` is the time-event rule (``event_reached``) as one float
    compare; precompute it where the test runs in a hot loop.
    """
    t_event = float(t_event)
    return t_event - EVENT_TIME_TOLERANCE * max(1.0, abs(t_event))


def event_reached(t: float, t_event: float) -> bool:
    """Whether the time t [s] is at or after the event ``t_event`` [s] (within the tolerance)."""
    return t >= event_threshold(t_event)


def _check_positive(label: str, value) -> None:
    if isinstance(value, bool) or not isinstance(value, (int, float)) \
            or not math.isfinite(value) or value <= 0:
        raise TimingError(f"{label}={value!r} is invalid: expected a finite number > 0")


def check_step_size(h, label: str = "h") -> float:
    """``h`` as a float; TimingError "<label>=<h> is invalid: expected a finite number > 0"
    unless it is a finite number > 0 (numpy scalars included, bools refused)."""
    if isinstance(h, bool):
        raise TimingError(f"{label}={h!r} is invalid: expected a finite number > 0")
    try:
        value = float(h)
    except (TypeError, ValueError):
        raise TimingError(f"{label}={h!r} is invalid: expected a finite number > 0") from None
    if not (value > 0.0 and math.isfinite(value)):
        raise TimingError(f"{label}={value!r} is invalid: expected a finite number > 0")
    return value


def step_count(stop_time: float, step_size: float, start_time: float = 0.0) -> int:
    """The number of steps of ``step_size`` in a run of ``stop_time`` seconds.

    ``stop_time`` is the length of the run from ``start_time`` (the masters' convention: the
    run covers [start_time, start_time + stop_time]); ``start_time`` only has to be finite.

    Raises
    ------
    TimingError
        "stop_time=... is invalid: expected a finite number > 0" (likewise step_size) for a
        value that is not a finite number > 0; "start_time=... is not finite"; "stop_time=8.0005
        is not a whole number of steps of step_size=0.001 (8000.5 steps)" when the ratio is
        not within STEP_COUNT_TOLERANCE * max(1, n) steps of an integer n >= 1.
    """
    _check_positive("stop_time", stop_time)
    _check_positive("step_size", step_size)
    if isinstance(start_time, bool) or not isinstance(start_time, (int, float)) \
            or not math.isfinite(start_time):
        raise TimingError(f"start_time={start_time!r} is not finite")
    ratio = stop_time / step_size
    n = round(ratio)
    if n < 1 or abs(ratio - n) > STEP_COUNT_TOLERANCE * max(1.0, ratio):
        raise TimingError(f"stop_time={stop_time!r} is not a whole number of steps of "
                          f"step_size={step_size!r} ({ratio:.6g} steps)")
    return n
