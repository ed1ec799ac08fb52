"""The FMI 3.0 Model Exchange glue: continuous states, their derivatives, time events.

``ModelExchangeSlave`` is ``DualArmSlave`` (variables, Float64 access, the FMU state) with
pythonfmu3's ``ModelExchange`` mixin. A wrapper names its continuous states (``STATES``: output
arrays, e.g. q and qd) and implements, besides ``build``:

- ``start(t0)``: set ``self.x`` (the continuous states, flat) and the discrete state at t0;
- ``evaluate(t, x)``: publish the outputs (``output_buffer``) at time t for the state x and
  the current inputs, and return dx/dt (a flat list of floats);
- ``discrete_update(t)``: the event iteration at t (fmi3UpdateDiscreteStates); return the
  next time event, or None.

The outputs and derivatives are evaluated lazily: setting the time, the states or an input
makes them stale, reading an output or the derivatives evaluates them once.

pythonfmu3 0.3.4 bugs met here (docs/fmi3.md):
- ``get_number_of_continuous_states`` counts the derivative *variables* (2 arrays), not their
  elements (8); ``get/set_continuous_states`` call a Python getter per variable. Overridden.
- The C++ side reads ``discreteStatesNeedUpdate`` and ``nominalContinuousStatesChanged`` from
  the result of ``update_discrete_states``; pythonfmu3's own result class names them
  ``discreteStateNeedsUpdate`` and ``nominalsOfContinuousStatesChanged``, so they were never
  read. ``DiscreteStatesResult`` carries the names the C++ side reads.
- Every ``Fmi3Slave`` is a CoSimulation slave (the mixin is in the base class), so its model
  description would declare both interfaces; ``to_xml`` drops the CoSimulation element.
- An array's ``derivative`` attribute goes through the start-value formatter, which iterates it
  (TypeError on an int): ``workarounds.Float64`` writes it itself.
- fmi3GetContinuousStateDerivatives calls ``PyErr_Print`` before ``handle_py_exception``: the
  error is cleared, the C++ goes on with a NULL result and the host segfaults. The derivatives
  therefore never raise: a failure is logged (fmi3Error), the derivatives are NaN (the host's
  integrator fails on them), and the next fmi3GetFloat64, fmi3GetContinuousStates or
  fmi3UpdateDiscreteStates raises it.
"""

from __future__ import annotations

from typing import Any, NamedTuple

from pythonfmu3 import Dimension, Fmi3Causality, Fmi3Status, Fmi3Variability
from pythonfmu3.modelexchange import ModelExchange

from .slave import DualArmSlave
from .workarounds import Float64, fmi_entry as _fmi_entry


class DiscreteStatesResult(NamedTuple):
    """The result of fmi3UpdateDiscreteStates, by the attribute names pythonfmu3's C++ reads."""

    nextEventTimeDefined: bool = False
    nextEventTime: float = 0.0
    discreteStatesNeedUpdate: bool = False
    terminateSimulation: bool = False
    nominalContinuousStatesChanged: bool = False
    valuesOfContinuousStatesChanged: bool = False


class ModelExchangeSlave(DualArmSlave, ModelExchange):
    """Base class of an FMI 3.0 Model Exchange wrapper (module docstring)."""

    #: (state output, derivative name, derivative description) of each continuous state.
    STATES: tuple = ()

    def __init__(self, **kwargs: Any) -> None:
        self.x: list = []
        self._dx: list = []
        self._fresh = False
        self._pending: Exception | None = None   # a failure of the derivatives (docstring)
        super().__init__(**kwargs)
        names = {v.name: v for v in self.vars.values()}
        self._state_spans = []
        offset = 0
        for state, der, text in self.STATES:
            size = self._sizes[names[state].value_reference]
            span = slice(offset, offset + size)
            var = Float64(der, causality=Fmi3Causality.local,
                          variability=Fmi3Variability.continuous, description=text,
                          unit=self._unit(text), derivative=names[state].value_reference,
                          dimensions=[Dimension(start=str(size))],
                          getter=lambda s=span: self._derivatives()[s])
            self.register_variable(var)
            self._sizes[var.value_reference] = size
            offset += size

    def to_xml(self, model_options: dict = dict()):   # noqa: B006 - pythonfmu3's signature
        root = super().to_xml(model_options)
        for node in root.findall("CoSimulation"):
            root.remove(node)
        return root

    # --- the wrapper's hooks -------------------------------------------------------------------

    def evaluate(self, t: float, x: list) -> list:  # pragma: no cover - abstract
        raise NotImplementedError

    def discrete_update(self, t: float) -> float | None:  # pragma: no cover - abstract
        raise NotImplementedError

    # --- evaluation ------------------------------------------------------------------------------

    def _derivatives(self) -> list:
        if not self._fresh:
            self._dx = self.evaluate(self.time, self.x)
            self._fresh = True
        return self._dx

    # --- FMI calls -------------------------------------------------------------------------------

    @_fmi_entry
    def exit_initialization_mode(self):
        self.initialize_now()
        self.time = self.t0
        self._fresh = False

    def _raise_pending(self) -> None:
        if self._pending is not None:
            exc, self._pending = self._pending, None
            raise exc

    @_fmi_entry
    def get_float64(self, vrs):
        self._raise_pending()
        if not self._fresh:
            self._derivatives()
        return super().get_float64(vrs)

    @_fmi_entry
    def set_float64(self, vrs, values):
        self._fresh = False
        super().set_float64(vrs, values)

    @_fmi_entry
    def set_time(self, time: float):
        self.time = float(time)
        self._fresh = False

    def get_number_of_continuous_states(self) -> int:
        return len(self.x)

    @_fmi_entry
    def get_continuous_states(self) -> list:
        self._raise_pending()
        return list(self.x)

    @_fmi_entry
    def set_continuous_states(self, values) -> None:
        if len(values) != len(self.x):
            raise ValueError(f"setContinuousStates: {len(values)} values for {len(self.x)} "
                             "states")
        self.x = [float(v) for v in values]
        self._fresh = False

    def get_continuous_state_derivatives(self) -> list:
        # Never raises (pythonfmu3's C++ would crash the host): module docstring.
        try:
            return list(self._derivatives())
        except Exception as exc:        # noqa: BLE001 - reported by the log and NaN
            self._pending = exc
            self.log(f"getContinuousStateDerivatives at t={self.time!r} s: {exc!r}",
                     Fmi3Status.error)
            return [float("nan")] * len(self.x)

    @_fmi_entry
    def update_discrete_states(self):
        self._raise_pending()
        next_time = self.discrete_update(self.time)
        self._fresh = False
        if next_time is None:
            return DiscreteStatesResult()
        return DiscreteStatesResult(nextEventTimeDefined=True, nextEventTime=float(next_time))

    @_fmi_entry
    def do_step(self, current_time: float, step_size: float) -> bool:
        raise NotImplementedError("a Model Exchange FMU has no doStep")

    # --- the FMU state: the glue's, with the continuous states and the time ----------------------

    @_fmi_entry
    def _get_fmu_state(self) -> dict:
        state = self.state_now()
        state["me"] = {"x": list(self.x), "time": self.time}
        return state

    @_fmi_entry
    def _set_fmu_state(self, state: dict) -> None:
        self.restore_now(state)
        self.x, self.time = list(state["me"]["x"]), float(state["me"]["time"])
        self._fresh = False
