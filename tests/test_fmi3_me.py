"""The plant as an FMI 3.0 Model Exchange FMU, DualArmRobotME.fmu (docs/fmi3.md, "The Model
Exchange plant"): clean under fmpy's validation, ME only, 8 continuous states, the grasp a time
event, and fmpy's own ME simulation (CVODE) equal to the CS plant within 1e-7 rad.

The FMUs are built once per session into a temporary folder (``build_all(..., me=True)``, the
CS FMUs too: the comparison runs the CS plant FMU). They run in subprocesses: a pythonfmu3 FMU
runs its Python code in the host's interpreter.
"""

from __future__ import annotations

import json
import shutil
import subprocess
import sys
import textwrap
import time
from pathlib import Path

import pytest
from fmpy import read_model_description
from fmpy.validation import validate_fmu

from conftest import load_build_module, missing_tool
from dualarm.interface import PLANT, PLANT_ME

REPO = Path(__file__).resolve().parents[1]
#: Constant torques that keep the arms moving moderately (|qd| <= 5.4 rad/s over 3 s).
TAU = [0.5, -0.3, 0.4, 0.2]


@pytest.fixture(scope="session")
def me_paths(tmp_path_factory) -> dict:
    """{model identifier: path} of the FMI 3.0 FMUs with the ME plant, built once."""
    return load_build_module().build_all(tmp_path_factory.mktemp("fmus3me"), fmi=3, me=True)


def _run(script: str, *args, cwd: Path) -> dict:
    p = subprocess.run([sys.executable, "-c", textwrap.dedent(script), *map(str, args)],
                       cwd=cwd, capture_output=True, text=True, timeout=300)
    assert p.returncode == 0, p.stderr
    return json.loads(p.stdout.strip().splitlines()[-1])


def test_validate_fmu_clean(me_paths):
    assert validate_fmu(str(me_paths["DualArmRobotME"])) == []


def test_model_exchange_only_with_the_plant_variables(me_paths):
    md = read_model_description(str(me_paths["DualArmRobotME"]))
    cs = read_model_description(str(me_paths["DualArmRobot"]))
    assert md.fmiVersion == "3.0" and md.coSimulation is None
    assert md.modelExchange.modelIdentifier == PLANT_ME.model_identifier
    assert not md.modelExchange.needsCompletedIntegratorStep
    assert md.numberOfContinuousStates == 8 and md.numberOfEventIndicators == 0
    assert [(d.variable.name, d.variable.derivative.name) for d in md.derivatives] == \
        [("der(q)", "q"), ("der(qd)", "qd")]

    def ports(m, causality):
        return [(v.name, v.unit, [x.start for x in v.dimensions])
                for v in m.modelVariables if v.causality == causality]

    for causality in ("input", "output"):
        assert ports(md, causality) == ports(cs, causality)
    params = {v.name for v in md.modelVariables if v.causality == "parameter"}
    assert params == {v.name for v in cs.modelVariables if v.causality == "parameter"} - \
        {e.name for e in PLANT.extra}


def test_cli_fmi3_builds_the_me_plant(tmp_path):
    assert load_build_module().main(["--fmi", "3", "--dest", str(tmp_path)]) == 0
    assert (tmp_path / "DualArmRobotME.fmu").is_file()
    assert (tmp_path / "DualArmRobot.fmu").is_file()


_COMPARE = """
    import json, sys, time
    import numpy as np
    from fmpy import simulate_fmu
    me, cs, tau = sys.argv[1], sys.argv[2], json.loads(sys.argv[3])
    t0 = time.perf_counter()
    r = simulate_fmu(me, fmi_type="ModelExchange", solver="CVode", relative_tolerance=1e-10,
                     output_interval=1e-3, stop_time=3.0, start_values={"tau": tau},
                     output=["q", "qd", "F"])
    t_me = time.perf_counter() - t0
    c = simulate_fmu(cs, fmi_type="CoSimulation", step_size=1e-3, output_interval=1e-3,
                     stop_time=3.0, start_values={"tau": tau, "n_substeps": 64},
                     output=["q", "qd", "F"])
    k = np.rint(r["time"] / 1e-3).astype(int)
    on_grid = np.abs(r["time"] - k * 1e-3) < 1e-9
    kc = np.rint(c["time"] / 1e-3).astype(int)
    assert (kc == np.arange(len(c))).all()
    r, k = r[on_grid], k[on_grid]
    dq = np.abs(r["q"] - c["q"][k]).max(axis=1)
    print(json.dumps({"dq": float(dq.max()), "dq_before": float(dq[r["time"] < 2.0].max()),
                      "rows": int(len(np.unique(k))), "t_me": t_me,
                      "F_me": r["F"][-1].tolist(), "F_cs": c["F"][-1].tolist(),
                      "F_before": float(np.abs(r["F"][r["time"] < 2.0]).max()),
                      "qd_max": float(np.abs(r["qd"]).max())}))
"""


def test_fmpy_me_simulation_equals_the_cs_plant(me_paths, tmp_path):
    """fmpy's CVODE (rtol 1e-10, output every 1 ms) on the ME FMU against the CS plant FMU with
    n_substeps=64 at h=1e-3, constant torques, 3 s through the grasp at 2 s."""
    t0 = time.perf_counter()
    out = _run(_COMPARE, me_paths["DualArmRobotME"], me_paths["DualArmRobot"], json.dumps(TAU),
               cwd=tmp_path)
    assert out["rows"] == 3001                         # the event at 2 s: one more row
    print(f"max dq {out['dq']:.3g} rad (before the grasp {out['dq_before']:.3g}), "
          f"ME {out['t_me']:.2f} s")
    assert out["dq"] <= 1e-7, out
    assert out["F_before"] == 0.0                      # no grasp before t_grasp
    assert out["F_me"] == pytest.approx(out["F_cs"], abs=1e-5)     # and the grasp after it
    assert min(map(abs, out["F_me"])) > 0.1
    assert 1.0 < out["qd_max"] < 10.0
    assert time.perf_counter() - t0 < 60.0


_STATE = """
    import json, math, sys, tempfile
    from fmpy import extract, read_model_description
    from fmpy.fmi3 import FMU3Model, fmi3Float64
    path, tau = sys.argv[1], json.loads(sys.argv[2])
    md = read_model_description(path)
    m = FMU3Model(guid=md.guid, unzipDirectory=extract(path, tempfile.mkdtemp()),
                  modelIdentifier=md.modelExchange.modelIdentifier, instanceName="me")
    log = []
    m.instantiate(loggingOn=True, logMessage=lambda e, s, c, msg: log.append(msg.decode()))
    vr = {v.name: v.valueReference for v in md.modelVariables}
    m.setFloat64([vr["tau"]], tau)
    m.enterInitializationMode(startTime=0.0)
    m.exitInitializationMode()
    first = m.updateDiscreteStates()
    m.enterContinuousTimeMode()
    x, dx = (fmi3Float64 * 8)(), (fmi3Float64 * 8)()
    m.getContinuousStates(x, 8)
    m.getContinuousStateDerivatives(dx, 8)
    out = {"event": list(first), "x": list(x), "dx": list(dx),
           "qdd": m.getFloat64([vr["qdd"]], 4), "der_qd": m.getFloat64([vr["der(qd)"]], 4)}
    saved = m.serializeFMUState(m.getFMUState())
    m.setTime(2.5)
    m.enterEventMode()
    out["event_after"] = list(m.updateDiscreteStates())
    m.enterContinuousTimeMode()
    out["F_grasped"] = m.getFloat64([vr["F"]], 4)
    m.setFMUState(m.deserializeFMUState(saved))
    m.getContinuousStateDerivatives(dx, 8)
    out["dx_restored"] = list(dx)
    out["F_restored"] = m.getFloat64([vr["F"]], 4)
    m.setContinuousStates((fmi3Float64 * 8)(*[math.nan] * 8), 8)
    m.getContinuousStateDerivatives(dx, 8)                  # must not crash the host
    out["dx_nan"] = [repr(v) for v in dx]
    try:
        m.getFloat64([vr["q"]], 4)
        out["raised"] = False
    except Exception:
        out["raised"] = True
    out["log"] = log
    print(json.dumps(out))
"""


def test_states_event_and_fmu_state_in_fmpy(me_paths, tmp_path):
    out = _run(_STATE, me_paths["DualArmRobotME"], json.dumps(TAU), cwd=tmp_path)
    # initial event update: the grasp at t_grasp = 2 s is announced as the next time event
    assert out["event"] == [False, False, False, False, True, 2.0]
    assert out["event_after"][4] is False                      # grasped: no further event
    assert out["x"][:4] == list(PLANT.parameters().q0) and out["x"][4:] == [0.0] * 4
    assert out["dx"][:4] == [0.0] * 4 and out["dx"][4:] == out["qdd"] == out["der_qd"]
    assert min(map(abs, out["F_grasped"])) > 0.1
    assert out["dx_restored"] == out["dx"] and out["F_restored"] == [0.0] * 4
    assert out["dx_nan"] == ["nan"] * 8 and out["raised"]
    assert any("getContinuousStateDerivatives" in line and "not finite" in line
               for line in out["log"])


_LOAD_AND_EXIT = """
    import sys, tempfile
    from fmpy import extract, read_model_description
    from fmpy.fmi2 import FMU2Slave
    from fmpy.fmi3 import FMU3Model, FMU3Slave
    for path in sys.argv[1:]:
        md = read_model_description(path)
        if md.fmiVersion == "2.0":
            kind, interface = FMU2Slave, md.coSimulation
        else:
            kind, interface = ((FMU3Slave, md.coSimulation) if md.coSimulation else
                               (FMU3Model, md.modelExchange))
        fmu = kind(guid=md.guid, unzipDirectory=extract(path, tempfile.mkdtemp()),
                   modelIdentifier=interface.modelIdentifier, instanceName="x")
        fmu.instantiate()
        fmu.freeInstance()                  # fmpy's dlclose: the library stays mapped
    print("freed")
"""


def test_a_host_that_loaded_the_fmus_exits_without_touching_freed_memory(me_paths, fmu_paths,
                                                                         tmp_path):
    """pythonfmu3's and pythonfmu 0.7's binaries release their interpreter guard twice at exit,
    the second time in freed memory; that aborted a CI run once ("corrupted double-linked
    list"). The FMUs release it once themselves (dualarm_fmi_core/exit_guard.py, bundled into both
    versions). Whether the double release aborts depends on the heap; valgrind sees every one
    of them (invalid reads in finalizePythonInterpreter for each FMU without the cure). Here:
    the FMI 3.0 CS and ME plants and the FMI 2.0 plant, in one host."""
    valgrind = shutil.which("valgrind")
    if valgrind is None:
        missing_tool("valgrind is not installed (Debian: apt-get install -y valgrind)")
    p = subprocess.run([valgrind, "-q", "--undef-value-errors=no", sys.executable, "-c",
                        textwrap.dedent(_LOAD_AND_EXIT), str(me_paths["DualArmRobot"]),
                        str(me_paths["DualArmRobotME"]), str(fmu_paths["DualArmRobot"])],
                       cwd=tmp_path, capture_output=True, text=True, timeout=600)
    assert p.returncode == 0 and p.stdout.strip() == "freed", p.stderr[-2000:]
    assert "finalizePythonInterpreter" not in p.stderr, p.stderr[-4000:]
