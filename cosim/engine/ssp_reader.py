"""SSP 1.0 archives read into a system the master runs (``System.from_ssp``, docs/ssp.md).

    read = read_ssp("system.ssp", describe=model_info, coerce=coerce_value)
    read.system            # System.from_dict form: instances, connections, step order
    read.start_time, read.stop_time, read.step_size      # None where the file has none

An archive is a zip with ``SystemStructure.ssd`` at its top (or the unpacked folder, or the
.ssd file itself); paths in it are relative to the SSD. What is read:
- ``ssd:Component`` of type application/x-fmu-sharedlibrary (FMI 2.0 or 3.0 Co-Simulation),
  its ``ssd:Connectors`` (checked against the FMU: name, kind, type, unit) and its
  ``ssd:ParameterBindings``;
- ``ssd:Connection`` between a component's output and a component's input (Real, Integer or
  Boolean, both ends of one type), with ``ssc:LinearTransformation`` and, unless
  ``suppressUnitConversion``, the conversion between the ends' units (SSP 1.0: the unit
  conversion first, then factor * x + offset); from a system connector of kind parameter to
  a component's parameter (the value, converted and transformed, becomes the binding);
- ``ssd:ParameterBinding``: inline ``ssd:ParameterValues/ssv:ParameterSet`` or ``source=`` an
  .ssv file of the archive, with ``prefix`` prepended to every name of the set before the
  names are resolved (a system binding names ``component.parameter`` or a system connector),
  ``ssv:Real`` (with its unit converted to the parameter's), ``Integer``, ``Boolean``,
  ``String``. Bindings apply in file order, a system's after its components' (a later
  value wins);
- ``ssd:Units``/``ssv:Units`` (``ssc:Unit``/``ssc:BaseUnit``), the FMUs' own unit
  definitions where the SSD has none;
- ``ssd:DefaultExperiment`` startTime and stopTime, and the step of the OSP annotation
  (``osp:FixedStepAlgorithm baseStepSize``, as libcosim reads it).

Geometry (``ssd:ElementGeometry``, ``ConnectorGeometry``, ``ConnectionGeometry``,
``SystemGeometry``, ``GraphicalElements``) only draws the system and is skipped. An annotation
of another type than OSP's is skipped with a warning (``read.warnings``, in metrics.json).
Everything else the standard allows is refused with one ConfigurationError line naming the
element, the file and its line: nested systems, signal dictionaries, components that are not
FMUs or are Model Exchange, connectors of kind inout or calculatedParameter, system input and
output connectors, Enumeration and Binary types, the mapping transformations, parameter
mappings (.ssm), other parameter-source types, sources relative to the component, SSP 2.0.

system.py imports this module (``System.from_ssp``), so this one takes the FMU reader and
the value parser as arguments (``describe``, ``coerce``: cosim.engine.system's model_info and
coerce_value) instead of importing them, and holds the SSP 1.0 namespace URIs itself
(cosim.engine.ssp, the writer, imports system.py; tests/test_ssp_reader.py holds the two
to the same URIs).
"""

from __future__ import annotations

import math
import tempfile
import xml.etree.ElementTree as ET
import zipfile
from dataclasses import dataclass, field
from pathlib import Path, PurePosixPath
from typing import Any, Callable
from xml.parsers import expat

from .errors import ConfigurationError
from .scratch import process_root
from .step_order import gauss_seidel_order, independent_outputs
from .transform import transformed

NS = {"ssd": "http://ssp-standard.org/SSP1/SystemStructureDescription",
      "ssc": "http://ssp-standard.org/SSP1/SystemStructureCommon",
      "ssv": "http://ssp-standard.org/SSP1/SystemStructureParameterValues",
      "ssm": "http://ssp-standard.org/SSP1/SystemStructureParameterMapping",
      "ssb": "http://ssp-standard.org/SSP1/SystemStructureSignalDictionary",
      "osp": "http://opensimulationplatform.com/SSP/OSPAnnotations"}
_PREFIX = {uri: p for p, uri in NS.items()}
SSD_NAME = "SystemStructure.ssd"
FMU_TYPE = "application/x-fmu-sharedlibrary"
PARAMETER_SET_TYPE = "application/x-ssp-parameter-set"
OSP_ANNOTATION = "com.opensimulationplatform"
#: OMSimulator's annotation type. cosim's writer repeats the OSP step there for OMSimulator;
#: the reader takes the step from the OSP annotation only (an archive with no OSP step asks
#: for --step-size), and skips this one without a warning.
OMS_ANNOTATION = "org.openmodelica"
#: Elements that only draw the system: skipped.
GEOMETRY = {"ElementGeometry", "ConnectorGeometry", "ConnectionGeometry", "SystemGeometry",
            "GraphicalElements"}
TYPES = ("Real", "Integer", "Boolean", "String")
BASE_UNITS = ("kg", "m", "s", "A", "K", "mol", "cd", "rad")


def _q(prefix: str, local: str) -> str:
    return f"{{{NS[prefix]}}}{local}"


@dataclass
class _Xml:
    """One parsed file: its root, the line of every element, its name for messages."""

    root: ET.Element
    lines: dict
    name: str

    def where(self, el: ET.Element) -> str:
        """'SystemStructure.ssd line 12, <ssd:Component name="plant">'."""
        uri, _, local = el.tag[1:].partition("}") if el.tag.startswith("{") else ("", "",
                                                                                 el.tag)
        tag = f"{_PREFIX.get(uri, uri or '')}{':' if uri else ''}{local}"
        name = el.get("name")
        label = f'<{tag} name="{name}">' if name is not None else f"<{tag}>"
        return f"{self.name} line {self.lines.get(el, '?')}, {label}"

    def fail(self, el: ET.Element, message: str) -> ConfigurationError:
        """The one-line error at ``el`` (a wrapped message, e.g. fmpy's list of a model
        description's problems, folded onto the line)."""
        return ConfigurationError(f"{self.where(el)}: " + " ".join(message.split()))


def _parse(data: bytes, name: str) -> _Xml:
    """The XML ``data`` as an ElementTree with the line of each element (expat)."""
    builder, lines = ET.TreeBuilder(), {}
    parser = expat.ParserCreate(namespace_separator="}")

    def tag(raw: str) -> str:
        return "{" + raw if "}" in raw else raw

    def start(raw, attrs):
        el = builder.start(tag(raw), {tag(k): v for k, v in attrs.items()})
        lines[el] = parser.CurrentLineNumber

    parser.StartElementHandler = start
    parser.EndElementHandler = lambda raw: builder.end(tag(raw))
    parser.CharacterDataHandler = builder.data
    try:
        parser.Parse(data, True)
    except expat.ExpatError as exc:
        raise ConfigurationError(f"{name} is not well-formed XML ({exc})") from None
    return _Xml(builder.close(), lines, name)


def _local(el: ET.Element, prefix: str | None = None) -> str | None:
    """The local name of ``el`` when it is in the namespace of ``prefix`` (any SSP one when
    None), else None."""
    if not el.tag.startswith("{"):
        return None
    uri, _, local = el.tag[1:].partition("}")
    if prefix is not None:
        return local if uri == NS[prefix] else None
    return local if uri in _PREFIX else None


@dataclass
class Unit:
    """value_SI = factor * value + offset; ``exponents`` of the SI base units."""

    exponents: tuple
    factor: float = 1.0
    offset: float = 0.0


@dataclass
class _Connector:
    kind: str
    type: str | None
    unit: str | None
    element: ET.Element


@dataclass
class _Component:
    name: str
    fmu: Path
    info: Any
    element: ET.Element
    connectors: dict = field(default_factory=dict)
    parameters: dict = field(default_factory=dict)


@dataclass
class SspRead:
    """What ``read_ssp`` found: the system (``System.from_dict`` form), the experiment's
    times (None where the file gives none), the Gauss-Seidel order (None: open, with
    ``order_problem`` saying why), the skipped annotations."""

    path: Path
    system: dict
    start_time: float | None
    stop_time: float | None
    step_size: float | None
    order: tuple | None
    order_problem: str | None
    warnings: list


def _unpack(path: Path) -> Path:
    """The folder holding the SSD: ``path`` itself, its folder (an .ssd file), or the archive
    unpacked into a temporary folder kept until the process exits (the FMUs run from it)."""
    if path.is_dir():
        if not (path / SSD_NAME).is_file():
            raise ConfigurationError(f"{path} is a folder without {SSD_NAME} (an unpacked SSP "
                                     f"has it at its top)")
        return path
    if path.suffix.lower() == ".ssd":
        return path.parent
    try:
        with zipfile.ZipFile(path) as zf:
            names = zf.namelist()
            bad = [n for n in names if PurePosixPath(n).is_absolute() or ".." in
                   PurePosixPath(n).parts]
            if bad:
                raise ConfigurationError(f"{path}: member {bad[0]!r} points outside the "
                                         f"archive")
            if SSD_NAME not in names:
                raise ConfigurationError(f"{path} has no {SSD_NAME} at its top (an SSP 1.0 "
                                         f"archive holds it there)")
            corrupt = zf.testzip()
            if corrupt is not None:
                raise ConfigurationError(f"{path} is corrupt: {corrupt} fails its CRC check")
            dest = Path(tempfile.mkdtemp(dir=process_root("cosim_ssp_")))
            zf.extractall(dest)
            return dest
    except (zipfile.BadZipFile, OSError) as exc:
        raise ConfigurationError(f"cannot read {path} as an SSP archive: {exc}") from None


def _number(xml: _Xml, el: ET.Element, attr: str, default: float | None = None,
            finite: bool = True) -> float | None:
    text = el.get(attr)
    if text is None:
        return default
    try:
        value = float(text)
    except ValueError:
        raise xml.fail(el, f"{attr}={text!r} is not a number") from None
    if finite and not math.isfinite(value):
        raise xml.fail(el, f"{attr}={text!r} is not finite")
    return value


def _var_unit(var: Any) -> str | None:
    """An FMU variable's unit: its own, else its declared type's."""
    return getattr(var, "unit", None) or getattr(getattr(var, "declaredType", None), "unit",
                                                 None)


def _boolean(xml: _Xml, el: ET.Element, text: str, what: str) -> bool:
    table = {"true": True, "1": True, "false": False, "0": False}
    if text.strip() not in table:
        raise xml.fail(el, f"{what}={text!r} is not an xs:boolean (true, false, 1, 0)")
    return table[text.strip()]


class _Reader:
    """One read of one SSD (``read_ssp``)."""

    def __init__(self, path: Path, describe: Callable, coerce: Callable):
        self.path = path
        self.root = _unpack(path)
        ssd = path if path.suffix.lower() == ".ssd" and path.is_file() else self.root / SSD_NAME
        self.xml = _parse(ssd.read_bytes(), ssd.name)
        self.describe, self.coerce = describe, coerce
        self.units: dict = {}
        self.components: dict = {}
        self.system_connectors: dict = {}
        self.system_values: dict = {}
        self.connections: list = []
        self.warnings: list = []
        self.start = self.stop = self.step = None

    # --- helpers
    def skip_annotations(self, xml: _Xml, el: ET.Element) -> None:
        for a in el:
            kind = a.get("type")
            if kind not in (OSP_ANNOTATION, OMS_ANNOTATION):
                self.warnings.append(f"{xml.where(a)}: annotation of type {kind!r} skipped")

    def other_child(self, xml: _Xml, child: ET.Element, parent: str) -> None:
        """A child that is none of the ones its parent reads: geometry is skipped, annotations
        are skipped with a warning, anything else is refused."""
        local = _local(child, "ssd") or _local(child, "ssv")
        if local in GEOMETRY:
            return
        if local == "Annotations":
            self.skip_annotations(xml, child)
            return
        raise self.refuse_unknown(xml, child, parent)

    def refuse_unknown(self, xml: _Xml, el: ET.Element, what: str) -> ConfigurationError:
        if _local(el) is None:
            return xml.fail(el, f"is not an SSP 1.0 element (in {what})")
        return xml.fail(el, f"is not supported by cosim (in {what}; docs/ssp.md)")

    # --- the file
    def read(self) -> None:
        xml, top = self.xml, self.xml.root
        if _local(top, "ssd") != "SystemStructureDescription":
            raise xml.fail(top, "is not an ssd:SystemStructureDescription (SSP 1.0)")
        if top.get("version") != "1.0":
            raise xml.fail(top, f"version={top.get('version')!r}: cosim reads SSP 1.0")
        systems = [el for el in top if _local(el, "ssd") == "System"]
        for el in top:
            local = _local(el, "ssd")
            if local == "Units":
                self.read_units(xml, el, self.units)
            elif local == "DefaultExperiment":
                self.read_experiment(el)
            elif local == "Annotations":
                self.skip_annotations(xml, el)
            elif local != "System":
                raise self.refuse_unknown(xml, el, "ssd:SystemStructureDescription")
        if len(systems) != 1:
            raise xml.fail(top, f"has {len(systems)} ssd:System elements, SSP 1.0 one")
        self.read_system(systems[0])

    def read_units(self, xml: _Xml, el: ET.Element, into: dict) -> None:
        for unit in el:
            if _local(unit, "ssc") != "Unit" or unit.get("name") is None:
                raise xml.fail(unit, "is not an ssc:Unit with a name")
            base = unit.find(_q("ssc", "BaseUnit"))
            if base is None:
                raise xml.fail(unit, "has no ssc:BaseUnit")
            exps = []
            for b in BASE_UNITS:
                text = base.get(b, "0")
                try:
                    exps.append(int(text))
                except ValueError:
                    raise xml.fail(base, f"{b}={text!r} is not an integer exponent") from None
            factor = _number(xml, base, "factor", 1.0)
            if factor == 0:
                raise xml.fail(base, "factor=0 cannot convert a value")
            into[unit.get("name")] = Unit(tuple(exps), factor, _number(xml, base, "offset", 0.0))

    def read_experiment(self, el: ET.Element) -> None:
        xml = self.xml
        self.start = _number(xml, el, "startTime")
        self.stop = _number(xml, el, "stopTime")
        for child in el:
            if _local(child, "ssd") != "Annotations":
                raise self.refuse_unknown(xml, child, "ssd:DefaultExperiment")
            self.skip_annotations(xml, child)
            for a in child:
                if a.get("type") != OSP_ANNOTATION:
                    continue
                for algorithm in a:
                    fixed = [f for f in algorithm if _local(f, "osp") == "FixedStepAlgorithm"]
                    if _local(algorithm, "osp") != "Algorithm" or len(fixed) != len(algorithm):
                        raise xml.fail(algorithm, "is not an osp:Algorithm holding an "
                                                  "osp:FixedStepAlgorithm (the one OSP "
                                                  "annotation cosim reads)")
                    for f in fixed:
                        self.step = _number(xml, f, "baseStepSize")
                        if self.step is None or self.step <= 0:
                            raise xml.fail(f, "needs a baseStepSize > 0")

    # --- the system
    def read_system(self, system: ET.Element) -> None:
        xml = self.xml
        bindings, connections = [], []
        children = {}
        for el in system:
            local = _local(el, "ssd")
            if local in ("Connectors", "ParameterBindings", "Elements", "Connections"):
                children[local] = el
            elif local == "SignalDictionaries":
                raise xml.fail(el, "signal dictionaries are not supported by cosim")
            else:
                self.other_child(xml, el, "ssd:System")
        for c in children.get("Connectors", []):
            self.read_system_connector(c)
        for el in children.get("Elements", []):
            local = _local(el, "ssd")
            if local == "Component":
                self.read_component(el, bindings)
            elif local == "System":
                raise xml.fail(el, "nested systems are not supported by cosim (flatten the "
                                   "system into one ssd:System)")
            elif local == "SignalDictionaryReference":
                raise xml.fail(el, "signal dictionaries are not supported by cosim")
            else:
                raise self.refuse_unknown(xml, el, "ssd:Elements")
        if not self.components:
            raise xml.fail(system, "has no ssd:Component")
        for b in children.get("ParameterBindings", []):
            bindings.append((None, b))
        for scope, b in bindings:           # the components' first, then the system's
            self.read_binding(scope, b)
        for el in children.get("Connections", []):
            if _local(el, "ssd") != "Connection":
                raise self.refuse_unknown(xml, el, "ssd:Connections")
            connections.append(el)
        for el in connections:
            self.read_connection(el)

    def read_system_connector(self, el: ET.Element) -> None:
        xml = self.xml
        if _local(el, "ssd") != "Connector":
            raise self.refuse_unknown(xml, el, "ssd:Connectors")
        kind = el.get("kind")
        if kind != "parameter":
            raise xml.fail(el, f"a system connector of kind {kind!r} is not supported by "
                               f"cosim (the system's own connectors can be parameters only: "
                               f"a top-level system has nothing outside to feed or read it)")
        ctype, unit = self.connector_type(xml, el)
        self.system_connectors[el.get("name")] = _Connector(kind, ctype, unit, el)

    def connector_type(self, xml: _Xml, el: ET.Element) -> tuple:
        """(type or None, unit or None) of a connector; refuses Enumeration and Binary."""
        ctype = unit = None
        for child in el:
            local = _local(child, "ssc")
            if local in TYPES:
                ctype, unit = local, child.get("unit")
            elif local in ("Enumeration", "Binary"):
                raise xml.fail(el, f"connectors of type ssc:{local} are not supported by cosim")
            else:
                self.other_child(xml, child, "ssd:Connector")
        return ctype, unit

    # --- components
    def read_component(self, el: ET.Element, bindings: list) -> None:
        xml = self.xml
        name = el.get("name")
        if not name or "." in name or name in self.components:
            raise xml.fail(el, "needs a name that is unique and has no '.' (cosim names "
                               "columns and parameters component.variable)")
        kind = el.get("type", FMU_TYPE)
        if kind != FMU_TYPE:
            raise xml.fail(el, f"type={kind!r}: cosim runs FMU components only ({FMU_TYPE})")
        if el.get("implementation", "any") == "ModelExchange":
            raise xml.fail(el, "implementation='ModelExchange': cosim's master runs "
                               "Co-Simulation FMUs only")
        source = el.get("source")
        if not source:
            raise xml.fail(el, "has no source")
        if "://" in source or source.startswith("file:") or PurePosixPath(source).is_absolute():
            raise xml.fail(el, f"source={source!r}: cosim reads FMUs inside the archive only "
                               f"(a path relative to the SSD)")
        fmu = self.root / source
        if ".." in PurePosixPath(source).parts or not fmu.exists():
            raise xml.fail(el, f"source={source!r} is not a file of the archive")
        try:
            info = self.describe(fmu)
        except ConfigurationError as exc:
            raise xml.fail(el, str(exc)) from None
        comp = _Component(name, fmu, info, el)
        self.components[name] = comp
        for child in el:
            local = _local(child, "ssd")
            if local == "Connectors":
                for c in child:
                    self.read_connector(comp, c)
            elif local == "ParameterBindings":
                bindings.extend((name, b) for b in child)
            else:
                self.other_child(xml, child, "ssd:Component")

    def read_connector(self, comp: _Component, el: ET.Element) -> None:
        xml = self.xml
        if _local(el, "ssd") != "Connector":
            raise self.refuse_unknown(xml, el, "ssd:Connectors")
        name, kind = el.get("name"), el.get("kind")
        if kind not in ("input", "output", "parameter"):
            raise xml.fail(el, f"kind={kind!r}: cosim connects inputs, outputs and "
                               f"parameters only")
        var = comp.info.variables.get(name)
        if var is None:
            raise xml.fail(el, f"{comp.info.path.name} has no variable {name!r}")
        if var.causality != kind:
            raise xml.fail(el, f"kind={kind!r}, but {name} is a {var.causality} of "
                               f"{comp.info.path.name}")
        ctype, unit = self.connector_type(xml, el)
        if ctype is not None and ctype != var.type:
            raise xml.fail(el, f"is ssc:{ctype}, but {name} is a {var.type} of "
                               f"{comp.info.path.name}")
        comp.connectors[name] = _Connector(kind, var.type, unit or _var_unit(var),
                                           el)

    def end(self, comp: _Component, name: str, el: ET.Element) -> _Connector:
        """The connector ``name`` of ``comp``: declared in the SSD, or the FMU's variable."""
        if name in comp.connectors:
            return comp.connectors[name]
        var = comp.info.variables.get(name)
        if var is None:
            raise self.xml.fail(el, f"component {comp.name} has no connector {name!r}")
        return _Connector(var.causality, var.type, _var_unit(var), el)

    # --- units
    def unit(self, name: str, comp: _Component | None, el: ET.Element,
             local: dict | None = None) -> Unit:
        if local and name in local:
            return local[name]
        if name in self.units:
            return self.units[name]
        for d in getattr(comp.info.description, "unitDefinitions", None) or [] if comp else []:
            if d.name == name:
                b = d.baseUnit
                if b is None:
                    break
                return Unit(tuple(int(getattr(b, x, 0) or 0) for x in BASE_UNITS),
                            float(b.factor), float(b.offset))
        raise self.xml.fail(el, f"unit {name!r} has no definition (ssd:Units, or the FMU's "
                                f"UnitDefinitions)")

    def conversion(self, src_unit, src_comp, dst_unit, dst_comp, el, local=None):
        """(f_s, o_s, f_d, o_d) between two units, None when there is nothing to convert."""
        if not src_unit or not dst_unit or src_unit == dst_unit:
            return None
        s = self.unit(src_unit, src_comp, el, local)
        d = self.unit(dst_unit, dst_comp, el)
        if s.exponents != d.exponents:
            raise self.xml.fail(el, f"units {src_unit!r} and {dst_unit!r} have different SI "
                                    f"base units: no conversion between them")
        if (s.factor, s.offset) == (d.factor, d.offset):
            return None
        return (s.factor, s.offset, d.factor, d.offset)

    # --- parameter bindings
    def read_binding(self, scope: str | None, el: ET.Element) -> None:
        xml = self.xml
        if _local(el, "ssd") != "ParameterBinding":
            raise self.refuse_unknown(xml, el, "ssd:ParameterBindings")
        kind = el.get("type", PARAMETER_SET_TYPE)
        if kind != PARAMETER_SET_TYPE:
            raise xml.fail(el, f"type={kind!r}: cosim reads SSP parameter sets "
                               f"({PARAMETER_SET_TYPE}) only")
        if el.get("sourceBase", "SSD") != "SSD":
            raise xml.fail(el, "sourceBase='component' (a parameter file inside the FMU) is "
                               "not supported by cosim")
        prefix, source = el.get("prefix", ""), el.get("source")
        inline = None
        for child in el:
            local = _local(child, "ssd")
            if local == "ParameterValues":
                sets = list(child)
                if len(sets) != 1 or _local(sets[0], "ssv") != "ParameterSet":
                    raise xml.fail(child, "must hold one ssv:ParameterSet")
                inline = sets[0]
            elif local == "ParameterMapping":
                raise xml.fail(child, "parameter mappings (ssm) are not supported by cosim")
            else:
                self.other_child(xml, child, "ssd:ParameterBinding")
        if (source is None) == (inline is None):
            raise xml.fail(el, "needs either source= or ssd:ParameterValues (one of them)")
        if source is not None:
            if "://" in source or source.startswith("file:") or \
                    PurePosixPath(source).is_absolute() or ".." in PurePosixPath(source).parts:
                raise xml.fail(el, f"source={source!r}: cosim reads parameter files inside "
                                   f"the archive only (a path relative to the SSD)")
            file = self.root / source
            if not file.is_file():
                raise xml.fail(el, f"source={source!r} is not a file of the archive")
            ssv = _parse(file.read_bytes(), source)
            if _local(ssv.root, "ssv") != "ParameterSet":
                raise ssv.fail(ssv.root, "is not an ssv:ParameterSet")
            self.read_set(ssv, ssv.root, scope, prefix)
        else:
            self.read_set(xml, inline, scope, prefix)

    def read_set(self, xml: _Xml, pset: ET.Element, scope: str | None, prefix: str) -> None:
        if pset.get("version", "1.0") != "1.0":
            raise xml.fail(pset, f"version={pset.get('version')!r}: cosim reads SSP 1.0 "
                                 f"parameter sets")
        local_units: dict = {}
        parameters = []
        for child in pset:
            local = _local(child, "ssv")
            if local == "Units":
                self.read_units(xml, child, local_units)
            elif local == "Parameters":
                parameters = list(child)
            elif local == "Enumerations":
                raise xml.fail(child, "enumerations are not supported by cosim")
            else:
                self.other_child(xml, child, "ssv:ParameterSet")
        for p in parameters:
            self.read_parameter(xml, p, scope, prefix, local_units)

    def read_parameter(self, xml: _Xml, p: ET.Element, scope: str | None, prefix: str,
                       local_units: dict) -> None:
        if _local(p, "ssv") != "Parameter" or not p.get("name"):
            raise xml.fail(p, "is not an ssv:Parameter with a name")
        values = [v for v in p if _local(v, "ssv") in TYPES + ("Enumeration", "Binary")]
        for child in p:
            if child not in values:
                self.other_child(xml, child, "ssv:Parameter")
        if len(values) != 1:
            raise xml.fail(p, "needs one value element (ssv:Real, Integer, Boolean, String)")
        value_el = values[0]
        vtype = _local(value_el, "ssv")
        if vtype in ("Enumeration", "Binary"):
            raise xml.fail(value_el, f"parameters of type ssv:{vtype} are not supported by "
                                     f"cosim")
        name = prefix + p.get("name")
        target = self.parameter_target(xml, p, scope, name)
        ttype, tunit, comp = target[1], target[2], target[3]
        if vtype != ttype:
            raise xml.fail(value_el, f"is ssv:{vtype}, but {name} is {ttype}")
        text = value_el.get("value")
        if text is None:
            raise xml.fail(value_el, "has no value")
        value = self.value(xml, value_el, vtype, text)
        if vtype == "Real":
            conv = self.conversion(value_el.get("unit"), comp, tunit, comp, value_el,
                                   local_units)
            value = transformed(value, conv)
        self.assign(target, value, xml, value_el)

    def value(self, xml: _Xml, el: ET.Element, vtype: str, text: str) -> Any:
        if vtype == "Real":
            return _number(xml, el, "value")
        if vtype == "Integer":
            try:
                return int(text)
            except ValueError:
                raise xml.fail(el, f"value={text!r} is not an integer") from None
        if vtype == "Boolean":
            return _boolean(xml, el, text, "value")
        return text

    def parameter_target(self, xml: _Xml, el: ET.Element, scope: str | None,
                         name: str) -> tuple:
        """(where, type, unit, component) of a parameter named ``name`` in a binding of
        ``scope`` (a component, or None: the system)."""
        if scope is None and name in self.system_connectors:
            c = self.system_connectors[name]
            return (("system", name), c.type or "Real", c.unit, None)
        if scope is None:
            comp_name, dot, var_name = name.partition(".")
            if not dot or comp_name not in self.components:
                raise xml.fail(el, f"{name!r} names no system connector and no "
                                   f"component.parameter (a prefix, if any, is included)")
        else:
            comp_name, var_name = scope, name
        comp = self.components[comp_name]
        var = comp.info.variables.get(var_name)
        if var is None or var.causality != "parameter":
            what = "no variable" if var is None else f"a {var.causality}, not a parameter,"
            raise xml.fail(el, f"{comp_name} has {what} {var_name!r} "
                               f"({comp.info.path.name})")
        if var.type not in TYPES:
            raise xml.fail(el, f"{comp_name}.{var_name} is a {var.type}, which cosim does not "
                               f"bind")
        unit = comp.connectors[var_name].unit if var_name in comp.connectors else \
            _var_unit(var)
        return (("component", comp_name, var_name, var), var.type, unit, comp)

    def assign(self, target: tuple, value: Any, xml: _Xml, el: ET.Element) -> None:
        """Bind ``value`` where ``target`` (parameter_target) says; a value the FMU's type
        refuses is an error at ``el``."""
        where = target[0]
        if where[0] == "system":
            self.system_values[where[1]] = value
            return
        _, comp_name, var_name, var = where
        try:
            value = self.coerce(var, value, f"{comp_name}.{var_name}")
        except ConfigurationError as exc:
            raise xml.fail(el, str(exc)) from None
        self.components[comp_name].parameters[var_name] = value

    # --- connections
    def read_connection(self, el: ET.Element) -> None:
        xml = self.xml
        start_el, start_c = el.get("startElement"), el.get("startConnector")
        end_el, end_c = el.get("endElement"), el.get("endConnector")
        if not start_c or not end_c:
            raise xml.fail(el, "needs startConnector and endConnector")
        suppress = _boolean(xml, el, el.get("suppressUnitConversion", "false"),
                            "suppressUnitConversion")
        factor, offset, seen = 1.0, 0.0, False
        for child in el:
            local = _local(child, "ssc")
            if local == "LinearTransformation":
                factor = _number(xml, child, "factor", 1.0)
                offset = _number(xml, child, "offset", 0.0)
                seen = True
            elif local in ("BooleanMappingTransformation", "IntegerMappingTransformation",
                           "EnumerationMappingTransformation"):
                raise xml.fail(child, f"ssc:{local} is not supported by cosim (only "
                                      f"ssc:LinearTransformation)")
            else:
                self.other_child(xml, child, "ssd:Connection")
        src = self.connection_end(el, start_el, start_c)
        dst = self.connection_end(el, end_el, end_c)
        (src_comp, src_conn), (dst_comp, dst_conn) = src, dst
        if dst_comp is None:
            raise xml.fail(el, f"ends at the system connector {end_c!r}: cosim's system "
                               f"connectors are parameters, which nothing inside sets")
        kinds = (src_conn.kind, dst_conn.kind)
        if src_comp is None:
            if dst_conn.kind != "parameter":
                raise xml.fail(el, f"connects the system parameter {start_c!r} to the "
                                   f"{dst_conn.kind} {end_el}.{end_c}: cosim binds system "
                                   f"parameters to component parameters only")
        elif kinds != ("output", "input"):
            raise xml.fail(el, f"connects {start_el}.{start_c} ({kinds[0]}) to "
                               f"{end_el}.{end_c} ({kinds[1]}): a connection between "
                               f"components goes from an output to an input")
        if src_conn.type and dst_conn.type and src_conn.type != dst_conn.type:
            raise xml.fail(el, f"joins {src_conn.type} to {dst_conn.type} (both ends of a "
                               f"connection have one type)")
        ctype = dst_conn.type
        if ctype not in ("Real", "Integer", "Boolean") and src_comp is not None:
            raise xml.fail(el, f"connects {ctype} variables; cosim connects Real, Integer "
                               f"and Boolean")
        if seen and ctype != "Real":
            raise xml.fail(el, f"ssc:LinearTransformation on an {ctype} connection (it is "
                               f"for Real values)")
        conv = None
        if ctype == "Real" and not suppress:
            conv = self.conversion(src_conn.unit, src_comp, dst_conn.unit, dst_comp, el)
        if src_comp is None:
            self.bind_from_system(el, start_c, dst_comp, end_c, factor, offset, conv)
            return
        self.connections.append({"src": src_comp.name, "src_var": start_c,
                                 "dst": dst_comp.name, "dst_var": end_c, "factor": factor,
                                 "offset": offset, "conversion": conv})

    def connection_end(self, el: ET.Element, element: str | None, connector: str) -> tuple:
        if element is None:
            if connector not in self.system_connectors:
                raise self.xml.fail(el, f"the system has no connector {connector!r}")
            return None, self.system_connectors[connector]
        if element not in self.components:
            raise self.xml.fail(el, f"no component named {element!r}")
        comp = self.components[element]
        return comp, self.end(comp, connector, el)

    def bind_from_system(self, el, name, comp, var_name, factor, offset, conv) -> None:
        if name not in self.system_values:
            raise self.xml.fail(el, f"the system parameter {name!r} has no value (no "
                                    f"ssd:ParameterBinding of the system sets it)")
        value = self.system_values[name]
        var = comp.info.variables[var_name]
        if var.type == "Real":
            value = transformed(float(value), conv, factor, offset)
        self.assign((("component", comp.name, var_name, var),), value, self.xml, el)


def read_ssp(path: str | Path, order: list | tuple | None = None, *, describe: Callable,
             coerce: Callable) -> SspRead:
    """Read the SSP 1.0 archive (or unpacked folder, or .ssd file) ``path`` (module
    docstring). ``describe(fmu)`` reads an FMU's description (cosim.engine.system.model_info),
    ``coerce(var, value, label)`` checks a value (coerce_value); ``order`` decides the
    Gauss-Seidel order where the FMUs' ModelStructure does not (cosim.engine.step_order).
    ConfigurationError, one line naming the element, the file and the line."""
    path = Path(path)
    if not path.exists():
        raise ConfigurationError(f"SSP file not found: {path}")
    reader = _Reader(path, describe, coerce)
    reader.read()
    names = list(reader.components)
    independent = {n: independent_outputs(c.fmu) for n, c in reader.components.items()}

    class _Edge:        # what gauss_seidel_order reads of a connection
        def __init__(self, d):
            self.src, self.src_var, self.dst = d["src"], d["src_var"], d["dst"]

    problem = None
    try:
        step_order = gauss_seidel_order(names, [_Edge(c) for c in reader.connections],
                                        independent, order)
    except ConfigurationError as exc:
        if order:       # a bad --order is an error whatever the algorithm
            raise
        problem, step_order = f"{path.name}: {exc}", None
    connections = []
    for c in reader.connections:
        c = dict(c)
        for key, default in (("factor", 1.0), ("offset", 0.0), ("conversion", None)):
            if c[key] == default:
                del c[key]
        connections.append(c)
    system = {"instances": [{"name": c.name, "fmu": str(c.fmu), "parameters": c.parameters}
                            for c in reader.components.values()],
              "connections": connections,
              "step_order": list(step_order or names)}
    return SspRead(path, system, reader.start, reader.stop, reader.step, step_order, problem,
                   reader.warnings)
