"""The FMI 3.0 glue of the five wrappers: variables as arrays, fast Float64 access, the state.

``DualArmSlave`` is a pythonfmu3 ``Fmi3Slave`` with the same class attribute and hooks as the
FMI 2.0 glue (``dualarm_fmi.slave``): ``definition`` (the FMU's
``dualarm.interface.FmuDefinition``), ``build(flat)``, ``start(t0)``, ``advance(t, h)``,
``object_state()`` / ``set_object_state(state)``, both on ``dualarm_fmi_core.core.SlaveCore``.
The wrappers are the same text for both versions (they import their glue as ``dualarm_fmi``,
which an FMI 3.0 FMU maps to this package: ``dualarm_fmi_core.bundle``).

Variables, from the one interface definition:
- a port of size n is one Float64 array of dimension n (``q``, ``tau``, ``F``), a scalar port
  a scalar (``x_load``, ``load_mass``);
- the flat parameters ``m[1]`` ... ``m[4]`` of a parameter set are one fixed Float64 array
  ``m`` of dimension 4; integers are Int32, flags Boolean, both scalars;
- every Float64 has the ``unit`` attribute (UnitDefinitions, dualarm_fmi_core.units) and the same
  description as in FMI 2.0, its unit in brackets.

Values live where the FMI 2.0 glue keeps them (``self.flat`` by the flat names ``m[1]``,
``self.inputs`` / ``self.outputs`` as views into ``input_buffer`` / ``output_buffer``), so the
hooks, the state and the arithmetic are the same. fmi3GetFloat64 / fmi3SetFloat64 on inputs
or on outputs only are served by one numpy slice or ``take`` per request (plans cached by the
request), anything else variable by variable with its checks.
"""

from __future__ import annotations

import re
from typing import Any, Iterable

import numpy as np
from pythonfmu3 import (Boolean, Dimension, Fmi3Causality, Fmi3Initial, Fmi3Slave, Fmi3Status,
                        Fmi3StepResult, Fmi3Variability, Int32)

from dualarm.errors import DivergenceError, InputError
from dualarm.interface import FmuDefinition, Port
from dualarm.params import flat_variables

from dualarm_fmi_core.controller import ControllerCore
from dualarm_fmi_core.core import FmiUsageError, SlaveCore, with_unit
from dualarm_fmi_core.exit_guard import release_interpreter_state_at_exit
from dualarm_fmi_core.source import SourceCore
from dualarm_fmi_core.units import unit_of
from .units import unit_definition
from .workarounds import Float64, fmi_entry as _fmi_entry, keep_namespace

__all__ = ["ControllerSlave", "DualArmSlave", "FmiUsageError", "SourceSlave",
           "keep_namespace"]

_FMI_TYPE = {bool: Boolean, int: Int32, float: Float64}
#: What fmi3DoStep reports as fmi3Error instead of Fatal (do_step).
STEP_ERRORS = (FmiUsageError, InputError, DivergenceError)
_ERROR = Fmi3StepResult(status=Fmi3Status.error)
_ELEMENT = re.compile(r"(.+)\[(\d+)\]")


class DualArmSlave(SlaveCore, Fmi3Slave):
    """Base class of the FMI 3.0 wrappers (module docstring)."""

    definition: FmuDefinition
    MAX_IO_PLANS = 64

    def __init__(self, **kwargs: Any) -> None:
        super().__init__(**kwargs)
        release_interpreter_state_at_exit(self.resources)
        self.flat: dict[str, Any] = {}
        self.inputs: dict[str, np.ndarray] = {}
        self.outputs: dict[str, np.ndarray] = {}
        self._spans: dict[int, tuple] = {}      # vr -> (group, first, stop) in its buffer
        self._sizes: dict[int, int] = {}        # vr -> number of values
        self._plans: dict[tuple, tuple] = {}
        self.t0 = 0.0
        self.t_next: float | None = None
        self.h_last: float | None = None
        self.initialized = False
        self.time = 0.0                         # the independent variable FMI 3.0 requires
        d = self.definition
        self.description = d.description
        self.register_variable(Float64("time", causality=Fmi3Causality.independent,
                                       variability=Fmi3Variability.continuous,
                                       description="simulation time [s]", unit=self._unit("[s]"),
                                       getter=lambda: self.time))
        self._sizes[0] = 1
        if d.parameters is not None:
            self.register_parameters(d.parameters(), exclude=d.exclude)
        for extra in d.extra:
            self._add_parameter([extra.name], extra.kind, [extra.kind(extra.start)],
                                f"{extra.description} [{extra.unit}]")
        offsets = {"inputs": 0, "outputs": 0}
        for group, ports in (("inputs", d.inputs), ("outputs", d.outputs)):
            for port in ports:
                self._register_port(port, group, offsets[group])
                offsets[group] += port.length
        self.input_buffer = self._pack("inputs")
        self.output_buffer = self._pack("outputs")
        self.adopt_declared_starts(self.resources)
        self.build(dict(self.flat))
        self.start(0.0)

    # --- registration ---------------------------------------------------------------------

    def register_parameters(self, params: Any, exclude: Iterable[str] = ()) -> None:
        """The flat variables of ``params`` as fixed parameters, ``x[1..n]`` as array ``x``."""
        skip = set(exclude)
        groups: dict[str, list] = {}
        for v in flat_variables(params):
            m = _ELEMENT.fullmatch(v.name)
            groups.setdefault(m.group(1) if m else v.name, []).append(v)
        for base, members in groups.items():
            names = [v.name for v in members]
            if skip.issuperset(names):
                continue
            if skip.intersection(names):
                raise TypeError(f"parameter {base}: an FMI 3.0 array is excluded whole or not")
            kind = members[0].kind
            if kind not in _FMI_TYPE or (len(members) > 1 and kind is not float):
                raise TypeError(f"parameter {base} of type {kind.__name__} has no FMI 3.0 type")
            self._add_parameter(names, kind, [kind(v.default) for v in members],
                                members[0].description)

    def _add_parameter(self, names: list, kind: type, defaults: list,
                       description: str) -> None:
        """One fixed parameter: a scalar (one flat name) or an array (``base[1..n]``)."""
        for n, value in zip(names, defaults):
            self.flat[n] = value
        array = len(names) > 1 or _ELEMENT.fullmatch(names[0]) is not None
        name = _ELEMENT.fullmatch(names[0]).group(1) if array else names[0]
        names = tuple(names)
        description = with_unit(description)
        extra = {}
        if array:
            extra["dimensions"] = [Dimension(start=str(len(names)))]
            getter = lambda: [self.flat[n] for n in names]          # noqa: E731
            setter = lambda values: [self.set_fixed_parameter(n, float(v))  # noqa: E731
                                     for n, v in zip(names, values)]
        else:
            convert = kind
            getter = lambda: self.flat[names[0]]                    # noqa: E731
            setter = lambda value: self.set_fixed_parameter(names[0], convert(value))  # noqa
        if kind is float:
            extra["unit"] = self._unit(description)
        var = _FMI_TYPE[kind](name, causality=Fmi3Causality.parameter,
                              variability=Fmi3Variability.fixed, description=description,
                              getter=getter, setter=setter, **extra)
        self.register_variable(var)
        self._sizes[var.value_reference] = len(names)

    def _unit(self, description: str) -> str | None:
        """The unit of a description, defined in UnitDefinitions (None if not a unit)."""
        unit = unit_of(description)
        definition = None if unit is None else unit_definition(unit)
        if definition is None:
            return None
        if unit not in self.units:
            self.register_units([definition])
        return unit

    def _register_port(self, port: Port, group: str, first: int) -> None:
        """``port`` as a Float64 input (continuous) or output (continuous, calculated, as in
        the FMI 2.0 glue: its value at initialisation depends on parameters or inputs)."""
        store = getattr(self, group)
        store[port.name] = np.full(port.length, float(port.start))
        extra = {} if port.size is None else {"dimensions": [Dimension(start=str(port.size))]}
        if port.size is None:
            getter = lambda n=port.name: float(store[n][0])          # noqa: E731
        else:
            getter = lambda n=port.name: store[n].tolist()           # noqa: E731
        if group == "inputs":
            setter = lambda values, n=port.name: store[n].__setitem__(  # noqa: E731
                slice(None), values)
            var = Float64(port.name, causality=Fmi3Causality.input,
                          variability=Fmi3Variability.continuous, description=port.text,
                          unit=self._unit(port.text), getter=getter, setter=setter, **extra)
        else:
            var = Float64(port.name, causality=Fmi3Causality.output,
                          variability=Fmi3Variability.continuous,
                          initial=Fmi3Initial.calculated,
                          description=port.text, unit=self._unit(port.text), getter=getter,
                          **extra)
        self.register_variable(var)
        self._sizes[var.value_reference] = port.length
        self._spans[var.value_reference] = (group, first, first + port.length)

    # --- Float64 access (module docstring) --------------------------------------------------

    def _plan(self, vrs) -> tuple | None:
        """(group, index) serving ``vrs`` if all are inputs or all outputs, else None."""
        key = tuple(vrs)
        plan = self._plans.get(key)
        if plan is None:
            spans = [self._spans.get(vr) for vr in key]
            if not key or None in spans or len({s[0] for s in spans}) != 1:
                return None
            idx = [i for _, first, stop in spans for i in range(first, stop)]
            index = slice(idx[0], idx[-1] + 1) if idx == list(range(idx[0], idx[-1] + 1)) \
                else np.array(idx, dtype=np.intp)
            plan = (spans[0][0], index)
            if len(self._plans) < self.MAX_IO_PLANS:
                self._plans[key] = plan
        return plan

    def _buffer(self, group: str) -> np.ndarray:
        return self.input_buffer if group == "inputs" else self.output_buffer

    @_fmi_entry
    def get_float64(self, vrs):
        if self.outputs_stale:
            self.refresh_initial_outputs()
        plan = self._plan(vrs)
        if plan is not None:
            buffer, index = self._buffer(plan[0]), plan[1]
            return (buffer[index] if type(index) is slice else buffer.take(index)).tolist()
        values: list = []
        for vr in vrs:
            var = self._variable(vr, Float64, "Float64")
            value = var.getter()
            values.extend(value) if var.dimensions else values.append(float(value))
        return values

    @_fmi_entry
    def set_float64(self, vrs, values):
        plan = self._plan(vrs)
        if plan is not None and plan[0] == "inputs":
            index = plan[1]
            n = (index.stop - index.start) if type(index) is slice else len(index)
            if len(values) != n:
                raise FmiUsageError(f"setFloat64: {len(values)} values for {n} elements")
            self.input_buffer[index] = values
            return
        offset = 0
        for vr in vrs:
            var = self._variable(vr, Float64, "Float64")
            if var.setter is None:
                raise FmiUsageError(f"{var.name} is {var.causality.name}: it cannot be set")
            n = self._sizes[vr]
            if offset + n > len(values):
                raise FmiUsageError(f"setFloat64: too few values for {var.name}")
            var.setter(values[offset:offset + n] if var.dimensions else values[offset])
            offset += n
        if offset != len(values):
            raise FmiUsageError(f"setFloat64: {len(values)} values for {offset} elements")

    def _variable(self, vr: int, cls: type, type_name: str):
        var = self.vars.get(vr)
        if var is None:
            raise FmiUsageError(f"no variable with value reference {vr}")
        if not isinstance(var, cls):
            raise FmiUsageError(f"variable {var.name} (value reference {vr}) is not "
                                f"{type_name}")
        return var

    # --- the other FMI calls ----------------------------------------------------------------

    @_fmi_entry
    def get_int32(self, vrs):
        return super().get_int32(vrs)

    @_fmi_entry
    def set_int32(self, vrs, values):
        super().set_int32(vrs, values)

    @_fmi_entry
    def get_boolean(self, vrs):
        return super().get_boolean(vrs)

    @_fmi_entry
    def set_boolean(self, vrs, values):
        super().set_boolean(vrs, values)

    @_fmi_entry
    def setup_experiment(self, start_time: float) -> None:
        """fmi3EnterInitializationMode's startTime: pythonfmu3's binary as this project builds
        it (pythonfmu3_export.py) calls this first; pythonfmu3's own never does (t0 = 0)."""
        self.set_start_time(start_time)
        self.time = self.t0

    @_fmi_entry
    def enter_initialization_mode(self):
        super().enter_initialization_mode()
        self.enter_initialization_now()

    @_fmi_entry
    def exit_initialization_mode(self):
        self.initialize_now()
        self.time = self.t0

    @_fmi_entry
    def do_step(self, current_time: float, step_size: float):
        """fmi3DoStep. A usage error (a communication point out of order, a step size that is
        not positive, a non-finite input) and a diverging model return fmi3Error with the
        reason logged: pythonfmu3 takes a step result's ``status`` as the call's status, and
        FMI 3.0 lets a host reset the instance or restore a state after fmi3Error. The
        message's last line is the exception's repr, as in pythonfmu3's Fatal text (cosim
        reads that line). Any other exception stays Fatal (docs/fmi_notes.md §5)."""
        try:
            self.step_now(current_time, step_size)
        except STEP_ERRORS as exc:
            self.log(f"doStep(t={current_time!r} s, h={step_size!r} s) failed:\n{exc!r}",
                     status=Fmi3Status.error)
            return _ERROR
        self.time = current_time + step_size
        return True

    @_fmi_entry
    def terminate(self):
        super().terminate()

    @_fmi_entry
    def _get_fmu_state(self) -> dict:
        return self.state_now()

    @_fmi_entry
    def _set_fmu_state(self, state: dict) -> None:
        self.restore_now(state)

    def to_xml(self, model_options: dict = dict()):   # noqa: B006 - pythonfmu3's signature
        """pythonfmu3's model description, with ``dependencies=""`` on the Co-Simulation
        outputs that depend on no input (``Port.feedthrough`` False), so that a master can
        break a feedback loop at them; a Model Exchange FMU would have to name the states
        they depend on, and declares nothing (model_exchange.py)."""
        root = super().to_xml(model_options)
        if root.find("CoSimulation") is None or root.find("ModelExchange") is not None:
            return root
        free = {port.name for port in self.definition.outputs if not port.feedthrough}
        names = {str(vr): v.name for vr, v in self.vars.items()}
        for output in root.findall("ModelStructure/Output"):
            if names.get(output.get("valueReference")) in free:
                output.set("dependencies", "")
        return root

    # The hooks (build, start, advance, object_state, set_object_state) are SlaveCore's.


class ControllerSlave(ControllerCore, DualArmSlave):
    """A controller FMU: the hooks of dualarm_fmi_core.controller on this slave."""


class SourceSlave(SourceCore, DualArmSlave):
    """A source FMU: the hooks of dualarm_fmi_core.source on this slave."""
