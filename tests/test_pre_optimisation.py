"""The speed work of issue 6 changed results only at round-off: today's code against the
results of the code before it (``tests/data/pre_optimisation.npz``, recorded at commit
b829a41 by ``tests/data/make_pre_optimisation.py``, which also defines the inputs).

What changed underneath: the implicit grasp equation went from Newton's method (stopped at a
relative residual of 1e-12) to a closed-form solve; the RK4 stages, the controllers and the
fuzzy centroid were rewritten on scalars or with other summation orders. Each tolerance below
says why it is what it is.
"""

from __future__ import annotations

import dataclasses
import importlib.util
from pathlib import Path

import numpy as np
import pytest

from dualarm.bsmc import BsmcController
from dualarm.closed_loop import simulate
from dualarm.fnn_bsmc import FnnBsmcController
from dualarm.params import BsmcParams, FnnBsmcParams

DATA = Path(__file__).resolve().parent / "data"
# The recorder defines the inputs; loaded by file location (tests/data is no package).
_spec = importlib.util.spec_from_file_location("make_pre_optimisation",
                                               DATA / "make_pre_optimisation.py")
recorded = importlib.util.module_from_spec(_spec)
_spec.loader.exec_module(recorded)

REF = np.load(DATA / "pre_optimisation.npz")


def _scale(a: np.ndarray) -> float:
    return float(np.abs(a).max())


def test_plant_open_loop_steps():
    # 50 grasped steps with a 1 kg load. The Newton solve used before stopped at 1e-12 of the
    # reduced residual, so the old values themselves carry ~1e-12 relative errors; 1e-10 of each
    # quantity's scale is 100x that. Observed: 2e-14 (q, qd) and 2e-14 (qdd, F) relative.
    new = recorded.run_plant()
    for key in ("q", "qd", "qdd", "F"):
        ref = REF[f"plant_{key}"]
        np.testing.assert_allclose(new[key], ref, rtol=0, atol=1e-10 * _scale(ref),
                                   err_msg=f"plant {key}")


@pytest.mark.parametrize("name, make", [("fnn", lambda: FnnBsmcController(FnnBsmcParams())),
                                        ("bsmc", lambda: BsmcController(BsmcParams()))])
def test_controller_steps(name, make):
    # 200 steps across the grasp with fixed inputs (no plant in the loop). Only the order of
    # the floating-point operations changed: rounding (1e-16 relative per operation) summed
    # over the law and, for the FNN, over 200 adaptation steps of a stable linear update.
    # 1e-11 of the scale leaves a margin of 1e4 over that.
    new = recorded.run_controller(make())
    for key in ("tau", "s", "c1", "c2"):
        ref = REF[f"{name}_{key}"]
        np.testing.assert_allclose(new[key], ref, rtol=0, atol=1e-11 * max(_scale(ref), 1.0),
                                   err_msg=f"{name} {key}")


def test_case2_loop_with_a_boundary_layer():
    # The closed loop without the sign switch (tanh(s / 0.01)) is not chaotic: a round-off
    # difference stays a round-off difference over the 8000 steps. 1e-10 rad is 100x the old
    # Newton tolerance carried over the run, and 1e7 below the co-simulation's own coupling
    # error (~1e-3 rad). Observed: 4e-15 rad.
    params = dataclasses.replace(FnnBsmcParams(), switching="tanh", boundary_layer=0.01)
    q = simulate("fnn-bsmc", case=2, controller_params=params).q
    np.testing.assert_allclose(q, REF["loop_tanh_q"], rtol=0, atol=1e-10)


@pytest.mark.parametrize("controller", ["fnn-bsmc", "bsmc"])
def test_case2_loop_metrics_with_the_sign_switch(controller):
    # With sign(s) the loop amplifies the last bit: moving q0[1] by one ulp moves q by 8.6e-4
    # rad within 8 s. The metrics pinned here (max |e| per joint on the carry, peak |tau|) are
    # taken in the deterministic transient at the grasp, where that one-ulp run moved them by
    # <= 7e-15 (stored beside the reference). 1e-6 rad and 1e-6 N m are far above that and far
    # below the differences the metrics exist to show.
    key = controller.replace("-", "_")
    ref, nudged = REF[f"loop_sign_{key}"], REF[f"loop_sign_{key}_ulp"]
    assert np.abs(nudged - ref).max() <= 1e-12      # the recorded sensitivity to one ulp
    new = recorded.sign_metrics(controller)
    np.testing.assert_allclose(new[:4], ref[:4], rtol=0, atol=1e-6, err_msg="max |e| [rad]")
    np.testing.assert_allclose(new[4], ref[4], rtol=0, atol=1e-6, err_msg="peak |tau| [N m]")
