"""pythonfmu3's export library rebuilt so that fmi3EnterInitializationMode passes the start time.

pythonfmu3 0.3.4's binary (``pythonfmu-export``, its ``cppfmu/fmi_functions.cpp``) drops the five
arguments of ``fmi3EnterInitializationMode`` and never calls the slave's ``SetupExperiment``, so
a pythonfmu3 FMU never learns the start time and cannot start at t != 0 (docs/fmi3.md, bug 3).
No other FMI call carries the start time before the host reads the outputs of Initialization
Mode, so the Python side cannot recover it; the cure is in the binary. The wheel ships the
library's C++ sources (``pythonfmu3/pythonfmu-export/``): this module copies them, makes
``fmi3EnterInitializationMode`` call ``SetupExperiment(toleranceDefined, tolerance, startTime,
stopTimeDefined, stopTime)`` first (which calls the slave's ``setup_experiment(start_time)``,
as the FMI 2.0 pythonfmu does), and builds it with CMake and the C++ compiler, the wheel's own
build (``build_unix.sh``). The result is cached under ``build/cache/pythonfmu3-export/<key>``
(key: the patched sources and the interpreter's version), so a rebuild compiles nothing.

build_fmus.py puts the library into every FMI 3.0 FMU of this host's platform in place of
pythonfmu3's; where CMake or a compiler is missing (``unavailable``), the FMUs keep pythonfmu3's
binary and start at t = 0 only, and build_fmus.py says so.
"""

from __future__ import annotations

import hashlib
import platform
import shutil
import subprocess
import sys
import sysconfig
import tempfile
from pathlib import Path

CACHE = Path(__file__).resolve().parent / "build" / "cache" / "pythonfmu3-export"
#: The function as pythonfmu3 0.3.4 writes it, and as patched.
ORIGINAL = """fmi3Status fmi3EnterInitializationMode(fmi3Instance c, fmi3Boolean, fmi3Float64, \
fmi3Float64, fmi3Boolean, fmi3Float64)
{
    const auto component = reinterpret_cast<Component*>(c);
    try {
        component->slave->EnterInitializationMode();"""
PATCHED = """fmi3Status fmi3EnterInitializationMode(fmi3Instance c, fmi3Boolean toleranceDefined, \
fmi3Float64 tolerance, fmi3Float64 startTime, fmi3Boolean stopTimeDefined, fmi3Float64 stopTime)
{
    const auto component = reinterpret_cast<Component*>(c);
    try {
        // pythonfmu3 0.3.4 dropped these arguments: the slave never learnt its start time.
        component->slave->SetupExperiment(toleranceDefined, tolerance, startTime,
                                          stopTimeDefined, stopTime);
        component->slave->EnterInitializationMode();"""
FUNCTIONS = Path("src") / "cppfmu" / "fmi_functions.cpp"
TIMEOUT_S = 600     # a configure and build of three C++ files takes seconds; never hang


def _sources() -> Path:
    import pythonfmu3

    return Path(pythonfmu3.__file__).resolve().parent / "pythonfmu-export"


def platform_folder() -> str | None:
    """pythonfmu3's binaries folder of this host (``x86_64-linux``), None where it builds none."""
    system = {"Linux": "linux", "Darwin": "darwin", "Windows": "windows"}.get(platform.system())
    bits = "x86_64" if sys.maxsize > 2 ** 32 else "x86"
    if system is None or platform.machine().lower() not in ("x86_64", "amd64", "i386", "i686"):
        return None
    return f"{bits}-{system}"


def unavailable() -> str | None:
    """Why the library cannot be built here (None when it can)."""
    if platform_folder() is None:
        return f"pythonfmu3 builds no binary for {platform.system()} {platform.machine()}"
    if platform.system() == "Windows":
        return "the patched export library is built on Linux and macOS only"
    for tool in ("cmake", "c++"):
        if shutil.which(tool) is None:
            return f"{tool} is not installed (the FMI 3.0 FMUs start at t = 0 only)"
    try:
        text = (_sources() / FUNCTIONS).read_text()
    except (ImportError, OSError) as exc:
        return f"pythonfmu3's export sources are missing ({exc})"
    if ORIGINAL not in text and PATCHED not in text:
        return "pythonfmu3's fmi3EnterInitializationMode is not the one this patch knows"
    return None


def cache_key() -> str:
    h = hashlib.sha256()
    for path in sorted(_sources().rglob("*")):
        if path.is_file() and "build" not in path.relative_to(_sources()).parts:
            h.update(str(path.relative_to(_sources())).encode())
            h.update(path.read_bytes())
    h.update(PATCHED.encode())
    h.update(f"{sys.version_info[:2]} {sysconfig.get_platform()}".encode())
    return h.hexdigest()[:16]


def library(cache: Path = CACHE) -> tuple[Path, bool]:
    """The patched library for this host (built, or from the cache) and whether it came from
    the cache. Raises RuntimeError with the build's last lines when building fails."""
    ext = {"Linux": ".so", "Darwin": ".dylib"}[platform.system()]
    entry = Path(cache) / cache_key()
    lib = entry / f"libpythonfmu-export{ext}"
    if lib.is_file():
        return lib, True
    with tempfile.TemporaryDirectory(prefix="pythonfmu3_export_") as tmp:
        src = Path(tmp) / "pythonfmu-export"
        shutil.copytree(_sources(), src, ignore=shutil.ignore_patterns("build"))
        functions = src / FUNCTIONS
        functions.write_text(functions.read_text().replace(ORIGINAL, PATCHED))
        build = src / "build"
        for cmd in (["cmake", "-S", str(src), "-B", str(build), "-DCMAKE_BUILD_TYPE=Release",
                     f"-DPython3_EXECUTABLE={sys.executable}"],
                    ["cmake", "--build", str(build), "--config", "Release"]):
            try:
                p = subprocess.run(cmd, capture_output=True, text=True, timeout=TIMEOUT_S)
            except subprocess.TimeoutExpired:
                raise RuntimeError(f"{' '.join(cmd[:2])} took more than {TIMEOUT_S} s") from None
            if p.returncode != 0:
                tail = "\n".join((p.stdout + p.stderr).strip().splitlines()[-5:])
                raise RuntimeError(f"building pythonfmu3's export library failed:\n{tail}")
        # CMakeLists.txt writes the library into <sources>/../resources/binaries/<platform>.
        built = list((Path(tmp) / "resources" / "binaries").rglob(f"*{ext}"))
        if len(built) != 1:
            raise RuntimeError(f"building pythonfmu3's export library gave {len(built)} "
                               f"libraries, expected 1")
        entry.mkdir(parents=True, exist_ok=True)
        part = lib.with_name(lib.name + ".part")
        shutil.copy2(built[0], part)
        part.replace(lib)
    return lib, False


def prepare(say=None) -> Path | None:
    """The patched library (built or from the cache), or None where it cannot be built;
    ``say`` (e.g. print) gets the line that tells which."""
    reason = unavailable()
    if reason is None:
        try:
            lib, cached = library()
        except RuntimeError as exc:
            reason = str(exc)
        else:
            if say is not None:
                say("FMI 3.0 binary: pythonfmu3's, rebuilt to pass the start time"
                    + (" (from the cache)" if cached else ""))
            return lib
    if say is not None:
        say(f"FMI 3.0 binary: pythonfmu3's, start time 0 only ({reason})")
    return None


def put_into(fmu: Path, lib: Path) -> None:
    """Replace the export library of this host's platform inside the FMU ``fmu`` (pythonfmu3
    names it ``binaries/<platform>/<modelIdentifier><ext>``) by ``lib``; the other entries are
    copied as they are."""
    import zipfile

    fmu = Path(fmu)
    target = f"binaries/{platform_folder()}/{fmu.stem}{lib.suffix}"
    part = fmu.with_name(fmu.name + ".part")
    with zipfile.ZipFile(fmu) as src, zipfile.ZipFile(part, "w", zipfile.ZIP_DEFLATED) as dst:
        if target not in src.namelist():
            raise RuntimeError(f"{fmu.name} has no {target} to replace")
        for info in src.infolist():
            dst.writestr(info, lib.read_bytes() if info.filename == target else src.read(info))
    part.replace(fmu)
