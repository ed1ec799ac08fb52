"""SSP 1.0 system files written from a ``System`` (the one system definition, cosim/system.py).

An ``.ssp`` archive is a zip holding ``SystemStructure.ssd`` and the FMUs under ``resources/``:

    SystemStructureDescription (version 1.0)
      System: Elements (one ssd:Component per instance, source="resources/<file>.fmu",
              its inputs and outputs as ssd:Connectors, the bound parameters as kind="parameter",
              every binding inline: ssd:ParameterBindings/ssd:ParameterBinding/
              ssd:ParameterValues/ssv:ParameterSet name="parameters"), Connections
              (startElement/startConnector = the source's output, endElement/endConnector =
              the input)
      DefaultExperiment startTime, stopTime, and the fixed step in libcosim's OSP annotation:
          <ssc:Annotation type="com.opensimulationplatform">
            <osp:Algorithm><osp:FixedStepAlgorithm baseStepSize="0.001"/></osp:Algorithm>
          </ssc:Annotation>

**One parameter-set name per archive.** Every component's inline set is named
``PARAMETER_SET`` ("parameters"), so the whole system's bindings form one SSP parameter set.
Ecos applies inline bindings only when run with ``--parameterSet NAME`` (one name per run; with
one set per component named after the component, it could apply one component's bindings and
silently run the others on the FMUs' start values): ``ecos simulate --parameterSet parameters``
applies all of them. libcosim applies each component's first set whatever its name (its default
set, the one ``from_ssp_file`` uses), so the name changes nothing there (tests/test_ssp.py,
tests/test_libcosim.py, tests/test_ecos.py).

The annotation is the form libcosim's SSP parser reads (src/cosim/ssp/ssp_parser.cpp: it looks
for ``osp:Algorithm/osp:FixedStepAlgorithm@baseStepSize`` under the DefaultExperiment's
annotations). libcosim's parser matches the literal prefixes ``ssd:``, ``ssc:``, ``ssv:`` and
``osp:``, so the prefixes here are fixed. The SSD validates against the SSP 1.0 XSD that fmpy ships
(tests/test_ssp.py). The archive is deterministic: same system, same bytes.

Values are written exactly: Real with ``repr`` (the shortest string that round-trips), Integer as
a decimal, Boolean as ``true``/``false``.
"""

from __future__ import annotations

import zipfile
from pathlib import Path
from xml.sax.saxutils import quoteattr

from dualarm.errors import TimingError
from dualarm.timing import check_step_size

from .system import ConfigurationError, System, check_system, coerce_value

NS_SSD = "http://ssp-standard.org/SSP1/SystemStructureDescription"
NS_SSC = "http://ssp-standard.org/SSP1/SystemStructureCommon"
NS_SSV = "http://ssp-standard.org/SSP1/SystemStructureParameterValues"
NS_OSP = "http://opensimulationplatform.com/SSP/OSPAnnotations"
#: The annotation type libcosim reads the fixed step from.
OSP_ANNOTATION = "com.opensimulationplatform"
SSD_NAME = "SystemStructure.ssd"
#: The name of the one parameter set of an archive: every component's inline bindings carry it
#: (Ecos: ``--parameterSet parameters``).
PARAMETER_SET = "parameters"
_ZIP_DATE = (2020, 1, 1, 0, 0, 0)   # fixed timestamps: the same system gives the same bytes
_TYPES = {"Real": "Real", "Integer": "Integer", "Boolean": "Boolean", "String": "String"}


def _type(var, label: str) -> str:
    try:
        return _TYPES[var.type]
    except KeyError:  # libcosim cannot load Enumeration or Binary connectors
        raise ConfigurationError(f"{label}: {var.type} variables cannot be written to an SSP "
                                 f"file") from None


def _value(var, value, label: str) -> str:
    value = coerce_value(var, value, label)
    if var.type == "Real":
        return repr(float(value))
    if var.type == "Boolean":
        return "true" if value else "false"
    return str(value)


def resource_names(system: System) -> dict:
    """{instance: archive path of its FMU}; one copy per FMU file, names made unique."""
    by_file, used, names = {}, set(), {}
    for inst in system.instances:
        key = str(Path(inst.fmu).resolve())
        if key not in by_file:
            name = Path(inst.fmu).name
            if name in used:
                name = f"{inst.name}_{name}"
            used.add(name)
            by_file[key] = f"resources/{name}"
        names[inst.name] = by_file[key]
    return names


def system_structure(system: System, step_size: float, stop_time: float | None = None,
                     name: str = "dualarm") -> str:
    """The SystemStructure.ssd text of ``system`` with the fixed step ``step_size`` [s]."""
    try:   # the one step-size rule of the FMUs and the masters
        step_size = check_step_size(step_size, "step_size")
    except TimingError as exc:
        raise ConfigurationError(str(exc)) from None
    infos = check_system(system)
    sources = resource_names(system)
    out = ['<?xml version="1.0" encoding="UTF-8"?>',
           f'<ssd:SystemStructureDescription xmlns:ssd="{NS_SSD}" xmlns:ssc="{NS_SSC}" '
           f'xmlns:ssv="{NS_SSV}" xmlns:osp="{NS_OSP}" name={quoteattr(name)} version="1.0">',
           f'  <ssd:System name={quoteattr(name)}>',
           '    <ssd:Elements>']
    for inst in system.instances:
        info = infos[inst.name]
        out.append(f'      <ssd:Component name={quoteattr(inst.name)} '
                   f'type="application/x-fmu-sharedlibrary" '
                   f'source={quoteattr(sources[inst.name])}>')
        out.append('        <ssd:Connectors>')
        bound = [info.variables[n] for n in inst.parameters]
        for var in [v for v in info.description.modelVariables
                    if v.causality in ("input", "output")] + bound:
            label = f"{inst.name}.{var.name}"
            out.append(f'          <ssd:Connector name={quoteattr(var.name)} '
                       f'kind="{var.causality}"><ssc:{_type(var, label)}/></ssd:Connector>')
        out.append('        </ssd:Connectors>')
        if inst.parameters:
            out += ['        <ssd:ParameterBindings>',
                    '          <ssd:ParameterBinding>',
                    '            <ssd:ParameterValues>',
                    f'              <ssv:ParameterSet version="1.0" '
                    f'name={quoteattr(PARAMETER_SET)}>',
                    '                <ssv:Parameters>']
            for pname, value in inst.parameters.items():
                var = info.variables[pname]
                label = f"{inst.name}.{pname}"
                out.append(f'                  <ssv:Parameter name={quoteattr(pname)}>'
                           f'<ssv:{_type(var, label)} '
                           f'value={quoteattr(_value(var, value, label))}/></ssv:Parameter>')
            out += ['                </ssv:Parameters>',
                    '              </ssv:ParameterSet>',
                    '            </ssd:ParameterValues>',
                    '          </ssd:ParameterBinding>',
                    '        </ssd:ParameterBindings>']
        out.append('      </ssd:Component>')
    out += ['    </ssd:Elements>', '    <ssd:Connections>']
    for c in system.connections:
        out.append(f'      <ssd:Connection startElement={quoteattr(c.src)} '
                   f'startConnector={quoteattr(c.src_var)} endElement={quoteattr(c.dst)} '
                   f'endConnector={quoteattr(c.dst_var)}/>')
    stop = "" if stop_time is None else f' stopTime="{float(stop_time)!r}"'
    out += ['    </ssd:Connections>',
            '  </ssd:System>',
            f'  <ssd:DefaultExperiment startTime="0.0"{stop}>',
            '    <ssd:Annotations>',
            f'      <ssc:Annotation type="{OSP_ANNOTATION}">',
            '        <osp:Algorithm>',
            f'          <osp:FixedStepAlgorithm baseStepSize="{float(step_size)!r}"/>',
            '        </osp:Algorithm>',
            '      </ssc:Annotation>',
            '    </ssd:Annotations>',
            '  </ssd:DefaultExperiment>',
            '</ssd:SystemStructureDescription>', '']
    return "\n".join(out)


def write_ssp(system: System, path: str | Path, step_size: float,
              stop_time: float | None = None, name: str | None = None) -> Path:
    """Write ``system`` as an SSP 1.0 archive (SSD + FMUs under resources/); return the path.

    Parameters
    ----------
    system : the instances, their parameter bindings (all written inline) and connections.
    path : the ``.ssp`` file to write (its folder is created).
    step_size : the fixed step [s], written to the OSP annotation libcosim reads.
    stop_time : [s], written to DefaultExperiment when given.
    name : the system's name (default: the file's stem).
    """
    path = Path(path)
    ssd = system_structure(system, step_size, stop_time, name or path.stem)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(path.name + ".part")
    with zipfile.ZipFile(tmp, "w", zipfile.ZIP_DEFLATED) as zf:
        zf.writestr(zipfile.ZipInfo(SSD_NAME, _ZIP_DATE), ssd,
                    compress_type=zipfile.ZIP_DEFLATED)
        written = set()
        for inst in system.instances:
            arcname = resource_names(system)[inst.name]
            if arcname in written:
                continue
            written.add(arcname)
            info = zipfile.ZipInfo(arcname, _ZIP_DATE)
            zf.writestr(info, Path(inst.fmu).read_bytes(), compress_type=zipfile.ZIP_STORED)
    tmp.replace(path)   # never leave a half-written archive under the final name
    return path

