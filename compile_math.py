"""The ahead-of-time compiled build of the math package ``dualarm`` (Cython 3, pure-Python mode).

The ``.py`` files in ``fmu_sources/dualarm/`` stay the one definition of the math: readable,
tested, and the fallback. Cython compiles the hot modules (``COMPILED``) from those very files
into extension modules; a ``.pxd`` beside a module (dynamics, grasp, plant, kinematics,
trajectory, disturbance, fuzzy, sliding_mode) types its hot functions and their locals as C
doubles and changes nothing else. An extension module sits beside its ``.py`` and the import
system prefers it (extension loaders come before source loaders); an extension built for
another interpreter has another ABI tag in its file name, so such a host imports the ``.py``
instead. ``DUALARM_PURE=1`` in the environment makes the package import its ``.py`` files even
where extensions exist (``dualarm/__init__.py``).

Its user is ``build_fmus.py``: ``compile_package`` on the FMUs' renamed copy ``dualarm_<tag>``,
with a cache keyed by content, so that a rebuild of unchanged sources compiles nothing. This is
the one compile of an install: ``pip install .`` installs the pure package (no setup.py). An
extension module cannot serve under another package name: Cython writes the module's full
name into it (the runtime import of a cimported module, e.g. ``dualarm.grasp``, and the
``__module__`` of its functions and classes), so modules built for an installed ``dualarm``
would import that package from inside an FMU. Only the FMUs run the hot path (the hosts step
them), so they carry the compiled modules.

Compiler flags (``CFLAGS``) and why: ``-O2`` (the speed), ``-ffp-contract=off`` (no fused
multiply-add: CPython rounds after every multiplication, so a contracted ``a * b + c`` could
give another double; x86-64's baseline has no FMA, but a ``-march`` in the user's CFLAGS would
allow it), ``-fno-fast-math`` (IEEE semantics: no reassociation, NaN and infinity kept),
``-g0`` and ``-s`` at the link (no debug symbols: 1.4 MB a module with them, in every FMU). With
these the compiled modules give the pure path's results bit for bit (tests/test_compiled_math.py).
``annotation_typing`` is off: an annotation such as ``t: float`` in the ``.py`` files stays a
hint, so every function outside the ``.pxd`` declarations keeps Python's semantics exactly
(a bad argument gets the function's own error, not Cython's TypeError).

    python compile_math.py PACKAGE_DIR OUT_DIR     # compile PACKAGE_DIR's COMPILED modules
"""

from __future__ import annotations

import hashlib
import importlib.machinery
import os
import shutil
import signal
import subprocess
import sys
import sysconfig
import tempfile
from pathlib import Path

#: The modules compiled, by stem: the plant's forward dynamics and grasp solve, the integrator,
#: the controllers and their parts, the reference and the disturbance (everything a step runs).
COMPILED = ("dynamics", "grasp", "plant", "kinematics", "trajectory", "disturbance", "fuzzy",
            "rbf", "sliding_mode", "fnn_bsmc", "bsmc", "closed_loop", "vectors")
CFLAGS = ("-O2", "-ffp-contract=off", "-fno-fast-math", "-g0")
LDFLAGS = ("-s",)
DIRECTIVES = {"language_level": 3, "annotation_typing": False, "binding": True}
#: The Cython version the build was measured with (pyproject.toml pins the same).
CYTHON_VERSION = "3.3.1"
EXT_SUFFIX = importlib.machinery.EXTENSION_SUFFIXES[0]      # e.g. .cpython-311-x86_64-linux-gnu.so
CACHE = Path(__file__).resolve().parent / "build" / "cache" / "math"
#: Parallel jobs of a build, both for Cython's translation to C and for the C compiler: one
#: per core (the modules are independent; on 2 cores this halves a quiet machine's build).
JOBS = os.cpu_count() or 1
#: The bound of one package's compile [s]: about 25 s on 2 quiet cores, 60 s on busy ones.
COMPILE_TIMEOUT = 900


def extensions(package: str, folder: Path) -> list:
    """setuptools Extensions of the COMPILED modules of ``folder`` as ``package.<stem>``."""
    from setuptools import Extension
    return [Extension(f"{package}.{stem}", [str(Path(folder) / f"{stem}.py")],
                      extra_compile_args=list(CFLAGS), extra_link_args=list(LDFLAGS))
            for stem in COMPILED]


def cythonized(package: str, folder: Path, build_dir: Path, include_dir: Path) -> list:
    """``extensions`` translated to C by Cython with DIRECTIVES (C files in ``build_dir``; the
    ``.pxd`` files under ``include_dir`` resolve one module's cimport of another)."""
    from Cython.Build import cythonize
    return cythonize(extensions(package, folder), quiet=True, compiler_directives=DIRECTIVES,
                     build_dir=str(build_dir), include_path=[str(include_dir)],
                     nthreads=JOBS if JOBS > 1 else 0)


def unavailable() -> str | None:
    """Why this machine cannot compile (no Cython, no C compiler), or None when it can."""
    try:
        import Cython
    except ImportError:
        return "Cython is not installed"
    if Cython.__version__ != CYTHON_VERSION:
        return f"Cython {Cython.__version__} is installed, the build needs {CYTHON_VERSION}"
    cc = (sysconfig.get_config_var("CC") or "cc").split()[0]
    if shutil.which(cc) is None:
        return f"no C compiler ({cc!r} is not on PATH)"
    return None


def cache_key(package_dir: Path) -> str:
    """Content hash of what the compiled modules depend on: sources, .pxd files, Cython, the
    interpreter's ABI, the flags and directives."""
    digest = hashlib.sha256()
    for part in (package_dir.name, EXT_SUFFIX, CYTHON_VERSION, repr(CFLAGS), repr(LDFLAGS),
                 repr(sorted(DIRECTIVES.items())), sys.version):
        digest.update(part.encode() + b"\0")
    paths = [package_dir / f"{stem}.py" for stem in COMPILED]
    paths += sorted(package_dir.glob("*.pxd"))       # also those cimported only (libm.pxd)
    for path in paths:
        if path.is_file():
            digest.update(path.name.encode() + b"\0" + path.read_bytes() + b"\0")
    return digest.hexdigest()[:16]


def compile_package(package_dir: Path, cache: Path = CACHE) -> tuple[list[Path], bool]:
    """Put the compiled COMPILED modules of ``package_dir`` (a package folder with its
    ``__init__.py``) beside their ``.py`` files; return (the extension files, whether they came
    from the cache). Raises RuntimeError with the compiler's last lines when compiling fails."""
    package_dir = Path(package_dir)
    entry = Path(cache) / cache_key(package_dir)
    from_cache = entry.is_dir()
    if not from_cache:
        with tempfile.TemporaryDirectory(prefix="dualarm_compile_") as tmp:
            out = Path(tmp) / "out"
            # In a session of its own, so that a timeout or a stop (Ctrl-C, SIGTERM) ends the
            # C compiler's processes too, not only the child that started them.
            proc = subprocess.Popen([sys.executable, __file__, str(package_dir), str(out)],
                                    stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                                    start_new_session=True)
            try:
                stdout, stderr = proc.communicate(timeout=COMPILE_TIMEOUT)
            except BaseException as exc:
                if hasattr(os, "killpg"):
                    os.killpg(proc.pid, signal.SIGKILL)
                else:
                    proc.kill()
                proc.wait()
                if isinstance(exc, subprocess.TimeoutExpired):
                    raise RuntimeError(f"compiling {package_dir.name} took over "
                                       f"{COMPILE_TIMEOUT} s and was stopped (a compiler that "
                                       "hangs?)") from None
                raise
            if proc.returncode != 0:
                tail = "\n".join((stderr or stdout).strip().splitlines()[-12:])
                raise RuntimeError(f"compiling {package_dir.name} failed:\n{tail}")
            built = Path(tmp) / "entry"
            shutil.copytree(out / package_dir.name, built)
            entry.parent.mkdir(parents=True, exist_ok=True)
            try:
                os.replace(built, entry)            # atomic: a concurrent build loses nothing
            except OSError:
                if not entry.is_dir():
                    raise
    files = []
    for stem in COMPILED:
        src = entry / f"{stem}{EXT_SUFFIX}"
        shutil.copy2(src, package_dir / src.name)
        files.append(package_dir / src.name)
    return files, from_cache


def _build(package_dir: Path, out: Path) -> None:
    """Compile in this (child) process: Cython to C, then the C compiler, quietly."""
    from setuptools import Distribution
    from setuptools.command.build_ext import build_ext

    package_dir, out = Path(package_dir).resolve(), Path(out).resolve()
    os.chdir(package_dir.parent)                # Cython names the modules from the package
    exts = cythonized(package_dir.name, Path(package_dir.name), out / "c", package_dir.parent)
    cmd = build_ext(Distribution({"ext_modules": exts}))
    cmd.build_lib, cmd.build_temp, cmd.parallel = str(out), str(out / "tmp"), JOBS
    cmd.ensure_finalized()
    cmd.run()


if __name__ == "__main__":
    if len(sys.argv) != 3:
        sys.exit(__doc__.strip().splitlines()[-1].strip())
    _build(Path(sys.argv[1]), Path(sys.argv[2]))
