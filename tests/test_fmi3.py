"""The FMI 3.0 FMUs (build_fmus.py --fmi 3, docs/fmi3.md): built from the one interface
definition, clean under fmpy's validation, self-contained, and running in fmpy's FMU3Slave.

The FMUs are built once per session into a temporary folder (the fixture is here, not in
conftest, so that only these tests pay for the build). The FMUs run in subprocesses: a
pythonfmu3 FMU runs its Python code in the host's interpreter.
"""

from __future__ import annotations

import json
import re
import subprocess
import sys
import textwrap
import zipfile
from pathlib import Path

import pytest
from fmpy import read_model_description
from fmpy.validation import validate_fmu

from conftest import load_build_module
from dualarm.interface import FMUS, by_model_identifier
from dualarm.params import flat_variables

REPO = Path(__file__).resolve().parents[1]
NAMES = [f.model_identifier for f in FMUS]


@pytest.fixture(scope="session")
def fmi3_paths(tmp_path_factory) -> dict:
    """{model identifier: path} of the five FMI 3.0 FMUs, built once per session."""
    return load_build_module().build_all(tmp_path_factory.mktemp("fmus3"), fmi=3)


@pytest.fixture(scope="session")
def fmi3_dir(fmi3_paths) -> Path:
    return next(iter(fmi3_paths.values())).parent


# --- the archives ---------------------------------------------------------------------------


@pytest.mark.parametrize("name", NAMES)
def test_validate_fmu_clean(fmi3_paths, name):
    assert validate_fmu(str(fmi3_paths[name])) == []


@pytest.mark.parametrize("name", NAMES)
def test_zip_layout_is_self_contained_and_tagged(fmi3_paths, name):
    tag = load_build_module().source_tag()
    script = by_model_identifier(name).script.replace(".py", f"3_{tag}.py")
    with zipfile.ZipFile(fmi3_paths[name]) as zf:
        files = set(zf.namelist())
        text = zf.read(f"resources/{script}").decode()
    for required in (f"binaries/x86_64-linux/{name}.so", f"resources/{script}",
                     f"resources/{by_model_identifier(name).script}",
                     "resources/pythonfmu3/fmi3slave.py",
                     f"resources/dualarm_{tag}/interface.py",
                     f"resources/dualarm_fmi3_{tag}/slave.py",
                     f"resources/dualarm_fmi_core_{tag}/core.py",        # shared with FMI 2.0
                     f"resources/dualarm_fmi_core_{tag}/controller.py",
                     f"resources/dualarm_fmi_core_{tag}/state_codec.py"):
        assert required in files, required
    assert not [f for f in files if f.startswith(("resources/dualarm/", "resources/dualarm_fmi/",
                                                  "resources/dualarm_fmi_core/",
                                                  f"resources/dualarm_fmi_{tag}",
                                                  "resources/pythonfmu/"))]
    assert not re.search(r"^\s*(from|import)\s+dualarm(_fmi)?\b(?!_)", text, re.MULTILINE)
    assert re.search(r"^class \w+\(.*\bFmi3Slave\):", text, re.MULTILINE)


def _md(fmi3_paths, name):
    return read_model_description(str(fmi3_paths[name]))


@pytest.mark.parametrize("name", NAMES)
def test_variables_are_arrays_of_the_interface(fmi3_paths, name):
    """Ports of size n are arrays of dimension n, scalars scalars, in the interface's order;
    every Float64 has its unit, and the description as in FMI 2.0."""
    d, md = by_model_identifier(name), _md(fmi3_paths, name)
    assert md.fmiVersion == "3.0" and md.coSimulation is not None
    units = {u.name for u in md.unitDefinitions}
    for causality, ports in (("input", d.inputs), ("output", d.outputs)):
        variables = [v for v in md.modelVariables if v.causality == causality]
        assert [v.name for v in variables] == [p.name for p in ports]
        for v, p in zip(variables, ports):
            assert v.type == "Float64"
            assert [int(x.start) for x in v.dimensions] == ([] if p.size is None else [p.size])
            assert v.unit == p.unit and v.unit in units
            assert v.description == p.text
    flat = [f for f in flat_variables(d.parameters()) if f.name not in d.exclude] \
        if d.parameters else []
    bases = list(dict.fromkeys(re.sub(r"\[\d+\]$", "", f.name) for f in flat))
    bases += [e.name for e in d.extra]
    params = {v.name: v for v in md.modelVariables if v.causality == "parameter"}
    assert list(params) == bases
    kinds = {f.name: f.kind for f in flat} | {e.name: e.kind for e in d.extra}
    for base, v in params.items():
        kind = kinds.get(base) or kinds[f"{base}[1]"]
        assert v.type == {float: "Float64", int: "Int32", bool: "Boolean"}[kind], base
        assert v.variability == "fixed"


@pytest.mark.parametrize("name", [n for n in NAMES if by_model_identifier(n).parameters])
def test_parameter_start_values_are_the_exact_defaults(fmi3_paths, name):
    d = by_model_identifier(name)
    with zipfile.ZipFile(fmi3_paths[name]) as zf:
        xml = zf.read("modelDescription.xml").decode()
    starts = {m.group(1): m.group(2) for m in
              re.finditer(r'<Float64 name="([^"]+)"[^>]*?start="([^"]*)"', xml)}
    for f in flat_variables(d.parameters()):
        if f.name in d.exclude or f.kind is not float:
            continue
        m = re.fullmatch(r"(.+)\[(\d+)\]", f.name)
        text = starts[m.group(1)].split()[int(m.group(2)) - 1] if m else starts[f.name]
        assert float(text) == f.default, f.name


# --- running in fmpy -----------------------------------------------------------------------

_RUN = textwrap.dedent("""
    import json, math, sys, tempfile
    from fmpy import extract, read_model_description
    from fmpy.fmi3 import FMU3Slave
    path, steps = sys.argv[1], int(sys.argv[2])
    md = read_model_description(path)
    s = FMU3Slave(guid=md.guid, unzipDirectory=extract(path, tempfile.mkdtemp()),
                  modelIdentifier=md.coSimulation.modelIdentifier, instanceName="x")
    log = []
    s.instantiate(loggingOn=True, logMessage=lambda e, st, c, m: log.append(m.decode()))
    var = {v.name: v for v in md.modelVariables}
    if "tau" in var and var["tau"].causality == "input":
        s.setFloat64([var["tau"].valueReference], [1.0, -0.5, 0.5, 0.2])
    s.enterInitializationMode(startTime=0.0)
    s.exitInitializationMode()
    outs = [v for v in md.modelVariables if v.causality == "output"]
    n = sum(int(v.dimensions[0].start) if v.dimensions else 1 for v in outs)
    first = s.getFloat64([v.valueReference for v in outs], n)
    for k in range(steps):
        s.doStep(k * 1e-3, 1e-3)
    last = s.getFloat64([v.valueReference for v in outs], n)
    s.terminate()
    s.freeInstance()
    print(json.dumps({"first": first, "last": last, "log": log,
                      "modules": sorted(m for m in sys.modules if m.startswith("dualarm"))}))
""")


def run_fmu(path: Path, cwd: Path, steps: int = 200) -> dict:
    p = subprocess.run([sys.executable, "-c", _RUN, str(path), str(steps)], cwd=cwd,
                       capture_output=True, text=True, timeout=120)
    assert p.returncode == 0, p.stderr
    return json.loads(p.stdout.strip().splitlines()[-1])


@pytest.mark.parametrize("name", NAMES)
def test_instantiates_and_steps_in_fmpy(fmi3_paths, name, tmp_path):
    out = run_fmu(fmi3_paths[name], tmp_path)
    assert all(map(lambda v: v == v and abs(v) < 1e300, out["last"]))
    assert "dualarm" not in out["modules"]          # its own tagged copy only


def test_plant_moves_under_torque(fmi3_paths, tmp_path):
    """The plant, stepped 200 ms with a held torque: q leaves q0 (q is the first output)."""
    out = run_fmu(fmi3_paths["DualArmRobot"], tmp_path)
    assert out["first"][:4] != out["last"][:4]
    assert out["log"] == []


# --- the master: FMI 3.0 systems and mixed systems ------------------------------------------

from cosim.robot.system import default_system  # noqa: E402
from cosim.engine.master import simulate  # noqa: E402
from cosim.engine.system import model_info  # noqa: E402


@pytest.mark.parametrize("name", NAMES)
def test_model_info_shows_arrays_as_fmi2_scalar_names(fmi3_paths, fmu_paths, name):
    """q of dimension 4 is q[1]..q[4] (the array's value reference, element 0..3): the names
    of every causality are those of the FMI 2.0 FMU, in the same order."""
    info3, info2 = model_info(fmi3_paths[name]), model_info(fmu_paths[name])
    assert info3.fmi_version == "3.0" and info2.fmi_version == "2.0"
    for causality in ("input", "output", "parameter"):
        assert info3.names(causality) == info2.names(causality), causality
    for n, v2 in info2.variables.items():
        v3 = info3.variables[n]
        assert (v3.type, v3.causality) == (v2.type, v2.causality), n
        assert (v3.start is None) == (v2.start is None), n     # outputs: calculated, no start
        if v2.type == "Real" and v2.start is not None:
            assert float(v3.start) == float(v2.start), n
    if name == "DualArmRobot":
        q = [info3.variables[f"q[{i}]"] for i in range(1, 5)]
        assert len({v.valueReference for v in q}) == 1
        assert [v.index for v in q] == [0, 1, 2, 3] and q[0].size == 4
        assert info3.variables["x_load"].index is None


def _pair(fmu_dir, fmi3_dir, case=2, controller="fnn-bsmc", overrides=None, stop=1.0,
          algorithm="gauss-seidel", mixed=False):
    s2 = default_system(case, controller, fmu_dir, overrides)
    if mixed:       # the FMI 3.0 controller in the FMI 2.0 system
        ctrl = fmi3_dir / by_model_identifier(
            {"fnn-bsmc": "FnnBsmcController", "bsmc": "BsmcController"}[controller]).file
        s3 = default_system(case, ctrl, fmu_dir, overrides)
    else:
        s3 = default_system(case, controller, fmi3_dir, overrides, fmi=3)
    return (simulate(s2, stop, 1e-3, algorithm=algorithm),
            simulate(s3, stop, 1e-3, algorithm=algorithm))


def _assert_identical(r2, r3):
    assert r2.status == r3.status == "ok"
    assert r2.columns == r3.columns
    assert r2.data.shape == r3.data.shape
    diff = r2.data != r3.data
    assert not diff.any(), f"first difference in {r2.columns[diff.any(axis=0).argmax()]}"


@pytest.mark.parametrize("algorithm", ["gauss-seidel", "jacobi"])
@pytest.mark.parametrize("controller", ["fnn-bsmc", "bsmc"])
@pytest.mark.parametrize("case", [1, 2])
def test_fmi3_system_equals_fmi2_bit_for_bit(fmu_dir, fmi3_dir, case, controller, algorithm):
    _assert_identical(*_pair(fmu_dir, fmi3_dir, case, controller, algorithm=algorithm))


def test_overrides_of_array_elements_reach_the_fmi3_fmus(fmu_dir, fmi3_dir):
    """plant.m[1] sets element 0 of the array m, the other elements keep their starts."""
    overrides = {"plant.m[1]": 1.3, "plant.b[3]": 0.25, "controller.gamma": 3.0,
                 "plant.n_substeps": 2, "controller.fuzzy": False, "*.t_grasp": 1.5}
    r2, r3 = _pair(fmu_dir, fmi3_dir, overrides=overrides, stop=2.0)
    _assert_identical(r2, r3)
    plain, _ = _pair(fmu_dir, fmi3_dir, stop=2.0)
    assert (plain["plant.q[1]"] != r3["plant.q[1]"]).any()


@pytest.mark.parametrize("controller", ["fnn-bsmc", "bsmc"])
def test_mixed_system_fmi3_controller_in_fmi2_system(fmu_dir, fmi3_dir, controller):
    _assert_identical(*_pair(fmu_dir, fmi3_dir, controller=controller, mixed=True,
                             algorithm="jacobi" if controller == "bsmc" else "gauss-seidel"))


def test_default_system_fmi_keyword(fmi3_dir, tmp_path, monkeypatch):
    from cosim.engine.errors import ConfigurationError, MissingFmuError
    monkeypatch.chdir(tmp_path)
    with pytest.raises(MissingFmuError, match="build/fmus3"):
        default_system(2, fmi=3)
    with pytest.raises(ConfigurationError, match="fmi=4 is invalid"):
        default_system(2, fmi=4)
    system = default_system(2, fmu_dir=fmi3_dir, fmi=3)
    assert {model_info(i.fmu).fmi_version for i in system.instances} == {"3.0"}


@pytest.mark.slow
def test_fmi3_case2_8s_equals_fmi2(fmu_dir, fmi3_dir):
    r2, r3 = _pair(fmu_dir, fmi3_dir, stop=8.0)
    _assert_identical(r2, r3)


# --- bad inputs behave as in FMI 2.0 --------------------------------------------------------

from cosim.engine.errors import ConfigurationError, CosimError  # noqa: E402


@pytest.mark.parametrize("overrides, stop, phase", [
    ({"plant.m[1]": -1}, 0.1, "initialization"),          # a rejected parameter
    ({"controller.n_neurons": 0}, 0.1, "initialization"),
    ({"plant.max_joint_speed": 0.05}, 0.5, "step"),       # a failing doStep
])
def test_failures_read_as_in_fmi2(fmu_dir, fmi3_dir, overrides, stop, phase):
    errors = []
    for fmi, folder in ((2, fmu_dir), (3, fmi3_dir)):
        with pytest.raises(CosimError) as info:
            simulate(default_system(2, "fnn-bsmc", folder, overrides, fmi=fmi), stop, 1e-3)
        errors.append(info.value)
    e2, e3 = errors
    assert str(e3) == str(e2) and e3.phase == e2.phase == phase
    assert "\n" not in str(e3) and e3.instance in str(e3)
    assert e3.result.data.shape == e2.result.data.shape


_FAIL_TEN_TIMES = textwrap.dedent("""
    import gc, sys, tempfile
    from fmpy import extract, read_model_description
    from fmpy.fmi3 import FMU3Slave
    path = sys.argv[1]
    md = read_model_description(path)
    folder = extract(path, tempfile.mkdtemp())
    var = {v.name: v for v in md.modelVariables}
    failures = 0
    for i in range(10):
        s = FMU3Slave(guid=md.guid, unzipDirectory=folder, instanceName=f"x{i}",
                      modelIdentifier=md.coSimulation.modelIdentifier)
        s.instantiate(loggingOn=True, logMessage=lambda e, st, c, m: None)
        if i % 2:
            s.setFloat64([var["m"].valueReference], [-1.0, 1.0, 1.0, 1.0])
        s.enterInitializationMode(startTime=0.0)
        try:
            s.exitInitializationMode()
            s.doStep(0.5, 1e-3)         # not the expected communication point
        except Exception:
            failures += 1
        if i % 3 == 0:
            try:
                s.reset()
            except Exception:
                pass
        s.freeInstance()
        gc.collect()
    print("ok", failures)
""")


def test_failing_calls_do_not_crash_the_host(fmi3_paths, tmp_path):
    """pythonfmu3 0.3.4 over-releases the class, the instance and the log queue on every
    failed call, like pythonfmu 0.7 (dualarm_fmi3.workarounds): without the pre-payment this
    script segfaults (exit -11) at a later garbage collection."""
    p = subprocess.run([sys.executable, "-c", _FAIL_TEN_TIMES,
                        str(fmi3_paths["DualArmRobot"])], cwd=tmp_path, capture_output=True,
                       text=True, timeout=120)
    assert p.returncode == 0, (p.returncode, p.stderr[-2000:])
    assert p.stdout.split() == ["ok", "10"]


def test_libcosim_refuses_fmi3(fmu_dir, fmi3_dir):
    pytest.importorskip("libcosimpy")
    from cosim.engine import libcosim as libcosim_engine
    ctrl = fmi3_dir / by_model_identifier("FnnBsmcController").file
    with pytest.raises(ConfigurationError, match=r"FMI 2.0 FMUs only: controller is FMI 3.0"):
        libcosim_engine.simulate(default_system(2, ctrl, fmu_dir), 0.1, 1e-3)


_STATE = textwrap.dedent("""
    import json, sys, tempfile
    from fmpy import extract, read_model_description
    from fmpy.fmi3 import FMU3Slave
    path = sys.argv[1]
    md = read_model_description(path)
    s = FMU3Slave(guid=md.guid, unzipDirectory=extract(path, tempfile.mkdtemp()),
                  modelIdentifier=md.coSimulation.modelIdentifier, instanceName="c")
    s.instantiate()
    s.enterInitializationMode(startTime=0.0)
    s.exitInitializationMode()
    var = {v.name: v for v in md.modelVariables}
    s.setFloat64([var["q"].valueReference], [0.1, 0.2, 0.3, 0.4])
    for k in range(10):
        s.doStep(k * 1e-3, 1e-3)
    state = s.getFMUState()
    data = s.serializeFMUState(state)
    def rest():
        for k in range(10, 20):
            s.doStep(k * 1e-3, 1e-3)
        return s.getFloat64([var["tau"].valueReference], 4)
    first = rest()
    s.setFMUState(state)
    again = rest()
    restored = s.deserializeFMUState(data)
    s.setFMUState(restored)
    print(json.dumps([first, again, rest()]))
""")


def test_fmu_state_get_set_and_serialize(fmi3_paths, tmp_path):
    p = subprocess.run([sys.executable, "-c", _STATE, str(fmi3_paths["FnnBsmcController"])],
                       cwd=tmp_path, capture_output=True, text=True, timeout=120)
    assert p.returncode == 0, p.stderr
    first, again, restored = json.loads(p.stdout.strip().splitlines()[-1])
    assert first == again == restored


def test_command_line_fmi3_run_equals_fmi2_byte_for_byte(fmu_dir, fmi3_dir, tmp_path):
    import json
    import subprocess
    import sys
    for fmi, folder in ((2, fmu_dir), (3, fmi3_dir)):
        p = subprocess.run([sys.executable, "-m", "cosim", "run", "--fmi", str(fmi),
                            "--fmu-dir", str(folder), "--stop-time", "0.5", "--no-plots",
                            "--quiet", "--out", f"out{fmi}"], cwd=tmp_path,
                           capture_output=True, text=True, timeout=120)
        assert p.returncode == 0, p.stderr
        assert json.loads((tmp_path / f"out{fmi}" / "metrics.json").read_text())["fmi"] == fmi
    assert (tmp_path / "out2" / "result.csv").read_bytes() == \
        (tmp_path / "out3" / "result.csv").read_bytes()


def test_variable_table_covers_both_versions(fmu_paths, fmi3_paths):
    """docs/fmus.md's generator: the FMI 2.0 scalars, then the FMI 3.0 arrays."""
    text = load_build_module().variable_table(fmu_paths, fmi3_paths)
    fmi2, _, fmi3 = text.partition("\n# FMI 3.0\n")
    assert "| `tau[1]` | Real | 0.0 | joint torque tau [N m] |" in fmi2
    assert "| `tau` | Float64[4] | 0.0 0.0 0.0 0.0 | joint torque tau [N m] |" in fmi3
    for name in NAMES:
        assert f"## {name}.fmu\n" in fmi2 and f"## {name}.fmu (FMI 3.0)\n" in fmi3


# --- a start time other than 0 (issue 22.4) --------------------------------------------------

_FROM_T0 = textwrap.dedent("""
    import json, sys
    import numpy as np
    from fmpy import simulate_fmu
    kw = dict(start_time=float(sys.argv[3]), stop_time=float(sys.argv[3]) + 0.5,
              output_interval=1e-3)
    r2, r3 = simulate_fmu(sys.argv[1], **kw), simulate_fmu(sys.argv[2], **kw)
    cols3 = {}
    for n in r3.dtype.names:     # FMI 3.0 arrays as the FMI 2.0 scalar names
        v = np.asarray(r3[n], float)
        cols3.update({f"{n}[{i + 1}]": v[:, i] for i in range(v.shape[1])} if v.ndim == 2
                     else {n: v})
    print(json.dumps({n: [np.asarray(r2[n], float).tolist(), cols3[n].tolist()]
                      for n in r2.dtype.names}))
""")


def _export_library_or_skip():
    export = load_build_module()._fmi3_export_library()
    if export is None:
        from conftest import missing_tool
        missing_tool("pythonfmu3's export library cannot be rebuilt here (cmake or a C++ "
                     "compiler is missing): the FMI 3.0 FMUs start at t = 0 only")


@pytest.mark.parametrize("name", NAMES)
def test_fmpy_runs_each_fmu_from_start_time_1_as_fmi2(fmi3_paths, fmu_paths, name, tmp_path):
    """fmpy's simulate_fmu from t0 = 1 s: every output of the FMI 3.0 FMU equals the FMI 2.0
    FMU's on every row, bit for bit (the same math and the same calls; pythonfmu3's own binary
    failed the first doStep). The disturbance's first row is the scenario at 1 s (its model,
    DisturbanceSource.evaluate(1.0)), not at 0 s: the FMU learnt its start time."""
    _export_library_or_skip()
    p = subprocess.run([sys.executable, "-c", _FROM_T0, str(fmu_paths[name]),
                        str(fmi3_paths[name]), "1.0"], cwd=tmp_path, capture_output=True,
                       text=True, timeout=300)
    assert p.returncode == 0, p.stderr[-3000:]
    rows = json.loads(p.stdout.strip().splitlines()[-1])
    assert rows["time"][0][0] == 1.0 and len(rows["time"][0]) == 501
    for n, (two, three) in rows.items():
        assert two == three, n
    if name == "DisturbanceSource":
        from dualarm.disturbance import DisturbanceSource
        from dualarm.params import DisturbanceParams
        source = DisturbanceSource(DisturbanceParams())        # the FMU's default, scenario 2
        tau_1, _ = source.evaluate(1.0)
        tau_0, _ = source.evaluate(0.0)
        first = [rows[f"tau_dist[{j}]"][1][0] for j in range(1, 5)]
        assert first == [float(v) for v in tau_1] and first != [float(v) for v in tau_0]


@pytest.mark.parametrize("case", [1, 2])
def test_master_runs_an_fmi3_system_from_start_time_1_as_fmi2(fmu_dir, fmi3_dir, case):
    """cosim's master from t0 = 1 s (simulate's start_time): the FMI 3.0 system equals the FMI
    2.0 system bit for bit, its first row at 1 s."""
    _export_library_or_skip()
    runs = [simulate(default_system(case, "fnn-bsmc", d, fmi=v), 0.3, 1e-3, start_time=1.0)
            for d, v in ((fmu_dir, 2), (fmi3_dir, 3))]
    _assert_identical(*runs)
    assert runs[0].data[0, 0] == 1.0
