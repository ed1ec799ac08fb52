"""Metrics against closed-form values on synthetic signals."""

import math

import numpy as np
import pytest

from dualarm.metrics import settling_time, tracking_metrics, window_max_abs_error

H = 1e-3
TIME = np.arange(0, 4001) * H          # 0 .. 4 s


def _signals():
    """Joint i error = a_i exp(-t / T_i): settling when a exp(-t/T) = band."""
    a = np.array([0.1, 0.05, 0.0, -0.2])
    T = np.array([0.1, 0.2, 1.0, 0.05])
    e = a * np.exp(-TIME[:, None] / T)
    q_ref = np.zeros((TIME.size, 4))
    return e, q_ref, a, T


def test_settling_time_matches_the_exponential_crossing():
    e, q_ref, a, T = _signals()
    m = tracking_metrics(TIME, e, q_ref, np.zeros_like(e), t_grasp=2.0, band=0.005)
    for i in range(4):
        if a[i] == 0:
            assert m["settling_time"][i] == 0.0
            continue
        exact = T[i] * math.log(abs(a[i]) / 0.005)
        # Sampled at 1 ms: the first sample inside the band lies within one step after the
        # exact crossing.
        assert exact <= m["settling_time"][i] <= exact + H


def test_settling_time_none_when_still_outside_at_grasp():
    e = np.full(TIME.size, 0.01)
    assert settling_time(TIME, e, 2.0) is None


def test_rmse_iae_and_max_against_closed_forms():
    e, q_ref, a, T = _signals()
    m = tracking_metrics(TIME, e, q_ref, np.zeros_like(e), t_grasp=2.0)
    for i in range(4):
        assert m["max_abs_error"][i] == pytest.approx(abs(a[i]), abs=0)
        iae = abs(a[i]) * T[i] * (1 - math.exp(-4.0 / T[i]))
        # Trapezoid rule error ~ h^2/12 * max|e''| * duration: far below 1e-6 here.
        assert m["iae"][i] == pytest.approx(iae, abs=1e-6)
        rms = math.sqrt(a[i] ** 2 * T[i] / 2 * (1 - math.exp(-8.0 / T[i])) / 4.0)
        # Mean over samples vs the integral mean: O(h / T) relative, here < 2 %.
        assert m["rmse"][i] == pytest.approx(rms, rel=2e-2, abs=1e-12)


def test_effort_and_chattering_of_a_square_wave():
    tau = np.zeros((TIME.size, 4))
    tau[:, 0] = np.where((np.arange(TIME.size) % 2) == 0, 1.0, -1.0)   # switches every step
    m = tracking_metrics(TIME, np.zeros((TIME.size, 4)), np.zeros((TIME.size, 4)), tau)
    # |tau| = 1 on 4000 intervals of 1 ms: effort 4 N^2 m^2 s (up to the float sum of h).
    assert m["control_effort"] == pytest.approx(4.0, rel=1e-9)
    # Rows 1..4000 carry applied torques: 3999 jumps of 2 N m over 4 s (row 0 is the
    # controller's output before its first step and is not counted).
    assert m["chattering"] == pytest.approx(3999 * 2 / 4.0, rel=1e-12)
    assert m["peak_torque"] == [1.0, 0.0, 0.0, 0.0]


def test_min_slip_margin_only_counts_the_carry():
    slip = np.where(TIME[:, None] < 2.0, -5.0, 1.0 + TIME[:, None]) * np.ones((1, 2))
    m = tracking_metrics(TIME, np.zeros((TIME.size, 4)), np.zeros((TIME.size, 4)),
                         np.zeros((TIME.size, 4)), slip_margin=slip, t_grasp=2.0)
    assert m["min_slip_margin"] == pytest.approx(3.0)


def test_window_max():
    e, q_ref, a, T = _signals()
    w = window_max_abs_error(TIME, e, q_ref, 1.0, 2.0)
    assert w[0] == pytest.approx(0.1 * math.exp(-10.0))


# --- the carry window ----------------------------------------------------------------------------
def _carry_oracle(time, e, tau, t_grasp):
    """Plain loops over the samples with t >= t_grasp (minus the event tolerance, 1e-9 relative),
    the rule written out here again rather than taken from dualarm.timing."""
    threshold = t_grasp - 1e-9 * max(1.0, abs(t_grasp))
    rows = [k for k in range(len(time)) if time[k] >= threshold]
    out = {"rmse_carry": [], "max_abs_error_carry": [], "max_abs_error_carry_time": [],
           "peak_torque_carry": []}
    for i in range(e.shape[1]):
        total, worst, worst_t, peak = 0.0, -1.0, None, 0.0
        for k in rows:
            total += e[k, i] ** 2
            if abs(e[k, i]) > worst:
                worst, worst_t = abs(e[k, i]), time[k]
            peak = max(peak, abs(tau[k, i]))
        out["rmse_carry"].append(math.sqrt(total / len(rows)))
        out["max_abs_error_carry"].append(worst)
        out["max_abs_error_carry_time"].append(worst_t)
        out["peak_torque_carry"].append(peak)
    return out


def test_carry_window_against_loops_on_synthetic_signals():
    """The approach's large error and torque (t < 2 s) stay out of the carry figures; a peak
    placed at t = 3.217 s is found with its time; the whole-run figures still see everything."""
    rng = np.random.default_rng(7)
    e = rng.normal(0.0, 1e-3, (TIME.size, 4))
    e[TIME < 2.0] += 0.3                        # approach: far larger than the carry
    e[3217, 2] = -0.02                          # carry peak of joint 3 at t = 3.217 s
    tau = rng.normal(0.0, 1.0, (TIME.size, 4))
    tau[100, 0] = 50.0                          # approach torque peak
    q_ref = rng.normal(0.0, 1.0, (TIME.size, 4))
    m = tracking_metrics(TIME, q_ref + e, q_ref, tau, t_grasp=2.0)
    expected = _carry_oracle(TIME, (q_ref + e) - q_ref, tau, 2.0)
    for key, values in expected.items():
        assert m[key] == pytest.approx(values, rel=1e-12, abs=1e-15), key
    assert m["max_abs_error_carry"][2] == pytest.approx(0.02, rel=1e-9)
    assert m["max_abs_error_carry_time"][2] == TIME[3217]
    assert all(m["max_abs_error"][i] > 0.29 for i in range(4))
    assert m["peak_torque"][0] == 50.0 and m["peak_torque_carry"][0] < 50.0
    assert all(c < w for c, w in zip(m["rmse_carry"], m["rmse"]))


def test_carry_starts_at_a_sample_just_below_t_grasp():
    """A clock that accumulates its time lands a hair below 2.0: that sample is the grasp's."""
    time = TIME.copy()
    time[2000] = 2.0 - 1e-12
    e = np.zeros((time.size, 4))
    e[2000, 0] = 0.5
    e[1999, 1] = 0.5                            # the last approach sample: not in the carry
    m = tracking_metrics(time, e, np.zeros_like(e), np.zeros_like(e), t_grasp=2.0)
    assert m["max_abs_error_carry"][:2] == [0.5, 0.0]
    assert m["max_abs_error_carry_time"][0] == 2.0 - 1e-12


def test_no_carry_samples_gives_none():
    time = TIME[:1500]
    e = np.ones((time.size, 4))
    m = tracking_metrics(time, e, np.zeros_like(e), np.zeros_like(e), t_grasp=2.0)
    for key in ("rmse_carry", "max_abs_error_carry", "max_abs_error_carry_time",
                "peak_torque_carry"):
        assert m[key] == [None] * 4, key
    assert m["max_abs_error"] == [1.0] * 4


@pytest.mark.slow
def test_carry_metrics_of_a_cosimulation_from_its_csv(fmu_dir, tmp_path):
    """A Case 2 co-simulation past the grasp: the carry figures in metrics.json equal loops over
    the rows of result.csv read back (column names spelled out here)."""
    import json

    import cosim
    from cosim import Result

    cosim.run(case=2, controller="bsmc", stop_time=2.5, fmu_dir=fmu_dir, out=tmp_path)
    r = Result.read_csv(tmp_path / "result.csv")
    m = json.loads((tmp_path / "metrics.json").read_text())
    e = np.column_stack([r[f"plant.q[{i}]"] - r[f"trajectory.q_ref[{i}]"] for i in range(1, 5)])
    tau = np.column_stack([r[f"controller.tau[{i}]"] for i in range(1, 5)])
    expected = _carry_oracle(r.time, e, tau, 2.0)
    for key, values in expected.items():
        assert m[key] == pytest.approx(values, rel=1e-12, abs=1e-15), key
    assert all(2.0 <= t <= 2.5 for t in m["max_abs_error_carry_time"])
    whole = [max(abs(v) for v in e[:, i]) for i in range(4)]
    assert m["max_abs_error"] == pytest.approx(whole, rel=1e-12)


# --- result.csv (cosim.engine.results) ---------------------------------------------------------
AWKWARD = [0.1 + 0.2, -0.0, 5e-324, 1e300, -1e-300, np.nextafter(1.0, 2.0), math.inf, -math.inf,
           math.nan, 123456789.0, 1e16, 2.0 ** -1074 * 3]


def _awkward_result():
    from cosim.engine.results import Result

    rng = np.random.default_rng(7)
    data = rng.standard_normal((50, 4)) * 10.0 ** rng.integers(-300, 300, (50, 4))
    data[:len(AWKWARD), 1] = AWKWARD
    data[:, 0] = np.arange(50) * H
    return Result(["time", "a.x[1]", 'b."q"', "c.y,z"], data)


def test_result_csv_is_what_the_csv_module_writes(tmp_path):
    """The file's bytes equal csv.writer's for the same header and rows (the oracle: the
    standard library's dialect, with floats as repr); a name with a quote or a comma is
    quoted."""
    import csv
    import io

    r = _awkward_result()
    expected = io.StringIO(newline="")
    writer = csv.writer(expected, lineterminator="\n")
    writer.writerow(r.columns)
    writer.writerows(r.data.tolist())
    text = r.write_csv(tmp_path / "result.csv").read_bytes().decode()
    assert text == expected.getvalue()
    assert text.splitlines()[0] == 'time,a.x[1],"b.""q""","c.y,z"'


def test_result_csv_round_trip_keeps_every_bit_and_name(tmp_path):
    from cosim.engine.results import Result

    r = _awkward_result()
    back = Result.read_csv(r.write_csv(tmp_path / "result.csv"))
    assert back.columns == r.columns
    assert back.data.tobytes() == r.data.tobytes()       # nan, -0.0 and subnormals included
    empty = Result(["time", "a.x"], np.empty((0, 2)))
    assert Result.read_csv(empty.write_csv(tmp_path / "empty.csv")).data.shape == (0, 2)


@pytest.mark.parametrize("text, message", [
    ("", "empty, no header line"),
    ("time,a\n0.0,1.0\n0.001,oops\n", "line 3: could not convert string to float: 'oops'"),
    ("time,a\n0.0,1.0\n0.001\n", "a row of 1 values under a header of 2 columns"),
    ("t,a\n0.0,1.0\n", "data of shape (1, 2) does not match 2 columns starting with 'time'"),
])
def test_result_csv_that_is_not_a_table_gives_one_line(tmp_path, text, message):
    from cosim.engine.results import Result

    path = tmp_path / "bad.csv"
    path.write_text(text)
    with pytest.raises(ValueError) as err:
        Result.read_csv(path)
    assert str(err.value) == f"{path}: {message}"


# --- the memory check (cosim.engine.results) ----------------------------------------------------
def test_available_memory_is_psutils_capped_by_the_cgroup_room(tmp_path, monkeypatch):
    """psutil's figure alone without a cgroup limit; the room under the limit when that is
    smaller; "max" and v1's huge number for no limit are no limit."""
    import collections

    import psutil

    from cosim.engine import results

    memory = collections.namedtuple("svmem", "available")
    monkeypatch.setattr(psutil, "virtual_memory", lambda: memory(8_000_000_000))
    files = []
    monkeypatch.setattr(results, "_cgroup_files", lambda: files)
    assert results.available_memory() == 8_000_000_000
    for name, limit, used in (("v2", "max", "5"), ("v1", str(2 ** 63 - 4096), "5"),
                              ("tight", "3000000000", "500000000")):
        (tmp_path / f"{name}.limit").write_text(limit + "\n")
        (tmp_path / f"{name}.used").write_text(used + "\n")
        files.append((tmp_path / f"{name}.limit", tmp_path / f"{name}.used"))
        expected = 2_500_000_000 if name == "tight" else 8_000_000_000
        assert results.available_memory() == expected, name
    files.append((tmp_path / "missing.limit", tmp_path / "missing.used"))   # skipped
    assert results.available_memory() == 2_500_000_000


def test_a_table_too_large_is_refused_with_the_figures(monkeypatch):
    """The message of docs/bad_inputs.md, from its own figures: 1,000,000,001 rows of
    50 float64 columns plus the time grid's 64 bytes a row against 24.8 GB."""
    from cosim.engine import results
    from cosim.engine.errors import ConfigurationError

    monkeypatch.setattr(results, "available_memory", lambda: 24_800_000_000)
    with pytest.raises(ConfigurationError) as err:
        results.check_table_fits(1_000_000_001, 50)
    assert str(err.value) == (
        "the run would record 1,000,000,001 rows x 50 columns: the table needs 464 GB, more "
        "than 80% of the 24.8 GB available; shorten the stop time or lengthen the step size")
    with pytest.raises(ConfigurationError, match="3 tables need 1.39 TB, more than 80%"):
        results.check_table_fits(1_000_000_001, 50, runs=3)
    assert results.check_table_fits(8001, 50) == 8001 * (8 * 50 + 64)
    monkeypatch.setattr(results, "available_memory", lambda: None)    # unknown: no refusal
    assert results.check_table_fits(1_000_000_001, 50) == 464_000_000_464
