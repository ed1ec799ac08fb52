"""Joint disturbances and the load-mass schedule of the two scenarios (spec section 6).

Scenario 1: T_d = 0 and the load mass stays ``load_mass_initial``.

Scenario 2, joint i = 1..4 (the T_d of the paper's eq. 9, Fig. 8 reconstructed)::

    T_di(t) = A_i sin(w_i t + p_i) + S_i 1(t >= T_i) + n_i(t)
    load mass = load_mass_initial for t < mass_step_time, load_mass_final from it on (Fig. 9)

The defaults give T_d1 = 2 sin 3t + 1(t >= 3), T_d2 = 1.5 cos 3t, T_d3 = 2 sin(3t + pi/3) +
1(t >= 5), T_d4 = 1.5 cos 2t and the step 0.5 -> 1.0 kg at t = 4 s.

The steps at T_i and at mass_step_time are time events: "t >= T" is the rule of
``timing.event_threshold`` (a time within its tolerance below T counts as at T), so that every
FMI host's clock switches at the same communication point.

Band-limited noise n_i (only when noise_std > 0), stateless in t: a sum of N = NOISE_TERMS
sinusoids per joint::

    n_i(t) = sum_k a sin(2 pi f_ik t + phi_ik),   a = noise_std sqrt(2 / N)
    f_ik ~ uniform on (0, noise_bandwidth] Hz,   phi_ik ~ uniform on [0, 2 pi)

drawn once in the constructor from ``numpy.random.default_rng(noise_seed)`` (joints independent,
one (4, N) draw each for frequencies and phases). Each term has mean power a^2 / 2, and terms of
different frequency are uncorrelated over long windows, so the long-run standard deviation is
sqrt(N a^2 / 2) = noise_std; by the central limit theorem the amplitude distribution is close to
Gaussian. No frequency lies above the bandwidth, so there is no spectral content above it. The
value at t depends on t and the seed only: any FMU step size or restart sees the same signal.
"""

from __future__ import annotations

import math

import numpy as np

from .errors import InputError
from .libm import *  # noqa: F403 - the C library's functions (libm.py)
from .params import DisturbanceParams
from .timing import event_threshold

#: Number of sinusoids per joint in the band-limited noise.
NOISE_TERMS = 32

#: The order of ``DisturbanceSource.values``: (name, length), as the FMU's output buffer takes it.
VALUES = (("tau_dist", 4), ("load_mass", 1))


def _check_time(t: float) -> float:
    t = float(t)
    if not math.isfinite(t):
        raise InputError(f"t={t!r} is invalid: time must be finite")
    return t


def joint_disturbance(t: float, params: DisturbanceParams) -> np.ndarray:
    """Deterministic part of T_d at t: sinusoids plus steps (zero in scenario 1), shape (4,) [N m].

    The noise is not included (it needs the seeded draw of ``DisturbanceSource``).
    """
    return _joint_disturbance(_check_time(t), params, _step_thresholds(params))


def load_mass_schedule(t: float, params: DisturbanceParams) -> float:
    """Load mass at t [kg]: constant in scenario 1, a step at mass_step_time in scenario 2."""
    return _load_mass(_check_time(t), params, event_threshold(params.mass_step_time))


def _step_thresholds(params: DisturbanceParams) -> tuple:
    """The four ``event_threshold(step_time[i])``: step i is on for t >= the i-th value."""
    return tuple(event_threshold(T) for T in params.step_time)


def _joint_disturbance(t: float, p: DisturbanceParams, step_from: tuple) -> np.ndarray:
    if p.scenario == 1:
        return np.zeros(4)
    return np.array(_joint_values(t, _sinusoids(p), step_from))


def _sinusoids(p: DisturbanceParams) -> tuple:
    """(A_1..A_4, w_1..w_4, p_1..p_4, S_1..S_4) as 16 floats, for ``_joint_values``."""
    return tuple(float(v) for v in (*p.amplitude, *p.omega, *p.phase, *p.step))


def _joint_values(t: float, sines: tuple, step_from: tuple) -> tuple:
    """The scenario-2 T_d at t [N m] as four floats (sines: ``_sinusoids``; step_from: the
    steps' ``_step_thresholds``) (a function, so that disturbance.pxd can type it)."""
    out = [0.0, 0.0, 0.0, 0.0]
    for i in range(4):
        x = sines[4 + i] * t + sines[8 + i]
        if not isfinite(x):        # math.sin(inf) would raise a bare "math domain error"
            raise InputError(f"t={t!r} s is out of range: the phase omega[{i + 1}] t + "
                             f"phase[{i + 1}] overflows")
        out[i] = sines[i] * sin(x) + (sines[12 + i] if t >= step_from[i] else 0.0)
    return tuple(out)


def _load_mass(t: float, p: DisturbanceParams, mass_step_from: float) -> float:
    if p.scenario == 2 and t >= mass_step_from:
        return p.load_mass_final
    return p.load_mass_initial


class DisturbanceSource:
    """T_d and the load mass as pure functions of t, with seeded band-limited noise.

    Parameters
    ----------
    params : DisturbanceParams

    Attributes
    ----------
    noise_frequency : np.ndarray, shape (4, NOISE_TERMS) [Hz] (zeros when there is no noise)
    noise_phase : np.ndarray, shape (4, NOISE_TERMS) [rad]
    noise_amplitude : float [N m], amplitude a of every term
    """

    def __init__(self, params: DisturbanceParams) -> None:
        self.params = params
        self._noisy = params.scenario == 2 and params.noise_std > 0.0
        rng = np.random.default_rng(params.noise_seed)
        # 1 - U[0, 1) lies in (0, 1]: frequencies in (0, bandwidth], as documented.
        self.noise_frequency = params.noise_bandwidth * (1.0 - rng.random((4, NOISE_TERMS)))
        self.noise_phase = 2.0 * math.pi * rng.random((4, NOISE_TERMS))
        self.noise_amplitude = params.noise_std * math.sqrt(2.0 / NOISE_TERMS)
        self._omega_noise = 2.0 * math.pi * self.noise_frequency
        self._omega_noise_max = float(self._omega_noise.max())
        self._step_from = _step_thresholds(params)
        self._mass_step_from = event_threshold(params.mass_step_time)
        self._sines = _sinusoids(params)

    def noise(self, t: float) -> np.ndarray:
        """The band-limited noise n(t), shape (4,) [N m] (zeros without noise)."""
        t = _check_time(t)
        if not self._noisy:
            return np.zeros(4)
        if not math.isfinite(self._omega_noise_max * t):   # else np.sin(inf): a silent nan
            raise InputError(f"t={t!r} s is out of range: the noise phase 2 pi f t overflows")
        return self.noise_amplitude * np.sin(self._omega_noise * t + self.noise_phase).sum(axis=1)

    def evaluate(self, t: float) -> tuple[np.ndarray, float]:
        """(tau_dist shape (4,) [N m], load_mass [kg]) at time t [s].

        Raises
        ------
        InputError
            t is not finite, or so large (|t| > ~5e306 s) that a phase omega t overflows.
        """
        v = self.values(t)
        return np.array(v[:4]), v[4]

    def values(self, t: float) -> tuple:
        """``evaluate(t)`` as five floats: tau_dist (4) [N m], load_mass [kg] (``VALUES``), one
        tuple for an FMU's output buffer; the same errors."""
        t = _check_time(t)
        mass = _load_mass(t, self.params, self._mass_step_from)
        if self.params.scenario == 1:
            return 0.0, 0.0, 0.0, 0.0, mass
        d1, d2, d3, d4 = _joint_values(t, self._sines, self._step_from)
        if self._noisy:
            n1, n2, n3, n4 = self.noise(t).tolist()
            return d1 + n1, d2 + n2, d3 + n3, d4 + n4, mass
        return d1, d2, d3, d4, mass
