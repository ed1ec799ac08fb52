"""Limits before work and what matters first (issue 21, part B; docs/bad_inputs.md §11).

A sweep too large to plan or to run, a distribution whose range overflows, a --replot folder
that is not a sweep's, FMUs of another FMI version than --fmi, a full disk while the files are
written, an interrupted run's report, the warnings --quiet must not hide. Each case is one line
(exit 2 from the command line) before any run, or the files that matter kept.
"""

from __future__ import annotations

import csv
import json
import os
import re
import shutil
import signal
import subprocess
import sys
import textwrap
import time
import warnings
from pathlib import Path

import pytest

from cosim.engine.errors import ConfigurationError, MissingFmuError
from cosim.engine.outputs import LOCK_NAME
from cosim.robot.system import checked_default_system
from cosim.sweeps import spec as spec_module
from cosim.sweeps.spec import SpecError, load_spec, plan
from cosim.sweeps.sweep import sweep

PYTHON = sys.executable
REPO = Path(__file__).resolve().parents[1]
#: Bound of a command that must end at once; only a hang reaches it (planning 10^9 runs did
#: not end in minutes), so it is generous for a loaded machine, not a speed goal.
HANG_S = 300


def _cosim(*args, cwd):
    return subprocess.run([PYTHON, "-m", "cosim", *map(str, args)], cwd=cwd, text=True,
                          capture_output=True, timeout=HANG_S)


def _toml(path: Path, text: str) -> Path:
    path.write_text(textwrap.dedent(text))
    return path


# --- sweeps: counted, not enumerated ----------------------------------------------------------
def test_a_sweep_of_10_to_the_9_runs_is_refused_in_one_line(toy_dir, tmp_path):
    axes = "\n".join(f'"controller.{v}" = "grid([{", ".join(map(str, range(1, 11)))}])"'
                     for v in ("kp", "kd"))
    spec = _toml(tmp_path / "big.toml", f"""
        samples = 10000000
        [base]
        stop_time = 0.01
        [vary]
        {axes}
        "controller.fail_time" = "uniform(5, 6)"
        """)
    out = _cosim("sweep", spec, "--fmu-dir", toy_dir, "--out", tmp_path / "o", cwd=tmp_path)
    assert out.returncode == 2, out.stderr
    lines = out.stderr.strip().splitlines()
    # 10 x 10 grid points x 10^7 draws x 1 controller = 10^9 runs
    assert len(lines) == 1 and "the sweep has 1,000,000,000 runs (100 grid points x " \
        "10,000,000 draws x 1 controller)" in lines[0], lines
    assert "more than 80% of the" in lines[0] and "lower samples or the grid" in lines[0]
    assert not (tmp_path / "o").exists()


def test_the_memory_limit_of_a_sweep_counts_its_runs(toy_dir, monkeypatch):
    # With 1 MB available a plan of 10 000 runs (at least JOB_BYTES = 700 B each: 7 MB) is
    # refused and one of 10 runs (under 100 kB) is planned.
    monkeypatch.setattr(spec_module, "available_memory", lambda: 10 ** 6)
    vary = {"controller.kp": "uniform(50, 150)"}
    with pytest.raises(SpecError, match=r"^the sweep has 10,000 runs \(1 grid point x 10,000 "
                                        r"draws x 1 controller\)"):
        plan(load_spec({"samples": 10_000, "vary": vary}), toy_dir)
    assert len(plan(load_spec({"samples": 10, "vary": vary}), toy_dir).jobs) == 10


def test_a_sweep_whose_every_run_is_too_large_exits_2_before_any_run(toy_dir, tmp_path):
    spec = _toml(tmp_path / "long.toml", """
        [base]
        stop_time = 1e6
        [vary]
        "controller.kp" = "grid([100, 200])"
        """)
    out = _cosim("sweep", spec, "--fmu-dir", toy_dir, "--out", tmp_path / "o",
                 "--executor", "serial", cwd=tmp_path)
    assert out.returncode == 2, out.stderr
    line, = out.stderr.strip().splitlines()
    assert line.startswith("python -m cosim sweep: error: every run of the sweep is too "
                           "large: the run would record 1,000,000,001 rows x "), line
    assert not (tmp_path / "o" / "runs.csv").exists()      # no "rejected" rows, no run


def test_kept_runs_beyond_the_free_disk_are_refused(toy_dir, tmp_path, monkeypatch):
    free = shutil.disk_usage(tmp_path)._replace(free=1000)
    monkeypatch.setattr(spec_module.shutil, "disk_usage", lambda path: free)
    spec = {"base": {"stop_time": 0.1}, "vary": {"controller.kp": "grid([100, 200])"}}
    with pytest.raises(SpecError, match=r"keep_runs \(--keep-runs\) would write 2 result.csv "
                                        r"files of 101 rows x \d+ columns: .* more than the "
                                        r"1 kB free in"):
        sweep(spec, out=tmp_path / "o", executor="serial", fmu_dir=toy_dir, keep_runs=True)
    assert not (tmp_path / "o").exists()


@pytest.mark.parametrize("text", ["relative(1e308)", "uniform(-1e308, 1e308)",
                                  "normal(0, 1e308)"])
def test_a_distribution_whose_range_overflows_names_its_axis(text):
    with pytest.raises(SpecError, match=rf"^\[vary\] controller.kp = '{re.escape(text)}': the "
                                        r"range of its draws overflows"):
        load_spec({"samples": 2, "vary": {"controller.kp": text}})
    # the largest ranges that do not overflow still load (2 x 8e307 < 1.8e308)
    load_spec({"samples": 2, "vary": {"controller.kp": "relative(8e307)"}})


def test_overflow_from_the_command_line_exits_2(toy_dir, tmp_path):
    spec = _toml(tmp_path / "ovf.toml", """
        samples = 2
        [vary]
        "controller.kp" = "uniform(-1e308, 1e308)"
        """)
    out = _cosim("sweep", spec, "--fmu-dir", toy_dir, "--out", tmp_path / "o", cwd=tmp_path)
    assert out.returncode == 2 and len(out.stderr.strip().splitlines()) == 1, out.stderr
    assert "controller.kp" in out.stderr and "overflows" in out.stderr


def test_an_integer_uniform_beyond_int64_is_refused(fmu_dir):
    with pytest.raises(SpecError, match=r"controller.n_neurons: uniform\(1, 1e\+30\) reaches "
                                        r"beyond the 64-bit integers"):
        plan(load_spec({"samples": 2, "vary": {"controller.n_neurons": "uniform(1, 1e30)"}}),
             fmu_dir)


# --- --replot --------------------------------------------------------------------------------
@pytest.fixture
def a_sweep(toy_dir, tmp_path) -> Path:
    sweep({"base": {"stop_time": 0.01}, "vary": {"controller.kp": "grid([100, 200])"}},
          out=tmp_path / "good", executor="serial", fmu_dir=toy_dir, report=False)
    return tmp_path / "good"


def _bad_folders(root: Path, good: Path) -> dict:
    cases = {}
    only_csv = root / "only_csv"
    only_csv.mkdir()
    (only_csv / "runs.csv").write_text("a,b\n1,2\n")
    cases["only_csv"] = (only_csv, "is not a sweep's folder (sweep.json is missing)")
    other = root / "other_header"
    shutil.copytree(good, other)
    (other / "runs.csv").write_text("a,b\n1,2\n")
    cases["other_header"] = (other, "does not have the header sweep.json gives (it starts "
                                    "a, b)")
    binary = root / "binary"
    shutil.copytree(good, binary)
    (binary / "runs.csv").write_bytes(bytes(range(256)) * 8)
    cases["binary"] = (binary, "cannot read")
    bad_json = root / "bad_json"
    shutil.copytree(good, bad_json)
    (bad_json / "sweep.json").write_bytes(b"\xff\xfe{")
    cases["bad_json"] = (bad_json, "is not a sweep's sweep.json")
    return cases


def test_replot_refuses_a_folder_that_is_not_a_sweeps(a_sweep, tmp_path):
    for name, (folder, message) in _bad_folders(tmp_path, a_sweep).items():
        out = _cosim("sweep", "--replot", folder, cwd=tmp_path)
        assert out.returncode == 2, (name, out.stderr)
        line, = out.stderr.strip().splitlines()
        assert line.startswith("python -m cosim sweep: error: --replot: ") and message in line, \
            (name, line)
        assert not (folder / "summary.md").exists()
    good = _cosim("sweep", "--replot", a_sweep, cwd=tmp_path)
    assert good.returncode == 0, good.stderr
    assert (a_sweep / "summary.md").is_file()


# --- FMI version -----------------------------------------------------------------------------
def test_fmi_3_refuses_fmi_2_fmus_naming_one(toy_dir, tmp_path):
    with pytest.raises(ConfigurationError, match=r"DualArmRobot.fmu is an FMI 2.0 FMU, not "
                                                 r"FMI 3.0 \(--fmi 3\).*build_fmus.py --fmi 3 "
                                                 r"builds them into build/fmus3"):
        checked_default_system(2, "fnn-bsmc", toy_dir, fmi=3)
    out = _cosim("run", "--fmi", "3", "--fmu-dir", toy_dir, "--stop-time", "0.01",
                 "--out", tmp_path / "res", cwd=tmp_path)
    assert out.returncode == 2 and len(out.stderr.strip().splitlines()) == 1, out.stderr
    assert not (tmp_path / "res" / "metrics.json").exists()    # no run recorded "fmi": 3


def test_fmi_2_refuses_an_fmi_3_fmu_in_the_folder(toy_dir, tmp_path):
    from pythonfmu3 import FmuBuilder
    folder = tmp_path / "mixed"
    shutil.copytree(toy_dir, folder)
    fmu3 = Path(FmuBuilder.build_FMU(REPO / "tests" / "foreign" / "ssptest_pump3.py",
                                     dest=tmp_path / "b3"))
    shutil.copy(fmu3, folder / "TrajectoryGenerator.fmu")
    with pytest.raises(ConfigurationError, match=r"TrajectoryGenerator.fmu is an FMI 3.0 FMU, "
                                                 r"not FMI 2.0 \(--fmi 2\)"):
        checked_default_system(2, "fnn-bsmc", folder)


def test_the_hint_for_missing_fmi_3_fmus_builds_fmi_3(tmp_path):
    with pytest.raises(MissingFmuError) as info:
        checked_default_system(2, "fnn-bsmc", tmp_path / "none", fmi=3)
    hint = info.value.hint
    assert hint.startswith("run python build_fmus.py --fmi 3, from any folder: ")
    assert "build_fmus.py --fmi 3 --dest " in hint.split("from any folder: ")[1]
    with pytest.raises(MissingFmuError) as info:
        checked_default_system(2, "fnn-bsmc", tmp_path / "none")
    assert "--fmi" not in info.value.hint


# --- what matters first on disk --------------------------------------------------------------
_FULL_DISK = textwrap.dedent("""
    import resource, signal, sys
    import cosim
    from cosim.errors import OutputError
    signal.signal(signal.SIGXFSZ, signal.SIG_IGN)      # write() fails with EFBIG instead
    kwargs = dict(stop_time=0.002, isolation="none", fmu_dir=sys.argv[1])
    getattr(cosim, sys.argv[3])(**kwargs)     # the FMUs are extracted before the limit
    # 3 rows: result.csv (3 kB) and metrics.json (2 kB) fit, no PNG plot (27 kB and more)
    resource.setrlimit(resource.RLIMIT_FSIZE, (12000, 12000))
    try:
        getattr(cosim, sys.argv[3])(out=sys.argv[2], **kwargs)
    except OutputError as exc:
        print(exc)
        sys.exit(1)
""")


def _staging(out: Path) -> Path:
    staging, = [p for p in out.iterdir() if p.name.startswith(".cosim-partial-")]
    return staging


@pytest.mark.parametrize("call", ["run", "compare"])
def test_a_full_disk_keeps_result_csv_and_metrics_json(fmu_dir, tmp_path, call):
    import resource
    if not hasattr(resource, "RLIMIT_FSIZE"):
        pytest.skip("no RLIMIT_FSIZE on this platform: cannot limit the file size")
    out = tmp_path / "res"
    proc = subprocess.run([PYTHON, "-c", _FULL_DISK, str(fmu_dir), str(out), call],
                          capture_output=True, text=True, timeout=HANG_S, cwd=tmp_path)
    assert proc.returncode == 1, proc.stderr
    line = proc.stdout.strip()
    assert "failed (File too large)" in line, line
    staging = _staging(out)
    # a compare stops at its first run's failed plot: that run's numbers are whole
    run = staging if call == "run" else staging / "fnn-bsmc"
    assert f"writing the plots and report.html of {run} failed (File too large)" in line
    assert "(result.csv and metrics.json there are whole; the plots and report.html are " \
           "missing or incomplete)" in line
    metrics = json.loads((run / "metrics.json").read_text())
    assert metrics["status"] == "ok"
    rows = list(csv.reader(open(run / "result.csv")))
    assert [float(r[0]) for r in rows[1:]] == [0.0, 0.001, 0.002]   # t_0..t_2, whole


# --- an interrupted run, the warnings of --quiet, the summary --------------------------------
def test_an_interrupted_runs_report_says_interrupted(toy_dir, tmp_path):
    proc = subprocess.Popen([PYTHON, "-m", "cosim", "run", "--fmu-dir", str(toy_dir),
                             "--stop-time", "1000", "--no-plots", "--quiet", "--out", "res"],
                            cwd=tmp_path, stderr=subprocess.PIPE, text=True)
    try:
        while not (tmp_path / "res" / LOCK_NAME).exists() and proc.poll() is None:
            time.sleep(0.05)
        time.sleep(1.0)             # some rows recorded: the interrupted run writes its files
        proc.send_signal(signal.SIGINT)
        _, err = proc.communicate(timeout=HANG_S)
    finally:
        proc.kill()
    assert proc.returncode == 130, err
    status = json.loads((tmp_path / "res" / "metrics.json").read_text())["status"]
    assert status.startswith("interrupted at t=") and status.endswith("(SIGINT)")
    html = (tmp_path / "res" / "report.html").read_text()
    assert f'<p class="status interrupted">{status}</p>' in html
    assert "failed" not in html.split("<body")[1].split("</h1>")[0]      # the title
    assert "interrupted at t = " in html


def test_a_warning_that_makes_the_result_wrong_prints_under_quiet(fmu_dir, tmp_path):
    out = _cosim("run", "--fmu-dir", fmu_dir, "--stop-time", "0.002", "--quiet", "--no-plots",
                 "--set", "plant.t_grasp=1.5", "--out", tmp_path / "res", cwd=tmp_path)
    assert out.returncode == 0, out.stderr
    assert out.stderr.startswith("warning: t_grasp differs: plant 1.5, trajectory 2"), out.stderr
    quiet = _cosim("run", "--fmu-dir", fmu_dir, "--stop-time", "0.002", "--quiet",
                   "--no-plots", "--out", tmp_path / "res2", cwd=tmp_path)
    assert quiet.stderr == ""


def test_summary_of_ok_runs_without_carry_metrics_and_no_plot_warnings(fmu_dir, tmp_path):
    # 10 ms runs end before the grasp (t_grasp = 2 s): ok, but no carry window.
    spec = {"base": {"stop_time": 0.01}, "vary": {"controller.fuzzy": "grid([true, false])"}}
    with warnings.catch_warnings():
        warnings.simplefilter("error", UserWarning)   # the ECDF of no finite value warned
        sweep(spec, out=tmp_path / "o", executor="serial", fmu_dir=fmu_dir)
    summary = (tmp_path / "o" / "summary.md").read_text()
    assert "None of the 2 ok runs has carry metrics (every run ended before the grasp, " \
           "where the carry begins)." in summary
    assert "No ok run." not in summary
