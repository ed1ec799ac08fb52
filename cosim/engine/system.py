"""The system description: FMU instances, their parameters, the connections and the step order.

A ``System`` is plain data (paths, names, numbers) so that it can be written to JSON or to an SSP
file unchanged. ``check_system`` reads every FMU's modelDescription.xml (fmpy; FMI 2.0 or 3.0) and checks every
instance, parameter, connection and the step order against it; it reports every problem at once
as one ``ConfigurationError`` (a ValueError) whose ``problems`` list names, for each, the
instance, the variable and the FMU.

An FMI 3.0 FMU's variables appear under FMI 2.0-style scalar names: an array ``q`` of
dimension 4 is ``q[1]`` ... ``q[4]`` (``Element`` views, each with the array's value reference
and its element index), so connections, result columns and parameter overrides are written
the same way for both versions (``ModelInfo.native`` keeps fmpy's own description).

This module knows FMUs, variables and connections only; the dual-arm robot's own system is
cosim.robot.system.
"""

from __future__ import annotations

import copy
import dataclasses
import math
import zipfile
from dataclasses import dataclass, field
from functools import lru_cache
from pathlib import Path
from typing import Any, Mapping

import fmpy
from fmpy import read_model_description

from .errors import ConfigurationError, MissingFmuError, combined
from .transform import transformed

#: The range of an FMI 2.0 Integer (fmi2Integer is a C int, 32 bits on every platform FMI names).
INT32_MIN, INT32_MAX = -2**31, 2**31 - 1


@dataclass(frozen=True)
class Instance:
    """One FMU instance: its name in the system, its FMU file, parameter values by FMI name."""

    name: str
    fmu: Path
    parameters: Mapping[str, Any] = field(default_factory=dict)


@dataclass(frozen=True)
class Connection:
    """``dst.dst_var`` (an input) takes the value of ``src.src_var`` (an output).

    Both ends have one type: Real, Integer or Boolean. A Real connection may transform the
    value (SSP 1.0's order: the unit conversion first, then the linear transformation):
    ``conversion`` (f_s, o_s, f_d, o_d) is the conversion between the ends' units, each unit
    defined by value_SI = f * value + o, so the value becomes ((f_s * x + o_s) - o_d) / f_d;
    then ``factor`` * x + ``offset``, applied only when it is not the identity (so that an
    untransformed value, -0.0 included, arrives unchanged). ``value`` is the rule on one number.
    """

    src: str
    src_var: str
    dst: str
    dst_var: str
    factor: float = 1.0
    offset: float = 0.0
    conversion: tuple | None = None

    def __str__(self) -> str:
        return f"{self.src}.{self.src_var} -> {self.dst}.{self.dst_var}"

    @property
    def linear(self) -> bool:
        """True when the connection has a linear transformation other than the identity."""
        return self.factor != 1.0 or self.offset != 0.0

    @property
    def transformed(self) -> bool:
        """True when the value is changed on its way (a unit conversion or ``linear``)."""
        return self.conversion is not None or self.linear

    def value(self, x: float) -> float:
        """What the input receives when the output is ``x`` (cosim.engine.transform; the
        master applies the same functions to arrays)."""
        return transformed(x, self.conversion, self.factor, self.offset)

    def to_dict(self) -> dict:
        """The fields, those left at their defaults omitted (the form older files have)."""
        d = dataclasses.asdict(self)
        for name in ("factor", "offset", "conversion"):
            if d[name] == _CONNECTION_DEFAULTS[name]:
                del d[name]
        if "conversion" in d:
            d["conversion"] = list(d["conversion"])
        return d


@dataclass(frozen=True)
class System:
    """Instances, connections and the Gauss-Seidel step order (a permutation of the names)."""

    instances: tuple
    connections: tuple
    step_order: tuple

    def instance(self, name: str) -> Instance:
        for inst in self.instances:
            if inst.name == name:
                return inst
        raise ConfigurationError(f"no instance named {name!r} (instances: "
                                 f"{', '.join(i.name for i in self.instances)})")

    def to_dict(self) -> dict:
        """JSON-ready form (paths as strings)."""
        return {"instances": [{"name": i.name, "fmu": str(i.fmu),
                               "parameters": dict(i.parameters)} for i in self.instances],
                "connections": [c.to_dict() for c in self.connections],
                "step_order": list(self.step_order)}

    @classmethod
    def from_dict(cls, d: Mapping) -> "System":
        return cls(instances=tuple(Instance(i["name"], Path(i["fmu"]), dict(i["parameters"]))
                                   for i in d["instances"]),
                   connections=tuple(_connection(c) for c in d["connections"]),
                   step_order=tuple(d["step_order"]))

    @classmethod
    def from_ssp(cls, path: str | Path, order: "list | tuple | None" = None,
                 algorithm: str = "gauss-seidel") -> "System":
        """The system of an SSP 1.0 archive (or of its unpacked folder) as cosim runs it
        (cosim.engine.ssp_reader: what is read and what is refused; docs/ssp.md).

        ``order`` fixes the Gauss-Seidel order where the FMUs' ModelStructure does not
        (cosim.engine.step_order); when the order stays open, algorithm 'gauss-seidel' raises
        the error naming the loop, 'jacobi' (which needs no order) keeps the file's order.
        Raises ConfigurationError, one line naming the element and its line in the file.
        """
        return cls.from_dict(read_ssp_file(path, order, algorithm).system)


_CONNECTION_DEFAULTS = {"factor": 1.0, "offset": 0.0, "conversion": None}


def read_ssp_file(path: str | Path, order: "list | tuple | None" = None,
                  algorithm: str = "gauss-seidel"):
    """cosim.engine.ssp_reader.read_ssp with this module's FMU reader and value check; raises
    the open Gauss-Seidel order's error unless ``algorithm`` is 'jacobi'."""
    from .ssp_reader import read_ssp
    read = read_ssp(path, order, describe=model_info, coerce=coerce_value)
    if read.order is None and algorithm != "jacobi":
        raise ConfigurationError(read.order_problem)
    return read


def _connection(d: Mapping) -> Connection:
    d = dict(d)
    if d.get("conversion") is not None:
        d["conversion"] = tuple(float(x) for x in d["conversion"])
    return Connection(**d)


@dataclass(frozen=True)
class ModelInfo:
    """What the master needs from one modelDescription.xml.

    ``description.modelVariables`` and ``variables`` hold scalars: fmpy's for FMI 2.0, the
    ``Element`` views of the arrays for FMI 3.0 (module docstring); ``native`` is fmpy's
    description as read (for FMI 2.0 the same object as ``description``).
    """

    path: Path
    description: Any  # fmpy.model_description.ModelDescription
    variables: Mapping[str, Any]  # name -> fmpy ScalarVariable or Element
    native: Any = None

    @property
    def fmi_version(self) -> str:
        return self.description.fmiVersion

    def names(self, causality: str) -> list:
        return [v.name for v in self.description.modelVariables if v.causality == causality]


#: Value range of each FMI 3.0 integer type, by its FMI 3.0 type name (an FMI 3.0 Enumeration
#: is an Int64); an FMI 2.0 Integer or Enumeration has none here and is a 32-bit C int.
INT_RANGES = {f"{u}Int{n}": ((0, 2 ** n - 1, f"unsigned {n}-bit") if u else
                             (-2 ** (n - 1), 2 ** (n - 1) - 1, f"{n}-bit"))
              for n in (8, 16, 32, 64) for u in ("", "U")}
INT_RANGES["Enumeration"] = (-2 ** 63, 2 ** 63 - 1, "64-bit")

#: FMI 3.0 variable types as the FMI 2.0 type names the checks and the master use.
FMI3_TYPES = {"Float64": "Real", "Float32": "Real", "Int8": "Integer", "UInt8": "Integer",
              "Int16": "Integer", "UInt16": "Integer", "Int32": "Integer",
              "UInt32": "Integer", "Int64": "Integer", "UInt64": "Integer",
              "Boolean": "Boolean", "String": "String", "Enumeration": "Enumeration"}


@dataclass(frozen=True)
class Element:
    """One scalar of an FMI 3.0 variable under its FMI 2.0-style name (``q[2]``).

    ``valueReference`` is the array's, ``index`` the 0-based element (None for a scalar
    variable), ``size`` the array's number of elements (1 for a scalar), ``fmi3_type`` the
    FMI 3.0 type (``type`` its FMI 2.0 name, ``Real`` for Float64).
    """

    name: str
    type: str
    causality: str
    variability: str
    valueReference: int
    start: Any
    description: str | None
    unit: str | None
    index: int | None
    size: int
    fmi3_type: str


def _elements(var: Any) -> list:
    """The Element views of one fmpy FMI 3.0 variable (ConfigurationError for arrays whose
    size is a structural parameter)."""
    sizes = [d.start for d in var.dimensions]
    if any(s is None for s in sizes):
        raise ConfigurationError(f"variable {var.name} has a dimension set by a structural "
                                 f"parameter, which cosim does not support")
    size = math.prod(int(s) for s in sizes)
    kind = FMI3_TYPES.get(var.type, var.type)
    common = dict(type=kind, causality=var.causality, variability=var.variability,
                  valueReference=var.valueReference, description=var.description,
                  unit=getattr(var, "unit", None), size=size, fmi3_type=var.type)
    if not var.dimensions:
        return [Element(var.name, start=var.start, index=None, **common)]
    starts = str(var.start).split() if var.start is not None else []
    if len(sizes) > 1:
        raise ConfigurationError(f"variable {var.name} has {len(sizes)} dimensions; cosim "
                                 f"supports vectors only")
    return [Element(f"{var.name}[{i + 1}]", index=i,
                    start=starts[i] if i < len(starts) else (starts[-1] if starts else None),
                    **common) for i in range(size)]


def _scalar_view(md: Any) -> Any:
    """A shallow copy of an FMI 3.0 description whose modelVariables are the Elements."""
    view = copy.copy(md)
    view.modelVariables = [e for v in md.modelVariables for e in _elements(v)]
    return view


def _archive_files(path: str) -> set:
    """The member names of an FMU archive, after its CRC check."""
    name = Path(path).name
    try:
        with zipfile.ZipFile(path) as zf:
            corrupt = zf.testzip()
            files = set(zf.namelist())
    except (zipfile.BadZipFile, OSError) as exc:
        raise ConfigurationError(f"cannot read {path}: {exc}") from None
    if corrupt is not None:
        raise ConfigurationError(f"{name} is corrupt: {corrupt} fails its CRC check")
    if "modelDescription.xml" not in files:
        raise ConfigurationError(f"cannot read {path}: there is no item named "
                                 f"'modelDescription.xml' in the archive")
    return files


def _folder_files(path: str) -> set:
    """The files of an unzipped FMU's folder that the checks read (relative, with '/')."""
    root = Path(path)
    if not (root / "modelDescription.xml").is_file():
        raise ConfigurationError(f"{path} is a folder without modelDescription.xml (an "
                                 f"unzipped FMU has it at its top)")
    return {"modelDescription.xml"} | {f.relative_to(root).as_posix()
                                       for f in root.glob("binaries/*/*") if f.is_file()}


@lru_cache(maxsize=64)
def _read(path: str, mtime_ns: int, size: int) -> ModelInfo:
    name = Path(path).name
    files = _folder_files(path) if Path(path).is_dir() else _archive_files(path)
    md = read_model_description(path)
    if md.fmiVersion not in ("2.0", "3.0") or md.coSimulation is None:
        raise ConfigurationError(f"{name} is not an FMI 2.0 or 3.0 co-simulation FMU")
    platform = fmpy.platform if md.fmiVersion == "2.0" else fmpy.platform_tuple
    binary = (f"binaries/{platform}/{md.coSimulation.modelIdentifier}"
              f"{fmpy.sharedLibraryExtension}")
    if binary not in files:
        found = sorted(f for f in files if f.startswith("binaries/") and not f.endswith("/"))
        raise ConfigurationError(f"{name} has no binary for this platform: {binary} is "
                                 f"missing (it has {', '.join(found) or 'no binaries'})")
    view = md if md.fmiVersion == "2.0" else _scalar_view(md)
    return ModelInfo(Path(path), view, {v.name: v for v in view.modelVariables}, md)


def model_info(fmu: Path | str) -> ModelInfo:
    """The parsed model description of an FMU (cached while the file is unchanged).

    ``fmu`` is an FMU file or the folder of an unzipped FMU (modelDescription.xml at its top,
    as fmpy extracts it). The FMU is checked first, each problem one ConfigurationError naming
    it: not a zip, a member that fails its CRC, no modelDescription.xml, not FMI 2.0 or 3.0
    co-simulation, no binary of this platform for the model identifier. FMI 3.0 variables
    appear as scalars (module docstring).
    """
    path = Path(fmu)
    if not path.exists():
        raise MissingFmuError(f"FMU not found: {path}")
    description = path / "modelDescription.xml"
    st = description.stat() if path.is_dir() and description.is_file() else path.stat()
    try:
        return _read(str(path.resolve()), st.st_mtime_ns, st.st_size)
    except ConfigurationError:
        raise
    except Exception as exc:  # fmpy raises bare Exceptions for broken descriptions
        raise ConfigurationError(f"cannot read {path}: {exc}") from None


def coerce_value(var: Any, value: Any, label: str) -> Any:
    """``value`` (a number or a string from the command line) as the variable's FMI type."""
    try:
        if var.type == "Real":
            v = float(value)
            if not math.isfinite(v):
                raise ValueError("not finite")
            return v
        if var.type in ("Integer", "Enumeration"):
            v = float(value) if not isinstance(value, int) else value
            if isinstance(v, float) and not v.is_integer():
                raise ValueError("not an integer")
            kind = getattr(var, "fmi3_type", None)      # FMI 3.0: the integer's own width
            lo, hi, what = INT_RANGES.get(kind, (INT32_MIN, INT32_MAX, "32-bit"))
            if not lo <= int(v) <= hi:
                raise ValueError(f"outside the {what} range {lo}..{hi}")
            return int(v)
        if var.type == "Boolean":
            if isinstance(value, str):
                table = {"true": True, "1": True, "false": False, "0": False}
                return table[value.strip().lower()]
            return bool(value)
        return str(value)
    except (ValueError, TypeError, KeyError) as exc:
        raise ConfigurationError(f"{label}={value!r} is not a valid {var.type} value "
                                 f"({exc})") from None


def check_system(system: System) -> dict:
    """Check the whole system against the model descriptions; return {instance: ModelInfo}.

    Every problem is collected; one ConfigurationError then lists them all (``problems``).
    """
    infos, errors = {}, []

    def problem(message: str) -> None:
        errors.append(ConfigurationError(message))

    def check(fn, *args):
        try:
            return fn(*args)
        except ConfigurationError as exc:
            errors.append(exc)
            return None

    for inst in system.instances:
        if not inst.name or "." in inst.name or inst.name in infos:
            problem(f"invalid or duplicate instance name {inst.name!r}")
            continue
        info = check(model_info, inst.fmu)
        infos[inst.name] = info
        if info is None:
            continue
        for name, value in inst.parameters.items():
            var = check(variable, inst.name, info, name, "parameter")
            if var is not None:
                check(coerce_value, var, value, f"{inst.name}.{name}")
    fed = {}
    for c in system.connections:
        missing = [end for end in (c.src, c.dst) if end not in infos]
        if missing:
            for end in missing:
                problem(f"connection {c}: no instance named {end!r}")
            continue
        if infos[c.src] is None or infos[c.dst] is None:
            continue
        src = check(variable, c.src, infos[c.src], c.src_var, "output")
        dst = check(variable, c.dst, infos[c.dst], c.dst_var, "input")
        if src is not None and dst is not None:
            check(_check_types, c, src, dst)
        key = (c.dst, c.dst_var)
        if key in fed:
            problem(f"{c.dst}.{c.dst_var} is connected twice ({fed[key]} and {c})")
        fed[key] = c
    if sorted(system.step_order) != sorted(i.name for i in system.instances):
        problem(f"step order {list(system.step_order)} is not a permutation of the "
                f"instances {[i.name for i in system.instances]}")
    if errors:
        raise combined(errors)
    return infos


#: The types a connection may join (both ends the same).
CONNECTABLE = ("Real", "Integer", "Boolean")


def _check_types(c: Connection, src: Any, dst: Any) -> None:
    """ConfigurationError unless both ends of ``c`` have one connectable type, a transformed
    connection is Real, and (FMI 3.0) a non-Real input is a scalar."""
    kinds = (src.type, dst.type)
    if src.type != dst.type or src.type not in CONNECTABLE:
        raise ConfigurationError(f"connection {c}: a {kinds[0]} output cannot feed a "
                                 f"{kinds[1]} input (a connection joins two Real, two "
                                 f"Integer or two Boolean variables)")
    if c.transformed and src.type != "Real":
        raise ConfigurationError(f"connection {c}: a {src.type} connection cannot be "
                                 f"transformed (only Real values are converted)")
    if dst.type != "Real" and getattr(dst, "index", None) is not None:
        raise ConfigurationError(f"connection {c}: {c.dst_var} is an element of an FMI 3.0 "
                                 f"{dst.fmi3_type} array; cosim connects such inputs only "
                                 f"as scalars")
    if dst.type == "Real" and getattr(dst, "fmi3_type", "Float64") != "Float64":
        raise ConfigurationError(f"connection {c}: {c.dst_var} is a {dst.fmi3_type}; cosim "
                                 f"connects FMI 3.0 Float64 inputs only")
    for value in (c.factor, c.offset, *(c.conversion or ())):
        if not isinstance(value, (int, float)) or not math.isfinite(value):
            raise ConfigurationError(f"connection {c}: its transformation has the "
                                     f"non-finite or non-numeric value {value!r}")
    if c.conversion is not None and (len(c.conversion) != 4 or c.conversion[2] == 0):
        raise ConfigurationError(f"connection {c}: conversion {c.conversion!r} is not "
                                 f"(f_s, o_s, f_d, o_d) with f_d != 0")


@dataclass(frozen=True)
class CheckedSystem:
    """A System that ``check_system`` accepted, with the model descriptions it read.

    A run checks its system once (``checked``) and hands this on, so that the engines, the
    table's layout and the metrics use the same reading of every FMU.
    """

    system: System
    infos: Mapping[str, ModelInfo]

    def outputs(self, instance: str) -> list:
        """The output names of ``instance`` in the model description's order."""
        return self.infos[instance].names("output")

    @property
    def columns(self) -> list:
        """The table's columns: ``time``, then ``instance.output`` of every instance in order."""
        return ["time"] + [f"{inst.name}.{v}" for inst in self.system.instances
                           for v in self.outputs(inst.name)]


def checked(system: "System | CheckedSystem") -> CheckedSystem:
    """``system`` checked (``check_system``), or as it is if it was checked already."""
    if isinstance(system, CheckedSystem):
        return system
    return CheckedSystem(system, check_system(system))


def _article(word: str) -> str:
    """'an input', 'an output', 'a parameter'."""
    return ("an " if word[:1] in "aeiou" else "a ") + word


def variable(instance: str, info: ModelInfo, name: str, causality: str) -> Any:
    """The variable ``name`` of ``info``; ConfigurationError unless it has ``causality``."""
    var = info.variables.get(name)
    if var is None:
        raise ConfigurationError(f"{instance} has no {causality} {name!r} ({info.path.name})")
    if var.causality != causality:
        raise ConfigurationError(f"{instance}.{name} is {_article(var.causality)}, not "
                                 f"{_article(causality)} ({info.path.name})")
    return var


def parameter_value(system: System, instance: str, name: str) -> Any:
    """The value a parameter takes in ``system``: its binding, else the FMU's start value."""
    inst = system.instance(instance)
    var = variable(instance, model_info(inst.fmu), name, "parameter")
    value = inst.parameters.get(name, var.start)
    return coerce_value(var, value, f"{instance}.{name}")


def split_overrides(overrides: Mapping[str, Any] | None) -> dict:
    """{"plant.m[1]": 1.2} -> {"plant": {"m[1]": 1.2}}; the instance is before the first dot."""
    out: dict = {}
    for key, value in (overrides or {}).items():
        inst, dot, var = str(key).partition(".")
        if not dot or not inst or not var:
            raise ConfigurationError(f"parameter {key!r} is not of the form INSTANCE.VARIABLE")
        out.setdefault(inst, {})[var] = value
    return out


#: The instance of an override that stands for every instance having the variable.
WILDCARD = "*"


def parameter_holders(infos: Mapping[str, ModelInfo], instance: str, name: str) -> list:
    """The instances of ``infos`` ({instance: ModelInfo}) that have ``name`` as a parameter,
    among all of them when ``instance`` is ``WILDCARD``, else among ``instance`` alone."""
    names = list(infos) if instance == WILDCARD else [instance] if instance in infos else []
    return [n for n in names if getattr(infos[n].variables.get(name), "causality", None)
            == "parameter"]


def expand_wildcards(overrides: Mapping[str, Any] | None,
                     infos: Mapping[str, ModelInfo]) -> dict:
    """``overrides`` with every ``*.VARIABLE`` key replaced by ``INSTANCE.VARIABLE`` for each
    instance of ``infos`` ({instance: ModelInfo}, in system order) that has VARIABLE as a
    parameter. An explicit ``INSTANCE.VARIABLE`` wins over ``*.VARIABLE`` for that instance,
    whatever their order; other keys pass unchanged. ConfigurationError (one line) when no
    instance has the parameter.
    """
    items = [(str(k), v) for k, v in (overrides or {}).items()]
    out = {k: v for k, v in items if not k.startswith(WILDCARD + ".")}
    for key, value in items:
        if not key.startswith(WILDCARD + "."):
            continue
        name = key[len(WILDCARD) + 1:]
        if not name:
            raise ConfigurationError(f"parameter {key!r} is not of the form INSTANCE.VARIABLE")
        holders = parameter_holders(infos, WILDCARD, name)
        if not holders:
            raise ConfigurationError(f"no instance has a parameter {name!r} ({key}; "
                                     f"instances: {', '.join(infos)})")
        for inst in holders:
            out.setdefault(f"{inst}.{name}", value)
    return out
