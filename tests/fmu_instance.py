"""One FMU instance driven through fmpy's FMU2Slave, with its log messages collected.

Shared by the FMU tests. fmpy's native logger proxy keeps ONE Python callback for the whole
process, the last one registered, so there is one callback here, never freed, re-registered
before every instantiation. It keeps the messages of the instances it created (by instance name,
unique per process) and hands everything else to the master's dispatcher, so the master's
instances keep their logs when tests of both kinds run in one session.
"""

from __future__ import annotations

import ctypes
import math
import itertools

import pytest
from fmpy.fmi2 import (FMU2Slave, calloc, fmi2CallbackAllocateMemoryTYPE,
                       fmi2CallbackFreeMemoryTYPE, fmi2CallbackFunctions,
                       fmi2CallbackLoggerTYPE, free)
from fmpy.logging import addLoggerProxy

_MESSAGES: dict[str, list] = {}
_COUNT = itertools.count()


def _log(env, instance, status, category, message) -> None:
    name = instance.decode("utf-8", "replace") if instance else ""
    if name in _MESSAGES:
        _MESSAGES[name].append(message.decode("utf-8", "replace") if message else "")
    else:
        from cosim.engine.fmi2_instance import dispatch_log as _dispatch_log
        _dispatch_log(env, instance, status, category, message)


_PY_LOGGER = fmi2CallbackLoggerTYPE(_log)
_CALLBACKS = fmi2CallbackFunctions()
_CALLBACKS.allocateMemory = fmi2CallbackAllocateMemoryTYPE(calloc)
_CALLBACKS.freeMemory = fmi2CallbackFreeMemoryTYPE(free)


class FmuInstance:
    """An instance of a built FMU, logging on, its messages in ``self.messages``.

    ``unzipped`` maps a model name to (extracted folder, model description); ``label`` prefixes
    the instance name, which a counter makes unique in the process.
    """

    def __init__(self, unzipped: dict, model: str, label: str = "x") -> None:
        folder, md = unzipped[model]
        self.name = f"{label}{next(_COUNT)}"
        self.messages = _MESSAGES.setdefault(self.name, [])
        self.variables = {v.name: v for v in md.modelVariables}
        # addLoggerProxy swaps the struct's logger for the native proxy: put ours back first.
        _CALLBACKS.logger = _PY_LOGGER
        addLoggerProxy(ctypes.byref(_CALLBACKS))
        self.slave = FMU2Slave(guid=md.guid, unzipDirectory=folder, instanceName=self.name,
                               modelIdentifier=md.coSimulation.modelIdentifier)
        self.slave.instantiate(callbacks=_CALLBACKS, loggingOn=True)
        self.output_names = [n for n, v in self.variables.items() if v.causality == "output"]
        self._out = [self.variables[n].valueReference for n in self.output_names]

    @property
    def log(self) -> str:
        return "\n".join(self.messages)

    def set(self, values: dict) -> None:
        for name, value in values.items():
            v = self.variables[name]
            {"Real": self.slave.setReal, "Integer": self.slave.setInteger,
             "Boolean": self.slave.setBoolean}[v.type]([v.valueReference], [value])

    def get(self, names) -> list:
        return self.slave.getReal([self.variables[n].valueReference for n in names])

    def outputs(self) -> list:
        """The values of every output, in model-description order."""
        return self.slave.getReal(self._out)

    def initialize(self, params: dict | None = None, t0: float = 0.0) -> None:
        self.slave.setupExperiment(startTime=t0)
        self.slave.enterInitializationMode()
        self.set(params or {})
        self.slave.exitInitializationMode()

    def free(self, terminate: bool = True) -> None:
        if terminate:
            self.slave.terminate()
        self.slave.freeInstance()
        _MESSAGES.pop(self.name, None)


H = 1e-3  # [s], the step of the drivers below


# --- drivers shared by the FMU test modules ------------------------------------------------


def need(fmu_paths, *names):
    """The FMUs ``names`` were built (build_all builds every FMU: one missing is a failure of
    the build, never a reason to skip)."""
    missing = [n for n in names if n not in fmu_paths]
    if missing:
        pytest.fail(f"the build made no {', '.join(missing)} FMU (built: "
                    f"{', '.join(fmu_paths)})")


def open_loop_plant_run(inst: "FmuInstance", n_steps: int) -> list:
    """Drive the plant with a fixed torque pattern; return the outputs at every point."""
    rows = [inst.outputs()]
    for k in range(n_steps):
        t = k * H
        inst.set({f"tau[{j + 1}]": 0.4 * math.sin(3.0 * t + j) for j in range(4)})
        inst.slave.doStep(t, H)
        rows.append(inst.outputs())
    return rows


def controller_inputs(t: float) -> dict:
    """A smooth synthetic measurement and reference (the controller's inputs at t)."""
    values = {}
    for j in range(4):
        values[f"q[{j + 1}]"] = 0.5 + 0.1 * math.sin(2.0 * t + j)
        values[f"qd[{j + 1}]"] = 0.2 * math.cos(2.0 * t + j)
        values[f"q_ref[{j + 1}]"] = 0.5 + 0.1 * math.sin(2.0 * t + j + 0.3)
        values[f"qd_ref[{j + 1}]"] = 0.2 * math.cos(2.0 * t + j + 0.3)
        values[f"qdd_ref[{j + 1}]"] = -0.4 * math.sin(2.0 * t + j + 0.3)
    return values


def controller_run(inst: "FmuInstance", n_steps: int) -> list:
    rows = []
    for k in range(n_steps):
        t = k * H
        inst.set(controller_inputs(t))
        inst.slave.doStep(t, H)
        rows.append(inst.outputs())
    return rows
