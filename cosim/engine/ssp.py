"""SSP 1.0 system files written from a ``System`` (cosim/engine/system.py, the one definition).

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

The annotation is the form libcosim's SSP parser reads (it looks for
``osp:Algorithm/osp:FixedStepAlgorithm@baseStepSize`` under the DefaultExperiment's
annotations). libcosim's parser matches the literal prefixes ``ssd:``, ``ssc:``, ``ssv:`` and
``osp:``, so the prefixes here are fixed: the document is built with ElementTree, with these
prefixes (and ``ssm:``) registered for their namespaces (``NAMESPACES``). The SSD validates
against the SSP 1.0 XSD that fmpy ships (tests/test_ssp.py). The archive is deterministic:
same system, same bytes.

Values are written exactly: Real with ``repr`` (the shortest string that round-trips), Integer as
a decimal, Boolean as ``true``/``false``.
"""

from __future__ import annotations

import xml.etree.ElementTree as ET
import zipfile
from pathlib import Path

from dualarm.errors import TimingError
from dualarm.timing import check_step_size

from .system import ConfigurationError, System, check_system, coerce_value

NS_SSD = "http://ssp-standard.org/SSP1/SystemStructureDescription"
NS_SSC = "http://ssp-standard.org/SSP1/SystemStructureCommon"
NS_SSV = "http://ssp-standard.org/SSP1/SystemStructureParameterValues"
NS_SSM = "http://ssp-standard.org/SSP1/SystemStructureParameterMapping"
NS_OSP = "http://opensimulationplatform.com/SSP/OSPAnnotations"
#: {prefix: namespace}, registered with ElementTree under these usual prefixes (libcosim
#: matches them literally); a document declares the ones it uses.
NAMESPACES = {"ssd": NS_SSD, "ssc": NS_SSC, "ssv": NS_SSV, "ssm": NS_SSM, "osp": NS_OSP}
#: The annotation type libcosim reads the fixed step from.
OSP_ANNOTATION = "com.opensimulationplatform"
SSD_NAME = "SystemStructure.ssd"
#: The name of the one parameter set of an archive: every component's inline bindings carry it
#: (Ecos: ``--parameterSet parameters``).
PARAMETER_SET = "parameters"
_ZIP_DATE = (2020, 1, 1, 0, 0, 0)   # fixed timestamps: the same system gives the same bytes
_TYPES = {"Real": "Real", "Integer": "Integer", "Boolean": "Boolean", "String": "String"}

for _prefix, _uri in NAMESPACES.items():
    ET.register_namespace(_prefix, _uri)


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


def _element(parent: ET.Element, path: str, **attrs: str) -> ET.Element:
    """The elements of ``path`` ("ssd:A/ssv:B", prefixes of ``NAMESPACES``), each inside the
    one before, under ``parent``; the last gets ``attrs`` (in their order) and is returned."""
    for tag in path.split("/"):
        prefix, local = tag.split(":")
        parent = ET.SubElement(parent, f"{{{NAMESPACES[prefix]}}}{local}")
    parent.attrib.update(attrs)
    return parent


def system_structure(system: System, step_size: float, stop_time: float | None = None,
                     name: str = "dualarm") -> str:
    """The SystemStructure.ssd text of ``system`` with the fixed step ``step_size`` [s]."""
    try:   # the one step-size rule of the FMUs and the masters
        step_size = check_step_size(step_size, "step_size")
    except TimingError as exc:
        raise ConfigurationError(str(exc)) from None
    infos = check_system(system)
    sources = resource_names(system)
    root = ET.Element(f"{{{NS_SSD}}}SystemStructureDescription", name=name, version="1.0")
    ssd_system = _element(root, "ssd:System", name=name)
    elements = _element(ssd_system, "ssd:Elements")
    for inst in system.instances:
        info = infos[inst.name]
        component = _element(elements, "ssd:Component", name=inst.name,
                             type="application/x-fmu-sharedlibrary", source=sources[inst.name])
        connectors = _element(component, "ssd:Connectors")
        bound = [info.variables[n] for n in inst.parameters]
        for var in [v for v in info.description.modelVariables
                    if v.causality in ("input", "output")] + bound:
            connector = _element(connectors, "ssd:Connector", name=var.name, kind=var.causality)
            _element(connector, f"ssc:{_type(var, f'{inst.name}.{var.name}')}")
        if inst.parameters:
            parameters = _element(_element(
                component, "ssd:ParameterBindings/ssd:ParameterBinding/ssd:ParameterValues/"
                "ssv:ParameterSet", version="1.0", name=PARAMETER_SET), "ssv:Parameters")
            for pname, value in inst.parameters.items():
                var = info.variables[pname]
                label = f"{inst.name}.{pname}"
                _element(_element(parameters, "ssv:Parameter", name=pname),
                         f"ssv:{_type(var, label)}", value=_value(var, value, label))
    connections = _element(ssd_system, "ssd:Connections")
    for c in system.connections:
        _element(connections, "ssd:Connection", startElement=c.src, startConnector=c.src_var,
                 endElement=c.dst, endConnector=c.dst_var)
    stop = {} if stop_time is None else {"stopTime": repr(float(stop_time))}
    experiment = _element(root, "ssd:DefaultExperiment", startTime="0.0", **stop)
    annotation = _element(experiment, "ssd:Annotations/ssc:Annotation", type=OSP_ANNOTATION)
    _element(annotation, "osp:Algorithm/osp:FixedStepAlgorithm",
             baseStepSize=repr(float(step_size)))
    ET.indent(root, space="  ")
    return ('<?xml version="1.0" encoding="UTF-8"?>\n'
            + ET.tostring(root, encoding="unicode") + "\n")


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

