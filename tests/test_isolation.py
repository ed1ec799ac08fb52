"""The supervised child process (cosim.engine.supervisor): a crashing FMU never takes the caller down;
signals stop a run at a step with the rows so far; a table too large is refused up front.

Every run whose failure could kill the process runs in a subprocess (a script or
``python -m cosim``), so a regression fails the test instead of ending the test session.
"""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import textwrap
import time
from pathlib import Path

import numpy as np
import pytest

from conftest import message_lines
from cosim import Connection, Instance, System
from cosim.engine.errors import ConfigurationError, Interrupted
from cosim.engine.master import simulate
from cosim.engine.supervisor import StopRequest

PYTHON = sys.executable
H = 1e-3

SCRIPT = textwrap.dedent("""
    import json, sys
    from cosim import Connection, CosimError, Instance, System, run_system
    clock, failer, mode, out, isolation = sys.argv[1:6]
    system = System((Instance("src", clock, {}),
                     Instance("bad", failer, {"fail_time": 0.3, "mode": int(mode)})),
                    (Connection("src", "y", "bad", "u"),), ("src", "bad"))
    for attempt in range(int(sys.argv[6])):       # the caller survives, and can run again
        try:
            run_system(system, 1.0, 1e-3, out=out, isolation=isolation)
            print(json.dumps({"status": "ok"}))
        except CosimError as err:
            print(json.dumps({"status": err.result.status, "rows": len(err.result),
                              "instance": err.instance, "call": err.call, "phase": err.phase,
                              "crashed": err.crashed}))
""")


def _script(tmp_path, doubles, mode, isolation="process", repeats=1):
    path = tmp_path / "run.py"
    path.write_text(SCRIPT)
    return subprocess.run([PYTHON, str(path), str(doubles["clock"]), str(doubles["failer"]),
                           str(mode), str(tmp_path / "out"), isolation, str(repeats)],
                          capture_output=True, text=True, timeout=120)


@pytest.mark.parametrize("mode, reason", [
    (3, "the FMU crashed the simulation process (SIGSEGV)"),
    (4, "the FMU crashed the simulation process (SIGABRT)"),
    (5, "the FMU ended the simulation process (exit status 3)")],
    ids=["segfault", "abort", "os._exit"])
def test_a_crashing_fmu_is_a_failure_of_the_run_not_of_the_caller(doubles, tmp_path, mode,
                                                                  reason):
    p = _script(tmp_path, doubles, mode, repeats=2)
    assert p.returncode == 0, p.stderr
    lines = [json.loads(ln) for ln in p.stdout.splitlines()]
    assert len(lines) == 2
    for doc in lines:
        # doStep(0.3, h) was in progress: rows 0..300 (t = 0 .. 0.3) were written before it
        assert doc == {"status": f"bad.doStep failed at t=0.3 s: {reason}", "rows": 301,
                       "instance": "bad", "call": "doStep", "phase": "step", "crashed": True}
    metrics = json.loads((tmp_path / "out" / "metrics.json").read_text())
    assert metrics["status"] == lines[0]["status"]
    csv = (tmp_path / "out" / "result.csv").read_text().splitlines()
    assert len(csv) == 1 + 301 and csv[-1].startswith("0.3,")


def test_an_fmu_that_raises_ten_times_in_one_process(doubles, tmp_path):
    """pythonfmu 0.7 over-releases objects when a callback raises; in the child it cannot
    corrupt the caller, which runs it ten times and gets ten clean failures."""
    p = _script(tmp_path, doubles, 0, repeats=10)
    assert p.returncode == 0, p.stderr
    docs = [json.loads(ln) for ln in p.stdout.splitlines()]
    assert len(docs) == 10 and all(d["rows"] == 301 and d["call"] == "doStep"
                                   and not d["crashed"] for d in docs)
    assert "deliberate failure at 0.300" in docs[-1]["status"]


def test_in_process_isolation_is_the_same_run(doubles):
    system = System((Instance("src", doubles["clock"], {}),
                     Instance("int", doubles["integrator"], {})),
                    (Connection("src", "y", "int", "u"),), ("src", "int"))
    child = simulate(system, 0.2, H, isolation="process")
    here = simulate(system, 0.2, H, isolation="none")
    assert child.ok and here.ok and np.array_equal(child.data, here.data)
    with pytest.raises(ConfigurationError, match="isolation='thread' is invalid"):
        simulate(system, 0.2, H, isolation="thread")


def test_a_stop_request_ends_the_run_at_a_step_with_the_rows(doubles):
    """A signal delivered to this process while the child steps a slow FMU (1 ms per step)."""
    system = System((Instance("src", doubles["clock"], {}),
                     Instance("slow", doubles["failer"], {"fail_time": 1e9, "delay": 1e-3})),
                    (Connection("src", "y", "slow", "u"),), ("src", "slow"))
    for isolation in ("process", "none"):
        with StopRequest() as stop:
            timer = _signal_later(0.5)
            with pytest.raises(Interrupted) as info:
                simulate(system, 30.0, H, isolation=isolation, stop=stop)
            timer.join()
        err = info.value
        rows = len(err.result)
        assert err.signum == signal.SIGINT and 2 < rows < 30001, (isolation, rows)
        assert err.time == pytest.approx(err.result.time[-1], abs=1.5 * H)
        assert err.result.status == f"interrupted at t={err.time:.9g} s (SIGINT)"
        assert np.all(np.isfinite(err.result.data))


def _signal_later(delay: float):
    import threading
    timer = threading.Timer(delay, os.kill, (os.getpid(), signal.SIGINT))
    timer.start()
    return timer


def test_a_child_stuck_in_an_fmu_call_is_killed_after_the_grace_time(doubles, monkeypatch):
    from cosim.engine import supervisor
    monkeypatch.setattr(supervisor, "GRACE_S", 0.5)
    system = System((Instance("src", doubles["clock"], {}),
                     Instance("hang", doubles["failer"], {"fail_time": 0.05, "mode": 6})),
                    (Connection("src", "y", "hang", "u"),), ("src", "hang"))
    wall = time.perf_counter()
    with StopRequest() as stop:
        timer = _signal_later(0.5)
        with pytest.raises(Interrupted) as info:
            simulate(system, 1.0, H, stop=stop)
        timer.join()
    wall = time.perf_counter() - wall
    assert wall < 10, wall        # the FMU sleeps 60 s: the child was killed, not waited for
    assert len(info.value.result) == 51     # rows 0..50: doStep(0.05) never returned


# --- the command line, as a user runs it ---------------------------------------------------------
def _start(args, cwd, env=None):
    return subprocess.Popen([PYTHON, "-m", "cosim", *map(str, args)], cwd=cwd,
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                            env={**os.environ, **(env or {})})


def _wait_for_progress(proc, timeout=60.0) -> None:
    """Read stderr until the first progress line: the run is stepping."""
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        line = proc.stderr.readline()
        if "% (t=" in line:
            return
        if not line and proc.poll() is not None:
            raise AssertionError(f"the run ended before stepping: {proc.returncode}")
    raise AssertionError("no progress line")


@pytest.mark.slow
@pytest.mark.parametrize("command", ["run", "compare"])
@pytest.mark.parametrize("sig, status", [(signal.SIGINT, 130), (signal.SIGTERM, 143)],
                         ids=["SIGINT", "SIGTERM"])
def test_signals_keep_the_rows_and_exit_128_plus_the_signal(fmu_dir, tmp_path, command, sig,
                                                            status):
    tmp = tmp_path / "tmp"
    tmp.mkdir()
    proc = _start([command, "--fmu-dir", fmu_dir, "--stop-time", "60", "--no-plots",
                   "--out", "res"], tmp_path, env={"TMPDIR": str(tmp)})
    _wait_for_progress(proc)
    proc.send_signal(sig)
    _, stderr = proc.communicate(timeout=60)
    assert proc.returncode == status, stderr
    lines = message_lines(stderr)
    assert len(lines) == 1 and lines[0].startswith("python -m cosim: interrupted at t="), stderr
    run = tmp_path / "res" / ("" if command == "run" else "fnn-bsmc")
    metrics = json.loads((run / "metrics.json").read_text())
    assert metrics["status"].startswith("interrupted at t=")
    assert metrics["status"].endswith(f"({signal.Signals(sig).name})")
    rows = len((run / "result.csv").read_text().splitlines()) - 1
    assert 1 < rows < 60001 and f"the {rows} rows so far are written" in lines[0]
    if command == "compare":   # stopped at once: the second controller never ran
        assert not (tmp_path / "res" / "bsmc").exists()
        assert (tmp_path / "res" / "compare.md").exists()
    leftovers = [p.name for p in (tmp_path / "res").iterdir()
                 if p.name.startswith(".cosim-partial")] + [p.name for p in tmp.iterdir()]
    assert leftovers == [], leftovers


@pytest.mark.parametrize("args", [["--stop-time", "1e6"],
                                  ["--step-size", "1e-7", "--stop-time", "8"]])
@pytest.mark.parametrize("command", ["run", "compare"])
def test_a_table_that_cannot_fit_is_refused_up_front(fmu_dir, tmp_path, command, args):
    started = time.perf_counter()
    p = subprocess.run([PYTHON, "-m", "cosim", command, "--fmu-dir", str(fmu_dir), *args,
                        "--out", "res"], cwd=tmp_path, capture_output=True, text=True,
                       timeout=120)
    assert p.returncode == 2, p.stderr
    assert time.perf_counter() - started < 60      # refused, not attempted
    line = p.stderr.strip()
    assert line.startswith("python -m cosim: error: the run would record ") and \
        "available; shorten the stop time or lengthen the step size" in line, line
    assert not (tmp_path / "res").exists()


def test_libcosim_engine_crash_is_a_failure_not_a_crash_of_the_caller(doubles, tmp_path):
    pytest.importorskip("libcosimpy")
    script = tmp_path / "lc.py"
    script.write_text(textwrap.dedent("""
        import sys
        from cosim import Connection, CosimError, Instance, System
        from cosim.engine.libcosim import simulate
        system = System((Instance("src", sys.argv[1], {}),
                         Instance("bad", sys.argv[2], {"fail_time": 0.3, "mode": 3})),
                        (Connection("src", "y", "bad", "u"),), ("src", "bad"))
        try:
            simulate(system, 1.0, 1e-3)
        except CosimError as err:
            print(err)
    """))
    p = subprocess.run([PYTHON, str(script), str(doubles["clock"]), str(doubles["failer"])],
                       capture_output=True, text=True, timeout=120)
    assert p.returncode == 0, p.stderr
    assert p.stdout.startswith("libcosim.simulate_until failed at t=0.")
    assert "the FMU crashed the simulation process (SIGSEGV)" in p.stdout


def test_a_controller_without_resources_crashes_its_child_not_the_caller(fmu_dir, tmp_path):
    """pythonfmu's fmi2Instantiate dereferences the missing resources/ folder (SIGSEGV)."""
    import zipfile
    broken = tmp_path / "NoResources.fmu"
    with zipfile.ZipFile(fmu_dir / "BsmcController.fmu") as src, \
            zipfile.ZipFile(broken, "w", zipfile.ZIP_DEFLATED) as dst:
        for item in src.infolist():
            if not item.filename.startswith("resources/"):
                dst.writestr(item, src.read(item))
    p = subprocess.run([PYTHON, "-m", "cosim", "run", "--fmu-dir", str(fmu_dir),
                        "--controller", str(broken), "--stop-time", "0.1", "--out", "res",
                        "--quiet"], cwd=tmp_path, capture_output=True, text=True, timeout=120)
    assert p.returncode == 1, p.stderr
    assert p.stderr.strip() == ("python -m cosim: failed: controller.instantiate failed at "
                                "t=0 s: the FMU crashed the simulation process (SIGSEGV)")
    metrics = json.loads((tmp_path / "res" / "metrics.json").read_text())
    assert metrics["status"].startswith("controller.instantiate failed at t=0 s")


def test_the_child_dies_with_its_parent(doubles, tmp_path):
    """kill -9 of the user's process (an OOM kill, a timeout): no orphan steps on."""
    script = tmp_path / "slow.py"
    script.write_text(textwrap.dedent("""
        import sys
        from cosim import Connection, Instance, System
        from cosim.engine.master import simulate
        system = System((Instance("src", sys.argv[1], {}),
                         Instance("slow", sys.argv[2], {"fail_time": 1e9, "delay": 1e-3})),
                        (Connection("src", "y", "slow", "u"),), ("src", "slow"))
        simulate(system, 600.0, 1e-3)
    """))
    proc = subprocess.Popen([PYTHON, str(script), str(doubles["clock"]), str(doubles["failer"])])
    children = []
    for _ in range(100):
        time.sleep(0.1)
        children = [int(p.name) for p in Path("/proc").iterdir() if p.name.isdigit()
                    and _ppid(p) == proc.pid]
        if children:
            break
    assert children, "no child process appeared"
    proc.kill()
    proc.wait()
    time.sleep(1.0)
    alive = [c for c in children if _state(c) not in (None, "Z", "X")]
    assert alive == [], f"orphans still running: {alive}"


def _ppid(proc_dir: Path) -> int | None:
    try:
        return int((proc_dir / "stat").read_text().rsplit(")", 1)[1].split()[1])
    except (OSError, IndexError, ValueError):
        return None


def _state(pid: int) -> str | None:
    try:
        return Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()[0]
    except OSError:
        return None


def test_libcosim_keeps_every_step_past_its_default_buffer(doubles):
    pytest.importorskip("libcosimpy")
    from cosim.engine.libcosim import simulate as simulate_libcosim
    system = System((Instance("src", doubles["clock"], {}),
                     Instance("int", doubles["integrator"], {})),
                    (Connection("src", "y", "int", "u"),), ("src", "int"))
    r = simulate_libcosim(system, 12.0, H)      # 12,000 steps > libcosim's 10,000 samples
    assert r.ok and len(r) == 12001 and r.time[-1] == 12.0
    assert np.allclose(r["src.y"], r.time, atol=1e-12)
