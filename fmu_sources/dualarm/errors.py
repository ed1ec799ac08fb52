"""Exception classes of the dual-arm package.

Each subclasses a builtin so that callers may catch the builtin; each message names the
offending field, input or time.
"""


class ParameterError(ValueError):
    """A parameter is out of its valid range (message names the field and the value)."""


class InputError(ValueError):
    """A run-time input (torque, state, disturbance) is NaN, infinite or out of range."""


class TimingError(InputError):
    """A time grid is invalid: a step size or stop time that is not a finite number > 0, or a
    run that is not a whole number of steps (``timing``). An InputError, because a step size
    is a run-time input of every ``step``; a ValueError like the others."""


class UnreachableError(ValueError):
    """A reference point lies outside an arm's workspace or at a singularity."""


class DivergenceError(RuntimeError):
    """The simulated state became non-finite or left its physical bounds."""
