"""Parameter sweeps (issue 13, docs/sweeps.md): the spec and its distributions, the samples,
determinism across executors, resume after a stop and a kill, failed and crashed runs as rows,
a Dask cluster of separate processes with the FMUs sent as bytes, and every bad spec (exit 2).

Most sweeps run the toy doubles (``toy_dir``: runs of 1 s take ~0.1-0.2 s); one runs the real
FMUs. ``crash_fmu`` is a PD controller that leaves its process with ``os._exit(3)`` in doStep
at its ``crash_time``, killing the process's parent first when ``kill_parent`` is 1.
"""

from __future__ import annotations

import csv
import io
import json
import os
import re
import shutil
import signal
import socket
import subprocess
import sys
import tempfile
import textwrap
import time
from pathlib import Path

import numpy as np
import pytest

import cosim
from cosim.sweeps.sweep import SweepTable, columns, preflight_jobs, sweep
from cosim.cli.main import main as cosim_main
from cosim.sweeps.spec import Axis, SpecError, load_spec, plan

REPO = Path(__file__).resolve().parents[1]


def sweep_main(argv: list) -> int:
    """``python -m cosim sweep ARGV`` in this process (its exit status)."""
    return cosim_main(["sweep", *argv])


CRASH_SOURCE = '''
"""A PD controller (the controller interface) that calls os._exit(3) at crash_time."""

import ctypes
import os

from pythonfmu import Fmi2Causality, Fmi2Initial, Fmi2Slave, Fmi2Variability, Real

ctypes.pythonapi.Py_IncRef(ctypes.py_object(globals()))   # pythonfmu 0.7 (see tests/doubles)


class CrashPd(Fmi2Slave):
    author = "cosim tests"
    description = "PD controller that ends its process in doStep at crash_time"

    def __init__(self, **kwargs):
        super().__init__(**kwargs)
        self.crash_time = 1e9
        self.kill_parent = 0.0
        self.v = {n: [0.0] * 4 for n in ("q", "qd", "q_ref", "qd_ref", "qdd_ref", "tau")}
        for name in ("q", "qd", "q_ref", "qd_ref", "qdd_ref"):
            for i in range(4):
                self.register_variable(Real(
                    f"{name}[{i + 1}]", causality=Fmi2Causality.input, description="[1]",
                    getter=lambda n=name, i=i: self.v[n][i],
                    setter=lambda x, n=name, i=i: self.v[n].__setitem__(i, x)))
        for i in range(4):
            self.register_variable(Real(f"tau[{i + 1}]", causality=Fmi2Causality.output,
                                        initial=Fmi2Initial.exact, description="[N m]",
                                        getter=lambda i=i: self.v["tau"][i]))
        self.register_variable(Real("crash_time", causality=Fmi2Causality.parameter,
                                    variability=Fmi2Variability.tunable, description="[s]"))
        self.register_variable(Real("kill_parent", causality=Fmi2Causality.parameter,
                                    variability=Fmi2Variability.tunable,
                                    description="1: SIGKILL the parent process first [1]"))

    def do_step(self, current_time, step_size):
        if current_time >= self.crash_time - 1e-12:
            if self.kill_parent:
                os.kill(os.getppid(), 9)
            os._exit(3)
        v = self.v
        v["tau"] = [v["qdd_ref"][i] + 100.0 * (v["q_ref"][i] - v["q"][i])
                    + 20.0 * (v["qd_ref"][i] - v["qd"][i]) for i in range(4)]
        return True
'''


@pytest.fixture(scope="module")
def crash_fmu(tmp_path_factory) -> Path:
    from pythonfmu import FmuBuilder
    root = tmp_path_factory.mktemp("crash")
    (root / "CrashPd.py").write_text(CRASH_SOURCE)
    return Path(FmuBuilder.build_FMU(root / "CrashPd.py", dest=root))


def _spec(tmp_path: Path, text: str, name: str = "spec.toml") -> Path:
    path = tmp_path / name
    path.write_text(textwrap.dedent(text))
    return path


TOY_SPEC = """
    samples = 3
    seed = 7
    [base]
    controller = ["fnn-bsmc", "bsmc"]
    stop_time = 1.0
    step_size = 1e-2
    set = { "controller.kd" = 15 }
    [vary]
    "plant.m[1]" = "relative(0.2)"
    "controller.kp" = "uniform(50, 150)"
    "disturbance.scenario" = "choice([1, 2])"
    "controller.fail_time" = "grid([0.5, 100])"
"""


def _same(a: SweepTable, b: SweepTable) -> None:
    """Every column but wall_time_s equal, bit for bit (NaN equal to NaN)."""
    assert a.columns == b.columns and len(a) == len(b)
    for c in a.columns:
        if c == "wall_time_s":
            continue
        x, y = a[c], b[c]
        if x.dtype == object:
            assert list(x) == list(y), c
        else:
            assert np.array_equal(x.view(np.int64), y.view(np.int64)), c


# --- the spec ---------------------------------------------------------------------------------
def test_each_distribution_parses_and_draws_in_its_range():
    rng = np.random.default_rng(0)
    cases = {"relative(0.2)": (0.8, 1.2), "uniform(0.5, 1.5)": (0.5, 1.5),
             "normal(1.0, 0.0)": (1.0, 1.0)}
    for text, (lo, hi) in cases.items():
        axis = Axis.parse("plant.m[1]", text)
        assert axis.random and axis.text == text
        assert all(lo <= axis.draw(rng) <= hi for _ in range(200))
    choice = Axis.parse("x.y", "choice([1, 2, 3])")
    assert {choice.draw(rng) for _ in range(100)} == {1, 2, 3}
    grid = Axis.parse("x.y", "grid([5, 10, 20])")
    assert not grid.random and grid.args == ((5, 10, 20),)
    normal = Axis.parse("x.y", "normal(1.0, 0.1)")
    draws = np.array([normal.draw(rng) for _ in range(2000)])
    assert abs(draws.mean() - 1.0) < 0.01 and abs(draws.std() - 0.1) < 0.01


def test_distribution_arguments_are_read_as_literals_with_toml_booleans():
    grid = Axis.parse("x.y", "grid([true, False, 'a', -2, +0.5, 1e3])")
    assert grid.args == ((True, False, "a", -2, 0.5, 1000.0),)
    assert [type(v) for v in grid.args[0]] == [bool, bool, str, int, float, float]
    # TOML's spelling and Python's are one spec (the text, and so the hash, is the same).
    assert Axis.parse("x.y", "choice([true, false])").text == \
        Axis.parse("x.y", "choice([True, False])").text == "choice([True, False])"
    assert Axis.parse("x.y", " uniform(-1,\n 2e0) ").args == (-1, 2.0)
    assert Axis.parse("x.y", "choice((1, 2))").args == ((1, 2),)
    for text, message in (("uniform(lo=1, hi=2)", "takes its arguments in order"),
                          ("uniform(1, 2", "is not of the form NAME(ARGUMENTS)"),
                          ("__import__('os').getcwd()", "is not of the form NAME(ARGUMENTS)"),
                          ("uniform(1, true)", "True is not a finite number"),
                          ("uniform(1, 2 + 3)", "cannot read the arguments (2 + 3 is not"),
                          ("choice([1, [2]])", "[2] is not a number, a string or a boolean"),
                          ("grid([yes])", "cannot read the arguments ([yes] is not")):
        with pytest.raises(SpecError, match=re.escape(message)):
            Axis.parse("x.y", text)


def test_spec_file_shape_and_defaults(tmp_path):
    spec = load_spec(_spec(tmp_path, TOY_SPEC))
    assert spec.samples == 3 and spec.seed == 7 and spec.base["controller"] == ("fnn-bsmc",
                                                                                   "bsmc")
    assert spec.base["algorithm"] == "gauss-seidel" and spec.set == {"controller.kd": 15}
    assert [a.name for a in spec.vary] == ["plant.m[1]", "controller.kp",
                                           "disturbance.scenario", "controller.fail_time"]
    assert load_spec(_spec(tmp_path, TOY_SPEC), samples=5, seed=1).samples == 5
    assert spec.hash != load_spec(_spec(tmp_path, TOY_SPEC), seed=8).hash
    nested = load_spec({"base": {"set": {"plant": {"mu": 0.4}}}, "vary": {"plant": {"mu": "grid([0.3])"}}})
    assert nested.set == {"plant.mu": 0.4} and nested.vary[0].name == "plant.mu"


def test_grid_times_random_and_sample_values(toy_dir, tmp_path):
    spec = load_spec(_spec(tmp_path, TOY_SPEC))
    p = plan(spec, toy_dir)
    assert len(p.jobs) == 2 * 3 * 2 and [j.run for j in p.jobs[::2]] == list(range(6))
    by = {j.key: j for j in p.jobs}
    for run in range(6):           # the grid axis is the slow index, both controllers paired
        a, b = by[run, "fnn-bsmc"], by[run, "bsmc"]
        assert a.values == b.values and a.values["controller.fail_time"] == \
            (0.5, 100)[run // 3]
        assert isinstance(a.values["disturbance.scenario"], int)
        assert 0.8 <= a.values["plant.m[1]"] <= 1.2 and a.overrides["controller.kd"] == 15
        assert a.overrides["plant.m[1]"] == a.values["plant.m[1]"]
    # A sample's values are its own: more samples leave the first ones as they were.
    more = {(j.run // 5, j.run % 5, j.name): j.values for j in plan(
        load_spec(_spec(tmp_path, TOY_SPEC), samples=5), toy_dir).jobs}
    for j in p.jobs:
        assert more[j.run // 3, j.run % 3, j.name] == j.values
    # relative() from the [base].set value; Integers rounded; grid only: samples ignored.
    spec2 = load_spec({"samples": 4, "base": {"set": {"plant.m[2]": 10.0}},
                       "vary": {"plant.m[2]": "relative(0.1)",
                                "disturbance.scenario": "uniform(0.6, 2.4)"}})
    for j in plan(spec2, toy_dir).jobs:
        assert 9.0 <= j.values["plant.m[2]"] <= 11.0
        assert j.values["disturbance.scenario"] in (1, 2)
    grid = load_spec({"samples": 50, "vary": {"plant.m[1]": "grid([1, 2])",
                                              "plant.m[2]": "grid([3, 4, 5])"}})
    p3 = plan(grid, toy_dir)
    assert [(j.run, j.values["plant.m[1]"], j.values["plant.m[2]"]) for j in p3.jobs] == \
        [(0, 1.0, 3.0), (1, 1.0, 4.0), (2, 1.0, 5.0), (3, 2.0, 3.0), (4, 2.0, 4.0),
         (5, 2.0, 5.0)]
    assert {j.run for j in preflight_jobs(p3)} == {0, 4, 5}   # every grid value once


def test_integer_uniform_gives_each_whole_number_the_same_chance(toy_dir):
    # Rounding U(1, 3) would give 1 and 3 a quarter each and 2 a half.
    spec = load_spec({"samples": 900, "seed": 3, "vary": {"disturbance.scenario": "uniform(1, 3)",
                                                        "plant.m[1]": "uniform(1, 3)"}})
    jobs = plan(spec, toy_dir).jobs
    counts = {k: [j.values["disturbance.scenario"] for j in jobs].count(k) for k in (1, 2, 3)}
    assert sum(counts.values()) == 900 and all(250 <= n <= 350 for n in counts.values()), counts
    for j in jobs[:50]:          # one generator call per axis in spec order, as documented
        rng = np.random.default_rng([3, 0, j.run])
        assert j.values["disturbance.scenario"] == int(rng.integers(1, 4))
        assert j.values["plant.m[1]"] == float(rng.uniform(1, 3))
    # relative and normal still round (half to even); a range without a whole number is refused
    rel = plan(load_spec({"samples": 50, "base": {"set": {"disturbance.scenario": 2}},
                          "vary": {"disturbance.scenario": "relative(0.4)"}}), toy_dir).jobs
    assert {j.values["disturbance.scenario"] for j in rel} <= {1, 2, 3}
    with pytest.raises(SpecError, match=r"uniform\(0.2, 0.8\) holds no whole number"):
        plan(load_spec({"samples": 2, "vary": {"disturbance.scenario": "uniform(0.2, 0.8)"}}),
             toy_dir)


def test_controller_keys_go_to_the_controllers_that_have_them(toy_dir, crash_fmu):
    spec = load_spec({"base": {"controller": ["bsmc", str(crash_fmu)]},
                      "vary": {"controller.crash_time": "grid([5.0])",
                               "bsmc:controller.kp": "grid([80])",
                               "*.t_grasp": "grid([1.5])"}})
    jobs = {j.name: j for j in plan(spec, toy_dir).jobs}
    assert jobs["CrashPd"].values == {"controller.crash_time": 5.0, "*.t_grasp": 1.5}
    assert jobs["bsmc"].values == {"bsmc:controller.kp": 80.0, "*.t_grasp": 1.5}
    assert "controller.crash_time" not in jobs["bsmc"].overrides
    assert jobs["bsmc"].overrides["controller.kp"] == 80.0
    assert jobs["bsmc"].overrides["plant.t_grasp"] == 1.5


def test_two_axes_on_one_variable_are_refused_and_a_varied_value_wins_over_set(toy_dir):
    # Two spellings of one variable would each write its own column, and only one value runs.
    for vary, message in (
            ({"plant.m[1]": "grid([1.5])", "*.m[1]": "grid([2.5])"},
             "[vary] plant.m[1] and *.m[1] both set plant.m[1] (controller fnn-bsmc)"),
            ({"controller.kp": "grid([80])", "bsmc:controller.kp": "grid([90])"},
             "[vary] controller.kp and bsmc:controller.kp both set controller.kp "
             "(controller bsmc)")):
        with pytest.raises(SpecError) as err:
            plan(load_spec({"base": {"controller": ["fnn-bsmc", "bsmc"]}, "vary": vary}),
                 toy_dir)
        assert str(err.value) == message
    from cosim.robot.system import default_system
    from cosim.engine.system import parameter_value
    spec = load_spec({"base": {"set": {"*.m[1]": 5.0, "controller.kp": 70}},
                      "vary": {"plant.m[1]": "grid([1.5])", "*.kp": "grid([90])"}})
    [job] = plan(spec, toy_dir).jobs
    system = default_system(2, job.ref, toy_dir, job.overrides)
    assert parameter_value(system, "plant", "m[1]") == 1.5
    assert parameter_value(system, "controller", "kp") == 90.0


def test_two_fmus_of_one_file_name_are_both_kept_and_sent(toy_dir, crash_fmu, tmp_path,
                                                           monkeypatch):
    # bsmc is toy_dir/BsmcController.fmu; another file of that name is a controller of its own.
    from cosim.sweeps.dask_executor import fmu_bundle, fmu_cache
    monkeypatch.setattr(tempfile, "tempdir", str(tmp_path))      # the worker's cache
    other = tmp_path / "other"
    other.mkdir()
    shutil.copy(toy_dir / "BsmcController.fmu", other)
    spec = {"base": {"controller": ["bsmc", str(other / "BsmcController.fmu")]},
            "vary": {"plant.m[1]": "grid([1.0])"}}
    p = plan(load_spec(spec), toy_dir)
    assert set(p.controllers) == {"bsmc", "BsmcController"}
    assert sorted(map(str, p.fmu_files.values())) == sorted(
        [str(other / "BsmcController.fmu")] + [str(toy_dir / f) for f in (
            "DualArmRobot.fmu", "TrajectoryGenerator.fmu", "BsmcController.fmu",
            "DisturbanceSource.fmu")])
    assert p.fmu_files["BsmcController.fmu"] == toy_dir / "BsmcController.fmu"
    table = sweep(spec, out=tmp_path / "out", executor="serial", fmu_dir=toy_dir, report=False)
    assert sorted(table["controller"]) == ["BsmcController", "bsmc"]
    assert set(table["status"]) == {"ok"}
    fmus = json.loads((tmp_path / "out" / "sweep.json").read_text())["fmus"]
    assert len(fmus) == 5 and len(set(fmus.values())) == 4        # the two copies are equal
    # The Dask bundle: each controller finds its own file (another FMU here, to tell them
    # apart) in the worker's cache, as sweep_exec.execute looks it up.
    shutil.copy(crash_fmu, other / "BsmcController.fmu")
    p = plan(load_spec(spec), toy_dir)
    bundle = fmu_bundle(p.fmu_files, p.controllers)
    assert len(bundle["files"]) == 5
    cache = fmu_cache(bundle)
    for name, ref in p.controllers.items():
        used = cache / bundle["controllers"].get(ref, "BsmcController.fmu")
        source = other / "BsmcController.fmu" if name == "BsmcController" else \
            toy_dir / "BsmcController.fmu"
        assert used.read_bytes() == source.read_bytes(), name
    assert (other / "BsmcController.fmu").read_bytes() != \
        (toy_dir / "BsmcController.fmu").read_bytes()


# --- runs -------------------------------------------------------------------------------------
def test_same_runs_with_every_executor_and_number_of_workers(toy_dir, tmp_path):
    spec = _spec(tmp_path, TOY_SPEC)
    serial = sweep(spec, out=tmp_path / "serial", executor="serial", fmu_dir=toy_dir,
                   report=False)
    assert len(serial) == 12 and list(serial["status"]).count("failed") == 6
    read = SweepTable.read_csv(tmp_path / "serial" / "runs.csv")
    _same(serial, read)
    assert serial.columns == columns(plan(load_spec(spec), toy_dir))
    assert serial.columns[:6] == ("run", "controller", "plant.m[1]", "controller.kp",
                                  "disturbance.scenario", "controller.fail_time")
    assert "max_abs_error_carry[4]" in serial and "rmse_carry[1]" in serial
    assert serial.columns[-1] == "wall_time_s" and serial["disturbance.scenario"].dtype == int
    for executor, workers in (("processes", 1), ("processes", 2), ("dask", 2)):
        _same(serial, sweep(spec, executor=executor, workers=workers, fmu_dir=toy_dir))
    assert cosim.sweep is sweep


def test_runs_csv_cells_read_back_bit_for_bit(tmp_path):
    # Doubles over the whole range (numpy's float64 and Python's float), written and read as
    # runs.csv is, come back with the same bits; booleans are TOML's true and false.
    from cosim.sweeps.sweep import csv_cell
    rng = np.random.default_rng(5)
    x = rng.standard_normal(500) * 10.0 ** rng.integers(-300, 300, 500)
    x = np.r_[x, 5e-324, 1.7976931348623157e308, -0.0, 0.1, 1 / 3]
    assert [csv_cell(v) for v in x] == [csv_cell(float(v)) for v in x]
    assert [csv_cell(v) for v in (True, np.bool_(False), None, 3)] == ["true", "false", "", "3"]
    with open(tmp_path / "runs.csv", "w", newline="") as f:
        writer = csv.writer(f, lineterminator="\n")
        writer.writerow(["run", "controller", "x", "message"])
        writer.writerows([i, "c", csv_cell(v), 'a "quoted", comma'] for i, v in enumerate(x))
    table = SweepTable.read_csv(tmp_path / "runs.csv")
    assert np.array_equal(table["x"].view(np.int64), x.view(np.int64))
    assert set(table["message"]) == {'a "quoted", comma'}


def test_failed_and_crashed_runs_are_rows_and_the_rest_complete(toy_dir, crash_fmu, tmp_path):
    # isolation "process": the FMU's os._exit ends the forked child; "none": the worker.
    for executor, isolation in (("serial", "process"), ("processes", "process"),
                                ("processes", "none")):
        spec = {"base": {"controller": ["fnn-bsmc", str(crash_fmu)], "stop_time": 1.0,
                         "isolation": isolation},
                "vary": {"controller.crash_time": "grid([0.3, 100])",
                         "controller.fail_time": "grid([0.5, 100])"}}
        out = tmp_path / f"{executor}-{isolation}"
        table = sweep(spec, out=out, executor=executor, workers=2, fmu_dir=toy_dir,
                      keep_runs=True, report=False)
        rows = {(r["run"], r["controller"]): r for r in table.rows}
        assert len(rows) == 8
        for (run, name), r in rows.items():
            crash, fail = r["controller.crash_time"], r["controller.fail_time"]
            want = "crashed" if crash == 0.3 else "failed" if fail == 0.5 else "ok"
            assert r["status"] == want, (executor, isolation, r)
            if want == "crashed":
                assert ("retried once" if isolation == "process" else "twice") in r["message"]
            if want == "failed":
                assert r["message"].startswith("controller.doStep failed at t=0.5 s")
                assert r["stopped_at_s"] == 0.5
        kept = out / "runs" / "0-fnn-bsmc"
        assert (kept / "result.csv").is_file()
        assert json.loads((kept / "metrics.json").read_text())["status"] != "ok"


def test_a_row_settled_after_a_worker_died_is_written_once(monkeypatch):
    # Two runs in flight: one finished, one killed its worker. Writing the finished row fails
    # (a full disk): the stop must not write that row again, nor retry the other.
    from concurrent.futures import Future
    from concurrent.futures.process import BrokenProcessPool

    from pebble import ProcessExpired

    from cosim.engine.errors import OutputError
    from cosim.sweeps import executors
    from cosim.sweeps.spec import Job

    class Pool:                        # run 1 dies, the others are done, as soon as scheduled
        scheduled, made, breaks = [], [], False

        def __init__(self):
            self.active = True
            self.made.append(self)

        def schedule(self, fn, args):
            job = args[0]
            assert self.active, "scheduled on a broken pool"
            self.scheduled.append((job.run, len(self.made)))
            future = Future()
            if job.run == 1:            # pebble: a lone death, or one that broke the pool
                self.active = not self.breaks
                future.set_exception(BrokenProcessPool("all workers expired") if self.breaks
                                     else ProcessExpired("Abnormal termination", code=-9))
            else:
                future.set_result(executors.row_for(job, "ok", ""))
            return future

        def stop(self):
            pass

        close = join = stop
    monkeypatch.setattr(executors, "_pool", lambda workers: Pool())
    written = []

    def on_row(row):
        written.append((row["run"], row["status"]))
        if row["run"] == 0:
            raise OutputError("disk full")
    with pytest.raises(OutputError):
        executors.run_parallel([Job(run, "bsmc", "bsmc", {}, {}) for run in (0, 1)], None, 2,
                               on_row)
    assert written == [(0, "ok")] and [r for r, _ in Pool.scheduled] == [0, 1]
    # Without the full disk, the dead run is retried once, alone, then a crashed row; a pool
    # that broke is replaced before the next run is scheduled.
    for breaks, pools in ((False, [1, 1, 1, 1]), (True, [1, 2, 2, 3])):
        Pool.breaks = breaks
        for seen in (Pool.scheduled, Pool.made, written):
            seen.clear()
        executors.run_parallel([Job(run, "bsmc", "bsmc", {}, {}) for run in (1, 0, 2)], None,
                               2, lambda row: written.append((row["run"], row["status"],
                                                              row["message"])))
        assert Pool.scheduled == list(zip([1, 0, 1, 2], pools))
        why = "all workers expired" if breaks else "SIGKILL"
        assert written == [(0, "ok", ""), (1, "crashed", f"the worker process died running "
                                                         f"it, twice ({why})"), (2, "ok", "")]


def test_real_fmus_paired_and_rejected_values(fmu_dir, tmp_path):
    # c1_nominal <= 0 is refused by the controllers at initialization: a seed whose draw 0
    # is valid (the preflight passes) and one later draw is not.
    base = {"controller": ["fnn-bsmc", "bsmc"], "stop_time": 2.1, "case": 2}
    vary = {"plant.m[1]": "relative(0.1)", "disturbance.noise_seed": "choice([1, 2, 3])",
            "controller.c1_nominal": "uniform(-2, 10)"}
    for seed in range(100):
        values = [j.values["controller.c1_nominal"] for j in plan(load_spec(
            {"samples": 3, "seed": seed, "base": base, "vary": vary}), fmu_dir).jobs]
        if values[0] > 0 and min(values) <= 0:
            break
    table = sweep({"samples": 3, "seed": seed, "base": base, "vary": vary}, fmu_dir=fmu_dir,
                  executor="processes", workers=2)
    for r in table.rows:
        assert isinstance(r["disturbance.noise_seed"], int)
        if r["controller.c1_nominal"] <= 0:
            assert r["status"] == "rejected" and "c1_nominal" in r["message"]
        else:
            assert r["status"] == "ok" and np.isfinite(r["max_abs_error_carry[1]"])
    m = table["plant.m[1]"]
    assert np.array_equal(m[0::2], m[1::2])          # the same plant for both controllers


def test_a_boolean_variable_takes_toml_booleans(fmu_dir, tmp_path):
    # fnn-bsmc's Boolean parameter fuzzy, switched off and on; runs.csv writes TOML's spelling.
    spec = {"base": {"stop_time": 0.01}, "vary": {"controller.fuzzy": "grid([true, false])"}}
    table = sweep(spec, out=tmp_path / "out", executor="serial", fmu_dir=fmu_dir,
                  report=False)
    assert list(table["status"]) == ["ok", "ok"]
    assert [r[2] for r in _rows(tmp_path / "out")] == ["true", "false"]
    assert [j.overrides["controller.fuzzy"] for j in plan(load_spec(spec), fmu_dir).jobs] == \
        [True, False]


def test_a_refused_folder_is_not_left_locked(toy_dir, tmp_path):
    # Another seed is another sweep: refused, and the folder is free again for the right one.
    spec = {"samples": 1, "seed": 1, "base": {"stop_time": 0.5},
            "vary": {"plant.m[1]": "uniform(0.9, 1.1)"}}
    out, kw = tmp_path / "out", dict(executor="serial", fmu_dir=toy_dir, report=False)
    first = sweep(spec, out=out, **kw)
    with pytest.raises(SpecError, match="holds another sweep") as refused:
        sweep(spec, out=out, seed=2, **kw)
    _same(first, sweep(spec, out=out, **kw))           # resumed: every run was done
    (out / "sweep.json").write_text("{not json")
    with pytest.raises(SpecError, match="cannot read") as unreadable:
        sweep(spec, out=out, **kw)
    shutil.rmtree(out)
    _same(first, sweep(spec, out=out, **kw))
    assert refused.value and unreadable.value          # their frames stay alive until here


def test_default_workers_are_the_cores_this_process_may_use(toy_dir, monkeypatch):
    # A SLURM job or taskset allows 2 of the machine's 64 cores: 2 workers, not 64.
    module = sys.modules["cosim.sweeps.sweep"]            # cosim.sweep is the function
    seen, real = [], module.run_jobs

    def record(executor, jobs, ctx, workers, *rest):
        seen.append(workers)
        real("serial", jobs, ctx, workers, *rest)
    monkeypatch.setattr(module, "run_jobs", record)
    monkeypatch.setattr(os, "cpu_count", lambda: 64)
    monkeypatch.setattr(os, "sched_getaffinity", lambda pid: {0, 1}, raising=False)
    spec = {"base": {"stop_time": 0.1}, "vary": {"plant.m[1]": "grid([1.0, 1.1, 1.2])"}}
    assert len(sweep(spec, fmu_dir=toy_dir, report=False)) == 3
    monkeypatch.delattr(os, "sched_getaffinity")         # no affinity: os.cpu_count()
    sweep(spec, fmu_dir=toy_dir, report=False)
    sweep(spec, workers=1, fmu_dir=toy_dir, report=False)
    assert seen == [2, 3, 1]


# --- the command line: stop, kill, resume -----------------------------------------------------
def _command(spec, out, fmus, *extra):
    return [sys.executable, "-m", "cosim", "sweep", str(spec), "--out", str(out),
            "--fmu-dir", str(fmus), "--workers", "2", "--no-report", *extra]


def _rows(out: Path) -> list:
    """The rows of runs.csv as tuples of cells (the header left out)."""
    path = out / "runs.csv"
    with open(path, newline="") if path.exists() else io.StringIO() as f:
        return [tuple(r) for r in csv.reader(f)][1:]


def _wait_rows(out: Path, n: int, proc, timeout: float = 30.0) -> None:
    end = time.monotonic() + timeout
    while len(_rows(out)) < n:
        assert proc.poll() is None, "the sweep ended early"
        assert time.monotonic() < end, "no rows"
        time.sleep(0.02)


def test_stop_kill_and_resume(toy_dir, tmp_path):
    spec = _spec(tmp_path, """
        samples = 12
        [base]
        stop_time = 2.0
        [vary]
        "plant.m[1]" = "uniform(0.9, 1.1)"
    """)
    out, env = tmp_path / "out", {**os.environ, "PYTHONPATH": str(REPO)}
    cmd = _command(spec, out, toy_dir)
    # Ctrl-C (SIGINT to the process group): exit 130, the finished rows kept, how to resume.
    proc = subprocess.Popen(cmd, stderr=subprocess.PIPE, text=True, env=env,
                            start_new_session=True)
    try:
        _wait_rows(out, 2, proc)
        os.killpg(proc.pid, signal.SIGINT)
        _, err = proc.communicate(timeout=30)
    finally:
        _reap(proc)
    assert proc.returncode == 130, err
    assert "resume with: python -m cosim sweep" in err and str(out) in err
    first = _rows(out)
    assert 2 <= len(first) < 12
    # SIGKILL of the resumed sweep: its rows so far stay.
    proc = subprocess.Popen(cmd + ["--quiet"], env=env, start_new_session=True,
                            stderr=subprocess.DEVNULL)
    try:
        _wait_rows(out, len(first) + 1, proc)
        os.killpg(proc.pid, signal.SIGKILL)
        proc.wait(timeout=10)
    finally:
        _reap(proc)
    killed = _rows(out)
    assert killed[:len(first)] == first
    done = subprocess.run(cmd, capture_output=True, text=True, env=env, timeout=60)
    assert done.returncode == 0, done.stderr
    assert "resuming" in done.stderr and "12 runs: 12 ok" in done.stdout
    runs = sorted(int(row[0]) for row in _rows(out))
    assert runs == list(range(12))
    assert set(killed) <= set(_rows(out))


def test_ctrl_c_stops_the_runs_in_flight_at_their_next_step(toy_dir, tmp_path):
    # Runs of 2000 s (200 000 steps, much longer than the test may wait) in both workers:
    # Ctrl-C ends the sweep within seconds with no row (a run that had been let finish would
    # be one), and no process of it is left.
    import psutil
    spec = _spec(tmp_path, """
        samples = 4
        [base]
        stop_time = 2000.0
        step_size = 1e-2
        [vary]
        "plant.m[1]" = "uniform(0.9, 1.1)"
    """)
    out = tmp_path / "out"
    proc = subprocess.Popen(_command(spec, out, toy_dir), stderr=subprocess.PIPE, text=True,
                            env={**os.environ, "PYTHONPATH": str(REPO)},
                            start_new_session=True)
    try:
        sweeper, end = psutil.Process(proc.pid), time.monotonic() + 60
        while sum(bool(w.children()) for w in sweeper.children()) < 2:   # both runs forked
            assert proc.poll() is None and time.monotonic() < end, "no runs in flight"
            time.sleep(0.1)
        tree = sweeper.children(recursive=True)
        t0 = time.monotonic()
        os.killpg(proc.pid, signal.SIGINT)
        _, err = proc.communicate(timeout=60)
        stopped = time.monotonic() - t0
    finally:
        _reap(proc)
    assert proc.returncode == 130 and "0 of 4 runs done" in err, err
    assert stopped < 10 and _rows(out) == [], stopped
    end = time.monotonic() + 10
    while alive := [p for p in tree if p.is_running() and p.status() != psutil.STATUS_ZOMBIE]:
        assert time.monotonic() < end, f"left running: {alive}"
        time.sleep(0.1)


def _reap(proc) -> None:
    """Kill what is left of the process group we started (orphaned pool workers)."""
    try:
        os.killpg(proc.pid, signal.SIGKILL)
    except ProcessLookupError:
        pass
    proc.wait(timeout=10)


# --- Dask: a scheduler and two workers of our own; the FMUs travel as bytes -------------------
def test_dask_cluster_of_processes_gets_the_fmus_as_bytes(toy_dir, crash_fmu, tmp_path):
    fmus = tmp_path / "fmus"
    shutil.copytree(toy_dir, fmus)
    shutil.copy(crash_fmu, fmus)
    spec = _spec(tmp_path, f"""
        samples = 3
        [base]
        controller = ["fnn-bsmc", "{fmus / 'CrashPd.fmu'}"]
        stop_time = 2.0
        isolation = "none"
        [vary]
        "plant.m[1]" = "relative(0.1)"
        "controller.crash_time" = "grid([100, 0.3])"
    """)
    cache = tmp_path / "worker-tmp"
    cache.mkdir()
    env = {**os.environ, "PYTHONPATH": str(REPO), "TMPDIR": str(cache)}
    file = tmp_path / "scheduler.json"
    procs = [subprocess.Popen([sys.executable, "-m", "distributed.cli.dask_scheduler",
                               "--host", "127.0.0.1", "--port", "0", "--no-dashboard",
                               "--scheduler-file", str(file)], env=env,
                              stderr=subprocess.DEVNULL, start_new_session=True)]
    try:
        end = time.monotonic() + 30
        while not file.exists() or not file.read_text().strip():
            assert time.monotonic() < end
            time.sleep(0.05)
        address = json.loads(file.read_text())["address"]
        procs += [subprocess.Popen([sys.executable, "-m", "distributed.cli.dask_worker",
                                    address, "--nthreads", "1", "--nworkers", "1",
                                    "--no-dashboard", "--local-directory", str(cache)],
                                   env=env, stderr=subprocess.DEVNULL, start_new_session=True)
                  for _ in range(2)]
        out = tmp_path / "out"
        sweeper = subprocess.Popen(_command(spec, out, fmus, "--executor", "dask",
                                            "--scheduler", address, "--quiet"),
                                   env={**os.environ, "PYTHONPATH": str(REPO)},
                                   stderr=subprocess.PIPE, text=True, start_new_session=True)
        try:
            _wait_rows(out, 1, sweeper, timeout=60)
            shutil.rmtree(fmus)                   # after submission: only the bytes remain
            at_delete = len(_rows(out))
            _, err = sweeper.communicate(timeout=60)
        finally:
            _reap(sweeper)
        assert sweeper.returncode == 0, err
        assert at_delete < 12
        table = SweepTable.read_csv(out / "runs.csv")
        assert len(table) == 12
        for r in table.rows:
            want = "crashed" if r["controller.crash_time"] == 0.3 else "ok"
            assert r["status"] == want, r
        assert list(cache.glob(f"cosim-fmu-cache-{os.getuid()}/*/CrashPd.fmu"))
    finally:
        for proc in procs:
            _reap(proc)


def test_dask_a_run_that_kills_its_worker_is_crashed_after_one_retry(toy_dir, crash_fmu):
    # isolation "none": the FMU runs in the worker's helper process and SIGKILLs the helper's
    # parent, the Dask worker. Its nanny restarts it, the scheduler tries the run on one
    # other worker (allowed-failures = 1), then reports KilledWorker; the other run is ok.
    spec = {"base": {"controller": [str(crash_fmu)], "stop_time": 1.0, "isolation": "none"},
            "vary": {"controller.crash_time": "grid([0.3, 100])",
                     "controller.kill_parent": "grid([1])"}}
    table = sweep(spec, executor="dask", workers=2, fmu_dir=toy_dir, report=False)
    rows = {r["controller.crash_time"]: r for r in table.rows}
    assert rows[100.0]["status"] == "ok", rows[100.0]
    assert rows[0.3]["status"] == "crashed", rows[0.3]
    assert "KilledWorker" in rows[0.3]["message"] and "on 2 different workers" in \
        rows[0.3]["message"], rows[0.3]["message"]


@pytest.mark.skipif(not hasattr(os, "getuid"), reason="POSIX owners and modes")
def test_the_workers_fmu_cache_is_private_checked_and_pruned(toy_dir, tmp_path, monkeypatch):
    import stat

    from cosim.sweeps.dask_executor import CACHE_MAX_AGE_S, fmu_bundle, fmu_cache
    monkeypatch.setattr(tempfile, "tempdir", str(tmp_path))
    p = plan(load_spec({"vary": {"plant.m[1]": "grid([1.0])"}}), toy_dir)
    bundle = fmu_bundle(p.fmu_files, p.controllers)
    root, dest = tmp_path / f"cosim-fmu-cache-{os.getuid()}", fmu_cache(bundle)
    assert dest == root / bundle["hash"] and stat.S_IMODE(root.stat().st_mode) == 0o700
    assert {f.name: f.read_bytes() for f in dest.glob("*.fmu")} == bundle["files"]
    # A file changed behind .complete (a planted binary) is not trusted: written again.
    (dest / "FnnBsmcController.fmu").write_bytes(b"planted")
    assert fmu_cache(bundle) == dest
    assert (dest / "FnnBsmcController.fmu").read_bytes() == \
        bundle["files"]["FnnBsmcController.fmu"]
    # Copies unused for longer than CACHE_MAX_AGE_S go when another one is written.
    old, recent = root / ("0" * 64), root / ("1" * 64)
    for folder, age in ((old, CACHE_MAX_AGE_S + 60), (recent, CACHE_MAX_AGE_S - 60)):
        (folder / ".complete").parent.mkdir()
        (folder / ".complete").touch()
        os.utime(folder / ".complete", (time.time() - age,) * 2)
    assert fmu_cache({**bundle, "hash": "2" * 64}) == root / ("2" * 64)
    assert not old.exists() and recent.exists() and dest.exists()
    # A cache folder that others may write, or another user's, is not used.
    os.chmod(root, 0o777)
    for check in ("writable", "owner") if os.getuid() == 0 else ("writable",):
        if check == "owner":
            os.chmod(root, 0o700)
            os.chown(root, 4242, -1)
        private = fmu_cache(bundle)
        assert root not in private.parents and private.parent.stat().st_uid == os.getuid()
        assert stat.S_IMODE(private.parent.stat().st_mode) == 0o700
        assert (private / "FnnBsmcController.fmu").read_bytes() == \
            bundle["files"]["FnnBsmcController.fmu"]


def test_the_workers_fmu_cache_hashes_a_copy_once_per_process(toy_dir, tmp_path, monkeypatch):
    # A copy this process has hashed is used again without reading it while every file keeps
    # its inode, size and modification time; a file rewritten changes them and is hashed
    # (and replaced) again.
    from cosim.sweeps import dask_executor
    monkeypatch.setattr(tempfile, "tempdir", str(tmp_path))
    monkeypatch.setattr(dask_executor, "_verified", {})
    p = plan(load_spec({"vary": {"plant.m[1]": "grid([1.0])"}}), toy_dir)
    bundle = dask_executor.fmu_bundle(p.fmu_files, p.controllers)
    hashed = []
    intact = dask_executor._intact
    monkeypatch.setattr(dask_executor, "_intact",
                        lambda dest, b: hashed.append(dest) or intact(dest, b))
    dest = dask_executor.fmu_cache(bundle)
    assert hashed == [dest, dest]           # missing, then written and checked
    hashed.clear()
    for _ in range(3):
        assert dask_executor.fmu_cache(bundle) == dest
    assert hashed == []
    victim = dest / "FnnBsmcController.fmu"
    data = bytearray(victim.read_bytes())
    data[-1] ^= 0xFF                        # same size, another byte, a later time
    victim.write_bytes(bytes(data))
    os.utime(victim, ns=(victim.stat().st_atime_ns, victim.stat().st_mtime_ns + 10**9))
    assert dask_executor.fmu_cache(bundle) == dest
    assert hashed and hashed[0] == dest
    assert victim.read_bytes() == bundle["files"]["FnnBsmcController.fmu"]


def test_a_local_dask_cluster_leaves_no_extracted_fmus_behind(toy_dir, tmp_path):
    # Each helper extracts the FMUs into a folder of its own, removed when it exits as a
    # process should: its worker closes it before the worker thread (which its
    # PR_SET_PDEATHSIG is tied to) ends. Before, the helpers were SIGKILLed at the close and
    # their folders stayed. The FMUs' cache (cosim-fmu-cache-*) is meant to stay.
    spec = _spec(tmp_path, """
        samples = 4
        [base]
        stop_time = 0.5
        [vary]
        "plant.m[1]" = "relative(0.1)"
    """)
    tmp = tmp_path / "tmp"
    tmp.mkdir()
    done = subprocess.run(_command(spec, tmp_path / "out", toy_dir, "--executor", "dask",
                                   "--quiet"),
                          env={**os.environ, "PYTHONPATH": str(REPO), "TMPDIR": str(tmp)},
                          capture_output=True, text=True, timeout=180)
    assert done.returncode == 0, done.stderr
    assert set(SweepTable.read_csv(tmp_path / "out" / "runs.csv")["status"]) == {"ok"}
    assert sorted(f.name for f in tmp.glob("cosim_fmus_*")) == []
    assert list(tmp.glob(f"cosim-fmu-cache-{os.getuid()}/*/.complete"))


# --- bad specs: exit 2, one line, no run ------------------------------------------------------
def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


BAD = [
    ('samples = 2\n[vary]\n"plant.mm" = "uniform(1, 2)"', "plant.mm: unknown variable"),
    ('[vary]\n"pump.m[1]" = "grid([1, 2])"', "no instance named 'pump'"),
    ('samples = 2\n[vary]\n"plant.m[1]" = "lognormal(1, 2)"', "unknown distribution 'lognormal'"),
    ('samples = 2\n[vary]\n"plant.m[1]" = "uniform(2, 1)"', "lo > hi"),
    ('samples = 0\n[vary]\n"plant.m[1]" = "uniform(1, 2)"', "samples = 0"),
    ('samples = -3\n[vary]\n"plant.m[1]" = "uniform(1, 2)"', "samples = -3"),
    ('[vary]\n"plant.m[1]" = "uniform(1, 2)"', "samples is missing"),
    ('[vary]\n"plant.m[1]" = "grid([])"', "non-empty list"),
    ('[vary]\n"plant.m[1]" = "grid([\\"heavy\\"])"', "not a valid Real value"),
    ('[vary]\n"disturbance.scenario" = "grid([1.5])"', "not a valid Integer value"),
    ('[base]\nset = { "plant.nope" = 1 }', "[base] set: plant has no parameter 'nope'"),
    ('[base]\nset = { "controller.nope" = 1 }', "[base] set: controller.nope: no compared"),
    ('[base]\nset = { "pump.x" = 1 }', "[base] set: no instance named 'pump'"),
    ('[base]\nset = { "plant.m[1]" = "heavy" }', "[base] set: plant.m[1]='heavy' is not a valid"),
    ('[base]\nstop_time = -1', "stop_time"),
    ('[base]\nkase = 2', "unknown key 'kase' in [base]"),
    ('[vary]\n"plant.m[1]" = 3', "expected a distribution as a string"),
    ('samples = 2\n[vary]\n"plant.m[1]" = "relative(-0.1)"', "r >= 0"),
    ('samples = 2\n[vary]\n"plant.m[1]" = "normal(1, -1)"', "sigma >= 0"),
    ('samples = 2\n[vary]\n"plant.m[1]" = "uniform(1, x)"', "cannot read the arguments"),
    ('samples = 2\n[vary]\n"plant.m[1]" = "uniform(lo=1, hi=2)"', "takes its arguments in order"),
    ('[vary]\n"plant.m[1]" = "grid([1, 2)"', "is not of the form NAME(ARGUMENTS)"),
    ('[base]\ncontroller = ["bsmc", "missing.fmu"]', "controller FMU not found"),
    ('[base]\ncontroller = ["bsmc", "x/bsmc.fmu"]', "two controllers have one name"),
    ("samples = [", "not valid TOML"),
]


@pytest.mark.parametrize("text, message", BAD, ids=[m for _, m in BAD])
def test_bad_spec_exits_2_with_one_line_before_any_run(toy_dir, tmp_path, capsys, text,
                                                       message):
    out = tmp_path / "out"
    code = sweep_main([str(_spec(tmp_path, text)), "--out", str(out), "--fmu-dir",
                       str(toy_dir), "--executor", "serial"])
    err = capsys.readouterr().err
    assert code == 2 and message in err and len(err.strip().splitlines()) == 1, err
    assert not out.exists()


def test_values_the_fmus_refuse_scheduler_and_options_exit_2(fmu_dir, toy_dir, tmp_path,
                                                            capsys):
    def run(text, *args, fmus=toy_dir):
        code = sweep_main([str(_spec(tmp_path, text)), "--out", str(tmp_path / "o"),
                           "--fmu-dir", str(fmus), *args])
        err = capsys.readouterr().err
        assert code == 0 or len(err.strip().splitlines()) == 1, err
        return code, err

    code, err = run('samples = 2\n[vary]\n"plant.m[1]" = "uniform(-2, -1)"', "--executor",
                    "serial", fmus=fmu_dir)
    assert code == 2 and "refused by the FMUs" in err and "m[1]=" in err
    assert not (tmp_path / "o").exists()
    port = _free_port()
    code, err = run("", "--executor", "dask", "--scheduler", f"tcp://127.0.0.1:{port}")
    assert code == 2 and f"cannot reach the dask scheduler at tcp://127.0.0.1:{port}" in err
    for args, text in ((["--workers", "0"], "--workers"), (["--executor", "gpu"], "gpu"),
                       (["--scheduler", "tcp://x:1"], "dask executor"),
                       (["--samples", "0"], "--samples")):
        code, err = run("", *args)
        assert code == 2 and text in err, err
    # A folder that holds another sweep is not resumed.
    assert run("[vary]\n\"plant.m[1]\" = \"grid([1])\"", "--executor", "serial",
               "--no-report", "--quiet")[0] == 0
    code, err = run("[vary]\n\"plant.m[1]\" = \"grid([2])\"", "--executor", "serial")
    assert code == 2 and "holds another sweep" in err


@pytest.mark.skipif(not hasattr(os, "getuid"), reason="POSIX owners")
def test_the_extracted_fmus_of_a_process_that_is_gone_are_removed(tmp_path, monkeypatch):
    """A process killed by a signal skips its atexit cleanup; its extraction root (named by
    its pid) is removed by the next process that extracts, and by the pool after its workers
    ended. Roots of live processes and other folders stay."""
    from cosim.engine import fmi2_instance
    monkeypatch.setattr(tempfile, "tempdir", str(tmp_path))
    gone = subprocess.Popen([sys.executable, "-c", "pass"])
    gone.wait()
    dead = tmp_path / f"cosim_fmus_{gone.pid}_abc"
    live = tmp_path / f"cosim_fmus_{os.getppid()}_def"
    mine = tmp_path / f"cosim_fmus_{os.getpid()}_ghi"
    other = tmp_path / "cosim_fmus_notapid"
    for folder in (dead, live, mine, other):
        (folder / "x").mkdir(parents=True)
    assert fmi2_instance.remove_orphaned_extractions() == 1
    assert not dead.exists() and live.exists() and mine.exists() and other.exists()


def test_a_process_pool_sweep_leaves_no_extracted_fmus_behind(toy_dir, tmp_path, monkeypatch):
    """pebble ends its workers with SIGTERM (no atexit): the sweep removes their roots."""
    spec = {"base": {"stop_time": 0.05}, "vary": {"plant.m[1]": "grid([1.0, 1.1])"}}
    monkeypatch.setenv("TMPDIR", str(tmp_path))
    monkeypatch.setattr(tempfile, "tempdir", str(tmp_path))
    table = sweep(spec, executor="processes", workers=2, fmu_dir=toy_dir, report=False,
                  out=tmp_path / "out")
    assert [r["status"] for r in table.rows] == ["ok", "ok"]
    # only this process's own root (its pre-flight reads the FMUs; atexit removes it) stays
    left = [f.name for f in tmp_path.glob("cosim_fmus_*")]
    assert all(name.startswith(f"cosim_fmus_{os.getpid()}_") for name in left), left
