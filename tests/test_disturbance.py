"""Disturbance source against the scenario formulas written out independently (spec section 6),
and the statistics and spectrum of the seeded band-limited noise."""

from __future__ import annotations

import dataclasses
import functools
import math

import numpy as np
import pytest

from dualarm.disturbance import (NOISE_TERMS, DisturbanceSource, joint_disturbance,
                                 load_mass_schedule)
from dualarm.errors import InputError
from dualarm.params import DisturbanceParams

CASE1 = DisturbanceParams(scenario=1)
CASE2 = DisturbanceParams(scenario=2)
TIMES = (0.0, 0.37, 1.0, 2.999, 3.0, 3.5, 3.999, 4.0, 4.9, 5.0, 6.28, 8.0)
NOISE_STD = 0.3  # N m


def case2_formula(t):
    """docs/model.md §6, typed from the text: T_d [N m] and the load mass [kg]."""
    step = lambda t0: 1.0 if t >= t0 else 0.0  # noqa: E731  (the unit step 1(t >= t0))
    tau = [2 * math.sin(3 * t) + step(3.0),
           1.5 * math.cos(3 * t),
           2 * math.sin(3 * t + math.pi / 3) + step(5.0),
           1.5 * math.cos(2 * t)]
    return np.array(tau), (1.0 if t >= 4.0 else 0.5)


@pytest.mark.parametrize("noise_std", (0.0, NOISE_STD))
@pytest.mark.parametrize("t", TIMES)
def test_case1_has_no_disturbance_and_a_constant_mass(t, noise_std):
    """Scenario 1 is the nominal plant: the noise setting does not apply to it."""
    tau, mass = DisturbanceSource(dataclasses.replace(CASE1, noise_std=noise_std)).evaluate(t)
    np.testing.assert_array_equal(tau, np.zeros(4))
    assert mass == CASE1.load_mass_initial == 0.5


@pytest.mark.parametrize("t", TIMES)
def test_case2_matches_the_formulas(t):
    tau, mass = DisturbanceSource(CASE2).evaluate(t)
    tau_expected, mass_expected = case2_formula(t)
    # sin(w t + p) with p = pi/2 in the parameters versus cos(w t) here: rounding of O(10)
    # arguments, so 1e-14 N m.
    np.testing.assert_allclose(tau, tau_expected, rtol=0, atol=1e-14)
    assert mass == mass_expected
    np.testing.assert_array_equal(joint_disturbance(t, CASE2), tau)
    assert load_mass_schedule(t, CASE2) == mass


@pytest.mark.parametrize("joint, t_step", [(0, 3.0), (2, 5.0)])
def test_torque_steps_switch_on_at_their_time(joint, t_step):
    """1(t >= T) by the time-event rule (dualarm.timing): off at T - 2e-9 T (outside the
    tolerance of 1e-9 T), on at T and already at the float just below T (an accumulated host
    clock lands there). Between the two probes the sinusoid moves by at most
    amplitude * omega * 2e-9 T, which is the tolerance of the comparison."""
    source = DisturbanceSource(CASE2)
    dt = 2e-9 * t_step
    before = source.evaluate(t_step - dt)[0]
    at = source.evaluate(t_step)[0]
    just_below = source.evaluate(math.nextafter(t_step, 0.0))[0]
    drift = max(a * w for a, w in zip(CASE2.amplitude, CASE2.omega)) * dt * 1.01
    assert at[joint] - before[joint] == pytest.approx(1.0, abs=drift)
    assert just_below[joint] - before[joint] == pytest.approx(1.0, abs=drift)
    others = [j for j in range(4) if j != joint]
    np.testing.assert_allclose(at[others], before[others], rtol=0, atol=drift)


def test_load_mass_steps_at_its_time():
    source = DisturbanceSource(CASE2)
    assert source.evaluate(4.0 - 8e-9)[1] == 0.5                 # outside 1e-9 * 4 s
    assert source.evaluate(math.nextafter(4.0, 0.0))[1] == 1.0    # within: at the event
    assert source.evaluate(4.0)[1] == 1.0
    assert source.evaluate(100.0)[1] == 1.0


def test_other_parameters_follow_the_general_formula():
    p = dataclasses.replace(CASE2, amplitude=(1.0, 2.0, 3.0, 4.0), omega=(1.0, 2.0, 5.0, 7.0),
                            phase=(0.1, 0.2, 0.3, 0.4), step=(-1.0, 2.0, 0.5, 0.0),
                            step_time=(1.0, 2.0, 3.0, 4.0), load_mass_initial=0.2,
                            load_mass_final=0.7, mass_step_time=1.5)
    t = 2.5
    expected = [a * math.sin(w * t + ph) + (s if t >= ts else 0.0) for a, w, ph, s, ts in
                zip(p.amplitude, p.omega, p.phase, p.step, p.step_time)]
    tau, mass = DisturbanceSource(p).evaluate(t)
    np.testing.assert_allclose(tau, expected, rtol=0, atol=1e-14)   # rounding only
    assert mass == 0.7


def test_evaluate_is_pure_in_t():
    source = DisturbanceSource(dataclasses.replace(CASE2, noise_std=NOISE_STD))
    first = source.evaluate(3.3)[0]
    for t in (7.0, 0.1, 3.3, -2.0):
        source.evaluate(t)
    np.testing.assert_array_equal(source.evaluate(3.3)[0], first)


@pytest.mark.parametrize("t", (math.nan, math.inf, -math.inf))
def test_non_finite_time_is_rejected(t):
    with pytest.raises(InputError, match="time must be finite"):
        DisturbanceSource(CASE2).evaluate(t)
    with pytest.raises(InputError):
        joint_disturbance(t, CASE2)
    with pytest.raises(InputError):
        load_mass_schedule(t, CASE2)


# --- band-limited noise --------------------------------------------------------------------

def noise_series(seed, times, std=NOISE_STD, bandwidth=None):
    p = dataclasses.replace(CASE2, noise_std=std, noise_seed=seed)
    if bandwidth is not None:
        p = dataclasses.replace(p, noise_bandwidth=bandwidth)
    source = DisturbanceSource(p)
    return source, np.array([source.noise(t) for t in times])


def test_noise_adds_to_the_deterministic_part():
    source = DisturbanceSource(dataclasses.replace(CASE2, noise_std=NOISE_STD))
    t = 1.7
    np.testing.assert_allclose(source.evaluate(t)[0] - joint_disturbance(t, CASE2),
                               source.noise(t), rtol=0, atol=1e-14)   # one addition
    assert np.abs(source.noise(t)).max() > 0.0


def test_noise_is_reproducible_and_depends_on_the_seed():
    times = np.linspace(0.0, 8.0, 801)
    _, a = noise_series(3, times)
    _, b = noise_series(3, times)
    _, c = noise_series(4, times)
    np.testing.assert_array_equal(a, b)
    assert np.abs(a - c).max() > NOISE_STD     # independent draws differ by O(std)
    # joints are independent draws, not copies
    assert np.abs(a[:, 0] - a[:, 1]).max() > NOISE_STD


@functools.lru_cache(maxsize=None)
def long_noise(seed):
    """(source, noise over 2000 s sampled at 20 Hz), computed once per seed."""
    return noise_series(seed, np.arange(0.0, LONG_T, 1.0 / 20.0))


LONG_T = 2000.0  # s


@pytest.mark.parametrize("joint", range(4))
@pytest.mark.parametrize("seed", (0, 3, 7))
def test_noise_has_the_requested_std(seed, joint):
    """Long-run std is noise_std exactly (N terms of power a^2/2 = std^2/N each). Over a
    window T the sample variance deviates through the window averages of the products of
    terms, each bounded by 1/(|w_k - w_j| T) + 1/((w_k + w_j) T) (self terms 1/(2 w_k T)) and
    through the squared mean (|mean| <= a sum 2/(w_k T)). This bound is computed from the
    drawn frequencies, with a factor 2 for the 20 Hz sampling (discrete sums of cos obey the
    same bound up to pi/2). Typical: 1-3 % of the variance for T = 2000 s."""
    source, n = long_noise(seed)
    T = LONG_T
    w = 2 * math.pi * source.noise_frequency[joint]
    dw = np.abs(w[:, None] - w[None, :])
    sw = w[:, None] + w[None, :]
    off = ~np.eye(NOISE_TERMS, dtype=bool)
    bound = ((1 / (dw[off] * T) + 1 / (sw[off] * T)).sum() + (1 / (2 * w * T)).sum()
             + (2 / (w * T)).sum() ** 2) / (NOISE_TERMS / 2)
    assert 2 * bound < 0.4                     # the check is not vacuous
    assert n[:, joint].var() / NOISE_STD**2 == pytest.approx(1.0, abs=2 * bound)


@pytest.mark.parametrize("bandwidth", (2.0, 5.0))
def test_noise_has_no_content_above_the_bandwidth(bandwidth):
    """Hann-windowed FFT of 200 s at 50 Hz (bins of 5 mHz). Every line is at most the
    bandwidth, so above 1.05 x bandwidth (>= 20 bins from any line) only window leakage
    remains, which falls as 1/k^6 in power: measured <= 2e-12 of the total; limit 1e-10."""
    fs, T = 50.0, 200.0
    times = np.arange(0.0, T, 1.0 / fs)
    source, n = noise_series(1, times, bandwidth=bandwidth)
    assert source.noise_frequency.max() <= bandwidth and source.noise_frequency.min() > 0.0
    power = np.abs(np.fft.rfft(n * np.hanning(len(times))[:, None], axis=0)) ** 2
    freq = np.fft.rfftfreq(len(times), 1.0 / fs)
    above = power[freq > 1.05 * bandwidth].sum(axis=0) / power.sum(axis=0)
    assert above.max() < 1e-10
    below = power[freq < 0.95 * bandwidth].sum(axis=0) / power.sum(axis=0)
    assert below.min() > 0.5          # the band is actually filled, not empty
