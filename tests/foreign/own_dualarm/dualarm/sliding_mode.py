"""The user's modified ``saturated``: it ignores the torque it gets and returns the marker
torques of ``dualarm.marker`` (the host's ``dualarm.sliding_mode.saturated`` returns the
torque it gets, clipped), so a run shows at once whose code ran."""

from .marker import TAU


def saturated(tau, tau_max, tau_limit=float("inf"), t=None):
    return list(TAU)
