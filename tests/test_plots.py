"""The figures: each one written, titled with case, controller, algorithm and status (a failed
run's with where it stopped), and the drawing helpers (envelope, moving average) against
plain loops. ``synthetic_result`` (also used by tests/test_report.py) is a 3 s run with every
column the plots read and the metrics the API adds."""

from __future__ import annotations

import numpy as np
import pytest
from matplotlib.figure import Figure

from cosim.robot import system as robot
from cosim.robot import plots
from cosim.engine.results import Result, run_metrics

RUN_FILES = ["tracking.png", "errors.png", "torques.png", "disturbance.png", "path.png"]
COMPARE_FILES = ["compare_tracking.png", "compare_errors.png", "compare_torques.png",
                 "compare_path.png", "disturbance.png"]


def synthetic_result(controller="fnn-bsmc", stop=3.0, error=0.01, status="ok", wall=0.5,
                     h=1e-3) -> Result:
    """A run of the robot's columns: q_ref sines, e = error * decaying + carry wobble, a
    chattering torque; metrics as cosim.robot.api adds them (robot metrics, case, controller)."""
    t = np.arange(round(stop / h) + 1) * h
    columns, values = ["time"], [t]
    for j in robot.JOINTS:
        q_ref = np.sin(t + j)
        e = error * np.exp(-5 * t) + 0.1 * error * np.sin(3 * t + j) * (t >= 2.0)
        tau = np.cos(t * j) + np.where(np.arange(t.size) % 2 == 0, 1.0, -1.0)
        for name, col in ((robot.Q, q_ref + e), (robot.Q_REF, q_ref), (robot.TAU, tau),
                          (robot.TAU_DIST, 0.5 * np.sin(t * j))):
            columns.append(name.format(j))
            values.append(col)
    extra = {robot.LOAD_MASS: np.where(t < 1.0, 0.5, 1.0), robot.XY[0]: np.cos(t),
             robot.XY[1]: np.sin(t), robot.XY_REF[0]: np.cos(t), robot.XY_REF[1]: np.sin(t),
             robot.SLIP[0]: 1 + t, robot.SLIP[1]: 2 + t}
    columns += list(extra)
    values += list(extra.values())
    r = Result(columns, np.column_stack(values), status=status, wall_time_s=wall)
    r.metrics = run_metrics(r)
    r.metrics.update(robot.tracking_metrics(r, 2.0))
    r.metrics.update(algorithm="gauss-seidel", step_size=h, stop_time=stop, clock="step-count",
                     engine="fmpy", case=2, controller=controller,
                     overrides={"plant.m[1]": "1.2"})
    r.info = {"t_grasp": 2.0}
    return r


def failed_result(stop=0.512) -> Result:
    return synthetic_result("bsmc", stop=stop,
                            status=f"controller.doStep failed at t={stop} s: deliberate")


@pytest.fixture
def titles(monkeypatch) -> dict:
    """{file name: suptitle} of every figure saved while the test runs."""
    seen = {}
    save = Figure.savefig

    def spy(fig, path, *args, **kwargs):
        seen[str(path).rsplit("/", 1)[-1]] = fig._suptitle.get_text() if fig._suptitle else ""
        return save(fig, path, *args, **kwargs)
    monkeypatch.setattr(Figure, "savefig", spy)
    return seen


def test_run_plots_written_and_titled(tmp_path, titles):
    made = plots.write_run_plots(synthetic_result(), tmp_path, (0.0, 0.6))
    assert [p.name for p in made] == RUN_FILES
    for p in made:
        assert p.is_file() and p.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
        assert "Case 2 · fnn-bsmc · gauss-seidel · ok" in titles[p.name], titles[p.name]


def test_failed_run_title_says_where_it_stopped(tmp_path, titles):
    made = plots.write_run_plots(failed_result(), tmp_path, None)
    assert [p.name for p in made] == RUN_FILES       # the carry row says it has no samples
    for p in made:
        assert titles[p.name].endswith("Case 2 · bsmc · gauss-seidel · failed at t = 0.512 s")


def test_compare_plots_written_and_titled(tmp_path, titles):
    runs = {"fnn-bsmc": synthetic_result(), "bsmc": failed_result(2.6)}
    made = plots.write_compare_plots(runs, tmp_path, (0.0, 0.6))
    assert [p.name for p in made] == COMPARE_FILES
    for p in made:
        title = titles[p.name]
        assert "Case 2 · fnn-bsmc vs bsmc · gauss-seidel" in title, title
        assert "fnn-bsmc ok, bsmc failed at t = 2.600 s" in title, title


def test_a_result_without_the_robot_columns_draws_nothing(tmp_path):
    r = Result(["time", "clock.t"], np.column_stack([np.arange(5.0), np.arange(5.0)]))
    assert plots.write_run_plots(r, tmp_path) == []
    assert plots.write_compare_plots({"a": r}, tmp_path) == []


def test_envelope_keeps_every_bucket_min_and_max_in_time_order():
    rng = np.random.default_rng(3)
    t = np.arange(10_007) * 1e-3
    y = rng.normal(size=t.size)
    te, ye = plots.envelope(t, y, buckets=100)
    assert len(te) <= 2 * 100 + 2 and np.all(np.diff(te) >= 0)
    size = -(-t.size // 100)
    for start in range(0, t.size, size):
        chunk = y[start:start + size]
        inside = (te >= t[start]) & (te <= t[min(start + size, t.size) - 1])
        assert chunk.min() in ye[inside] and chunk.max() in ye[inside]
    assert ye.max() == y.max() and ye.min() == y.min()
    short_t, short_y = plots.envelope(t[:150], y[:150], buckets=100)
    assert np.array_equal(short_y, y[:150])          # too few samples: drawn as they are


def test_moving_average_against_a_loop():
    y = np.random.default_rng(4).normal(size=57)
    n = 6
    expected = []
    for i in range(len(y)):
        window = [y[k] for k in range(i - n // 2, i - n // 2 + n) if 0 <= k < len(y)]
        expected.append(sum(window) / len(window))
    assert plots.moving_average(y, n) == pytest.approx(expected, rel=1e-12)


@pytest.mark.slow
def test_plots_of_a_real_cosimulation(fmu_dir, tmp_path, titles):
    """cosim.run with out=: the API draws every figure of a real Case 2 run past the grasp."""
    import cosim

    r = cosim.run(case=2, controller="bsmc", stop_time=2.2, fmu_dir=fmu_dir, out=tmp_path)
    for name in RUN_FILES:
        assert (tmp_path / name).is_file(), name
        assert titles[name].endswith("Case 2 · bsmc · gauss-seidel · ok"), titles[name]
    assert r.metrics["max_abs_error_carry"][0] is not None
