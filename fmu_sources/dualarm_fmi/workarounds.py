"""Workarounds for pythonfmu 0.7.0, each with the bug it pays for.

- ``Real``: pythonfmu writes a Real start value as ``f"{start:.16g}"``, which is not always the
  same double (pi/2 becomes 1.570796326794897); a host that sets parameters from the XML start
  values would then run with other numbers than the defaults. ``repr`` is the shortest exact
  form. pythonfmu's Real has no ``unit`` either; this one writes it.
- ``keep_namespace``: fmi2Instantiate (``findClass``) re-executes the FMU's script (the loader
  that build_fmus.py generates; ``dualarm_fmi_core.bundle.load_model`` calls this) with the
  module's ``__dict__`` as globals and then releases that dict although it only borrowed it.
- ``fmi_entry``: the C++ error path (``handle_py_exception``) releases its references to the
  model class, the instance and the instance's log queue, keeps the pointers, and releases them
  again in fmi2FreeInstance (or fmi2Reset). One failed call therefore over-releases three
  objects: the log list is freed while the instance still holds it and the next garbage
  collection crashes the host (seen as a segfault in pytest after a test of a failing doStep).
  Every FMI entry point is wrapped so that it takes one extra reference to those three objects
  just before the exception leaves Python. If a later pythonfmu fixes its error path, this
  costs three small leaked objects per failed instance, never a crash.
"""

from __future__ import annotations

import ctypes
import functools
from xml.etree.ElementTree import Element, SubElement

from pythonfmu import Real as _PythonfmuReal
from pythonfmu.variables import ScalarVariable

from dualarm_fmi_core.core import xml_double

__all__ = ["Real", "fmi_entry", "keep_namespace"]


class Real(_PythonfmuReal):
    """A Real whose start value in modelDescription.xml round-trips exactly, with the ``unit``
    attribute that pythonfmu's Real lacks (a name of the model's UnitDefinitions)."""

    def __init__(self, name: str, unit: str | None = None, **kwargs) -> None:
        super().__init__(name, **kwargs)
        self.unit = unit

    def to_xml(self) -> Element:
        parent = ScalarVariable.to_xml(self)
        attrib = {} if self.start is None else {"start": xml_double(self.start)}
        if self.unit is not None:
            attrib["unit"] = self.unit
        SubElement(parent, "Real", attrib)
        return parent


def keep_namespace(namespace: dict) -> None:
    """Called with the globals of the FMU's script every time that script runs.

    Each instantiation re-runs this call, so it adds exactly the reference it will lose (plus
    one harmless extra reference from the first import); without it, after a few instances the
    script's namespace is freed under the running code (segfault on the next
    instantiation).
    """
    ctypes.pythonapi.Py_IncRef(ctypes.py_object(namespace))


def fmi_entry(method):
    """Wrap an FMI entry point: on an exception, pre-pay pythonfmu's extra releases."""

    @functools.wraps(method)
    def entry(self, *args):
        try:
            return method(self, *args)
        except BaseException:
            for obj in (type(self), self, self.log_queue):
                ctypes.pythonapi.Py_IncRef(ctypes.py_object(obj))
            raise

    return entry
