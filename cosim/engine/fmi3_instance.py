"""FMI 3.0 instances on ``fmpy.fmi3.FMU3Slave``, with the interface of ``FmuInstance``.

The master (cosim/engine/master.py) picks this class for an FMU whose fmiVersion is 3.0 and drives it
exactly like an FMI 2.0 instance: ``instantiate``, ``call``, ``set_inputs_from``,
``set_inputs``, ``do_step``, ``get_outputs``, ``free``, the ``outputs`` view into the current
row, ``initialized`` and ``fmu.enterInitializationMode`` / ``fmu.exitInitializationMode``.

Variables are the scalar ``Element`` views of cosim.engine.system (``q[2]`` is element 1 of the array
``q``). FMI 3.0 gets and sets whole arrays, so:
- outputs: one fmi3GetFloat64 of the Float64 outputs' value references in their order, whose
  values are the scalar outputs in column order (straight into the row when all outputs are
  Float64);
- inputs: the connected scalars are gathered into one buffer of whole arrays (an element that
  is not connected keeps its start value) and set with one fmi3SetFloat64;
- parameters: the overridden elements of an array replace those of its start values, and the
  whole array is set once.

The stepping calls are the raw ctypes functions with preallocated arguments, their status
checked here, as in FmuInstance. fmi3DoStep's flags: ``terminateSimulation`` or an early
return (not allowed at instantiation) fail the step. The logger is one callback per instance
(FMI 3.0's callback has no variadic arguments, so fmpy's proxy is not involved).
"""

from __future__ import annotations

import contextlib
import ctypes
import logging
import math

import numpy as np
from fmpy.fmi1 import FMICallException
from fmpy.fmi3 import FMU3Slave, fmi3Boolean, fmi3Float64, fmi3True

from .errors import CosimError
from .foreign_modules import own_modules
from .fmi2_instance import FmuInstance
from .system import ModelInfo, coerce_value

_log = logging.getLogger(__name__)
_c_double_p = ctypes.POINTER(ctypes.c_double)
_INTS = ("Int8", "UInt8", "Int16", "UInt16", "Int32", "UInt32", "Int64", "UInt64")
#: fmpy's setter and getter of each FMI 3.0 type (an Enumeration is an Int64 in FMI 3.0).
_SETTERS = {"Float64": "setFloat64", "Float32": "setFloat32", "Boolean": "setBoolean",
            "String": "setString", "Enumeration": "setInt64",
            **{t: f"set{t}" for t in _INTS}}
_GETTERS = {"Float32": "getFloat32", "Boolean": "getBoolean", "Enumeration": "getInt64",
            **{t: f"get{t}" for t in _INTS}}


def _parse_start(element, value):
    return coerce_value(element, value, element.name) if value is not None else 0


class FmuInstance3(FmuInstance):
    """One instantiated FMI 3.0 FMU (module docstring); errors as in FmuInstance."""

    def __init__(self, name: str, info: ModelInfo, parameters: dict, outputs: np.ndarray,
                 out_slice: slice):
        self._identify(name, info, parameters)
        elements = [v for v in info.description.modelVariables if v.causality == "output"]
        self.out_names = [e.name for e in elements]
        self.outputs = outputs[out_slice]
        real = [e for e in elements if e.fmi3_type == "Float64"]
        self._contiguous = len(real) == len(elements)
        self.real_out = [i for i, e in enumerate(elements) if e.fmi3_type == "Float64"]
        self.other_out = [(i, e) for i, e in enumerate(elements) if e.fmi3_type != "Float64"]
        vrs = list(dict.fromkeys(e.valueReference for e in real))
        self._out_vr = (ctypes.c_uint * len(vrs))(*vrs)
        self._n_out_vr, self._n_out = len(vrs), len(real)
        self._real_buf = np.zeros(len(real))
        self._real_ptr = (self.outputs if self._contiguous else
                          self._real_buf).ctypes.data_as(_c_double_p)
        self.in_vr = None
        self._n_in_vr = self._n_in = 0
        self.in_buf = np.zeros(0)
        self.in_src = np.zeros(0, dtype=np.intp)
        self.in_pos = None
        self._in_ptr = None
        self._typed_in, self._conversion, self._linear = [], None, None
        self._set = self._do_step = self._get = None
        self._event, self._terminate, self._early = fmi3Boolean(), fmi3Boolean(), fmi3Boolean()
        self._last = fmi3Float64()
        self._flags = (ctypes.byref(self._event), ctypes.byref(self._terminate),
                       ctypes.byref(self._early), ctypes.byref(self._last))

    # --- wiring
    def _setter(self, var):
        """fmpy's setter of the variable's FMI 3.0 type (Int32, Boolean, ...)."""
        return getattr(self.fmu, _SETTERS[var.fmi3_type])

    def set_inputs_from(self, names: list, src_index: list,
                        connections: list | None = None) -> None:
        """Inputs ``names`` (scalar names) from the row entries ``src_index``, through
        ``connections`` (their transformations; None: none). Integer and Boolean inputs are
        scalars (cosim.engine.system.check_system), set one by one."""
        names, src_index = self._split_inputs(names, src_index, connections)
        if not names:
            return
        elements = [self.info.variables[n] for n in names]
        arrays = list(dict.fromkeys(e.valueReference for e in elements))
        first = {e.valueReference: e for e in self.info.description.modelVariables
                 if e.valueReference in arrays and e.index in (0, None)}
        offsets, total = {}, 0
        for vr in arrays:
            offsets[vr] = total
            total += first[vr].size
        starts = [0.0] * total
        for e in self.info.description.modelVariables:
            if e.valueReference in offsets:
                starts[offsets[e.valueReference] + (e.index or 0)] = \
                    float(_parse_start(e, e.start))
        self.in_vr = (ctypes.c_uint * len(arrays))(*arrays)
        self._n_in_vr, self._n_in = len(arrays), total
        self.in_buf = np.array(starts, dtype=float)
        self.in_src = np.asarray(src_index, dtype=np.intp)
        pos = np.array([offsets[e.valueReference] + (e.index or 0) for e in elements],
                       dtype=np.intp)
        self.in_pos = None if np.array_equal(pos, np.arange(total)) else pos
        self._in_tmp = np.zeros(len(elements))
        self._in_ptr = self.in_buf.ctypes.data_as(_c_double_p)

    # --- lifecycle
    def instantiate(self, unzipdir: str, start: float, stop: float) -> None:
        md = self.info.native
        self.fmu = FMU3Slave(guid=md.guid, unzipDirectory=unzipdir,
                             modelIdentifier=md.coSimulation.modelIdentifier,
                             instanceName=self.name)
        try:
            with own_modules(unzipdir):    # its bundled Python code, not the host's
                self.fmu.instantiate(loggingOn=True, logMessage=self._on_log3)
            if not self.fmu.component:
                raise CosimError(self.name, "instantiate", start,
                                 self.last_message or "fmi3InstantiateCoSimulation returned "
                                 "NULL", phase="initialization")
        except Exception as exc:
            with contextlib.suppress(Exception):   # free() will not: there is no component
                self.fmu.freeLibrary()
            if isinstance(exc, CosimError):
                raise
            raise CosimError(self.name, "instantiate", start, self.reason(exc),
                             phase="initialization") from None
        self.component = self.fmu.component
        functions = self.fmu._functions
        self._set = functions["fmi3SetFloat64"]
        self._do_step = functions["fmi3DoStep"]
        self._get = functions["fmi3GetFloat64"]
        # FMI 3.0 has no setupExperiment: the start and stop times go with
        # enterInitializationMode, which the master calls without arguments.
        enter = self.fmu.enterInitializationMode
        self.fmu.enterInitializationMode = lambda: enter(startTime=start, stopTime=stop)
        self._set_parameters(start)

    def _set_parameters(self, t: float) -> None:
        arrays: dict = {}
        for name, value in self.parameters.items():
            e = self.info.variables[name]
            value = coerce_value(e, value, f"{self.name}.{name}")
            if e.index is None:
                arrays[e.valueReference] = (name, e, [value])
                continue
            if e.valueReference not in arrays:
                starts = [_parse_start(x, x.start) for x in self.info.description.modelVariables
                          if x.valueReference == e.valueReference]
                arrays[e.valueReference] = (name.partition("[")[0], e, starts)
            arrays[e.valueReference][2][e.index] = value
        for vr, (label, e, values) in arrays.items():
            if e.fmi3_type not in _SETTERS:
                raise CosimError(self.name, f"set({label})", t, f"parameters of type "
                                 f"{e.fmi3_type} are not supported by cosim",
                                 phase="parameter")
            setter = getattr(self.fmu, _SETTERS[e.fmi3_type])
            self.call(f"{_SETTERS[e.fmi3_type]}({label})", t, setter, [vr], values,
                      phase="parameter")

    def _on_log3(self, env, status, category, message) -> None:
        self._on_log(env, None, status, category, message)

    def set_inputs(self, current: np.ndarray, t: float, phase: str = "step") -> None:
        if self.in_vr is not None:
            transform = self._conversion is not None or self._linear is not None
            if self.in_pos is None:
                np.take(current, self.in_src, out=self.in_buf)
                if transform:
                    self._transform(self.in_buf)
            else:
                np.take(current, self.in_src, out=self._in_tmp)
                if transform:
                    self._transform(self._in_tmp)
                self.in_buf[self.in_pos] = self._in_tmp
            status = self._set(self.component, self.in_vr, self._n_in_vr, self._in_ptr,
                               self._n_in)
            if status > 1:
                raise self.failed("setFloat64", "fmi3SetFloat64", status, t, phase)
        if self._typed_in:
            self._set_typed(current, t, phase)

    def do_step(self, t: float, h: float) -> None:
        status = self._do_step(self.component, t, h, fmi3True, *self._flags)
        if status > 1:
            raise self.failed("doStep", "fmi3DoStep", status, t)
        if self._terminate.value:
            raise CosimError(self.name, "doStep", t, self.last_message or
                             "the FMU asked to terminate the simulation")
        if self._early.value:
            raise CosimError(self.name, "doStep", t, "the FMU returned early at "
                             f"t={self._last.value!r} s")

    def get_outputs(self, t: float, call: str = "doStep", phase: str = "step") -> None:
        """Read every output into the current row; a non-finite value fails ``call`` at t."""
        status = self._get(self.component, self._out_vr, self._n_out_vr, self._real_ptr,
                           self._n_out)
        if status > 1:
            raise self.failed("getFloat64", "fmi3GetFloat64", status, t, phase)
        if not self._contiguous:
            self.outputs[self.real_out] = self._real_buf
            try:
                for i, e in self.other_out:
                    values = getattr(self.fmu, _GETTERS[e.fmi3_type])([e.valueReference],
                                                                      e.size)
                    self.outputs[i] = float(values[e.index or 0])
            except (FMICallException, KeyError) as exc:
                raise CosimError(self.name, "get", t, self.reason(exc), phase=phase) from None
        if not math.isfinite(self.outputs.sum()):
            raise self.non_finite(call, t, phase)

    # free(): FmuInstance's (terminate if initialized, then freeInstance; FMI 3.0 instances
    # are not in the FMI 2.0 logger registry, which it also clears).
