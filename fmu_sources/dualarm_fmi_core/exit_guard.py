"""A use-after-free at process exit in pythonfmu's binary, and the FMUs' own cure.

The C++ side of pythonfmu 0.7 (FMI 2.0) and of pythonfmu3 0.3.4 (FMI 3.0) keeps its
interpreter guard in a global ``std::shared_ptr`` (``pyState``) and also clears it from a
library destructor (``finalizePythonInterpreter``). The library is never unloaded: it has
STB_GNU_UNIQUE symbols, so glibc marks it NODELETE, and fmpy's dlclose leaves it mapped. At
exit() the C++ global's destructor therefore releases the guard, and the library destructor
releases it a second time, in freed memory. valgrind shows that invalid read in every process
that loaded such an FMU and exited normally. When the freed block lies in glibc's unsorted bin,
the second release corrupts the bin's list and the process aborts after its work is done
("corrupted double-linked list", SIGABRT): seen once in CI in fmpy's Model Exchange simulation
of the plant, and in Ecos runs (docs/other_tools.md).

The cure: at instantiation, register the binary's own ``finalizePythonInterpreter`` with
``__cxa_atexit``. Exit handlers run last-registered first, so it runs before the C++ global's
destructor: it releases the guard once, while the guard is alive, and both later releases find
an empty pointer. A host that owns the interpreter (fmpy, this project's master) has finalized
Python by then, and the guard then does not touch Python; a host whose interpreter the FMU
started (a C host) gets the ``Py_Finalize`` the guard was meant to run. Linux only: the
Windows binaries clear the guard from DllMain, not examined here.
"""

from __future__ import annotations

import ctypes
import os
import sys
from pathlib import Path

__all__ = ["release_interpreter_state_at_exit"]

#: Real paths of the binaries whose guard is released at exit already (one handler each).
_REGISTERED: set[str] = set()


def release_interpreter_state_at_exit(resources: str | None) -> None:
    """Register ``finalizePythonInterpreter`` of this FMU's loaded binary as an exit handler.

    ``resources`` is the FMU's resources folder, as pythonfmu passes it; the binary of the same
    FMU is ``../binaries/<platform>/*.so``. Nothing happens for a binary that is not loaded
    in this process (the instance pythonfmu makes while building the FMU), nor off Linux.
    """
    if not resources or not sys.platform.startswith("linux"):
        return
    for binary in sorted((Path(resources).parent / "binaries").glob("*/*.so")):
        path = os.path.realpath(binary)
        if path in _REGISTERED:
            continue
        try:
            library = ctypes.CDLL(path, mode=os.RTLD_NOLOAD | os.RTLD_NOW)
            handler = ctypes.cast(library.finalizePythonInterpreter, ctypes.c_void_p)
        except (OSError, AttributeError):        # not loaded here, or not pythonfmu's binary
            continue
        register = getattr(ctypes.CDLL(None), "__cxa_atexit")
        register.argtypes = [ctypes.c_void_p, ctypes.c_void_p, ctypes.c_void_p]
        if register(handler, None, None) == 0:
            _REGISTERED.add(path)
