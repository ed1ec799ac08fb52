"""A user's controller FMU that bundles its own package named ``dualarm`` runs its own code
(cosim.engine.foreign_modules), in the supervised child and in-process, although the host
imported the project's ``dualarm`` first.

The FMU (tests/foreign/own_dualarm_controller.py, built with plain pythonfmu) passes a PD
torque through ``dualarm.sliding_mode.saturated``. The user's copy
(tests/foreign/own_dualarm/dualarm) returns the marker torques of its ``dualarm.marker``;
the project's returns the PD torque it gets. The oracle is the marker, read from the user's
source file here, never from a run.
"""

from __future__ import annotations

import ast
import sys
from pathlib import Path

import numpy as np
import pytest

import dualarm
import dualarm.sliding_mode
from cosim.engine import foreign_modules
from cosim.robot.api import run

FOREIGN = Path(__file__).resolve().parent / "foreign"
OWN = FOREIGN / "own_dualarm" / "dualarm"


def _marker() -> tuple:
    """TAU of the user's dualarm/marker.py, parsed from its source."""
    tree = ast.parse((OWN / "marker.py").read_text())
    node, = [n for n in tree.body if isinstance(n, ast.Assign) and n.targets[0].id == "TAU"]
    return ast.literal_eval(node.value)


@pytest.fixture(scope="module")
def own_fmu(tmp_path_factory) -> Path:
    from pythonfmu import FmuBuilder
    dest = tmp_path_factory.mktemp("own_dualarm")
    return Path(FmuBuilder.build_FMU(FOREIGN / "own_dualarm_controller.py", dest=dest,
                                     project_files=[OWN]))


def test_the_fmu_bundles_a_package_the_host_has_imported(own_fmu):
    import zipfile
    names = zipfile.ZipFile(own_fmu).namelist()
    assert "resources/dualarm/sliding_mode.py" in names
    assert "dualarm" in sys.modules and not hasattr(dualarm, "OWN_COPY")   # the host's


def test_after_an_in_process_run_the_host_and_its_children_import_their_own_dualarm(
        fmu_dir, own_fmu):
    """pythonfmu leaves the FMU's resources folder first on sys.path; a process the host
    spawns (a Dask worker, a spawned pool) inherits that path. After the in-process run the
    host's ``dualarm`` must be found first, here and in such a child (found in CI: a sweep's
    workers after this file's in-process run imported the user's dualarm and failed)."""
    import json
    import subprocess
    result = run(controller=own_fmu, fmu_dir=fmu_dir, stop_time=0.01, isolation="none")
    assert result.ok, result.status
    import dualarm.metrics                              # a module the user's copy lacks
    assert not hasattr(sys.modules["dualarm"], "OWN_COPY")
    code = ("import json, sys; sys.path[:] = json.loads(sys.argv[1]); import dualarm.metrics;"
            " print(json.dumps([dualarm.__file__, hasattr(dualarm, 'OWN_COPY')]))")
    p = subprocess.run([sys.executable, "-c", code, json.dumps(sys.path)], capture_output=True,
                       text=True, timeout=120)
    assert p.returncode == 0, p.stderr[-2000:]
    where, own_copy = json.loads(p.stdout.strip().splitlines()[-1])
    assert not own_copy and "resources" not in Path(where).parts, where


@pytest.mark.parametrize("isolation", ["process", "none"])
def test_a_foreign_fmu_runs_its_own_dualarm(fmu_dir, own_fmu, isolation):
    host_modules = {n: m for n, m in sys.modules.items() if n.partition(".")[0] == "dualarm"}
    result = run(controller=own_fmu, fmu_dir=fmu_dir, stop_time=0.01, isolation=isolation)
    assert result.ok, result.status
    tau = np.column_stack([result[f"controller.tau[{j}]"] for j in (1, 2, 3, 4)])
    # the first row is the output at t_0, before any doStep (the start value 0)
    assert (tau[1:] == np.array(_marker())).all()
    assert (result["controller.own_copy"][1:] == 1.0).all()
    # the host's copy is the host's again (in-process; the child's is its own)
    assert {n: m for n, m in sys.modules.items()
            if n.partition(".")[0] == "dualarm"} == host_modules
    assert dualarm.sliding_mode.saturated([1.0, 2.0], 10.0) == [1.0, 2.0]


def test_the_host_code_would_give_other_torques(fmu_dir, own_fmu, monkeypatch):
    # Without the isolation (own_modules doing nothing) the same run takes the host's
    # dualarm: the torques are not the marker. This shows the test above can fail.
    import contextlib
    from cosim.engine import fmi2_instance
    monkeypatch.setattr(fmi2_instance, "own_modules", lambda unzipdir: contextlib.nullcontext())
    # without the hook pythonfmu leaves the FMU's folder first on sys.path: the later tests of
    # this session (and the processes they spawn) get the host's path back
    monkeypatch.setattr(sys, "path", list(sys.path))
    result = run(controller=own_fmu, fmu_dir=fmu_dir, stop_time=0.01, isolation="none")
    tau = np.column_stack([result[f"controller.tau[{j}]"] for j in (1, 2, 3, 4)])
    assert not (tau[1:] == np.array(_marker())).any()
    assert (result["controller.own_copy"][1:] == 0.0).all()


def test_shadowed_names_are_the_bundled_top_level_modules(own_fmu, tmp_path):
    from fmpy import extract
    folder = Path(extract(str(own_fmu), str(tmp_path / "x")))
    # pythonfmu, which every such FMU bundles, is left to the host
    assert foreign_modules.shadowed_names(folder / "resources") == \
        {"dualarm", "own_dualarm_controller"}
    assert foreign_modules.shadowed_names(tmp_path / "nowhere") == set()
