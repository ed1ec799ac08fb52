"""Shared fixtures: the FMUs and the test doubles are built once per test session into
temporary folders.

``doubles`` are the small pythonfmu FMUs of tests/doubles/ (``cosim_dbl_<name>.py``: a clock,
an integrator, a failer, a PD controller, and toy plant, reference and disturbance with the
real FMUs' interfaces); ``toy_dir`` lays the toys out like build/fmus under the real file
names, with the PD double as both controllers, so that the default system can be exercised
without the real FMUs.
"""

from __future__ import annotations

import functools
import importlib.util
import os
import re
import shutil
import sys
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]
DOUBLES = REPO / "tests" / "doubles"
DOUBLE_NAMES = ("clock", "integrator", "failer", "pd", "toyplant", "toyref", "toydist")


def pytest_report_header(config) -> str:
    """Which math this session runs (docs/compiled_math.md): the suite runs on both paths."""
    import dualarm
    return (f"dualarm math: {dualarm.math_path()} ({Path(dualarm.__file__).parent}; "
            f"DUALARM_PURE={os.environ.get('DUALARM_PURE', '')!r})")


@functools.cache
def load_build_module():
    """build_fmus.py (a script, not an installed module), loaded once per session."""
    spec = importlib.util.spec_from_file_location("build_fmus", REPO / "build_fmus.py")
    module = importlib.util.module_from_spec(spec)
    sys.modules.setdefault("build_fmus", module)
    spec.loader.exec_module(module)
    return module


@pytest.fixture(scope="session")
def fmu_paths(tmp_path_factory) -> dict:
    """{FMU name without extension: path} of the five FMUs, built once per session."""
    if not (REPO / "build_fmus.py").exists():
        pytest.skip("build_fmus.py does not exist yet")
    dest = tmp_path_factory.mktemp("fmus")
    return load_build_module().build_all(dest)


@pytest.fixture(scope="session")
def fmu_dir(fmu_paths) -> Path:
    """The folder holding the built FMUs."""
    return next(iter(fmu_paths.values())).parent


@pytest.fixture(scope="session")
def unzipped(fmu_paths, tmp_path_factory) -> dict:
    """{name: (extracted folder, model description)} of the built FMUs."""
    from fmpy import extract, read_model_description

    root = tmp_path_factory.mktemp("unzipped")
    return {name: (extract(str(path), str(root / name)), read_model_description(str(path)))
            for name, path in fmu_paths.items()}


@pytest.fixture(scope="session")
def doubles(tmp_path_factory) -> dict:
    """{name: path} of the test-double FMUs (module docstring)."""
    from pythonfmu import FmuBuilder

    dest = tmp_path_factory.mktemp("doubles")
    return {name: Path(FmuBuilder.build_FMU(DOUBLES / f"cosim_dbl_{name}.py", dest=dest))
            for name in DOUBLE_NAMES}


@pytest.fixture(scope="session")
def toy_dir(doubles, tmp_path_factory) -> Path:
    """A folder laid out like build/fmus, filled with the toy doubles."""
    from dualarm.interface import BSMC, DISTURBANCE, FNN_BSMC, PLANT, TRAJECTORY

    dest = tmp_path_factory.mktemp("toy_fmus")
    for src, fmu in (("toyplant", PLANT), ("toyref", TRAJECTORY), ("toydist", DISTURBANCE),
                     ("pd", BSMC), ("pd", FNN_BSMC)):
        shutil.copy(doubles[src], dest / fmu.file)
    return dest


#: A progress line of ``python -m cosim`` on stderr (cosim.robot.api._progress_printer, no terminal).
PROGRESS_LINE = re.compile(r"^.+: \d+% \(t=[-0-9.e+]+ s, [0-9.]+ s wall, .*\)$")


def message_lines(stderr: str) -> list:
    """The lines of ``stderr`` that are not progress lines (the error, when a run fails)."""
    return [ln for ln in stderr.strip().splitlines() if not PROGRESS_LINE.match(ln)]


def missing_tool(reason: str):
    """Skip, or fail when CI=true: CI installs every tool a test needs (.ci/run), so there a
    missing one is a failure of the set-up, not a reason to skip."""
    if os.environ.get("CI") == "true":
        pytest.fail(f"CI=true and {reason}")
    pytest.skip(reason)
