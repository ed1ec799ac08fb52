"""Build the dual-arm robot's FMI 2.0 co-simulation FMUs with pythonfmu.

    python build_fmus.py [--dest DIR] [--ssp-dest DIR] [--no-ssp] [--doc FILE.md]

FMUs go to ``--dest`` (default <repo>/build/fmus); the SSP 1.0 system files
``case1.ssp``, ``case2.ssp`` (FNN-BSMC) and ``case1-bsmc.ssp``, ``case2-bsmc.ssp`` (the FMUs
inside, parameters bound inline, the 1 ms step in the OSP annotation; cosim/ssp.py) go to
``--ssp-dest`` (default: ``ssp`` next to the FMU folder, i.e. <dest>/../ssp).

Each FMU bundles its wrapper script (``fmu_sources/*_fmu.py``), the math package ``dualarm`` and
the FMI glue ``dualarm_fmi`` in ``resources/``; the host needs only Python and numpy. The FMUs can
get, set and serialise their state. A wrapper whose math module does not exist yet is skipped
with a message, so the build works while the package is being written.
"""

from __future__ import annotations

import argparse
import contextlib
import io
import shutil
import sys
import tempfile
from pathlib import Path

REPO = Path(__file__).resolve().parent
SOURCES = REPO / "fmu_sources"
PACKAGES = ("dualarm", "dualarm_fmi")
DEFAULT_DEST = REPO / "build" / "fmus"   # fixed, whatever the cwd; a relative --dest is cwd's

#: model identifier (= FMU file name) -> (wrapper script, math modules it needs)
FMUS: dict[str, tuple[str, tuple[str, ...]]] = {
    "DualArmRobot": ("dual_arm_robot_fmu.py", ("plant",)),
    "TrajectoryGenerator": ("trajectory_generator_fmu.py", ("trajectory",)),
    "BsmcController": ("bsmc_controller_fmu.py", ("bsmc",)),
    "FnnBsmcController": ("fnn_bsmc_controller_fmu.py", ("fnn_bsmc",)),
    "DisturbanceSource": ("disturbance_source_fmu.py", ("disturbance",)),
}

BUILD_OPTIONS = {"canGetAndSetFMUstate": True, "canSerializeFMUstate": True}

#: SSP file stem -> (case, controller); the system itself is cosim.system.default_system.
SSP_FILES = {"case1": (1, "fnn-bsmc"), "case2": (2, "fnn-bsmc"),
             "case1-bsmc": (1, "bsmc"), "case2-bsmc": (2, "bsmc")}
SSP_STEP_SIZE = 1e-3   # [s], the master's default step
SSP_STOP_TIME = 8.0    # [s], the master's default stop time


def available() -> dict[str, Path]:
    """{model identifier: script} of the FMUs whose wrapper and math modules exist."""
    found = {}
    for name, (script, modules) in FMUS.items():
        path = SOURCES / script
        if path.exists() and all((SOURCES / "dualarm" / f"{m}.py").exists() for m in modules):
            found[name] = path
    return found


def _stage_packages(staging: Path) -> list[Path]:
    """Copy the bundled packages without caches, so the FMU holds sources only."""
    staged = []
    for package in PACKAGES:
        target = staging / package
        shutil.copytree(SOURCES / package, target,
                        ignore=shutil.ignore_patterns("__pycache__", "*.pyc"))
        staged.append(target)
    return staged


def build_fmu(name: str, dest: Path, project_files: list[Path]) -> Path:
    """Build one FMU ``dest/<name>.fmu`` from its wrapper script; return its path."""
    from pythonfmu.builder import FmuBuilder

    script = SOURCES / FMUS[name][0]
    # pythonfmu prints nothing useful on success; keep the one-line-per-FMU output clean.
    with contextlib.redirect_stdout(io.StringIO()):
        path = FmuBuilder.build_FMU(script, dest=dest, project_files=project_files,
                                    **BUILD_OPTIONS)
    path = Path(path)
    if path.name != f"{name}.fmu":
        raise RuntimeError(f"{script.name} built {path.name}, expected {name}.fmu")
    return path


def build_all(dest: Path) -> dict[str, Path]:
    """Build every available FMU into ``dest``; return {model identifier: path}."""
    dest = Path(dest).resolve()
    dest.mkdir(parents=True, exist_ok=True)
    # The builder imports the wrapper by its stem from fmu_sources; the wrappers import
    # dualarm and dualarm_fmi from the same folder (never from an installed copy).
    if str(SOURCES) not in sys.path:
        sys.path.insert(0, str(SOURCES))
    built = {}
    with tempfile.TemporaryDirectory(prefix="dualarm_fmus_") as staging:
        project_files = _stage_packages(Path(staging))
        for name in available():
            built[name] = build_fmu(name, dest, project_files)
    return built


def build_ssp(fmu_dir: Path, ssp_dest: Path | None = None) -> dict[str, Path]:
    """Write the SSP archives of SSP_FILES from the FMUs in ``fmu_dir``; return {stem: path}.

    ``ssp_dest`` defaults to ``<fmu_dir>/../ssp``. Each archive is written from the one system
    definition (cosim.system.default_system) by cosim.ssp.write_ssp.
    """
    if str(REPO) not in sys.path:
        sys.path.insert(0, str(REPO))
    from cosim.ssp import write_ssp
    from cosim.system import default_system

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
    missing = sorted(set(FMUS) - set(available()))
    built = build_all(args.dest)
    for name, path in built.items():
        print(f"built {name}: {path}")
    if not args.no_ssp and not missing:
        for name, path in build_ssp(args.dest, args.ssp_dest).items():
            print(f"wrote {name}: {path}")
    if args.doc is not None:
        args.doc.write_text(variable_table(built) + "\n", encoding="utf-8")
        print(f"wrote {args.doc}")
    for name in missing:
        print(f"skipped {name}: {FMUS[name][0]} or its math module does not exist yet",
              file=sys.stderr)
    return 0 if built else 1


if __name__ == "__main__":
    sys.exit(main())
