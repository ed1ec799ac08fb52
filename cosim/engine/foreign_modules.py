"""An FMU's own Python code: the modules its resources folder bundles, not the host's copies.

A pythonfmu FMU imports its slave module, and what that imports, from its ``resources/``
folder (pythonfmu puts the folder on ``sys.path``). Python finds a name it has imported
before in ``sys.modules`` first, and the host's installed packages through its meta path
finders (an editable install's finder answers for submodules too). So a user's controller
FMU bundling its own package ``dualarm`` (a modified copy of our math) silently ran the host's
``dualarm``: the package the host process (and the supervised child, forked from it) imported.

``own_modules(unzipdir)`` is wrapped around each FMU's instantiation (where pythonfmu imports
the slave module), by cosim.engine.fmi2_instance and fmi3_instance:

- the top-level names the resources folder holds (a package folder, a ``.py`` file, an
  extension module) are its ``shadowed`` names; the FMI glue libraries (pythonfmu,
  pythonfmu3: every such FMU bundles its copy, and one copy per process is what their C side
  works with) are left to the host;
- the host's modules under those names (those not imported from an FMU's resources folder,
  ours or another host's) are taken out of ``sys.modules``, and a finder placed first in
  ``sys.meta_path`` resolves those names, and their submodules, from the FMU's folder;
- in the supervised child (``keep_fmu_modules``, called once at the child's start: the process
  is the FMU's and ends with the run) the FMU's modules and its finder stay, so that an import
  the FMU's code makes later (inside a function, at a doStep) finds its own code too;
- in the host's own process (``isolation='none'``) the FMU's modules under the shadowed names
  leave ``sys.modules`` after the instantiation, the host's are put back and the finder
  removed: the host's later imports get the host's code. The FMU keeps every module it
  imported while instantiating (its names are bound); an import it makes only later, at a
  doStep, then finds the host's module. That is the limit of running
  foreign FMUs in-process; the supervised child (the default) has none.

Nothing changes for an FMU that shadows none of the host's modules: our own FMUs bundle
content-tagged names (``dualarm_<tag>``) that the host never imports. The modules taken out
are kept referenced here (``_KEPT``): code bound to them keeps working and nothing of them is
freed while an FMU may still call it.
"""

from __future__ import annotations

import contextlib
import importlib.machinery
import os
import sys
from pathlib import Path
from typing import Iterator

__all__ = ["own_modules", "shadowed_names", "keep_fmu_modules"]

#: Packages every pythonfmu FMU bundles a copy of, left to the host (module docstring).
GLUE_PACKAGES = frozenset({"pythonfmu", "pythonfmu3"})
#: The resources folders of the FMUs instantiated in this process: their modules are an
#: FMU's own, never the host's.
_FOLDERS: list = []
#: Every module taken out of sys.modules (the host's, and in-process the FMU's): kept alive.
_KEPT: list = []
#: True in the supervised child: the FMU's modules and finders stay (``keep_fmu_modules``).
_KEEP = [False]


def keep_fmu_modules() -> None:
    """Called in the supervised child: the FMUs' own modules stay for the whole run."""
    _KEEP[0] = True


def shadowed_names(resources: str | os.PathLike) -> set:
    """The top-level module names the folder ``resources`` provides (a package folder, a
    ``.py`` file, an extension module), without the FMI glue packages."""
    names = set()
    try:
        entries = list(os.scandir(resources))
    except OSError:
        return names
    suffixes = tuple(importlib.machinery.all_suffixes())
    for entry in entries:
        if entry.is_dir():
            if entry.name.isidentifier() and (Path(entry.path) / "__init__.py").exists():
                names.add(entry.name)
        elif entry.name.endswith(suffixes):
            stem = entry.name.split(".", 1)[0]
            if stem.isidentifier():
                names.add(stem)
    return names - GLUE_PACKAGES


class _FolderFinder:
    """A meta path finder that resolves ``names`` and their submodules from ``folder``."""

    def __init__(self, folder: str, names: set):
        self.folder, self.names = folder, names

    def find_spec(self, fullname, path=None, target=None):
        top = fullname.partition(".")[0]
        if top not in self.names:
            return None
        if fullname == top:
            return importlib.machinery.PathFinder.find_spec(fullname, [self.folder])
        parent = sys.modules.get(fullname.rpartition(".")[0])
        search = list(getattr(parent, "__path__", None) or path or [])
        return importlib.machinery.PathFinder.find_spec(fullname, search)


def _from_an_fmu(module) -> bool:
    """Whether ``module`` was imported from an FMU's resources folder: one handled here, or
    any folder ``resources`` beside a modelDescription.xml (another host's extraction, such as
    libcosim's in this process)."""
    path = getattr(module, "__file__", None) or next(iter(getattr(module, "__path__", []) or
                                                          []), None)
    return _in_an_fmu(path)


def _in_an_fmu(path: str | None) -> bool:
    """Whether the file or folder ``path`` lies in an FMU's resources folder."""
    if not path:
        return False
    path = os.path.realpath(path)
    if any(path.startswith(f + os.sep) for f in _FOLDERS):
        return True
    return any(p.name == "resources" and (p.parent / "modelDescription.xml").is_file()
               for p in Path(path).parents)


def _host_modules(names: set) -> dict:
    """{name: module} of the host's own modules under ``names`` (none of an FMU's)."""
    return {n: m for n, m in list(sys.modules.items())
            if n.partition(".")[0] in names and not _from_an_fmu(m)}


@contextlib.contextmanager
def own_modules(unzipdir: str | os.PathLike) -> Iterator[set]:
    """Around an FMU's instantiation: its bundled modules, not the host's (module docstring).
    Yields the shadowed names (empty for an FMU without Python resources)."""
    resources = os.path.realpath(os.path.join(unzipdir, "resources"))
    names = shadowed_names(resources)
    if not names:
        yield names
        return
    if resources not in _FOLDERS:
        _FOLDERS.append(resources)
    host = _host_modules(names)
    if not host:                # nothing the host imported is shadowed (our own FMUs)
        try:
            yield names
        finally:
            if not _KEEP[0]:
                _leave_to_the_host(resources, names, {})
        return
    for name in host:
        del sys.modules[name]
    _KEPT.extend(host.values())
    finder = _FolderFinder(resources, names)
    sys.meta_path.insert(0, finder)
    try:
        yield names
    finally:
        if not _KEEP[0]:
            with contextlib.suppress(ValueError):
                sys.meta_path.remove(finder)
            # none of the FMU's modules stays (a next instantiation imports them again, as
            # the first did), and the host's are back
            own = [n for n in list(sys.modules) if n.partition(".")[0] in names]
            _KEPT.extend(sys.modules.pop(n) for n in own)
            sys.modules.update(host)
            _leave_to_the_host(resources, names, host)


def _host_can_find(name: str) -> bool:
    """Whether the host finds a module ``name`` outside every FMU's resources folder: on its
    path, or through one of its meta path finders (an editable install's)."""
    path = [p for p in sys.path if not _in_an_fmu(os.path.join(p or os.curdir, "x"))]
    for finder in sys.meta_path:
        if isinstance(finder, _FolderFinder):
            continue
        find = getattr(finder, "find_spec", None)
        if find is None:
            continue
        try:
            found = find(name, path) if finder is importlib.machinery.PathFinder \
                else find(name, None)
        except (ImportError, ValueError, TypeError):
            continue
        if found is not None and not _in_an_fmu(found.origin or next(
                iter(found.submodule_search_locations or []), None)):
            return True
    return False


def _leave_to_the_host(resources: str, names: set, host: dict) -> None:
    """In the host's own process, after an instantiation: the names the host can import
    itself are the host's again. pythonfmu put the FMU's ``resources`` first on
    ``sys.path`` and imported the FMU's modules; left so, the host's next import of such a
    name (``import dualarm.metrics`` in the host, or in a process it spawns, which inherits
    its ``sys.path``) got the FMU's copy. Those of the FMU's modules leave ``sys.modules``
    (kept alive in ``_KEPT``) and its folder moves to the end of ``sys.path``, where its
    other modules are still found. Nothing changes for an FMU whose names the host cannot
    import (ours: ``dualarm_<tag>``)."""
    theirs = {n for n in names if n in host or _host_can_find(n)}
    if not theirs:
        return
    for name in [n for n in list(sys.modules) if n.partition(".")[0] in theirs
                 and n not in host]:
        if _from_an_fmu(sys.modules[name]):
            _KEPT.append(sys.modules.pop(name))
    entries = [p for p in sys.path if os.path.realpath(p or os.curdir) == resources]
    if entries:
        sys.path[:] = [p for p in sys.path if p not in entries] + entries
