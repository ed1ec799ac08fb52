"""The architecture's rules (docs/design.md, "Architecture"), checked on the source files.

- The generic co-simulation layer of cosim/ imports nothing of the robot: no module of the
  dual-arm layer, and of the math package only ``dualarm.timing`` and ``dualarm.errors`` (the
  time-grid rules the FMUs and the masters share).
- No module of fmu_sources/ or cosim/ is longer than 400 lines.
- No ``assert`` statement guards behaviour in shipped code (``python -O`` removes them).
- The errors carry their phase, and the command line's exit status follows the type and phase.
"""

from __future__ import annotations

import ast
from pathlib import Path

import pytest

from cosim.errors import (ConfigurationError, CosimError, Interrupted, MissingFmuError,
                          OutputError, exit_status)

REPO = Path(__file__).resolve().parents[1]
GENERIC = ("errors", "options", "system", "fmu_instance", "fmu_instance3", "interrupts",
           "supervisor", "master",
           "libcosim_engine", "ssp", "results", "outputs", "host_env")
ROBOT = ("dualarm_system", "api", "plots", "report", "report_html", "cli", "testing",
         "sweep_report", "sweep", "sweep_spec", "sweep_exec", "sweep_dask", "sweep_cli")
ALLOWED_MATH = ("dualarm.timing", "dualarm.errors")
SHIPPED = sorted((REPO / "fmu_sources").rglob("*.py")) + sorted((REPO / "cosim").glob("*.py"))


def _imports(path: Path) -> list:
    """Every imported module name of ``path`` (relative imports as ``.name``)."""
    names = []
    for node in ast.walk(ast.parse(path.read_text(encoding="utf-8"))):
        if isinstance(node, ast.Import):
            names += [a.name for a in node.names]
        elif isinstance(node, ast.ImportFrom):
            names.append("." * node.level + (node.module or ""))
    return names


@pytest.mark.parametrize("module", [m for m in GENERIC if (REPO / "cosim" / f"{m}.py").exists()])
def test_generic_layer_imports_no_robot(module):
    for name in _imports(REPO / "cosim" / f"{module}.py"):
        assert name.lstrip(".").split(".")[0] not in ROBOT or not name.startswith("."), \
            f"cosim/{module}.py imports the robot layer ({name})"
        if name.split(".")[0] == "dualarm":
            assert name in ALLOWED_MATH, f"cosim/{module}.py imports {name}"


def test_every_cosim_module_is_in_one_layer():
    modules = {p.stem for p in (REPO / "cosim").glob("*.py")} - {"__init__", "__main__"}
    assert modules <= set(GENERIC) | set(ROBOT), modules - set(GENERIC) - set(ROBOT)


@pytest.mark.parametrize("path", SHIPPED, ids=lambda p: str(p.relative_to(REPO)))
def test_module_size(path):
    n = len(path.read_text(encoding="utf-8").splitlines())
    assert n <= 400, f"{path.relative_to(REPO)} has {n} lines"


@pytest.mark.parametrize("path", SHIPPED, ids=lambda p: str(p.relative_to(REPO)))
def test_no_assert_in_shipped_code(path):
    tree = ast.parse(path.read_text(encoding="utf-8"))
    lines = [n.lineno for n in ast.walk(tree) if isinstance(n, ast.Assert)]
    assert not lines, f"{path.relative_to(REPO)}: assert at lines {lines} (gone under -O)"


@pytest.mark.parametrize("error, status", [
    (ConfigurationError("x"), 2), (MissingFmuError("x"), 2),
    (CosimError("plant", "setReal(m[1])", 0.0, "bad", phase="parameter"), 2),
    (CosimError("plant", "instantiate", 0.0, "bad", phase="initialization"), 2),
    (CosimError("plant", "doStep", 0.5, "bad", phase="step"), 1),
    (CosimError("plant", "doStep", 0.5, "bad"), 1),
    (OutputError("disk full"), 1), (Interrupted(2, 0.5), 130), (Interrupted(15, None), 143)])
def test_exit_status_by_type_and_phase(error, status):
    assert exit_status(error) == status


def test_unknown_phase_is_refused():
    with pytest.raises(ValueError, match="phase"):
        CosimError("plant", "doStep", 0.0, "x", phase="later")
