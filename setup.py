"""The compiled math for ``pip install .``: setuptools reads the rest from pyproject.toml.

The hot modules of ``dualarm`` are compiled from their ``.py`` files with Cython
(compile_math.py: the module list, the flags and why). The extensions are optional: without a C
compiler the install still succeeds, with the pure-Python package, and says so in pip's log.

An editable install (``pip install -e .``) compiles nothing: its extensions would be written
into the source tree beside the ``.py`` files and would hide every later edit of them (the
import system prefers the extension). Developers get the pure package; build_fmus.py still
compiles the FMUs' copy.
"""

import sys
from pathlib import Path

from setuptools import setup

sys.path.insert(0, str(Path(__file__).resolve().parent))
import compile_math  # noqa: E402  (this checkout's, beside this file)

EDITABLE = bool({"editable_wheel", "develop"} & set(sys.argv))   # the command setuptools runs

try:
    ext_modules = [] if EDITABLE else compile_math.cythonized(
        "dualarm", Path("fmu_sources/dualarm"), Path("build/cython"), Path("fmu_sources"))
except ImportError:         # pyproject.toml's build requirements bring Cython; without it: pure
    ext_modules = []

setup(ext_modules=ext_modules)
