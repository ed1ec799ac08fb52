"""Physics and control math of the FNN-BSMC dual-arm robot, free of any FMI code.

Modules: params (parameter sets), kinematics, dynamics (M, C, friction, grasp forces, the
implicit forward dynamics), plant (fixed-step integrator), trajectory (reference), disturbance
(scenarios), fuzzy, rbf, bsmc, fnn_bsmc (controllers), metrics, closed_loop (monolithic run).
The same functions serve the FMUs, the monolithic reference run and the tests.

The hot modules may also exist compiled (extension modules beside the ``.py`` files, built by
compile_math.py at the repository root from the same files). The import system prefers them.
``DUALARM_PURE=1`` in the environment, set before the first import, makes this package import
its ``.py`` files instead (the same results, bit for bit). ``math_path()`` says which path is
in use.
"""

import os as _os
import sys as _sys
from importlib.machinery import (BYTECODE_SUFFIXES as _BYTECODE, SOURCE_SUFFIXES as _SOURCE,
                                 FileFinder as _FileFinder, SourceFileLoader as _SourceLoader,
                                 SourcelessFileLoader as _SourcelessLoader)

__version__ = "0.1.0"

if _os.environ.get("DUALARM_PURE", "") not in ("", "0"):
    # The finder of this package's folder, with the source loaders only: every submodule is
    # then imported from its .py file (the path finder asks this cache first).
    for _folder in __path__:
        _sys.path_importer_cache[_folder] = _FileFinder(
            _folder, (_SourceLoader, _SOURCE), (_SourcelessLoader, _BYTECODE))


def math_path() -> str:
    """"compiled" when the forward dynamics (the plant's hot path) is an extension module,
    else "pure"."""
    from . import dynamics
    return "pure" if dynamics.__file__.endswith(".py") else "compiled"
