"""The status an FMI call returns when the host misuses it (issue 22.5; docs/fmi_notes.md §5).

FMI 3.0: pythonfmu3 takes a step result's ``status`` as fmi3DoStep's status, so a usage error
found in doStep (a communication point out of order, a step size that is not positive, a
non-finite input) and a diverging plant return fmi3Error with the reason in the log, and the
instance can be reset and run again. Everything that fails through a Python exception is Fatal
in both libraries (fmi3SetFloat64 with too many values here; every FMI 2.0 failure), because
their C++ turns every exception into a fatal error; the tests pin that too, so that the docs
change if a library does.

The FMUs run in a subprocess (a host that misuses an FMU must not take the session down).
"""

from __future__ import annotations

import json
import subprocess
import sys
import textwrap
from pathlib import Path

import pytest

from conftest import load_build_module

REPO = Path(__file__).resolve().parents[1]

_MISUSE = textwrap.dedent("""
    import json, math, sys, tempfile
    from fmpy import extract, read_model_description
    from fmpy.fmi1 import FMICallException
    from fmpy.fmi2 import FMU2Slave
    from fmpy.fmi3 import FMU3Slave, fmi3LogMessageCallback

    path, case = sys.argv[1], sys.argv[2]
    md = read_model_description(path)
    fmi3 = md.fmiVersion.startswith("3")
    log = []
    slave = (FMU3Slave if fmi3 else FMU2Slave)(
        guid=md.guid, unzipDirectory=extract(path, tempfile.mkdtemp()), instanceName="misused",
        modelIdentifier=md.coSimulation.modelIdentifier)
    if fmi3:
        slave.instantiate(loggingOn=True, logMessage=lambda env, status, category, message:
                          log.append([status, message.decode()]))
    else:
        slave.instantiate(loggingOn=True)
        slave.fmi2SetDebugLogging(slave.component, True, 0, None)
    vr = {v.name: v.valueReference for v in md.modelVariables}

    def start():
        if fmi3:
            slave.enterInitializationMode(startTime=0.0)
        else:
            slave.setupExperiment(startTime=0.0)
            slave.enterInitializationMode()
        slave.exitInitializationMode()

    def call(f, *args):
        try:
            f(*args)
            return 0
        except FMICallException as exc:
            return int(str(exc).split("status ")[1].split()[0])

    start()
    status = {"wrong point": lambda: call(slave.doStep, 0.5, 1e-3),
              "negative step": lambda: call(slave.doStep, 0.0, -1e-3),
              "nan input": lambda: (slave.setFloat64([vr["q"]], [math.nan, 0.0, 0.0, 0.0])
                                    if fmi3 else slave.setReal([vr["q[1]"]], [math.nan]),
                                    call(slave.doStep, 0.0, 1e-3))[-1],
              "too many values": lambda: call(slave.setFloat64, [vr["q"]], [0.0] * 5),
              }[case]()
    out = {"status": status, "log": log}
    if fmi3 and status == 3:        # after fmi3Error: reset, and the same instance runs again
        slave.reset()
        start()
        slave.doStep(0.0, 1e-3)
        out["after reset"] = slave.getFloat64([vr["tau"]], 4)
        slave.terminate()
    slave.freeInstance()
    print(json.dumps(out))
""")


@pytest.fixture(scope="module")
def controller3(tmp_path_factory) -> Path:
    return load_build_module().build_all(tmp_path_factory.mktemp("fmus3"), fmi=3)[
        "BsmcController"]


def _misuse(path: Path, case: str) -> dict:
    p = subprocess.run([sys.executable, "-c", _MISUSE, str(path), case], capture_output=True,
                       text=True, timeout=120, cwd=REPO)
    assert p.returncode == 0, p.stderr[-3000:]
    return json.loads(p.stdout.strip().splitlines()[-1])


@pytest.mark.parametrize("case, reason", [
    ("wrong point", "expected currentCommunicationPoint = 0.0 s but was 0.5 s"),
    ("negative step", "step size h=-0.001 s must be > 0"),
    ("nan input", "InputError('q[1]=nan is not finite')"),
])
def test_fmi3_usage_errors_in_do_step_are_error_not_fatal(controller3, case, reason):
    out = _misuse(controller3, case)
    assert out["status"] == 3, out                       # fmi3Error
    errors = [m for s, m in out["log"] if s == 3]
    assert errors and reason in errors[-1], out["log"]
    assert errors[-1].splitlines()[-1].startswith(("FmiUsageError(", "InputError(")), errors
    # the instance survives an Error: reset, initialise and step again, with finite torques
    assert len(out["after reset"]) == 4 and all(v == v for v in out["after reset"])


def test_fmi3_set_with_the_wrong_count_stays_fatal(controller3):
    """pythonfmu3's fmi3SetFloat64 has no status but the exception path (Fatal)."""
    assert _misuse(controller3, "too many values")["status"] == 4


@pytest.mark.parametrize("case", ["wrong point", "nan input"])
def test_fmi2_usage_errors_are_fatal(fmu_paths, case):
    """pythonfmu 0.7's fmi2DoStep knows OK and Discard only; every exception is Fatal."""
    assert _misuse(fmu_paths["BsmcController"], case)["status"] == 4
