"""The architecture's rules (docs/design.md, "Architecture"), checked on the source files.

Layers, from the bottom: the math package ``dualarm`` (fmu_sources/dualarm), the FMI glue
(fmu_sources/dualarm_fmi*), the wrappers (fmu_sources/*_fmu.py); in cosim/ the generic engine
(``cosim.engine``), the robot (``cosim.robot``), the sweeps (``cosim.sweeps``), the command line
(``cosim.cli``). The rules:

1. A cosim module imports cosim modules of its own layer or of the layers below it, never of
   one above, and never the package face ``cosim`` itself (only the faces ``cosim/__init__``,
   ``cosim/__main__``, ``cosim/testing`` and ``cosim/errors``, the public names of docs/
   interface.md, may import from any layer).
2. No import circle anywhere in the checkout's code (cosim, fmu_sources, the build scripts, the
   benchmarks), counting the imports inside functions too.
3. The engine imports of the math package only ``dualarm.timing`` and ``dualarm.errors`` (the
   time-grid rules the FMUs and the masters share), and writes no FMU, instance or variable name
   of the interface as a literal: it must run any system.
4. Above the engine, the robot's names (FMU files, instances, variables) are read from
   ``dualarm.interface``, so that cosim/robot/system.py is their one home; no other cosim module
   writes one as a literal.
5. The math package imports no FMI code and nothing of cosim; the glue imports of the math
   package only its interface, parameter sets, time rules and errors (no physics); nothing in
   fmu_sources imports cosim.
6. No ``assert`` statement guards behaviour in shipped code (``python -O`` removes them).
7. The errors carry their phase, and the command line's exit status follows the type and phase.

A module's length is a guideline, not a rule (docs/design.md): a module holds one concern.
"""

from __future__ import annotations

import ast
from pathlib import Path

import pytest

from cosim.engine.errors import (ConfigurationError, CosimError, Interrupted, MissingFmuError,
                                 OutputError, exit_status)
from dualarm import interface

REPO = Path(__file__).resolve().parents[1]
SOURCES = REPO / "fmu_sources"
LAYERS = ("engine", "robot", "sweeps", "cli")
FACES = ("cosim", "cosim.__main__", "cosim.testing", "cosim.errors")
ENGINE_MATH = ("dualarm.timing", "dualarm.errors")
GLUE_MATH = ("dualarm.interface", "dualarm.params", "dualarm.timing", "dualarm.errors")
FMI_CODE = ("fmpy", "pythonfmu", "pythonfmu3", "cosim")


def _module_name(path: Path) -> str:
    """The dotted name ``path`` is imported under (fmu_sources/ is a root of its own)."""
    rel = path.relative_to(SOURCES if SOURCES in path.parents else REPO).with_suffix("")
    parts = list(rel.parts)
    if parts[-1] == "__init__":
        parts.pop()
    return ".".join(parts)


def _code_files() -> list:
    found = sorted((REPO / "cosim").rglob("*.py")) + sorted(SOURCES.rglob("*.py"))
    found += sorted((REPO / "benchmarks").glob("*.py"))
    found += [REPO / n for n in ("build_fmus.py", "compile_math.py", "pythonfmu3_export.py", "setup.py")
              if (REPO / n).exists()]
    return found


FILES = _code_files()
MODULES = {_module_name(p): p for p in FILES}
COSIM = sorted(n for n in MODULES if n.split(".")[0] == "cosim")


def _imports(name: str) -> list:
    """Every module ``name`` imports (absolute dotted names; imports in functions included).
    ``from X import y`` counts as X and, where X.y is a module of the checkout, X.y too."""
    path = MODULES[name]
    package = name if path.name == "__init__.py" else name.rpartition(".")[0]
    found = []
    for node in ast.walk(ast.parse(path.read_text(encoding="utf-8"))):
        if isinstance(node, ast.Import):
            found += [a.name for a in node.names]
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                base = package.split(".")
                base = base[:len(base) - (node.level - 1)]
                target = ".".join(base + ([node.module] if node.module else []))
            else:
                target = node.module
            found.append(target)
            found += [f"{target}.{a.name}" for a in node.names
                      if f"{target}.{a.name}" in MODULES]
    return found


def _local(target: str) -> str | None:
    """The checkout's module that ``target`` names (itself or its nearest package)."""
    while target:
        if target in MODULES:
            return target
        target = target.rpartition(".")[0]
    return None


def _layer(name: str) -> int | None:
    parts = name.split(".")
    if name in FACES or len(parts) < 2 or parts[1] not in LAYERS:
        return None
    return LAYERS.index(parts[1])


@pytest.mark.parametrize("name", [n for n in COSIM if n not in FACES])
def test_cosim_imports_only_its_layer_and_below(name):
    assert _layer(name) is not None, f"{name} is in no layer of {LAYERS}"
    for target in _imports(name):
        local = _local(target)
        if local is None or local.split(".")[0] != "cosim":
            continue
        assert local != "cosim", f"{name} imports the package face cosim ({target})"
        if local in FACES:
            pytest.fail(f"{name} imports the face {local}")
        assert _layer(local) <= _layer(name), \
            f"{name} ({LAYERS[_layer(name)]}) imports {local} ({LAYERS[_layer(local)]}, above)"


def _graph() -> dict:
    graph = {}
    for name in MODULES:
        graph[name] = {loc for t in _imports(name) if (loc := _local(t)) and loc != name}
    return graph


def _circles(graph: dict) -> list:
    """The strongly connected components of more than one module (Tarjan)."""
    index, low, stack, on, out, counter = {}, {}, [], set(), [], [0]

    def visit(v):
        index[v] = low[v] = counter[0]
        counter[0] += 1
        stack.append(v)
        on.add(v)
        for w in graph[v]:
            if w not in index:
                visit(w)
                low[v] = min(low[v], low[w])
            elif w in on:
                low[v] = min(low[v], index[w])
        if low[v] == index[v]:
            group = []
            while True:
                w = stack.pop()
                on.discard(w)
                group.append(w)
                if w == v:
                    break
            if len(group) > 1:
                out.append(sorted(group))

    for v in sorted(graph):
        if v not in index:
            visit(v)
    return out


def _package_edges_removed(graph: dict) -> dict:
    """A package's ``__init__`` re-exporting its own modules is not a circle: drop the edges
    from a module to the packages that contain it."""
    return {v: {w for w in ws if not v.startswith(w + ".")} for v, ws in graph.items()}


def test_no_import_circle_in_the_checkout():
    circles = _circles(_package_edges_removed(_graph()))
    assert not circles, f"import circles: {circles}"


def test_the_circle_finder_finds_one():
    # The rule above must be able to fail: a made-up graph with a circle of three.
    assert _circles({"a": {"b"}, "b": {"c"}, "c": {"a"}, "d": {"a"}}) == [["a", "b", "c"]]


@pytest.mark.parametrize("name", [n for n in COSIM if _layer(n) == 0])
def test_engine_imports_no_robot_math(name):
    for target in _imports(name):
        if target.split(".")[0] == "dualarm":
            assert target in ENGINE_MATH, f"{name} imports {target}"


def _literals(path: Path) -> list:
    """(line, text) of each string constant that is not a docstring."""
    tree = ast.parse(path.read_text(encoding="utf-8"))
    docs = set()
    for node in ast.walk(tree):
        if isinstance(node, (ast.Module, ast.ClassDef, ast.FunctionDef, ast.AsyncFunctionDef)):
            body = node.body
            if body and isinstance(body[0], ast.Expr) and isinstance(body[0].value, ast.Constant):
                docs.add(id(body[0].value))
    return [(n.lineno, n.value) for n in ast.walk(tree)
            if isinstance(n, ast.Constant) and isinstance(n.value, str) and id(n) not in docs]




def _literals_of(text: str) -> list:
    tree = ast.parse(text)
    return [(n.lineno, n.value) for n in ast.walk(tree)
            if isinstance(n, ast.Constant) and isinstance(n.value, str)]


def _interface_names() -> tuple:
    """(every FMU file, model, instance and variable name the interface defines; the subset
    that only the robot's system may write: FMU files, models, ``instance.variable``).

    Single letters (``q``, ``s``) are left out: they are struct codes and plot labels as often
    as variables, and a rule that flags ``memoryview.cast("q")`` teaches nothing. Above the
    engine the bare words (``controller``, ``tau``) are also labels and column names of the
    reports, so there only the qualified names count."""
    names, qualified = set(), set()
    for d in interface.FMUS:
        qualified |= {d.file, d.model_identifier}
        names.add(d.instance)
        for var in (*d.input_names(), *d.output_names()):
            base = var.partition("[")[0]
            names |= {var, base}
            qualified |= {f"{d.instance}.{var}", f"{d.instance}.{base}"}
    names |= qualified
    return {n for n in names if len(n) > 1}, qualified


NAMES, QUALIFIED = _interface_names()


@pytest.mark.parametrize("name", [n for n in COSIM if _layer(n) == 0])
def test_no_literal_fmu_or_variable_name_in_the_engine(name):
    found = [(line, text) for line, text in _literals(MODULES[name]) if text in NAMES]
    assert not found, f"{name} writes interface names as literals: {found}"


@pytest.mark.parametrize("name", [n for n in COSIM if n != "cosim.robot.system"])
def test_robot_names_have_one_home(name):
    found = [(line, text) for line, text in _literals(MODULES[name]) if text in QUALIFIED]
    assert not found, f"{name} writes FMU or instance.variable names as literals: {found}"


def test_the_name_rules_can_fail():
    # What the two rules above look for, so that an empty set cannot pass them.
    assert {"DualArmRobot.fmu", "plant.q", "plant.q[1]"} <= QUALIFIED
    assert {"plant", "controller", "tau", "q_ref", "tau_dist"} <= NAMES
    assert [(1, "tau")] == [(ln, s) for ln, s in _literals_of("x = 'tau'") if s in NAMES]


@pytest.mark.parametrize("name", sorted(n for n in MODULES
                                        if n == "dualarm" or n.startswith("dualarm.")))
def test_math_package_imports_no_fmi_code(name):
    for target in _imports(name):
        assert target.split(".")[0] not in FMI_CODE and not target.startswith("dualarm_"), \
            f"{name} imports {target}"


GLUE = sorted(n for n in MODULES if n.split(".")[0].startswith("dualarm_"))


@pytest.mark.parametrize("name", GLUE)
def test_glue_imports_no_physics(name):
    for target in _imports(name):
        root = target.split(".")[0]
        assert root != "cosim", f"{name} imports {target}"
        if root == "dualarm":
            assert target in GLUE_MATH or target == "dualarm", f"{name} imports {target}"


@pytest.mark.parametrize("path", [p for p in FILES if SOURCES in p.parents
                                  or (REPO / "cosim") in p.parents],
                         ids=lambda p: str(p.relative_to(REPO)))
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
