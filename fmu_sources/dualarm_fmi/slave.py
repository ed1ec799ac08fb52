"""The FMI glue shared by the five wrappers: variables, initialisation, stepping, FMU state.

``DualArmSlave`` is a pythonfmu ``Fmi2Slave`` that a wrapper specialises with a class attribute
and three hooks:

- ``definition``: the FMU's ``dualarm.interface.FmuDefinition``; ``__init__`` registers its
  parameters, inputs and outputs from it (the one definition of the interface) and computes
  the outputs at t = 0 for the default parameters;
- ``build(flat)`` turns the flat parameter values into the wrapped object (once, at
  ``exit_initialization_mode``; a ``ParameterError`` there fails that FMI call with its message);
- ``start(t0)`` publishes the outputs at the start time, ``advance(t, h)`` performs one
  communication step (one object call, results copied out).

Every variable value lives in a numpy array of this instance (``self.inputs[name]``,
``self.outputs[name]``; a scalar variable is an array of shape (1,)), so the FMU state is one
dict and two instances in one process share nothing. All inputs are packed into one flat array
``self.input_buffer`` and all outputs into ``self.output_buffer``, in the interface's order;
the per-name arrays are views into them.

Speed: fmi2GetReal / fmi2SetReal on inputs or on outputs only (what a master does every step)
take a fast path: the value references are resolved once per distinct request and then served
by one numpy slice or ``take`` on the flat buffer, instead of pythonfmu's per-variable getter,
setter and isinstance check (about 1 us per variable). Requests that mix kinds or touch
parameters go through pythonfmu's path with its checks. The communication-point check follows the
Reference-FMUs: ``doStep(t, h)`` must start where the previous step ended (or at the start time)
and ``h`` must be positive, else the call fails with both values in the message.

Failures raise: pythonfmu turns an exception into fmi2Fatal (the only failure status it can
return besides fmi2Discard) and writes its text to the host's logger when logging is on. Every
FMI entry point is wrapped by ``workarounds.fmi_entry`` (pythonfmu 0.7's error path
over-releases three objects; see that module).
"""

from __future__ import annotations

import math
from typing import Any, Iterable
from xml.etree.ElementTree import Element, SubElement

import numpy as np
from pythonfmu import Boolean, Fmi2Causality, Fmi2Initial, Fmi2Slave, Fmi2Variability, Integer

from dualarm.interface import FmuDefinition, Port
from dualarm.params import flat_variables

from dualarm_fmi_core.controller import ControllerCore
from dualarm_fmi_core.core import FmiUsageError, SlaveCore, with_unit
from dualarm_fmi_core.exit_guard import release_interpreter_state_at_exit
from dualarm_fmi_core.source import SourceCore
from dualarm_fmi_core.units import exponents, unit_of
from .workarounds import Real, fmi_entry as _fmi_entry, keep_namespace

__all__ = ["ControllerSlave", "DualArmSlave", "FmiUsageError", "SourceSlave",
           "keep_namespace"]


_FMI_TYPE = {bool: Boolean, int: Integer, float: Real}


class DualArmSlave(SlaveCore, Fmi2Slave):
    """Base class of the wrappers (see the module docstring for the hooks)."""

    #: The FMU's interface; a wrapper sets it.
    definition: FmuDefinition

    #: At most this many distinct value-reference requests are planned per instance (a master
    #: repeats a handful; a host that reads variables one by one falls back beyond it).
    MAX_IO_PLANS = 64

    def __init__(self, **kwargs: Any) -> None:
        super().__init__(**kwargs)
        release_interpreter_state_at_exit(self.resources)
        self.flat: dict[str, Any] = {}          # parameter values by flat FMI name
        self._units: dict[str, dict] = {}       # unit -> SI exponents, for UnitDefinitions
        self.inputs: dict[str, np.ndarray] = {}
        self.outputs: dict[str, np.ndarray] = {}
        self._io_vrs: dict[str, list] = {"inputs": [], "outputs": []}
        self._get_plans: dict[tuple, tuple] = {}
        self._set_plans: dict[tuple, Any] = {}
        self.t0 = 0.0                           # start time from setup_experiment
        self.t_next: float | None = None        # expected next communication point
        self.h_last: float | None = None
        self.initialized = False
        d = self.definition
        self.description = d.description
        if d.parameters is not None:
            self.register_parameters(d.parameters(), exclude=d.exclude)
        for extra in d.extra:
            self.add_parameter(extra.name, _FMI_TYPE[extra.kind], extra.kind(extra.start),
                               extra.text)
        for port in d.inputs:
            self._register_port(port, "inputs")
        for port in d.outputs:
            self._register_port(port, "outputs")
        self.input_buffer = self._pack("inputs")    # all inputs, flat, in interface order
        self.output_buffer = self._pack("outputs")  # all outputs, flat, in interface order
        self._io_pos = {group: {vr: i for i, vr in enumerate(vrs)}
                        for group, vrs in self._io_vrs.items()}
        # The defaults are checked at instantiation (a wrapper whose defaults fail cannot be
        # built), and a host that reads an output before initialisation gets the value at
        # t = 0 for them. The outputs are initial="calculated" (_register_port).
        self.adopt_declared_starts(self.resources)
        self.build(dict(self.flat))
        self.start(0.0)

    # --- registration ---------------------------------------------------------------------

    def register_parameters(self, params: Any, exclude: Iterable[str] = ()) -> None:
        """Register the flat variables of parameter set ``params`` as fixed parameters.

        Real for floats, Integer for integers and enumerations (index into the choices),
        Boolean for flags; start values are the set's values.
        """
        skip = set(exclude)
        for v in flat_variables(params):
            if v.name in skip:
                continue
            if v.kind not in _FMI_TYPE:
                raise TypeError(f"parameter {v.name} of type {v.kind.__name__} has no FMI type")
            self.add_parameter(v.name, _FMI_TYPE[v.kind], v.kind(v.default), v.description)

    def add_parameter(self, name: str, kind: type, default: Any, description: str) -> None:
        """Register one fixed parameter stored in ``self.flat[name]``."""
        self.flat[name] = default
        convert = {Real: float, Integer: int, Boolean: bool}[kind]
        description = with_unit(description)
        extra = {"unit": self._unit(description)} if kind is Real else {}
        self.register_variable(kind(
            name, causality=Fmi2Causality.parameter, variability=Fmi2Variability.fixed,
            description=description, getter=lambda n=name: self.flat[n],
            setter=lambda value, n=name, c=convert: self._set_parameter(n, c(value)), **extra))

    def _unit(self, description: str) -> str | None:
        """The unit in brackets at the end of ``description``, recorded for UnitDefinitions
        (None when it is not a unit expression, e.g. a list of units)."""
        unit = unit_of(description)
        powers = None if unit is None else exponents(unit)
        if powers is None:
            return None
        self._units[unit] = powers
        return unit

    def _set_parameter(self, name: str, value: Any) -> None:
        if self.initialized:
            raise FmiUsageError(f"parameter {name} is fixed: it cannot be set to {value!r} "
                                "after initialization (use fmi2Reset)")
        self.flat[name] = value
        self.parameter_changed()

    def _register_port(self, port: Port, group: str) -> None:
        """Register ``port`` as Real inputs (continuous) or outputs (continuous, calculated:
        every output's value at initialisation depends on the parameters or the inputs, or
        could in another FMU of this glue, so none declares a start value).

        Values live in ``self.inputs[name]`` / ``self.outputs[name]`` (shape (length,))."""
        store = getattr(self, group)
        store[port.name] = np.full(port.length, float(port.start))
        for i, fmi_name in enumerate(port.fmi_names):
            if group == "inputs":
                var = Real(fmi_name, causality=Fmi2Causality.input,
                           variability=Fmi2Variability.continuous, description=port.text,
                           unit=self._unit(port.text),
                           getter=lambda n=port.name, i=i: self.inputs[n][i],
                           setter=lambda value, n=port.name, i=i:
                           self.inputs[n].__setitem__(i, value))
            else:
                var = Real(fmi_name, causality=Fmi2Causality.output,
                           variability=Fmi2Variability.continuous,
                           initial=Fmi2Initial.calculated, description=port.text,
                           unit=self._unit(port.text),
                           getter=lambda n=port.name, i=i: self.outputs[n][i])
            self.register_variable(var)
            self._io_vrs[group].append(var.value_reference)

    def to_xml(self, model_options: dict | None = None):
        """pythonfmu's model description, plus the ``<UnitDefinitions>`` of the variables'
        units (SI exponents, dualarm_fmi_core.units) and the ``<InitialUnknowns>`` that FMI
        2.0 requires for calculated outputs (pythonfmu 0.7 writes neither; without
        dependencies listed, each depends on every known, which is true of qdd and F), and the
        outputs that depend on no input (``Port.feedthrough``)."""
        root = super().to_xml({} if model_options is None else model_options)
        # UnitDefinitions follow the interface element (FMI 2.0 schema order).
        definitions = Element("UnitDefinitions")
        for unit, powers in sorted(self._units.items()):
            SubElement(SubElement(definitions, "Unit", name=unit), "BaseUnit",
                       {k: str(v) for k, v in powers.items()})
        root.insert(list(root).index(root.find("CoSimulation")) + 1, definitions)
        indices = [i + 1 for i, v in enumerate(self.vars.values())
                   if v.causality == Fmi2Causality.output
                   and v.initial == Fmi2Initial.calculated]
        if indices:
            unknowns = SubElement(root.find("ModelStructure"), "InitialUnknowns")
            for index in indices:
                SubElement(unknowns, "Unknown", attrib={"index": str(index)})
        # Outputs that depend on no input (Port.feedthrough False): dependencies="", so that a
        # master can break a feedback loop at them (an absent list means "on every input").
        names = [v.name for v in self.vars.values()]
        free = {n for port in self.definition.outputs if not port.feedthrough
                for n in port.fmi_names}
        for unknown in root.findall("ModelStructure/Outputs/Unknown"):
            if names[int(unknown.get("index")) - 1] in free:
                unknown.set("dependencies", "")
        return root

    # --- fast value access (module docstring, "Speed") --------------------------------------

    def _io_plan(self, vrs: tuple) -> tuple | None:
        """(buffer, index) serving ``vrs`` if all are inputs or all are outputs, else None.

        ``index`` is a slice when the references are consecutive in the buffer, else an
        integer array for ``take``.
        """
        for group, buffer in (("outputs", self.output_buffer), ("inputs", self.input_buffer)):
            pos = self._io_pos[group]
            if vrs and all(vr in pos for vr in vrs):
                idx = [pos[vr] for vr in vrs]
                if idx == list(range(idx[0], idx[0] + len(idx))):
                    return group, buffer, slice(idx[0], idx[0] + len(idx))
                return group, buffer, np.array(idx, dtype=np.intp)
        return None

    def _cached_plan(self, plans: dict, vrs) -> tuple | None:
        key = tuple(vrs)
        plan = plans.get(key)
        if plan is None:
            plan = self._io_plan(key)
            if plan is not None and len(plans) < self.MAX_IO_PLANS:
                plans[key] = plan
        return plan

    @_fmi_entry
    def get_real(self, vrs):
        if self.outputs_stale:
            self.refresh_initial_outputs()
        plan = self._cached_plan(self._get_plans, vrs)
        if plan is None:
            return super().get_real(vrs)
        _, buffer, index = plan
        return (buffer[index] if type(index) is slice else buffer.take(index)).tolist()

    # The hooks (build, start, advance, object_state, set_object_state) are SlaveCore's.

    # --- FMI calls ------------------------------------------------------------------------

    @_fmi_entry
    def setup_experiment(self, start_time: float, stop_time: float | None = None,
                         tolerance: float | None = None) -> None:
        self.set_start_time(start_time)

    @_fmi_entry
    def exit_initialization_mode(self) -> None:
        self.initialize_now()

    @_fmi_entry
    def do_step(self, current_time: float, step_size: float) -> bool:
        self.step_now(current_time, step_size)
        return True

    @_fmi_entry
    def set_real(self, vrs, values):
        plan = self._cached_plan(self._set_plans, vrs)
        if plan is None or plan[0] != "inputs":
            super().set_real(vrs, values)       # parameters, mixed, or outputs (no setter)
            return
        self.input_buffer[plan[2]] = values

    @_fmi_entry
    def set_integer(self, vrs, values):
        super().set_integer(vrs, values)

    @_fmi_entry
    def set_boolean(self, vrs, values):
        super().set_boolean(vrs, values)

    @_fmi_entry
    def set_string(self, vrs, values):
        super().set_string(vrs, values)

    @_fmi_entry
    def enter_initialization_mode(self):
        super().enter_initialization_mode()
        self.enter_initialization_now()

    @_fmi_entry
    def terminate(self):
        super().terminate()

    # --- FMU state (fmi2GetFMUstate / SetFMUstate / (De)SerializeFMUstate) ---------------

    @_fmi_entry
    def _get_fmu_state(self) -> dict:
        return self.state_now()

    @_fmi_entry
    def _set_fmu_state(self, state: dict) -> None:
        self.restore_now(state)

    # pythonfmu calls _fmu_state_to_bytes / _fmu_state_from_bytes on the class, not on the
    # instance: SlaveCore's static methods (the model name travels inside the state).


class ControllerSlave(ControllerCore, DualArmSlave):
    """A controller FMU: the hooks of dualarm_fmi_core.controller on this slave."""


class SourceSlave(SourceCore, DualArmSlave):
    """A source FMU: the hooks of dualarm_fmi_core.source on this slave."""
