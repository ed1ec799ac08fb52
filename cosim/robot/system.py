"""The dual-arm robot's system on the generic layer: its FMUs, wiring, columns and metrics.

``default_system(case, controller, fmu_dir, overrides)`` builds the one system of the interface
(docs/interface.md): plant, trajectory, controller, disturbance, from the FMU files and
instance names of ``dualarm.interface``, each input wired to the same-named output of its
sources (first match wins), checked against the FMUs. Any controller FMU with the controller
interface (the inputs of ``CONTROLLER_REQUIRED_INPUTS`` and ``tau[1..4]``) can be swapped in,
as an .fmu file or an unzipped FMU's folder. Overrides may name instance ``*`` (every instance
having the parameter); ``scenario_disagreements`` lists the scenario parameters
(``SCENARIO_PARAMETERS``) the instances disagree on, and ``controller_overrides`` splits a
compare's overrides per controller (``NAME:`` keys).

The result columns the robot's metrics and plots read (``Q``, ``Q_REF``, ``TAU``, ...) are
built from the same definitions, and ``tracking_metrics`` adds dualarm.metrics to a run's
metrics when the columns are there (a test-double system lacks them).
"""

from __future__ import annotations

import os
import re
import shlex
import sys
from pathlib import Path
from typing import Any, Mapping

import numpy as np
from dualarm import interface as fmus
from dualarm.interface import check_case
from dualarm.metrics import SETTLING_BAND
from dualarm.metrics import tracking_metrics as _tracking_metrics

from ..engine.errors import ConfigurationError, MissingFmuError, combined
from ..engine.results import Result
from ..engine.system import (WILDCARD, CheckedSystem, Connection, Instance, System, checked,
                             coerce_value, expand_wildcards, model_info, parameter_holders,
                             parameter_value, split_overrides, variable)

#: build_fmus.py of the repository this package runs from (absent when installed without it).
_BUILD_SCRIPT = Path(__file__).resolve().parents[2] / "build_fmus.py"


def build_hint(fmu_dir: Path | str | None = None, fmi: int = 2) -> str:
    """How to make the FMUs: "run python build_fmus.py", then a command that works from any
    working directory (this Python and the repository's build_fmus.py by absolute path,
    ``--dest`` the absolute ``fmu_dir`` where they are looked for, ``--fmi 3`` for FMI 3.0
    FMUs); a generic text when the package runs without its repository.
    """
    dest = "DIR" if fmu_dir is None else shlex.quote(str(Path(fmu_dir).resolve()))
    version = " --fmi 3" if fmi == 3 else ""
    tail = (", then pass --fmu-dir DIR (fmu_dir=DIR in the API)" if fmu_dir is None else
            "; or pass --fmu-dir / fmu_dir= with the folder of the built FMUs")
    if not _BUILD_SCRIPT.is_file():
        return f"run python build_fmus.py{version} --dest {dest} in the project's source " \
               f"repository{tail}"
    return f"run python build_fmus.py{version}, from any folder: " \
           f"{shlex.quote(sys.executable)} {shlex.quote(str(_BUILD_SCRIPT))}{version} " \
           f"--dest {dest}{tail}"


#: How to make the FMUs, from any working directory (a MissingFmuError's hint).
BUILD_HINT = build_hint()

#: Default folder of the built FMUs (``python build_fmus.py`` writes there), relative to the
#: working directory.
DEFAULT_FMU_DIR = Path("build/fmus")

#: Default folders of the built FMUs by FMI version (``python build_fmus.py --fmi 3`` writes
#: build/fmus3), relative to the working directory.
DEFAULT_FMU_DIRS = {2: DEFAULT_FMU_DIR, 3: Path("build/fmus3")}
FMI_VERSIONS = tuple(DEFAULT_FMU_DIRS)


def default_fmu_dir(fmi: int = 2) -> Path:
    """The default FMU folder of FMI version ``fmi`` (2 or 3); ConfigurationError otherwise."""
    if isinstance(fmi, bool) or fmi not in DEFAULT_FMU_DIRS:
        raise ConfigurationError(f"fmi={fmi!r} is invalid: expected 2 or 3")
    return DEFAULT_FMU_DIRS[int(fmi)]

#: The built-in controller choices: name -> FMU file.
CONTROLLERS = {name: d.file for name, d in fmus.CONTROLLERS.items()}
CONTROLLER_CHOICES = tuple(CONTROLLERS)

#: FMU file of each fixed instance of the default system.
FMU_FILES = {d.instance: d.file for d in (fmus.PLANT, fmus.TRAJECTORY, fmus.DISTURBANCE)}

PLANT, TRAJECTORY, CONTROLLER, DISTURBANCE = (fmus.PLANT.instance, fmus.TRAJECTORY.instance,
                                              fmus.FNN_BSMC.instance,
                                              fmus.DISTURBANCE.instance)

#: Gauss-Seidel order of docs/design.md: consumers before the sources they read at t_k.
DEFAULT_STEP_ORDER = (CONTROLLER, PLANT, TRAJECTORY, DISTURBANCE)

#: Instance (and CSV column) order of the default system.
DEFAULT_INSTANCES = (PLANT, TRAJECTORY, CONTROLLER, DISTURBANCE)

#: For each consuming instance, the instances whose same-named outputs feed its inputs, first
#: match wins.
SOURCES = {CONTROLLER: (PLANT, TRAJECTORY, DISTURBANCE), PLANT: (CONTROLLER, DISTURBANCE)}

# --- result columns (format with the joint number 1..4) --------------------------------------
JOINTS = (1, 2, 3, 4)
Q, Q_REF = f"{PLANT}.q[{{}}]", f"{TRAJECTORY}.q_ref[{{}}]"
TAU = f"{CONTROLLER}.tau[{{}}]"
TAU_DIST, LOAD_MASS = f"{DISTURBANCE}.tau_dist[{{}}]", f"{DISTURBANCE}.load_mass"
SLIP = tuple(f"{PLANT}.{n}" for n in fmus.PLANT.outputs[-1].fmi_names)
XY = (f"{PLANT}.x_load", f"{PLANT}.y_load")
XY_REF = (f"{TRAJECTORY}.x_load_ref", f"{TRAJECTORY}.y_load_ref")


def check_case_option(case: Any) -> int:
    """``case`` as 1 or 2; ConfigurationError otherwise (dualarm.interface.check_case)."""
    try:
        return check_case(case)
    except ValueError as exc:
        raise ConfigurationError(str(exc)) from None


def resolve_controller(controller: str | os.PathLike, fmu_dir: Path) -> Path:
    """The FMU of a controller choice: 'fnn-bsmc', 'bsmc', a path to an .fmu file or the
    folder of an unzipped FMU (holding modelDescription.xml)."""
    if str(controller) in CONTROLLERS:
        return Path(fmu_dir) / CONTROLLERS[str(controller)]
    path = Path(controller)
    if path.is_dir():
        if not (path / "modelDescription.xml").is_file():
            raise ConfigurationError(f"controller folder {path} has no modelDescription.xml "
                                     f"(give an .fmu file or the folder of an unzipped FMU)")
        return path
    if path.suffix.lower() != ".fmu":
        raise ConfigurationError(f"controller {str(controller)!r} is not one of "
                                 f"{', '.join(CONTROLLERS)} or a path to an .fmu file (or to "
                                 f"the folder of an unzipped FMU)")
    if not path.is_file():
        raise ConfigurationError(f"controller FMU not found: {path}")
    return path


def controller_name(controller: str | os.PathLike) -> str:
    """A controller choice's short name: 'fnn-bsmc', 'bsmc', or its FMU's (folder's) stem."""
    return str(controller) if str(controller) in CONTROLLERS else Path(controller).stem


def _fmu_infos(controller: str | os.PathLike, fmu_dir: Path, fmi: int = 2) -> tuple:
    """({instance: FMU path}, {instance: ModelInfo}) of the default system, instance order.

    The FMUs of ``fmu_dir`` (the fixed instances and a built-in controller) must be of FMI
    version ``fmi``: ConfigurationError naming the first that is not (an FMI 2.0 folder given
    with fmi=3 would run FMI 2.0 FMUs and record fmi 3). A controller given as a path may be
    of either version (a mixed system)."""
    paths = {name: fmu_dir / FMU_FILES[name] for name in DEFAULT_INSTANCES if name in FMU_FILES}
    paths[CONTROLLER] = resolve_controller(controller, fmu_dir)
    paths = {name: paths[name] for name in DEFAULT_INSTANCES}
    for name, path in paths.items():
        if not path.exists():
            hint = build_hint(fmu_dir, fmi)
            raise MissingFmuError(f"{name} FMU not found: {path} ({hint})", hint)
    infos = {name: model_info(path) for name, path in paths.items()}
    own = [n for n in DEFAULT_INSTANCES if n != CONTROLLER or str(controller) in CONTROLLERS]
    for name in own:
        if infos[name].fmi_version != f"{fmi}.0":
            raise ConfigurationError(
                f"{paths[name]} is an FMI {infos[name].fmi_version} FMU, not FMI {fmi}.0 "
                f"(--fmi {fmi}): give --fmu-dir a folder of FMI {fmi}.0 FMUs (python "
                f"build_fmus.py{' --fmi 3' if fmi == 3 else ''} builds them into "
                f"{default_fmu_dir(fmi)})")
    return paths, infos


def _check_interface(infos: dict) -> None:
    """The variables the wiring needs, as the interface defines them (one error, all of them)."""
    needs = [(CONTROLLER, n, "input") for n in fmus.CONTROLLER_REQUIRED_INPUTS]
    needs += [(CONTROLLER, n, "output") for n in fmus.CONTROLLER_REQUIRED_OUTPUTS]
    needs += [(PLANT, n, "input") for n in fmus.PLANT.input_names()]
    needs += [(DISTURBANCE, n, "output") for n in fmus.DISTURBANCE.output_names()]
    errors = []
    for inst, name, causality in needs:
        try:
            variable(inst, infos[inst], name, causality)
        except ConfigurationError as exc:
            errors.append(exc)
    if errors:
        raise combined(errors)


def default_system(case: int = 2, controller: str | os.PathLike = "fnn-bsmc",
                   fmu_dir: Path | str | None = None,
                   overrides: Mapping[str, Any] | None = None, fmi: int = 2) -> System:
    """The system of docs/interface.md, checked against the FMUs (``checked_default_system``
    has the parameters and returns the check too)."""
    return checked_default_system(case, controller, fmu_dir, overrides, fmi).system


def checked_default_system(case: int = 2, controller: str | os.PathLike = "fnn-bsmc",
                           fmu_dir: Path | str | None = None,
                           overrides: Mapping[str, Any] | None = None,
                           fmi: int = 2) -> CheckedSystem:
    """The system of docs/interface.md, checked against the FMUs.

    Parameters
    ----------
    case : 1 or 2, bound to the disturbance's ``scenario`` parameter.
    controller : 'fnn-bsmc', 'bsmc' or the path of an FMU with the controller interface.
    fmu_dir : folder holding the built FMUs (default build/fmus, for ``fmi=3`` build/fmus3).
    overrides : {"instance.variable": value} parameter bindings; strings are parsed by the
        variable's type. ``*.variable`` sets every instance that has the parameter (an
        explicit ``instance.variable`` wins for its instance; ConfigurationError if none
        has it). ``NAME:`` prefixes are compare's (``controller_overrides``).
    fmi : 2 or 3, the FMI version of the built FMUs in ``fmu_dir`` (it picks the default
        folder; the names are the same: FMI 3.0 arrays appear as ``q[1]`` ...). A controller
        given as a path may be of either version (a mixed system).
    """
    case = check_case_option(case)
    fmu_dir = Path(default_fmu_dir(fmi) if fmu_dir is None else fmu_dir)
    paths, infos = _fmu_infos(controller, fmu_dir, fmi)
    _check_interface(infos)
    for key in overrides or {}:
        if ":" in str(key).partition(".")[0]:
            raise ConfigurationError(f"{key}: a NAME: prefix picks one controller of a "
                                     f"compare; here write {str(key).partition(':')[2]}")
    overrides = expand_wildcards(overrides, infos)

    params = {name: {} for name in DEFAULT_STEP_ORDER}
    case_instance, case_variable = fmus.CASE_PARAMETER
    params[case_instance][case_variable] = case
    for inst, values in split_overrides(overrides).items():
        if inst not in params:
            raise ConfigurationError(f"no instance named {inst!r} in {inst}."
                                     f"{next(iter(values))} (instances: "
                                     f"{', '.join(DEFAULT_STEP_ORDER)})")
        for var, value in values.items():
            params[inst][var] = coerce_value(variable(inst, infos[inst], var, "parameter"),
                                             value, f"{inst}.{var}")

    connections = []
    for dst, sources in SOURCES.items():
        for name in infos[dst].names("input"):
            for src in sources:
                var = infos[src].variables.get(name)
                if var is not None and var.causality == "output":
                    connections.append(Connection(src, name, dst, name))
                    break
    system = System(instances=tuple(Instance(n, paths[n], params[n])
                                    for n in DEFAULT_INSTANCES),
                    connections=tuple(connections), step_order=DEFAULT_STEP_ORDER)
    return checked(system)


def _text(value: Any) -> str:
    """A parameter value as it would be typed: 3 for 3.0, the shortest repr otherwise."""
    text = repr(value) if isinstance(value, float) else str(value)
    return text[:-2] if text.endswith(".0") else text


def scenario_disagreements(system: System) -> list:
    """One line per scenario parameter (``dualarm.interface.SCENARIO_PARAMETERS``) on which
    the instances of ``system`` that have it disagree, [] when they all agree.

    A vector is compared elementwise (``l[2]`` is its own line). The values are the bindings,
    else the FMU's start values (``parameter_value``), compared exactly; bound instances are
    named first and the first one's value is the one the hint proposes: ``*.NAME`` when every
    instance holding the parameter is one that must agree, else the explicit settings.
    Instances or parameters the system lacks are skipped.
    """
    infos = {inst.name: model_info(inst.fmu) for inst in system.instances}
    lines = []
    for base, group in fmus.SCENARIO_PARAMETERS.items():
        pattern = re.compile(rf"{re.escape(base)}(\[\d+\])?")
        names = dict.fromkeys(v.name for inst in group if inst in infos
                              for v in infos[inst].description.modelVariables
                              if v.causality == "parameter" and pattern.fullmatch(v.name))
        for name in names:
            holders = parameter_holders(infos, WILDCARD, name)
            members = [i for i in holders if i in group]
            members.sort(key=lambda i: name not in system.instance(i).parameters)
            values = {i: parameter_value(system, i, name) for i in members}
            if len(set(values.values())) < 2:
                continue
            target = _text(values[members[0]])
            if set(members) == set(holders):
                hint = f"set '*.{name}={target}' to move all"
            else:
                hint = "set " + " and ".join(f"'{i}.{name}={target}'" for i in members
                                            if values[i] != values[members[0]]) + " to match"
            lines.append(f"{name} differs: " + ", ".join(f"{i} {_text(v)}" for i, v in
                                                         values.items()) + f" ({hint})")
    return lines


def controller_overrides(controllers, overrides: Mapping[str, Any] | None,
                         fmu_dir: Path | str | None = None, fmi: int = 2) -> tuple:
    """Split a compare's ``overrides`` into one override dict per controller.

    ``controllers`` are compare's choices ('fnn-bsmc', 'bsmc', FMU paths or unzipped FMU
    folders). Returns ``({str(choice): overrides for default_system}, notes)``. The rules:

    1. ``NAME:INSTANCE.VARIABLE`` (INSTANCE may be ``*``) applies to the controller NAME
       only: its choice as given, its short name (``controller_name``) or its FMU's stem
       ('FnnBsmcController'). ConfigurationError if NAME is none of the compared controllers
       or more than one, or if its system has no such parameter.
    2. ``controller.VARIABLE`` and ``*.VARIABLE`` without a prefix apply to every compared
       controller's system that has the parameter (for ``*``: on any instance); a note names
       the controllers that got it when some lack it ("controller.gamma is set on fnn-bsmc
       only (bsmc has no gamma)"); ConfigurationError if none has it.
    3. Any other ``INSTANCE.VARIABLE`` applies to every controller (plant, trajectory and
       disturbance are the same FMUs in each system; default_system checks them).
    4. For one controller, a ``NAME:`` key wins over the same key without a prefix; within a
       system an explicit ``INSTANCE.VARIABLE`` wins over ``*.VARIABLE`` (default_system).
    """
    fmu_dir = Path(DEFAULT_FMU_DIR if fmu_dir is None else fmu_dir)
    choices = [str(c) for c in controllers]
    infos = {c: _fmu_infos(c, fmu_dir, fmi)[1] for c in choices}
    aliases = {c: {c, controller_name(c), Path(infos[c][CONTROLLER].path).stem}
               for c in choices}
    plain, named, notes = {c: {} for c in choices}, {c: {} for c in choices}, []
    compared = ", ".join(map(controller_name, choices))
    for key, value in (overrides or {}).items():
        prefix, colon, rest = str(key).partition(":")
        if colon and ("." not in prefix or any(prefix in a for a in aliases.values())):
            chosen = [c for c in choices if prefix in aliases[c]]
            if len(chosen) != 1:
                raise ConfigurationError(
                    f"{key}: {prefix!r} is {'none' if not chosen else 'more than one'} of the "
                    f"compared controllers ({compared})")
            inst, _, var = rest.partition(".")
            if inst in (CONTROLLER, WILDCARD) and not parameter_holders(infos[chosen[0]],
                                                                         inst, var):
                raise ConfigurationError(
                    f"{key}: {prefix}'s controller has no parameter {var!r}"
                    if inst == CONTROLLER else
                    f"{key}: no instance of {prefix}'s system has a parameter {var!r}")
            named[chosen[0]][rest] = value
            continue
        inst, _, var = str(key).partition(".")
        having = [c for c in choices if inst not in (CONTROLLER, WILDCARD)
                  or parameter_holders(infos[c], inst, var)]
        if not having:
            where = "no instance of any compared controller's system has" \
                if inst == WILDCARD else "no compared controller has"
            raise ConfigurationError(f"{key}: {where} a parameter {var!r} (compared: "
                                     f"{compared})")
        if len(having) < len(choices):
            lacking = [controller_name(c) for c in choices if c not in having]
            notes.append(f"{key} is set on {', '.join(map(controller_name, having))} only "
                         f"({', '.join(lacking)} {'has' if len(lacking) == 1 else 'have'} "
                         f"no {var})")
        for c in having:
            plain[c][str(key)] = value
    return {c: {**plain[c], **named[c]} for c in choices}, notes


def scenario_case(system: System) -> int | None:
    """The case the system runs: its disturbance's ``scenario`` (binding or start value)."""
    try:
        return int(parameter_value(system, *fmus.CASE_PARAMETER))
    except ConfigurationError:
        return None


def grasp_time(system: System) -> float | None:
    """The plant's t_grasp in ``system`` [s] (None when the plant has no such parameter)."""
    try:
        return float(parameter_value(system, PLANT, "t_grasp"))
    except ConfigurationError:
        return None


def obstacle_point(system: System | None) -> tuple | None:
    """(x0, y0) of the trajectory [m]: its bound parameters or the FMU's start values."""
    if system is None:
        return None
    try:
        return (float(parameter_value(system, TRAJECTORY, "x0")),
                float(parameter_value(system, TRAJECTORY, "y0")))
    except ConfigurationError:
        return None


def tracking_metrics(result: Result, t_grasp: float | None = None,
                     band: float | None = None) -> dict:
    """dualarm.metrics of ``result`` ({} when the robot's columns are missing or < 2 rows)."""
    names = [p.format(i) for p in (Q, Q_REF, TAU) for i in JOINTS]
    if not result.has(*names) or len(result) < 2:
        return {}
    slip = np.column_stack([result[c] for c in SLIP]) if result.has(*SLIP) else None
    kwargs = {"band": SETTLING_BAND if band is None else band}
    if t_grasp is not None:
        kwargs["t_grasp"] = float(t_grasp)
    with np.errstate(all="ignore"):  # a diverged run's huge values: no stderr noise
        return _tracking_metrics(result.time, result.vector(Q, JOINTS),
                                 result.vector(Q_REF, JOINTS), result.vector(TAU, JOINTS),
                                 slip, **kwargs)


def is_dual_arm(columns) -> bool:
    """True when the table's ``columns`` hold every output of the dual-arm system (what its
    plots and tracking metrics read): a system of another origin (an SSP of a user's FMUs)
    gets neither."""
    wanted = {f"{d.instance}.{n}"
              for d in (fmus.PLANT, fmus.TRAJECTORY, fmus.DISTURBANCE, fmus.BSMC)
              for port in d.outputs for n in port.fmi_names}
    return wanted <= set(columns)
