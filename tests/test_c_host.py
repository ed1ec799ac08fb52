"""A non-Python FMI host (tests/c_host/fmi2_host.c) runs the FMUs and equals our master.

The C host is compiled with the system C compiler, loads libpython the two ways the README tells
a non-Python tool (dlopen with RTLD_GLOBAL from a path on its command line, and LD_PRELOAD), takes
the recipe that ``python -m cosim host-env`` prints (cosim.engine.host_env), and runs Case 2
with Jacobi on libcosim's integer-nanosecond clock. Its CSV must equal the result.csv of
``python -m cosim run --case 2 --algorithm jacobi --clock libcosim`` run in a fresh process, bit
for bit. The system it runs (instances, parameters, connections, step order) is
``cosim.default_system``, written as the host's plain-text configuration with the value
references from fmpy.read_model_description.
"""

from __future__ import annotations

import os
import shlex
import shutil
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

REPO = Path(__file__).resolve().parents[1]
HOST_SOURCE = REPO / "tests" / "c_host" / "fmi2_host.c"

CASE = 2
STOP_TIME = 8.0     # [s], the whole Case 2: grasp 2 s, disturbance step 3 s, mass step 4 s
STEP_SIZE = 1e-3    # [s]
RUN_TIMEOUT = 600   # [s] per process, generous for a loaded 2-core machine


# --- fixtures ------------------------------------------------------------------------------
@pytest.fixture(scope="session")
def c_host(tmp_path_factory) -> Path:
    """The compiled host (skips when the machine has no C compiler)."""
    cc = shutil.which("cc") or shutil.which("gcc") or shutil.which("clang")
    if cc is None:
        pytest.skip("no C compiler (cc, gcc or clang) on PATH to build tests/c_host/fmi2_host.c")
    exe = tmp_path_factory.mktemp("c_host") / "fmi2_host"
    cmd = [cc, "-std=c99", "-O2", "-Wall", "-Wextra", "-pedantic", "-o", str(exe),
           str(HOST_SOURCE), "-ldl", "-lm"]
    proc = subprocess.run(cmd, capture_output=True, text=True, timeout=RUN_TIMEOUT)
    assert proc.returncode == 0, f"{' '.join(cmd)} failed:\n{proc.stderr}"
    if proc.stderr:
        print(f"compiler warnings:\n{proc.stderr}")
    return exe


@pytest.fixture(scope="session")
def recipe() -> dict:
    """{LD_PRELOAD, PYTHONPATH} as printed by ``python -m cosim host-env`` in a fresh
    interpreter."""
    proc = subprocess.run([sys.executable, "-m", "cosim", "host-env"],
                          capture_output=True, text=True, timeout=RUN_TIMEOUT, cwd=REPO)
    assert proc.returncode == 0, proc.stderr
    env = {}
    for line in proc.stdout.splitlines():
        words = shlex.split(line)
        assert words[0] == "export" and len(words) == 2, line
        name, _, value = words[1].partition("=")
        env[name] = value
    assert set(env) == {"LD_PRELOAD", "PYTHONPATH"}, proc.stdout
    return env


@pytest.fixture(scope="session")
def case2_config(fmu_dir, unzipped, tmp_path_factory) -> Path:
    """The host's configuration of Case 2 (default_system), the FMUs unzipped once."""
    import cosim

    system = cosim.default_system(case=CASE, controller="fnn-bsmc", fmu_dir=fmu_dir)
    dirs = {name: folder for name, (folder, _md) in unzipped.items()}
    path = tmp_path_factory.mktemp("c_host_config") / "case2.cfg"
    write_config(system, dirs, path, STOP_TIME, STEP_SIZE)
    return path


@pytest.fixture(scope="session")
def reference_csv(fmu_dir, tmp_path_factory) -> Path:
    """result.csv of ``python -m cosim run ... --algorithm jacobi --clock libcosim`` (fresh
    process, as a user runs it)."""
    out = tmp_path_factory.mktemp("cosim_jacobi_libcosim")
    cmd = [sys.executable, "-m", "cosim", "run", "--case", str(CASE), "--algorithm", "jacobi",
           "--clock", "libcosim", "--stop-time", repr(STOP_TIME), "--step-size",
           repr(STEP_SIZE), "--fmu-dir", str(fmu_dir), "--out", str(out), "--quiet"]
    t0 = time.perf_counter()
    proc = subprocess.run(cmd, capture_output=True, text=True, timeout=RUN_TIMEOUT, cwd=REPO)
    print(f"python -m cosim run: {time.perf_counter() - t0:.2f} s wall")
    assert proc.returncode == 0, proc.stderr
    return out / "result.csv"


# --- helpers -------------------------------------------------------------------------------
def write_config(system, unzipped_dirs: dict, path: Path, stop_time: float,
                 step_size: float, start_time: float = 0.0) -> Path:
    """Write ``system`` (a cosim System) as fmi2_host's configuration (see fmi2_host.c).

    ``unzipped_dirs`` maps an FMU's file stem to its unzipped folder. The clock is libcosim's:
    integer nanoseconds, as cosim.engine.master._time_grid(clock="libcosim").
    """
    from fmpy import read_model_description

    h_ns, t0_ns = round(step_size * 1e9), round(start_time * 1e9)
    n_steps = round(stop_time / step_size)
    lines = ["fmi2_host_config\t1", f"clock\t{t0_ns}\t{h_ns}\t{n_steps}"]
    described = {}
    for inst in system.instances:
        md = read_model_description(str(inst.fmu))
        described[inst.name] = {v.name: v for v in md.modelVariables}
        folder = Path(unzipped_dirs[Path(inst.fmu).stem]).resolve()
        lines.append("\t".join(("instance", inst.name, str(folder),
                                md.coSimulation.modelIdentifier, md.guid)))
    for inst in system.instances:
        for name, value in inst.parameters.items():
            var = described[inst.name][name]
            text = {"Real": lambda v: repr(float(v)), "Integer": lambda v: str(int(v)),
                    "Enumeration": lambda v: str(int(v)),
                    "Boolean": lambda v: "1" if v else "0", "String": str}[var.type](value)
            kind = "Integer" if var.type == "Enumeration" else var.type
            lines.append("\t".join(("parameter", inst.name, str(var.valueReference), kind,
                                    text)))
    for inst in system.instances:
        for var in described[inst.name].values():
            if var.causality == "output":
                assert var.type == "Real", f"{inst.name}.{var.name}: the host reads Reals only"
                lines.append("\t".join(("output", inst.name, str(var.valueReference),
                                        f"{inst.name}.{var.name}")))
    for c in system.connections:
        lines.append("\t".join(("connection", c.src,
                                str(described[c.src][c.src_var].valueReference), c.dst,
                                str(described[c.dst][c.dst_var].valueReference))))
    lines.append("\t".join(("order", *system.step_order)))
    path.write_text("\n".join(lines) + "\n")
    return path


def host_environment(**variables) -> dict:
    """os.environ without LD_PRELOAD and PYTHONPATH, plus ``variables``."""
    env = {k: v for k, v in os.environ.items() if k not in ("LD_PRELOAD", "PYTHONPATH")}
    env.update(variables)
    return env


def run_host(c_host: Path, args: list, env: dict, cwd: Path) -> tuple:
    """(CompletedProcess, wall time [s]) of one run of the host."""
    t0 = time.perf_counter()
    proc = subprocess.run([str(c_host), *map(str, args)], capture_output=True, text=True,
                          env=env, cwd=cwd, timeout=RUN_TIMEOUT)
    return proc, time.perf_counter() - t0


def read_csv(path: Path) -> tuple:
    """(column names, float64 array) of a CSV with a header line."""
    with open(path) as f:
        columns = f.readline().rstrip("\n").split(",")
    data = np.loadtxt(path, delimiter=",", skiprows=1, dtype=np.float64, ndmin=2)
    return columns, data


def assert_bit_identical(host_csv: Path, reference_csv: Path) -> None:
    columns, data = read_csv(host_csv)
    ref_columns, ref = read_csv(reference_csv)
    assert columns == ref_columns
    assert data.shape == ref.shape == (round(STOP_TIME / STEP_SIZE) + 1, len(columns))
    diff = np.abs(data - ref)
    where = np.unravel_index(np.argmax(diff), diff.shape)
    print(f"{data.shape[0]} rows x {data.shape[1]} columns, max |diff| = {diff.max():.3g}"
          + (f" ({columns[where[1]]} at t = {ref[where[0], 0]:.3f} s)" if diff.max() else ""))
    assert np.array_equal(data, ref), (
        f"max |diff| {diff.max():.3g} in {columns[where[1]]} at t = {ref[where[0], 0]} s")
    # the bits themselves (np.array_equal takes -0.0 == 0.0)
    assert np.array_equal(data.view(np.uint64), ref.view(np.uint64))
    # and the run is Case 2 through its events: the load-mass step at 4 s is in it
    mass = data[:, columns.index("disturbance.load_mass")]
    assert mass[0] != mass[-1] and len(np.unique(mass)) == 2


def one_line(stderr: str) -> str:
    """The host's own failure line (FMU log lines start with '[')."""
    lines = [ln for ln in stderr.splitlines() if ln.startswith("fmi2_host:")]
    assert len(lines) == 1, stderr
    return lines[0]


# --- the comparison ------------------------------------------------------------------------
@pytest.mark.slow
def test_c_host_dlopen_libpython_equals_cosim_jacobi(c_host, recipe, case2_config,
                                                     reference_csv, tmp_path):
    """--libpython PATH: the host dlopens libpython with RTLD_GLOBAL before the FMUs."""
    out = tmp_path / "host.csv"
    env = host_environment(PYTHONPATH=recipe["PYTHONPATH"])
    proc, wall = run_host(c_host, ["--libpython", recipe["LD_PRELOAD"], case2_config, out],
                          env, tmp_path)
    print(f"fmi2_host --libpython: {wall:.2f} s wall")
    assert proc.returncode == 0, proc.stderr[-4000:]
    assert "fmi2_host:" not in proc.stderr, proc.stderr[-4000:]
    assert_bit_identical(out, reference_csv)


@pytest.mark.slow
def test_c_host_ld_preload_equals_cosim_jacobi(c_host, recipe, case2_config, reference_csv,
                                               tmp_path):
    """LD_PRELOAD and PYTHONPATH exactly as `python -m cosim host-env` prints them."""
    out = tmp_path / "host.csv"
    proc, wall = run_host(c_host, [case2_config, out], host_environment(**recipe), tmp_path)
    print(f"fmi2_host with LD_PRELOAD: {wall:.2f} s wall")
    assert proc.returncode == 0, proc.stderr[-4000:]
    assert "fmi2_host:" not in proc.stderr, proc.stderr[-4000:]
    assert_bit_identical(out, reference_csv)


# --- failures are clean: non-zero exit, one line, no crash ---------------------------------
def test_c_host_without_libpython_fails_cleanly(c_host, recipe, case2_config, tmp_path):
    proc, _ = run_host(c_host, [case2_config, tmp_path / "host.csv"],
                       host_environment(PYTHONPATH=recipe["PYTHONPATH"]), tmp_path)
    assert proc.returncode == 1, proc.stderr     # an exit, not a signal (negative)
    line = one_line(proc.stderr)
    assert "plant: cannot load" in line and "undefined symbol" in line, line
    assert "libpython is not loaded" in line and "--libpython" in line, line


def test_c_host_bad_libpython_path_fails_cleanly(c_host, case2_config, tmp_path):
    proc, _ = run_host(c_host, ["--libpython", tmp_path / "libpython-missing.so", case2_config,
                                tmp_path / "host.csv"], host_environment(), tmp_path)
    assert proc.returncode == 1, proc.stderr
    assert "cannot load libpython" in one_line(proc.stderr)


def test_c_host_without_numpy_fails_cleanly(c_host, recipe, case2_config, tmp_path):
    """An interpreter that cannot import numpy: fmi2Instantiate fails, the host says so."""
    fake = tmp_path / "no_numpy" / "numpy"
    fake.mkdir(parents=True)
    (fake / "__init__.py").write_text(
        "raise ModuleNotFoundError(\"No module named 'numpy' (hidden by the test)\")\n")
    env = host_environment(PYTHONPATH=str(fake.parent))
    proc, _ = run_host(c_host, ["--libpython", recipe["LD_PRELOAD"], case2_config,
                                tmp_path / "host.csv"], env, tmp_path)
    assert proc.returncode == 1, proc.stderr
    line = one_line(proc.stderr)
    assert line.startswith("fmi2_host: plant.instantiate failed at t=0 s"), line
    assert "numpy" in proc.stderr


def test_c_host_reports_a_rejected_parameter(c_host, recipe, fmu_dir, unzipped, tmp_path):
    """A failing fmi2 call (a parameter the plant rejects, now at exitInitializationMode): one
    line naming the instance and the call with the FMU's own reason (from the logger); the CSV
    holds the rows so far: here only the header."""
    import cosim

    system = cosim.default_system(case=CASE, fmu_dir=fmu_dir, overrides={"plant.m[1]": -1.0})
    config = write_config(system, {n: d for n, (d, _md) in unzipped.items()},
                          tmp_path / "bad.cfg", 0.01, STEP_SIZE)
    proc, _ = run_host(c_host, ["--libpython", recipe["LD_PRELOAD"], config,
                                tmp_path / "host.csv"],
                       host_environment(PYTHONPATH=recipe["PYTHONPATH"]), tmp_path)
    assert proc.returncode == 1, proc.stderr
    line = one_line(proc.stderr)
    assert line.startswith("fmi2_host: plant.") and " failed at t=0 s: " in line, line
    assert "m[1]" in line, line
    assert (tmp_path / "host.csv").read_text().count("\n") == 1


@pytest.mark.parametrize("text, message", [
    ("", "needs the header"),
    ("nonsense\t1\n", "expected 'fmi2_host_config<TAB>1' first"),
    ("fmi2_host_config\t1\nclock\t0\t0\t10\n", "clock: expected"),
    ("fmi2_host_config\t1\nclock\t0\t1000000\t10\nbogus\n", "unknown record"),
    ("fmi2_host_config\t1\nclock\t0\t1000000\t10\ninstance\ta\t/x\tA\tg\n"
     "output\ta\t1\ta.y\nconnection\ta\t2\ta\t3\n", "the source is not a listed output"),
    ("fmi2_host_config\t1\nclock\t0\t1000000\t10\ninstance\ta\t/x\tA\tg\n",
     "order must name every instance once"),
])
def test_c_host_rejects_a_bad_configuration(c_host, tmp_path, text, message):
    config = tmp_path / "bad.cfg"
    config.write_text(text)
    proc, _ = run_host(c_host, [config, tmp_path / "host.csv"], host_environment(), tmp_path)
    assert proc.returncode == 2, proc.stderr
    assert message in one_line(proc.stderr)


def test_c_host_usage(c_host, tmp_path):
    proc, _ = run_host(c_host, [], host_environment(), tmp_path)
    assert proc.returncode == 2 and proc.stderr.startswith("usage: fmi2_host")
