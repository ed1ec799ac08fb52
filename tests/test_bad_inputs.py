"""The bad-input catalogue (docs/bad_inputs.md), one parametrized case per row.

Through the built FMUs (fmpy's FMU2Slave, in this process): every invalid parameter fails
fmi2ExitInitializationMode with a message naming the variable and its value; every non-finite
input fails fmi2DoStep naming the input; a wrong communication point or step size fails
fmi2DoStep with both values. After each failure a healthy instance of the same FMU, stepped in
the same process before and after, still runs: the failure is the instance's, never the host's
(pythonfmu 0.7's error path over-releases references; dualarm_fmi.slave works around it).

Through the command line (subprocesses): every bad option, value, variable, output folder or
controller FMU exits 2 with one line on stderr naming it and no traceback.

Rows already in tests/test_fmus.py (m[1] = -1 and nan, n_substeps = 0, n_neurons = 0,
r_m = -0.3, scenario = 3; NaN in tau[2], tau_dist[4], load_mass, q[3], qd_ref[1]; wrong point,
h = 0 and h < 0 for the plant and the trajectory) are not repeated here.
"""

from __future__ import annotations

import gc
import math
import os
import subprocess
import sys
import zipfile
from pathlib import Path

import pytest

fmpy = pytest.importorskip("fmpy")
from fmpy.fmi1 import FMICallException  # noqa: E402
from fmu_instance import FmuInstance as Fmu  # noqa: E402

H = 1e-3
NAN, INF = float("nan"), float("inf")

class Healthy:
    """A healthy instance of ``model`` stepped before and after the bad one's failure."""

    def __init__(self, unzipped: dict, model: str) -> None:
        self.fmu = Fmu(unzipped, model, "healthy")
        self.fmu.initialize()
        self.k = 0
        self.step()

    def step(self) -> None:
        self.fmu.slave.doStep(self.k * H, H)
        self.k += 1
        assert all(math.isfinite(v) for v in self.fmu.outputs())

    def close(self) -> None:
        self.step()          # the host and this instance survived the other's failure
        self.fmu.free()
        gc.collect()         # a freed-too-early object would crash here


# --- parameters: fmi2ExitInitializationMode fails, naming the variable and the value -------
def _params(model: str, rows: list) -> list:
    return [pytest.param(model, name, value, expected, id=f"{model}-{name}={value}")
            for name, value, expected in rows]


_PLANT_NEG = [("m[3]", -1.0), ("l[2]", -0.5), ("k[3]", -0.1), ("I[4]", -0.02), ("b[1]", -0.2),
              ("mu", -0.4), ("d1", -0.2), ("d2", -0.3), ("g", -9.8), ("t_grasp", -1.0),
              ("max_joint_speed", -50.0)]
_PLANT_ZERO = [("m[2]", 0.0), ("l[1]", 0.0), ("mu", 0.0), ("d1", 0.0),
               ("max_joint_speed", 0.0)]
_PLANT_NAMES = ["m[4]", "l[3]", "k[2]", "I[1]", "b[4]", "mu", "d1", "d2", "g", "t_grasp",
                "q0[2]", "qd0[3]", "max_joint_speed"]

PARAMETER_CASES = (
    _params("DualArmRobot",
            [(n, v, f"{n}={v!r}") for n, v in _PLANT_NEG + _PLANT_ZERO]
            + [(n, NAN, f"{n}=nan") for n in _PLANT_NAMES]
            + [(n, INF, f"{n}=inf") for n in _PLANT_NAMES]
            + [("l[2]", -INF, "l[2]=-inf"),
               ("k[1]", 0.6, "k[1]=0.6 is invalid: the centre of mass must lie on the link"),
               ("d2", 5.0, "d2=5.0 is invalid"),
               ("n_substeps", -2, "n_substeps=-2")])
    + _params("FnnBsmcController",
              [("n_neurons", -3, "n_neurons=-3"), ("switching", 7, "switching=7"),
               ("switching", -1, "switching=-1"), ("c1_nominal", 0.0, "c1_nominal=0.0"),
               ("c2_nominal", -3.0, "c2_nominal=-3.0"), ("lambda[2]", 0.0, "lambda[2]=0.0"),
               ("sigma", 0.0, "sigma=0.0"), ("gamma", NAN, "gamma=nan"),
               ("delta", -0.01, "delta=-0.01"), ("eta", INF, "eta=inf"),
               ("boundary_layer", 0.0, "boundary_layer=0.0"),
               ("fuzzy_time_constant", -0.02, "fuzzy_time_constant=-0.02"),
               ("e_range", 0.0, "e_range=0.0"), ("c1_min", 30.0, "c1_min=30.0"),
               ("c2_max", 0.5, "c2_min=1.0 is invalid: must be < c2_max=0.5"),
               ("z_centre[1]", NAN, "z_centre[1]=nan"), ("m[1]", 0.0, "m[1]=0.0"),
               ("k[4]", INF, "k[4]=inf")])
    + _params("BsmcController",
              [("switching", 7, "switching=7"), ("c1_nominal", -10.0, "c1_nominal=-10.0"),
               ("lambda[1]", NAN, "lambda[1]=nan"), ("sigma", -INF, "sigma=-inf"),
               ("l[2]", 0.0, "l[2]=0.0")])
    + _params("TrajectoryGenerator",
              [("r_m", 0.0, "r_m=0.0"), ("r_m", NAN, "r_m=nan"), ("phi", 0.0, "phi=0.0"),
               ("phi", INF, "phi=inf"), ("t_grasp", 0.0, "t_grasp=0.0"),
               ("l[3]", 0.0, "l[3]=0.0"), ("d1", -0.2, "d1=-0.2"),
               ("approach_rate", -10.0, "approach_rate=-10.0"), ("x0", NAN, "x0=nan"),
               ("q0[1]", INF, "q0[1]=inf"), ("dq_offset[2]", NAN, "dq_offset[2]=nan"),
               ("time_scaling", 2, "time_scaling=2"),
               ("r_m", 5.0, "reference unreachable at t="),
               ("y0", 3.0, "reference unreachable at t=")])
    + _params("DisturbanceSource",
              [("scenario", 0, "scenario=0"), ("noise_std", -1.0, "noise_std=-1.0"),
               ("noise_bandwidth", 0.0, "noise_bandwidth=0.0"),
               ("noise_seed", -1, "noise_seed=-1"), ("amplitude[1]", NAN, "amplitude[1]=nan"),
               ("omega[2]", INF, "omega[2]=inf"), ("step_time[1]", -INF, "step_time[1]=-inf"),
               ("load_mass_final", -1.0, "load_mass_final=-1.0"),
               ("mass_step_time", NAN, "mass_step_time=nan")])
)


def exit_initialization_failure(unzipped, model, name, value) -> str:
    """Set one parameter, call fmi2ExitInitializationMode; return the failure's log."""
    bad = Fmu(unzipped, model, "bad")
    bad.slave.setupExperiment(startTime=0.0)
    bad.slave.enterInitializationMode()
    bad.set({name: value})
    try:
        with pytest.raises(FMICallException, match="fmi2ExitInitializationMode"):
            bad.slave.exitInitializationMode()
        return bad.log
    finally:
        bad.free(terminate=False)


@pytest.mark.parametrize("model, name, value, expected", PARAMETER_CASES)
def test_bad_parameter_fails_initialization(unzipped, fmu_paths, model, name, value, expected):
    healthy = Healthy(unzipped, model)
    log = exit_initialization_failure(unzipped, model, name, value)
    assert expected in log, log
    healthy.close()


def test_unreachable_reference_names_time_and_arm(unzipped, fmu_paths):
    log = exit_initialization_failure(unzipped, "TrajectoryGenerator", "r_m", 5.0)
    assert "UnreachableError" in log and "arm 2 cannot reach" in log, log
    assert "reference unreachable at t=0.128 s" in log, log


# --- inputs: a non-finite input fails fmi2DoStep, naming the input --------------------------
_PLANT_INPUTS = ["tau[1]", "tau[4]", "tau_dist[2]", "load_mass"]
_CONTROLLER_INPUTS = ["q[1]", "qd[2]", "q_ref[3]", "qd_ref[4]", "qdd_ref[2]"]
INPUT_CASES = (
    [pytest.param("DualArmRobot", n, v, id=f"DualArmRobot-{n}={v}")
     for n in _PLANT_INPUTS for v in (NAN, INF, -INF) if (n, v) != ("load_mass", NAN)]
    + [pytest.param(m, n, v, id=f"{m}-{n}={v}")
       for m in ("BsmcController", "FnnBsmcController") for n in _CONTROLLER_INPUTS
       for v in (NAN, INF, -INF)]
)


def _input_name_value(name: str, value: float) -> str:
    return f"{name}={value!r}"


@pytest.mark.parametrize("model, name, value", INPUT_CASES)
def test_non_finite_input_fails_do_step(unzipped, fmu_paths, model, name, value):
    healthy = Healthy(unzipped, model)
    bad = Fmu(unzipped, model, "bad")
    bad.initialize()
    bad.slave.doStep(0.0, H)
    bad.set({name: value})
    with pytest.raises(FMICallException, match="fmi2DoStep"):
        bad.slave.doStep(H, H)
    assert _input_name_value(name, value) in bad.log, bad.log
    bad.free()
    healthy.close()


def test_negative_load_mass_input_fails_do_step(unzipped, fmu_paths):
    bad = Fmu(unzipped, "DualArmRobot", "bad")
    bad.initialize()
    bad.set({"load_mass": -0.5})
    with pytest.raises(FMICallException, match="fmi2DoStep"):
        bad.slave.doStep(0.0, H)
    assert "load_mass=-0.5" in bad.log, bad.log
    bad.free()


# --- communication points -------------------------------------------------------------------
_ALL = ("DualArmRobot", "TrajectoryGenerator", "BsmcController", "FnnBsmcController",
        "DisturbanceSource")
_ALREADY = {("DualArmRobot", "wrong t"), ("DualArmRobot", "h=0"), ("DualArmRobot", "h<0"),
            ("TrajectoryGenerator", "wrong t"), ("TrajectoryGenerator", "h=0"),
            ("TrajectoryGenerator", "h<0")}
_POINTS = {  # label: (t, h, fragments of the message)
    "wrong t": (0.5, H, ("expected currentCommunicationPoint = 0.001 s", "but was 0.5 s")),
    "step back": (0.0, H, ("expected currentCommunicationPoint = 0.001 s", "but was 0.0 s")),
    "h=0": (H, 0.0, ("t=0.001 s", "h=0.0 s must be > 0")),
    "h<0": (H, -H, ("t=0.001 s", "h=-0.001 s must be > 0")),
    "h=nan": (H, NAN, ("t=0.001 s", "h=nan s must be > 0 and finite")),
    "h=inf": (H, INF, ("t=0.001 s", "h=inf s must be > 0 and finite")),
    "t=nan": (NAN, H, ("expected currentCommunicationPoint = 0.001 s", "but was nan s")),
}
POINT_CASES = [pytest.param(m, label, id=f"{m}-{label}") for m in _ALL for label in _POINTS
               if (m, label) not in _ALREADY]


@pytest.mark.parametrize("model, label", POINT_CASES)
def test_bad_communication_point_fails_do_step(unzipped, fmu_paths, model, label):
    t, h, fragments = _POINTS[label]
    bad = Fmu(unzipped, model, "bad")
    bad.initialize()
    bad.slave.doStep(0.0, H)
    with pytest.raises(FMICallException, match="fmi2DoStep"):
        bad.slave.doStep(t, h)
    for text in fragments:
        assert text in bad.log, bad.log
    bad.free()


@pytest.mark.parametrize("model", _ALL)
def test_do_step_before_initialization_fails(unzipped, fmu_paths, model):
    bad = Fmu(unzipped, model, "bad")
    with pytest.raises(FMICallException, match="fmi2DoStep"):
        bad.slave.doStep(0.0, H)
    assert "doStep at t=0.0 s before exitInitializationMode" in bad.log, bad.log
    bad.free(terminate=False)


# --- the command line: exit 2, one line naming it, no traceback ----------------------------
PYTHON = sys.executable


def cli(args, cwd, fmu_dir):
    return subprocess.run([PYTHON, "-m", "cosim", "run", "--fmu-dir", str(fmu_dir),
                           "--stop-time", "0.01", "--quiet", *map(str, args)],
                          cwd=cwd, capture_output=True, text=True, timeout=120,
                          env={**os.environ, "PYTHONDONTWRITEBYTECODE": "1"})


@pytest.fixture(scope="module")
def bad_fmus(tmp_path_factory, fmu_paths) -> Path:
    """A folder with broken controller FMUs and a regular file to put --out under."""
    d = tmp_path_factory.mktemp("bad_fmus")
    (d / "random.fmu").write_bytes(os.urandom(4096))
    with zipfile.ZipFile(d / "nomd.fmu", "w") as zf:
        zf.writestr("resources/readme.txt", "no model description here")
    with zipfile.ZipFile(d / "badxml.fmu", "w") as zf:
        zf.writestr("modelDescription.xml", "<fmiModelDescription fmiVersion='2.0'")
    (d / "afile").write_text("a regular file")
    return d


#: (arguments, text the one line must contain); ``{bad}`` is the bad_fmus folder and
#: ``{fmus}`` the built FMUs' folder.
CLI_CASES = [
    (["--case", "3"], "argument --case: '3' is not 1 or 2"),
    (["--case", "two"], "argument --case: 'two' is not 1 or 2"),
    (["--step-size", "0"], "argument --step-size: '0' must be finite and > 0"),
    (["--step-size", "abc"], "argument --step-size: 'abc' is not a number"),
    (["--step-size", "inf"], "argument --step-size: 'inf' must be finite and > 0"),
    (["--stop-time", "-1"], "argument --stop-time: '-1' must be finite and > 0"),
    (["--stop-time", "1e400"], "argument --stop-time: '1e400' must be finite and > 0"),
    (["--step-size", "0.003"], "stop_time=0.01 is not a whole number of steps of "
                               "step_size=0.003"),
    (["--algorithm", "foo"], "argument --algorithm: invalid choice: 'foo'"),
    (["--clock", "foo"], "argument --clock: invalid choice: 'foo'"),
    (["--set", "plant.m[9]=1"], "plant has no parameter 'm[9]' (DualArmRobot.fmu)"),
    (["--set", "plant.m[1]=abc"], "plant.m[1]='abc' is not a valid Real value"),
    (["--set", "plant.m[1]=nan"], "plant.m[1]='nan' is not a valid Real value (not finite)"),
    (["--set", "plant.m[1]=-inf"], "plant.m[1]='-inf' is not a valid Real value (not finite)"),
    (["--set", "plant.q[1]=1"], "plant.q[1] is an output, not a parameter"),
    (["--set", "plant.tau[1]=1"], "plant.tau[1] is an input, not a parameter"),
    (["--set", "controller.n_neurons=2.5"], "controller.n_neurons='2.5' is not a valid "
                                            "Integer value (not an integer)"),
    (["--set", "controller.fuzzy=maybe"], "controller.fuzzy='maybe' is not a valid Boolean"),
    (["--set", "nosuch.x=1"], "no instance named 'nosuch'"),
    (["--set", "plant.m[1]"], "'plant.m[1]' is not of the form INSTANCE.VARIABLE=VALUE"),
    (["--set", "plant.m[1]="], "'plant.m[1]=' is not of the form INSTANCE.VARIABLE=VALUE"),
    (["--controller", "nosuch"], "controller 'nosuch' is not one of fnn-bsmc, bsmc or a path"),
    (["--controller", "{bad}/missing.fmu"], "controller FMU not found: "),
    (["--controller", "{bad}/random.fmu"], "random.fmu: File is not a zip file"),
    (["--controller", "{bad}/nomd.fmu"], "no item named 'modelDescription.xml'"),
    (["--controller", "{bad}/badxml.fmu"], "cannot read "),
    (["--controller", "{fmus}/TrajectoryGenerator.fmu"],
     "controller has no input 'q[1]' (TrajectoryGenerator.fmu)"),
    (["--controller", "{fmus}/DualArmRobot.fmu"],
     "controller.q[1] is an output, not an input (DualArmRobot.fmu)"),
    (["--frobnicate"], "unrecognized arguments: --frobnicate"),
    (["--out", "{bad}/afile/sub"], "cannot write to output folder"),
    (["--out", "{bad}/afile"], "cannot write to output folder"),
    # parameters the FMUs reject at fmi2ExitInitializationMode are bad parameters too
    (["--set", "plant.m[1]=-1"], "plant.exitInitializationMode failed at t=0 s: "
                                 "ParameterError('m[1]=-1.0 is invalid: must be finite and > 0')"),
    (["--set", "plant.n_substeps=0"], "n_substeps=0 is invalid"),
    (["--set", "controller.n_neurons=0"], "n_neurons=0 is invalid"),
    (["--set", "controller.switching=7"], "switching=7 is invalid"),
    (["--set", "disturbance.scenario=3"], "scenario=3 is invalid"),
    (["--set", "trajectory.r_m=5"], "reference unreachable at t=0.128 s: arm 2 cannot reach"),
]


@pytest.mark.parametrize("args, expected", CLI_CASES,
                         ids=[" ".join(a).replace("{bad}/", "").replace("{fmus}/", "")
                              for a, _ in CLI_CASES])
def test_bad_command_line_exits_2_with_one_line(fmu_dir, bad_fmus, tmp_path, args, expected):
    args = [a.format(bad=bad_fmus, fmus=fmu_dir) for a in args]
    p = cli(args, tmp_path, fmu_dir)
    lines = p.stderr.strip().splitlines()
    assert p.returncode == 2, p.stderr
    assert len(lines) == 1 and "Traceback" not in p.stderr, p.stderr
    assert lines[0].startswith("python -m cosim: error: "), lines[0]
    assert expected in lines[0], lines[0]
