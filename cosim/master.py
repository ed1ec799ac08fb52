"""The fixed-step co-simulation master on ``fmpy.fmi2.FMU2Slave``.

Clock: t_k = start + k h from the integer k (never accumulated), doStep(t_k, h). The option
``clock="libcosim"`` instead uses libcosim's integer-nanosecond clock, t_k = k h_ns / 1e9 and
h_k = t_(k+1) - t_k, which is what a bit-identical comparison with libcosim needs (FMI_NOTES.md).

Algorithms (docs/design.md, "Sampling semantics"):
- gauss-seidel: instances step one after another in ``system.step_order``; each instance's inputs
  are set from the current outputs of its sources just before its own doStep, so an instance
  stepped later sees the outputs its sources published in this macro step.
- jacobi (libcosim's): every input is set from the outputs as of t_k, then every instance steps
  from t_k; a consumer therefore sees its sources one step late relative to Gauss-Seidel.

Initialization: parameters are set after instantiation; in initialization mode the inputs are set
from the sources' outputs (repeated once per instance so that a chain of direct feedthroughs
settles); row 0 holds the outputs after exitInitializationMode.

Recording: row k holds t_k and every output of every instance after the macro step that ends at
t_k. Every FMI failure, and any non-finite output, becomes a ``CosimError`` naming the instance,
the call and the time; the instances are freed and the rows computed so far are kept.
"""

from __future__ import annotations

import atexit
import ctypes
import logging
import math
import shutil
import tempfile
import time as _time
from pathlib import Path
from typing import Callable

import numpy as np
from fmpy import calloc, extract, free
from fmpy.fmi1 import FMICallException
from fmpy.fmi2 import (FMU2Slave, fmi2CallbackAllocateMemoryTYPE, fmi2CallbackFreeMemoryTYPE,
                       fmi2CallbackFunctions, fmi2CallbackLoggerTYPE, fmi2True)

from .results import Result
from .system import ConfigurationError, ModelInfo, System, check_system, coerce_value

ALGORITHMS = ("gauss-seidel", "jacobi")
CLOCKS = ("step-count", "libcosim")

_log = logging.getLogger(__name__)
_STATUS = ("OK", "WARNING", "DISCARD", "ERROR", "FATAL", "PENDING")
_LEVEL = (logging.DEBUG, logging.WARNING, logging.WARNING, logging.ERROR, logging.CRITICAL,
          logging.DEBUG)
_c_double_p = ctypes.POINTER(ctypes.c_double)


class CosimError(RuntimeError):
    """A failure during the run: ``instance``, FMI ``call``, ``time`` [s] and ``reason``.

    ``result`` holds the rows computed before the failure (set by the master).
    """

    def __init__(self, instance: str, call: str, time: float, reason: str):
        self.instance, self.call, self.time, self.reason = instance, call, time, reason
        self.result: Result | None = None
        super().__init__(f"{instance}.{call} failed at t={time:.9g} s: {reason}")


# --- extraction: each FMU once per process ---------------------------------------------------
# Never deleted while the process runs: pythonfmu imports the FMU's Python code into the shared
# interpreter, whose modules may still read files from the extracted folder.
_EXTRACTED: dict = {}
_EXTRACT_ROOT: list = []


def _extract(path: Path) -> str:
    st = path.stat()
    key = (str(path.resolve()), st.st_mtime_ns, st.st_size)
    if key not in _EXTRACTED:
        if not _EXTRACT_ROOT:
            root = tempfile.mkdtemp(prefix="cosim_fmus_")
            _EXTRACT_ROOT.append(root)
            atexit.register(shutil.rmtree, root, True)
        _EXTRACTED[key] = str(extract(path, tempfile.mkdtemp(dir=_EXTRACT_ROOT[0])))
    return _EXTRACTED[key]


def _time_grid(start: float, h: float, n_steps: int, clock: str) -> tuple:
    """(t_k for k = 0..n, h_k for k = 0..n-1) as Python floats."""
    if clock == "libcosim":
        h_ns = round(h * 1e9)
        t0_ns = round(start * 1e9)
        t = [(t0_ns + k * h_ns) / 1e9 for k in range(n_steps + 1)]
        return t, [t[k + 1] - t[k] for k in range(n_steps)]
    return [start + k * h for k in range(n_steps + 1)], [h] * n_steps


class _Slave:
    """One instantiated FMU: value references, preallocated buffers, FMI calls checked here."""

    def __init__(self, name: str, info: ModelInfo, parameters: dict, outputs: np.ndarray,
                 out_slice: slice):
        self.name = name
        self.info = info
        self.parameters = parameters
        self.last_message = ""
        self.fmu: FMU2Slave | None = None
        self.component = None
        self.initialized = False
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
        # The raw ctypes functions of the stepping calls (set after instantiate): fmpy's
        # wrappers add a Python call, argument logging hooks and a status check per call,
        # about a third of the cost of a small FMU's step; the status is checked here instead.
        self._set_real = self._do_step = self._get_real = None

    # --- wiring
    def set_inputs_from(self, names: list, src_index: list) -> None:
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
            self.fmu.instantiate(callbacks=_callbacks(), loggingOn=True)
        except Exception as exc:
            raise CosimError(self.name, "instantiate", start, self.reason(exc)) from None
        self.component = self.fmu.component
        functions = self.fmu._functions
        self._set_real = functions["fmi2SetReal"]
        self._do_step = functions["fmi2DoStep"]
        self._get_real = functions["fmi2GetReal"]
        self.call("setupExperiment", start, self.fmu.setupExperiment, None, start, stop)
        for name, value in self.parameters.items():
            var = self.info.variables[name]
            value = coerce_value(var, value, f"{self.name}.{name}")
            setter = {"Real": self.fmu.setReal, "Integer": self.fmu.setInteger,
                      "Enumeration": self.fmu.setInteger, "Boolean": self.fmu.setBoolean,
                      "String": self.fmu.setString}[var.type]
            self.call(f"set{var.type}({name})", start, setter, [var.valueReference], [value])

    def call(self, what: str, t: float, fn: Callable, *args):
        try:
            return fn(*args)
        except FMICallException as exc:
            raise CosimError(self.name, what, t, self.reason(exc)) from None

    def reason(self, exc: Exception) -> str:
        return self.last_message or str(exc) or type(exc).__name__

    def _on_log(self, env, instance_name, status, category, message) -> None:
        text = message.decode("utf-8", "replace") if message else ""
        status = status if 0 <= status < len(_STATUS) else 3
        if status >= 2 and text:
            self.last_message = _last_line(text)
        logging.getLogger(f"cosim.{self.name}").log(
            _LEVEL[status], "[%s] %s", _STATUS[status], text)

    def failed(self, call: str, function: str, status: int, t: float) -> CosimError:
        """The CosimError of a raw FMI call that returned ``status`` (> fmi2Warning)."""
        return CosimError(self.name, call, t,
                          self.reason(FMICallException(function=function, status=status)))

    def set_inputs(self, current: np.ndarray, t: float) -> None:
        if self.in_vr is None:
            return
        np.take(current, self.in_src, out=self.in_buf)
        status = self._set_real(self.component, self.in_vr, self._n_in, self._in_ptr)
        if status > 1:
            raise self.failed("setReal", "fmi2SetReal", status, t)

    def do_step(self, t: float, h: float) -> None:
        status = self._do_step(self.component, t, h, fmi2True)
        if status > 1:
            raise self.failed("doStep", "fmi2DoStep", status, t)

    def get_outputs(self, t: float, call: str = "doStep") -> None:
        """Read every output into the current row; a non-finite value fails ``call`` at t."""
        status = self._get_real(self.component, self._real_vr, self._n_real_out,
                                self._real_ptr)
        if status > 1:
            raise self.failed("getReal", "fmi2GetReal", status, t)
        try:
            if not self._contiguous:
                self.outputs[self.real_out] = self._real_buf
                for i in self.other_out:
                    getter = (self.fmu.getInteger if self.out_types[i] != "Boolean"
                              else self.fmu.getBoolean)
                    vr = self.info.variables[self.out_names[i]].valueReference
                    self.outputs[i] = float(getter([vr])[0])
        except FMICallException as exc:
            raise CosimError(self.name, "getReal", t, self.reason(exc)) from None
        if not math.isfinite(self.outputs.sum()):
            bad = [f"{n} = {v!r}" for n, v in zip(self.out_names, self.outputs.tolist())
                   if not math.isfinite(v)]
            raise CosimError(self.name, call, t, "non-finite output "
                             + (", ".join(bad[:3]) if bad else "(sum overflows)"))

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


# --- the FMU logger ---------------------------------------------------------------------------
# fmpy's native logger proxy (which formats the variadic message) keeps ONE Python callback for
# the whole process, the last one registered; so there is one callback struct, never freed, and
# it dispatches on the instance name to the live slave of that name.
_LIVE: dict = {}
_CALLBACKS: list = []


def _dispatch_log(env, instance_name, status, category, message) -> None:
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
        _CALLBACKS.extend([cb, fmi2CallbackLoggerTYPE(_dispatch_log)])
    cb, python_logger = _CALLBACKS
    cb.logger = python_logger
    try:
        from fmpy.logging import addLoggerProxy
        addLoggerProxy(ctypes.byref(cb))
    except Exception as exc:  # pragma: no cover - platform without fmpy's proxy library
        _log.debug("no fmpy logger proxy: %s", exc)
    return cb


def _last_line(text: str) -> str:
    """The last non-empty line of a log message: the FMU's own reason when a host (pythonfmu's
    traceback, libcosim's "Simulation error: ...") wraps it."""
    lines = [ln.strip() for ln in text.strip().splitlines() if ln.strip()]
    return lines[-1] if lines else text


def validate_run_options(stop_time: float, step_size: float, algorithm: str,
                         clock: str = "step-count", start_time: float = 0.0) -> int:
    """Check the stepping options once; return the number of macro steps."""
    if algorithm not in ALGORITHMS:
        raise ConfigurationError(f"algorithm={algorithm!r} is invalid: expected one of "
                                 f"{', '.join(ALGORITHMS)}")
    if clock not in CLOCKS:
        raise ConfigurationError(f"clock={clock!r} is invalid: expected one of "
                                 f"{', '.join(CLOCKS)}")
    for label, value in (("stop_time", stop_time), ("step_size", step_size)):
        if not isinstance(value, (int, float)) or isinstance(value, bool) \
                or not math.isfinite(value) or value <= 0:
            raise ConfigurationError(f"{label}={value!r} is invalid: expected a finite "
                                     f"number > 0")
    if not math.isfinite(start_time):
        raise ConfigurationError(f"start_time={start_time!r} is not finite")
    ratio = stop_time / step_size
    n = round(ratio)
    if n < 1 or abs(ratio - n) > 1e-9 * max(1.0, ratio):
        raise ConfigurationError(f"stop_time={stop_time!r} is not a whole number of steps of "
                                 f"step_size={step_size!r} ({ratio:.6g} steps)")
    if clock == "libcosim" and abs(step_size * 1e9 - round(step_size * 1e9)) > 1e-6:
        raise ConfigurationError(f"step_size={step_size!r} is not a whole number of "
                                 f"nanoseconds (clock='libcosim')")
    return n


def simulate(system: System, stop_time: float, step_size: float,
             algorithm: str = "gauss-seidel", start_time: float = 0.0,
             clock: str = "step-count",
             progress: Callable[[float, float, float], None] | None = None) -> Result:
    """Run ``system`` from ``start_time`` for ``stop_time`` seconds in fixed steps.

    Returns a ``Result`` (rows 0..n, columns ``time`` then ``instance.variable``).
    Raises ``ConfigurationError`` for invalid options and ``CosimError`` on a failure during
    the run, with the rows so far in ``error.result``. ``progress(fraction, t, wall_s)`` is
    called at every tenth of the run.
    """
    n_steps = validate_run_options(stop_time, step_size, algorithm, clock, start_time)
    infos = check_system(system)
    times, steps = _time_grid(start_time, step_size, n_steps, clock)

    # Column layout: each instance's outputs, in instance order.
    columns, offsets, n_cols = ["time"], {}, 0
    for inst in system.instances:
        outs = infos[inst.name].names("output")
        offsets[inst.name] = (n_cols, n_cols + len(outs))
        columns += [f"{inst.name}.{v}" for v in outs]
        n_cols += len(outs)
    index = {c: i - 1 for i, c in enumerate(columns) if i}
    current = np.zeros(n_cols)
    data = np.empty((n_steps + 1, n_cols + 1))
    slaves = {inst.name: _Slave(inst.name, infos[inst.name], dict(inst.parameters), current,
                                slice(*offsets[inst.name])) for inst in system.instances}
    for name, slave in slaves.items():
        conns = [c for c in system.connections if c.dst == name]
        if conns:
            slave.set_inputs_from([c.dst_var for c in conns],
                                  [index[f"{c.src}.{c.src_var}"] for c in conns])
    order = [slaves[n] for n in system.step_order]

    rows = 0
    wall0 = _time.perf_counter()
    t = times[0]
    try:
        for inst in system.instances:
            slaves[inst.name].instantiate(_extract(Path(inst.fmu)), times[0], times[-1])
        for s in order:
            s.call("enterInitializationMode", t, s.fmu.enterInitializationMode)
            s.initialized = True
        for _ in order:
            for s in order:
                s.get_outputs(t, "enterInitializationMode")
            for s in order:
                s.set_inputs(current, t)
        for s in order:
            s.call("exitInitializationMode", t, s.fmu.exitInitializationMode)
        for s in order:
            s.get_outputs(t, "exitInitializationMode")
        data[0, 0] = t
        data[0, 1:] = current
        rows = 1
        marks = {max(1, round(n_steps * j / 10)): j / 10 for j in range(1, 11)}
        gauss_seidel = algorithm == "gauss-seidel"
        for k in range(n_steps):
            t, h = times[k], steps[k]
            if gauss_seidel:
                for s in order:
                    s.set_inputs(current, t)
                    s.do_step(t, h)
                    s.get_outputs(t)
            else:
                for s in order:
                    s.set_inputs(current, t)
                for s in order:
                    s.do_step(t, h)
                for s in order:
                    s.get_outputs(t)
            data[k + 1, 0] = times[k + 1]
            data[k + 1, 1:] = current
            rows = k + 2
            if progress is not None and k + 1 in marks:
                progress(marks[k + 1], times[k + 1], _time.perf_counter() - wall0)
    except CosimError as err:
        err.result = Result(columns, data[:rows].copy(), status=str(err),
                            wall_time_s=_time.perf_counter() - wall0)
        raise
    finally:
        for s in slaves.values():
            s.free()
    return Result(columns, data, status="ok", wall_time_s=_time.perf_counter() - wall0)
