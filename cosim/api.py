"""The dual-arm robot's runs on the generic layer: ``run``, ``compare`` and ``run_system``.

``run_system`` runs any System on an engine, adds the metrics (the generic ones of
cosim.results and, when the robot's columns are there, the tracking metrics) and writes the
files. ``run`` and ``compare`` build the robot's default system (cosim.dualarm_system) first.
"""

from __future__ import annotations

import logging
import sys
from pathlib import Path
from typing import Any, Mapping

from . import dualarm_system as robot
from .errors import ConfigurationError, CosimError
from .master import simulate
from .options import check_run_options, resolve_algorithm, resolve_clock
from .results import Result, run_metrics
from .system import System

_log = logging.getLogger(__name__)


def _progress_printer(label: str):
    """Progress for runs longer than about 2 s of wall time: a bar on a TTY, else lines."""
    tty = sys.stderr.isatty()

    def report(fraction: float, t: float, wall: float) -> None:
        if wall / fraction < 2.0:  # projected run shorter than ~2 s: stay silent
            return
        if tty:
            bar = "#" * round(20 * fraction)
            end = "\n" if fraction >= 1.0 else ""
            sys.stderr.write(f"\r{label} [{bar:<20}] {fraction:4.0%} t={t:.3f} s "
                             f"{wall:.1f} s wall{end}")
            sys.stderr.flush()
        else:
            print(f"{label}: {fraction:.0%} (t={t:.3f} s, {wall:.1f} s wall)", flush=True)
    return report


def run_system(system: System, stop_time: float = 8.0, step_size: float = 1e-3,
               algorithm: str | None = None, out: str | Path | None = None,
               quiet: bool = True, clock: str = "step-count", t_grasp: float | None = None,
               label: str = "cosim", plots: bool = True, engine: str = "fmpy",
               metadata: Mapping[str, Any] | None = None) -> Result:
    """Simulate any ``System``, add metrics, and write the files to ``out`` (None: no files).

    ``metadata`` (e.g. the case and the controller) is added to the metrics before they are
    written, also for a failed run.

    ``engine`` 'fmpy' (this package's master) or 'libcosim' (cosim.libcosim_engine: the system
    as an SSP file, run by libcosim, Jacobi on its nanosecond clock; with ``out`` the SSP is kept
    as ``out/system.ssp``). ``algorithm`` None is the engine's default (gauss-seidel for fmpy).
    On a failure during the run the partial result is written (with its status) and the
    ``CosimError`` is re-raised; ``error.result`` holds the rows so far.
    """
    algorithm = resolve_algorithm(engine, algorithm)
    clock = resolve_clock(engine, clock)
    if out is not None:
        out = prepare_out(out)
    if t_grasp is None:
        t_grasp = robot.grasp_time(system)
    progress = None if quiet else _progress_printer(label)
    error = None
    try:
        if engine == "libcosim":
            from .libcosim_engine import simulate as simulate_libcosim
            result = simulate_libcosim(system, stop_time, step_size, progress=progress,
                                       ssp_path=None if out is None else out / "system.ssp")
        else:
            result = simulate(system, stop_time, step_size, algorithm, clock=clock,
                              progress=progress)
    except CosimError as err:
        error, result = err, err.result
    result.metrics = run_metrics(result)
    result.metrics.update(robot.tracking_metrics(result, t_grasp))
    result.metrics.update(algorithm=algorithm, step_size=step_size, stop_time=stop_time,
                          clock=clock, engine=engine, **(metadata or {}))
    result.info = {"system": system.to_dict(), "t_grasp": t_grasp}
    result.error = error
    if out is not None:
        write_outputs(result, system, out, plots=plots)
    if error is not None:
        raise error
    return result


def prepare_out(out: str | Path) -> Path:
    """Create the output folder and check it is writable (ConfigurationError otherwise)."""
    out = Path(out)
    try:
        out.mkdir(parents=True, exist_ok=True)
        probe = out / ".cosim_write_test"
        probe.write_text("")
        probe.unlink()
    except OSError as exc:
        raise ConfigurationError(f"cannot write to output folder {str(out)!r}: "
                                 f"{exc.strerror or exc}") from None
    return out


def write_outputs(result: Result, system: System | None, out: Path, plots: bool = True) -> list:
    """result.csv, metrics.json and the PNG plots of one run."""
    files = [result.write_csv(out / "result.csv"), result.write_metrics(out / "metrics.json")]
    if plots and len(result) >= 2:
        from .plots import write_run_plots
        files += write_run_plots(result, out, robot.obstacle_point(system))
    return files


def _check_common(case: Any, stop_time: float, step_size: float, algorithm: str | None,
                  engine: str = "fmpy", clock: str = "step-count") -> str:
    robot.check_case_option(case)
    algorithm = resolve_algorithm(engine, algorithm)
    check_run_options(stop_time, step_size, algorithm, resolve_clock(engine, clock))
    return algorithm


def _metadata(system: System, controller: Any, overrides: Mapping | None) -> dict:
    """What ran: the case as bound in the system (an override of the scenario included), the
    controller choice, and every override as given."""
    return {"case": robot.scenario_case(system), "controller": str(controller),
            "overrides": {str(k): v for k, v in (overrides or {}).items()}}


def run(case: int = 2, controller: str | Path = "fnn-bsmc", stop_time: float = 8.0,
        step_size: float = 1e-3, algorithm: str | None = None,
        overrides: Mapping[str, Any] | None = None, out: str | Path | None = None,
        fmu_dir: str | Path | None = None, quiet: bool = True,
        clock: str = "step-count", engine: str = "fmpy") -> Result:
    """Run the interface's system (docs/interface.md) and return its ``Result``.

    Parameters mirror ``python -m cosim run``: case 1 or 2; controller 'fnn-bsmc', 'bsmc' or a
    path to a controller FMU; stop_time and step_size [s] (a whole number of steps); algorithm
    'gauss-seidel' or 'jacobi' (None: the engine's default, gauss-seidel for fmpy); engine
    'fmpy' or 'libcosim' (Jacobi only, on its nanosecond clock; ``clock`` is then ignored);
    overrides {"plant.m[1]": 1.2}; out: folder for result.csv,
    metrics.json and plots (None: no files); fmu_dir: the built FMUs (default build/fmus).

    Raises ConfigurationError (a ValueError) for invalid options, MissingFmuError when the FMUs
    are not built, CosimError (a RuntimeError, with ``.result``) on a failure during the run.
    """
    algorithm = _check_common(case, stop_time, step_size, algorithm, engine, clock)
    system = robot.default_system(case, controller, fmu_dir, overrides)
    result = run_system(system, stop_time, step_size, algorithm, out=out, quiet=quiet,
                        clock=clock, label=f"case {case} {Path(str(controller)).stem}",
                        engine=engine, metadata=_metadata(system, controller, overrides))
    return result


def compare(case: int = 2, controllers: tuple = robot.CONTROLLER_CHOICES, stop_time: float = 8.0,
            step_size: float = 1e-3, algorithm: str | None = None,
            overrides: Mapping[str, Any] | None = None, out: str | Path | None = None,
            fmu_dir: str | Path | None = None, quiet: bool = True,
            engine: str = "fmpy", clock: str = "step-count") -> dict:
    """Run each controller on the same scenario; return {controller: Result}.

    Unlike ``run``, a failed run does not raise: its partial Result has ``status`` != "ok"
    and ``.error`` set, and the other runs still happen. With ``out``, each run's files go to
    ``out/<controller>/``, the overlay plots and ``compare.md`` to ``out``.
    """
    algorithm = _check_common(case, stop_time, step_size, algorithm, engine, clock)
    systems = {str(c): robot.default_system(case, c, fmu_dir, overrides) for c in controllers}
    if out is not None:
        out = prepare_out(out)
    results = {}
    for label, system in systems.items():
        name = Path(label).stem if label.lower().endswith(".fmu") else label
        sub = None if out is None else out / name
        try:
            results[name] = run_system(system, stop_time, step_size, algorithm, out=sub,
                                       quiet=quiet, label=f"case {case} {name}",
                                       engine=engine, clock=clock,
                                       metadata=_metadata(system, label, overrides))
        except CosimError as err:
            results[name] = err.result
    if out is not None:
        from .plots import write_compare_plots
        from .report import compare_table
        (out / "compare.md").write_text(compare_table(results, case))
        write_compare_plots(results, out, robot.obstacle_point(next(iter(systems.values()))))
    return results
