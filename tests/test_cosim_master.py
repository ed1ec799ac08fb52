"""The master on test-double FMUs with known answers: system checks, both algorithms' sampling,
failures, CSV round trip. No robot physics involved."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest


from cosim import CosimError, Result  # noqa: E402
from cosim.engine.master import simulate  # noqa: E402
from cosim.engine.system import (ConfigurationError, Connection, Instance, System,  # noqa: E402
                          check_system)

H = 1e-3


def chain(doubles, order=("src", "int"), **params):
    return System((Instance("src", doubles["clock"], {}),
                   Instance("int", doubles["integrator"], params)),
                  (Connection("src", "y", "int", "u"),), order)


# --- system checks ----------------------------------------------------------------------------
@pytest.mark.parametrize("conn, message", [
    (Connection("src", "y", "int", "v"), "int has no input 'v' (DblIntegrator.fmu)"),
    (Connection("src", "z", "int", "u"), "src has no output 'z' (DblClock.fmu)"),
    (Connection("src", "y", "int", "x"), "int.x is an output, not an input"),
    (Connection("nope", "y", "int", "u"), "no instance named 'nope'"),
])
def test_bad_connection_is_named(doubles, conn, message):
    system = System(chain(doubles).instances, (conn,), ("src", "int"))
    with pytest.raises(ConfigurationError, match=message.replace("(", r"\(").replace(")", r"\)")):
        check_system(system)


def test_bad_parameter_and_order_are_named(doubles):
    with pytest.raises(ConfigurationError, match=r"int has no parameter 'gain'"):
        check_system(chain(doubles, gain=2.0))
    system = System((Instance("src", doubles["clock"], {"gain": "abc"}),), (), ("src",))
    with pytest.raises(ConfigurationError, match=r"src.gain='abc' is not a valid Real"):
        check_system(system)
    with pytest.raises(ConfigurationError, match="not a permutation"):
        check_system(chain(doubles, order=("src",)))
    with pytest.raises(ConfigurationError, match="FMU not found"):
        check_system(System((Instance("a", Path("/nonexistent/X.fmu"), {}),), (), ("a",)))


def test_system_round_trips_through_dict(doubles):
    system = chain(doubles)
    assert System.from_dict(system.to_dict()) == system


@pytest.mark.parametrize("stop, step, message", [
    (0.0, H, "stop_time"), (1.0, 0.0, "step_size"), (1.0, float("nan"), "step_size"),
    (1.0005, H, "whole number of steps"), (float("inf"), H, "stop_time")])
def test_bad_run_options(doubles, stop, step, message):
    with pytest.raises(ConfigurationError, match=message):
        simulate(chain(doubles), stop, step)


# --- sampling of both algorithms ---------------------------------------------------------------
def test_gauss_seidel_source_first_gives_fresh_value(doubles):
    """Source stepped first: the consumer's input over [t_k, t_k+h) is y(t_k+1) = t_k + h."""
    r = simulate(chain(doubles, order=("src", "int")), 0.05, H, "gauss-seidel")
    n = 50
    t = np.array([k * H for k in range(n + 1)])
    y = np.array([0.0] + [k * H + H for k in range(n)])  # the float the source computes
    assert len(r) == n + 1 and np.array_equal(r.time, t)
    assert np.array_equal(r["src.y"], y)
    assert np.array_equal(r["int.u_used"][1:], y[1:])
    x = [0.0]
    for k in range(n):
        x.append(x[-1] + (k * H + H) * H)
    assert np.array_equal(r["int.x"], np.array(x))


@pytest.mark.parametrize("algorithm, order", [("jacobi", ("src", "int")),
                                              ("jacobi", ("int", "src")),
                                              ("gauss-seidel", ("int", "src"))])
def test_one_step_delay(doubles, algorithm, order):
    """Jacobi (either order) and Gauss-Seidel with the consumer first: input = y(t_k) = t_k."""
    r = simulate(chain(doubles, order=order), 0.05, H, algorithm)
    y = np.array([0.0] + [k * H + H for k in range(50)])
    assert np.array_equal(r["int.u_used"][1:], y[:-1])
    x = [0.0]
    for k in range(50):
        x.append(x[-1] + y[k] * H)
    assert np.array_equal(r["int.x"], np.array(x))


def test_libcosim_clock(doubles):
    r = simulate(chain(doubles), 0.01, H, clock="libcosim")
    assert r.time.tolist() == [k * 1_000_000 / 1e9 for k in range(11)]


# --- failures ----------------------------------------------------------------------------------
def failing(doubles, mode, fail_time=0.0123):
    return System((Instance("src", doubles["clock"], {}),
                   Instance("bad", doubles["failer"], {"fail_time": fail_time, "mode": mode})),
                  (Connection("src", "y", "bad", "u"),), ("src", "bad"))


@pytest.mark.parametrize("mode, reason", [(1, "non-finite output y = nan"),
                                          (2, "status 2")])
def test_failure_names_instance_call_time_and_keeps_rows(doubles, mode, reason):
    # mode 0 (a Python exception inside the FMU) runs in a subprocess in test_cosim_cli.py
    with pytest.raises(CosimError) as info:
        simulate(failing(doubles, mode), 1.0, H)
    err = info.value
    assert str(err).startswith("bad.doStep failed at t=0.013 s: ")
    assert reason in err.reason
    assert (err.instance, err.call) == ("bad", "doStep")
    assert len(err.result) == 14 and err.result.time[-1] == 13 * H
    assert np.all(np.isfinite(err.result.data))
    # the instances were freed: the same FMUs run again in this process
    assert simulate(failing(doubles, 1, fail_time=5.0), 0.01, H).ok


# --- results ----------------------------------------------------------------------------------
def test_csv_round_trip_is_exact(tmp_path):
    rng = np.random.default_rng(1)
    data = np.column_stack([np.arange(100) * H, rng.standard_normal((100, 3)) * 10.0 ** rng.integers(-300, 300, (100, 3))])
    data[5, 2] = np.nextafter(1.0, 2.0)
    r = Result(["time", "a.x[1]", "a.x[2]", "b.y"], data)
    back = Result.read_csv(r.write_csv(tmp_path / "r.csv"))
    assert back.columns == r.columns
    assert back.data.tobytes() == r.data.tobytes()


def test_result_access(doubles):
    r = simulate(chain(doubles), 0.01, H)
    assert r.columns == ("time", "src.y", "int.x", "int.u_used")
    assert isinstance(r["int.x"], np.ndarray) and r["int.x"].shape == (11,)
    with pytest.raises(KeyError, match="no column"):
        r["int.nope"]
