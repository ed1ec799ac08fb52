"""Exception classes of the dual-arm package.

Each subclasses a builtin so that callers may catch the builtin; each message names the
offending field, input or time.
"""


class ParameterError(ValueError):
    """A parameter is out of its valid range (message names the field and the value)."""


class InputError(ValueError):
    """A run-time input (torque, state, disturbance) is NaN, infinite or out of range."""


class UnreachableError(ValueError):
    """A reference point lies outside an arm's workspace or at a singularity."""


class DivergenceError(RuntimeError):
    """The simulated state became non-finite or left its physical bounds."""
