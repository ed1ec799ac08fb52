"""``cosim tune`` (issue 24, docs/tuning.md) on the toy doubles (tests/conftest.py: fast runs
with the real system's interfaces): a trial re-run alone equals its rows bit for bit, the same
seed gives the same trials, a resumed tune continues (and ends as an uninterrupted one), a
failing run is an infeasible trial with its message, and bad specs are one-line errors."""

from __future__ import annotations

import csv
import json
import subprocess
import sys
import textwrap

import pytest

from cosim.sweeps.spec import SpecError, load_spec
from cosim.sweeps.tune import choose, load_tune_spec, pareto_front, tune

SPEC = {"trials": 4, "seed": 5,
        "base": {"controller": "fnn-bsmc", "stop_time": 1.0, "step_size": 1e-2},
        "tune": {"controller.kp": "uniform(20, 200)", "controller.kd": "loguniform(5, 40)"},
        "requirements": {"peak_torque": "<= 300"},
        "objectives": {"minimize": ["rmse[1]"]},
        "scenarios": {"cases": [1, 2]}}


def _csv(path):
    with open(path, newline="") as f:
        return list(csv.DictReader(f))


@pytest.fixture(scope="module")
def tuned(toy_dir, tmp_path_factory):
    out = tmp_path_factory.mktemp("tune") / "a"
    return out, tune(SPEC, out=out, executor="serial", fmu_dir=toy_dir)


def test_the_folder_and_the_trials(tuned):
    out, result = tuned
    for name in ("trials.csv", "runs.csv", "pareto.csv", "summary.md", "tune.json",
                 "study.journal", "tune_history.png"):
        assert (out / name).is_file(), name
    trials = _csv(out / "trials.csv")
    assert [int(t["trial"]) for t in trials] == [0, 1, 2, 3]
    assert list(trials[0]) == ["trial", "controller.kp", "controller.kd", "rmse[1]",
                               "peak_torque", "feasible", "failed", "status", "message"]
    runs = _csv(out / "runs.csv")
    assert sorted((int(r["trial"]), int(r["run"])) for r in runs) == \
        [(t, k) for t in range(4) for k in (0, 1)]
    for t in trials:            # the aggregates from runs.csv, by hand: worst over the cases
        mine = [r for r in runs if r["trial"] == t["trial"]]
        assert float(t["rmse[1]"]) == max(float(r["rmse[1]"]) for r in mine)
        peak = max(float(r[f"peak_torque[{j}]"]) for r in mine for j in (1, 2, 3, 4))
        assert float(t["peak_torque"]) == peak
        assert t["feasible"] == ("true" if peak <= 300 else "false")
        assert 20 <= float(t["controller.kp"]) <= 200 and 5 <= float(t["controller.kd"]) <= 40


def test_a_trial_rerun_alone_equals_its_rows_bit_for_bit(tuned, toy_dir, tmp_path):
    out, result = tuned
    trial = _csv(out / "trials.csv")[2]
    runs = {int(r["run"]): r for r in _csv(out / "runs.csv") if r["trial"] == "2"}
    for run, case in ((0, 1), (1, 2)):
        # the command line a user types: the case and the trial's values as --set
        folder = tmp_path / f"case{case}"
        proc = subprocess.run(
            [sys.executable, "-m", "cosim", "run", "--case", str(case), "--controller",
             "fnn-bsmc", "--stop-time", "1.0", "--step-size", "0.01", "--fmu-dir", str(toy_dir),
             "--set", f"controller.kp={trial['controller.kp']}",
             "--set", f"controller.kd={trial['controller.kd']}", "--out", str(folder),
             "--no-plots", "--quiet"], capture_output=True, text=True, timeout=300)
        assert proc.returncode == 0, proc.stderr
        metrics = json.loads((folder / "metrics.json").read_text())
        row = runs[run]
        assert row["disturbance.scenario"] == str(case)
        compared = 0
        for key, value in metrics.items():
            if key.startswith("wall") or not isinstance(value, (int, float, list)) or \
                    isinstance(value, bool):
                continue
            for j, v in enumerate(value if isinstance(value, list) else [value]):
                column = f"{key}[{j + 1}]" if isinstance(value, list) else key
                if column in row:
                    assert (float(row[column]) if row[column] else None) == v, column
                    compared += 1
        assert compared > 30


def test_the_same_seed_gives_the_same_trials_and_a_resume_continues(tuned, toy_dir, tmp_path):
    out, result = tuned
    again = tmp_path / "b"
    tune(SPEC, out=again, executor="serial", fmu_dir=toy_dir)
    assert (again / "trials.csv").read_bytes() == (out / "trials.csv").read_bytes()
    # stopped after 2 trials, then resumed to 4: the same 4 trials, and no run twice
    resumed = tmp_path / "c"
    first = tune(SPEC, out=resumed, executor="serial", fmu_dir=toy_dir, trials=2)
    assert len(first.trials) == 2
    tune(SPEC, out=resumed, executor="serial", fmu_dir=toy_dir, trials=4)
    assert (resumed / "trials.csv").read_bytes() == (out / "trials.csv").read_bytes()
    keys = [(r["trial"], r["run"]) for r in _csv(resumed / "runs.csv")]
    assert len(keys) == len(set(keys)) == 8
    # and another spec into that folder is refused
    with pytest.raises(SpecError, match="holds another tune"):
        tune({**SPEC, "seed": 6}, out=resumed, executor="serial", fmu_dir=toy_dir)


def test_best_toml_reruns_the_chosen_trial(tuned):
    out, result = tuned
    front = pareto_front(result.trials, result.spec)
    best = choose(front, result.spec)
    feasible = [t for t in result.trials if t["feasible"] is True]
    assert best == min(feasible, key=lambda t: t["rmse[1]"]) == result.best
    spec = load_spec(out / "best.toml")
    assert spec.set == {"controller.kp": best["controller.kp"],
                        "controller.kd": best["controller.kd"]}
    assert spec.base["stop_time"] == 1.0 and spec.base["controller"] == ("fnn-bsmc",)
    assert [r.text for r in spec.requirements] == ["peak_torque <= 300.0"]
    assert [a.text for a in spec.vary] == ["grid([1, 2])"]      # the tune's cases


def test_pareto_front_and_knee_by_hand():
    spec = load_tune_spec({**SPEC, "objectives": {"minimize": ["rmse[1]", "peak_torque"]},
                           "requirements": {}})
    rows = [{"trial": 0, "rmse[1]": 1.0, "peak_torque": 10.0, "feasible": True},
            {"trial": 1, "rmse[1]": 2.0, "peak_torque": 2.0, "feasible": True},
            {"trial": 2, "rmse[1]": 3.0, "peak_torque": 1.0, "feasible": True},
            {"trial": 3, "rmse[1]": 3.0, "peak_torque": 3.0, "feasible": True},  # dominated
            {"trial": 4, "rmse[1]": 0.1, "peak_torque": 0.1, "feasible": False}]
    front = pareto_front(rows, spec)
    assert [r["trial"] for r in front] == [0, 1, 2]
    # scaled over the front: (0, 1), (0.5, 1/9), (1, 0): trial 1 is nearest the origin
    assert choose(front, spec)["trial"] == 1


def test_a_failing_run_is_an_infeasible_trial_with_its_message(toy_dir, tmp_path):
    spec = {**SPEC, "trials": 3, "scenarios": {"cases": [2]},
            "tune": {"controller.fail_time": "choice([0.3, 100.0])",
                     "controller.kp": "uniform(20, 200)"}}
    result = tune(spec, out=tmp_path / "f", executor="serial", fmu_dir=toy_dir)
    assert len(result.trials) == 3
    for t in result.trials:
        if t["controller.fail_time"] == 0.3:
            assert t["status"] == "failed" and t["feasible"] is False
            assert "deliberate failure" in t["message"] and t["rmse[1]"] is None
        else:
            assert t["status"] == "ok" and t["message"] in ("",) or "same values" in \
                t["message"]
    assert any(t["status"] == "failed" for t in result.trials)
    every_fail = {**spec, "tune": {"controller.fail_time": "uniform(0.2, 0.5)"}}
    result = tune(every_fail, out=tmp_path / "g", executor="serial", fmu_dir=toy_dir)
    assert result.best is None and not (tmp_path / "g" / "best.toml").exists()
    assert "No feasible trial" in (tmp_path / "g" / "summary.md").read_text()


@pytest.mark.parametrize("change, words", [
    ({"tune": {"controller.kp": "uniform(200, 20)"}}, ["[tune] controller.kp", "lo < hi"]),
    ({"tune": {"controller.kp": "beta(1, 2)"}}, ["unknown range 'beta'"]),
    ({"tune": {"controller.kp": "loguniform(0, 2)"}}, ["lo > 0"]),
    ({"tune": {"controller.kp": "int(1.5, 3)"}}, ["whole numbers"]),
    ({"tune": {}}, ["[tune] is missing"]),
    ({"objectives": {"minimize": ["rmse[9]"]}}, ["[objectives] minimize", "joint 9"]),
    ({"objectives": {"minimize": []}}, ["minimize must list"]),
    ({"requirements": {"peak_torque": "== 3"}}, ["[requirements] peak_torque"]),
    ({"scenarios": {"cases": [3]}}, ["[scenarios] cases"]),
    ({"vary": {"plant.m[1]": "relative(0.2)"}}, ["[robust] samples is missing"]),
    ({"robust": {"samples": 3, "aggregate": "quantile(2)"}, "vary": {"plant.m[1]":
      "relative(0.1)"}}, ["aggregate"]),
    ({"trials": 0}, ["trials = 0"]),
    ({"batch": True}, ["batch = True"]),
    ({"base": {"controller": ["fnn-bsmc", "bsmc"]}}, ["one controller"]),
    ({"base": {"set": {"controller.kp": 3}}}, ["both tuned ([tune]) and set"]),
    ({"extra": 1}, ["unknown key 'extra'"]),
])
def test_bad_tune_specs_are_one_line_errors(change, words):
    with pytest.raises(SpecError) as err:
        load_tune_spec({**SPEC, **change})
    assert "\n" not in str(err.value) and all(w in str(err.value) for w in words), err.value


def test_the_command_line_refuses_a_bad_spec_with_exit_2(tmp_path, toy_dir):
    spec = tmp_path / "t.toml"
    spec.write_text(textwrap.dedent("""
        trials = 2
        [base]
        stop_time = 0.5
        [tune]
        "controller.nope" = "uniform(1, 2)"
        [objectives]
        minimize = ["rmse"]
    """))
    proc = subprocess.run([sys.executable, "-m", "cosim", "tune", str(spec), "--out",
                           str(tmp_path / "o"), "--fmu-dir", str(toy_dir)],
                          capture_output=True, text=True, timeout=300)
    assert proc.returncode == 2, proc.stderr
    lines = proc.stderr.strip().splitlines()
    assert len(lines) == 1 and "nope" in lines[0], proc.stderr


def test_a_trial_left_running_by_a_kill_is_run_again_with_its_values(tuned, toy_dir, tmp_path):
    import optuna
    from optuna.storages import JournalStorage
    from optuna.storages.journal import JournalFileBackend

    from cosim.sweeps.tune import _sampler

    out, _ = tuned
    folder = tmp_path / "k"
    tune(SPEC, out=folder, executor="serial", fmu_dir=toy_dir, trials=2)
    # what a kill during trial 2 leaves: the trial asked (RUNNING in the journal) and one of
    # its two runs appended to runs.csv
    spec = load_tune_spec(SPEC)
    study = optuna.load_study(study_name="tune", storage=JournalStorage(
        JournalFileBackend(str(folder / "study.journal"))))
    study.sampler = _sampler(spec, 2)
    asked = study.ask({p.name: p.distribution() for p in spec.params})
    runs = folder / "runs.csv"
    lines = runs.read_text().splitlines()
    runs.write_text("\n".join(lines + ["2," + lines[1].split(",", 1)[1]]) + "\n")
    result = tune(SPEC, out=folder, executor="serial", fmu_dir=toy_dir, trials=4)
    assert result.trials[2]["controller.kp"] == asked.params["controller.kp"]
    assert (folder / "trials.csv").read_bytes() == (out / "trials.csv").read_bytes()
    keys = [(r["trial"], r["run"]) for r in _csv(runs)]
    assert len(keys) == len(set(keys)) == 8


def test_a_robust_tunes_best_toml_plans_the_trials_very_runs(toy_dir):
    import tomllib

    from cosim.sweeps.spec import plan
    from cosim.sweeps.tune import best_toml

    spec = load_tune_spec({**SPEC, "vary": {"plant.m[1]": "relative(0.2)"},
                           "robust": {"samples": 3, "aggregate": "quantile(0.9)"}})
    trial = {"trial": 7, "controller.kp": 61.25, "controller.kd": 9.5, "rmse[1]": 0.1,
             "peak_torque": 3.0}
    again = load_spec(tomllib.loads(best_toml(spec, trial, None)))
    mine = plan(spec.candidate({"controller.kp": 61.25, "controller.kd": 9.5}), toy_dir).jobs
    theirs = plan(again, toy_dir).jobs
    assert len(mine) == 6 and [j.overrides for j in theirs] == [j.overrides for j in mine]
