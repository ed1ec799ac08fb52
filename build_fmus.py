"""Build the dual-arm robot's FMI 2.0 co-simulation FMUs with pythonfmu.

    python build_fmus.py [--dest DIR]        (default build/fmus, relative to the cwd)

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

#: model identifier (= FMU file name) -> (wrapper script, math modules it needs)
FMUS: dict[str, tuple[str, tuple[str, ...]]] = {
    "DualArmRobot": ("dual_arm_robot_fmu.py", ("plant",)),
    "TrajectoryGenerator": ("trajectory_generator_fmu.py", ("trajectory",)),
    "BsmcController": ("bsmc_controller_fmu.py", ("bsmc",)),
    "FnnBsmcController": ("fnn_bsmc_controller_fmu.py", ("fnn_bsmc",)),
    "DisturbanceSource": ("disturbance_source_fmu.py", ("disturbance",)),
}

BUILD_OPTIONS = {"canGetAndSetFMUstate": True, "canSerializeFMUstate": True}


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


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--dest", type=Path, default=Path("build/fmus"),
                        help="folder for the FMUs (default: build/fmus)")
    args = parser.parse_args(argv)
    missing = sorted(set(FMUS) - set(available()))
    built = build_all(args.dest)
    for name, path in built.items():
        print(f"built {name}: {path}")
    for name in missing:
        print(f"skipped {name}: {FMUS[name][0]} or its math module does not exist yet",
              file=sys.stderr)
    return 0 if built else 1


if __name__ == "__main__":
    sys.exit(main())
