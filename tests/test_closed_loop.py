"""Closed-loop behaviour of the monolithic run (docs/model.md, "what the paper claims").

Each of the four runs (two controllers x two cases, 8 s at h = 1 ms) is computed once per session.
The bounds are the paper's qualitative claims turned into numbers with margin: they are not the
measured values (those are in README.md, "Measured") but limits that a broken
controller, plant or reference would cross.
"""

from __future__ import annotations

import functools

import numpy as np
import pytest

from dualarm.closed_loop import simulate
from dualarm.metrics import window_max_abs_error

STEP = 1e-3
STOP = 8.0
T_GRASP = 2.0


@functools.lru_cache(maxsize=None)
def run(controller: str, case: int):
    return simulate(controller, case=case, stop_time=STOP, step_size=STEP)


def carry_error(result) -> np.ndarray:
    """max |e| per joint on the carry after its start transient, [2.5, 8) s."""
    return np.array(window_max_abs_error(result.time, result.q, result.q_ref, 2.5, STOP))


@pytest.mark.slow
@pytest.mark.parametrize("controller", ["fnn-bsmc", "bsmc"])
@pytest.mark.parametrize("case", [1, 2])
def test_run_completes_and_stays_finite(controller, case):
    result = run(controller, case)
    assert result.status == "ok"
    assert result.time[-1] == pytest.approx(STOP)
    assert np.isfinite(result.q).all() and np.isfinite(result.tau).all()


@pytest.mark.slow
@pytest.mark.parametrize("case", [1, 2])
def test_fnn_bsmc_tracks_in_both_cases(case):
    result = run("fnn-bsmc", case)
    # The paper: joints 1, 2, 4 converge in about 0.25 s, joint 3 at once. The band of the
    # settling time is 0.005 rad; 0.6 s allows for the reconstructed parameters.
    settling = result.metrics["settling_time"]
    assert all(t is not None and t < 0.6 for t in settling), settling
    # On the carry the error stays small in both cases ("keeps its Case-1 quality"). 0.02 rad is
    # about 1 cm at the hand (0.5 m links): small against the 0.3 m circle.
    assert carry_error(result).max() < 0.02, carry_error(result)


@pytest.mark.slow
def test_bsmc_tracks_in_case_1():
    result = run("bsmc", 1)
    assert all(t is not None and t < 0.6 for t in result.metrics["settling_time"])
    assert carry_error(result).max() < 0.02


@pytest.mark.slow
def test_bsmc_deviates_in_case_2_several_times_more_than_fnn_bsmc():
    bsmc, fnn = carry_error(run("bsmc", 2)), carry_error(run("fnn-bsmc", 2))
    # "BSMC deviates visibly; FNN-BSMC keeps its Case-1 quality": the worst joint of BSMC errs
    # at least 3 times more than the worst joint of FNN-BSMC.
    assert bsmc.max() > 3.0 * fnn.max(), (bsmc, fnn)


@pytest.mark.slow
def test_slip_margin_is_reported_on_the_carry():
    result = run("fnn-bsmc", 1)
    assert result.metrics["min_slip_margin"] is not None
    assert np.isfinite(result.slip_margin).all()
