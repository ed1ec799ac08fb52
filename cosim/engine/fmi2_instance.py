"""FMU instances on ``fmpy.fmi2.FMU2Slave``: extraction, the logger, checked FMI calls.

``FmuInstance`` is one instantiated FMU of a run: its value references, preallocated ctypes
buffers for the stepping calls (fmi2SetReal, fmi2DoStep, fmi2GetReal called raw, their status
checked here), and the lifecycle calls through fmpy. Every failure becomes a ``CosimError``
naming the instance, the call and the time, with the phase it happened in (errors.py); the
reason is the FMU's last logged error line when it logged one.

Each FMU file is extracted once per process (``extract_fmu``), and the folder is kept until the
process exits: pythonfmu imports the FMU's Python code into the shared interpreter, whose
modules may still read files from the extracted folder.

The FMU logger: fmpy's native logger proxy (which formats the variadic message) keeps ONE
Python callback for the whole process, the last one registered; so there is one callback
struct, never freed, and it dispatches on the instance name to the live instance of that name
(``dispatch_log``), which logs to the ``cosim.<instance>`` logger.
"""

from __future__ import annotations

import ctypes
import logging
import math
import os
import sys
import tempfile
from pathlib import Path
from typing import Callable

import numpy as np
from fmpy import calloc, extract, free
from fmpy.fmi1 import FMICallException
from fmpy.fmi2 import (FMU2Slave, fmi2CallbackAllocateMemoryTYPE, fmi2CallbackFreeMemoryTYPE,
                       fmi2CallbackFunctions, fmi2CallbackLoggerTYPE, fmi2True)

from .errors import ConfigurationError, CosimError
from .foreign_modules import own_modules
from .scratch import process_root, remove_orphans
from .system import ModelInfo, coerce_value
from .transform import converted, linear

_log = logging.getLogger(__name__)
_STATUS = ("OK", "WARNING", "DISCARD", "ERROR", "FATAL", "PENDING")
_LEVEL = (logging.DEBUG, logging.WARNING, logging.WARNING, logging.ERROR, logging.CRITICAL,
          logging.DEBUG)
_c_double_p = ctypes.POINTER(ctypes.c_double)

_EXTRACTED: dict = {}
#: The prefix of a process's extraction root (cosim.engine.scratch).
EXTRACT_PREFIX = "cosim_fmus_"


def remove_orphaned_extractions() -> int:
    """Remove the FMU extraction roots of this user's processes that are gone (a process that
    a signal ended left its own behind); return how many (``scratch.remove_orphans``)."""
    return remove_orphans(EXTRACT_PREFIX)


def extract_fmu(path: Path) -> str:
    """The folder of the extracted FMU file (extracted once per process and kept); an FMU
    that is already a folder (unzipped) is used where it is."""
    if path.is_dir():       # absolute: the resource URI fmpy builds from it must be
        return str(path.resolve())
    st = path.stat()
    key = (str(path.resolve()), st.st_mtime_ns, st.st_size)
    if key not in _EXTRACTED:
        root = process_root(EXTRACT_PREFIX)
        try:
            _EXTRACTED[key] = str(extract(path, tempfile.mkdtemp(dir=root)))
        except OSError as exc:      # a full disk, a file-size limit: before anything ran
            raise ConfigurationError(f"cannot extract {path} into {root}: "
                                     f"{exc.strerror or exc}") from None
    return _EXTRACTED[key]


def forget_vanished_modules() -> None:
    """Drop the modules whose source file is gone from ``sys.modules``.

    A host that extracts each FMU into a temporary folder of its own and deletes it after the
    run (libcosim, and libcosimpy used directly in this process) leaves behind the modules
    pythonfmu imported from there. A package whose folder is gone cannot import its remaining
    submodules, so a later run of an FMU bundling the same package (our FMUs share the
    content-tagged ``dualarm_<tag>``) would fail with ModuleNotFoundError. The master calls
    this before every run (one stat per module, about a millisecond), the libcosim engine
    after its own.
    """
    for name, module in list(sys.modules.items()):
        path = getattr(module, "__file__", None)
        if path and not os.path.exists(path):
            del sys.modules[name]


class FmuInstance:
    """One instantiated FMU: value references, preallocated buffers, FMI calls checked here.

    ``outputs`` is the master's current row; this instance's outputs are ``outputs[out_slice]``.
    """

    def __init__(self, name: str, info: ModelInfo, parameters: dict, outputs: np.ndarray,
                 out_slice: slice):
        self._identify(name, info, parameters)
        md = info.description
        self.out_names = [v.name for v in md.modelVariables if v.causality == "output"]
        self.out_types = [info.variables[n].type for n in self.out_names]
        n_out = len(self.out_names)
        self.outputs = outputs[out_slice]           # a view into the master's current row
        vr = (ctypes.c_uint * n_out)(*[info.variables[n].valueReference
                                      for n in self.out_names])
        self.real_out = [i for i, t in enumerate(self.out_types) if t == "Real"]
        self.other_out = [i for i, t in enumerate(self.out_types) if t != "Real"]
        # Real outputs come first in our column order only if they are contiguous; keep a
        # separate buffer otherwise (Integer/Boolean outputs are rare and copied slowly).
        self._real_vr = (ctypes.c_uint * len(self.real_out))(*[vr[i] for i in self.real_out])
        self._real_buf = np.zeros(len(self.real_out))
        self._real_ptr = self._real_buf.ctypes.data_as(_c_double_p)
        self._contiguous = self.real_out == list(range(n_out))
        if self._contiguous:
            self._real_ptr = self.outputs.ctypes.data_as(_c_double_p)
        self.in_vr = None
        self.in_buf = np.zeros(0)
        self.in_src = np.zeros(0, dtype=np.intp)
        self._in_ptr = None
        self._n_in = 0
        self._n_real_out = len(self._real_vr)
        self._typed_in, self._conversion, self._linear = [], None, None
        # The raw ctypes functions of the stepping calls (set after instantiate): fmpy's
        # wrappers add a Python call, argument logging hooks and a status check per call,
        # about a third of the cost of a small FMU's step; the status is checked here instead.
        self._set_real = self._do_step = self._get_real = None

    def _identify(self, name: str, info: ModelInfo, parameters: dict) -> None:
        """What every instance starts with, of either FMI version: not instantiated yet."""
        self.name = name
        self.info = info
        self.parameters = parameters
        self.last_message = ""
        self.fmu = None
        self.component = None
        self.initialized = False

    def non_finite(self, call: str, t: float, phase: str) -> CosimError:
        """The CosimError of a non-finite output (the first three named)."""
        bad = [f"{n} = {v!r}" for n, v in zip(self.out_names, self.outputs.tolist())
               if not math.isfinite(v)]
        return CosimError(self.name, call, t, "non-finite output "
                          + (", ".join(bad[:3]) if bad else "(sum overflows)"), phase=phase)

    # --- wiring
    def _split_inputs(self, names: list, src_index: list, connections: list | None) -> tuple:
        """(names, row entries) of the Real inputs, for the fast path; the Integer and Boolean
        inputs go to ``_typed_in`` (set one by one), and the transformations of the Real
        ones (by their position among them, cosim.engine.system.Connection) to
        ``_conversion`` and ``_linear``."""
        conns = list(connections) if connections is not None else [None] * len(names)
        real, self._typed_in = [], []
        for name, src, c in zip(names, src_index, conns):
            var = self.info.variables[name]
            if var.type == "Real":
                real.append((name, src, c))
            else:
                self._typed_in.append((var, src))
        converted = [(k, c.conversion) for k, (_, _, c) in enumerate(real)
                     if c is not None and c.conversion is not None]
        linear = [(k, c.factor, c.offset) for k, (_, _, c) in enumerate(real)
                  if c is not None and c.linear]
        self._conversion = None if not converted else (
            np.array([k for k, _ in converted], dtype=np.intp),
            *(np.array([conv[i] for _, conv in converted], dtype=float) for i in range(4)))
        self._linear = None if not linear else tuple(
            np.array(column, dtype=np.intp if i == 0 else float)
            for i, column in enumerate(zip(*linear)))
        return [n for n, _, _ in real], [s for _, s, _ in real]

    def _transform(self, values: np.ndarray) -> None:
        """The connections' unit conversions, then their linear transformations, in place
        on the Real inputs in their order (cosim.engine.transform, as Connection.value)."""
        if self._conversion is not None:
            k, *units = self._conversion
            values[k] = converted(values[k], *units)
        if self._linear is not None:
            k, factor, offset = self._linear
            values[k] = linear(values[k], factor, offset)

    def _set_typed(self, current: np.ndarray, t: float, phase: str) -> None:
        """Set the Integer and Boolean inputs from the row (exact: the row holds them as
        doubles, and every 32-bit integer is one)."""
        for var, src in self._typed_in:
            value = current[src]
            boolean = var.type == "Boolean"
            self.call("setBoolean" if boolean else "setInteger", t, self._setter(var),
                      [var.valueReference], [bool(value) if boolean else int(value)],
                      phase=phase)

    def _setter(self, var):
        """fmpy's setter of an Integer or Boolean variable."""
        return self.fmu.setBoolean if var.type == "Boolean" else self.fmu.setInteger

    def set_inputs_from(self, names: list, src_index: list,
                        connections: list | None = None) -> None:
        """Inputs ``names`` from the row entries ``src_index``, through ``connections``
        (their transformations; None: none)."""
        names, src_index = self._split_inputs(names, src_index, connections)
        if not names:
            return
        vrs = [self.info.variables[n].valueReference for n in names]
        self.in_vr = (ctypes.c_uint * len(vrs))(*vrs)
        self.in_buf = np.zeros(len(vrs))
        self.in_src = np.asarray(src_index, dtype=np.intp)
        self._in_ptr = self.in_buf.ctypes.data_as(_c_double_p)
        self._n_in = len(vrs)

    # --- lifecycle
    def instantiate(self, unzipdir: str, start: float, stop: float) -> None:
        md = self.info.description
        self.fmu = FMU2Slave(guid=md.guid, unzipDirectory=unzipdir,
                             modelIdentifier=md.coSimulation.modelIdentifier,
                             instanceName=self.name)
        _LIVE[self.name] = self
        try:
            with own_modules(unzipdir):    # its bundled Python code, not the host's
                self.fmu.instantiate(callbacks=_callbacks(), loggingOn=True)
        except Exception as exc:
            raise CosimError(self.name, "instantiate", start, self.reason(exc),
                             phase="initialization") from None
        self.component = self.fmu.component
        functions = self.fmu._functions
        self._set_real = functions["fmi2SetReal"]
        self._do_step = functions["fmi2DoStep"]
        self._get_real = functions["fmi2GetReal"]
        self.call("setupExperiment", start, self.fmu.setupExperiment, None, start, stop,
                  phase="initialization")
        for name, value in self.parameters.items():
            var = self.info.variables[name]
            value = coerce_value(var, value, f"{self.name}.{name}")
            setter = {"Real": self.fmu.setReal, "Integer": self.fmu.setInteger,
                      "Enumeration": self.fmu.setInteger, "Boolean": self.fmu.setBoolean,
                      "String": self.fmu.setString}[var.type]
            self.call(f"set{var.type}({name})", start, setter, [var.valueReference], [value],
                      phase="parameter")

    def call(self, what: str, t: float, fn: Callable, *args, phase: str = "step"):
        """``fn(*args)``; an FMI failure becomes a CosimError of ``phase``."""
        try:
            return fn(*args)
        except FMICallException as exc:
            raise CosimError(self.name, what, t, self.reason(exc), phase=phase) from None

    def reason(self, exc: Exception) -> str:
        return self.last_message or str(exc) or type(exc).__name__

    def _on_log(self, env, instance_name, status, category, message) -> None:
        text = message.decode("utf-8", "replace") if message else ""
        status = status if 0 <= status < len(_STATUS) else 3
        if status >= 2 and text:
            self.last_message = last_line(text)
        logging.getLogger(f"cosim.{self.name}").log(
            _LEVEL[status], "[%s] %s", _STATUS[status], text)

    def failed(self, call: str, function: str, status: int, t: float,
               phase: str = "step") -> CosimError:
        """The CosimError of a raw FMI call that returned ``status`` (> fmi2Warning)."""
        return CosimError(self.name, call, t,
                          self.reason(FMICallException(function=function, status=status)),
                          phase=phase)

    def set_inputs(self, current: np.ndarray, t: float, phase: str = "step") -> None:
        """Set the inputs from their sources' entries of the current row."""
        if self.in_vr is not None:
            np.take(current, self.in_src, out=self.in_buf)
            if self._conversion is not None or self._linear is not None:
                self._transform(self.in_buf)
            status = self._set_real(self.component, self.in_vr, self._n_in, self._in_ptr)
            if status > 1:
                raise self.failed("setReal", "fmi2SetReal", status, t, phase)
        if self._typed_in:
            self._set_typed(current, t, phase)

    def do_step(self, t: float, h: float) -> None:
        status = self._do_step(self.component, t, h, fmi2True)
        if status > 1:
            raise self.failed("doStep", "fmi2DoStep", status, t)

    def get_outputs(self, t: float, call: str = "doStep", phase: str = "step") -> None:
        """Read every output into the current row; a non-finite value fails ``call`` at t."""
        status = self._get_real(self.component, self._real_vr, self._n_real_out,
                                self._real_ptr)
        if status > 1:
            raise self.failed("getReal", "fmi2GetReal", status, t, phase)
        try:
            if not self._contiguous:
                self.outputs[self.real_out] = self._real_buf
                for i in self.other_out:
                    getter = (self.fmu.getInteger if self.out_types[i] != "Boolean"
                              else self.fmu.getBoolean)
                    vr = self.info.variables[self.out_names[i]].valueReference
                    self.outputs[i] = float(getter([vr])[0])
        except FMICallException as exc:
            raise CosimError(self.name, "getReal", t, self.reason(exc), phase=phase) from None
        if not math.isfinite(self.outputs.sum()):
            raise self.non_finite(call, t, phase)

    def free(self) -> None:
        if self.fmu is None or self.component is None:
            return
        try:
            if self.initialized:
                self.fmu.terminate()
        except Exception as exc:
            _log.debug("%s.terminate: %s", self.name, exc)
        try:
            self.fmu.freeInstance()  # fmi2FreeInstance, then unload the library
        except Exception as exc:
            _log.debug("%s.freeInstance: %s", self.name, exc)
        self.component = None
        if _LIVE.get(self.name) is self:
            del _LIVE[self.name]


# --- the FMU logger (module docstring) ---------------------------------------------------------
_LIVE: dict = {}
_CALLBACKS: list = []


def dispatch_log(env, instance_name, status, category, message) -> None:
    name = instance_name.decode("utf-8", "replace") if instance_name else "?"
    slave = _LIVE.get(name)
    if slave is not None:
        slave._on_log(env, instance_name, status, category, message)
    else:
        text = message.decode("utf-8", "replace") if message else ""
        logging.getLogger(f"cosim.{name}").debug("%s", text)


def _callbacks() -> fmi2CallbackFunctions:
    """The process-wide callback struct, (re-)registered with fmpy's proxy on every call.

    Registering again before each instantiation matters: any other code in the process that
    registers its own callback (a test, another tool) replaces the proxy's target, and that
    callback may be freed while our instances still log. ``addLoggerProxy`` swaps the struct's
    logger for the native proxy, so the Python logger is put back first.
    """
    if not _CALLBACKS:
        cb = fmi2CallbackFunctions()
        cb.allocateMemory = fmi2CallbackAllocateMemoryTYPE(calloc)
        cb.freeMemory = fmi2CallbackFreeMemoryTYPE(free)
        _CALLBACKS.extend([cb, fmi2CallbackLoggerTYPE(dispatch_log)])
    cb, python_logger = _CALLBACKS
    cb.logger = python_logger
    try:
        from fmpy.logging import addLoggerProxy
        addLoggerProxy(ctypes.byref(cb))
    except Exception as exc:  # pragma: no cover - platform without fmpy's proxy library
        _log.debug("no fmpy logger proxy: %s", exc)
    return cb


def last_line(text: str) -> str:
    """The last non-empty line of a log message: the FMU's own reason when a host (pythonfmu's
    traceback, libcosim's "Simulation error: ...") wraps it."""
    lines = [ln.strip() for ln in text.strip().splitlines() if ln.strip()]
    return lines[-1] if lines else text


