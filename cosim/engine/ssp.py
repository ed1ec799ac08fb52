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

import io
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
#: OMSimulator's namespace and annotation type, as in the SSD files OMSimulator writes.
NS_OMS = "https://raw.githubusercontent.com/OpenModelica/OMSimulator/master/schema/oms.xsd"
OMS_ANNOTATION = "org.openmodelica"
#: {prefix: namespace}, registered with ElementTree under these usual prefixes (libcosim
#: matches them literally); a document declares the ones it uses.
NAMESPACES = {"ssd": NS_SSD, "ssc": NS_SSC, "ssv": NS_SSV, "ssm": NS_SSM, "osp": NS_OSP,
              "oms": NS_OMS}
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
    # OMSimulator takes a system's master algorithm and step from this annotation of the
    # ssd:System (its own exports write it; unverified here: OMSimulator is not installable).
    _element(ssd_system, "ssd:Annotations/ssc:Annotation", type=OMS_ANNOTATION)
    _element(ssd_system[-1][0], "oms:Annotations/oms:SimulationInformation/oms:FixedStepMaster",
             description="oms-ma", stepSize=repr(float(step_size)))
    stop = {} if stop_time is None else {"stopTime": repr(float(stop_time))}
    experiment = _element(root, "ssd:DefaultExperiment", startTime="0.0", **stop)
    annotation = _element(experiment, "ssd:Annotations/ssc:Annotation", type=OSP_ANNOTATION)
    _element(annotation, "osp:Algorithm/osp:FixedStepAlgorithm",
             baseStepSize=repr(float(step_size)))
    ET.indent(root, space="  ")
    return ('<?xml version="1.0" encoding="UTF-8"?>\n'
            + ET.tostring(root, encoding="unicode") + "\n")


def _start_texts(system: System, inst) -> dict:
    """{parameter: start text} of the bindings of ``inst``, written as in the SSD."""
    infos = check_system(system)
    return {p: _value(infos[inst.name].variables[p], v, f"{inst.name}.{p}")
            for p, v in inst.parameters.items()}


def fmu_declaring(fmu: bytes, starts: dict, label: str) -> bytes:
    """The FMI 2.0 FMU ``fmu`` (zip bytes) whose modelDescription.xml declares ``starts``
    ({parameter: start text}) as the start values of those parameters; every other entry is
    copied byte for byte. Raises ConfigurationError naming ``label`` for an FMI 3.0 FMU or a
    parameter it does not have."""
    source = zipfile.ZipFile(io.BytesIO(fmu))
    root = ET.fromstring(source.read("modelDescription.xml"))
    if root.get("fmiVersion") != "2.0":
        raise ConfigurationError(f"{label}: declare_starts writes FMI 2.0 model descriptions "
                                 f"only (this FMU is FMI {root.get('fmiVersion')})")
    missing = dict(starts)
    for var in root.iter("ScalarVariable"):
        if var.get("name") in missing and var.get("causality") == "parameter":
            next(iter(var)).set("start", missing.pop(var.get("name")))
    if missing:
        raise ConfigurationError(f"{label}: the FMU has no parameters {sorted(missing)}")
    out = io.BytesIO()
    with zipfile.ZipFile(out, "w", zipfile.ZIP_DEFLATED) as zf:
        for info in source.infolist():
            data = source.read(info)
            if info.filename == "modelDescription.xml":
                data = ET.tostring(root, encoding="UTF-8", xml_declaration=True)
            zf.writestr(info, data)
    return out.getvalue()


def write_ssp(system: System, path: str | Path, step_size: float,
              stop_time: float | None = None, name: str | None = None,
              declare_starts: bool = False) -> Path:
    """Write ``system`` as an SSP 1.0 archive (SSD + FMUs under resources/); return the path.

    Parameters
    ----------
    system : the instances, their parameter bindings (all written inline) and connections.
    path : the ``.ssp`` file to write (its folder is created).
    step_size : the fixed step [s], written to the OSP annotation libcosim reads.
    stop_time : [s], written to DefaultExperiment when given.
    name : the system's name (default: the file's stem).
    declare_starts : also write each component's bindings into the start values of its FMU
        inside the archive (FMI 2.0 FMUs, each used by one component), so that a host which
        ignores the bindings (fmpy's ``simulate_ssp``, Ecos without ``--parameterSet``) runs
        the same system, provided the FMU runs with its declared start values (this project's
        FMUs do; most FMUs keep their compiled defaults whatever the XML says). The SSD is
        the same either way.
    """
    path = Path(path)
    ssd = system_structure(system, step_size, stop_time, name or path.stem)
    path.parent.mkdir(parents=True, exist_ok=True)
    names = resource_names(system)
    files: dict = {}        # archive name -> FMU bytes, checked before anything is written
    for inst in system.instances:
        arcname = names[inst.name]
        sharing = [i for i in system.instances if names[i.name] == arcname]
        if declare_starts and len(sharing) > 1 and any(i.parameters for i in sharing):
            raise ConfigurationError(f"declare_starts: instances {[i.name for i in sharing]} "
                                     f"share the FMU {arcname}; each needs its own file")
        if arcname not in files:
            data = Path(inst.fmu).read_bytes()
            if declare_starts and inst.parameters:
                data = fmu_declaring(data, _start_texts(system, inst), inst.name)
            files[arcname] = data
    tmp = path.with_name(path.name + ".part")
    with zipfile.ZipFile(tmp, "w", zipfile.ZIP_DEFLATED) as zf:
        zf.writestr(zipfile.ZipInfo(SSD_NAME, _ZIP_DATE), ssd,
                    compress_type=zipfile.ZIP_DEFLATED)
        for arcname, data in files.items():
            zf.writestr(zipfile.ZipInfo(arcname, _ZIP_DATE), data,
                        compress_type=zipfile.ZIP_STORED)
    tmp.replace(path)   # never leave a half-written archive under the final name
    return path

