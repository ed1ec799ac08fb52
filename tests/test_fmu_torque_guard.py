"""The controllers guard their torque (issue 22.6; docs/model.md, "The torque bound").

A torque that is not finite is an InputError naming the joint and the time, never a step
that returns; a finite torque beyond ``tau_limit`` (default 1e6 N m, five orders above what the
dual-arm loop uses) is a DivergenceError naming the joint, the value and the time;
``tau_max`` (default inf: no bound, the results unchanged bit for bit, which
tests/test_pre_optimisation.py and tests/test_cosim_vs_monolithic.py pin) saturates each
joint's torque to [-tau_max, tau_max]. Oracles: the same controller without a bound, clipped
by numpy, or with no limit; the FMU's failure status and log.
"""

from __future__ import annotations

import dataclasses
import json
import math
import re
import subprocess
import sys
import textwrap
from pathlib import Path

import numpy as np
import pytest

from dualarm.bsmc import BsmcController
from dualarm.errors import DivergenceError, InputError, ParameterError
from dualarm.fnn_bsmc import FnnBsmcController
from dualarm.params import BsmcParams, FnnBsmcParams

REPO = Path(__file__).resolve().parents[1]
CONTROLLERS = [(BsmcController, BsmcParams), (FnnBsmcController, FnnBsmcParams)]
# A state 0.2 rad and 3 rad/s off the reference: torques of several N m on every joint.
STATE = dict(q=np.array([0.7, 1.4, 3.3, -2.3]), qd=np.array([3.0, -3.0, 2.0, -2.0]),
             q_ref=np.array([0.5, 1.6, 3.1, -2.1]), qd_ref=np.zeros(4), qdd_ref=np.zeros(4))


def _steps(cls, params, n=3):
    ctrl = cls(params)
    ctrl.reset()
    return [ctrl.step(0.5 + k * 1e-3, 1e-3, **STATE).tau for k in range(n)]


@pytest.mark.parametrize("cls, params", CONTROLLERS)
def test_tau_max_saturates_each_joint(cls, params):
    free = _steps(cls, params())
    size = np.sort(np.abs(free[0]))
    bound = 0.5 * float(size[1] + size[2])          # two joints inside, two beyond
    limited = _steps(cls, params(tau_max=bound))
    for a, b in zip(free, limited):
        assert list(b) == list(np.clip(a, -bound, bound))


@pytest.mark.parametrize("cls, params", CONTROLLERS)
def test_default_is_no_bound(cls, params):
    assert params().tau_max == math.inf
    assert [list(t) for t in _steps(cls, params())] == \
        [list(t) for t in _steps(cls, params(tau_max=math.inf))]


@pytest.mark.filterwarnings("ignore:overflow:RuntimeWarning")   # the RBF layer's, expected
@pytest.mark.parametrize("cls, params", CONTROLLERS)
def test_a_torque_that_is_not_finite_names_the_joint_and_the_time(cls, params):
    ctrl = cls(params())
    ctrl.reset()
    state = dict(STATE, qd=np.array([0.0, 1e200, 0.0, 0.0]))    # qd2 * qd2 overflows (M-dot z2)
    with pytest.raises(InputError, match=r"torque tau\[[1-4]\]=(-?inf|nan) N m at t=0\.25 s is "
                                         r"not finite"):
        ctrl.step(0.25, 1e-3, **state)


@pytest.mark.parametrize("cls, params", CONTROLLERS)
def test_a_torque_beyond_the_limit_fails_naming_joint_value_and_time(cls, params):
    free = _steps(cls, params(tau_limit=math.inf), n=1)[0]          # the oracle: no limit
    worst = int(np.argmax(np.abs(free)))
    size = np.sort(np.abs(free))
    limit = 0.5 * float(size[-1] + size[-2])                       # only that joint beyond
    assert sum(abs(free) > limit) == 1
    ctrl = cls(params(tau_limit=limit))
    ctrl.reset()
    with pytest.raises(DivergenceError, match=rf"torque tau\[{worst + 1}\]={re.escape(repr(float(free[worst])))} N m "
                                              rf"at t=0\.5 s is beyond tau_limit="):
        ctrl.step(0.5, 1e-3, **STATE)
    # the limit applies before the bound: saturating does not hide a diverged loop
    ctrl = cls(params(tau_limit=limit, tau_max=1e-3))
    ctrl.reset()
    with pytest.raises(DivergenceError, match="beyond tau_limit"):
        ctrl.step(0.5, 1e-3, **STATE)
    # the default limit leaves these torques (several N m) alone, bit for bit
    assert list(_steps(cls, params(), n=1)[0]) == list(free)


@pytest.mark.parametrize("value", [0.0, -1.0, math.nan])
@pytest.mark.parametrize("name", ["tau_max", "tau_limit"])
def test_tau_max_and_tau_limit_must_be_positive(name, value):
    with pytest.raises(ParameterError, match=name):
        dataclasses.replace(BsmcParams(), **{name: value})


_FMU = textwrap.dedent("""
    import json, sys
    from fmpy import simulate_fmu
    from fmpy.fmi1 import FMICallException
    path, tau_max, qd = sys.argv[1], float(sys.argv[2]), float(sys.argv[3])
    log = []
    fmi3 = "fmus3" in path or sys.argv[4] == "3"
    start = {"tau_max": tau_max, "q": [0.7, 1.4, 3.3, -2.3], "q_ref": [0.5, 1.6, 3.1, -2.1],
             "qd": [3.0, qd, 2.0, -2.0]}
    if not fmi3:
        start = {k: v for k, v in start.items() if not isinstance(v, list)} | {
            f"{k}[{i + 1}]": x for k, v in start.items() if isinstance(v, list)
            for i, x in enumerate(v)}
    try:
        r = simulate_fmu(path, stop_time=0.003, output_interval=1e-3, start_values=start,
                         logger=lambda *a: log.append(a[-1].decode() if isinstance(a[-1], bytes) else str(a[-1])),
                         debug_logging=True)
        names = [n for n in r.dtype.names if n.startswith("tau")]
        print(json.dumps({"tau": [abs(float(x)) for n in names for x in r[n].ravel()]}))
    except Exception as exc:
        print(json.dumps({"error": str(exc), "log": log}))
""")


@pytest.mark.parametrize("fmi", [2, 3])
def test_the_fmus_saturate_and_fail_on_a_torque_not_finite_or_beyond_the_limit(fmu_paths, tmp_path, fmi):
    from conftest import load_build_module

    path = fmu_paths["BsmcController"] if fmi == 2 else \
        load_build_module().build_all(tmp_path, fmi=3)["BsmcController"]

    def run(tau_max, qd):
        p = subprocess.run([sys.executable, "-c", _FMU, str(path), repr(tau_max), repr(qd),
                            str(fmi)], capture_output=True, text=True, timeout=120, cwd=REPO)
        assert p.returncode == 0, p.stderr[-2000:]
        return json.loads(p.stdout.strip().splitlines()[-1])

    out = run(1.0, -3.0)
    assert "error" not in out, out
    assert max(out["tau"]) == 1.0                          # saturated, and reached
    failed = run(math.inf, 1e200)
    assert "error" in failed and any(re.search(r"tau\[[1-4]\]=\S+ N m at t=0\.0 s is not finite", m)
                                     for m in failed["log"]), failed
    # a finite torque of ~1e200 N m (qd = 1e100 rad/s): beyond tau_limit, never an OK step
    huge = run(math.inf, 1e100)
    assert "error" in huge and any(re.search(r"tau\[[1-4]\]=\S+ N m at t=0\.0 s is beyond "
                                             r"tau_limit=1000000\.0 N m", m)
                                   for m in huge["log"]), huge
