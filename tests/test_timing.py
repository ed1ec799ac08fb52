"""The shared time-grid rules of ``dualarm.timing``: the step count and the time-event rule."""

from __future__ import annotations

import math

import pytest

from dualarm.errors import InputError, TimingError
from dualarm.timing import check_step_size, step_count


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
