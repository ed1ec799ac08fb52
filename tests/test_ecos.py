"""Ecos (the native ``ecos`` program of ecospy 0.7.2) runs our SSP archives with EVERY binding.

Ecos is an independent FMI host that is not Python (C++, fmilib), run here as the documented
command of docs/other_tools.md: ``ecos simulate --path X.ssp --stopTime T --stepSize 0.001
--parameterSet parameters`` with libpython preloaded. It applies inline SSP bindings only with
``--parameterSet NAME`` and one name per run, so cosim/engine/ssp.py names every component's set
``PARAMETER_SET``; these tests prove that one name reaches every component.

What Ecos does (read from its source, measured here): Jacobi (every FMU steps from t_k with its
inputs as of t_k, like ``simulate(..., "jacobi")``), doStep(t_k, h) with its time accumulated,
t_(k+1) = t_k + h, and ``--stopTime T`` stops when t + h > T (7999 steps for 8 s at 1 ms,
3000 for 3 s). Its CSV holds the initial state, then one row per step, values printed with
6 decimals.

Oracles and tolerances:
- The fmpy master running the same ``System`` with Jacobi on Ecos' clock
  (``clock="accumulate"``): the same FMI calls with the same arguments, so every column Ecos
  recorded must equal the master's to the CSV's rounding, ``CSV_TOL`` = 5e-7 (half a unit of
  the 6th decimal: Ecos' printing is the only difference), over the whole run, grasp at 2 s
  included (measured: 5.0e-7 on every column, 8 s runs of the four archives too). On the
  master's step-count clock the FNN-BSMC runs drift apart by up to 1.7e-3 rad after 5 s (the
  last bits of t, amplified by the sliding-mode loop; docs/other_tools.md), so that clock is no
  oracle here.
- Each binding, left out of the master's system one at a time, moves q by at least ``FAR`` =
  1e-4 rad (measured over the 2.3 s: 2.1e-3 for plant.m[1], 1.7e-3 for controller.switching,
  1.1e-2 for disturbance.scenario), 200 times ``CSV_TOL``: Ecos' run is near the run with all
  bindings and far from every run without one, so every binding was applied.
- Ecos' CSV reads each bound parameter back from its FMU after initialisation.
- case1.ssp, run the documented way, is Case 1: the disturbance torques are exactly zero and the
  load mass is constant on every row (Case 2, the disturbance FMU's start value, has
  |tau_dist[2]| = 1.5 N m at t = 0), and every column follows the master's Case 1 run, while
  q is at least ``FAR`` from its Case 2 run (measured 1.2e-2 rad in the 1 s).

Where ecospy or libtbb12 (or a shared libpython) is missing the tests skip and say why; with
``CI=true`` in the environment the missing dependency fails them (CI must run them).
Run time: ~4 s of Ecos for 2.3 s + 1 s simulated, plus 3 s of the master's runs.
"""

from __future__ import annotations

import csv
import ctypes
import importlib.util
import os
import platform
import shutil
import signal
import stat
import subprocess
import sys
import sysconfig
import warnings
from pathlib import Path

import numpy as np
import pytest

from conftest import missing_tool
from cosim.engine.master import simulate
from cosim.engine.ssp import PARAMETER_SET, write_ssp
from cosim.robot.system import default_system

H = 1e-3
CLOCK = "accumulate"   # Ecos' clock: t_(k+1) = t_k + h, doStep(t_k, h)
BOUND_STOP = 2.3    # [s] past the grasp at 2 s: approach, grasp switch, carry
CASE1_STOP = 1.0    # [s] Case 2's disturbance is 1.5 N m on joint 2 from t = 0
CSV_TOL = 5e-7 * (1 + 1e-9)   # half a unit of Ecos' 6th decimal (+ the parse's round-off)
FAR = 1e-4          # [rad] a binding left out moves q by >= 1.7e-3 (measured)
#: Non-default on three components; each changes q before the grasp by itself.
BINDINGS = {"plant.m[1]": 1.2, "controller.switching": 1, "disturbance.scenario": 1}
CONTROLLER = "fnn-bsmc"
#: What the tests read from Ecos' CSV (logging all ~250 variables doubles its run time).
CSV_CONFIG = """<?xml version="1.0" encoding="UTF-8"?>
<ecos:CsvConfig xmlns:ecos="http://github.com/Ecos-platform/libecos/resources/schema/CsvConfig">
  <ecos:components>
    <ecos:component name="plant">
      <ecos:variable name="q[*"/><ecos:variable name="qd[*"/><ecos:variable name="m[1]"/>
    </ecos:component>
    <ecos:component name="controller">
      <ecos:variable name="tau[*"/><ecos:variable name="switching"/>
    </ecos:component>
    <ecos:component name="disturbance">
      <ecos:variable name="tau_dist[*"/><ecos:variable name="load_mass"/>
      <ecos:variable name="scenario"/>
    </ecos:component>
  </ecos:components>
</ecos:CsvConfig>
"""


def _libpython() -> Path | None:
    """The shared libpython of this interpreter (LIBDIR/LDLIBRARY, else INSTSONAME)."""
    libdir = sysconfig.get_config_var("LIBDIR") or ""
    multiarch = sysconfig.get_config_var("MULTIARCH") or ""
    for name in (sysconfig.get_config_var("LDLIBRARY"), sysconfig.get_config_var("INSTSONAME")):
        if not name or ".so" not in name:   # a static libpython3.x.a cannot be preloaded
            continue
        for folder in (Path(libdir), Path(libdir) / multiarch):
            if (folder / name).is_file():
                return folder / name
    return None


@pytest.fixture(scope="session")
def ecos(tmp_path_factory) -> dict:
    """{"exe": the ecos program, "env": the environment it needs}; skips (fails in CI) when a
    dependency is missing."""
    if sys.platform != "linux" or platform.machine() not in ("x86_64", "AMD64"):
        missing_tool(f"the ecos binary of ecospy is Linux x86-64 (this is {sys.platform} "
                 f"{platform.machine()})")
    try:   # not imported: its import needs libtbb too
        spec = importlib.util.find_spec("ecospy")
    except (ImportError, ValueError):   # ValueError: sys.modules["ecospy"] is None
        spec = None
    if spec is None or not spec.submodule_search_locations:
        missing_tool("ecospy is not installed (pip install ecospy==0.7.2)")
    try:
        ctypes.CDLL("libtbb.so.12")
    except OSError:
        missing_tool("libtbb.so.12 is missing (Debian: apt-get install -y libtbb12)")
    libpython = _libpython()
    if libpython is None:
        missing_tool("this interpreter has no shared libpython to preload into ecos")
    exe = Path(spec.submodule_search_locations[0]) / "binaries" / "ecos"
    if not exe.is_file():
        missing_tool(f"ecospy has no {exe}")
    if not os.access(exe, os.X_OK):   # the wheel ships it without the execute bit
        copy = tmp_path_factory.mktemp("ecos_bin") / "ecos"
        shutil.copy2(exe, copy)
        copy.chmod(copy.stat().st_mode | stat.S_IXUSR)
        exe = copy
    site = Path(np.__file__).resolve().parents[1]   # site-packages holding numpy
    env = dict(os.environ, LD_PRELOAD=str(libpython), PYTHONPATH=str(site))
    return {"exe": exe, "env": env}


def _csv_rows(path: Path) -> int:
    """Data rows of an Ecos CSV (all lines but the header)."""
    with path.open() as f:
        return sum(1 for line in f if line.strip()) - 1


def run_ecos(ecos: dict, ssp: Path, stop: float, workdir: Path) -> dict:
    """Run ``ecos simulate`` as docs/other_tools.md does; {column: values} of its CSV
    ("time", "instance.variable")."""
    config = workdir / "csv_config.xml"
    config.write_text(CSV_CONFIG)
    cmd = [str(ecos["exe"]), "simulate", "--path", str(ssp), "--stopTime", repr(stop),
           "--stepSize", repr(H), "--parameterSet", PARAMETER_SET, "--csvConfig", str(config),
           "--logLevel", "warn"]
    proc = subprocess.run(cmd, cwd=workdir, env=ecos["env"], capture_output=True, text=True,
                          timeout=300)
    out = workdir / f"{ssp.stem}.csv"
    # Ecos 0.7.2 with these pythonfmu FMUs can abort at exit ("corrupted double-linked list",
    # SIGABRT) AFTER its CSV is complete, depending on the memory layout: reproduced every
    # time with a pytest --basetemp of 28 or 29 characters (the default /tmp/pytest-of-root/
    # pytest-NN is 29), never with 8-23 or 30-32. The same archive then runs cleanly from a
    # shell. Such a teardown crash is accepted, with a warning, only when the CSV holds every
    # communication point; any other failure fails, and every result is asserted below.
    complete = out.is_file() and _csv_rows(out) == len(ecos_times(stop))
    if proc.returncode == -signal.SIGABRT and complete:
        warnings.warn(f"ecos aborted at exit after writing its complete CSV: "
                      f"{proc.stderr.strip()[-200:]}")
    else:
        assert proc.returncode == 0 and out.is_file(), \
            f"ecos exited {proc.returncode}:\n{proc.stdout[-2000:]}\n{proc.stderr[-2000:]}"
    with out.open(newline="") as f:
        reader = csv.reader(f, skipinitialspace=True)
        header = next(reader)
        rows = np.array([[float(x) for x in row] for row in reader])
    columns = {}
    for i, name in enumerate(header):   # "plant::q[1][REAL]" -> "plant.q[1]"
        if "::" in name:
            name = name.rsplit("[", 1)[0].replace("::", ".", 1)
        columns[name] = rows[:, i]
    return columns


def ecos_times(stop: float) -> list:
    """Ecos' communication points for ``--stopTime stop``: t_(k+1) = t_k + h while
    t_k + h <= stop (tool/cli/simulate.hpp), the same double arithmetic as here."""
    t = [0.0]
    while t[-1] + H <= stop:
        t.append(t[-1] + H)
    return t


def _q(columns) -> np.ndarray:
    return np.column_stack([columns[f"plant.q[{i}]"] for i in range(1, 5)])


def _max_dq(result, theirs) -> float:
    """max |q_master - q_ecos| over the rows both have."""
    n = min(len(result), len(theirs["time"]))
    return float(np.abs(result.vector("plant.q[{}]")[:n] - _q(theirs)[:n]).max())


def assert_equal_to_csv_rounding(result, theirs) -> None:
    """Every column Ecos logged (CSV_CONFIG) equals the master's, row by row, to CSV_TOL (the
    master may have run one step more: Ecos stops when t + h > stopTime)."""
    n = len(theirs["time"])
    assert len(result) in (n, n + 1)
    compared = [c for c in result.columns[1:] if c in theirs]
    assert len(compared) == 4 * 4 + 1   # q, qd, tau, tau_dist, load_mass (CSV_CONFIG)
    for c in ["time"] + compared:
        np.testing.assert_allclose(result[c][:n], theirs[c], atol=CSV_TOL, rtol=0, err_msg=c)


# --- an archive with bindings on three components --------------------------------------------

@pytest.fixture(scope="module")
def bound(ecos, fmu_dir, tmp_path_factory) -> dict:
    work = tmp_path_factory.mktemp("ecos_bound")
    system = default_system(2, CONTROLLER, fmu_dir, BINDINGS)   # scenario=1 bound over case 2
    ssp = write_ssp(system, work / "bound.ssp", H, BOUND_STOP)
    return {"system": system, "ecos": run_ecos(ecos, ssp, BOUND_STOP, work)}


def test_ecos_steps_as_documented(bound):
    """The initial row, then one row per step, t accumulated until t + h > stopTime: 2300
    steps for 2.3 s, but 999 for 1 s and 7999 for 8 s (the sum falls a hair short)."""
    expected = ecos_times(BOUND_STOP)
    assert len(bound["ecos"]["time"]) == len(expected) == 2301
    assert [len(ecos_times(T)) - 1 for T in (1.0, 3.0, 8.0)] == [999, 3000, 7999]
    np.testing.assert_allclose(bound["ecos"]["time"], expected, atol=CSV_TOL, rtol=0)
    np.testing.assert_array_equal(bound["ecos"]["iterations"], np.arange(len(expected)))


def test_ecos_reads_back_every_bound_value(bound):
    for key, value in BINDINGS.items():
        np.testing.assert_allclose(bound["ecos"][key], value, atol=CSV_TOL, rtol=0,
                                   err_msg=f"{key} in Ecos' CSV")


def test_ecos_equals_the_master_run_with_every_binding(bound):
    """Every logged column, the whole run (grasp and carry included), on Ecos' clock."""
    ours = simulate(bound["system"], BOUND_STOP, H, "jacobi", clock=CLOCK)
    assert_equal_to_csv_rounding(ours, bound["ecos"])


@pytest.mark.parametrize("left_out", sorted(BINDINGS))
def test_ecos_is_far_from_the_run_without_each_binding(bound, fmu_dir, left_out):
    others = {k: v for k, v in BINDINGS.items() if k != left_out}
    system = default_system(2, CONTROLLER, fmu_dir, others)
    instance, name = left_out.split(".", 1)
    assert system.instance(instance).parameters.get(name) != BINDINGS[left_out]
    without = simulate(system, BOUND_STOP, H, "jacobi", clock=CLOCK)
    assert _max_dq(without, bound["ecos"]) >= FAR


# --- the built case1.ssp, run the documented way ---------------------------------------------

def test_case1_ssp_runs_case_1(ecos, fmu_dir, tmp_path):
    import build_fmus  # loaded by conftest's fmu_paths fixture (sys.modules)

    ssp = build_fmus.build_ssp(fmu_dir, tmp_path / "ssp")["case1"]
    theirs = run_ecos(ecos, ssp, CASE1_STOP, tmp_path)
    n = len(theirs["time"])
    assert n == len(ecos_times(CASE1_STOP))
    assert np.all(theirs["disturbance.scenario"] == 1)
    for i in range(1, 5):
        assert np.all(theirs[f"disturbance.tau_dist[{i}]"] == 0.0), f"tau_dist[{i}]"
    assert np.all(theirs["disturbance.load_mass"] == theirs["disturbance.load_mass"][0])
    case = {c: simulate(default_system(c, CONTROLLER, fmu_dir), CASE1_STOP, H, "jacobi",
                        clock=CLOCK) for c in (1, 2)}
    assert_equal_to_csv_rounding(case[1], theirs)
    assert _max_dq(case[2], theirs) >= FAR


def test_docs_give_the_ecos_parameter_set():
    doc = (Path(__file__).resolve().parents[1] / "docs" / "other_tools.md").read_text()
    assert f"--parameterSet {PARAMETER_SET}" in doc and "chmod +x" in doc
