"""The master's three clocks (cosim.engine.options.time_grid) and the time-event rule across them.

``step-count`` t_k = k h, ``libcosim`` (k h_ns) / 1e9, ``accumulate`` t_(k+1) = t_k + h (Ecos,
CoFmuPy). The FMUs decide their events (grasp, disturbance steps, load-mass step) with one rule
(dualarm.timing), so every clock switches them at the same step. With the tanh switching law,
which does not amplify round-off, the three runs of 8 s of Case 2 then agree to within 1e-8 rad:
what is left is the last-bit difference of the communication points themselves (the plant
integrates over h_k, which differs from h by ulps on the libcosim clock). Without the rule, the
accumulating clock fired every event one step late and the runs differed by about 7e-4 rad from
t = 2 s on.

With the default sign(s) law the clocks' last-bit differences are amplified instead, and no
tolerance is asserted. Measured (8 s of Case 2, 1 ms, max |dq| against step-count):
FNN-BSMC 8.6e-4 (libcosim) and 1.0e-3 rad (accumulate) with Gauss-Seidel, 1.2e-3 and 8.8e-4 rad
with Jacobi, while the carry-phase max |e| is the same to four digits (0.005978 and 0.006105
rad); BSMC 3e-13 to 9e-13 rad (its sign pattern does not flip on these differences).
"""

from __future__ import annotations

import numpy as np
import pytest

import cosim
from cosim.engine.options import time_grid

H = 1e-3
STOP = 8.0
#: Agreement of the clocks with the tanh law [rad]: far above their last-bit differences
#: (seen: below 1e-12 rad), far below a one-step event shift (about 7e-4 rad).
CLOCK_TOLERANCE = 1e-8


def test_accumulate_grid_adds_the_step():
    t, h = time_grid(0.0, H, 5000, "accumulate")
    acc = 0.0
    for k in range(5000):
        assert t[k] == acc and h[k] == H
        acc += H
    assert t[2000] == 1.9999999999998905 and t[4000] == 3.9999999999996705


def test_libcosim_grid_is_integer_nanoseconds():
    t, h = time_grid(0.0, H, 3000, "libcosim")
    assert all(t[k] == k * 1_000_000 / 1e9 for k in range(3001))
    assert all(h[k] == t[k + 1] - t[k] for k in range(3000))


def test_unknown_clock_is_refused():
    with pytest.raises(cosim.ConfigurationError, match="clock='wall'"):
        time_grid(0.0, H, 10, "wall")


@pytest.fixture(scope="module")
def runs(fmu_dir):
    """{(controller, algorithm, clock): Result} for 8 s of Case 2 with tanh switching."""
    cache = {}

    def get(controller, algorithm, clock):
        key = (controller, algorithm, clock)
        if key not in cache:
            cache[key] = cosim.run(case=2, controller=controller, stop_time=STOP, step_size=H,
                                   algorithm=algorithm, clock=clock, fmu_dir=fmu_dir,
                                   overrides={"controller.switching": 1})
        return cache[key]
    return get


@pytest.mark.slow
@pytest.mark.parametrize("algorithm", ["gauss-seidel", "jacobi"])
@pytest.mark.parametrize("controller", ["fnn-bsmc", "bsmc"])
@pytest.mark.parametrize("clock", ["libcosim", "accumulate"])
def test_clocks_agree_with_tanh(runs, controller, algorithm, clock):
    ref, other = runs(controller, algorithm, "step-count"), runs(controller, algorithm, clock)
    assert ref.ok and other.ok and len(ref) == len(other) == 8001
    q, q_other = ref.vector("plant.q[{}]"), other.vector("plant.q[{}]")
    worst = np.abs(q - q_other).max()
    assert worst < CLOCK_TOLERANCE, f"max |dq| = {worst:.3g} rad with clock {clock}"
    # The events fired at the same step: the load mass and the torque steps switch together.
    assert np.array_equal(ref["disturbance.load_mass"], other["disturbance.load_mass"])
