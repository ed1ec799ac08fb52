"""The foreign systems of tests/test_ssp_reader.py: SSP archives of FMUs this project did not
write (tests/foreign/: a tank and a pump controller, names, types and parameters unlike the
dual-arm FMUs'), written by hand here as a user's tool would, and libcosim's run of an archive
as the oracle.
"""

from __future__ import annotations

import zipfile
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
FOREIGN = REPO / "tests" / "foreign"
NAMESPACES = ('xmlns:ssd="http://ssp-standard.org/SSP1/SystemStructureDescription" '
              'xmlns:ssc="http://ssp-standard.org/SSP1/SystemStructureCommon" '
              'xmlns:ssv="http://ssp-standard.org/SSP1/SystemStructureParameterValues" '
              'xmlns:osp="http://opensimulationplatform.com/SSP/OSPAnnotations"')

TANK_CONNECTORS = """
          <ssd:Connector name="inflow" kind="input"><ssc:Real/></ssd:Connector>
          <ssd:Connector name="drain_open" kind="input"><ssc:Boolean/></ssd:Connector>
          <ssd:Connector name="mode" kind="input"><ssc:Integer/></ssd:Connector>
          <ssd:Connector name="level" kind="output"><ssc:Real{level_unit}/></ssd:Connector>
          <ssd:Connector name="overflows" kind="output"><ssc:Integer/></ssd:Connector>
          <ssd:Connector name="full" kind="output"><ssc:Boolean/></ssd:Connector>"""
PUMP_CONNECTORS = """
          <ssd:Connector name="height_mm" kind="input"><ssc:Real{height_unit}/></ssd:Connector>
          <ssd:Connector name="alarm_count" kind="input"><ssc:Integer/></ssd:Connector>
          <ssd:Connector name="is_full" kind="input"><ssc:Boolean/></ssd:Connector>
          <ssd:Connector name="pump_flow" kind="output"><ssc:Real/></ssd:Connector>
          <ssd:Connector name="open_drain" kind="output"><ssc:Boolean/></ssd:Connector>
          <ssd:Connector name="pump_mode" kind="output"><ssc:Integer/></ssd:Connector>"""

def parameter_set(name: str, parameters: list) -> str:
    """An .ssv file of (name, ssv type, value text) parameters, bare names."""
    lines = "".join(f'    <ssv:Parameter name="{n}"><ssv:{t} value="{v}"/></ssv:Parameter>\n'
                    for n, t, v in parameters)
    return ('<?xml version="1.0" encoding="UTF-8"?>\n'
            '<ssv:ParameterSet xmlns:ssv="http://ssp-standard.org/SSP1/'
            f'SystemStructureParameterValues"\n                  version="1.0" name="{name}">\n'
            f"  <ssv:Parameters>\n{lines}  </ssv:Parameters>\n</ssv:ParameterSet>\n")


#: The pump's parameter file (bound on the component).
PUMP_SSV = parameter_set("pump", [("gain", "Real", "0.01"), ("target", "Real", "950.0"),
                                  ("max_alarms", "Integer", "5"),
                                  ("reverse", "Boolean", "false")])
#: The tank's parameter file: bound at the system level with prefix="tank.".
TANK_SSV = parameter_set("tank", [("capacity", "Real", "0.9"), ("leak", "Real", "0.3")])
#: The connections, level -> height (m -> mm) written as a linear transformation.
LINEAR = """
      <ssd:Connection startElement="tank" startConnector="level" endElement="pump"
                      endConnector="height_mm"><ssc:LinearTransformation factor="1000.0"/>
      </ssd:Connection>"""
#: The same connection converted by the units of its ends (ssd:Units below).
BY_UNITS = """
      <ssd:Connection startElement="tank" startConnector="level" endElement="pump"
                      endConnector="height_mm"/>"""
OTHERS = """
      <ssd:Connection startElement="tank" startConnector="overflows" endElement="pump"
                      endConnector="alarm_count"/>
      <ssd:Connection startElement="tank" startConnector="full" endElement="pump"
                      endConnector="is_full"/>
      <ssd:Connection startElement="pump" startConnector="pump_flow" endElement="tank"
                      endConnector="inflow">
        <ssc:LinearTransformation factor="0.05" offset="0.0005"/>
      </ssd:Connection>
      <ssd:Connection startElement="pump" startConnector="open_drain" endElement="tank"
                      endConnector="drain_open"/>
      <ssd:Connection startElement="pump" startConnector="pump_mode" endElement="tank"
                      endConnector="mode"/>"""
UNITS = """
  <ssd:Units>
    <ssc:Unit name="m"><ssc:BaseUnit m="1"/></ssc:Unit>
    <ssc:Unit name="mm"><ssc:BaseUnit m="1" factor="0.001"/></ssc:Unit>
  </ssd:Units>"""

STOP_TIME, STEP_SIZE = 20.0, 0.01
SYSTEM_BINDING = """
    <ssd:ParameterBindings>
      <ssd:ParameterBinding source="resources/tank.ssv" prefix="tank."/>
    </ssd:ParameterBindings>"""
TANK_INLINE = """
                  <ssv:Parameter name="area"><ssv:Real value="1.5"/></ssv:Parameter>
                  <ssv:Parameter name="level0"><ssv:Real value="0.2"/></ssv:Parameter>"""
#: tank.ssv's values, inline (where the system binding is not used).
TANK_MORE = """
                  <ssv:Parameter name="capacity"><ssv:Real value="0.9"/></ssv:Parameter>
                  <ssv:Parameter name="leak"><ssv:Real value="0.3"/></ssv:Parameter>"""


def ssd(units: bool = False, extra_system: str = "", extra_tank: str = "",
        connections: str | None = None, prefixed: bool = True) -> str:
    """The SSD of the tank and pump system: level -> height as a linear transformation, or
    (``units``) by the ends' units; the pump's parameters from pump.ssv, the tank's area and
    level0 inline, its capacity and leak from tank.ssv bound at the system with the prefix
    "tank." (``prefixed``), else inline too (libcosim 0.0.6 applies no system-level binding
    and only a component's first)."""
    unit_of = (' unit="m"', ' unit="mm"') if units else ("", "")
    system_binding = SYSTEM_BINDING if prefixed else ""

    links = (BY_UNITS if units else LINEAR) + OTHERS if connections is None else connections
    return f"""<?xml version="1.0" encoding="UTF-8"?>
<ssd:SystemStructureDescription {NAMESPACES} name="tanks" version="1.0">
  <ssd:System name="tanks">{extra_system}{system_binding}
    <ssd:Elements>
      <ssd:Component name="tank" type="application/x-fmu-sharedlibrary"
                     source="resources/SsptestTank.fmu">
        <ssd:Connectors>{TANK_CONNECTORS.format(level_unit=unit_of[0])}
        </ssd:Connectors>
        <ssd:ParameterBindings>
          <ssd:ParameterBinding>
            <ssd:ParameterValues>
              <ssv:ParameterSet version="1.0" name="inline">
                <ssv:Parameters>{TANK_INLINE}{'' if prefixed else TANK_MORE}
                </ssv:Parameters>
              </ssv:ParameterSet>
            </ssd:ParameterValues>
          </ssd:ParameterBinding>
        </ssd:ParameterBindings>{extra_tank}
      </ssd:Component>
      <ssd:Component name="pump" type="application/x-fmu-sharedlibrary"
                     source="resources/SsptestPump.fmu">
        <ssd:Connectors>{PUMP_CONNECTORS.format(height_unit=unit_of[1])}
        </ssd:Connectors>
        <ssd:ParameterBindings>
          <ssd:ParameterBinding source="resources/pump.ssv"/>
        </ssd:ParameterBindings>
      </ssd:Component>
    </ssd:Elements>
    <ssd:Connections>{links}
    </ssd:Connections>
  </ssd:System>{UNITS if units else ""}
  <ssd:DefaultExperiment startTime="0.0" stopTime="{STOP_TIME!r}">
    <ssd:Annotations>
      <ssc:Annotation type="com.opensimulationplatform">
        <osp:Algorithm><osp:FixedStepAlgorithm baseStepSize="{STEP_SIZE!r}"/></osp:Algorithm>
      </ssc:Annotation>
    </ssd:Annotations>
  </ssd:DefaultExperiment>
</ssd:SystemStructureDescription>
"""


def write_archive(path: Path, fmus: dict, text: str, files: dict | None = None) -> Path:
    """An .ssp zip of ``text`` as SystemStructure.ssd, the FMUs {name: path} and the
    parameter files under resources/ (``files`` {name: text}, default the two .ssv)."""
    files = {"tank.ssv": TANK_SSV, "pump.ssv": PUMP_SSV} if files is None else files
    with zipfile.ZipFile(path, "w") as zf:
        zf.writestr("SystemStructure.ssd", text)
        for name, fmu in fmus.items():
            zf.write(fmu, f"resources/{Path(fmu).name}")
        for name, content in files.items():
            zf.writestr(f"resources/{name}", content)
    return path


def write_folder(folder: Path, fmus: dict, text: str, files: dict | None = None) -> Path:
    """The unpacked form of ``write_archive``: a folder with SystemStructure.ssd on top."""
    files = {"tank.ssv": TANK_SSV, "pump.ssv": PUMP_SSV} if files is None else files
    (folder / "resources").mkdir(parents=True, exist_ok=True)
    (folder / "SystemStructure.ssd").write_text(text)
    for fmu in fmus.values():
        (folder / "resources" / Path(fmu).name).write_bytes(Path(fmu).read_bytes())
    for name, content in files.items():
        (folder / "resources" / name).write_text(content)
    return folder


def libcosim_run(archive: Path, columns: list, n_steps: int, step_size: float) -> dict:
    """libcosim's run of ``archive``: {column: values at steps 0..n} for the Real and Integer
    outputs among ``columns`` ("instance.variable"; libcosim's time-series observer), and
    at steps 1..n for the Boolean ones (its last-value observer after each step: the time
    series take no Booleans, and there is no step 0 to stop at)."""
    from libcosimpy.CosimEnums import CosimVariableType
    from libcosimpy.CosimExecution import CosimExecution
    from libcosimpy.CosimLogging import CosimLogLevel, log_output_level
    from libcosimpy.CosimObserver import CosimObserver

    log_output_level(CosimLogLevel.FATAL)
    execution = CosimExecution.from_ssp_file(str(archive))
    series = CosimObserver.create_time_series(buffer_size=n_steps + 2)
    last = CosimObserver.create_last_value()
    execution.add_observer(series)
    execution.add_observer(last)
    found = {}
    for column in columns:
        inst, _, var = column.partition(".")
        index = execution.slave_index_from_instance_name(inst)
        v = {v.name.decode(): v for v in execution.slave_variables(index)}[var]
        kind = CosimVariableType(int(v.type))
        if kind != CosimVariableType.BOOLEAN:
            series.start_time_series(index, v.reference, kind)
        found[column] = (index, v.reference, kind)
    h_ns = round(step_size * 1e9)
    booleans = {c: [] for c, (_, _, k) in found.items() if k == CosimVariableType.BOOLEAN}
    for k in range(1, n_steps + 1):
        assert execution.simulate_until(k * h_ns)
        for c in booleans:
            index, ref, _ = found[c]
            booleans[c].append(float(last.last_boolean_values(index, [ref])[0]))
    out = dict(booleans)
    for c, (index, ref, kind) in found.items():
        if kind == CosimVariableType.BOOLEAN:
            continue
        read = (series.time_series_real_samples if kind == CosimVariableType.REAL
                else series.time_series_integer_samples)
        # libcosimpy 0.0.6 drops one sample from a read that starts at step 0 (it trims by
        # counting step numbers 0): step 0 alone in two slots, then steps 1..n.
        _, steps0, values0 = read(index, ref, 0, 2)
        _, steps, values = read(index, ref, 1, n_steps)
        assert list(steps0[:1]) + list(steps) == list(range(n_steps + 1))
        out[c] = [float(x) for x in list(values0[:1]) + list(values)]
    del series, last, execution
    return out
