"""Reliability of the master with the real FMUs: faults during a run, divergence, determinism.

Faults run in subprocesses: a subprocess proves
the exit status, the one stderr line and the files. What is checked (docs/interface.md §8):
the master stops at the failing step, frees every instance (the same FMUs then run again in the
same process), writes the rows computed so far and a status naming the instance and the time,
and the command line exits 1. A diverging plant is a failure of the plant at that time, never
rows of NaN with status ok.

Determinism: the same options (noise seed included) give a byte-identical result.csv from two
separate processes; another seed gives another file.
"""

from __future__ import annotations

import json
import math
import os
import subprocess
import sys
import textwrap

import numpy as np
import pytest

from conftest import message_lines
from cosim import Result


PYTHON = sys.executable
H = 1e-3


def run(args, cwd, timeout=120):
    return subprocess.run([PYTHON, *map(str, args)], cwd=cwd, capture_output=True, text=True,
                          timeout=timeout, env={**os.environ, "PYTHONDONTWRITEBYTECODE": "1"})


def cli(args, cwd, fmu_dir):
    return run(["-m", "cosim", "run", "--fmu-dir", fmu_dir, "--quiet", *args], cwd)


# --- a fault inside one instance of the real system ------------------------------------------
_FAULT_SCRIPT = textwrap.dedent("""
    import json, sys
    from pathlib import Path
    import numpy as np
    import cosim
    from cosim.engine import fmi2_instance as fmu_instance
    from cosim.engine import master
    from cosim.robot.system import default_system
    from cosim.engine.system import Connection, Instance, System

    fmu_dir, failer, mode, algorithm, out = sys.argv[1:6]
    base = default_system(2, "fnn-bsmc", Path(fmu_dir))
    params = {"fail_time": 0.0123, "mode": 0 if mode == "raise" else int(mode)}
    system = System(base.instances + (Instance("failer", Path(failer), params),),
                    base.connections + (Connection("plant", "q[1]", "failer", "u"),),
                    base.step_order + ("failer",))
    try:
        cosim.run_system(system, stop_time=0.1, step_size=1e-3, algorithm=algorithm, out=out,
                         plots=False)
        raise SystemExit("the failer did not fail")
    except cosim.CosimError as err:
        doc = {"message": str(err), "instance": err.instance, "call": err.call,
               "time": err.time, "rows": len(err.result), "live": sorted(fmu_instance._LIVE),
               "finite": bool(np.all(np.isfinite(err.result.data)))}
    # every instance was freed: the same system (failer disarmed) runs again here
    again = System(system.instances[:-1] + (Instance("failer", Path(failer),
                                                     {"fail_time": 9.0}),),
                   system.connections, system.step_order)
    doc["again_ok"] = cosim.run_system(again, stop_time=0.02, step_size=1e-3).ok
    print(json.dumps(doc))
""")


@pytest.mark.parametrize("mode, algorithm, reason", [
    ("raise", "gauss-seidel", "deliberate failure at 0.013"),
    ("raise", "jacobi", "deliberate failure at 0.013"),
    (1, "gauss-seidel", "non-finite output y = nan"),
    (2, "gauss-seidel", "status 2"),
], ids=["raise-gs", "raise-jacobi", "nan-gs", "discard-gs"])
def test_fault_stops_cleanly_and_frees_every_instance(fmu_dir, doubles, tmp_path, mode,
                                                      algorithm, reason):
    out = tmp_path / "res"
    fmu = doubles["failer"]
    p = run(["-c", _FAULT_SCRIPT, fmu_dir, fmu, mode, algorithm, out], tmp_path)
    assert p.returncode == 0, p.stderr
    doc = json.loads(p.stdout.strip().splitlines()[-1])
    # doStep(t, h) fails at the first t >= 0.0123: t = 0.013, after 13 good steps
    assert doc["message"].startswith("failer.doStep failed at t=0.013 s: "), doc
    assert reason in doc["message"], doc
    assert (doc["instance"], doc["call"], doc["time"]) == ("failer", "doStep", 13 * H)
    assert doc["rows"] == 14 and doc["finite"], doc
    assert doc["live"] == [] and doc["again_ok"], doc
    m = json.loads((out / "metrics.json").read_text())
    assert m["status"] == doc["message"] and m["stopped_at_s"] == 13 * H
    r = Result.read_csv(out / "result.csv")
    assert len(r) == 14 and r.time[-1] == 13 * H and np.all(np.isfinite(r.data))
    assert "plant.q[1]" in r and "failer.y" in r


# --- divergence of the real plant ------------------------------------------------------------
# The plant's own guards, so with the controller's torque limit out of reach (tau_limit=1e308;
# cosim refuses non-finite values for --set):
# with it on (the default), the controller refuses these torques first (the test after this).
NO_LIMIT = ["--set", "controller.tau_limit=1e308"]


@pytest.mark.parametrize("args, t_fail, reason", [
    (["--set", "plant.max_joint_speed=0.5"], 0.006,
     "speed qd[4]=-0.5125680287622582 rad/s exceeds max_joint_speed=0.5 rad/s at t=0.007 s"),
    (["--set", "controller.c1_nominal=1e6", "--set", "controller.fuzzy=false"], 0.002,
     "exceeds max_joint_speed=50.0 rad/s at t=0.003 s"),
    (["--controller", "bsmc", "--set", "controller.lambda[1]=1e6"], 0.002,
     "exceeds max_joint_speed=50.0 rad/s at t=0.003 s"),
    # (13 significant digits of the speed: the last ones are round-off of the solver's order
    # of operations, not part of the message's contract)
    (["--step-size", "0.05", "--set", "plant.n_substeps=1"], 0.15,
     "speed qd[2]=-132.4566093984"),
    # no speed limit: the state overflows inside the RK4 substeps (was a bare 'math domain
    # error'), or the state stays finite while qdd is inf - inf (was caught by the master only)
    (["--set", "plant.max_joint_speed=1e308", "--set", "controller.c1_nominal=1e6",
      "--set", "controller.fuzzy=false"], 0.003,
     "the state overflowed inside the step"),
    (["--set", "plant.max_joint_speed=1e308", "--set", "controller.gamma=1e9"], 0.001,
     "acceleration or grasp force is not finite at t=0.002 s"),
], ids=["speed-limit", "huge-c1", "huge-lambda", "huge-step", "overflow", "nan-qdd"])
def test_divergence_is_a_failure_of_the_plant_at_that_time(fmu_dir, tmp_path, args, t_fail,
                                                          reason):
    p = cli([*args, *NO_LIMIT, "--stop-time", "1", "--out", "res"], tmp_path, fmu_dir)
    lines = message_lines(p.stderr)
    assert p.returncode == 1, p.stderr
    assert len(lines) == 1 and "Traceback" not in p.stderr, p.stderr
    head = f"plant.doStep failed at t={t_fail:.9g} s: DivergenceError("
    assert lines[0].startswith("python -m cosim: failed: " + head), lines[0]
    assert reason in lines[0], lines[0]
    m = json.loads((tmp_path / "res" / "metrics.json").read_text())
    assert m["status"].startswith(head) and m["status"] != "ok"
    r = Result.read_csv(tmp_path / "res" / "result.csv")
    n = round(t_fail / r.time[1]) + 1 if len(r) > 1 else 1
    assert len(r) == n and math.isclose(r.time[-1], t_fail)
    assert np.all(np.isfinite(r.data))       # never NaN rows


@pytest.mark.parametrize("args, t_fail, joint", [
    (["--set", "controller.c1_nominal=1e6", "--set", "controller.fuzzy=false"], 0.002, 1),
    (["--controller", "bsmc", "--set", "controller.lambda[1]=1e6"], 0.002, 1),
    (["--set", "plant.max_joint_speed=1e308", "--set", "controller.gamma=1e9"], 0.001, 1),
], ids=["huge-c1", "huge-lambda", "huge-gamma"])
def test_an_absurd_torque_is_a_failure_of_the_controller(fmu_dir, tmp_path, args, t_fail, joint):
    # The default tau_limit (1e6 N m): the controller fails the step that computes such a torque,
    # naming the joint, the value and the time, and no row holds it (issue 22.6).
    p = cli([*args, "--stop-time", "1", "--out", "res"], tmp_path, fmu_dir)
    lines = message_lines(p.stderr)
    assert p.returncode == 1 and len(lines) == 1, p.stderr
    head = (f"python -m cosim: failed: controller.doStep failed at t={t_fail:.9g} s: "
            f"DivergenceError('torque tau[{joint}]=")
    assert lines[0].startswith(head), lines[0]
    assert f"N m at t={t_fail!r} s is beyond tau_limit=1000000.0 N m" in lines[0], lines[0]
    r = Result.read_csv(tmp_path / "res" / "result.csv")
    assert np.abs(r.vector("controller.tau[{}]")).max() <= 1e6


# --- determinism -----------------------------------------------------------------------------
NOISE = ["--set", "disturbance.noise_std=0.3", "--stop-time", "2.5"]


def test_same_inputs_give_byte_identical_files_and_another_seed_does_not(fmu_dir, tmp_path):
    files = {}
    for label, seed in (("a", 7), ("b", 7), ("c", 8)):
        p = cli([*NOISE, "--set", f"disturbance.noise_seed={seed}", "--out", label],
                tmp_path, fmu_dir)
        assert p.returncode == 0, p.stderr
        files[label] = (tmp_path / label / "result.csv").read_bytes()
    assert files["a"] == files["b"]
    assert files["a"] != files["c"]
    a = Result.read_csv(tmp_path / "a" / "result.csv")
    c = Result.read_csv(tmp_path / "c" / "result.csv")
    assert len(a) == len(c) == 2501 and np.array_equal(a.time, c.time)
    # the seed reaches the disturbance (not just some other difference)
    assert not np.array_equal(a["disturbance.tau_dist[1]"], c["disturbance.tau_dist[1]"])
    ma = json.loads((tmp_path / "a" / "metrics.json").read_text())
    mb = json.loads((tmp_path / "b" / "metrics.json").read_text())
    assert ma["status"] == mb["status"] == "ok"
    assert ma["max_abs_error"] == mb["max_abs_error"] and ma["rmse"] == mb["rmse"]
