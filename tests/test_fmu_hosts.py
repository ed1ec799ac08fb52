"""The FMUs as citizens of a host process that loads, runs, frees and loads again (issue 22.1).

fmpy's ``simulate_fmu``, libcosim and Ecos extract an FMU (or an SSP archive) into a temporary
folder and delete it after the run. Every FMU of a build bundles the same tagged packages, so
the second FMU of a build finds them in ``sys.modules`` with their folder gone; before
dualarm_fmi_core.bundle imported every module at once, that second FMU failed with
ModuleNotFoundError (an FMI 3.0 FMU segfaulted the host).

Each host runs a sequence of FMUs of two builds (this session's and a modified copy built
from other sources, "B", whose disturbance has three times the initial load mass) and of both
FMI versions in one process, in an order that returns to FMUs already run. The oracle of each
run is the same FMU (or archive) run alone in a fresh process: the values must be the same
bit for bit. Every host runs in a subprocess, so that a crash fails the test, not the session.
"""

from __future__ import annotations

import ctypes.util
import functools
import json
import shutil
import subprocess
import sys
import textwrap
import zipfile
from pathlib import Path
from xml.etree import ElementTree

import pytest

from conftest import load_build_module, missing_tool

REPO = Path(__file__).resolve().parents[1]
STOP = 0.05          # [s] 50 steps of 1 ms: past the first doStep of every FMU, cheap


@pytest.fixture(scope="module")
def builds(fmu_paths, tmp_path_factory) -> dict:
    """{"A2", "A3", "B2", "B3"}: {model identifier: path}; A is this session's build (FMI 3.0
    built here), B the modified copy (pure math: its tag differs, so it needs no compiler)."""
    root = tmp_path_factory.mktemp("hosts")
    a3 = load_build_module().build_all(root / "a3", fmi=3, me=True)
    src = root / "src"
    shutil.copytree(REPO / "fmu_sources", src / "fmu_sources",
                    ignore=shutil.ignore_patterns("__pycache__", "*.so", "*.c"))
    shutil.copy(REPO / "build_fmus.py", src / "build_fmus.py")
    shutil.copy(REPO / "pythonfmu3_export.py", src / "pythonfmu3_export.py")
    disturbance = src / "fmu_sources" / "dualarm" / "disturbance.py"
    old = "    return p.load_mass_initial\n"
    assert old in disturbance.read_text()
    disturbance.write_text(disturbance.read_text().replace(
        old, "    return 3.0 * p.load_mass_initial\n"))
    p = subprocess.run([sys.executable, str(src / "build_fmus.py"), "--fmi", "all", "--pure",
                        "--no-ssp", "--no-me", "--dest", str(root / "b")],
                       capture_output=True, text=True, timeout=600, cwd=root)
    assert p.returncode == 0, p.stderr
    b2 = {f.stem: f for f in (root / "b").glob("*.fmu")}
    b3 = {f.stem: f for f in (root / "b3").glob("*.fmu")}
    return {"A2": dict(fmu_paths), "A3": a3, "B2": b2, "B3": b3}


def _run(code: str, *args) -> list:
    p = subprocess.run([sys.executable, "-c", code, *map(str, args)], capture_output=True,
                       text=True, timeout=300, cwd=REPO)
    assert p.returncode == 0, f"exit {p.returncode}\n{p.stderr[-3000:]}"
    return json.loads(p.stdout.strip().splitlines()[-1])


def _alone_and_in_turn(code: str, items: list) -> None:
    """Run ``items`` one after another in one process, and each alone in a fresh one."""
    in_turn = _run(code, *items)
    alone = {item: _run(code, item)[0] for item in dict.fromkeys(items)}
    assert len(in_turn) == len(items)
    for item, values in zip(items, in_turn):
        assert values == alone[item], item


# --- fmpy ---------------------------------------------------------------------------------

_FMPY = textwrap.dedent(f"""
    import json, sys
    from fmpy import simulate_fmu
    out = []
    for path in sys.argv[1:]:
        result = simulate_fmu(path, stop_time={STOP}, output_interval=1e-3)
        out.append([[float(v) for v in __import__("numpy").ravel(result[n])]
                    for n in result.dtype.names])
    print(json.dumps(out))
""")


def test_fmpy_simulates_fmus_of_both_builds_and_versions_in_turn(builds):
    """simulate_fmu deletes each FMU's folder after its run; then FMUs of the same build,
    of another build and of the other FMI version, and the first FMU again."""
    a2, a3, b2, b3 = (builds[k] for k in ("A2", "A3", "B2", "B3"))
    items = [a2["DualArmRobot"], a2["BsmcController"], a3["DualArmRobot"],
             b2["DisturbanceSource"], a3["DisturbanceSource"], a2["DualArmRobot"],
             b3["DisturbanceSource"], a3["FnnBsmcController"], a2["TrajectoryGenerator"],
             a3["TrajectoryGenerator"], a2["DisturbanceSource"], b3["DualArmRobot"],
             a3["BsmcController"], a3["DualArmRobot"], a2["FnnBsmcController"]]
    _alone_and_in_turn(_FMPY, items)
    # Each build ran its own code: B's load mass is three times A's before the step at 4 s.
    load_mass = {k: _run(_FMPY, builds[k]["DisturbanceSource"])[0][-1][-1]
                 for k in ("A2", "B2", "A3", "B3")}
    assert load_mass == {"A2": 0.5, "B2": 1.5, "A3": 0.5, "B3": 1.5}


# --- libcosimpy ---------------------------------------------------------------------------

_LIBCOSIM = textwrap.dedent(f"""
    import gc, json, sys
    from libcosimpy.CosimExecution import CosimExecution
    from libcosimpy.CosimLogging import CosimLogLevel, log_output_level
    from libcosimpy.CosimObserver import CosimObserver
    log_output_level(CosimLogLevel.WARNING)
    out = []
    for ssp in sys.argv[1:]:
        execution = CosimExecution.from_ssp_file(ssp)
        observer = CosimObserver.create_last_value()
        execution.add_observer(observer)
        assert execution.simulate_until(int({STOP} * 1e9))
        values = []
        for name in ("plant", "controller", "disturbance"):
            index = execution.slave_index_from_instance_name(name)
            refs = [v.reference for v in execution.slave_variables(index)
                    if int(getattr(v.causality, "value", v.causality)) == 2
                    and int(getattr(v.type, "value", v.type)) == 0]     # Real outputs
            assert refs, name
            values.append(list(observer.last_real_values(index, refs)))
        out.append(values)
        del observer, execution
        gc.collect()
    print(json.dumps(out))
""")


@pytest.fixture(scope="module")
def archives(builds, fmu_dir, tmp_path_factory) -> dict:
    """SSP archives of build A (build_fmus.build_ssp) and a Case 2 BSMC archive of build B."""
    from cosim.robot.system import default_system
    from cosim.engine.ssp import write_ssp

    root = tmp_path_factory.mktemp("archives")
    a = load_build_module().build_ssp(fmu_dir, root / "a")
    b_dir = next(iter(builds["B2"].values())).parent
    b = write_ssp(default_system(2, "bsmc", b_dir), root / "b-case2-bsmc.ssp", 1e-3, STOP)
    return {"A:case1-bsmc": a["case1-bsmc"], "A:case2": a["case2"], "B:case2-bsmc": b}


def test_libcosim_runs_archives_of_both_builds_in_turn(archives):
    pytest.importorskip("libcosimpy")
    items = [archives[k] for k in ("A:case1-bsmc", "B:case2-bsmc", "A:case2",
                                   "A:case1-bsmc", "B:case2-bsmc")]
    _alone_and_in_turn(_LIBCOSIM, items)


# --- ecospy ---------------------------------------------------------------------------------

_ECOS = textwrap.dedent(f"""
    import json, sys
    from ecospy import EcosSimulation
    out = []
    for ssp in sys.argv[1:]:
        sim = EcosSimulation(step_size=1e-3, ssp_path=ssp)
        sim.init(parameter_set="parameters")
        sim.step({round(STOP / 1e-3)})
        out.append([sim.get_real(f"plant::q[{{i}}]") for i in range(1, 5)]
                   + [sim.get_real(f"controller::tau[{{i}}]") for i in range(1, 5)]
                   + [sim.get_real("disturbance::load_mass")])
        sim.terminate()
        sim.free()
    print(json.dumps(out))
""")


def test_ecos_runs_archives_of_both_builds_in_turn(archives):
    """ecospy's Python API (a Python host: no preload needed), two builds' archives in turn."""
    if ctypes.util.find_library("tbb") is None:
        missing_tool("libtbb.so.12 is missing (Debian: apt-get install -y libtbb12)")
    pytest.importorskip("ecospy")
    items = [archives[k] for k in ("A:case1-bsmc", "B:case2-bsmc", "A:case2",
                                   "A:case1-bsmc")]
    _alone_and_in_turn(_ECOS, items)


_ECOS_SETS = textwrap.dedent(f"""
    import json, sys
    from ecospy import EcosSimulation
    out = []
    for parameter_set in (None, "parameters"):
        sim = EcosSimulation(step_size=1e-3, ssp_path=sys.argv[1])
        sim.init(parameter_set=parameter_set)
        sim.step({round(STOP / 1e-3)})
        out.append([sim.get_integer("disturbance::scenario")]
                   + [sim.get_real(f"disturbance::tau_dist[{{i}}]") for i in range(1, 5)]
                   + [sim.get_real(f"plant::q[{{i}}]") for i in range(1, 5)])
        sim.terminate()
        sim.free()
    print(json.dumps(out))
""")


def test_ecos_without_the_parameter_set_runs_the_archives_case(archives):
    """Issue 22.7: Ecos applies no binding unless told the set's name; case1-bsmc.ssp then ran
    Case 2 (the disturbance's default). Its FMUs now declare the bindings as their starts, so
    the run without the set is the run with it, bit for bit, and it is Case 1."""
    if ctypes.util.find_library("tbb") is None:
        missing_tool("libtbb.so.12 is missing (Debian: apt-get install -y libtbb12)")
    pytest.importorskip("ecospy")
    without, with_set = _run(_ECOS_SETS, archives["A:case1-bsmc"])
    assert without == with_set
    assert without[0] == 1 and without[1:5] == [0.0] * 4


# --- what a host reads before it loads anything ------------------------------------------------


def test_no_fmu_declares_that_it_needs_an_execution_tool(builds):
    """needsExecutionTool="false" in every interface element of every FMU, FMI 2.0 and 3.0,
    CS and ME (issue 22.3): the FMUs need a Python runtime, not a separate tool, and PyFMI
    refuses an FMU that says it needs one (docs/other_tools.md)."""
    checked = 0
    for paths in (builds["A2"], builds["A3"]):
        for name, path in paths.items():
            with zipfile.ZipFile(path) as zf:
                root = ElementTree.fromstring(zf.read("modelDescription.xml"))
            kinds = [e for e in root if e.tag in ("CoSimulation", "ModelExchange")]
            assert kinds, name
            for element in kinds:
                assert element.get("needsExecutionTool") == "false", (name, element.tag)
                checked += 1
    assert checked == 11          # five FMI 2.0, five FMI 3.0 CS, the ME plant


_DECLARED = textwrap.dedent("""
    import json, math, sys, tempfile
    from fmpy import extract, read_model_description
    from fmpy.fmi2 import FMU2Slave
    from fmpy.fmi3 import FMU3Slave

    def changed(v, value):
        if v.type in ("Real", "Float64"):
            return value * (1 + 1e-3) if value != 0.0 else 1e-3
        if v.name == "scenario":
            return 1 if value == 2 else 2
        return value          # the other integers and flags choose a variant: kept

    def parse(v):
        text = str(v.start).split()
        kind = {"Boolean": lambda s: s.lower() in ("true", "1"), "Integer": int,
                "Int32": int}.get(v.type, float)
        return [kind(s) for s in text]

    def run(path, change):
        md = read_model_description(path)
        fmi3 = md.fmiVersion.startswith("3")
        folder = extract(path, tempfile.mkdtemp())
        cls = FMU3Slave if fmi3 else FMU2Slave
        s = cls(guid=md.guid, unzipDirectory=folder, instanceName="declared",
                modelIdentifier=md.coSimulation.modelIdentifier)
        s.instantiate()
        setters = ({"Float64": s.setFloat64, "Int32": s.setInt32, "Boolean": s.setBoolean}
                   if fmi3 else {"Real": s.setReal, "Integer": s.setInteger,
                                 "Boolean": s.setBoolean})
        knowns = [v for v in md.modelVariables if v.causality in ("parameter", "input")]
        def set_all(variables):
            for v in variables:
                values = [changed(v, x) for x in parse(v)] if change else parse(v)
                setters[v.type]([v.valueReference], values)
        # FMI allows setting parameters and inputs before and during initialisation:
        # half of them before enterInitializationMode, the rest inside it.
        set_all(knowns[::2])
        if fmi3:
            s.enterInitializationMode(startTime=0.0)
        else:
            s.setupExperiment(startTime=0.0)
            s.enterInitializationMode()
        set_all(knowns[1::2])
        s.exitInitializationMode()
        out = {}
        for v in md.modelVariables:
            if v.causality != "output":
                continue
            n = math.prod(int(d.start) for d in getattr(v, "dimensions", []) or [])
            got = s.getFloat64([v.valueReference], n) if fmi3 else s.getReal([v.valueReference])
            out[v.name] = {"initial": v.initial, "start": None if v.start is None
                           else parse(v), "value": [float(x) for x in got],
                           "variability": v.variability}
        s.terminate()
        s.freeInstance()
        params = {v.name: v.variability for v in md.modelVariables
                  if v.causality == "parameter"}
        return {"outputs": out, "parameters": params}

    print(json.dumps({p: [run(p, False), run(p, True)] for p in sys.argv[1:]}))
""")


@pytest.mark.parametrize("version", ["A2", "A3"])
def test_declarations_match_what_the_fmus_compute(builds, version):
    """Every FMU instantiated with its defaults and with every Real parameter (and the
    scenario) changed, set half before and half during initialisation (both allowed by FMI,
    so both must be accepted): an output whose first value moves with the parameters is
    initial="calculated" with no start; an output declared exact would have to show its
    start in both runs (issue 22.2). Parameters are fixed: the FMUs read them at
    exitInitializationMode only."""
    paths = [p for name, p in builds[version].items() if name != "DualArmRobotME"]
    runs = _run(_DECLARED, *paths)
    for path, (defaults, changed) in runs.items():
        moved = 0
        for name, decl in defaults["outputs"].items():
            assert decl["variability"] == "continuous", (path, name)
            value, other = decl["value"], changed["outputs"][name]["value"]
            if decl["initial"] == "exact":
                assert decl["start"] == value == other, (path, name)
            else:
                assert decl["initial"] in ("calculated", None) and decl["start"] is None
            moved += value != other
        assert moved > 0, path               # the changes reached the outputs
        assert set(defaults["parameters"].values()) == {"fixed"}, path


@functools.cache
def _pint_registry():
    pint = pytest.importorskip("pint")
    registry = pint.UnitRegistry()
    registry.define("fmi_rad = [fmi_angle]")
    return registry


@functools.cache
def _si_exponents(unit: str) -> dict:
    """The SI exponents of a unit string by pint, an oracle independent of the glue's parser;
    rad becomes a base dimension of its own, as FMI counts it (pint's radian is 1)."""
    import re

    registry = _pint_registry()
    text = re.sub(r"\brad\b", "fmi_rad", unit)
    text = re.sub(r"([A-Za-z_]+)(-?\d+)", r"\1**\2", text)
    dims = registry.Quantity(1.0, text).to_base_units().dimensionality
    names = {"[mass]": "kg", "[length]": "m", "[time]": "s", "[current]": "A",
             "[temperature]": "K", "[substance]": "mol", "[luminosity]": "cd",
             "[fmi_angle]": "rad"}
    return {names[d]: int(p) for d, p in dims.items() if p}


@pytest.mark.parametrize("version", ["A2", "A3"])
def test_every_real_carries_its_unit_defined_in_si_base_units(builds, version):
    """Issue 22.8: a Real/Float64 whose description ends in a unit has ``unit=`` that unit,
    defined in UnitDefinitions with the SI exponents pint computes; a description that lists
    several units (z_scale) has none. The FMI 2.0 and 3.0 FMUs define the same units."""
    from fmpy import read_model_description
    from fmpy.validation import validate_fmu

    checked = 0
    for name, path in builds[version].items():
        md = read_model_description(str(path))
        defined = {u.name: {k: int(getattr(u.baseUnit, k)) for k in
                            ("kg", "m", "s", "A", "K", "mol", "cd", "rad")
                            if u.baseUnit is not None and getattr(u.baseUnit, k)}
                   for u in md.unitDefinitions}
        assert defined, name
        for v in md.modelVariables:
            if v.type not in ("Real", "Float64") or v.causality == "independent":
                continue
            bracket = v.description.rpartition("[")[2].rstrip("]")
            if "," in bracket:
                assert v.unit is None, (name, v.name)
                continue
            assert v.unit == bracket, (name, v.name, v.unit)
            assert defined[v.unit] == _si_exponents(v.unit), (name, v.unit)
            checked += 1
        assert validate_fmu(str(path)) == [], name
    assert checked > 100


@pytest.mark.parametrize("version", ["A2", "A3"])
def test_fmutool_finds_the_model_descriptions_conformant(builds, version):
    """fmu_manipulation_toolbox (formerly fmutool) checks each modelDescription.xml against
    the FMI XSDs and its semantic rules (docs/other_tools.md)."""
    fmutool = shutil.which("fmutool", path=str(Path(sys.executable).parent))
    if fmutool is None:
        pytest.skip("fmutool is not installed (pip install fmu_manipulation_toolbox==2.0)")
    for name, path in builds[version].items():
        p = subprocess.run([fmutool, "-input", str(path), "-check"], capture_output=True,
                           text=True, timeout=120)
        log = p.stdout + p.stderr
        assert p.returncode == 0 and "No semantic error" in log, (name, log[-2000:])
        assert "seems to be compliant" in log and "ERROR" not in log, (name, log[-2000:])


@pytest.mark.parametrize("version, starts, given", [
    ("A2", {"m[1]": "1.3", "n_substeps": "2", "paper_literal": "true"},
     {"m[1]": 1.3, "n_substeps": 2, "paper_literal": True}),
    ("A3", {"m": "1.3 1.0 1.2 0.8", "n_substeps": "2", "paper_literal": "true"},
     {"m": [1.3, 1.0, 1.2, 0.8], "n_substeps": 2, "paper_literal": True}),
])
def test_an_fmu_runs_with_the_starts_its_model_description_declares(builds, tmp_path,
                                                                     version, starts, given):
    """The plant with edited start values in its modelDescription.xml (as build_ssp writes
    the bindings) runs as the unedited plant with those values set by the host. The host
    extracts the whole FMU, as the SSP hosts do (fmpy's simulate_fmu extracts only resources/
    and binaries/ from an archive; given a folder, it runs that)."""
    src = builds[version]["DualArmRobot"]
    edited = tmp_path / "DualArmRobot.fmu"
    with zipfile.ZipFile(src) as zin, zipfile.ZipFile(edited, "w") as zout:
        for info in zin.infolist():
            data = zin.read(info)
            if info.filename == "modelDescription.xml":
                root = ElementTree.fromstring(data)
                for var in root.iter():
                    if var.get("causality") == "parameter" and var.get("name") in starts:
                        target = var if var.get("start") is not None else next(iter(var))
                        target.set("start", starts[var.get("name")])
                data = ElementTree.tostring(root, encoding="UTF-8", xml_declaration=True)
            zout.writestr(info, data)
    with zipfile.ZipFile(edited) as zf:
        zf.extractall(tmp_path / "edited")
    code = textwrap.dedent(f"""
        import json, sys
        from fmpy import simulate_fmu
        given = json.loads(sys.argv[3])
        torque = {{"tau[1]": 0.5}} if sys.argv[4] == "2" else {{"tau": [0.5, 0.0, 0.0, 0.0]}}
        kw = dict(stop_time={STOP}, output_interval=1e-3, start_values=torque)
        a = simulate_fmu(sys.argv[1], **kw)
        b = simulate_fmu(sys.argv[2], **dict(kw, start_values=dict(kw["start_values"], **given)))
        c = simulate_fmu(sys.argv[2], **kw)
        def rows(r):
            return [[float(v) for v in __import__("numpy").ravel(r[n])] for n in r.dtype.names]
        print(json.dumps([rows(a) == rows(b), rows(a) == rows(c)]))
    """)
    same_as_set, same_as_default = _run(code, tmp_path / "edited", src, json.dumps(given),
                                        version[1])
    assert same_as_set and not same_as_default


# --- the outputs a host reads in Initialization Mode (issue 22.7's cause) ----------------------

_INIT_MODE = textwrap.dedent("""
    import json, sys
    from fmpy import extract, read_model_description
    from fmpy.fmi2 import FMU2Slave
    path, when = sys.argv[1], sys.argv[2]
    md = read_model_description(path)
    vr = {v.name: v.valueReference for v in md.modelVariables}
    fmu = FMU2Slave(guid=md.guid, unzipDirectory=extract(path),
                    modelIdentifier=md.coSimulation.modelIdentifier, instanceName="d")
    fmu.instantiate()
    fmu.setupExperiment(startTime=3.5)
    if when == "before":
        fmu.setInteger([vr["scenario"]], [1])
    fmu.enterInitializationMode()
    if when == "during":                    # as Ecos applies the bindings
        fmu.setInteger([vr["scenario"]], [1])
    tau = fmu.getReal([vr[f"tau_dist[{j}]"] for j in range(1, 5)])
    fmu.exitInitializationMode()
    fmu.terminate()
    fmu.freeInstance()
    print(json.dumps(tau))
""")


@pytest.mark.parametrize("when", ["none", "before", "during"])
def test_outputs_in_initialization_mode_follow_the_parameters_and_the_start_time(fmu_paths,
                                                                                 when):
    """A host reads the calculated outputs in Initialization Mode and passes them on (cosim's
    master and Ecos set the plant's inputs from them before exitInitializationMode). They were
    the defaults' at t = 0 from instantiation: a Case 1 system's plant took its first qdd from
    Case 2's disturbance torque (4.5 rad/s2 on joint 1 instead of 0). Oracle: the disturbance
    model at the start time 3.5 s, Case 2 (the default) or Case 1 (scenario set before or in
    Initialization Mode)."""
    from dualarm.disturbance import DisturbanceSource
    from dualarm.params import DisturbanceParams

    tau = _run(_INIT_MODE, fmu_paths["DisturbanceSource"], when)
    case = 2 if when == "none" else 1
    expected, _ = DisturbanceSource(DisturbanceParams(scenario=case)).evaluate(3.5)
    assert tau == [float(v) for v in expected]
    if case == 2:
        assert tau != [float(v) for v in DisturbanceSource(DisturbanceParams()).evaluate(0.0)[0]]
    else:
        assert tau == [0.0] * 4


def test_case1_plant_starts_from_no_torque(fmu_dir):
    """The master's Case 1 run: row 0's qdd is the plant's forward dynamics at q0, qd = 0 with
    the torques of row 0, which are all zero in Case 1 (no disturbance; the controller has not
    acted yet), so qdd = 0 (it was Case 2's disturbance response before the fix above)."""
    from cosim.engine.master import simulate
    from cosim.robot.system import default_system

    r = simulate(default_system(1, "fnn-bsmc", fmu_dir), 0.002, 1e-3)
    row = dict(zip(r.columns, r.data[0]))
    torques = [row[f"controller.tau[{j}]"] for j in range(1, 5)] + \
        [row[f"disturbance.tau_dist[{j}]"] for j in range(1, 5)]
    assert torques == [0.0] * 8
    assert [row[f"plant.qd[{j}]"] for j in range(1, 5)] == [0.0] * 4
    assert [row[f"plant.qdd[{j}]"] for j in range(1, 5)] == [0.0] * 4
