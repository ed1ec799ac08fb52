"""Shared fixtures: the FMUs are built once per test session into a temporary folder."""

from __future__ import annotations

import importlib.util
import sys
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]


def _load_build_module():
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
    return _load_build_module().build_all(dest)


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
