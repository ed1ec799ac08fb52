"""The built FMUs through fmpy: archive layout, validation, the public interface, isolation of the
bundled code, failures reported to the host's log, instance independence, reset and FMU state.

The FMUs are built once per session (``fmu_paths`` in conftest.py). "Bit for bit" below means
exact float equality: the sliding-mode loop amplifies any last-bit difference
(docs/fmi_notes.md §1), so a looser tolerance would hide a state that is not fully saved or an
instance leaking into another.
"""

from __future__ import annotations

import json
import os
import re
import subprocess
import sys
import textwrap
import zipfile
from pathlib import Path

import numpy as np
import pytest

fmpy = pytest.importorskip("fmpy")
from fmpy.fmi1 import FMICallException  # noqa: E402
from fmpy.validation import validate_fmu  # noqa: E402
from fmu_instance import H, FmuInstance as Instance, controller_inputs  # noqa: E402
from fmu_instance import need as _need  # noqa: E402

from dualarm.interface import FMUS as FMU_DEFINITIONS  # noqa: E402
from dualarm.interface import by_model_identifier  # noqa: E402
from dualarm.params import (BsmcParams, DisturbanceParams, FnnBsmcParams,  # noqa: E402
                            RobotParams, TrajectoryParams, flat_variables,
                            to_flat)

REPO = Path(__file__).resolve().parents[1]

SCRIPTS = {fmu.model_identifier: fmu.script for fmu in FMU_DEFINITIONS}

V4 = lambda name: [f"{name}[{i}]" for i in range(1, 5)]  # noqa: E731
_CONTROLLER_INPUTS = V4("q") + V4("qd") + V4("q_ref") + V4("qd_ref") + V4("qdd_ref")
_CONTROLLER_OUTPUTS = V4("tau") + V4("s") + ["c1", "c2"]
_UNUSED_BY_CONTROLLER = set(V4("q0") + V4("qd0") + ["max_joint_speed"])

#: The public contract (docs/interface.md) written out independently of dualarm.interface:
#: inputs, outputs, and the parameters (flat names of the parameter sets).
INTERFACE = {
    "DualArmRobot": (
        V4("tau") + V4("tau_dist") + ["load_mass"],
        V4("q") + V4("qd") + V4("qdd") + ["x_load", "y_load"] + V4("F") + ["slip_margin[1]",
                                                                           "slip_margin[2]"],
        [v.name for v in flat_variables(RobotParams()) if v.name != "load_mass"]
        + ["n_substeps"]),
    "TrajectoryGenerator": (
        [], V4("q_ref") + V4("qd_ref") + V4("qdd_ref") + ["x_load_ref", "y_load_ref"],
        [v.name for v in flat_variables(TrajectoryParams())]),
    "BsmcController": (
        _CONTROLLER_INPUTS, _CONTROLLER_OUTPUTS,
        [v.name for v in flat_variables(BsmcParams()) if v.name not in _UNUSED_BY_CONTROLLER]),
    "FnnBsmcController": (
        _CONTROLLER_INPUTS, _CONTROLLER_OUTPUTS,
        [v.name for v in flat_variables(FnnBsmcParams())
         if v.name not in _UNUSED_BY_CONTROLLER]),
    "DisturbanceSource": (
        [], V4("tau_dist") + ["load_mass"], [v.name for v in flat_variables(DisturbanceParams())]),
}

# --- archive, validation, interface -------------------------------------------------------


def _tag() -> str:
    import build_fmus  # loaded by conftest's fmu_paths fixture (sys.modules)
    return build_fmus.source_tag()


def _tagged(script: str, tag: str) -> str:
    return script.replace(".py", f"_{tag}.py")


@pytest.mark.parametrize("name", list(SCRIPTS))
def test_zip_layout(fmu_paths, name):
    """The loader script, the wrapper and the three packages under the build's content-tagged
    names (build_fmus.py); the packages are the source tree's files, byte for byte."""
    _need(fmu_paths, name)
    tag = _tag()
    with zipfile.ZipFile(fmu_paths[name]) as zf:
        files = set(zf.namelist())
        script = zf.read(f"resources/{_tagged(SCRIPTS[name], tag)}").decode()
        bundled = {f: zf.read(f) for f in files if f.endswith(".py")}
    for required in ("modelDescription.xml", f"binaries/linux64/{name}.so",
                     f"resources/{_tagged(SCRIPTS[name], tag)}",
                     f"resources/{SCRIPTS[name]}",
                     f"resources/dualarm_{tag}/__init__.py",
                     f"resources/dualarm_{tag}/params.py",
                     f"resources/dualarm_{tag}/interface.py",
                     f"resources/dualarm_fmi_core_{tag}/core.py",
                     f"resources/dualarm_fmi_core_{tag}/bundle.py",
                     f"resources/dualarm_fmi_core_{tag}/state_codec.py",
                     f"resources/dualarm_fmi_{tag}/__init__.py",
                     f"resources/dualarm_fmi_{tag}/slave.py"):
        assert required in files, required
    assert not [f for f in files if "__pycache__" in f or f.endswith(".pyc")]
    # No untagged package, and the loader imports the tagged names only.
    assert not [f for f in files if f.startswith(("resources/dualarm/", "resources/dualarm_fmi/",
                                                  "resources/dualarm_fmi_core/"))]
    assert not re.search(r"^\s*(from|import)\s+dualarm(_fmi)?(_core)?\b(?!_)", script,
                         re.MULTILINE)
    # Copied, not rewritten: every bundled glue and math file is its source file.
    for package in ("dualarm", "dualarm_fmi_core", "dualarm_fmi"):
        for src in (REPO / "fmu_sources" / package).glob("*.py"):
            assert bundled[f"resources/{package}_{tag}/{src.name}"] == src.read_bytes(), src
    wrapper = REPO / "fmu_sources" / SCRIPTS[name]
    assert bundled[f"resources/{SCRIPTS[name]}"] == wrapper.read_bytes()
    # Only its own wrapper: no other FMU's script or loader inside.
    others = {f"resources/{s}" for n, s in SCRIPTS.items() if n != name}
    others |= {f"resources/{_tagged(s, tag)}" for n, s in SCRIPTS.items() if n != name}
    assert not files & others


@pytest.mark.parametrize("name", list(SCRIPTS))
def test_interface_module_matches_the_contract(name):
    """dualarm.interface (which the wrappers register from) says what the contract says."""
    d = by_model_identifier(name)
    inputs, outputs, parameters = INTERFACE[name]
    assert list(d.input_names()) == inputs
    assert list(d.output_names()) == outputs
    assert d.file == f"{name}.fmu"


@pytest.mark.parametrize("name", list(SCRIPTS))
def test_validate_fmu_clean(fmu_paths, name):
    _need(fmu_paths, name)
    assert validate_fmu(str(fmu_paths[name])) == []


@pytest.mark.parametrize("name", list(SCRIPTS))
def test_interface_variables(unzipped, fmu_paths, name):
    _need(fmu_paths, name)
    _, md = unzipped[name]
    assert md.coSimulation.modelIdentifier == name
    assert md.coSimulation.canGetAndSetFMUstate and md.coSimulation.canSerializeFMUstate
    by_name = {v.name: v for v in md.modelVariables}
    inputs, outputs, parameters = INTERFACE[name]
    for names, causality in ((inputs, "input"), (outputs, "output"),
                             (parameters, "parameter")):
        for n in names:
            assert n in by_name, f"{name}: {n} missing"
            assert by_name[n].causality == causality, n
    assert set(by_name) == set(inputs) | set(outputs) | set(parameters)
    for v in md.modelVariables:
        assert re.search(r"\[[^\]]+\]$", v.description or ""), \
            f"{name}.{v.name}: no unit in {v.description!r}"
        if v.causality == "parameter":
            assert v.variability == "fixed", v.name
    if name == "DualArmRobot":
        assert float(by_name["load_mass"].start) == RobotParams().load_mass


_DEFAULTS = {"DualArmRobot": RobotParams(), "TrajectoryGenerator": TrajectoryParams(),
             "BsmcController": BsmcParams(), "FnnBsmcController": FnnBsmcParams(),
             "DisturbanceSource": DisturbanceParams()}


@pytest.mark.parametrize("name", list(SCRIPTS))
def test_parameter_start_values_are_the_exact_defaults(unzipped, fmu_paths, name):
    """A host that copies XML start values into the FMU must run the defaults bit for bit."""
    _need(fmu_paths, name)
    _, md = unzipped[name]
    defaults = to_flat(_DEFAULTS[name])
    for v in md.modelVariables:
        if v.causality == "parameter" and v.name in defaults:
            start = {"Real": float, "Integer": int, "Boolean": lambda x: x in ("true", True)}[
                v.type](v.start)
            assert start == defaults[v.name], v.name


# --- the bundled code runs alone ----------------------------------------------------------

_ISOLATED_RUN = textwrap.dedent("""
    import json, math, sys
    from pathlib import Path
    try:
        import dualarm  # must not be importable: the FMU has to bring its own
        print(json.dumps({"error": "dualarm importable from " + dualarm.__file__}))
        sys.exit(0)
    except ImportError:
        pass
    from fmpy import extract, read_model_description
    from fmpy.fmi2 import FMU2Slave
    fmu, folder = sys.argv[1], sys.argv[2]
    md = read_model_description(fmu)
    extract(fmu, folder)
    slave = FMU2Slave(guid=md.guid, unzipDirectory=folder, instanceName="alone",
                      modelIdentifier=md.coSimulation.modelIdentifier)
    slave.instantiate()
    slave.setupExperiment(startTime=0.0)
    slave.enterInitializationMode()
    slave.exitInitializationMode()
    vrs = [v.valueReference for v in md.modelVariables if v.causality == "output"]
    for k in range(200):
        slave.doStep(k * 1e-3, 1e-3)
    values = slave.getReal(vrs)
    slave.terminate()
    slave.freeInstance()
    tag = sys.argv[3]
    print(json.dumps({"finite": all(math.isfinite(v) for v in values),
                      "dualarm": sys.modules["dualarm_" + tag].__file__,
                      "dualarm_fmi": sys.modules["dualarm_fmi_" + tag].__file__,
                      "dualarm_fmi_core": sys.modules["dualarm_fmi_core_" + tag].__file__,
                      "untagged": [m for m in ("dualarm", "dualarm_fmi", "dualarm_fmi_core")
                                   if m in sys.modules],
                      "sys_path": [str(Path(p or ".").resolve()) for p in sys.path]}))
""")


@pytest.mark.parametrize("name", list(SCRIPTS))
def test_runs_alone_from_its_own_resources(fmu_paths, name, tmp_path):
    """The FMU runs in a fresh interpreter that cannot see the source tree.

    The project may be installed in the venv (editable: a ``.pth`` finder maps ``dualarm`` to
    fmu_sources/; non-editable, as in CI: a copy in site-packages), and ``python -I`` ignores
    PYTHONPATH altogether. So run ``python -S`` (no site module, no .pth processing) with
    PYTHONPATH = a folder of links to every package of the host's site-packages except the
    project's own (``dualarm``, ``cosim`` and their install records). The script first proves
    that ``dualarm`` is not importable, then that the modules the FMU loaded come from its
    extracted resources/.
    """
    _need(fmu_paths, name)
    site_packages = Path(np.__file__).resolve().parents[1]
    host = tmp_path / "host-site-packages"
    host.mkdir()
    for entry in site_packages.iterdir():
        if entry.name.startswith(("dualarm", "cosim", "__editable__")) or \
                entry.suffix == ".pth":
            continue
        (host / entry.name).symlink_to(entry)
    env = {k: v for k, v in os.environ.items() if not k.startswith("PYTHON")}
    env["PYTHONPATH"] = str(host)
    folder = tmp_path / "extracted"
    proc = subprocess.run([sys.executable, "-S", "-c", _ISOLATED_RUN,
                           str(fmu_paths[name]), str(folder), _tag()],
                          cwd=tmp_path, env=env, capture_output=True, text=True, timeout=60)
    assert proc.returncode == 0, proc.stderr
    result = json.loads(proc.stdout.strip().splitlines()[-1])
    assert "error" not in result, result["error"]
    assert result["finite"]
    assert result["untagged"] == []
    resources = (folder / "resources").resolve()
    for module in ("dualarm", "dualarm_fmi", "dualarm_fmi_core"):
        assert Path(result[module]).resolve().is_relative_to(resources), result[module]
    for entry in result["sys_path"]:
        assert Path(entry) not in (REPO, REPO / "fmu_sources"), entry


# --- failures reach the host's log --------------------------------------------------------


@pytest.mark.parametrize("name, variable, value, expected", [
    ("DualArmRobot", "m[1]", -1.0, "m[1]=-1.0"),
    ("DualArmRobot", "m[1]", float("nan"), "m[1]=nan"),
    ("DualArmRobot", "n_substeps", 0, "n_substeps=0"),
    ("FnnBsmcController", "n_neurons", 0, "n_neurons=0"),
    ("TrajectoryGenerator", "r_m", -0.3, "r_m=-0.3"),
    ("DisturbanceSource", "scenario", 3, "scenario=3"),
])
def test_bad_parameter_fails_exit_initialization(unzipped, fmu_paths, name, variable, value,
                                                 expected):
    _need(fmu_paths, name)
    inst = Instance(unzipped, name)
    inst.slave.setupExperiment(startTime=0.0)
    inst.slave.enterInitializationMode()
    inst.set({variable: value})
    with pytest.raises(FMICallException, match="fmi2ExitInitializationMode"):
        inst.slave.exitInitializationMode()
    assert expected in inst.log, inst.log
    inst.slave.freeInstance()


@pytest.mark.parametrize("name, variable", [
    ("DualArmRobot", "tau[2]"), ("DualArmRobot", "tau_dist[4]"), ("DualArmRobot", "load_mass"),
    ("BsmcController", "q[3]"), ("FnnBsmcController", "qd_ref[1]"),
])
def test_non_finite_input_fails_do_step(unzipped, fmu_paths, name, variable):
    _need(fmu_paths, name)
    inst = Instance(unzipped, name)
    inst.initialize()
    inst.slave.doStep(0.0, H)
    inst.set({variable: float("nan")})
    with pytest.raises(FMICallException, match="fmi2DoStep"):
        inst.slave.doStep(H, H)
    assert f"{variable}=nan" in inst.log, inst.log
    inst.slave.freeInstance()


@pytest.mark.parametrize("name", ["DualArmRobot", "TrajectoryGenerator"])
@pytest.mark.parametrize("t, h, expected", [
    (0.5, H, ("0.001", "0.5")),          # not the point where the previous step ended
    (H, 0.0, ("0.001", "h=0.0")),
    (H, -H, ("0.001", "h=-0.001")),
])
def test_wrong_communication_point_fails(unzipped, fmu_paths, name, t, h, expected):
    _need(fmu_paths, name)
    inst = Instance(unzipped, name)
    inst.initialize()
    inst.slave.doStep(0.0, H)
    with pytest.raises(FMICallException, match="fmi2DoStep"):
        inst.slave.doStep(t, h)
    for text in expected:
        assert text in inst.log, inst.log
    inst.slave.freeInstance()


def test_fixed_parameter_rejected_after_initialization(unzipped, fmu_paths):
    _need(fmu_paths, "DualArmRobot")
    inst = Instance(unzipped, "DualArmRobot")
    inst.initialize()
    with pytest.raises(FMICallException):
        inst.set({"m[1]": 2.0})
    assert "m[1]" in inst.log
    inst.slave.freeInstance()


def test_get_and_set_real_in_any_order_and_mix(unzipped, fmu_paths):
    """The glue's planned fast path (inputs only, outputs only) and pythonfmu's path (mixed
    requests, parameters) give the same values; a wrong type still fails."""
    _need(fmu_paths, "DualArmRobot")
    inst = Instance(unzipped, "DualArmRobot")
    vr = {n: v.valueReference for n, v in inst.variables.items()}
    inputs = ["load_mass", "tau_dist[2]", "tau[4]", "tau[1]"]          # not in vr order
    values = [0.75, -0.3, 1.25, -2.5]
    inst.slave.setupExperiment(startTime=0.0)
    inst.slave.enterInitializationMode()
    inst.slave.setReal([vr[n] for n in inputs], values)               # inputs only: fast path
    inst.slave.setReal([vr["tau[2]"], vr["m[1]"]], [0.5, 1.5])        # mixed: pythonfmu's path
    assert inst.slave.getReal([vr[n] for n in inputs]) == values
    inst.slave.exitInitializationMode()
    outs = ["slip_margin[2]", "q[3]", "x_load", "qdd[1]"]
    mixed = inst.slave.getReal([vr["q[3]"], vr["m[1]"], vr["tau[2]"], vr["x_load"]])
    alone = [inst.get([n])[0] for n in ("q[3]", "m[1]", "tau[2]", "x_load")]
    assert mixed == alone and mixed[1:3] == [1.5, 0.5]
    first = inst.get(outs)
    assert first == [inst.get([n])[0] for n in outs]
    inst.slave.doStep(0.0, 1e-3)
    assert inst.get(outs) != first                                    # the buffer is live
    with pytest.raises(FMICallException):
        inst.slave.getReal([vr["n_substeps"]])                        # an Integer
    assert "not of type Real" in inst.log
    inst.slave.freeInstance()


# --- semantics at the start time and per step ---------------------------------------------


def test_start_outputs_and_source_sampling(unzipped, fmu_paths):
    """Plant publishes q0 after initialization; the trajectory after doStep(t, h) publishes
    the reference at the float t + h; the controller publishes tau = 0 until its first step."""
    _need(fmu_paths, "DualArmRobot", "TrajectoryGenerator", "BsmcController")
    from dualarm.trajectory import Reference

    plant = Instance(unzipped, "DualArmRobot")
    plant.initialize()
    assert plant.get(V4("q")) == list(RobotParams().q0)
    plant.free()

    traj = Instance(unzipped, "TrajectoryGenerator")
    traj.initialize({"phi": 0.6})
    ref = Reference(TrajectoryParams(phi=0.6))
    assert traj.get(V4("q_ref")) == ref.evaluate(0.0).q_ref.tolist()
    t = 0.0
    for k in range(3):
        t = k * 0.7
        traj.slave.doStep(t, 0.7)
    assert traj.get(V4("qd_ref")) == ref.evaluate(t + 0.7).qd_ref.tolist()
    traj.free()

    ctrl = Instance(unzipped, "BsmcController")
    ctrl.initialize()
    assert ctrl.get(V4("tau") + V4("s") + ["c1", "c2"]) == [0.0] * 8 + [10.0, 3.0]
    ctrl.set(controller_inputs(0.0))
    ctrl.slave.doStep(0.0, H)
    assert any(v != 0.0 for v in ctrl.get(V4("tau")))
    ctrl.free()
