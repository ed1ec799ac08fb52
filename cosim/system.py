"""The system description: FMU instances, their parameters, the connections and the step order.

A ``System`` is plain data (paths, names, numbers) so that it can be written to JSON or to an SSP
file unchanged. ``check_system`` reads every FMU's modelDescription.xml (fmpy) and checks every
instance, parameter, connection and the step order against it; every problem is a
``ConfigurationError`` (a ValueError) that names the instance, the variable and the FMU.

``default_system`` builds the one system of the interface (INTERFACE.md): plant, trajectory,
controller, disturbance, wired by name. The master knows nothing else about robots.
"""

from __future__ import annotations

import dataclasses
import math
import os
from dataclasses import dataclass, field
from functools import lru_cache
from pathlib import Path
from typing import Any, Mapping

from fmpy import read_model_description

#: Default folder of the built FMUs (``python build_fmus.py`` writes there).
DEFAULT_FMU_DIR = Path("build/fmus")

#: FMU file of each built-in controller choice.
CONTROLLERS = {"fnn-bsmc": "FnnBsmcController.fmu", "bsmc": "BsmcController.fmu"}

#: FMU file of each fixed instance of the default system.
FMU_FILES = {"plant": "DualArmRobot.fmu", "trajectory": "TrajectoryGenerator.fmu",
             "disturbance": "DisturbanceSource.fmu"}

#: Gauss-Seidel order of docs/design.md: consumers before the sources they read at t_k.
DEFAULT_STEP_ORDER = ("controller", "plant", "trajectory", "disturbance")

#: Instance (and CSV column) order of the default system.
DEFAULT_INSTANCES = ("plant", "trajectory", "controller", "disturbance")

#: For each instance of the default system, the instances whose same-named outputs feed its
#: inputs, first match wins.
_SOURCES = {"controller": ("plant", "trajectory", "disturbance"),
            "plant": ("controller", "disturbance")}

_VECTOR = ("[1]", "[2]", "[3]", "[4]")
#: The controller interface: these inputs and outputs must exist (INTERFACE.md).
CONTROLLER_INPUTS = tuple(f"{n}{i}" for n in ("q", "qd", "q_ref", "qd_ref", "qdd_ref")
                          for i in _VECTOR)
CONTROLLER_OUTPUTS = tuple(f"tau{i}" for i in _VECTOR)


class ConfigurationError(ValueError):
    """The system, an option or a parameter is invalid; the message names it."""


class MissingFmuError(ConfigurationError):
    """An FMU file does not exist."""


@dataclass(frozen=True)
class Instance:
    """One FMU instance: its name in the system, its FMU file, parameter values by FMI name."""

    name: str
    fmu: Path
    parameters: Mapping[str, Any] = field(default_factory=dict)


@dataclass(frozen=True)
class Connection:
    """``dst.dst_var`` (an input) takes the value of ``src.src_var`` (an output)."""

    src: str
    src_var: str
    dst: str
    dst_var: str

    def __str__(self) -> str:
        return f"{self.src}.{self.src_var} -> {self.dst}.{self.dst_var}"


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
                "connections": [dataclasses.asdict(c) for c in self.connections],
                "step_order": list(self.step_order)}

    @classmethod
    def from_dict(cls, d: Mapping) -> "System":
        return cls(instances=tuple(Instance(i["name"], Path(i["fmu"]), dict(i["parameters"]))
                                   for i in d["instances"]),
                   connections=tuple(Connection(**c) for c in d["connections"]),
                   step_order=tuple(d["step_order"]))


@dataclass(frozen=True)
class ModelInfo:
    """What the master needs from one modelDescription.xml."""

    path: Path
    description: Any  # fmpy.model_description.ModelDescription
    variables: Mapping[str, Any]  # name -> fmpy ScalarVariable

    def names(self, causality: str) -> list:
        return [v.name for v in self.description.modelVariables if v.causality == causality]


@lru_cache(maxsize=64)
def _read(path: str, mtime_ns: int, size: int) -> ModelInfo:
    md = read_model_description(path)
    return ModelInfo(Path(path), md, {v.name: v for v in md.modelVariables})


def model_info(fmu: Path | str) -> ModelInfo:
    """The parsed model description of an FMU (cached while the file is unchanged)."""
    path = Path(fmu)
    if not path.is_file():
        raise MissingFmuError(f"FMU not found: {path}")
    st = path.stat()
    try:
        info = _read(str(path.resolve()), st.st_mtime_ns, st.st_size)
    except Exception as exc:  # fmpy raises bare Exceptions for broken archives
        raise ConfigurationError(f"cannot read {path}: {exc}") from exc
    md = info.description
    if md.fmiVersion != "2.0" or md.coSimulation is None:
        raise ConfigurationError(f"{path.name} is not an FMI 2.0 co-simulation FMU")
    return info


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
    """Check the whole system against the model descriptions; return {instance: ModelInfo}."""
    infos = {}
    for inst in system.instances:
        if not inst.name or "." in inst.name or inst.name in infos:
            raise ConfigurationError(f"invalid or duplicate instance name {inst.name!r}")
        infos[inst.name] = info = model_info(inst.fmu)
        for name, value in inst.parameters.items():
            var = _variable(inst.name, info, name, "parameter")
            coerce_value(var, value, f"{inst.name}.{name}")
    fed = {}
    for c in system.connections:
        for end in (c.src, c.dst):
            if end not in infos:
                raise ConfigurationError(f"connection {c}: no instance named {end!r}")
        src = _variable(c.src, infos[c.src], c.src_var, "output")
        dst = _variable(c.dst, infos[c.dst], c.dst_var, "input")
        if src.type != "Real" or dst.type != "Real":
            raise ConfigurationError(f"connection {c}: only Real variables can be connected")
        key = (c.dst, c.dst_var)
        if key in fed:
            raise ConfigurationError(f"{c.dst}.{c.dst_var} is connected twice "
                                     f"({fed[key]} and {c})")
        fed[key] = c
    if sorted(system.step_order) != sorted(infos):
        raise ConfigurationError(f"step order {list(system.step_order)} is not a permutation "
                                 f"of the instances {list(infos)}")
    return infos


def _article(word: str) -> str:
    """'an input', 'an output', 'a parameter'."""
    return ("an " if word[:1] in "aeiou" else "a ") + word


def _variable(instance: str, info: ModelInfo, name: str, causality: str) -> Any:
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
    var = _variable(instance, model_info(inst.fmu), name, "parameter")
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


def resolve_controller(controller: str | os.PathLike, fmu_dir: Path) -> Path:
    """The FMU file of a controller choice: 'fnn-bsmc', 'bsmc' or a path to an .fmu."""
    if str(controller) in CONTROLLERS:
        return fmu_dir / CONTROLLERS[str(controller)]
    path = Path(controller)
    if path.suffix.lower() != ".fmu":
        raise ConfigurationError(f"controller {str(controller)!r} is not one of "
                                 f"{', '.join(CONTROLLERS)} or a path to an .fmu file")
    if not path.is_file():
        raise ConfigurationError(f"controller FMU not found: {path}")
    return path


def default_system(case: int = 2, controller: str | os.PathLike = "fnn-bsmc",
                   fmu_dir: Path | str | None = None,
                   overrides: Mapping[str, Any] | None = None) -> System:
    """The system of INTERFACE.md, checked against the FMUs.

    Parameters
    ----------
    case : 1 or 2, bound to the disturbance's ``scenario`` parameter.
    controller : 'fnn-bsmc', 'bsmc' or the path of an FMU with the controller interface.
    fmu_dir : folder holding the built FMUs (default build/fmus).
    overrides : {"instance.variable": value} parameter bindings; strings are parsed by the
        variable's type.
    """
    if case not in (1, 2) or isinstance(case, bool):
        raise ConfigurationError(f"case={case!r} is invalid: expected 1 or 2")
    fmu_dir = Path(DEFAULT_FMU_DIR if fmu_dir is None else fmu_dir)
    paths = {name: fmu_dir / f for name, f in FMU_FILES.items()}
    paths["controller"] = resolve_controller(controller, fmu_dir)
    for name, path in paths.items():
        if not path.is_file():
            raise MissingFmuError(f"{name} FMU not found: {path} (run python build_fmus.py)")
    infos = {name: model_info(path) for name, path in paths.items()}

    ctrl = infos["controller"]
    for name in CONTROLLER_INPUTS:
        _variable("controller", ctrl, name, "input")
    for name in CONTROLLER_OUTPUTS:
        _variable("controller", ctrl, name, "output")

    for name in ("tau", "tau_dist"):
        for i in _VECTOR:
            _variable("plant", infos["plant"], name + i, "input")
    _variable("plant", infos["plant"], "load_mass", "input")
    for i in _VECTOR:
        _variable("disturbance", infos["disturbance"], "tau_dist" + i, "output")
    _variable("disturbance", infos["disturbance"], "load_mass", "output")

    params = {name: {} for name in DEFAULT_STEP_ORDER}
    params["disturbance"]["scenario"] = case
    for inst, values in split_overrides(overrides).items():
        if inst not in params:
            raise ConfigurationError(f"no instance named {inst!r} in --set {inst}."
                                     f"{next(iter(values))} (instances: "
                                     f"{', '.join(DEFAULT_STEP_ORDER)})")
        for var, value in values.items():
            params[inst][var] = coerce_value(_variable(inst, infos[inst], var, "parameter"),
                                             value, f"{inst}.{var}")

    connections = []
    for dst, sources in _SOURCES.items():
        for name in infos[dst].names("input"):
            for src in sources:
                var = infos[src].variables.get(name)
                if var is not None and var.causality == "output":
                    connections.append(Connection(src, name, dst, name))
                    break
    system = System(instances=tuple(Instance(n, paths[n], params[n])
                                    for n in DEFAULT_INSTANCES),
                    connections=tuple(connections), step_order=DEFAULT_STEP_ORDER)
    check_system(system)
    return system
