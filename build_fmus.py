"""Build the dual-arm robot's co-simulation FMUs: FMI 2.0 (pythonfmu) and FMI 3.0 (pythonfmu3).

    python build_fmus.py [--fmi 2|3|all] [--dest DIR] [--ssp-dest DIR] [--no-ssp] [--no-me]
                         [--pure] [--doc FILE.md]

FMUs go to ``--dest`` (default <repo>/build/fmus for FMI 2.0, <repo>/build/fmus3 for FMI 3.0;
with ``--fmi all`` a given ``--dest`` gets the FMI 2.0 FMUs and ``<dest>3`` the FMI 3.0 ones):
the five of ``dualarm.interface.FMUS``, each from its wrapper script in ``fmu_sources/``; FMI 3.0
also the Model Exchange plant ``DualArmRobotME.fmu`` (``PLANT_ME``; ``--no-me`` leaves it out,
``build_all(..., me=True)`` builds it).

**One interface, two exporters.** Both versions build from the same wrapper scripts, the same
math package and the same interface definitions. Every FMU bundles the math package
``dualarm``, the FMI-version-free glue ``dualarm_fmi_core`` and its version's glue:
``dualarm_fmi`` (pythonfmu) for FMI 2.0, ``dualarm_fmi3`` (pythonfmu3, which registers vectors
as arrays) for FMI 3.0. The SSP files are FMI 2.0 only (libcosim has no FMI 3.0). The SSP 1.0
system files ``case1.ssp``, ``case2.ssp`` (FNN-BSMC) and ``case1-bsmc.ssp``, ``case2-bsmc.ssp``
(the FMUs inside, parameters bound inline, the 1 ms step in the OSP annotation; cosim/engine/ssp.py) go
to ``--ssp-dest`` (default: ``ssp`` next to the FMU folder, i.e. <dest>/../ssp).

The host needs only Python and numpy. The FMUs can get, set and serialise their state.

**Compiled math.** Where Cython and a C compiler are present, the hot modules of the bundled
``dualarm_<tag>`` are also compiled for the building interpreter (compile_math.py) and sit
beside their ``.py`` files: a host with the same Python imports them, any other host the
``.py`` files. The build says which path it built; ``--pure`` (``build_all(..., pure=True)``)
bundles the ``.py`` files only. Compiled modules are cached by content under
``build/cache/math``, so rebuilding unchanged sources compiles nothing.

**Each build owns its module names.** A pythonfmu FMU runs in the host's interpreter, where
all FMUs share one ``sys.modules``: two FMUs that bundle a package of one name get whichever
was imported first. So the packages are bundled under names for their content:
``dualarm_<tag>``, ``dualarm_fmi_core_<tag>``, ``dualarm_fmi_<tag>`` / ``dualarm_fmi3_<tag>``,
where ``<tag>`` is the first 10 hex digits of the SHA-256 of every bundled source file
(``source_tag``). The packages are copied unchanged; no source text is rewritten. The FMU's
script is a small generated loader, ``<stem>_<tag>.py`` (FMI 3.0: ``<stem>3_<tag>.py``), beside
the wrapper ``<stem>.py``: it imports the wrapper and the glue with their real import names
mapped to this build's tagged ones (``dualarm_fmi_core.bundle``). FMUs built from the same
sources share the tag and may share the modules (they are the same code); FMUs from different
sources never do, and neither collides with an installed ``dualarm`` (the one cosim and the
monolithic run use).
"""

from __future__ import annotations

import argparse
import contextlib
import hashlib
import importlib.util
import io
import shutil
import sys
import tempfile
from pathlib import Path

REPO = Path(__file__).resolve().parent
SOURCES = REPO / "fmu_sources"
MATH, CORE = "dualarm", "dualarm_fmi_core"
GLUE = {2: "dualarm_fmi", 3: "dualarm_fmi3"}
DEFAULT_DEST = REPO / "build" / "fmus"   # fixed, whatever the cwd; a relative --dest is cwd's
DEFAULT_DEST3 = REPO / "build" / "fmus3"
FMI_CHOICES = ("2", "3", "all")
TAG_LENGTH = 10

#: needsExecutionTool is false: pythonfmu's default (true) says that the FMU needs a separate
#: simulation tool, which it does not (it needs a Python runtime, a dependency like a shared
#: library; docs/other_tools.md), and PyFMI refuses every FMU that declares it.
BUILD_OPTIONS = {"canGetAndSetFMUstate": True, "canSerializeFMUstate": True,
                 "needsExecutionTool": False}
#: pythonfmu3's option names; canHandleVariableCommunicationStepSize is given because
#: pythonfmu3 0.3.4 writes it with the value of its last common option otherwise.
BUILD_OPTIONS3 = {"canGetAndSetFMUState": True, "canSerializeFMUState": True,
                  "canHandleVariableCommunicationStepSize": True, "needsExecutionTool": False}
#: The Model Exchange plant's options; needsCompletedIntegratorStep is given for the same
#: pythonfmu3 bug (it would get the value of the last common option).
BUILD_OPTIONS_ME = {"canGetAndSetFMUState": True, "canSerializeFMUState": True,
                    "needsCompletedIntegratorStep": False, "needsExecutionTool": False}

#: SSP file stem -> (case, controller); the system itself is cosim's default_system.
SSP_FILES = {"case1": (1, "fnn-bsmc"), "case2": (2, "fnn-bsmc"),
             "case1-bsmc": (1, "bsmc"), "case2-bsmc": (2, "bsmc")}
SSP_STEP_SIZE = 1e-3   # [s], the master's default step
SSP_STOP_TIME = 8.0    # [s], the master's default stop time


def _interface():
    """dualarm.interface from this source tree (never from an installed copy)."""
    if str(SOURCES) not in sys.path:
        sys.path.insert(0, str(SOURCES))
    from dualarm import interface
    return interface


def _bundled_sources() -> list[Path]:
    files = [p for package in (MATH, CORE) + tuple(GLUE.values())
             for p in sorted((SOURCES / package).rglob("*.py"))]
    files += sorted((SOURCES / MATH).glob("*.pxd"))   # the compiled modules' types
    interface = _interface()
    return files + [SOURCES / fmu.script for fmu in interface.FMUS + (interface.PLANT_ME,)]


def source_tag() -> str:
    """The content tag of this source tree's bundled files (module docstring)."""
    digest = hashlib.sha256()
    for path in _bundled_sources():
        digest.update(path.relative_to(SOURCES).as_posix().encode() + b"\0")
        digest.update(path.read_bytes() + b"\0")
    return digest.hexdigest()[:TAG_LENGTH]


_LOADER = '''"""The script of {model}.fmu (FMI {fmi}.0), generated by build_fmus.py: the model
class of the wrapper {wrapper}.py beside it, imported with this build's package names
(dualarm_fmi_core.bundle).
"""

{imports}from {core}.bundle import load_model

{binding}
'''


def loader_text(tag: str, fmi: int, wrapper: str, class_name: str) -> str:
    """The FMU script that loads ``class_name`` from ``<wrapper>.py`` (module docstring).
    pythonfmu3 finds the model class by a class line that names Fmi3Slave, so an FMI 3.0
    loader derives it; pythonfmu 0.7 finds it among the script's names."""
    call = f"load_model(globals(), {tag!r}, {fmi}, {wrapper!r}, {class_name!r})"
    if fmi == 2:
        imports, binding = "", f"{class_name} = {call}"
    else:
        imports = "from pythonfmu3 import Fmi3Slave\n\n"
        binding = (f"_Model = {call}\n\n\nclass {class_name}(_Model, Fmi3Slave):\n"
                   f'    """{class_name} of {wrapper}.py (the class line pythonfmu3 finds)."""')
    return _LOADER.format(model=class_name, fmi=fmi, wrapper=wrapper, imports=imports,
                          core=f"{CORE}_{tag}", binding=binding)


def _copy_package(name: str, target: Path) -> Path:
    """fmu_sources/<name> as ``target``: its .py files (and the math package's .pxd files,
    which the compiler reads), unchanged."""
    folder = SOURCES / name
    for src in sorted([*folder.rglob("*.py"), *folder.glob("*.pxd")]):
        dst = target / src.relative_to(folder)
        dst.parent.mkdir(parents=True, exist_ok=True)
        shutil.copyfile(src, dst)
    return target


def _stage(staging: Path, tag: str, fmi: int = 2,
           me: bool = False) -> tuple[list[Path], dict[str, tuple[Path, Path]]]:
    """Copy the packages under their tagged names and write each FMU's loader; return
    (package folders, {model identifier: (loader script, wrapper file)}) (module docstring)."""
    packages = [_copy_package(name, staging / f"{name}_{tag}")
                for name in (MATH, CORE, GLUE[fmi])]
    scripts = {}
    fmus = _interface().FMUS + ((_interface().PLANT_ME,) if me and fmi == 3 else ())
    for fmu in fmus:
        wrapper = SOURCES / fmu.script
        # The loader finds its wrapper beside it, in the build as in the FMU's resources/;
        # a folder of their own keeps the other wrappers out of the builder's sys.path.
        folder = staging / fmu.model_identifier
        folder.mkdir()
        shutil.copyfile(wrapper, folder / wrapper.name)
        loader = folder / f"{wrapper.stem}{'' if fmi == 2 else '3'}_{tag}.py"
        loader.write_text(loader_text(tag, fmi, wrapper.stem, fmu.model_identifier),
                          encoding="utf-8")
        scripts[fmu.model_identifier] = (loader, folder / wrapper.name)
    return packages, scripts


def build_fmu(name: str, script: Path, dest: Path, project_files: list[Path],
              fmi: int = 2) -> Path:
    """Build one FMU ``dest/<name>.fmu`` from its (staged) wrapper script; return its path."""
    if fmi == 2:
        from pythonfmu.builder import FmuBuilder
    else:
        from pythonfmu3.builder import FmuBuilder

    # pythonfmu prints nothing useful on success; keep the one-line-per-FMU output clean.
    options = BUILD_OPTIONS if fmi == 2 else \
        BUILD_OPTIONS_ME if name == _interface().PLANT_ME.model_identifier else BUILD_OPTIONS3
    with contextlib.redirect_stdout(io.StringIO()):
        path = FmuBuilder.build_FMU(script, dest=dest, project_files=project_files, **options)
    path = Path(path)
    if path.name != f"{name}.fmu":
        raise RuntimeError(f"{script.name} built {path.name}, expected {name}.fmu")
    return path


def build_all(dest: Path, fmi: int = 2, me: bool = False, pure: bool = False,
              say=None) -> dict[str, Path]:
    """Build every FMU of the interface into ``dest`` as FMI ``fmi`` (2 or 3) co-simulation
    FMUs, and with ``me`` (FMI 3.0 only) the Model Exchange plant DualArmRobotME too; return
    {model identifier: path}. The math is compiled unless ``pure`` or impossible (module
    docstring); ``say`` (e.g. print) gets the line that tells which."""
    if fmi not in (2, 3):
        raise ValueError(f"fmi={fmi!r}: expected 2 or 3")
    dest = Path(dest).resolve()
    dest.mkdir(parents=True, exist_ok=True)
    tag = source_tag()
    built = {}
    export = _fmi3_export_library(say) if fmi == 3 else None
    with tempfile.TemporaryDirectory(prefix="dualarm_fmus_") as staging:
        packages, scripts = _stage(Path(staging), tag, fmi, me)
        line = _compile_math(Path(staging) / f"{MATH}_{tag}", pure)
        if say is not None:
            say(line)
        # The builder imports each staged script by its stem (it puts the script's folder on
        # sys.path); the script imports the tagged packages from the same folder.
        # pythonfmu3's builder imports from its own temporary copy, deleted after each FMU:
        # the tagged modules are dropped after every FMU so that the next imports afresh.
        sys.path.insert(0, staging)
        try:
            for name, (script, wrapper) in scripts.items():
                built[name] = build_fmu(name, script, dest, packages + [wrapper], fmi)
                if export is not None:
                    export(built[name])
                _forget(tag)
        finally:
            sys.path.remove(staging)
            _forget(tag)                    # the staging folder is gone
    return built


def _compile_math(package: Path, pure: bool) -> str:
    """Compile the staged math package unless ``pure`` or impossible; the line saying which."""
    if pure:
        return "math: pure Python (--pure)"
    if not (REPO / "compile_math.py").is_file():
        return "math: pure Python (compile_math.py is missing beside build_fmus.py)"
    compile_math = _compile_math_module()
    reason = compile_math.unavailable()
    if reason is None:
        try:
            files, cached = compile_math.compile_package(package)
        except RuntimeError as exc:
            reason = str(exc)
        else:
            return (f"math: compiled, {len(files)} modules for {compile_math.EXT_SUFFIX[1:-3]}"
                    f" ({'from the cache' if cached else 'Cython ' + compile_math.CYTHON_VERSION})"
                    f", with the pure-Python fallback")
    return f"math: pure Python ({reason})"


def _fmi3_export_library(say=None):
    """``put(fmu)``, which puts pythonfmu3's binary rebuilt to pass the start time into an
    FMI 3.0 FMU (pythonfmu3_export.py); None where it cannot be built (``say`` gets why)."""
    path = REPO / "pythonfmu3_export.py"
    if not path.is_file():
        if say is not None:
            say("FMI 3.0 binary: pythonfmu3's, start time 0 only (pythonfmu3_export.py is "
                "missing)")
        return None
    spec = importlib.util.spec_from_file_location("pythonfmu3_export", path)
    export = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(export)
    lib = export.prepare(say)
    return None if lib is None else (lambda fmu: export.put_into(fmu, lib))


def _compile_math_module():
    """compile_math.py of this checkout (also when this file is loaded by path, as by tests)."""
    module = sys.modules.get("compile_math")
    if module is None or Path(module.__file__).resolve() != REPO / "compile_math.py":
        spec = importlib.util.spec_from_file_location("compile_math", REPO / "compile_math.py")
        module = importlib.util.module_from_spec(spec)
        sys.modules["compile_math"] = module
        spec.loader.exec_module(module)
    return module


def _forget(tag: str) -> None:
    """Drop the modules of build ``tag`` and its import finder (dualarm_fmi_core.bundle)."""
    for module in [m for m in sys.modules if f"_{tag}" in m]:
        del sys.modules[module]
    sys.meta_path[:] = [f for f in sys.meta_path if f"_{tag}" not in type(f).__module__]


def build_ssp(fmu_dir: Path, ssp_dest: Path | None = None) -> dict[str, Path]:
    """Write the SSP archives of SSP_FILES from the FMUs in ``fmu_dir``; return {stem: path}.

    ``ssp_dest`` defaults to ``<fmu_dir>/../ssp``. Each archive is written from the one system
    definition (cosim.robot.system.default_system) by cosim.engine.ssp.write_ssp.
    """
    if str(REPO) not in sys.path:
        sys.path.insert(0, str(REPO))
    from cosim.robot.system import default_system
    from cosim.engine.ssp import write_ssp

    fmu_dir = Path(fmu_dir).resolve()
    ssp_dest = fmu_dir.parent / "ssp" if ssp_dest is None else Path(ssp_dest)
    return {stem: write_ssp(default_system(case, controller, fmu_dir),
                            ssp_dest / f"{stem}.ssp", SSP_STEP_SIZE, SSP_STOP_TIME,
                            declare_starts=True)
            for stem, (case, controller) in SSP_FILES.items()}


def variable_table(paths: dict[str, Path], fmi3_paths: dict[str, Path] | None = None) -> str:
    """Markdown: per FMU, its inputs, outputs and parameters with start values and units,
    read from the built model descriptions (the descriptions carry the units); with
    ``fmi3_paths`` a second part for the FMI 3.0 FMUs, whose vectors are arrays."""
    lines = ["# The FMUs: variables", "",
             "Generated by `python build_fmus.py --fmi all --doc docs/fmus.md` from the model "
             "descriptions. FMI 2.0: vectors are 1-based structured names; units are in "
             "brackets. The FMI 3.0 FMUs follow.", ""]
    lines += _variable_sections(paths, "")
    if fmi3_paths:
        lines += ["# FMI 3.0", "",
                  "The same FMUs built with `--fmi 3` (build/fmus3). A vector is one array "
                  "variable (`q`, dimension 4) whose start lists its elements; the master shows "
                  "its elements as `q[1]` … `q[4]`. docs/fmi3.md explains the mapping.", ""]
        lines += _variable_sections(fmi3_paths, " (FMI 3.0)")
    return "\n".join(lines)


def _variable_sections(paths: dict[str, Path], suffix: str) -> list:
    from fmpy import read_model_description

    lines = []
    for name, path in paths.items():
        md = read_model_description(str(path))
        lines += [f"## {name}.fmu{suffix}", "", md.description or "", ""]
        for causality in ("input", "output", "parameter"):
            variables = [v for v in md.modelVariables if v.causality == causality]
            if not variables:
                continue
            lines += [f"**{causality}s**", "", "| name | type | start | description |",
                      "|---|---|---|---|"]
            lines += [f"| `{v.name}` | {_type_text(v)} | "
                      f"{'(calculated)' if v.start is None else v.start} | {v.description} |"
                      for v in variables]
            lines.append("")
    return lines


def _type_text(var) -> str:
    """The variable's type, with an FMI 3.0 array's dimensions: ``Float64[4]``."""
    dims = [str(d.start) for d in getattr(var, "dimensions", None) or []]
    return f"{var.type}[{', '.join(dims)}]" if dims else var.type


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--fmi", choices=FMI_CHOICES, default="2",
                        help="FMI version of the FMUs: 2 (default), 3, or all (both)")
    parser.add_argument("--dest", type=Path, default=None,
                        help="folder for the FMUs (default: build/fmus, FMI 3.0 build/fmus3, "
                             "in the repository; with --fmi all, DEST and DEST3)")
    parser.add_argument("--ssp-dest", type=Path, default=None,
                        help="folder for the SSP files (default: ssp next to the FMU folder)")
    parser.add_argument("--no-ssp", action="store_true", help="build the FMUs only")
    parser.add_argument("--no-me", action="store_true",
                        help="FMI 3.0: leave out the Model Exchange plant DualArmRobotME.fmu")
    parser.add_argument("--pure", action="store_true",
                        help="bundle the math as Python only (default: also compiled, when "
                             "Cython and a C compiler are present)")
    parser.add_argument("--doc", type=Path, default=None,
                        help="also write the Markdown table of the FMUs' variables here")
    args = parser.parse_args(argv)
    versions = (2, 3) if args.fmi == "all" else (int(args.fmi),)
    tables: dict = {}
    for fmi in versions:
        dest = fmu_dest(args.dest, fmi, both=len(versions) > 1)
        built = build_all(dest, fmi, me=fmi == 3 and not args.no_me, pure=args.pure,
                          say=print)
        for name, path in built.items():
            print(f"built {name}{' (FMI 3.0)' if fmi == 3 else ''}: {path}")
        if fmi == 2 and not args.no_ssp:
            for name, path in build_ssp(dest, args.ssp_dest).items():
                print(f"wrote {name}: {path}")
        tables[fmi] = built
    if args.doc is not None:
        if 2 not in tables:
            parser.error("--doc needs the FMI 2.0 FMUs: --fmi 2 or --fmi all")
        args.doc.write_text(variable_table(tables[2], tables.get(3)) + "\n", encoding="utf-8")
        print(f"wrote {args.doc}")
    return 0


def fmu_dest(dest: Path | None, fmi: int, both: bool = False) -> Path:
    """The FMU folder of version ``fmi``: the default, ``dest``, or, for FMI 3.0 when both
    versions are built into a given ``dest``, ``<dest>3`` beside it."""
    if dest is None:
        return DEFAULT_DEST if fmi == 2 else DEFAULT_DEST3
    dest = Path(dest)
    return dest.with_name(dest.name + "3") if fmi == 3 and both else dest



if __name__ == "__main__":
    sys.exit(main())
