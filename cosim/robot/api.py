"""The dual-arm robot's runs on the generic layer: ``run``, ``compare`` and ``run_system``.

``run_system`` runs any System on an engine, adds the metrics (the generic ones of
cosim.engine.results and, when the robot's columns are there, the tracking metrics) and writes the
files. ``run`` and ``compare`` build the robot's default system (cosim.robot.system) first.
"""

from __future__ import annotations

import contextlib
import logging
import sys
import time as _time
from pathlib import Path
from typing import Any, Mapping

from . import system as robot
from ..engine.errors import ConfigurationError, CosimError, Interrupted, exit_status
from ..engine.master import simulate
from ..engine.options import check_run_options, resolve_algorithm, resolve_clock
from ..engine.outputs import OutputFolder
from .html_report import write_compare_report, write_run_report
from .report import speed_text
from ..engine.results import Result, check_table_fits, run_metrics
from ..engine.supervisor import StopRequest
from ..engine.system import System, check_system

_log = logging.getLogger(__name__)


def _progress_printer(label: str):
    """Progress on stderr: a bar redrawn in place on a terminal, else one line per report.

    The engines report at every tenth of the simulated time and at least every second of
    wall time (cosim.engine.master.PROGRESS_S), so a slow run still shows that it moves.
    """
    tty = sys.stderr.isatty()

    def report(fraction: float, t: float, wall: float) -> None:
        speed = speed_text(t / wall if wall > 0 else None) or "speed unknown"
        if tty:
            bar = "#" * round(20 * fraction)
            end = "\n" if fraction >= 1.0 else ""
            sys.stderr.write(f"\r{label} [{bar:<20}] {fraction:4.0%} t={t:.3f} s "
                             f"{wall:.1f} s wall, {speed}\x1b[K{end}")
        else:
            sys.stderr.write(f"{label}: {fraction:.0%} (t={t:.3f} s, {wall:.1f} s wall, "
                             f"{speed})\n")
        sys.stderr.flush()
    return report


#: Runs with more rows than this print a line before and after writing their files.
LONG_WRITE_ROWS = 100_000


def run_system(system: System, stop_time: float = 8.0, step_size: float = 1e-3,
               algorithm: str | None = None, out: str | Path | None = None,
               quiet: bool = True, clock: str = "step-count", t_grasp: float | None = None,
               label: str = "cosim", plots: bool = True, engine: str = "fmpy",
               metadata: Mapping[str, Any] | None = None, isolation: str = "process",
               command: str | None = None) -> Result:
    """Simulate any ``System``, add metrics, and write the files to ``out`` (None: no files).

    ``metadata`` (e.g. the case and the controller) is added to the metrics before they are
    written, also for a failed run; ``command`` (the command line) goes into report.html.

    ``engine`` 'fmpy' (this package's master) or 'libcosim' (cosim.engine.libcosim: the system
    as an SSP file, run by libcosim, Jacobi on its nanosecond clock; with ``out`` the SSP is kept
    as ``out/system.ssp``). ``algorithm`` None is the engine's default (gauss-seidel for fmpy).
    ``isolation`` 'process' (default: the FMUs run in a supervised child process, so a crash
    becomes a CosimError) or 'none' (in this process, for a debugger).

    The files (cosim.engine.outputs): ``out`` is locked for the run (another run into it fails at
    once), the files are staged and replace the previous run's only when written. A failure
    during the run writes the partial result (with its status) and re-raises the
    ``CosimError`` (``error.result`` holds the rows so far); SIGINT/SIGTERM stop the run at the
    next step, write the partial result and raise ``Interrupted``; an option or parameter the
    system rejects before the first step leaves ``out`` as it was.
    """
    algorithm = resolve_algorithm(engine, algorithm)
    clock = resolve_clock(engine, clock)
    options = dict(stop_time=stop_time, step_size=step_size, algorithm=algorithm, clock=clock,
                   engine=engine, isolation=isolation, quiet=quiet, label=label,
                   t_grasp=t_grasp, plots=plots, command=command)
    if out is not None:         # refused before the folder is touched (the engine checks too)
        n_rows = check_run_options(stop_time, step_size, algorithm, clock) + 1
        check_table_fits(n_rows, _n_columns(system))
    with StopRequest() as stop:
        if out is None:
            return _run_one(system, metadata, stop, None, "", **options)
        with OutputFolder(out) as folder:
            try:
                result = _run_one(system, metadata, stop, folder, "", **options)
            except (CosimError, Interrupted) as err:
                if not _rejected(err):
                    with stop.deferred():
                        folder.publish()
                raise
            with stop.deferred():
                folder.publish()
            # A signal while the files were written: they are complete, then we stop.
            stop.check("after the run, whose files are complete")
            return result


def _rejected(error: BaseException | None) -> bool:
    """No files for this outcome: a run the system refused before its first step (exit
    status 2), a run interrupted before it recorded a row, or a second signal that gave up
    writing (``Interrupted.hard``); the folder keeps the previous run's files."""
    if isinstance(error, Interrupted):
        return error.hard or error.result is None or not len(error.result)
    return isinstance(error, CosimError) and exit_status(error) == 2


def _run_one(system: System, metadata, stop: StopRequest, folder: OutputFolder | None,
             sub: str, *, stop_time, step_size, algorithm, clock, engine, isolation, quiet,
             label, t_grasp, plots, command) -> Result:
    """One simulation, its metrics, and its files in ``folder.staging / sub``."""
    dest = None if folder is None else folder.staging / sub
    if dest is not None and engine == "libcosim":   # it writes system.ssp there first
        dest.mkdir(exist_ok=True)
    if t_grasp is None:
        t_grasp = robot.grasp_time(system)
    progress = None if quiet else _progress_printer(label)
    error = None
    try:
        if engine == "libcosim":
            from ..engine.libcosim import simulate as simulate_libcosim
            result = simulate_libcosim(system, stop_time, step_size, progress=progress,
                                       ssp_path=None if dest is None else dest / "system.ssp",
                                       isolation=isolation, stop=stop)
        else:
            result = simulate(system, stop_time, step_size, algorithm, clock=clock,
                              progress=progress, isolation=isolation, stop=stop)
    except (CosimError, Interrupted) as err:
        if err.result is None:      # interrupted before the run began: nothing to report
            raise
        error, result = err, err.result
    result.metrics = run_metrics(result)
    result.metrics.update(robot.tracking_metrics(result, t_grasp))
    result.metrics.update(algorithm=algorithm, step_size=step_size, stop_time=stop_time,
                          clock=clock, engine=engine, isolation=isolation, **(metadata or {}))
    result.info = {"system": system.to_dict(), "t_grasp": t_grasp, "command": command}
    result.error = error
    if dest is not None and not _rejected(error):
        _write_files(result, system, folder, dest, plots, quiet, label)
    if error is not None:
        raise error
    return result


def _write_files(result: Result, system: System, folder: OutputFolder, dest: Path,
                 plots: bool, quiet: bool, label: str) -> list:
    """result.csv, metrics.json, the plots and report.html into ``dest``; a failure keeps
    what was written (OutputError naming where)."""
    long = not quiet and len(result) > LONG_WRITE_ROWS
    wall0 = _time.perf_counter()
    try:
        dest.mkdir(exist_ok=True)
    except OSError as exc:
        raise folder.fail(f"creating {dest}", exc) from None
    if long:
        sys.stderr.write(f"{label}: writing {len(result):,} rows to {dest.name or 'the folder'}"
                         f" ...\n")
    try:
        files = [result.write_csv(dest / "result.csv")]
    except OSError as exc:
        # Keep what matters (the metrics) beside, and say where everything is.
        with contextlib.suppress(OSError):
            result.write_metrics(dest / "metrics.json")
        raise folder.fail(f"writing {dest / 'result.csv'}", exc,
                          " (result.csv there is incomplete, metrics.json is whole)") from None
    try:
        figures = []
        if plots and len(result) >= 2:
            from .plots import write_run_plots
            figures = write_run_plots(result, dest, robot.obstacle_point(system))
        files += figures
        files.append(result.write_metrics(dest / "metrics.json"))
        files.append(write_run_report(result, dest, figures, result.info.get("command")))
    except OSError as exc:
        raise folder.fail(f"writing the files of {dest}", exc) from None
    if long:
        sys.stderr.write(f"{label}: files written in {_time.perf_counter() - wall0:.1f} s\n")
    return files


def _check_common(case: Any, stop_time: float, step_size: float, algorithm: str | None,
                  engine: str = "fmpy", clock: str = "step-count") -> str:
    robot.check_case_option(case)
    algorithm = resolve_algorithm(engine, algorithm)
    check_run_options(stop_time, step_size, algorithm, resolve_clock(engine, clock))
    return algorithm


def _metadata(system: System, controller: Any, overrides: Mapping | None,
              notes: list = ()) -> dict:
    """What ran: the case as bound in the system (an override of the scenario included), the
    controller choice, every override as given, and the warnings (scenario parameters the
    instances disagree on; a compare's notes on settings some controllers lack)."""
    return {"case": robot.scenario_case(system), "controller": str(controller),
            "overrides": {str(k): v for k, v in (overrides or {}).items()},
            "warnings": list(notes) + robot.scenario_disagreements(system)}


def run(case: int = 2, controller: str | Path = "fnn-bsmc", stop_time: float = 8.0,
        step_size: float = 1e-3, algorithm: str | None = None,
        overrides: Mapping[str, Any] | None = None, out: str | Path | None = None,
        fmu_dir: str | Path | None = None, quiet: bool = True,
        clock: str = "step-count", engine: str = "fmpy", isolation: str = "process",
        plots: bool = True, command: str | None = None, fmi: int = 2) -> Result:
    """Run the interface's system (docs/interface.md) and return its ``Result``.

    Parameters mirror ``python -m cosim run``: case 1 or 2; controller 'fnn-bsmc', 'bsmc' or a
    path to a controller FMU; stop_time and step_size [s] (a whole number of steps); algorithm
    'gauss-seidel' or 'jacobi' (None: the engine's default, gauss-seidel for fmpy); engine
    'fmpy' or 'libcosim' (Jacobi only, on its nanosecond clock; ``clock`` is then ignored);
    overrides {"plant.m[1]": 1.2}; out: folder for result.csv, metrics.json, plots and
    report.html (None: no files); fmu_dir: the built FMUs (default build/fmus, build/fmus3
    with fmi=3); fmi: 2 or 3, the FMI version of the FMUs in fmu_dir; isolation
    'process' (a supervised child runs the FMUs, default) or 'none'; plots False skips them.

    Raises ConfigurationError (a ValueError) for invalid options, MissingFmuError when the FMUs
    are not built, CosimError (a RuntimeError, with ``.result``) on a failure during the run
    (an FMU that crashes included), Interrupted (a KeyboardInterrupt, with ``.result``) on
    SIGINT/SIGTERM.
    """
    algorithm = _check_common(case, stop_time, step_size, algorithm, engine, clock)
    system = robot.default_system(case, controller, fmu_dir, overrides, fmi=fmi)
    metadata = _metadata(system, controller, overrides) | {"fmi": fmi}
    _warn(metadata["warnings"], quiet)
    return run_system(system, stop_time, step_size, algorithm, out=out, quiet=quiet,
                      clock=clock, label=f"case {case} {robot.controller_name(controller)}",
                      engine=engine, metadata=metadata, isolation=isolation, plots=plots,
                      command=command)


def _warn(lines: list, quiet: bool) -> None:
    """Warnings of a run: one line each on stderr (unless quiet; always in metrics.json)."""
    for line in lines:
        _log.warning("%s", line)
        if not quiet:
            sys.stderr.write(f"warning: {line}\n")


def compare(case: int = 2, controllers: tuple = robot.CONTROLLER_CHOICES, stop_time: float = 8.0,
            step_size: float = 1e-3, algorithm: str | None = None,
            overrides: Mapping[str, Any] | None = None, out: str | Path | None = None,
            fmu_dir: str | Path | None = None, quiet: bool = True,
            engine: str = "fmpy", clock: str = "step-count", isolation: str = "process",
            plots: bool = True, command: str | None = None, fmi: int = 2) -> dict:
    """Run each controller on the same scenario; return {controller: Result}.

    Unlike ``run``, a failed run does not raise: its partial Result has ``status`` != "ok"
    and ``.error`` set, and the other runs still happen. SIGINT/SIGTERM stop the compare at
    once (``Interrupted``; the runs done and the partial one are written). With ``out``, each
    run's files go to ``out/<controller>/``, the overlay plots and ``compare.md`` to ``out``;
    they replace the previous files in ``out`` only when all are written (as ``run_system``).
    """
    algorithm = _check_common(case, stop_time, step_size, algorithm, engine, clock)
    clock = resolve_clock(engine, clock)
    controllers = tuple(dict.fromkeys(str(c) for c in controllers))
    if not controllers:
        raise ConfigurationError("compare needs at least one controller")
    fmu_dir = robot.default_fmu_dir(fmi) if fmu_dir is None else fmu_dir
    per_controller, notes = robot.controller_overrides(controllers, overrides, fmu_dir)
    _warn(notes, quiet)
    systems = {c: robot.default_system(case, c, fmu_dir, per_controller[c], fmi=fmi)
               for c in controllers}
    names = [robot.controller_name(c) for c in controllers]
    if len(set(names)) < len(names):
        raise ConfigurationError(f"two compared controllers have one name ({', '.join(names)})"
                                 f": their output folders would clash")
    metadata = {c: _metadata(systems[c], c, per_controller[c], notes) | {"fmi": fmi}
                for c in controllers}
    for c in controllers:
        _warn(metadata[c]["warnings"][len(notes):], quiet)
    n_rows = check_run_options(stop_time, step_size, algorithm, clock) + 1
    check_table_fits(n_rows, max(map(_n_columns, systems.values())), runs=len(systems))
    options = dict(stop_time=stop_time, step_size=step_size, algorithm=algorithm, clock=clock,
                   engine=engine, isolation=isolation, quiet=quiet, t_grasp=None, plots=plots,
                   command=command)
    with StopRequest() as stop, contextlib.ExitStack() as stack:
        folder = None if out is None else stack.enter_context(
            OutputFolder(out, files=("compare.md",), folders=tuple(names)))
        results, interrupted = {}, None
        for label, system in systems.items():
            name = robot.controller_name(label)
            try:
                results[name] = _run_one(system, metadata[label], stop, folder, name,
                                         label=f"case {case} {name}", **options)
            except CosimError as err:
                if err.result is None:          # not a run's failure (e.g. no fork)
                    raise
                results[name] = err.result
            except Interrupted as err:          # stop at once, keep what is done
                interrupted = err
                if not _rejected(err):
                    results[name] = err.result
                break
        written = {n: r for n, r in results.items() if not _rejected(r.error)}
        if folder is not None and written and not (interrupted and interrupted.hard):
            _write_compare(written, case, folder, systems, plots, command)
            with stop.deferred():
                folder.publish()
        if interrupted is not None:
            raise interrupted
        stop.check("after the comparison, whose files are complete")
    return results


def _write_compare(results: dict, case: int, folder: OutputFolder, systems: dict,
                   plots: bool, command: str | None) -> None:
    from .report import compare_table
    try:
        (folder.staging / "compare.md").write_text(compare_table(results, case))
        figures = []
        if plots:
            from .plots import write_compare_plots
            figures = write_compare_plots(results, folder.staging,
                                          robot.obstacle_point(next(iter(systems.values()))))
        write_compare_report(results, folder.staging, figures, command, case)
    except OSError as exc:
        raise folder.fail(f"writing the comparison in {folder.staging}", exc) from None


def _n_columns(system: System) -> int:
    """Columns of a system's table: time and every output of every instance."""
    infos = check_system(system)
    return 1 + sum(len(infos[i.name].names("output")) for i in system.instances)
