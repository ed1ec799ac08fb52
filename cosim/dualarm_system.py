"""The dual-arm robot's system on the generic layer: its FMUs, wiring, columns and metrics.

``default_system(case, controller, fmu_dir, overrides)`` builds the one system of the interface
(docs/interface.md): plant, trajectory, controller, disturbance, from the FMU files and
instance names of ``dualarm.interface``, each input wired to the same-named output of its
sources (first match wins), checked against the FMUs. Any controller FMU with the controller
interface (the inputs of ``CONTROLLER_REQUIRED_INPUTS`` and ``tau[1..4]``) can be swapped in.

The result columns the robot's metrics and plots read (``Q``, ``Q_REF``, ``TAU``, ...) are
built from the same definitions, and ``tracking_metrics`` adds dualarm.metrics to a run's
metrics when the columns are there (a test-double system lacks them).
"""

from __future__ import annotations

import os
from pathlib import Path
from typing import Any, Mapping

import numpy as np
from dualarm import interface as fmus
from dualarm.interface import check_case
from dualarm.metrics import SETTLING_BAND
from dualarm.metrics import tracking_metrics as _tracking_metrics

from .errors import ConfigurationError, MissingFmuError, combined
from .results import Result
from .system import (Connection, Instance, System, check_system, coerce_value, model_info,
                     parameter_value, split_overrides, variable)

#: How to make the FMUs, from any working directory (a MissingFmuError's hint).
BUILD_HINT = ("run python build_fmus.py in the repository (it writes build/fmus), or pass "
              "--fmu-dir / fmu_dir= with the folder of the built FMUs")

#: Default folder of the built FMUs (``python build_fmus.py`` writes there), relative to the
#: working directory.
DEFAULT_FMU_DIR = Path("build/fmus")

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
                   overrides: Mapping[str, Any] | None = None) -> System:
    """The system of docs/interface.md, checked against the FMUs.

    Parameters
    ----------
    case : 1 or 2, bound to the disturbance's ``scenario`` parameter.
    controller : 'fnn-bsmc', 'bsmc' or the path of an FMU with the controller interface.
    fmu_dir : folder holding the built FMUs (default build/fmus).
    overrides : {"instance.variable": value} parameter bindings; strings are parsed by the
        variable's type.
    """
    case = check_case_option(case)
    fmu_dir = Path(DEFAULT_FMU_DIR if fmu_dir is None else fmu_dir)
    paths = {name: fmu_dir / f for name, f in FMU_FILES.items()}
    paths[CONTROLLER] = resolve_controller(controller, fmu_dir)
    for name, path in paths.items():
        if not path.is_file():
            raise MissingFmuError(f"{name} FMU not found: {path} ({BUILD_HINT})", BUILD_HINT)
    infos = {name: model_info(path) for name, path in paths.items()}
    _check_interface(infos)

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
    check_system(system)
    return system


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
