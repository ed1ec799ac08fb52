"""Workarounds for pythonfmu3 0.3.4, each with the bug it pays for (docs/fmi3.md).

- ``Float64``: pythonfmu3 writes a Float64 start value as ``f"{v:.16g}"``, which is not always
  the same double (pi/2 becomes 1.570796326794897), and cuts an array's start text longer than
  1000 characters to its first character. ``repr`` of every element is exact and never cut.
- ``Float64`` also writes the ``derivative`` attribute (a value reference), which pythonfmu3
  passes through the start-value formatter and so iterates for an array (TypeError).
- Arrays: pythonfmu3's default array setter calls ``numpy.reshape(v, newshape=...)``, a
  keyword numpy 2.4 removed, and its ``set_float64`` calls a Python setter per variable. The
  glue therefore gives every variable its own getter and setter and serves fmi3GetFloat64 /
  fmi3SetFloat64 itself (dualarm_fmi3.slave).
- ``fmi_entry``: as in pythonfmu 0.7, the C++ error path (``handle_py_exception`` ->
  ``cleanPyObject``) releases its references to the model class, the instance and the log
  queue, keeps the pointers, and releases them again in fmi3FreeInstance (or fmi3Reset). Every
  FMI entry point is wrapped so that it takes one extra reference to those three objects just
  before the exception leaves Python. pythonfmu3 then logs "Fatal py exception encountered:
  [call]" and ``repr(exception)`` on the last line, as pythonfmu 0.7 does.
- ``keep_namespace``: a no-op, so that the FMU's loader (``dualarm_fmi_core.bundle``) calls
  the glue's ``keep_namespace`` whatever the version. pythonfmu 0.7 re-runs the script at each
  instantiation and over-releases its namespace; pythonfmu3 imports the script as a module
  once, and does not.
- fmi3EnterInitializationMode of pythonfmu3 drops ``startTime`` (it never calls the slave's
  ``setup_experiment``). build_fmus.py replaces the binary by one rebuilt from pythonfmu3's
  sources that calls it (pythonfmu3_export.py; the slave's ``setup_experiment``); with
  pythonfmu3's own binary these FMUs start at t = 0 only.
"""

from __future__ import annotations

import ctypes
import functools

from pythonfmu3 import Float64 as _PythonfmuFloat64

from dualarm_fmi_core.core import xml_double

__all__ = ["Float64", "fmi_entry", "keep_namespace"]


class Float64(_PythonfmuFloat64):
    """A Float64 whose start value in modelDescription.xml round-trips exactly."""

    def to_xml(self):
        # pythonfmu3 formats ``derivative`` (a value reference) like a start value, iterating
        # it when the variable is an array: hide it from the base class, write it here.
        attrs = self._Float64__attrs
        derivative = attrs["derivative"]
        attrs["derivative"] = None
        try:
            node = super().to_xml()
        finally:
            attrs["derivative"] = derivative
        if derivative is not None:
            node.set("derivative", str(int(derivative)))
        if self.start is not None:
            values = list(self.start) if self.dimensions else [self.start]
            node.set("start", " ".join(xml_double(v) for v in values))
        return node


def keep_namespace(namespace: dict) -> None:
    """No-op under pythonfmu3 (module docstring); the FMI 2.0 glue's version is needed."""


def fmi_entry(method):
    """Wrap an FMI entry point: on an exception, pre-pay pythonfmu3's extra releases."""

    @functools.wraps(method)
    def entry(self, *args):
        try:
            return method(self, *args)
        except BaseException:
            for obj in (type(self), self, self.log_queue):
                ctypes.pythonapi.Py_IncRef(ctypes.py_object(obj))
            raise

    return entry
