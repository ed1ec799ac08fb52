"""The command line and the default system on toy doubles with the real FMUs' interfaces:
files, exit codes, one-line errors (subprocesses, run from another working directory)."""

from __future__ import annotations

import base64
import json
import os
import subprocess
import sys

import numpy as np
import pytest


import cosim  # noqa: E402
from conftest import message_lines  # noqa: E402
from cosim import ConfigurationError, MissingFmuError, Result  # noqa: E402
from cosim.robot.system import default_system  # noqa: E402
from cosim.engine.system import parameter_value  # noqa: E402

PYTHON = sys.executable


def cli(*args, cwd):
    return subprocess.run([PYTHON, "-m", "cosim", *map(str, args)], cwd=cwd,
                          capture_output=True, text=True, timeout=120,
                          env={**os.environ, "PYTHONDONTWRITEBYTECODE": "1"})


# --- the default system ------------------------------------------------------------------------
def test_default_system_wiring(toy_dir):
    system = default_system(2, "bsmc", toy_dir, {"plant.m[1]": "1.2"})
    conns = {(c.src, c.src_var, c.dst, c.dst_var) for c in system.connections}
    for i in range(1, 5):
        assert ("controller", f"tau[{i}]", "plant", f"tau[{i}]") in conns
        assert ("disturbance", f"tau_dist[{i}]", "plant", f"tau_dist[{i}]") in conns
        assert ("plant", f"q[{i}]", "controller", f"q[{i}]") in conns
        assert ("trajectory", f"qdd_ref[{i}]", "controller", f"qdd_ref[{i}]") in conns
    assert ("disturbance", "load_mass", "plant", "load_mass") in conns
    assert system.step_order == ("controller", "plant", "trajectory", "disturbance")
    assert system.instance("plant").parameters == {"m[1]": 1.2}
    assert system.instance("disturbance").parameters == {"scenario": 2}
    assert parameter_value(system, "plant", "t_grasp") == 2.0
    assert parameter_value(system, "trajectory", "y0") == 0.6


@pytest.mark.parametrize("overrides, message", [
    ({"plant.m[9]": 1}, "plant has no parameter 'm[9]'"),
    ({"plant.q[1]": 1}, "plant.q[1] is an output, not a parameter"),
    ({"robot.m[1]": 1}, "no instance named 'robot'"),
    ({"plant.m[1]": "heavy"}, "plant.m[1]='heavy' is not a valid Real"),
    ({"m1": 1}, "INSTANCE.VARIABLE"),
])
def test_bad_override_is_named(toy_dir, overrides, message):
    with pytest.raises(ConfigurationError, match=message.replace("[", r"\[").replace("]", r"\]")):
        default_system(2, "fnn-bsmc", toy_dir, overrides)


def test_controller_without_interface_is_named(toy_dir, doubles):
    with pytest.raises(ConfigurationError, match=r"controller has no input 'q\[1\]' "
                                                 r"\(DblClock.fmu\)"):
        default_system(2, doubles["clock"], toy_dir)
    with pytest.raises(MissingFmuError, match="build_fmus"):
        default_system(2, "bsmc", toy_dir / "missing")


def test_api_run_without_files(toy_dir, tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    r = cosim.run(case=2, stop_time=0.5, fmu_dir=toy_dir)
    assert r.ok and len(r) == 501 and not any(tmp_path.iterdir())
    assert r.columns[:2] == ("time", "plant.q[1]")
    assert r.metrics["status"] == "ok" and len(r.metrics["rmse"]) == 4
    assert r["disturbance.tau_dist[1]"][-1] == 0.1 * np.sin(0.5)
    j = cosim.run(case=1, stop_time=0.5, fmu_dir=toy_dir, algorithm="jacobi")
    assert not np.any(j["disturbance.tau_dist[1]"])
    assert not np.array_equal(j["plant.q[2]"], r["plant.q[2]"])


# --- the command line --------------------------------------------------------------------------
def test_run_writes_files(toy_dir, tmp_path):
    p = cli("run", "--fmu-dir", toy_dir, "--stop-time", "1", "--out", "res", "--set",
            "plant.m[2]=2", "--quiet", cwd=tmp_path)
    assert p.returncode == 0, p.stderr
    out = tmp_path / "res"
    for name in ("result.csv", "metrics.json", "tracking.png", "errors.png", "torques.png",
                 "disturbance.png", "path.png"):
        assert (out / name).is_file(), name
    r = Result.read_csv(out / "result.csv")
    assert len(r) == 1001 and r.time[-1] == 1.0
    m = json.loads((out / "metrics.json").read_text())
    assert m["status"] == "ok" and m["case"] == 2 and m["wall_time_s"] > 0
    api = cosim.run(stop_time=1.0, fmu_dir=toy_dir, overrides={"plant.m[2]": 2})
    assert np.array_equal(api.data, r.data)  # CLI and API, bit for bit
    # report.html embeds every plot of the folder and names the command
    html = (out / "report.html").read_text()
    pngs = sorted(out.glob("*.png"))
    assert html.count("data:image/png;base64,") == len(pngs) == 5
    for png in pngs:
        assert base64.b64encode(png.read_bytes()).decode()[:200] in html, png.name
    assert "python -m cosim run --fmu-dir" in html and "http://" not in html


def test_no_plots_writes_the_table_metrics_and_report_only(toy_dir, tmp_path):
    p = cli("run", "--fmu-dir", toy_dir, "--stop-time", "0.5", "--out", "res", "--no-plots",
            cwd=tmp_path)
    assert p.returncode == 0, p.stderr
    assert sorted(f.name for f in (tmp_path / "res").iterdir() if f.name[0] != ".") == \
        ["metrics.json", "report.html", "result.csv"]
    assert "data:image/png" not in (tmp_path / "res" / "report.html").read_text()
    p = cli("compare", "--fmu-dir", toy_dir, "--stop-time", "0.5", "--out", "cmp", "--no-plots",
            "--quiet", cwd=tmp_path)
    assert p.returncode == 0, p.stderr
    assert not list((tmp_path / "cmp").rglob("*.png"))
    assert (tmp_path / "cmp" / "report.html").is_file()


@pytest.mark.parametrize("args, word", [
    (["run", "--case", "3"], "--case"),
    (["run", "--stop-time", "-1"], "--stop-time"),
    (["run", "--step-size", "nan"], "--step-size"),
    (["run", "--stop-time", "1.0005"], "whole number of steps"),
    (["run", "--algorithm", "euler"], "--algorithm"),
    (["run", "--bogus"], "--bogus"),
    (["run", "--set", "plant.m[9]=1"], "m[9]"),
    (["run", "--set", "plant.m[1]"], "INSTANCE.VARIABLE=VALUE"),
    (["run", "--controller", "pid"], "pid"),
    (["fly"], "fly"),
])
def test_bad_option_exits_2_with_one_line(toy_dir, tmp_path, args, word):
    p = cli(*args, "--fmu-dir", toy_dir, "--out", "o", cwd=tmp_path)
    assert p.returncode == 2
    lines = message_lines(p.stderr)
    assert len(lines) == 1 and word in lines[0] and "Traceback" not in p.stderr, p.stderr


SUBCOMMANDS = {"run": "--stop-time", "compare": "CONTROLLER[,CONTROLLER...]",
               "sweep": "--replot", "host-env": "export lines",
               "ssp": "SSP 1.0 archives"}   # name: a word of its --help


def test_help_lists_every_subcommand_and_each_has_its_own(tmp_path):
    p = cli("--help", cwd=tmp_path)
    assert p.returncode == 0 and p.stderr == "", p.stderr
    summaries = {}
    for line in p.stdout.splitlines():      # "    NAME   summary" in the subcommands' list
        words = line.split(None, 1)
        if line.startswith("    ") and len(words) == 2 and words[0] in SUBCOMMANDS:
            summaries[words[0]] = words[1]
    assert sorted(summaries) == sorted(SUBCOMMANDS), p.stdout
    for name, word in SUBCOMMANDS.items():
        p = cli(name, "--help", cwd=tmp_path)
        assert p.returncode == 0 and p.stderr == "", p.stderr
        assert p.stdout.startswith(f"usage: python -m cosim {name} ") and word in p.stdout, \
            p.stdout


#: (arguments, the whole of stderr): run's and compare's lines are headed "python -m cosim"
#: (docs/bad_inputs.md), the others' by their subcommand.
USAGE_ERRORS = [
    (["run", "--bogus"], "python -m cosim: error: unrecognized arguments: --bogus"),
    (["run", "--case"], "python -m cosim: error: argument --case: expected one argument"),
    (["compare", "--stop-time", "soon"],
     "python -m cosim: error: argument --stop-time: 'soon' is not a number"),
    (["compare", "--engine", "gpu"], "python -m cosim: error: argument --engine: invalid "
                                     "choice: 'gpu' (choose from 'fmpy', 'libcosim')"),
    (["sweep", "--bogus"], "python -m cosim sweep: error: unrecognized arguments: --bogus"),
    (["sweep", "s.toml", "--seed", "-1"],
     "python -m cosim sweep: error: argument --seed: '-1' must be >= 0"),
    (["sweep", "s.toml", "--workers", "two"],
     "python -m cosim sweep: error: argument --workers: 'two' is not a whole number"),
    (["sweep"], "python -m cosim sweep: error: the sweep spec (SPEC.toml) is missing"),
    (["sweep", "--replot", "nowhere"],
     "python -m cosim sweep: error: --replot: nowhere does not exist"),
    (["tune"], "python -m cosim tune: error: the following arguments are required: spec"),
    (["tune", "t.toml", "--trials", "0"],
     "python -m cosim tune: error: argument --trials: '0' must be > 0"),
    (["host-env", "--bogus"], "python -m cosim host-env: error: unrecognized arguments: --bogus"),
    (["host-env", "extra"], "python -m cosim host-env: error: unrecognized arguments: extra"),
    (["fly"], "python -m cosim: error: argument command: invalid choice: 'fly' (choose from "
              "'run', 'compare', 'sweep', 'tune', 'host-env', 'ssp')"),
    (["ssp"], "python -m cosim ssp: error: choose an action: export"),
    (["ssp", "export"], "python -m cosim ssp: error: the following arguments are required: "
                        "OUT.ssp"),
    (["run", "--ssp", "x.ssp", "--case", "1"],
     "python -m cosim: error: --ssp runs the archive's system: --case does not apply to it"),
    ([], "python -m cosim: error: choose a subcommand: run, compare, sweep, tune, host-env, ssp "
         "(python -m cosim SUBCOMMAND --help)"),
]


@pytest.mark.parametrize("args, line", USAGE_ERRORS, ids=[" ".join(a) or "(none)"
                                                          for a, _ in USAGE_ERRORS])
def test_a_usage_error_of_any_subcommand_is_one_line_exit_2(tmp_path, args, line):
    p = cli(*args, cwd=tmp_path)
    assert (p.returncode, p.stderr, p.stdout) == (2, line + "\n", "")


def test_missing_fmus_exit_2(tmp_path):
    p = cli("run", "--fmu-dir", tmp_path / "nowhere", cwd=tmp_path)
    assert p.returncode == 2 and "run python build_fmus.py" in p.stderr
    assert len(message_lines(p.stderr)) == 1


def test_unwritable_out_exit_2(toy_dir, tmp_path):
    blocker = tmp_path / "file"
    blocker.write_text("x")
    p = cli("run", "--fmu-dir", toy_dir, "--out", blocker / "sub", "--stop-time", "0.1",
            cwd=tmp_path)
    assert p.returncode == 2 and "cannot write" in p.stderr
    assert len(message_lines(p.stderr)) == 1


def test_failing_controller_exits_1_with_partial_rows(toy_dir, tmp_path):
    """A controller that raises inside doStep(0.25, h): exit 1, one line, rows 0..250 written."""
    p = cli("run", "--fmu-dir", toy_dir, "--set", "controller.fail_time=0.25",
            "--stop-time", "1", "--out", "res", cwd=tmp_path)
    assert p.returncode == 1, p.stderr
    lines = message_lines(p.stderr)
    assert len(lines) == 1 and "Traceback" not in p.stderr, p.stderr
    assert lines[0].startswith("python -m cosim: failed: controller.doStep failed at t=0.25 s: ")
    assert "deliberate failure of the PD double at t=0.250" in lines[0]
    m = json.loads((tmp_path / "res" / "metrics.json").read_text())
    assert m["status"].startswith("controller.doStep failed at t=0.25 s")
    r = Result.read_csv(tmp_path / "res" / "result.csv")
    assert len(r) == 251 and r.time[-1] == 0.25


def test_diverging_plant_exits_1(toy_dir, tmp_path):
    p = cli("run", "--fmu-dir", toy_dir, "--set", "plant.m[1]=1e-300", "--stop-time", "1",
            "--out", "res", "--quiet", cwd=tmp_path)
    assert p.returncode == 1, p.stderr
    lines = message_lines(p.stderr)
    assert len(lines) == 1 and "plant.doStep failed at t=" in lines[0], p.stderr
