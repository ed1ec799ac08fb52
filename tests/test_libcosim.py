"""The libcosim engine (cosim/engine/libcosim.py) against the fmpy master, and Jacobi vs
Gauss-Seidel on the recorded columns.

Oracles and tolerances:
- libcosim is an independent FMI engine. Given the same SSP system, the fmpy master with
  ``algorithm="jacobi", clock="libcosim"`` performs the same FMI calls with the same arguments
  in the same order per FMU, so every recorded value must be *bit-identical* (tolerance 0; the
  sliding-mode loop would amplify any last-bit difference to ~1e-3 rad, docs/fmi_notes.md §1).
  The run goes past t_grasp = 2 s so the grasp switch and the carry phase are covered.
- The one-step torque delay of Jacobi is shown on the recorded rows with the pure math package
  (no FMI): the BSMC law applied to row k gives controller.tau of row k+1 in both algorithms,
  and the plant stepped from row k reproduces row k+1 bit for bit only with the torque of row k
  under Jacobi, of row k+1 under Gauss-Seidel.
"""

from __future__ import annotations

import json
import sys

import numpy as np
import pytest

pytest.importorskip("libcosimpy")

import cosim  # noqa: E402
from cosim.cli.main import main  # noqa: E402
from cosim.engine.libcosim import simulate as simulate_libcosim  # noqa: E402
from cosim.robot.system import default_system  # noqa: E402
from cosim.engine.errors import ConfigurationError, CosimError  # noqa: E402
from cosim.engine.master import simulate  # noqa: E402

H = 1e-3
STOP = 2.3   # [s] past t_grasp = 2 s: approach, grasp switch, carry


def _plant_columns(result) -> list:
    return [i for i, c in enumerate(result.columns) if c.startswith("plant.")]


@pytest.mark.parametrize("case", [1, 2])
@pytest.mark.parametrize("controller", ["fnn-bsmc", "bsmc"])
def test_libcosim_equals_fmpy_jacobi_on_its_clock(fmu_dir, case, controller):
    system = default_system(case, controller, fmu_dir)
    ours = simulate(system, STOP, H, "jacobi", clock="libcosim")
    theirs = simulate_libcosim(system, STOP, H)
    assert theirs.columns == ours.columns
    assert theirs.status == "ok" and len(theirs) == round(STOP / H) + 1
    plant = _plant_columns(ours)
    diff = np.abs(theirs.data[:, plant] - ours.data[:, plant]).max()
    assert diff <= 1e-9, f"plant outputs differ by {diff:.3g}"
    np.testing.assert_array_equal(theirs.data, ours.data)  # in fact bit-identical, every column


def test_libcosim_clock_matters(fmu_dir):
    """The same Jacobi run on the step-count clock (t = k h, constant h) is *not* libcosim's:
    the last-bit time differences reach the outputs (why clock="libcosim" exists)."""
    system = default_system(2, "bsmc", fmu_dir)
    step_count = simulate(system, STOP, H, "jacobi", clock="step-count")
    theirs = simulate_libcosim(system, STOP, H)
    assert not np.array_equal(step_count.data[:, 1:], theirs.data[:, 1:])


def test_overrides_reach_libcosim_inline(fmu_dir):
    """--set values are bound inline in the SSP that libcosim loads, and take effect."""
    overrides = {"plant.m[1]": 1.2, "controller.c1_nominal": 7.0, "disturbance.noise_seed": 7}
    system = default_system(1, "fnn-bsmc", fmu_dir, overrides)
    theirs = simulate_libcosim(system, 0.3, H)
    np.testing.assert_array_equal(theirs.data,
                                  simulate(system, 0.3, H, "jacobi", clock="libcosim").data)
    nominal = simulate_libcosim(default_system(1, "fnn-bsmc", fmu_dir), 0.3, H)
    assert not np.array_equal(theirs["plant.q[1]"], nominal["plant.q[1]"])


def test_failure_in_libcosim_names_instance_time_and_keeps_rows(fmu_dir):
    system = default_system(2, "bsmc", fmu_dir, {"plant.max_joint_speed": 0.05})
    with pytest.raises(CosimError) as fmpy_err:
        simulate(system, 0.5, H, "jacobi", clock="libcosim")
    with pytest.raises(CosimError) as lc_err:
        simulate_libcosim(system, 0.5, H)
    err = lc_err.value
    assert (err.instance, err.call) == ("plant", "doStep")
    assert err.time == fmpy_err.value.time and "max_joint_speed" in err.reason
    assert str(err) == str(fmpy_err.value)
    np.testing.assert_array_equal(err.result.data, fmpy_err.value.result.data)


# --- API and command line ----------------------------------------------------------------------

def test_cli_libcosim_writes_the_same_files(fmu_dir, tmp_path, capsys):
    args = ["run", "--case", "1", "--controller", "bsmc", "--stop-time", "0.2", "--quiet",
            "--fmu-dir", str(fmu_dir)]
    assert main(args + ["--engine", "libcosim", "--out", str(tmp_path / "lc")]) == 0
    assert main(args + ["--algorithm", "jacobi", "--clock", "libcosim",
                        "--out", str(tmp_path / "fm")]) == 0
    lc, fm = tmp_path / "lc", tmp_path / "fm"
    assert (lc / "result.csv").read_bytes() == (fm / "result.csv").read_bytes()
    assert {p.name for p in fm.iterdir()} | {"system.ssp"} == {p.name for p in lc.iterdir()}
    m_lc, m_fm = (json.loads((d / "metrics.json").read_text()) for d in (lc, fm))
    assert set(m_lc) == set(m_fm)
    assert (m_lc["engine"], m_lc["algorithm"], m_lc["clock"]) == ("libcosim", "jacobi",
                                                                  "libcosim")
    for key in ("rmse", "max_abs_error", "settling_time", "iae", "control_effort"):
        assert m_lc[key] == m_fm[key]


def test_api_engine_keyword(fmu_dir):
    r = cosim.run(case=2, controller="bsmc", stop_time=0.05, fmu_dir=fmu_dir,
                  engine="libcosim")
    assert r.metrics["engine"] == "libcosim" and r.metrics["algorithm"] == "jacobi"
    with pytest.raises(ConfigurationError, match="gauss-seidel.*libcosim"):
        cosim.run(stop_time=0.05, fmu_dir=fmu_dir, engine="libcosim", algorithm="gauss-seidel")
    with pytest.raises(ConfigurationError, match="engine='ode'"):
        cosim.run(stop_time=0.05, fmu_dir=fmu_dir, engine="ode")
    assert cosim.run(stop_time=0.05, fmu_dir=fmu_dir).metrics["algorithm"] == "gauss-seidel"


def test_cli_gauss_seidel_with_libcosim_is_an_error(fmu_dir, tmp_path, capsys):
    code = main(["run", "--engine", "libcosim", "--algorithm", "gauss-seidel", "--stop-time",
                 "0.05", "--fmu-dir", str(fmu_dir), "--out", str(tmp_path)])
    err = capsys.readouterr().err
    assert code == 2 and err.count("\n") == 1 and "gauss-seidel" in err
    assert not (tmp_path / "result.csv").exists()


def test_cli_without_libcosimpy_says_how_to_install(fmu_dir, tmp_path, capsys, monkeypatch):
    for name in [m for m in sys.modules if m.startswith("libcosimpy")]:
        monkeypatch.delitem(sys.modules, name)
    monkeypatch.setitem(sys.modules, "libcosimpy", None)   # import libcosimpy -> ImportError
    code = main(["run", "--engine", "libcosim", "--stop-time", "0.05", "--fmu-dir",
                 str(fmu_dir), "--out", str(tmp_path)])
    err = capsys.readouterr().err
    assert code == 2 and err.count("\n") == 1 and "pip install .[libcosim]" in err


# --- Jacobi vs Gauss-Seidel: a one-step delay of the torque -------------------------------------

@pytest.fixture(scope="module")
def both_algorithms(fmu_dir):
    system = default_system(2, "bsmc", fmu_dir)
    return {a: simulate(system, 0.3, H, a) for a in ("jacobi", "gauss-seidel")}


def _row_inputs(r, k) -> list:
    """The controller's inputs q, qd, q_ref, qd_ref, qdd_ref as recorded in row k."""
    return [r.vector(name + "[{}]")[k] for name in ("plant.q", "plant.qd", "trajectory.q_ref",
                                                     "trajectory.qd_ref", "trajectory.qdd_ref")]


@pytest.mark.parametrize("algorithm", ["jacobi", "gauss-seidel"])
def test_controller_computes_tau_of_row_k_plus_1_from_row_k(both_algorithms, algorithm):
    from dualarm.bsmc import BsmcController
    from dualarm.params import BsmcParams

    r = both_algorithms[algorithm]
    law = BsmcController(BsmcParams())
    tau = r.vector("controller.tau[{}]")
    for k in range(0, len(r) - 1, 7):
        expected = law.step(r.time[k], H, *_row_inputs(r, k)).tau
        np.testing.assert_array_equal(tau[k + 1], expected)


def _plant_step(r, k, tau):
    """q, qd at row k+1 of the plant stepped from row k's recorded state with torque ``tau``."""
    from dualarm.params import RobotParams
    from dualarm.plant import RobotPlant

    plant = RobotPlant(RobotParams(), n_substeps=4)
    plant.set_state({"q": r.vector("plant.q[{}]")[k], "qd": r.vector("plant.qd[{}]")[k],
                     "qdd": r.vector("plant.qdd[{}]")[k], "F": r.vector("plant.F[{}]")[k],
                     "slip_margin": r.vector("plant.slip_margin[{}]", (1, 2))[k],
                     "t": r.time[k]})
    plant.step(r.time[k], H, tau,   # the step-count clock: doStep(k h, h)
               r.vector("disturbance.tau_dist[{}]")[k], r["disturbance.load_mass"][k])
    return np.concatenate([plant.q, plant.qd])


@pytest.mark.parametrize("algorithm, lag", [("jacobi", 0), ("gauss-seidel", 1)])
def test_plant_torque_is_one_step_older_under_jacobi(both_algorithms, algorithm, lag):
    """Over [t_k, t_k+1) the plant holds controller.tau of row k + lag: lag 0 (computed from
    row k-1) under Jacobi, lag 1 (computed from row k) under Gauss-Seidel."""
    r = both_algorithms[algorithm]
    tau = r.vector("controller.tau[{}]")
    state = np.column_stack([r.vector("plant.q[{}]"), r.vector("plant.qd[{}]")])
    for k in range(1, len(r) - 2, 11):
        np.testing.assert_array_equal(_plant_step(r, k, tau[k + lag]), state[k + 1])
        assert not np.array_equal(_plant_step(r, k, tau[k + 1 - lag]), state[k + 1])


def test_jacobi_and_gauss_seidel_differ(both_algorithms):
    """The delay changes the trajectory (by ~1e-3 rad at 0.3 s; measured at 8 s: docs)."""
    q = {a: r.vector("plant.q[{}]") for a, r in both_algorithms.items()}
    diff = np.abs(q["jacobi"] - q["gauss-seidel"]).max()
    assert 0 < diff < 0.05


# --- the documented libcosimpy example ----------------------------------------------------------

def test_docs_libcosimpy_example_runs(fmu_dir, tmp_path, capsys):
    """docs/other_tools.md's libcosimpy example, run as written on a freshly built case2.ssp."""
    import re
    from pathlib import Path

    import build_fmus  # loaded by conftest's fmu_paths fixture (sys.modules)

    doc = (Path(__file__).resolve().parents[1] / "docs" / "other_tools.md").read_text()
    (code,) = [b for b in re.findall(r"```python\n(.*?)```", doc, re.S)
               if "from libcosimpy" in b]
    ssp = build_fmus.build_ssp(fmu_dir, tmp_path)["case2"]
    assert 'SSP = "build/ssp/case2.ssp"' in code
    namespace: dict = {}
    exec(compile(code.replace("build/ssp/case2.ssp", ssp.as_posix()), "other_tools.md", "exec"),
         namespace)
    assert "q(2 s) =" in capsys.readouterr().out
    reference = cosim.run(case=2, stop_time=2.0, fmu_dir=fmu_dir, algorithm="jacobi",
                          clock="libcosim")
    assert namespace["q"] == reference.vector("plant.q[{}]")[-1].tolist()
    # With the execution gone, libcosimpy deletes its FMU folders, whose modules this process
    # imported; an FMU that bundles the same package (BSMC: dualarm_<tag>.bsmc was never
    # imported) still runs.
    import gc
    namespace.clear()
    gc.collect()
    assert cosim.run(controller="bsmc", stop_time=0.05, fmu_dir=fmu_dir).ok


# --- a fresh process, as a user runs it ------------------------------------------------------


@pytest.mark.parametrize("command", [
    ["-m", "cosim", "run", "--engine", "libcosim", "--case", "2", "--stop-time", "0.2"],
    ["-m", "cosim", "compare", "--engine", "libcosim", "--case", "2", "--stop-time", "0.2"],
    ["-c", "import sys, cosim; r = cosim.run(engine='libcosim', stop_time=0.2, "
           "fmu_dir=sys.argv[sys.argv.index('--fmu-dir') + 1]); "
           "print('status', r.status, r.metrics['max_abs_error'])"]],
    ids=["run", "compare", "api"])
def test_libcosim_engine_in_a_fresh_process(fmu_dir, tmp_path, command):
    """The README's libcosim commands in a new interpreter (a test process that has already
    imported dualarm once hid a ModuleNotFoundError here: the FMUs' code was imported from
    libcosim's temporary folder under the name that cosim then imported, after the folder was
    gone). The FMUs now bundle their code under content-tagged names."""
    import subprocess
    import sys as _sys

    args = [*command, "--fmu-dir", str(fmu_dir)]
    if command[0] == "-m":
        args += ["--out", str(tmp_path / "out"), "--quiet"]
    p = subprocess.run([_sys.executable, *args], cwd=tmp_path, capture_output=True, text=True,
                       timeout=300)
    assert p.returncode == 0, p.stderr
    assert "Traceback" not in p.stderr
    if command[0] == "-c":
        assert p.stdout.startswith("status ok"), p.stdout
