"""The master with the real FMUs (built once per session by tests/conftest.py's fixture):
Case 2 with both controllers at a short stop time, a swapped-in PD controller double, compare."""

from __future__ import annotations

import json
import re

import numpy as np
import pytest


import cosim  # noqa: E402

STOP = 0.3


@pytest.mark.parametrize("controller", ["fnn-bsmc", "bsmc"])
def test_case2_runs_with_real_controller(fmu_dir, controller):
    r = cosim.run(case=2, controller=controller, stop_time=STOP, fmu_dir=fmu_dir)
    assert r.ok and len(r) == 301 and r.time[-1] == STOP
    for name in ("plant.q[1]", "trajectory.q_ref[4]", "controller.tau[2]",
                 "disturbance.tau_dist[3]", "plant.slip_margin[2]"):
        assert np.all(np.isfinite(r[name])), name
    m = r.metrics
    assert set(m) >= {"status", "rmse", "max_abs_error", "settling_time", "iae",
                      "control_effort", "chattering", "min_slip_margin", "wall_time_s",
                      "real_time_factor"}
    assert r["disturbance.load_mass"][0] == 0.5


def test_jacobi_differs_from_gauss_seidel_by_the_torque_delay(fmu_dir):
    gs = cosim.run(case=1, stop_time=0.05, fmu_dir=fmu_dir)
    ja = cosim.run(case=1, stop_time=0.05, fmu_dir=fmu_dir, algorithm="jacobi")
    assert np.array_equal(gs["trajectory.q_ref[1]"], ja["trajectory.q_ref[1]"])
    assert not np.array_equal(gs["plant.q[1]"], ja["plant.q[1]"])


def test_swapped_in_pd_controller(fmu_dir, doubles):
    pd = doubles["pd"]
    r = cosim.run(case=1, controller=pd, stop_time=STOP, fmu_dir=fmu_dir,
                  overrides={"controller.kp": 400.0, "controller.kd": 40.0})
    assert r.ok and np.all(np.isfinite(r.data))
    assert r.metrics["controller"] == str(pd)


def test_compare_writes_table_and_subfolders(fmu_dir, tmp_path):
    results = cosim.compare(case=2, stop_time=0.1, fmu_dir=fmu_dir, out=tmp_path)
    assert set(results) == {"fnn-bsmc", "bsmc"} and all(r.ok for r in results.values())
    table = (tmp_path / "compare.md").read_text()
    assert re.search(r"^\| metric +\| +fnn-bsmc \| +bsmc \| ", table, re.M)
    assert "RMSE [rad] joint 4" in table
    for name in ("fnn-bsmc", "bsmc"):
        m = json.loads((tmp_path / name / "metrics.json").read_text())
        assert m["status"] == "ok" and m["controller"] == name
        assert (tmp_path / name / "result.csv").is_file()
    assert (tmp_path / "compare_tracking.png").is_file()
    assert (tmp_path / "compare_path.png").is_file()
