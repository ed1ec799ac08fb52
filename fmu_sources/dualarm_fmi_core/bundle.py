"""How an FMU's bundled packages import one another under their build's content tag.

In the source tree the packages import each other by their real names (``from dualarm.params
import from_flat``, ``from dualarm_fmi_core.core import SlaveCore``, ``from dualarm_fmi import
ControllerSlave``). An FMU bundles them unchanged but under tagged folder names
(``dualarm_<tag>``, ``dualarm_fmi_core_<tag>``, ``dualarm_fmi_<tag>`` or ``dualarm_fmi3_<tag>``;
build_fmus.py), because every FMU of a process shares one ``sys.modules``: FMUs of other
builds, and a host that imports the installed ``dualarm``, must never get each other's code.

The FMU's script is a loader that build_fmus.py generates; it calls :func:`load_model`, which

1. registers the build's glue packages with a meta path finder (one per build and process).
   The finder executes each of their source modules with builtins of its own whose
   ``__import__`` maps the real names to this build's tagged ones (``dualarm`` ->
   ``dualarm_<tag>``) before it imports; relative imports and every other name pass through
   unchanged. The mapping belongs to the module, so it holds for an import inside a function
   too, in any thread, and it never touches ``sys.modules`` under a real name;
2. imports every module of the math package, the core and the glue at once, so that nothing
   is imported later from a folder the host may have deleted by then (fmpy deletes an FMU's
   extracted folder after ``simulate_fmu``; the next FMU of the same build finds the modules
   in memory);
3. imports the wrapper (``<stem>.py`` beside the loader) under the loader's name plus
   ``_model``, with the same mapping, and returns its model class.

The math package imports itself by relative imports only (``.py`` and ``.pxd``), because its
compiled modules import through Cython, not through ``__import__``; so it needs no mapping.
A wrapper imports its glue as ``dualarm_fmi``: the FMI 2.0 glue in the source tree, and in an
FMI 3.0 FMU the same text gets ``dualarm_fmi3_<tag>``.

This module imports nothing but the standard library, and its package's ``__init__`` nothing
at all: the loader imports it before any mapping exists.
"""

from __future__ import annotations

import builtins
import importlib
import importlib.machinery
import importlib.util
import pkgutil
import sys
from pathlib import Path

__all__ = ["load_model", "tagged_names"]

MATH, CORE, GLUE2, GLUE3 = "dualarm", "dualarm_fmi_core", "dualarm_fmi", "dualarm_fmi3"


def tagged_names(tag: str, fmi: int) -> dict:
    """{real name: tagged name} that the glue and the wrappers of an FMI ``fmi`` FMU of build
    ``tag`` import by (module docstring)."""
    glue = f"{GLUE2 if fmi == 2 else GLUE3}_{tag}"
    names = {MATH: f"{MATH}_{tag}", CORE: f"{CORE}_{tag}", GLUE2: glue}
    if fmi == 3:
        names[GLUE3] = glue
    return names


def _mapped_import(names: dict):
    """An ``__import__`` that imports the tagged name for a real one of ``names``."""

    def __import__(name, globals=None, locals=None, fromlist=(), level=0):
        if level == 0:
            top, dot, rest = name.partition(".")
            tagged = names.get(top)
            if tagged is not None:
                name = tagged + dot + rest
        return builtins.__import__(name, globals, locals, fromlist, level)

    return __import__


class _MappedSourceLoader(importlib.machinery.SourceFileLoader):
    """A source loader that executes its module with builtins whose imports are mapped."""

    def __init__(self, fullname: str, path: str, module_builtins: dict) -> None:
        super().__init__(fullname, path)
        self.module_builtins = module_builtins

    def exec_module(self, module) -> None:
        module.__dict__["__builtins__"] = self.module_builtins
        super().exec_module(module)


class _TaggedPackages:
    """The meta path finder of one build: {tagged top-level package: its module builtins}."""

    def __init__(self) -> None:
        self.packages: dict[str, dict] = {}

    def find_spec(self, fullname, path=None, target=None):
        module_builtins = self.packages.get(fullname.partition(".")[0])
        if module_builtins is None:
            return None
        spec = importlib.machinery.PathFinder.find_spec(fullname, path)
        if spec is not None and type(spec.loader) is importlib.machinery.SourceFileLoader:
            spec.loader = _MappedSourceLoader(spec.name, spec.origin, module_builtins)
        return spec


_FINDER = _TaggedPackages()
_BUILTINS: dict[tuple, dict] = {}


def _builtins_for(names: dict) -> dict:
    """The builtins of the modules that import by ``names`` (one dict per mapping)."""
    key = tuple(sorted(names.items()))
    module_builtins = _BUILTINS.get(key)
    if module_builtins is None:
        module_builtins = dict(vars(builtins), __import__=_mapped_import(names))
        _BUILTINS[key] = module_builtins
    return module_builtins


def _register(tag: str, fmi: int) -> dict:
    """Register this build's core and FMI ``fmi`` glue with the finder; return the builtins
    of the modules of that glue and its wrappers."""
    names = tagged_names(tag, fmi)
    core = {MATH: names[MATH], CORE: names[CORE]}
    _FINDER.packages.setdefault(names[CORE], _builtins_for(core))
    glue_builtins = _builtins_for(names)
    _FINDER.packages.setdefault(names[GLUE2], glue_builtins)
    if _FINDER not in sys.meta_path:
        # A host that dropped this module (cosim drops modules whose folder is gone) imports
        # it again: the new finder replaces the old one of the same build.
        sys.meta_path[:] = [f for f in sys.meta_path if type(f).__module__ != __name__]
        sys.meta_path.insert(0, _FINDER)
    return glue_builtins


def _import_all(package: str) -> None:
    """Import ``package`` and every module in it (module docstring, point 2)."""
    module = importlib.import_module(package)
    for info in pkgutil.iter_modules(module.__path__, package + "."):
        importlib.import_module(info.name)


def load_model(namespace: dict, tag: str, fmi: int, wrapper: str, class_name: str) -> type:
    """The model class ``class_name`` of the wrapper ``<wrapper>.py`` bundled beside the
    loader whose globals are ``namespace``, imported with this build's names (module
    docstring). Cheap when it is loaded already: pythonfmu 0.7 runs the loader again at every
    instantiation, where the glue's ``keep_namespace`` pays for its namespace bug."""
    names = tagged_names(tag, fmi)
    model = f"{namespace['__name__']}_model"
    module = sys.modules.get(model)
    if module is None:
        glue_builtins = _register(tag, fmi)
        for package in (names[MATH], names[CORE], names[GLUE2]):
            _import_all(package)
        path = str(Path(namespace["__file__"]).with_name(f"{wrapper}.py"))
        spec = importlib.util.spec_from_file_location(
            model, path, loader=_MappedSourceLoader(model, path, glue_builtins))
        module = importlib.util.module_from_spec(spec)
        sys.modules[model] = module
        try:
            spec.loader.exec_module(module)
        except BaseException:
            del sys.modules[model]
            raise
    sys.modules[names[GLUE2]].keep_namespace(namespace)
    return getattr(module, class_name)
