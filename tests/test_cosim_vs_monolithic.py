"""The co-simulation against the monolithic run (the independent oracle of the FMI layer).

1. Gauss-Seidel at the same step calls the same functions with the same floats in the same order
   as ``dualarm.closed_loop.simulate`` (docs/design.md, sampling semantics), so it must agree
   *bit for bit*. A looser bound would be meaningless here: the sliding-mode loop amplifies a
   last-bit difference to about 1e-3 rad within a few seconds, so any discrepancy at all shows
   up as a large one, never as a small one.
2. Convergence: with the zero-order-hold torque the co-simulation is first order in the step.
   The sign(s) switching makes the loop non-smooth, which hides the order behind the chattering,
   so the convergence check uses the boundary-layer option (tanh), whose loop is smooth.
"""

from __future__ import annotations

import functools

import numpy as np
import pytest

import cosim
from dualarm.closed_loop import simulate
from dualarm.params import BsmcParams, DisturbanceParams

pytestmark = pytest.mark.slow


@functools.lru_cache(maxsize=None)
def monolithic(controller, case, stop_time, step_size, switching="sign"):
    params = None
    if switching != "sign":
        params = BsmcParams(switching=switching)
    return simulate(controller, case=case, stop_time=stop_time, step_size=step_size,
                    controller_params=params)


def cosim_q(result) -> np.ndarray:
    return np.column_stack([result[f"plant.q[{i}]"] for i in range(1, 5)])


@pytest.mark.parametrize("controller", ["fnn-bsmc", "bsmc"])
def test_gauss_seidel_equals_the_monolithic_run_bit_for_bit(fmu_dir, controller):
    stop = 8.0
    co = cosim.run(case=2, controller=controller, stop_time=stop, step_size=1e-3,
                   fmu_dir=fmu_dir)
    mono = monolithic(controller, 2, stop, 1e-3)
    assert co.status == "ok" and mono.status == "ok"
    np.testing.assert_array_equal(co.time, mono.time)
    np.testing.assert_array_equal(cosim_q(co), mono.q)
    for i in range(1, 5):
        np.testing.assert_array_equal(co[f"plant.qd[{i}]"], mono.qd[:, i - 1])
        np.testing.assert_array_equal(co[f"trajectory.q_ref[{i}]"], mono.q_ref[:, i - 1])
        # Row 0 of the controller is its output before the first step; compare from row 1.
        np.testing.assert_array_equal(co[f"controller.tau[{i}]"][1:], mono.tau[1:, i - 1])
        np.testing.assert_array_equal(co[f"disturbance.tau_dist[{i}]"], mono.tau_dist[:, i - 1])
    np.testing.assert_array_equal(co["controller.c1"][1:], mono.c1[1:])
    for key in ("rmse", "max_abs_error", "settling_time", "iae"):
        assert co.metrics[key] == mono.metrics[key], key


def _max_error_against(result_q, time, ref):
    """max over the common samples and joints of |q_h - q_ref_fine| [rad]."""
    stride = round((time[1] - time[0]) / (ref.time[1] - ref.time[0]))
    fine = ref.q[::stride]
    assert fine.shape == result_q.shape
    return float(np.max(np.abs(result_q - fine)))


def test_convergence_is_first_order_in_the_step(fmu_dir):
    stop = 3.0                      # across the grasp at 2 s and the torque step at 3 s
    ref = monolithic("bsmc", 2, stop, 0.25e-3, switching="tanh")
    errors = {}
    for h in (4e-3, 2e-3, 1e-3):
        co = cosim.run(case=2, controller="bsmc", stop_time=stop, step_size=h,
                       fmu_dir=fmu_dir, overrides={"controller.switching": 1})
        assert co.status == "ok"
        errors[h] = _max_error_against(cosim_q(co), co.time, ref)
    print("max |q_h - q_fine| [rad]:", errors)
    r1, r2 = errors[4e-3] / errors[2e-3], errors[2e-3] / errors[1e-3]
    # First order: each halving of the step halves the error against a reference 4x finer
    # (whose own error inflates the ratios' denominator: at h = 1 ms the reference still
    # contributes a quarter). Ratios in [1.5, 3] accept first order and reject zeroth (1.0)
    # or second (4.0).
    assert 1.5 < r1 < 3.0 and 1.5 < r2 < 3.0, errors
