"""Any system from SSP 1.0 (cosim.engine.ssp_reader, cosim.run_ssp, python -m cosim run --ssp).

Oracles:
- the project's four archives against ``python -m cosim run --case C --controller X`` (the
  system they were written from), result.csv byte for byte, Jacobi and Gauss-Seidel;
- systems of FMUs this project did not write (tests/foreign/, archives written by hand in
  tests/ssp_foreign.py: Boolean and Integer connections, linear transformations, parameters
  inline and in .ssv files) against libcosim's run of the same archive, every column bit for
  bit (Jacobi on libcosim's clock makes the same FMI calls with the same arguments);
- the SSP 1.0 rules worked by hand: a unit conversion (m -> mm by the ends' units) against the
  same connection written as a linear transformation, a prefixed system binding against the
  same values bound inline, the Gauss-Seidel order a ModelStructure declaration gives.
"""

from __future__ import annotations

import json
import re
import signal
import subprocess
import sys
import zipfile
from pathlib import Path

import numpy as np
import pytest

import cosim
from cosim.engine import ssp as writer
from cosim.engine import ssp_reader
from cosim.engine.errors import ConfigurationError
from cosim.engine.system import Connection, System
from cosim.robot.system import default_system

sys.path.insert(0, str(Path(__file__).parent))
import ssp_foreign as foreign  # noqa: E402
from test_ecos import CSV_TOL, ecos  # noqa: E402,F401 (the Ecos fixture: skips without it)

REPO = Path(__file__).resolve().parents[1]
ARCHIVES = {"case1": (1, "fnn-bsmc"), "case2": (2, "fnn-bsmc"), "case1-bsmc": (1, "bsmc"),
            "case2-bsmc": (2, "bsmc")}
#: Past the grasp at 2 s, as tests/test_libcosim.py.
STOP = 2.3
DUAL_ARM_ORDER = ["controller", "plant"]
COLUMNS = ["tank.level", "tank.overflows", "tank.full", "pump.pump_flow", "pump.open_drain",
           "pump.pump_mode"]


@pytest.fixture(scope="module")
def archives(fmu_dir, tmp_path_factory) -> dict:
    import build_fmus  # loaded by conftest's fmu_paths fixture (sys.modules)
    return build_fmus.build_ssp(fmu_dir, tmp_path_factory.mktemp("ssp"))


@pytest.fixture(scope="module")
def fmus(tmp_path_factory) -> dict:
    from pythonfmu import FmuBuilder
    dest = tmp_path_factory.mktemp("foreign")
    return {name: Path(FmuBuilder.build_FMU(foreign.FOREIGN / f"ssptest_{name}.py", dest=dest))
            for name in ("tank", "pump")}


@pytest.fixture(scope="module")
def pump3(tmp_path_factory) -> Path:
    """The pump as an FMI 3.0 FMU (pythonfmu3)."""
    from pythonfmu3 import FmuBuilder
    dest = tmp_path_factory.mktemp("foreign3")
    return Path(FmuBuilder.build_FMU(foreign.FOREIGN / "ssptest_pump3.py", dest=dest))


def test_reader_and_writer_use_the_same_namespaces():
    assert (ssp_reader.NS["ssd"], ssp_reader.NS["ssc"], ssp_reader.NS["ssv"],
            ssp_reader.NS["osp"]) == (writer.NS_SSD, writer.NS_SSC, writer.NS_SSV, writer.NS_OSP)
    assert ssp_reader.SSD_NAME == writer.SSD_NAME
    assert ssp_reader.OSP_ANNOTATION == writer.OSP_ANNOTATION


# --- the project's own archives ----------------------------------------------------------------
def test_from_ssp_is_the_system_it_was_written_from(archives, fmu_dir):
    for stem, (case, controller) in ARCHIVES.items():
        read = System.from_ssp(archives[stem], order=DUAL_ARM_ORDER)
        made = default_system(case, controller, fmu_dir)
        assert [i.name for i in read.instances] == [i.name for i in made.instances]
        assert [Path(i.fmu).name for i in read.instances] == \
            [Path(i.fmu).name for i in made.instances]
        assert [dict(i.parameters) for i in read.instances] == \
            [dict(i.parameters) for i in made.instances]
        assert read.connections == made.connections
        assert read.step_order == made.step_order


@pytest.mark.parametrize("algorithm", ["jacobi", "gauss-seidel"])
@pytest.mark.parametrize("stem", list(ARCHIVES))
def test_round_trip_equals_the_case_run_byte_for_byte(archives, fmu_dir, tmp_path, stem,
                                                      algorithm):
    # No --order: the plant declares q and qd independent of its inputs (ModelStructure), which
    # breaks the loop there, so the order is the --case runs' without being told.
    case, controller = ARCHIVES[stem]
    clock = {"case2": "libcosim", "case1": "accumulate"}.get(stem, "step-count")  # each once
    cosim.run_ssp(archives[stem], stop_time=STOP, algorithm=algorithm, clock=clock,
                  out=tmp_path / "ssp", plots=False)
    cosim.run(case, controller, stop_time=STOP, algorithm=algorithm, clock=clock,
              fmu_dir=fmu_dir, out=tmp_path / "case", plots=False)
    ssp_csv = (tmp_path / "ssp" / "result.csv").read_bytes()
    assert ssp_csv == (tmp_path / "case" / "result.csv").read_bytes()
    metrics = json.loads((tmp_path / "ssp" / "metrics.json").read_text())
    assert metrics["ssp"] == str(archives[stem])
    assert metrics["order"] == (["controller", "plant", "trajectory", "disturbance"]
                                if algorithm == "gauss-seidel" else None)
    assert metrics["case"] == case and metrics["status"] == "ok"
    assert "max_abs_error" in metrics       # the dual-arm system keeps its tracking metrics


def test_the_plant_declares_its_states_independent_of_its_inputs(fmu_paths):
    # Oracle: the physics. q, qd and the load's position are the state and functions of it;
    # qdd and the grasp forces come from the torques at the same instant (eq. 9).
    from cosim.engine.step_order import independent_outputs

    states = {f"{v}[{j}]" for v in ("q", "qd") for j in range(1, 5)} | {"x_load", "y_load"}
    assert independent_outputs(fmu_paths["DualArmRobot"]) == states
    assert independent_outputs(fmu_paths["BsmcController"]) == set()


def test_cli_open_order_names_the_loop(fmus, tmp_path):
    # The foreign tank and pump declare nothing: their loop has no order until one is given.
    open_loop = foreign.write_archive(tmp_path / "open.ssp", fmus, foreign.ssd(prefixed=False))
    out = subprocess.run([sys.executable, "-m", "cosim", "run", "--ssp", str(open_loop),
                          "--stop-time", "0.01", "--out", str(tmp_path / "out")],
                         capture_output=True, text=True, cwd=tmp_path)
    assert out.returncode == 2
    lines = out.stderr.strip().splitlines()
    assert len(lines) == 1, out.stderr
    assert "tank, pump form a feedback loop" in lines[0] and "--order " in lines[0]
    assert not (tmp_path / "out" / "result.csv").exists()


def test_cli_runs_an_archive_with_set_on_top(archives, fmu_dir, tmp_path):
    common = ["--stop-time", "0.5", "--algorithm", "jacobi", "--no-plots", "--quiet"]
    for args, out in ((["--ssp", str(archives["case2"]), "--set", "plant.m[1]=1.2"], "ssp"),
                      (["--case", "2", "--fmu-dir", str(fmu_dir), "--set", "plant.m[1]=1.2"],
                       "case")):
        done = subprocess.run([sys.executable, "-m", "cosim", "run", *args, *common, "--out",
                               str(tmp_path / out)], capture_output=True, text=True)
        assert done.returncode == 0, done.stderr
    assert (tmp_path / "ssp" / "result.csv").read_bytes() == \
        (tmp_path / "case" / "result.csv").read_bytes()
    metrics = json.loads((tmp_path / "ssp" / "metrics.json").read_text())
    assert metrics["overrides"] == {"plant.m[1]": "1.2"}


@pytest.mark.parametrize("args, says", [
    (["--case", "1"], "--case does not apply"),
    (["--controller", "bsmc"], "--controller does not apply"),
    (["--order", "a,b"], "--order applies with --ssp only"),
])
def test_cli_options_of_the_other_system_are_refused(archives, tmp_path, args, says):
    ssp = [] if args[0] == "--order" else ["--ssp", str(archives["case2"])]
    done = subprocess.run([sys.executable, "-m", "cosim", "run", *ssp, *args, "--out",
                           str(tmp_path)], capture_output=True, text=True)
    assert done.returncode == 2
    assert len(done.stderr.strip().splitlines()) == 1 and says in done.stderr


# --- foreign systems --------------------------------------------------------------------------
def test_foreign_system_equals_libcosim_bit_for_bit(fmus, tmp_path):
    pytest.importorskip("libcosimpy")
    archive = foreign.write_archive(tmp_path / "tanks.ssp", fmus, foreign.ssd(prefixed=False))
    n = round(foreign.STOP_TIME / foreign.STEP_SIZE)
    theirs = foreign.libcosim_run(archive, COLUMNS, n, foreign.STEP_SIZE)
    ours = cosim.run_ssp(archive, algorithm="jacobi", clock="libcosim", out=tmp_path / "out")
    assert list(ours.columns) == ["time"] + COLUMNS
    for column in COLUMNS:
        values = list(ours[column])
        start = len(values) - len(theirs[column])       # Booleans: from step 1 (libcosim_run)
        assert values[start:] == theirs[column], column
    # The run exercises what it claims: the Integer and Boolean signals change, the mode
    # switches once the overflows reach max_alarms (5, from pump.ssv), level0 (inline) is
    # row 0, and the level never passes the capacity (0.9, inline).
    overflows, mode = ours["tank.overflows"], ours["pump.pump_mode"]
    assert overflows[-1] > 5 and set(ours["tank.full"]) == {0.0, 1.0}
    assert mode[np.argmax(overflows >= 5) + 1] == 1.0 and mode[np.argmax(overflows >= 5)] == 0
    assert ours["tank.level"][0] == 0.2 and ours["tank.level"].max() == 0.9
    metrics = json.loads((tmp_path / "out" / "metrics.json").read_text())
    assert metrics["order"] is None and "max_abs_error" not in metrics
    assert not list((tmp_path / "out").glob("*.png"))      # no robot plots


def test_a_mixed_fmi2_fmi3_system_equals_the_fmi2_one(fmus, pump3, tmp_path):
    text = foreign.ssd(prefixed=False)
    fmi2 = foreign.write_archive(tmp_path / "fmi2.ssp", fmus, text)
    mixed = foreign.write_archive(tmp_path / "mixed.ssp", dict(fmus, pump=pump3),
                                  text.replace("SsptestPump.fmu", "SsptestPump3.fmu"))
    a, b = (cosim.run_ssp(x, algorithm="jacobi") for x in (fmi2, mixed))
    assert a.columns == b.columns and np.array_equal(a.data, b.data)
    assert b["tank.overflows"][-1] > 5 and b["pump.pump_mode"][-1] == 1


def test_system_parameter_connector_feeds_a_component_parameter(fmus, tmp_path):
    system_parameter = """
    <ssd:Connectors>
      <ssd:Connector name="tank_area" kind="parameter"><ssc:Real/></ssd:Connector>
    </ssd:Connectors>
    <ssd:ParameterBindings>
      <ssd:ParameterBinding><ssd:ParameterValues><ssv:ParameterSet version="1.0" name="s">
        <ssv:Parameters>
          <ssv:Parameter name="tank_area"><ssv:Real value="3.0"/></ssv:Parameter>
        </ssv:Parameters>
      </ssv:ParameterSet></ssd:ParameterValues></ssd:ParameterBinding>
    </ssd:ParameterBindings>"""
    link = """
      <ssd:Connection startConnector="tank_area" endElement="tank" endConnector="area">
        <ssc:LinearTransformation factor="0.5" offset="0.25"/>
      </ssd:Connection>"""
    text = foreign.ssd(prefixed=False, extra_system=system_parameter,
                       connections=foreign.LINEAR + foreign.OTHERS + link)
    archive = foreign.write_archive(tmp_path / "a.ssp", fmus, text)
    tank = System.from_ssp(archive, algorithm="jacobi").instance("tank")
    assert tank.parameters["area"] == 3.0 * 0.5 + 0.25     # over the inline 1.5


def test_prefixed_system_binding_equals_the_same_values_inline(fmus, tmp_path):
    inline = foreign.write_archive(tmp_path / "inline.ssp", fmus, foreign.ssd(prefixed=False))
    prefixed = foreign.write_archive(tmp_path / "prefixed.ssp", fmus, foreign.ssd())
    parameters = {i.name: dict(i.parameters) for i in System.from_ssp(prefixed,
                                                                        algorithm="jacobi")
                  .instances}
    assert parameters["tank"] == {"area": 1.5, "level0": 0.2, "capacity": 0.9, "leak": 0.3}
    assert parameters["pump"] == {"gain": 0.01, "target": 950.0, "max_alarms": 5,
                                  "reverse": False}
    a = cosim.run_ssp(inline, algorithm="jacobi", stop_time=5.0)
    b = cosim.run_ssp(prefixed, algorithm="jacobi", stop_time=5.0)
    assert np.array_equal(a.data, b.data)


def test_unit_conversion_is_the_ssp_formula(fmus, tmp_path):
    # m -> mm by the connectors' units: value_SI = 1 * x (m), height = (x * 1 + 0 - 0) / 0.001;
    # the same connection as a LinearTransformation with that factor does x * 1000.0, which
    # differs from x / 0.001 in the last bit for some x: the hand-made transformation below,
    # applied by the oracle run, must give the units run's table exactly.
    by_units = foreign.write_archive(tmp_path / "units.ssp", fmus, foreign.ssd(units=True))
    system = System.from_ssp(by_units, algorithm="jacobi")
    link = next(c for c in system.connections if c.dst_var == "height_mm")
    assert link.conversion == (1.0, 0.0, 0.001, 0.0) and not link.linear
    assert link.value(0.3) == 0.3 / 0.001
    ours = cosim.run_ssp(by_units, algorithm="jacobi")      # 20 s, the archive's
    # Oracle: the two FMUs' equations stepped by hand (Jacobi, step-count clock).
    level, overflows, full, flow, drain, mode = 0.2, 0, False, 0.0, False, 0
    for k in range(len(ours) - 1):
        height = (level * 1.0 + 0.0 - 0.0) / 0.001
        inflow = flow * 0.05 + 0.0005
        # the pump (inputs at t_k)
        error = 950.0 - height
        new_flow = max(0.01 * error, 0.0)
        new_drain = full or error < 0.0
        new_mode = 1 if overflows >= 5 else 0
        # the tank (inputs at t_k)
        effective = inflow if mode == 0 else 0.5 * inflow
        drained = 0.3 * level if drain else 0.0
        level = level + foreign.STEP_SIZE * (effective - drained) / 1.5
        if level > 0.9:
            level, overflows = 0.9, overflows + 1
        full = level >= 0.9
        flow, drain, mode = new_flow, new_drain, new_mode
        assert (ours["tank.level"][k + 1], ours["pump.pump_flow"][k + 1],
                ours["tank.overflows"][k + 1]) == (level, flow, overflows), k
    assert overflows > 5 and mode == 1      # the Integer and Boolean paths were taken


def test_ssv_value_in_other_units_is_converted(fmus, tmp_path):
    ssv = foreign.TANK_SSV.replace('<ssv:Real value="0.9"/>',
                                   '<ssv:Real value="90.0" unit="cm"/>')
    ssv = ssv.replace("<ssv:Parameters>", '<ssv:Units><ssc:Unit xmlns:ssc="'
                      + ssp_reader.NS["ssc"] + '" name="cm"><ssc:BaseUnit m="1" '
                      'factor="0.01"/></ssc:Unit></ssv:Units><ssv:Parameters>')
    text = foreign.ssd(units=True).replace('<ssd:Connector name="inflow" kind="input">',
                        '<ssd:Connector name="capacity" kind="parameter"><ssc:Real unit="m"/>'
                        '</ssd:Connector><ssd:Connector name="inflow" kind="input">')
    archive = foreign.write_archive(tmp_path / "cm.ssp", fmus, text,
                                    {"tank.ssv": ssv, "pump.ssv": foreign.PUMP_SSV})
    tank = System.from_ssp(archive, algorithm="jacobi").instance("tank")
    assert tank.parameters["capacity"] == (90.0 * 0.01 + 0.0 - 0.0) / 1.0


def _declare_independent(fmu: Path, dest: Path) -> Path:
    """A copy of ``fmu`` whose ModelStructure declares every output independent of the
    inputs (dependencies="")."""
    with zipfile.ZipFile(fmu) as src, zipfile.ZipFile(dest, "w") as out:
        for item in src.infolist():
            data = src.read(item)
            if item.filename == "modelDescription.xml":
                data = re.sub(rb'<Unknown index="(\d+)"/>', rb'<Unknown index="\1" '
                              rb'dependencies=""/>', data)
            out.writestr(item, data)
    return dest


def test_model_structure_breaks_the_loop(fmus, tmp_path):
    text = foreign.ssd(prefixed=False)
    open_loop = foreign.write_archive(tmp_path / "open.ssp", fmus, text)
    with pytest.raises(ConfigurationError, match=r"tank, pump form a feedback loop"):
        System.from_ssp(open_loop)
    declared = dict(fmus, tank=_declare_independent(fmus["tank"], tmp_path / "SsptestTank.fmu"))
    archive = foreign.write_archive(tmp_path / "declared.ssp", declared, text)
    # The tank's outputs are states: the pump reads them at t_k, so it steps first.
    assert System.from_ssp(archive).step_order == ("pump", "tank")
    # A user's order decides where the declaration leaves it open, and is used as given.
    assert System.from_ssp(open_loop, order=["tank", "pump"]).step_order == ("tank", "pump")
    result = cosim.run_ssp(archive, stop_time=1.0, out=tmp_path / "out")
    metrics = json.loads((tmp_path / "out" / "metrics.json").read_text())
    assert metrics["order"] == ["pump", "tank"] and result.status == "ok"


def test_gauss_seidel_follows_the_order(fmus, tmp_path):
    # Gauss-Seidel with pump first: the tank steps with the pump's fresh outputs; the same
    # as Jacobi with the pump's outputs of the next row. Checked on the recorded rows.
    archive = foreign.write_archive(tmp_path / "t.ssp", fmus, foreign.ssd(prefixed=False))
    gs = cosim.run_ssp(archive, algorithm="gauss-seidel", order=["pump", "tank"], stop_time=2.0)
    level, flow = gs["tank.level"], gs["pump.pump_flow"]
    k = 10
    assert flow[k + 1] == max(0.01 * (950.0 - level[k] * 1000.0), 0.0)
    inflow = flow[k + 1] * 0.05 + 0.0005
    assert level[k + 1] == level[k] + foreign.STEP_SIZE * inflow / 1.5


def test_connection_stays_backward_compatible():
    old = {"src": "a", "src_var": "y", "dst": "b", "dst_var": "u"}
    c = Connection(**old)
    assert (c.factor, c.offset, c.conversion, c.transformed) == (1.0, 0.0, None, False)
    assert c.to_dict() == old
    system = System((), (c, Connection("a", "y", "b", "v", 2.0, 1.0)), ())
    again = System.from_dict(json.loads(json.dumps(system.to_dict())))
    assert again == system
    assert Connection("a", "y", "b", "u", 2.0, 1.0).value(3.0) == 7.0
    assert Connection("a", "y", "b", "u", conversion=(0.01, 0.0, 1.0, 0.0)).value(5.0) == 0.05


@pytest.mark.parametrize("x", [0.3, -0.0, 1e-300, 123.456, -7.25])
def test_a_value_and_the_masters_arrays_are_transformed_alike(x):
    # Connection.value (also the reader's rule for parameter values) on one float, and the
    # stepping loop's path on a numpy array (FmuInstance._transform: the conversion and the
    # linear transformation on the entries that have them) give the same double, sign of
    # zero included.
    from cosim.engine.fmi2_instance import FmuInstance

    for conversion, factor, offset in (((1.0, 0.0, 0.001, 0.0), 1.0, 0.0),
                                       ((1.0, 273.15, 1.0, 0.0), 1.8, 32.0),
                                       (None, 0.017453292519943295, 0.0), (None, 1.0, 0.0)):
        c = Connection("a", "y", "b", "u", factor, offset, conversion)
        instance = FmuInstance.__new__(FmuInstance)
        instance._conversion = None if conversion is None else (
            np.array([0], dtype=np.intp), *(np.array([v]) for v in conversion))
        instance._linear = None if not c.linear else (
            np.array([0], dtype=np.intp), np.array([factor]), np.array([offset]))
        values = np.array([x])
        instance._transform(values)
        a, b = float(values[0]), c.value(x)
        assert a == b and np.signbit(a) == np.signbit(b)


# --- refusals: one line naming the element and its line ---------------------------------------
def _link(src: str, out: str, dst: str, inp: str, inside: str = "") -> str:
    """One ssd:Connection (with ``inside`` as its content)."""
    head = (f'\n      <ssd:Connection startElement="{src}" startConnector="{out}" '
            f'endElement="{dst}" endConnector="{inp}"')
    return head + (f">{inside}</ssd:Connection>" if inside else "/>")


REFUSALS = [
    (dict(extra_system='\n    <ssd:SignalDictionaries/>'), "line 4, <ssd:SignalDictionaries>",
     "signal dictionaries"),
    (dict(extra_tank='\n        <ssd:Elements/>'), "<ssd:Elements>", "not supported"),
    (dict(connections=foreign.OTHERS.replace(
        '<ssc:LinearTransformation factor="0.05" offset="0.0005"/>',
        '<ssc:IntegerMappingTransformation><ssc:MapEntry source="1" target="2"/>'
        '</ssc:IntegerMappingTransformation>')),
     "<ssc:IntegerMappingTransformation>", "only ssc:LinearTransformation"),
    (dict(connections=_link("tank", "level", "pump", "alarm_count")), "<ssd:Connection>",
     "joins Real to Integer"),
    (dict(connections=_link("pump", "height_mm", "tank", "inflow")), "<ssd:Connection>",
     "from an output to an input"),
    (dict(connections=_link("tank", "overflows", "pump", "alarm_count",
                            '<ssc:LinearTransformation factor="2"/>')),
     "<ssd:Connection>", "LinearTransformation on an Integer"),
    (dict(connections=_link("ghost", "y", "pump", "alarm_count")), "<ssd:Connection>",
     "no component named 'ghost'"),
    (dict(extra_system='\n    <ssd:Connectors><ssd:Connector name="u" kind="input">'
                       '<ssc:Real/></ssd:Connector></ssd:Connectors>'),
     '<ssd:Connector name="u">', "kind 'input' is not supported"),
]


@pytest.mark.parametrize("edit, where, says", REFUSALS)
def test_unsupported_element_is_one_line_naming_it(fmus, tmp_path, edit, where, says):
    text = foreign.ssd(**edit)
    folder = foreign.write_folder(tmp_path / "sys", fmus, text)
    with pytest.raises(ConfigurationError) as info:
        System.from_ssp(folder, algorithm="jacobi")
    message = str(info.value)
    assert "\n" not in message and where in message and says in message, message
    tag = re.search(r"<([\w:]+)", where).group(1)
    line = int(re.search(r"SystemStructure\.ssd line (\d+)", message).group(1))
    assert f"<{tag}" in text.splitlines()[line - 1], (line, message)


@pytest.mark.parametrize("old, new, where, says", [
    ('version="1.0">\n  <ssd:System', 'version="2.0">\n  <ssd:System',
     "<ssd:SystemStructureDescription", "cosim reads SSP 1.0"),
    ('source="resources/SsptestTank.fmu"', 'source="resources/SsptestTank.fmu" '
     'implementation="ModelExchange"', '<ssd:Component name="tank">', "Co-Simulation FMUs only"),
    ('<ssd:ParameterBinding source="resources/pump.ssv"/>',
     '<ssd:ParameterBinding source="resources/pump.ssv"><ssd:ParameterMapping/>'
     '</ssd:ParameterBinding>', "<ssd:ParameterMapping>", "parameter mappings"),
    ('<ssd:ParameterBinding source="resources/pump.ssv"/>',
     '<ssd:ParameterBinding source="resources/nothere.ssv"/>', "<ssd:ParameterBinding>",
     "is not a file of the archive"),
    ('<ssv:Parameter name="area">', '<ssv:Parameter name="areal">',
     '<ssv:Parameter name="areal">', "tank has no variable 'areal'"),
    ('<ssd:Connector name="mode" kind="input"><ssc:Integer/>',
     '<ssd:Connector name="mode" kind="input"><ssc:Enumeration name="e"/>',
     '<ssd:Connector name="mode">', "ssc:Enumeration are not supported"),
    ('<ssd:Connector name="mode" kind="input">', '<ssd:Connector name="mode" kind="inout">',
     '<ssd:Connector name="mode">', "kind='inout'"),
    ('<ssd:Component name="pump"', '<ssd:System name="inner"/><ssd:Component name="pump"',
     '<ssd:System name="inner">', "nested systems"),
    ('<ssv:Real value="1.5"/>', '<ssv:Real value="1.5"/><ssv:Extra/>', "<ssv:Extra>",
     "is not supported by cosim (in ssv:Parameter"),
    ('<ssd:Connector name="mode" kind="input"><ssc:Integer/>',
     '<ssd:Connector name="mode" kind="input"><ssc:Integer/><other xmlns="urn:x"/>',
     "<urn:x:other>", "is not an SSP 1.0 element (in ssd:Connector)"),
])
def test_refusals_of_the_ssd(fmus, tmp_path, old, new, where, says):
    text = foreign.ssd(prefixed=False)
    assert old in text
    folder = foreign.write_folder(tmp_path / "sys", fmus, text.replace(old, new, 1))
    with pytest.raises(ConfigurationError) as info:
        System.from_ssp(folder, algorithm="jacobi")
    message = str(info.value)
    assert "\n" not in message and where in message and says in message, message
    assert re.search(r"SystemStructure\.ssd line \d+, ", message)


@pytest.mark.parametrize("value, says", [
    ('<ssv:Integer value="5e10"/>', r"<ssv:Integer>: value='5e10' is not an integer"),
    ('<ssv:Integer value="5000000000"/>', r"<ssv:Integer>: pump.max_alarms=5000000000 is not "
                                          r"a valid Integer value \(outside the 32-bit range"),
    ('<ssv:Enumeration value="x"/>', r"<ssv:Enumeration>: parameters of type ssv:Enumeration "
                                     r"are not supported"),
])
def test_a_bad_value_in_an_ssv_names_that_file_and_line(fmus, tmp_path, value, says):
    ssv = foreign.PUMP_SSV.replace('<ssv:Integer value="5"/>', value)
    folder = foreign.write_folder(tmp_path / "sys", fmus, foreign.ssd(prefixed=False),
                                  {"tank.ssv": foreign.TANK_SSV, "pump.ssv": ssv})
    with pytest.raises(ConfigurationError, match=r"^resources/pump\.ssv line 7, " + says):
        System.from_ssp(folder, algorithm="jacobi")


def test_skipped_annotation_is_a_warning_in_metrics(fmus, tmp_path):
    text = foreign.ssd(prefixed=False).replace(
        "<ssd:Elements>", '<ssd:Annotations><ssc:Annotation type="org.example.tool">'
        '<x/></ssc:Annotation></ssd:Annotations>\n    <ssd:Elements>')
    archive = foreign.write_archive(tmp_path / "a.ssp", fmus, text)
    cosim.run_ssp(archive, algorithm="jacobi", stop_time=0.1, out=tmp_path / "out")
    metrics = json.loads((tmp_path / "out" / "metrics.json").read_text())
    assert len(metrics["warnings"]) == 1
    assert "annotation of type 'org.example.tool' skipped" in metrics["warnings"][0]


def test_missing_times_ask_for_the_option(fmus, tmp_path):
    text = re.sub(r"<ssd:DefaultExperiment.*</ssd:DefaultExperiment>", "",
                  foreign.ssd(prefixed=False), flags=re.S)
    archive = foreign.write_archive(tmp_path / "a.ssp", fmus, text)
    with pytest.raises(ConfigurationError, match="gives no stop_time .*give --stop-time"):
        cosim.run_ssp(archive, algorithm="jacobi")
    result = cosim.run_ssp(archive, algorithm="jacobi", stop_time=0.1, step_size=0.05)
    assert list(result.time) == [0.0, 0.05, 0.1]


def test_export_with_a_users_controller_runs_in_libcosim(fmu_dir, tmp_path):
    pytest.importorskip("libcosimpy")
    mine = tmp_path / "MyController.fmu"            # a user's controller FMU, by its path
    mine.write_bytes((fmu_dir / "BsmcController.fmu").read_bytes())
    archive = tmp_path / "mine.ssp"
    done = subprocess.run([sys.executable, "-m", "cosim", "ssp", "export", str(archive),
                           "--case", "1", "--controller", str(mine), "--fmu-dir", str(fmu_dir),
                           "--set", "plant.m[1]=1.2", "--stop-time", "0.5"],
                          capture_output=True, text=True)
    assert done.returncode == 0, done.stderr
    master = cosim.run(1, mine, stop_time=0.5, algorithm="jacobi", clock="libcosim",
                       fmu_dir=fmu_dir, overrides={"plant.m[1]": 1.2})
    columns = [c for c in master.columns[1:] if c.startswith(("plant.q", "controller.tau"))]
    theirs = foreign.libcosim_run(archive, columns, 500, 1e-3)
    for column in columns:
        assert list(master[column]) == theirs[column], column
    ours = cosim.run_ssp(archive, algorithm="jacobi", clock="libcosim")   # 0.5 s: its stopTime
    assert np.array_equal(ours.data, master.data)


def test_the_foreign_plant_example_passes_as_a_user_runs_it(fmu_dir, tmp_path):
    example = REPO / "examples" / "foreign_plant" / "test_foreign_plant.py"
    done = subprocess.run([sys.executable, "-m", "pytest", "-q", "-p", "no:cacheprovider",
                           str(example), "--cosim-fmu-dir", str(fmu_dir), "--basetemp",
                           str(tmp_path / "basetemp")], capture_output=True, text=True,
                          cwd=tmp_path, timeout=600)
    assert done.returncode == 0, done.stdout[-3000:] + done.stderr[-2000:]
    assert "1 passed" in done.stdout


def test_the_libcosim_engine_refuses_transformations_it_cannot_write(fmus, tmp_path):
    pytest.importorskip("libcosimpy")
    archive = foreign.write_archive(tmp_path / "a.ssp", fmus, foreign.ssd(prefixed=False))
    system = System.from_ssp(archive, algorithm="jacobi")
    with pytest.raises(ConfigurationError, match=r"^the libcosim engine runs connections "
                       r"without unit conversion or linear transformation only: tank.level -> "
                       r"pump.height_mm and 1 more \(the SSP writer"):
        cosim.run_system(system, stop_time=0.1, step_size=0.01, engine="libcosim")


def test_foreign_system_agrees_with_ecos(ecos, fmus, tmp_path):
    """A third reading of the same archive: Ecos (docs/other_tools.md), on its own clock
    (t_(k+1) = t_k + h, as --clock accumulate), to its CSV's 6 decimals. Ecos applies inline
    and .ssv bindings only of the set named by --parameterSet, so every set is "parameters"."""
    text = foreign.ssd(prefixed=False).replace('name="inline"', 'name="parameters"')
    files = {"tank.ssv": foreign.TANK_SSV.replace('name="tank"', 'name="parameters"'),
             "pump.ssv": foreign.PUMP_SSV.replace('name="pump"', 'name="parameters"')}
    archive = foreign.write_archive(tmp_path / "tanks.ssp", fmus, text, files)
    done = subprocess.run([str(ecos["exe"]), "simulate", "--path", str(archive), "--stopTime",
                           repr(foreign.STOP_TIME), "--stepSize", repr(foreign.STEP_SIZE),
                           "--parameterSet", "parameters", "--logLevel", "warn"],
                          cwd=tmp_path, env=ecos["env"], capture_output=True, text=True,
                          timeout=300)
    csv_file = tmp_path / "tanks.csv"
    # Ecos 0.7.2 may abort at exit after a complete CSV (tests/test_ecos.py, run_ecos): the
    # row count below shows the CSV whole.
    assert done.returncode in (0, -signal.SIGABRT) and csv_file.is_file(), done.stderr[-2000:]
    lines = [ln.split(",") for ln in csv_file.read_text().splitlines() if ln.strip()]
    header = [h.strip().rsplit("[", 1)[0].replace("::", ".") for h in lines[0]]
    rows = np.array([[float(x) for x in ln] for ln in lines[1:]])
    # Ecos stops when t + h passes the stop time: steps 0..1999 of the 2000.
    assert len(rows) == round(foreign.STOP_TIME / foreign.STEP_SIZE)
    ours = cosim.run_ssp(archive, algorithm="jacobi", clock="accumulate")
    for column in COLUMNS:
        theirs, mine = rows[:, header.index(column)], ours[column][:len(rows)]
        if column in ("tank.level", "pump.pump_flow"):
            assert np.abs(mine - theirs).max() <= CSV_TOL, column
        else:                                   # Integer and Boolean: exactly
            assert np.array_equal(mine, theirs), column
    assert rows[:, header.index("tank.overflows")].max() > 5



def test_a_model_exchange_fmu_is_refused_at_its_component(fmus, tmp_path):
    me = tmp_path / "SsptestTank.fmu"       # the tank's FMU, declared Model Exchange only
    with zipfile.ZipFile(fmus["tank"]) as src, zipfile.ZipFile(me, "w") as out:
        for item in src.infolist():
            data = src.read(item)
            if item.filename == "modelDescription.xml":
                data = re.sub(rb"<CoSimulation [^>]*/>",
                              rb'<ModelExchange modelIdentifier="SsptestTank"/>', data)
            out.writestr(item, data)
    folder = foreign.write_folder(tmp_path / "sys", dict(fmus, tank=me),
                                  foreign.ssd(prefixed=False))
    with pytest.raises(ConfigurationError, match=r'^SystemStructure\.ssd line \d+, '
                       r'<ssd:Component name="tank">: SsptestTank\.fmu is not an FMI 2\.0 or '
                       r'3\.0 co-simulation FMU'):
        System.from_ssp(folder, algorithm="jacobi")
