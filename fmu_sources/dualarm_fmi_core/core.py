"""The FMI-version-free part of a dual-arm slave: initialisation, stepping, the FMU state.

``SlaveCore`` is a mixin over the attributes every slave of this glue has (``flat``,
``inputs``, ``outputs``, ``t0``, ``t_next``, ``h_last``, ``initialized`` and the hooks
``build``, ``start``, ``advance``, ``object_state``, ``set_object_state``). It imports no FMI
library: the FMI 2.0 slave (``dualarm_fmi.slave``) and the FMI 3.0 slave
(``dualarm_fmi3.slave``) both inherit it, so the sampling, the communication-point rule and
the state format are one code for both FMI versions.
"""

from __future__ import annotations

import copy
import math
from pathlib import Path
from typing import Any
from xml.etree import ElementTree

import numpy as np

from . import state_codec


def with_unit(description: str) -> str:
    """Every description carries a unit in brackets; dimensionless ones get ``[1]``."""
    return description if "[" in description else f"{description} [1]"


def xml_double(value) -> str:
    """``repr`` of a float, the shortest exact form, and xs:double's INF, -INF, NaN (an
    infinite default, such as tau_max's, is written so that schema validation accepts it)."""
    value = float(value)
    if value != value:
        return "NaN"
    if value in (float("inf"), float("-inf")):
        return "INF" if value > 0 else "-INF"
    return repr(value)


def declared_parameter_starts(resources: str | None) -> dict:
    """{name: [start texts]} of the parameters declared in the modelDescription.xml of the FMU
    whose resources folder is ``resources`` (FMI 2.0: the start of the type element; FMI 3.0:
    the variable's, array elements separated by spaces); {} when there is none, as while the
    FMU is built."""
    path = Path(resources).parent / "modelDescription.xml" if resources else None
    if path is None or not path.is_file():
        return {}
    starts = {}
    for var in ElementTree.parse(path).getroot().iter():
        if var.get("causality") != "parameter":
            continue
        start = var.get("start")
        if var.tag == "ScalarVariable":            # FMI 2.0: <Real start=.../> inside
            start = next((c.get("start") for c in var if c.get("start") is not None), None)
        if start is not None:
            starts[var.get("name")] = start.split()
    return starts


def _parsed(kind: type, text: str):
    if kind is bool:
        return text.lower() in ("true", "1")
    return kind(text)


class FmiUsageError(ValueError):
    """The host called the FMU out of order or with an invalid communication point."""


class SlaveCore:
    """Initialisation, stepping and state over the slave's buffers (module docstring)."""

    # --- the hooks a wrapper implements (controller.py, source.py, the plant's wrapper)
    def build(self, flat: dict) -> None:  # pragma: no cover - abstract
        """Create the wrapped object from flat parameter values (may raise ParameterError)."""
        raise NotImplementedError

    def start(self, t0: float) -> None:  # pragma: no cover - abstract
        """Publish the outputs at the start time ``t0``."""
        raise NotImplementedError

    def advance(self, t: float, h: float) -> None:  # pragma: no cover - abstract
        """Perform the communication step [t, t + h)."""
        raise NotImplementedError

    def object_state(self) -> Any:
        """State of the wrapped object (default: none, for pure functions of t)."""
        return None

    def set_object_state(self, state: Any) -> None:
        """Restore what :meth:`object_state` returned."""

    def adopt_declared_starts(self, resources: str | None) -> None:
        """Take the parameter values from the FMU's own modelDescription.xml: its declared
        start values are then what the FMU runs with, also where a tool changed them (the
        FMUs inside an SSP archive declare the archive's bindings; build_fmus.build_ssp). An
        FMU as built declares the exact defaults (``repr``), so nothing changes there."""
        for name, texts in declared_parameter_starts(resources).items():
            names = [name] if name in self.flat else \
                [f"{name}[{i}]" for i in range(1, len(texts) + 1)]
            for flat_name, text in zip(names, texts):
                if flat_name in self.flat:
                    self.flat[flat_name] = _parsed(type(self.flat[flat_name]), text)

    def _pack(self, group: str) -> np.ndarray:
        """One flat array of the group's values; the per-name arrays become views of it."""
        arrays = getattr(self, group)
        flat = np.concatenate(list(arrays.values())) if arrays else np.zeros(0)
        offset = 0
        for name, a in arrays.items():
            arrays[name] = flat[offset:offset + a.size]
            offset += a.size
        return flat

    #: In Initialization Mode (between enterInitializationMode and exitInitializationMode).
    in_initialization = False
    #: A parameter was set in Initialization Mode since the outputs were last published.
    outputs_stale = False

    def set_start_time(self, start_time: float) -> None:
        """setupExperiment (FMI 2.0; FMI 3.0: the startTime of enterInitializationMode)."""
        if not math.isfinite(start_time):
            raise FmiUsageError(f"start time {start_time!r} is not finite")
        self.t0 = float(start_time)

    def enter_initialization_now(self) -> None:
        """enterInitializationMode: publish the outputs at t0 with the parameters as set.

        A host reads the calculated outputs in Initialization Mode and sets them as the inputs
        of other FMUs before exitInitializationMode (the fmpy master, Ecos), so they must be
        those of the parameters set so far and of the start time, not those of the defaults at
        t = 0 published at instantiation (a Case 1 system's plant took its first ``qdd`` from
        the disturbance's default Case 2 torque that way). A parameter set in Initialization
        Mode marks them stale, and the next read publishes them again
        (:meth:`refresh_initial_outputs`)."""
        self.in_initialization = True
        self.refresh_initial_outputs()

    def refresh_initial_outputs(self) -> None:
        """Publish the outputs at t0 with the parameters as set. Parameters that do not build,
        or inputs the start refuses (a ValueError: ParameterError, UnreachableError,
        InputError), leave the outputs as they were: exitInitializationMode builds and starts
        again and fails there with that error, as before."""
        self.outputs_stale = False
        try:
            self.build(dict(self.flat))
            self.start(self.t0)
        except ValueError:
            return

    def parameter_changed(self) -> None:
        """A fixed parameter was set: in Initialization Mode the outputs are then stale."""
        if self.in_initialization:
            self.outputs_stale = True

    def initialize_now(self) -> None:
        """exitInitializationMode: build the object from the parameters, publish at t0."""
        self.build(dict(self.flat))
        self.start(self.t0)
        self.t_next = self.t0
        self.h_last = None
        self.initialized = True
        self.in_initialization = self.outputs_stale = False

    def step_now(self, t: float, h: float) -> None:
        """doStep(t, h): check the communication point, advance, remember where it ends."""
        self.check_communication_point(t, h)
        self.advance(t, h)
        self.t_next = t + h
        self.h_last = h

    def check_communication_point(self, t: float, h: float) -> None:
        """Raise FmiUsageError unless ``t`` is the expected point and ``h`` > 0.

        The tolerance (1e-6 of the previous step, at least a few ulp) accepts a master that
        computes t_k = k h from an integer count while the FMU expected t_(k-1) + h.
        """
        if not self.initialized:
            raise FmiUsageError(f"doStep at t={t!r} s before exitInitializationMode")
        if not (h > 0.0 and math.isfinite(h)):
            raise FmiUsageError(f"doStep at t={t!r} s: step size h={h!r} s must be > 0 and "
                                "finite")
        expected = self.t_next
        tol = 8.0 * math.ulp(max(abs(expected), 1.0))
        if self.h_last is not None:
            tol = max(tol, 1e-6 * self.h_last)
        if not abs(t - expected) <= tol:
            raise FmiUsageError(f"doStep: expected currentCommunicationPoint = {expected!r} s "
                                f"but was {t!r} s (step size {h!r} s)")

    def set_fixed_parameter(self, name: str, value: Any) -> None:
        if self.initialized:
            raise FmiUsageError(f"parameter {name} is fixed: it cannot be set to {value!r} "
                                "after initialization (use fmi3Reset)")
        self.flat[name] = value
        self.parameter_changed()

    def state_now(self) -> dict:
        """The complete FMU state (a tree state_codec serialises exactly)."""
        return {
            "model": type(self).__name__,
            "flat": dict(self.flat),
            "inputs": {k: v.copy() for k, v in self.inputs.items()},
            "outputs": {k: v.copy() for k, v in self.outputs.items()},
            "t0": self.t0, "t_next": self.t_next, "h_last": self.h_last,
            "initialized": self.initialized,
            "object": copy.deepcopy(self.object_state()) if self.initialized else None,
        }

    def restore_now(self, state: dict) -> None:
        """Restore what :meth:`state_now` returned (StateFormatError if it is not ours)."""
        if "invalid" in state:
            raise state_codec.StateFormatError(state["invalid"])
        if state.get("model") != type(self).__name__:
            raise state_codec.StateFormatError(
                f"FMU state belongs to model {state.get('model')!r}, not {type(self).__name__!r}")
        if set(state["flat"]) != set(self.flat) or set(state["inputs"]) != set(self.inputs) \
                or set(state["outputs"]) != set(self.outputs):
            raise state_codec.StateFormatError("FMU state does not match this FMU's variables")
        if state["initialized"] and (not self.initialized or state["flat"] != self.flat):
            self.build(dict(state["flat"]))
        self.flat = dict(state["flat"])
        for group, saved in (("inputs", state["inputs"]), ("outputs", state["outputs"])):
            for key, values in saved.items():
                getattr(self, group)[key][:] = values   # in place: views into the buffers
        self.t0, self.t_next, self.h_last = state["t0"], state["t_next"], state["h_last"]
        self.initialized = state["initialized"]
        if self.initialized:
            self.set_object_state(copy.deepcopy(state["object"]))

    @staticmethod
    def _fmu_state_to_bytes(state: dict) -> bytes:
        return state_codec.to_bytes(state)

    @staticmethod
    def _fmu_state_from_bytes(data: bytes) -> dict:
        # Called on the class: an exception here would hit the error path without an
        # instance to protect, so bad bytes fail in _set_fmu_state instead.
        try:
            return state_codec.from_bytes(data)
        except state_codec.StateFormatError as exc:
            return {"invalid": str(exc)}
