"""Sampling of a sweep's random axes and its Sobol' sensitivity study (issue 24,
docs/sweeps.md): LHS and Sobol' designs are deterministic per seed and index and stratified;
the inverse-CDF map; SALib's indices through cosim.sweeps.sensitivity on the Ishigami function
(indices known in closed form); the sweep's plan and its report."""

from __future__ import annotations

import csv
import json
import math

import numpy as np
import pytest

from cosim.sweeps import sensitivity
from cosim.sweeps.sampling import from_unit, unit_design
from cosim.sweeps.spec import Axis, SpecError, load_spec, plan


@pytest.mark.parametrize("kind", ["lhs", "sobol"])
def test_designs_are_deterministic_per_seed_and_grid_point(kind):
    a = unit_design(kind, 3, 0, 16, 4)
    assert a.shape == (16, 4) and np.array_equal(a, unit_design(kind, 3, 0, 16, 4))
    assert not np.array_equal(a, unit_design(kind, 4, 0, 16, 4))      # another seed
    assert not np.array_equal(a, unit_design(kind, 3, 1, 16, 4))      # another grid point
    assert ((a > 0) & (a < 1)).all()


@pytest.mark.parametrize("kind, n", [("lhs", 10), ("lhs", 7), ("sobol", 16), ("sobol", 32)])
def test_each_axis_has_one_draw_per_slice(kind, n):
    # LHS: by construction. Sobol': the first 2^m points of a (scrambled) Sobol' sequence are
    # a (0, m, 1)-net in each coordinate, one point in each interval [k/2^m, (k+1)/2^m).
    x = unit_design(kind, 11, 2, n, 3)
    for column in x.T:
        assert sorted(np.floor(column * n).astype(int)) == list(range(n))
    random = np.random.default_rng(0).uniform(size=(n, 3))    # what random draws do not do
    assert any(sorted(np.floor(c * n).astype(int)) != list(range(n)) for c in random.T)


def test_from_unit_maps_by_the_inverse_cdf():
    assert from_unit(Axis.parse("a", "uniform(2, 4)"), 0.25) == 2.5
    assert from_unit(Axis.parse("a", "relative(0.2)"), 0.75) == pytest.approx(1.1, abs=1e-15)
    assert from_unit(Axis.parse("a", "normal(1, 2)"), 0.5) == 1.0
    # Phi^-1(0.975) = 1.959963984540054 (tables), to 1e-12: scipy's ppf's accuracy is better
    assert from_unit(Axis.parse("a", "normal(0, 1)"), 0.975) == \
        pytest.approx(1.959963984540054, abs=1e-12)
    c = Axis.parse("a", "choice([7, 8, 9])")
    assert [from_unit(c, u) for u in (0.0, 0.33, 0.34, 0.99, 1.0)] == [7, 7, 8, 9, 9]
    i = Axis.parse("a", "uniform(1.5, 4.5)")        # whole numbers 2, 3, 4
    assert [from_unit(i, u, integer=True) for u in (0.01, 0.34, 0.67, 0.999)] == [2, 3, 4, 4]


@pytest.mark.parametrize("kind", ["lhs", "sobol"])
def test_a_sweep_plan_draws_a_stratified_design_the_same_every_time(toy_dir, kind):
    spec = {"samples": 8, "seed": 1, "sampling": kind,
            "base": {"controller": "fnn-bsmc", "stop_time": 0.5, "step_size": 1e-2},
            "vary": {"controller.kp": "uniform(20, 100)", "controller.kd": "uniform(5, 25)",
                     "disturbance.scenario": "grid([1, 2])"}}
    jobs = plan(load_spec(spec), toy_dir).jobs
    assert jobs == plan(load_spec(spec), toy_dir).jobs
    for g in (0, 1):        # each grid point: its own stratified design
        kp = [j.values["controller.kp"] for j in jobs[8 * g:8 * g + 8]]
        assert sorted(int((v - 20) / 80 * 8) for v in kp) == list(range(8))
    assert [j.values["controller.kp"] for j in jobs[:8]] != \
        [j.values["controller.kp"] for j in jobs[8:]]
    other = plan(load_spec({**spec, "seed": 2}), toy_dir).jobs
    assert [j.values for j in other] != [j.values for j in jobs]
    assert load_spec(spec).hash != load_spec({**spec, "sampling": "random"}).hash


def test_random_sampling_is_unchanged_by_the_new_keys(toy_dir):
    spec = {"samples": 3, "seed": 9, "base": {"stop_time": 0.5},
            "vary": {"controller.kp": "uniform(20, 100)"}}
    rng = np.random.default_rng([9, 0, 1])      # draw 1 of grid point 0, as spec.py says
    expected = float(rng.uniform(20, 100))
    jobs = plan(load_spec({**spec, "sampling": "random"}), toy_dir).jobs
    assert jobs[1].values["controller.kp"] == expected


@pytest.mark.parametrize("change, words", [
    ({"sampling": "halton"}, ["sampling = 'halton'"]),
    ({"sensitivity": "morris"}, ["sensitivity = 'morris'"]),
    ({"sensitivity": "sobol", "sampling": "lhs"}, ["leave sampling out"]),
    ({"sensitivity": "sobol", "vary": {"controller.kp": "uniform(1, 2)"}}, ["two random axes"]),
    ({"sensitivity": "sobol", "vary": {"controller.kp": "uniform(1, 2)", "controller.kd":
                                       "uniform(1, 2)", "plant.m[1]": "grid([1, 2])"}},
     ["no grid axis"]),
])
def test_bad_sampling_keys_are_one_line_errors(change, words):
    spec = {"samples": 4, "base": {"stop_time": 0.5},
            "vary": {"controller.kp": "uniform(1, 2)", "controller.kd": "uniform(1, 2)"},
            **change}
    with pytest.raises(SpecError) as err:
        load_spec(spec)
    assert "\n" not in str(err.value) and all(w in str(err.value) for w in words), err.value


# --- Sobol' indices --------------------------------------------------------------------------
def ishigami(x, a=7.0, b=0.1):
    return np.sin(x[:, 0]) + a * np.sin(x[:, 1]) ** 2 + b * x[:, 2] ** 4 * np.sin(x[:, 0])


def test_sobol_indices_of_the_ishigami_function():
    # Ishigami and Homma (1990), inputs U(-pi, pi), a = 7, b = 0.1; closed-form indices:
    # V = a^2/8 + b pi^4/5 + b^2 pi^8/18 + 1/2, V1 = (1 + b pi^4/5)^2 / 2, V2 = a^2/8,
    # V13 = b^2 pi^8 (1/18 - 1/50), so S1 = (V1, V2, 0)/V and ST = (V1 + V13, V2, V13)/V.
    a, b, pi = 7.0, 0.1, math.pi
    v = a * a / 8 + b * pi ** 4 / 5 + b * b * pi ** 8 / 18 + 0.5
    v1, v2, v13 = (1 + b * pi ** 4 / 5) ** 2 / 2, a * a / 8, b * b * pi ** 8 * (1 / 18 - 1 / 50)
    s1, st = np.array([v1, v2, 0.0]) / v, np.array([v1 + v13, v2, v13]) / v
    n = 4096
    u = sensitivity.unit_design(0, n, 3)
    assert u.shape == (sensitivity.n_runs(n, 3), 3) == (n * 5, 3)
    out = sensitivity.indices(ishigami(u * 2 * pi - pi), 3, seed=0)
    # tolerance 0.04: the estimator's 95 % half-widths at N = 4096 are 0.015-0.044 (its own
    # S1_conf/ST_conf), and the check must hold for this fixed seed, not on average
    assert np.allclose(out["S1"], s1, atol=0.04), (out["S1"], s1)
    assert np.allclose(out["ST"], st, atol=0.04), (out["ST"], st)
    assert (out["S1_conf"] < 0.05).all() and (out["ST_conf"] < 0.05).all()
    assert np.array_equal(u, sensitivity.unit_design(0, n, 3))     # deterministic per seed
    with pytest.raises(ValueError, match="not finite"):
        sensitivity.indices(np.r_[ishigami(u[:-1]), np.inf], 3)


def test_a_sensitivity_sweep_plans_the_saltelli_design_and_reports_its_indices(toy_dir,
                                                                               tmp_path):
    from cosim.sweeps.report import write_sweep_report

    spec = load_spec({"samples": 64, "seed": 4, "sensitivity": "sobol",
                      "base": {"controller": "fnn-bsmc", "stop_time": 0.5},
                      "vary": {"controller.kp": "uniform(20, 100)",
                               "controller.kd": "uniform(5, 25)"}})
    jobs = plan(spec, toy_dir).jobs
    assert len(jobs) == 64 * 4 == spec.n_draws
    u = sensitivity.unit_design(4, 64, 2)
    assert [j.values["controller.kp"] for j in jobs] == [20 + 80 * x for x in u[:, 0]]
    # runs.csv written by hand (no FMU run): settling time = kp / 100 (only kp matters), carry
    # error = kd / 100 (only kd); the report must find S1 = ST = 1 for the one that matters
    out = tmp_path / "s"
    out.mkdir()
    (out / "sweep.json").write_text(json.dumps({"spec": spec.canonical()}))
    header = ["run", "controller", "controller.kp", "controller.kd", "status"] + \
        [f"{m}[{j}]" for m in ("max_abs_error_carry", "settling_time") for j in (1, 2, 3, 4)]
    with open(out / "runs.csv", "w", newline="") as f:
        w = csv.writer(f)
        w.writerow(header)
        for j in jobs:
            kp, kd = j.values["controller.kp"], j.values["controller.kd"]
            w.writerow([j.run, j.name, kp, kd, "ok", *[kd / 100] * 4, *[kp / 100] * 4])
    paths = write_sweep_report(out, out)
    assert out / "sweep_sobol.png" in paths
    text = (out / "summary.md").read_text()
    assert "## Sensitivity: Sobol' indices (SALib)" in text
    section = text.split("settling time [s]", 2)[-1].split("###")[0]
    kp_line = next(ln for ln in section.splitlines() if "`controller.kp`" in ln)
    kd_line = next(ln for ln in section.splitlines() if "`controller.kd`" in ln)
    # a function of kp alone, linear: S1 = ST = 1 for kp, 0 for kd (exactly, up to the
    # estimator's error at N = 64: 0.05)
    s1_kp, st_kp = float(kp_line.split("|")[2]), float(kp_line.split("|")[4])
    s1_kd, st_kd = float(kd_line.split("|")[2]), float(kd_line.split("|")[4])
    assert abs(s1_kp - 1) < 0.05 and abs(st_kp - 1) < 0.05
    assert abs(s1_kd) < 0.05 and abs(st_kd) < 0.05
