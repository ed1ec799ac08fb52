"""Nothing hangs, every stop stops (issue 21, part A): the call timeout and the wall-time budget
in run, compare, every sweep executor and the pytest plugin; SIGINT/SIGTERM to a sweep whose
run is stuck in an FMU call; a second signal with --in-process; no process outlives a sweep
killed with SIGKILL; a scheduler address that is no Dask scheduler; an FMU out of memory.

``hang_fmu`` is a PD controller (the controller interface) whose doStep never returns from its
``hang_time`` on (mode 0), raises MemoryError there (mode 1) or allocates until it cannot
(mode 2). It runs with the toy plant, reference and disturbance of ``toy_dir``.

The oracle of the rows kept: with h = 0.01 s and hang_time = 0.3 s, doStep(0.3) never returns,
so rows 0..30 (t = 0 .. 0.3 s) are written and no other: 31 rows.

Bounds. The issue asks that a stop take effect within 2 s; the figures measured are in the
report of the change (and printed by these tests with -s). The asserts give 15 s (the timeout
plus 15 s for the timeouts) because this machine runs several test sessions on 2 cores, where
a Python start-up alone has taken 3 s and a Dask local cluster 10 s; what they exclude is the
defect itself, a wait without end (each one used to hang until killed).
"""

from __future__ import annotations

import os
import signal
import socket
import subprocess
import sys
import textwrap
import threading
import time
from pathlib import Path

import psutil
import pytest

import cosim
from cosim.engine.errors import RunTimeout
from cosim.sweeps.sweep import sweep

REPO = Path(__file__).resolve().parents[1]
PYTHON = sys.executable
H = 1e-2
HANG_T = 0.3
ROWS_BEFORE_HANG = round(HANG_T / H) + 1          # rows 0..30, module docstring
#: Load margin added to every bound [s] (module docstring).
MARGIN_S = 15.0

HANG_SOURCE = '''
"""A PD controller whose doStep never returns from hang_time on (mode 0), raises MemoryError
there (mode 1), or allocates memory until it cannot (mode 2)."""

import ctypes
import time

from pythonfmu import Fmi2Causality, Fmi2Initial, Fmi2Slave, Fmi2Variability, Real

ctypes.pythonapi.Py_IncRef(ctypes.py_object(globals()))   # pythonfmu 0.7 (see tests/doubles)


class HangPd(Fmi2Slave):
    author = "cosim tests"
    description = "PD controller whose doStep never returns from hang_time on"

    def __init__(self, **kwargs):
        super().__init__(**kwargs)
        self.hang_time = 1e9
        self.mode = 0.0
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
        for name, text in (("hang_time", "[s]"), ("mode", "0 hang, 1 MemoryError, 2 exhaust")):
            self.register_variable(Real(name, causality=Fmi2Causality.parameter,
                                        variability=Fmi2Variability.tunable, description=text))

    def do_step(self, current_time, step_size):
        if current_time >= self.hang_time - 1e-12:
            if self.mode == 1:
                ctypes.pythonapi.Py_IncRef(ctypes.py_object(self))
                raise MemoryError()
            if self.mode == 2:
                hog = []
                while True:
                    hog.append(bytearray(1 << 26))
            while True:
                time.sleep(3600.0)
        v = self.v
        v["tau"] = [v["qdd_ref"][i] + 100.0 * (v["q_ref"][i] - v["q"][i])
                    + 20.0 * (v["qd_ref"][i] - v["qd"][i]) for i in range(4)]
        return True
'''


@pytest.fixture(scope="module")
def hang_fmu(tmp_path_factory) -> Path:
    from pythonfmu import FmuBuilder
    root = tmp_path_factory.mktemp("hang")
    (root / "HangPd.py").write_text(HANG_SOURCE)
    return Path(FmuBuilder.build_FMU(root / "HangPd.py", dest=root))


def _hanging(hang_fmu, toy_dir, **options) -> dict:
    return {**dict(case=2, controller=str(hang_fmu), fmu_dir=toy_dir, stop_time=1.0,
                   step_size=H, overrides={"controller.hang_time": HANG_T}, plots=False),
            **options}


def _timeout_status(limit: float) -> str:
    return (f"timeout: controller.doStep at t={HANG_T:g} s did not return within {limit:g} s "
            f"(the call timeout, --call-timeout); the simulation process was killed")


# --- the call timeout and the wall-time budget --------------------------------------------------
def test_a_stuck_call_ends_the_run_with_timeout_and_the_rows_so_far(hang_fmu, toy_dir, tmp_path,
                                                                    capsys, monkeypatch):
    from cosim.engine import progress
    monkeypatch.setattr(progress, "STALL_S", 0.5)       # the stall line, without waiting 10 s
    wall = time.monotonic()
    with pytest.raises(RunTimeout) as info:
        cosim.run(**_hanging(hang_fmu, toy_dir, call_timeout=2.0, out=tmp_path / "out",
                             quiet=False))
    wall = time.monotonic() - wall
    print(f"run: call timeout 2 s -> RunTimeout after {wall:.2f} s")
    err = info.value
    assert 2.0 <= wall < 2.0 + MARGIN_S, wall
    assert str(err) == _timeout_status(2.0) and err.result.status == str(err)
    assert (err.instance, err.call, err.time, err.phase) == ("controller", "doStep", HANG_T,
                                                             "step")
    assert len(err.result) == ROWS_BEFORE_HANG
    assert err.result.time[-1] == pytest.approx(HANG_T, abs=1e-12)
    # the files are written with the partial result, as for any failure of a run
    assert (tmp_path / "out" / "result.csv").read_text().count("\n") == ROWS_BEFORE_HANG + 1
    assert "case 2 HangPd: t=0.300 s: controller.doStep has not returned for" in \
        capsys.readouterr().err


def test_the_wall_time_budget_ends_a_long_run(toy_dir):
    # 10^5 steps of the toy system take far longer than 1 s (about 1 ms each).
    wall = time.monotonic()
    with pytest.raises(RunTimeout) as info:
        cosim.run(case=2, fmu_dir=toy_dir, stop_time=1000.0, step_size=H, plots=False,
                  max_wall=1.0)
    wall = time.monotonic() - wall
    err = info.value
    assert err.what == "wall" and 1.0 <= wall < 1.0 + MARGIN_S, wall
    assert "took longer than its wall-time budget of 1 s (--max-wall)" in str(err)
    assert 1 < len(err.result) < 100_001
    assert err.result.time[-1] == pytest.approx(err.time, abs=1.5 * H)


def test_timeouts_are_checked_options(toy_dir):
    for bad in (-1.0, float("nan"), float("inf"), "60", True):
        with pytest.raises(cosim.ConfigurationError, match="call_timeout="):
            cosim.run(fmu_dir=toy_dir, stop_time=0.1, step_size=H, call_timeout=bad)
    with pytest.raises(cosim.ConfigurationError, match="max_wall="):
        cosim.run(fmu_dir=toy_dir, stop_time=0.1, step_size=H, max_wall=-2)


def test_compare_gives_the_stuck_controller_timeout_and_runs_the_other(hang_fmu, toy_dir):
    options = _hanging(hang_fmu, toy_dir, call_timeout=2.0)
    del options["controller"]
    results = cosim.compare(controllers=(str(hang_fmu), "bsmc"), **options)
    assert results["HangPd"].status == _timeout_status(2.0)
    assert len(results["HangPd"]) == ROWS_BEFORE_HANG
    assert results["bsmc"].status == "ok" and len(results["bsmc"]) == 101


def test_the_command_line_exits_1_with_one_line(hang_fmu, toy_dir, tmp_path):
    wall = time.monotonic()
    proc = subprocess.run(
        [PYTHON, "-m", "cosim", "run", "--controller", str(hang_fmu), "--fmu-dir", str(toy_dir),
         "--set", f"controller.hang_time={HANG_T}", "--stop-time", "1", "--step-size", str(H),
         "--out", str(tmp_path / "out"), "--no-plots", "--quiet", "--call-timeout", "2"],
        capture_output=True, text=True, timeout=120)
    wall = time.monotonic() - wall
    assert proc.returncode == 1, proc.stderr
    assert proc.stderr.strip() == f"python -m cosim: failed: {_timeout_status(2.0)}"
    assert wall < 2.0 + MARGIN_S
    assert (tmp_path / "out" / "result.csv").is_file()


@pytest.mark.parametrize("bad", ["-1", "x", "nan"])
def test_a_bad_call_timeout_is_a_usage_error(bad, tmp_path):
    proc = subprocess.run([PYTHON, "-m", "cosim", "run", "--call-timeout", bad],
                          capture_output=True, text=True, timeout=120, cwd=tmp_path)
    assert proc.returncode == 2
    assert proc.stderr.count("\n") == 1 and "--call-timeout" in proc.stderr


# --- sweeps: a timeout row, and the sweep goes on -----------------------------------------------
def _spec(tmp_path: Path, hang_fmu: Path, grid: str = "[0.3, 100]") -> Path:
    path = tmp_path / "hang.toml"
    path.write_text(textwrap.dedent(f"""
        samples = 1
        seed = 1
        [base]
        controller = ["{hang_fmu}"]
        stop_time = 1.0
        step_size = {H}
        [vary]
        "controller.hang_time" = "grid({grid})"
    """))
    return path


@pytest.mark.parametrize("executor", ["serial", "processes", "dask"])
def test_every_executor_gives_a_timeout_row_and_goes_on(executor, hang_fmu, toy_dir, tmp_path):
    if executor == "dask":
        pytest.importorskip("distributed")
    wall = time.monotonic()
    table = sweep(_spec(tmp_path, hang_fmu), out=tmp_path / "out", executor=executor, workers=2,
                  fmu_dir=toy_dir, report=False, call_timeout=2.0)
    wall = time.monotonic() - wall
    print(f"sweep {executor}: one stuck run of two, call timeout 2 s: {wall:.1f} s")
    rows = {r["controller.hang_time"]: r for r in table.rows}
    assert rows[HANG_T]["status"] == "timeout"
    assert rows[HANG_T]["message"] == _timeout_status(2.0)
    assert rows[HANG_T]["stopped_at_s"] == pytest.approx(HANG_T)
    assert rows[100.0]["status"] == "ok"
    # a Dask local cluster takes up to ~10 s to start on this loaded machine
    assert wall < 2.0 + MARGIN_S + (15 if executor == "dask" else 0), wall


# --- signals and kill -9 of a sweep with a stuck run ---------------------------------------------
def _start_sweep(spec: Path, out: Path, executor: str, toy_dir: Path) -> subprocess.Popen:
    return subprocess.Popen(
        [PYTHON, "-m", "cosim", "sweep", str(spec), "--out", str(out), "--executor", executor,
         "--workers", "2", "--fmu-dir", str(toy_dir), "--no-report", "--call-timeout", "0"],
        stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, start_new_session=True)


def _wait_stuck(proc: subprocess.Popen, out: Path, timeout: float = 120.0) -> list:
    """Wait until the sweep's ok run (hang_time 100) has its row and the other run is stuck
    (its supervised child exists), and return every process under the sweep then."""
    deadline = time.monotonic() + timeout
    runs = out / "runs.csv"
    while time.monotonic() < deadline:
        assert proc.poll() is None, proc.communicate()
        if runs.is_file() and runs.read_text().count("\n") >= 2:
            time.sleep(1.0)          # doStep(0.3) comes 30 steps (~0.1 s) after the start
            return psutil.Process(proc.pid).children(recursive=True)
        time.sleep(0.1)
    raise AssertionError("the sweep's ok run never finished")


def _gone(processes: list, within: float) -> list:
    _, alive = psutil.wait_procs(processes, timeout=within)
    alive = [p for p in alive if p.is_running() and p.status() != psutil.STATUS_ZOMBIE]
    for p in alive:                 # do not leave them to the next test
        p.kill()
    return alive


@pytest.mark.slow
@pytest.mark.parametrize("executor", ["serial", "processes", "dask"])
@pytest.mark.parametrize("sig", [signal.SIGINT, signal.SIGTERM], ids=["SIGINT", "SIGTERM"])
def test_a_signal_stops_a_sweep_with_a_stuck_run(executor, sig, hang_fmu, toy_dir, tmp_path):
    if executor == "dask":
        pytest.importorskip("distributed")
    # serial runs one after the other: the ok run first, then the stuck one
    spec, out = _spec(tmp_path, hang_fmu, "[100, 0.3]"), tmp_path / "out"
    proc = _start_sweep(spec, out, executor, toy_dir)
    try:
        children = _wait_stuck(proc, out)
        sent = time.monotonic()
        # Ctrl-C reaches the whole process group; SIGTERM (kill, a batch system) the process
        (os.killpg if sig == signal.SIGINT else os.kill)(proc.pid, sig)
        _, stderr = proc.communicate(timeout=MARGIN_S)
        took = time.monotonic() - sent
    finally:
        if proc.poll() is None:
            os.killpg(proc.pid, signal.SIGKILL)
            proc.communicate()
    print(f"sweep {executor} {sig.name}: signal -> exit {took:.2f} s")
    assert proc.returncode == 128 + sig, stderr
    assert "Traceback" not in stderr, stderr
    last = stderr.strip().splitlines()[-1]
    assert last.startswith(f"python -m cosim sweep: sweep interrupted ({sig.name}): 1 of 2 runs")
    assert "resume with:" in last
    assert (out / "runs.csv").read_text().count("\n") == 2     # header and the ok run
    assert not _gone(children, MARGIN_S)


@pytest.mark.slow
@pytest.mark.parametrize("executor", ["processes", "dask"])
def test_a_second_signal_ends_a_stopping_sweep_at_once(executor, hang_fmu, toy_dir, tmp_path):
    """Two Ctrl-C in a row (the second while the sweep stops its runs): exit 130, no
    traceback, no process left, whichever of the two the sweep was handling."""
    if executor == "dask":
        pytest.importorskip("distributed")
    spec, out = _spec(tmp_path, hang_fmu, "[100, 0.3]"), tmp_path / "out"
    proc = _start_sweep(spec, out, executor, toy_dir)
    try:
        children = _wait_stuck(proc, out)
        os.killpg(proc.pid, signal.SIGINT)
        time.sleep(0.05)
        os.killpg(proc.pid, signal.SIGINT)
        _, stderr = proc.communicate(timeout=MARGIN_S)
    finally:
        if proc.poll() is None:
            os.killpg(proc.pid, signal.SIGKILL)
            proc.communicate()
    assert proc.returncode == 130 and "Traceback" not in stderr, stderr
    assert not _gone(children, MARGIN_S)


@pytest.mark.slow
@pytest.mark.parametrize("executor", ["processes", "dask"])
def test_kill_9_of_a_sweep_leaves_no_process(executor, hang_fmu, toy_dir, tmp_path):
    if executor == "dask":
        pytest.importorskip("distributed")
    spec, out = _spec(tmp_path, hang_fmu, "[100, 0.3]"), tmp_path / "out"
    proc = _start_sweep(spec, out, executor, toy_dir)
    try:
        children = _wait_stuck(proc, out)
        assert len(children) >= 3       # the workers and the stuck run's supervised child
        proc.kill()
        proc.wait(timeout=MARGIN_S)
        alive = _gone(children, MARGIN_S)
    finally:
        with_group = proc.poll() is None
        if with_group:
            os.killpg(proc.pid, signal.SIGKILL)
        proc.communicate()
    assert not alive, [p.pid for p in alive]


@pytest.mark.slow
@pytest.mark.parametrize("sig", [signal.SIGINT, signal.SIGTERM], ids=["SIGINT", "SIGTERM"])
def test_in_process_a_second_signal_exits_at_once_without_the_rows(sig, hang_fmu, toy_dir,
                                                                   tmp_path):
    proc = subprocess.Popen(
        [PYTHON, "-m", "cosim", "run", "--controller", str(hang_fmu), "--fmu-dir", str(toy_dir),
         "--set", f"controller.hang_time={HANG_T}", "--stop-time", "1", "--step-size", str(H),
         "--out", str(tmp_path / "out"), "--no-plots", "--in-process"],
        stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        for line in proc.stderr:            # the run is stepping, then stuck at t = 0.3 s
            if "% (t=" in line:
                break
        time.sleep(1.0)
        proc.send_signal(sig)
        time.sleep(0.5)
        assert proc.poll() is None          # the first signal waits for a step that never comes
        sent = time.monotonic()
        proc.send_signal(sig)
        _, stderr = proc.communicate(timeout=MARGIN_S)
        took = time.monotonic() - sent
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.communicate()
    print(f"--in-process {sig.name}: second signal -> exit {took:.2f} s")
    assert proc.returncode == 128 + sig
    assert stderr.strip().splitlines()[-1] == (
        f"cosim: stopped at once by a second {sig.name}: the FMUs run in this process "
        f"(--in-process, isolation='none') and one did not return from its call; the rows of "
        f"the run could not be kept")
    assert "Traceback" not in stderr


# --- a scheduler that is not one ----------------------------------------------------------------
@pytest.fixture(params=["silent", "http"])
def fake_scheduler(request):
    """A TCP server that accepts and says nothing, or answers as an HTTP server would."""
    server = socket.socket()
    server.bind(("127.0.0.1", 0))
    server.listen(8)
    server.settimeout(0.2)
    kept, stop = [], threading.Event()

    def serve():
        while not stop.is_set():
            try:
                conn, _ = server.accept()
            except OSError:
                continue
            kept.append(conn)
            if request.param == "http":
                conn.sendall(b"HTTP/1.1 400 Bad Request\r\nContent-Length: 0\r\n\r\n" * 4)
    thread = threading.Thread(target=serve, daemon=True)
    thread.start()
    yield f"tcp://127.0.0.1:{server.getsockname()[1]}", request.param
    stop.set()
    thread.join()
    for conn in kept + [server]:
        conn.close()


def test_an_address_that_is_no_dask_scheduler_is_exit_2(fake_scheduler, hang_fmu, toy_dir,
                                                        tmp_path):
    pytest.importorskip("distributed")
    address, kind = fake_scheduler
    wall = time.monotonic()
    proc = subprocess.run(
        [PYTHON, "-m", "cosim", "sweep", str(_spec(tmp_path, hang_fmu)), "--out",
         str(tmp_path / "out"), "--executor", "dask", "--scheduler", address, "--fmu-dir",
         str(toy_dir)], capture_output=True, text=True, timeout=120)
    wall = time.monotonic() - wall
    print(f"fake scheduler ({kind}): exit after {wall:.1f} s")
    why = "no answer" if kind == "silent" else "it speaks another protocol"
    assert proc.returncode == 2, proc.stderr
    assert proc.stderr.strip() == (f"python -m cosim sweep: error: {address} does not answer as "
                                   f"a Dask scheduler within 5 s ({why})")
    assert wall < 5 + MARGIN_S


# --- the pytest plugin ----------------------------------------------------------------------------
def test_the_pytest_plugin_reports_a_stuck_run_as_a_timeout(hang_fmu, toy_dir, tmp_path):
    (tmp_path / "test_user.py").write_text(textwrap.dedent(f"""
        from cosim.testing import assert_ok

        def test_stuck(cosim_run):
            result = cosim_run(controller={str(hang_fmu)!r}, stop_time=1.0, step_size={H},
                               overrides={{"controller.hang_time": {HANG_T}}})
            assert len(result) == {ROWS_BEFORE_HANG}
            assert_ok(result)
    """))
    clean = {k: v for k, v in os.environ.items()
             if not k.startswith("COSIM_") and k != "PYTEST_ADDOPTS"}
    wall = time.monotonic()
    proc = subprocess.run([PYTHON, "-m", "pytest", "-q", "-p", "no:cacheprovider",
                           "--basetemp", str(tmp_path / "basetemp"), "--cosim-fmu-dir",
                           str(toy_dir), "--cosim-call-timeout", "2", "test_user.py"],
                          capture_output=True, text=True, cwd=tmp_path, timeout=300, env=clean)
    wall = time.monotonic() - wall
    assert proc.returncode == 1, proc.stdout[-3000:]
    assert "1 failed" in proc.stdout
    assert f"the co-simulation failed: {_timeout_status(2.0)}" in proc.stdout
    assert wall < 2.0 + MARGIN_S + 10, wall      # + a pytest session's start


# --- out of memory ---------------------------------------------------------------------------------
def test_an_fmu_out_of_memory_says_so(hang_fmu, toy_dir, tmp_path):
    with pytest.raises(cosim.CosimError) as info:
        cosim.run(**_hanging(hang_fmu, toy_dir, overrides={"controller.hang_time": HANG_T,
                                                           "controller.mode": 1}))
    assert str(info.value) == ("controller.doStep failed at t=0.3 s: out of memory "
                               "(MemoryError() in the FMU)")


def test_an_fmu_at_the_address_space_limit_says_out_of_memory(hang_fmu, toy_dir, tmp_path):
    import resource

    def limit():        # 3 GiB: the run itself needs about 1.5 GiB of address space
        resource.setrlimit(resource.RLIMIT_AS, (3 << 30, 3 << 30))
    proc = subprocess.run(
        [PYTHON, "-m", "cosim", "run", "--controller", str(hang_fmu), "--fmu-dir", str(toy_dir),
         "--set", f"controller.hang_time={HANG_T}", "--set", "controller.mode=2",
         "--stop-time", "1", "--step-size", str(H), "--out", str(tmp_path / "out"),
         "--no-plots", "--quiet"], capture_output=True, text=True, timeout=120,
        preexec_fn=limit)
    assert proc.returncode == 1, proc.stderr
    assert proc.stderr.startswith("python -m cosim: failed: controller.doStep failed at t=0.3 "
                                  "s: out of memory (the simulation process reached its "
                                  "address-space limit RLIMIT_AS of 3 GiB"), proc.stderr


# --- a Dask scheduler of our own: a cancelled run ends on its worker -----------------------------
@pytest.mark.slow
def test_a_stopped_sweep_frees_the_dask_worker_for_the_next(hang_fmu, toy_dir, tmp_path):
    """The sweep is stopped while its run is stuck on a worker of a scheduler we started: the
    task's helper and its child end there, and the next sweep runs on that one worker (it
    hung: the worker stayed blocked in the stuck run)."""
    pytest.importorskip("distributed")
    import json
    env = {**os.environ, "PYTHONPATH": str(REPO), "TMPDIR": str(tmp_path)}
    file = tmp_path / "scheduler.json"
    procs = [subprocess.Popen([PYTHON, "-m", "distributed.cli.dask_scheduler", "--host",
                               "127.0.0.1", "--port", "0", "--no-dashboard",
                               "--scheduler-file", str(file)], env=env,
                              stderr=subprocess.DEVNULL, start_new_session=True)]
    try:
        end = time.monotonic() + 60
        while not file.exists() or not file.read_text().strip():
            assert time.monotonic() < end
            time.sleep(0.05)
        address = json.loads(file.read_text())["address"]
        procs.append(subprocess.Popen([PYTHON, "-m", "distributed.cli.dask_worker", address,
                                       "--nthreads", "1", "--nworkers", "1", "--no-dashboard",
                                       "--local-directory", str(tmp_path)], env=env,
                                      stderr=subprocess.DEVNULL, start_new_session=True))

        def start(grid: str, out: Path) -> subprocess.Popen:
            return subprocess.Popen(
                [PYTHON, "-m", "cosim", "sweep", str(_spec(tmp_path, hang_fmu, grid)), "--out",
                 str(out), "--executor", "dask", "--scheduler", address, "--fmu-dir",
                 str(toy_dir), "--no-report", "--call-timeout", "0"],
                stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                start_new_session=True)
        first = start("[100, 0.3]", tmp_path / "first")
        try:
            _wait_stuck(first, tmp_path / "first")
            worker = psutil.Process(procs[1].pid)
            stuck = worker.children(recursive=True)
            assert len(stuck) >= 3          # the worker process, its helper, the run's child
            helpers = [p for p in stuck if "helper_main" in " ".join(p.cmdline())]
            victims = helpers + [c for h in helpers for c in h.children(recursive=True)]
            assert len(victims) >= 2        # the helper and the stuck run's supervised child
            os.killpg(first.pid, signal.SIGINT)
            first.communicate(timeout=MARGIN_S)
        finally:
            if first.poll() is None:
                os.killpg(first.pid, signal.SIGKILL)
                first.communicate()
        assert first.returncode == 130
        # the helper (and with it the run's child) ends on the worker itself
        assert not _gone(victims, MARGIN_S)
        second = start("[100]", tmp_path / "second")
        try:
            _, stderr = second.communicate(timeout=60)   # + a Dask client's start-up
        finally:
            if second.poll() is None:
                os.killpg(second.pid, signal.SIGKILL)
                second.communicate()
        assert second.returncode == 0, stderr
        assert (tmp_path / "second" / "runs.csv").read_text().count(",ok,") == 1
    finally:
        for proc in procs:
            with_group = proc.poll() is None
            if with_group:
                os.killpg(proc.pid, signal.SIGKILL)
            proc.wait()
