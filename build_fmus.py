"""Build the dual-arm robot's FMI 2.0 co-simulation FMUs with pythonfmu.

    python build_fmus.py [--dest DIR] [--ssp-dest DIR] [--no-ssp] [--doc FILE.md]

FMUs go to ``--dest`` (default <repo>/build/fmus): the five of ``dualarm.interface.FMUS``, each
from its wrapper script in ``fmu_sources/``. The SSP 1.0 system files ``case1.ssp``,
``case2.ssp`` (FNN-BSMC) and ``case1-bsmc.ssp``, ``case2-bsmc.ssp`` (the FMUs inside,
parameters bound inline, the 1 ms step in the OSP annotation; cosim/ssp.py) go to
``--ssp-dest`` (default: ``ssp`` next to the FMU folder, i.e. <dest>/../ssp).

Each FMU bundles its wrapper script, the math package ``dualarm`` and the FMI glue
``dualarm_fmi`` in ``resources/``; the host needs only Python and numpy. The FMUs can get, set
and serialise their state.

**Each build owns its module names.** A pythonfmu FMU runs in the host's interpreter, where
all FMUs share one ``sys.modules``: two FMUs that bundle a package of one name get whichever
was imported first. So the bundled copies are named for their content: ``dualarm_<tag>``,
``dualarm_fmi_<tag>`` and ``<script stem>_<tag>``, where ``<tag>`` is the first 10 hex digits
of the SHA-256 of every bundled source file (``source_tag``); the import statements of the
bundled files are rewritten to those names. FMUs built from the same sources share the tag and
may share the modules (they are the same code); FMUs from different sources never do, and
neither collides with an installed ``dualarm`` (the one cosim and the monolithic run use).
"""

from __future__ import annotations

import argparse
import contextlib
import hashlib
import io
import re
import sys
import tempfile
from pathlib import Path

REPO = Path(__file__).resolve().parent
SOURCES = REPO / "fmu_sources"
PACKAGES = ("dualarm", "dualarm_fmi")
DEFAULT_DEST = REPO / "build" / "fmus"   # fixed, whatever the cwd; a relative --dest is cwd's
TAG_LENGTH = 10

BUILD_OPTIONS = {"canGetAndSetFMUstate": True, "canSerializeFMUstate": True}

#: SSP file stem -> (case, controller); the system itself is cosim's default_system.
SSP_FILES = {"case1": (1, "fnn-bsmc"), "case2": (2, "fnn-bsmc"),
             "case1-bsmc": (1, "bsmc"), "case2-bsmc": (2, "bsmc")}
SSP_STEP_SIZE = 1e-3   # [s], the master's default step
SSP_STOP_TIME = 8.0    # [s], the master's default stop time

#: ``from dualarm... import`` / ``import dualarm_fmi...`` at the start of a line.
_IMPORT = re.compile(r"^(\s*(?:from|import)\s+)(dualarm_fmi|dualarm)\b", re.MULTILINE)


def _interface():
    """dualarm.interface from this source tree (never from an installed copy)."""
    if str(SOURCES) not in sys.path:
        sys.path.insert(0, str(SOURCES))
    from dualarm import interface
    return interface


def _bundled_sources() -> list[Path]:
    files = [p for package in PACKAGES for p in sorted((SOURCES / package).rglob("*.py"))]
    return files + [SOURCES / fmu.script for fmu in _interface().FMUS]


def source_tag() -> str:
    """The content tag of this source tree's bundled files (module docstring)."""
    digest = hashlib.sha256()
    for path in _bundled_sources():
        digest.update(path.relative_to(SOURCES).as_posix().encode() + b"\0")
        digest.update(path.read_bytes() + b"\0")
    return digest.hexdigest()[:TAG_LENGTH]


def _renamed(text: str, tag: str) -> str:
    return _IMPORT.sub(lambda m: f"{m.group(1)}{m.group(2)}_{tag}", text)


def _stage(staging: Path, tag: str) -> tuple[list[Path], dict[str, Path]]:
    """Copy the packages and scripts under their tagged names, imports rewritten; return
    (package folders, {model identifier: staged script})."""
    packages = []
    for package in PACKAGES:
        target = staging / f"{package}_{tag}"
        for src in sorted((SOURCES / package).rglob("*.py")):
            dst = target / src.relative_to(SOURCES / package)
            dst.parent.mkdir(parents=True, exist_ok=True)
            dst.write_text(_renamed(src.read_text(encoding="utf-8"), tag), encoding="utf-8")
        packages.append(target)
    scripts = {}
    for fmu in _interface().FMUS:
        src = SOURCES / fmu.script
        dst = staging / f"{src.stem}_{tag}.py"
        dst.write_text(_renamed(src.read_text(encoding="utf-8"), tag), encoding="utf-8")
        scripts[fmu.model_identifier] = dst
    return packages, scripts


def build_fmu(name: str, script: Path, dest: Path, project_files: list[Path]) -> Path:
    """Build one FMU ``dest/<name>.fmu`` from its (staged) wrapper script; return its path."""
    from pythonfmu.builder import FmuBuilder

    # pythonfmu prints nothing useful on success; keep the one-line-per-FMU output clean.
    with contextlib.redirect_stdout(io.StringIO()):
        path = FmuBuilder.build_FMU(script, dest=dest, project_files=project_files,
                                    **BUILD_OPTIONS)
    path = Path(path)
    if path.name != f"{name}.fmu":
        raise RuntimeError(f"{script.name} built {path.name}, expected {name}.fmu")
    return path


def build_all(dest: Path) -> dict[str, Path]:
    """Build every FMU of the interface into ``dest``; return {model identifier: path}."""
    dest = Path(dest).resolve()
    dest.mkdir(parents=True, exist_ok=True)
    tag = source_tag()
    built = {}
    with tempfile.TemporaryDirectory(prefix="dualarm_fmus_") as staging:
        project_files, scripts = _stage(Path(staging), tag)
        # The builder imports each staged script by its stem (it puts the script's folder on
        # sys.path); the script imports the tagged packages from the same folder.
        sys.path.insert(0, staging)
        try:
            for name, script in scripts.items():
                built[name] = build_fmu(name, script, dest, project_files)
        finally:
            sys.path.remove(staging)
            for module in [m for m in sys.modules if m.endswith(f"_{tag}")
                           or f"_{tag}." in m]:
                del sys.modules[module]     # the staging folder is gone
    return built


def build_ssp(fmu_dir: Path, ssp_dest: Path | None = None) -> dict[str, Path]:
    """Write the SSP archives of SSP_FILES from the FMUs in ``fmu_dir``; return {stem: path}.

    ``ssp_dest`` defaults to ``<fmu_dir>/../ssp``. Each archive is written from the one system
    definition (cosim.dualarm_system.default_system) by cosim.ssp.write_ssp.
    """
    if str(REPO) not in sys.path:
        sys.path.insert(0, str(REPO))
    from cosim.dualarm_system import default_system
    from cosim.ssp import write_ssp

    fmu_dir = Path(fmu_dir).resolve()
    ssp_dest = fmu_dir.parent / "ssp" if ssp_dest is None else Path(ssp_dest)
    return {stem: write_ssp(default_system(case, controller, fmu_dir),
                            ssp_dest / f"{stem}.ssp", SSP_STEP_SIZE, SSP_STOP_TIME)
            for stem, (case, controller) in SSP_FILES.items()}


def variable_table(paths: dict[str, Path]) -> str:
    """Markdown: per FMU, its inputs, outputs and parameters with start values and units,
    read from the built model descriptions (the descriptions carry the units)."""
    from fmpy import read_model_description

    lines = ["# The FMUs: variables", "",
             "Generated by `python build_fmus.py --doc docs/fmus.md` from the model "
             "descriptions. Vectors are 1-based structured names; units are in brackets.", ""]
    for name, path in paths.items():
        md = read_model_description(str(path))
        lines += [f"## {name}.fmu", "", md.description or "", ""]
        for causality in ("input", "output", "parameter"):
            variables = [v for v in md.modelVariables if v.causality == causality]
            if not variables:
                continue
            lines += [f"**{causality}s**", "", "| name | type | start | description |",
                      "|---|---|---|---|"]
            lines += [f"| `{v.name}` | {v.type} | {v.start} | {v.description} |"
                      for v in variables]
            lines.append("")
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--dest", type=Path, default=DEFAULT_DEST,
                        help="folder for the FMUs (default: build/fmus in the repository)")
    parser.add_argument("--ssp-dest", type=Path, default=None,
                        help="folder for the SSP files (default: ssp next to the FMU folder)")
    parser.add_argument("--no-ssp", action="store_true", help="build the FMUs only")
    parser.add_argument("--doc", type=Path, default=None,
                        help="also write the Markdown table of the FMUs' variables here")
    args = parser.parse_args(argv)
    built = build_all(args.dest)
    for name, path in built.items():
        print(f"built {name}: {path}")
    if not args.no_ssp:
        for name, path in build_ssp(args.dest, args.ssp_dest).items():
            print(f"wrote {name}: {path}")
    if args.doc is not None:
        args.doc.write_text(variable_table(built) + "\n", encoding="utf-8")
        print(f"wrote {args.doc}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
