"""cosim.testing, the pytest plugin for users' own checks (docs/testing.md).

The assertion helpers are checked on synthetic Results, whose errors are known exactly: a
violation raises with the metric, joint, value, time, window and limit, and a pass does not.
The run cache is checked with a stand-in for cosim.run. Pytest runs in child processes check
what a user sees: examples/test_my_controller.py passes as a user runs it (the plugin builds the
FMUs itself), a failing user test shows the helper's message, and missing FMUs give one line.
"""

from __future__ import annotations

import functools
import os
import re
import subprocess
import sys
from importlib.metadata import entry_points
from pathlib import Path

import numpy as np
import pytest

import cosim
from cosim.engine.errors import ConfigurationError, CosimError
from cosim.engine.results import Result
from cosim.testing import (Runner, assert_max_abs, assert_ok, assert_peak_torque,
                           assert_settles, assert_tracking, check_fmu_dir, find_build_script,
                           window_mask)

REPO = Path(__file__).resolve().parents[1]
EXAMPLE = REPO / "examples" / "test_my_controller.py"


def synthetic(errors=None, tau=None, stop=8.0, h=0.1, status="ok", metrics=None,
              t_grasp: float | None = 2.0) -> Result:
    """A run of the robot's columns: q_ref = sin(t), q = q_ref + 0.0005 rad + errors[joint](t)
    (a function of the time array), tau = 1 N m + tau[joint](t)."""
    t = np.round(np.arange(0.0, stop + h / 2, h), 9)
    columns, data = ["time"], [t]
    for name, base, extra in (("trajectory.q_ref", None, None), ("plant.q", 0.0005, errors),
                              ("controller.tau", 1.0, tau)):
        for j in (1, 2, 3, 4):
            values = np.sin(t) if base is None else np.full_like(t, base)
            if name == "plant.q":
                values = values + np.sin(t)
            if extra and j in extra:
                values = values + extra[j](t)
            columns.append(f"{name}[{j}]")
            data.append(values)
    result = Result(columns, np.column_stack(data), status, metrics=metrics)
    result.info = {} if t_grasp is None else {"t_grasp": t_grasp}
    return result


def spike(at: float, value: float):
    return lambda t: np.where(np.isclose(t, at), value, 0.0)


SPIKED = {2: spike(5.3, 0.012 - 0.0005)}     # |e| of joint 2 is 0.0120 rad at t = 5.3 s


def raises(match: str | None = None):
    return pytest.raises(AssertionError, match=match)


# --- assert_tracking: the message, windows, tolerances per joint -------------------------------

def test_violation_names_metric_joint_value_time_window_and_limit():
    with raises() as info:
        assert_tracking(synthetic(SPIKED), max_abs_error=0.01, window="carry")
    assert str(info.value) == ("carry-phase max |e| of joint 2 was 0.0120 rad at t = 5.300 s "
                               "(window 2.000–8.000 s), limit 0.0100 rad")


def test_within_the_limit_passes():
    assert_tracking(synthetic(SPIKED), max_abs_error=0.0121, window="carry")
    assert_tracking(synthetic(SPIKED), max_abs_error=0.012)    # the limit itself is allowed


@pytest.mark.parametrize("window, fails", [
    (None, True), ("all", True), ((2.0, None), True), ((5.3, 5.3), True),   # both ends count
    ((6.0, None), False), ((None, 5.2), False), ("approach", False)])
def test_windows_by_time(window, fails):
    result = synthetic(SPIKED)
    if fails:
        with raises(r"max \|e\| of joint 2 was 0\.0120 rad at t = 5\.300 s"):
            assert_tracking(result, 0.01, window=window)
    else:
        assert_tracking(result, 0.01, window=window)


def test_explicit_window_and_label_in_the_message():
    with raises(r"^my check max \|e\| of joint 2 .* \(window 4\.000–6\.500 s\), limit") as info:
        assert_tracking(synthetic(SPIKED), 0.01, window=(4.0, 6.5), label="my check")
    with raises(r"^max \|e\| of joint 2 .* \(window 4\.000–6\.500 s\)"):
        assert_tracking(synthetic(SPIKED), 0.01, window=(4.0, 6.5))
    assert "\n" not in str(info.value)


@pytest.mark.parametrize("limit, joints", [
    ((0.001, 0.013, 0.001, 0.001), None), ((0.001, None, 0.001, 0.001), None),
    ({1: 0.001, 3: 0.001}, None), (0.001, (1, 3, 4)), ({2: 0.02, 4: 0.001}, (2,))])
def test_tolerances_by_joint_that_pass(limit, joints):
    assert_tracking(synthetic(SPIKED), limit, joints=joints)


@pytest.mark.parametrize("limit, joints", [
    ((0.001, 0.01, None, None), None), ({2: 0.01}, None), (0.01, (2,)),
    ({1: 0.001, 2: 0.01, 3: 1.0}, None)])
def test_tolerances_by_joint_that_fail(limit, joints):
    with raises(r"^max \|e\| of joint 2 was 0\.0120 rad .* limit 0\.0100 rad$"):
        assert_tracking(synthetic(SPIKED), limit, joints=joints)


def test_every_failing_joint_has_its_own_line_in_joint_order():
    result = synthetic({4: spike(1.0, 0.05), 1: spike(7.0, -0.03)})
    with raises() as info:
        assert_tracking(result, 0.01)
    lines = str(info.value).splitlines()
    assert [line.split(" was ")[0] for line in lines] == ["max |e| of joint 1",
                                                          "max |e| of joint 4"]
    assert "0.0295 rad at t = 7.000 s" in lines[0] and "at t = 1.000 s" in lines[1]


def test_close_value_and_limit_get_the_digits_that_tell_them_apart():
    with raises(r"was 0\.01004 rad at t = 5\.300 s .* limit 0\.01000 rad"):
        assert_tracking(synthetic({2: spike(5.3, 0.01004 - 0.0005)}), 0.01)


def test_a_value_that_is_not_finite_fails_at_its_time():
    with raises(r"joint 3 was nan rad at t = 4\.000 s"):
        assert_tracking(synthetic({3: spike(4.0, np.nan)}), 0.01)


@pytest.mark.parametrize("limit, joints, match", [
    ((0.01, 0.01, 0.01), None, "4 values"), (-0.01, None, "finite value >= 0"),
    (float("nan"), None, "finite value >= 0"), ((None,) * 4, None, "at least one"),
    (0.01, (5,), r"joint\(s\) \[5\]"), ({1: 0.01}, (1, 2), r"joint\(s\) \[2\]"),
    ({0: 0.01}, None, r"joint\(s\) \[0\]")])
def test_bad_tolerances_are_refused(limit, joints, match):
    with pytest.raises(ValueError, match=match):
        assert_tracking(synthetic(), limit, joints=joints)


@pytest.mark.parametrize("window, error, match", [
    ("carry", ValueError, "needs the grasp time"), ("later", ValueError, "is not 'all'"),
    ((1.0, 2.0, 3.0), ValueError, "pair"), ((3.0, 2.0), ValueError, "ends before it starts"),
    ((9.0, 10.0), AssertionError, r"no sample of the run \(t = 0\.000–8\.000 s\) lies in the "
                                  r"window 9\.000–10\.000 s")])
def test_bad_or_empty_windows(window, error, match):
    with pytest.raises(error, match=match):
        assert_tracking(synthetic(t_grasp=None), 0.01, window=window)


def test_a_window_after_a_short_run_holds_no_sample():
    with raises(r"no sample of the run \(t = 0\.000–1\.500 s\) lies in the window "
                r"2\.000–end s$"):
        assert_tracking(synthetic(stop=1.5), 0.01, window="carry")


def test_window_mask_is_public():
    mask = window_mask(synthetic(), "carry")
    assert mask.sum() == 61 and mask[20] and not mask[19]


# --- failed runs, what ran ------------------------------------------------------------------------

FAILED = "controller.doStep failed at t=0.512 s: boom"
WHAT_RAN = {"case": 2, "controller": "bsmc", "overrides": {"plant.m[1]": 1.2}}


def test_assert_ok():
    assert_ok(synthetic())
    with raises(f"^the co-simulation failed: {FAILED}; run: case 2, controller bsmc, "
                r"plant\.m\[1\]=1\.2$"):
        assert_ok(synthetic(status=FAILED, metrics=WHAT_RAN))


@pytest.mark.parametrize("check, what", [
    (lambda r: assert_tracking(r, 1.0), "the tracking"),
    (lambda r: assert_settles(r, within=0.5), "the settling"),
    (lambda r: assert_peak_torque(r, 100.0), "the torque"),
    (lambda r: assert_max_abs(r, "plant.q[1]", 100.0), "plant.q[1]")])
def test_a_failed_run_is_reported_not_checked(check, what):
    with raises(re.escape(f"the co-simulation failed, so {what} was not checked: {FAILED}")):
        check(synthetic(status=FAILED))


def test_the_message_says_what_ran():
    with raises(r"limit 0\.0100 rad; run: case 2, controller bsmc, plant\.m\[1\]=1\.2$"):
        assert_tracking(synthetic(SPIKED, metrics=WHAT_RAN), 0.01)


# --- assert_peak_torque, assert_max_abs, assert_settles --------------------------------------

def test_peak_torque():
    result = synthetic(tau={3: spike(0.1, -13.0)})
    assert_peak_torque(result, 12.0, window=(1.0, None))
    assert_peak_torque(result, (20, 20, 12.0, 20), window=(0.2, None))
    with raises(r"^peak \|tau\| of joint 3 was 12\.0 N m at t = 0\.100 s \(window "
                r"0\.000–8\.000 s\), limit 10\.0 N m$"):
        assert_peak_torque(result, 10.0)


def test_max_abs_of_any_column():
    result = synthetic(tau={1: spike(3.0, 4.0)})
    assert_max_abs(result, "controller.tau[2]", 1.0, unit="N m")
    with raises(r"^max \|controller\.tau\[1\]\| was 5\.00 N m at t = 3\.000 s"):
        assert_max_abs(result, "controller.tau[{}]", 2.0, unit="N m")
    with raises(r"^carry-phase max \|plant\.q\[3\]\| was 0\.999 at t = 7\.900 s"):
        assert_max_abs(result, "plant.q[{}]", {3: 0.5}, window="carry")


def settling(value_until: float, h: float = 0.01) -> Result:
    """|e| of joint 1 is 0.1 (1 - t/s) rad before ``value_until`` [s], 0.0005 rad after."""
    return synthetic({1: lambda t: np.where(t < value_until - 1e-9, 0.0995 - 0.1 * t, 0.0)},
                     h=h)


def test_settles():
    assert_settles(settling(0.5), within=0.5)
    assert_settles(settling(0.5), within=(0.5, 0.0, 0.0, 0.0), band=(0.05, 0.001, 0.001, 0.001))
    assert_settles(settling(0.5), within={2: 0.0})      # joint 1 not checked
    with raises(r"^approach-phase \|e\| of joint 1 did not settle within 0\.300 s \(window "
                r"0\.000–2\.000 s\): it was 0\.0700 rad at t = 0\.300 s, band 0\.00500 rad; it "
                r"settles at t = 0\.500 s$"):
        assert_settles(settling(0.5), within=0.3)


def test_settles_in_an_explicit_window_and_never():
    with raises(r"within 1\.00 s \(window 0\.000–8\.000 s\).* it does not settle in the window"):
        assert_settles(settling(99.0), within=1.0, window=None)
    assert_settles(settling(3.0), within=0.5, window=(3.0, 8.0))


# --- the run cache -----------------------------------------------------------------------------

def fake_run(calls: list, fail: Exception | None = None):
    """A stand-in for cosim.run with its signature: records the call, returns a new Result."""
    def run(**options):
        calls.append(options)
        if fail is not None:
            raise fail
        return synthetic()
    return functools.wraps(cosim.run)(run)


def test_one_run_per_distinct_options(tmp_path):
    calls = []
    runner = Runner(tmp_path, run=fake_run(calls))
    first = runner(case=2, overrides={"plant.m[1]": 1.2, "plant.m[2]": 1.0})
    assert runner(overrides={"plant.m[2]": 1.0, "plant.m[1]": 1.2}) is first   # defaults, order
    assert runner(case=2, overrides={"plant.m[1]": 1.2, "plant.m[2]": 1.0},
                  stop_time=8) is first                                        # 8 == 8.0
    assert len(calls) == 1 and calls[0]["fmu_dir"] == tmp_path
    assert runner(case=2, overrides={"plant.m[1]": 1.3, "plant.m[2]": 1.0}) is not first
    assert runner(controller="my.fmu") is runner(controller=Path.cwd() / "my.fmu")
    assert runner(controller="bsmc") is not runner()
    assert runner(stop_time=np.float64(3.0)) is runner(stop_time=3.0)
    assert len(calls) == 6


def test_a_failed_run_gives_its_partial_result_and_a_bad_option_raises(tmp_path):
    error = CosimError("controller", "doStep", 0.5, "boom")
    error.result = synthetic(status="controller.doStep failed at t=0.5 s: boom")
    assert Runner(tmp_path, run=fake_run([], fail=error))(case=1) is error.result
    calls = []
    runner = Runner(tmp_path, run=fake_run(calls, fail=ConfigurationError("bad case")))
    for _ in range(2):
        with pytest.raises(ConfigurationError, match="bad case"):
            runner(case=3)
    assert len(calls) == 2                  # an exception is not cached
    with pytest.raises(TypeError, match="stoptime"):
        runner(stoptime=3.0)
    with pytest.raises(TypeError, match="unhashable"):
        runner(overrides={"plant.m[1]": {1.2}})


def test_where_the_fmus_come_from(tmp_path):
    assert find_build_script(tmp_path, REPO / "cosim") == REPO / "build_fmus.py"
    assert find_build_script(tmp_path) is None
    with pytest.raises(FileNotFoundError, match="lacks DualArmRobot.fmu, TrajectoryGenerator"):
        check_fmu_dir(tmp_path)


def test_registered_as_a_pytest_plugin_that_imports_little():
    assert [e.value for e in entry_points(group="pytest11") if e.name == "cosim"] == \
        ["cosim.testing"]
    code = ("import sys, cosim; before = set(sys.modules); import cosim.testing; "
            "print(sorted(m for m in set(sys.modules) - before if m.split('.')[0] in "
            "('fmpy', 'matplotlib', 'scipy', 'pythonfmu', 'libcosimpy')))")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                         timeout=120)
    assert out.returncode == 0 and out.stdout.strip() == "[]", out.stderr


# --- pytest in a child process, as a user runs it ----------------------------------------------

def pytest_child(args: list, cwd: Path, tmp_path: Path, **env: str):
    """``pytest ARGS`` in ``cwd`` without COSIM_* or PYTEST_ADDOPTS from this environment; its
    own basetemp, so that it cannot rotate this session's temporary folders away."""
    script = Path(sys.executable).with_name("pytest")
    command = [str(script)] if script.is_file() else [sys.executable, "-m", "pytest"]
    clean = {k: v for k, v in os.environ.items()
             if not k.startswith("COSIM_") and k != "PYTEST_ADDOPTS"}
    return subprocess.run(command + ["-p", "no:cacheprovider", "--basetemp",
                                     str(tmp_path / "basetemp"), *args],
                          capture_output=True, text=True, cwd=cwd, timeout=600,
                          env={**clean, **env})


def test_the_example_passes_as_a_user_runs_it(tmp_path):
    """`pytest examples/test_my_controller.py` in the checkout: the plugin builds the FMUs."""
    proc = pytest_child([str(EXAMPLE.relative_to(REPO)), "-q"], REPO, tmp_path)
    assert proc.returncode == 0, proc.stdout[-3000:] + proc.stderr[-2000:]
    assert "4 passed" in proc.stdout
    assert list((tmp_path / "basetemp").glob("cosim_fmus*/DualArmRobot.fmu"))


USER_TESTS = '''
from cosim.testing import assert_tracking

def test_tight(cosim_run):
    result = cosim_run(case=2, stop_time=2.5)
    assert_tracking(result, max_abs_error={2: 0.001}, window="carry")

def test_controller(cosim_controller):
    pass

def test_unused():
    pass
'''


def test_a_failing_user_test_shows_the_message(fmu_dir, tmp_path):
    (tmp_path / "user").mkdir()
    (tmp_path / "user" / "test_user.py").write_text(USER_TESTS)
    proc = pytest_child(["-q", "--cosim-fmu-dir", str(fmu_dir)], tmp_path / "user", tmp_path)
    assert proc.returncode == 1, proc.stdout + proc.stderr
    assert "1 failed, 2 passed" in proc.stdout, proc.stdout
    pattern = (r"E +AssertionError: carry-phase max \|e\| of joint 2 was 0\.00\d+ rad at "
               r"t = 2\.\d{3} s \(window 2\.000–2\.500 s\), limit 0\.00100 rad; run: case 2, "
               r"controller fnn-bsmc\n")
    assert re.search(pattern, proc.stdout), proc.stdout


def test_missing_fmus_and_controller_are_one_line_each(tmp_path):
    (tmp_path / "user").mkdir()
    (tmp_path / "user" / "test_user.py").write_text(USER_TESTS)
    proc = pytest_child(["-q", "--cosim-controller", "nowhere.fmu"], tmp_path / "user",
                        tmp_path, COSIM_FMU_DIR=str(tmp_path))
    assert proc.returncode == 1, proc.stdout + proc.stderr
    assert "1 passed, 2 errors" in proc.stdout, proc.stdout
    lines = proc.stdout.splitlines()
    assert (f"cosim.testing: {tmp_path} lacks DualArmRobot.fmu, TrajectoryGenerator.fmu, "
            f"BsmcController.fmu, FnnBsmcController.fmu, DisturbanceSource.fmu (from "
            f"--cosim-fmu-dir/COSIM_FMU_DIR); pass --cosim-fmu-dir DIR") in proc.stdout
    assert (f"cosim.testing: --cosim-controller/COSIM_CONTROLLER: no such file "
            f"{tmp_path / 'user' / 'nowhere.fmu'} (give an FMU or one of fnn-bsmc, "
            f"bsmc)") in lines
    assert "During handling" not in proc.stdout and "Traceback" not in proc.stdout
    assert not list((tmp_path / "basetemp").glob("cosim_fmus*"))    # nothing was built
