"""What a non-Python FMI tool needs to run this project's pythonfmu FMUs, for this interpreter.

A pythonfmu FMU's binary calls into an embedded CPython but does not link libpython, and its
Python code imports numpy. A host that is not Python itself must therefore

- load this interpreter's shared libpython into the global symbol scope before it loads an FMU
  binary: ``LD_PRELOAD=<libpython>``, or ``dlopen(<libpython>, RTLD_NOW | RTLD_GLOBAL)`` in the
  host (otherwise loading fails with ``undefined symbol: _Py_NoneStruct``), and
- let that interpreter find numpy: ``PYTHONPATH=<the folder holding numpy>`` (otherwise
  fmi2Instantiate fails with ModuleNotFoundError).

The resource location the host passes to fmi2Instantiate must name the unzipped FMU's
``resources/`` folder (``file:///<unzipped dir>/resources``); pythonfmu crashes on the unzipped
root. ``host_env()`` finds both values for the running interpreter; ``python -m cosim host-env``
(cosim.cli.host_env) prints them as shell ``export`` lines. Only the checks live here: no
argument parsing, no printing, no robot code.
"""

from __future__ import annotations

import os
import shlex
import sys
import sysconfig
from dataclasses import dataclass, field
from importlib.util import find_spec

__all__ = ["HostEnv", "host_env", "find_libpython", "numpy_path"]


@dataclass(frozen=True)
class HostEnv:
    """``libpython`` and ``pythonpath`` (None when not found), and what is missing."""

    libpython: str | None
    pythonpath: str | None
    problems: tuple = field(default=())

    @property
    def complete(self) -> bool:
        return not self.problems

    @property
    def variables(self) -> dict:
        """{name: value} of the environment variables a non-Python host needs (found ones)."""
        out = {}
        if self.libpython:
            out["LD_PRELOAD"] = self.libpython
        if self.pythonpath:
            out["PYTHONPATH"] = self.pythonpath
        return out

    def lines(self) -> list:
        """``NAME=value`` lines: ``LD_PRELOAD=<libpython>``, ``PYTHONPATH=<numpy's folder>``."""
        return [f"{name}={value}" for name, value in self.variables.items()]

    def exports(self) -> list:
        """The same as shell ``export`` lines (values quoted for sh)."""
        return [f"export {name}={shlex.quote(value)}" for name, value in self.variables.items()]


def _config(name: str):
    return sysconfig.get_config_var(name)


def _libpython_candidates() -> list:
    """Where this interpreter's shared libpython may be, the versioned soname first.

    Debian installs the unversioned libpython3.X.so only with the -dev package, so INSTSONAME
    (libpython3.X.so.1.0) comes before LDLIBRARY; Debian puts it in LIBDIR/MULTIARCH.
    """
    names = [n for n in (_config("INSTSONAME"), _config("LDLIBRARY"))
             if n and ".so" in n and os.sep not in n]
    dirs = []
    for d in (_config("LIBDIR"), _config("LIBPL")):
        if d:
            dirs.append(d)
            if _config("MULTIARCH"):
                dirs.append(os.path.join(d, _config("MULTIARCH")))
    dirs.append(os.path.join(sys.base_prefix, "lib"))
    seen, out = set(), []
    for name in dict.fromkeys(names):
        for d in dirs:
            path = os.path.join(d, name)
            if path not in seen:
                seen.add(path)
                out.append(path)
    return out


def _mapped_libpython() -> str | None:
    """The libpython this process has mapped (Linux /proc/self/maps), if any."""
    version = _config("VERSION") or f"{sys.version_info[0]}.{sys.version_info[1]}"
    try:
        with open("/proc/self/maps") as f:
            for line in f:
                parts = line.split(None, 5)   # address perms offset dev inode [path]
                path = parts[5].strip() if len(parts) == 6 else ""
                base = os.path.basename(path)
                if base.startswith(f"libpython{version}") and ".so" in base \
                        and os.path.isfile(path):
                    return path
    except OSError:
        pass
    return None


def find_libpython() -> tuple:
    """(path of this interpreter's shared libpython or None, the problem or None)."""
    for path in _libpython_candidates():
        if os.path.isfile(path):
            return os.path.abspath(path), None
    mapped = _mapped_libpython()
    if mapped:
        return mapped, None
    version = _config("VERSION") or f"{sys.version_info[0]}.{sys.version_info[1]}"
    if not _config("Py_ENABLE_SHARED"):
        return None, (f"this Python has no shared libpython (built without --enable-shared): "
                      f"{sys.executable}; use a Python built with --enable-shared (pyenv: "
                      f"PYTHON_CONFIGURE_OPTS=--enable-shared) or install "
                      f"libpython{version} (Debian)")
    looked = ", ".join(_libpython_candidates()) or "(no LIBDIR/INSTSONAME in sysconfig)"
    return None, (f"the shared libpython of this Python ({sys.executable}) was not found; "
                  f"looked for {looked}")


def numpy_path() -> tuple:
    """(the folder holding this interpreter's numpy package or None, the problem or None)."""
    try:
        spec = find_spec("numpy")
    except (ImportError, ValueError):
        spec = None
    if spec is None or not spec.origin:
        return None, (f"this Python has no numpy ({sys.executable}): install it "
                      f"({sys.executable} -m pip install numpy)")
    # .../site-packages/numpy/__init__.py -> .../site-packages
    return os.path.dirname(os.path.dirname(os.path.abspath(spec.origin))), None


def host_env() -> HostEnv:
    """The environment a non-Python FMI host needs for this interpreter."""
    libpython, lib_problem = find_libpython()
    pythonpath, np_problem = numpy_path()
    return HostEnv(libpython, pythonpath, tuple(p for p in (lib_problem, np_problem) if p))
