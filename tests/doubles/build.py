"""Build the cosim test-double FMUs (pythonfmu) into a folder; no pytest fixtures here.

``build_doubles(dest)`` returns {stem: path}. ``toy_system_dir(dest)`` also copies the toy plant,
reference and disturbance under the real FMU file names, with the PD double as both
controllers, so that ``cosim.system.default_system`` can be exercised before the real FMUs exist.
"""

from __future__ import annotations

import shutil
from pathlib import Path

from pythonfmu import FmuBuilder

HERE = Path(__file__).resolve().parent
DOUBLES = ("clock", "integrator", "failer", "pd", "toyplant", "toyref", "toydist")


def build_doubles(dest: Path) -> dict:
    dest = Path(dest)
    dest.mkdir(parents=True, exist_ok=True)
    out = {}
    for name in DOUBLES:
        out[name] = Path(FmuBuilder.build_FMU(HERE / f"cosim_dbl_{name}.py", dest=dest))
    return out


def toy_system_dir(doubles: dict, dest: Path) -> Path:
    """A folder laid out like build/fmus, filled with the toy doubles."""
    dest = Path(dest)
    dest.mkdir(parents=True, exist_ok=True)
    for src, name in (("toyplant", "DualArmRobot"), ("toyref", "TrajectoryGenerator"),
                      ("toydist", "DisturbanceSource"), ("pd", "BsmcController"),
                      ("pd", "FnnBsmcController")):
        shutil.copy(doubles[src], dest / f"{name}.fmu")
    return dest


if __name__ == "__main__":
    import sys
    print(build_doubles(Path(sys.argv[1] if len(sys.argv) > 1 else "build/doubles")))
