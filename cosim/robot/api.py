"""The dual-arm robot's runs on the generic layer: ``run``, ``compare`` and ``run_system``.

``run_system`` runs any System on an engine, adds the metrics (the generic ones of
cosim.engine.results and, when the robot's columns are there, the tracking metrics) and writes the
files. ``run`` and ``compare`` build the robot's default system (cosim.robot.system) first.
"""

from __future__ import annotations

import contextlib
import dataclasses
import logging
import sys
import time as _time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Mapping

from ..engine import master
from ..engine.errors import ConfigurationError, CosimError, Interrupted, exit_status
from ..engine.options import CALL_TIMEOUT_S, RunOptions, resolve_algorithm
from ..engine.outputs import OutputFolder
from ..engine.progress import RunProgress
from ..engine.results import Result, check_table_fits, run_metrics
from ..engine.supervisor import StopRequest
from ..engine.system import (CheckedSystem, System, checked, expand_wildcards,
                             read_ssp_file, split_overrides)
from . import system as robot
from .html_report import write_compare_report, write_run_report

_log = logging.getLogger(__name__)


@dataclass(frozen=True)
class Reporting:
    """What a run shows and writes besides its table: the progress and summary (``quiet``),
    its ``label`` in them, the ``plots``, the ``command`` for report.html, the grasp time of the
    tracking metrics (None: the system's own) and the ``metadata`` added to metrics.json (the
    case, the controller, the overrides, the warnings)."""

    quiet: bool = True
    label: str = "cosim"
    plots: bool = True
    command: str | None = None
    t_grasp: float | None = None
    metadata: Mapping[str, Any] = field(default_factory=dict)


#: Runs with more rows than this print a line before and after writing their files.
LONG_WRITE_ROWS = 100_000


def run_system(system: System, stop_time: float = 8.0, step_size: float = 1e-3,
               algorithm: str | None = None, out: str | Path | None = None,
               quiet: bool = True, clock: str = "step-count", t_grasp: float | None = None,
               label: str = "cosim", plots: bool = True, engine: str = "fmpy",
               metadata: Mapping[str, Any] | None = None, isolation: str = "process",
               command: str | None = None, call_timeout: float | None = CALL_TIMEOUT_S,
               max_wall: float | None = None) -> Result:
    """Simulate any ``System``, add metrics, and write the files to ``out`` (None: no files).

    ``metadata`` (e.g. the case and the controller) is added to the metrics before they are
    written, also for a failed run; ``command`` (the command line) goes into report.html.

    ``engine`` 'fmpy' (this package's master) or 'libcosim' (cosim.engine.libcosim: the system
    as an SSP file, run by libcosim, Jacobi on its nanosecond clock; with ``out`` the SSP is kept
    as ``out/system.ssp``). ``algorithm`` None is the engine's default (gauss-seidel for fmpy).
    ``isolation`` 'process' (default: the FMUs run in a supervised child process, so a crash
    becomes a CosimError) or 'none' (in this process, for a debugger). ``call_timeout`` [s]
    bounds each FMI call and ``max_wall`` [s] the whole run (0 or None: no bound; with
    isolation 'process' only): past it the run ends with ``RunTimeout`` (a CosimError, exit
    status 1) and the rows so far.

    The files (cosim.engine.outputs): ``out`` is locked for the run (another run into it fails at
    once), the files are staged and replace the previous run's only when written. A failure
    during the run writes the partial result (with its status) and re-raises the
    ``CosimError`` (``error.result`` holds the rows so far); SIGINT/SIGTERM stop the run at the
    next step, write the partial result and raise ``Interrupted``; an option or parameter the
    system rejects before the first step leaves ``out`` as it was.
    """
    options = RunOptions(stop_time, step_size, algorithm, clock, engine, isolation,
                         call_timeout=call_timeout, max_wall=max_wall)
    reporting = Reporting(quiet, label, plots, command, t_grasp, dict(metadata or {}))
    return _run_and_write(system, options, reporting, out)


def _run_and_write(system: System | CheckedSystem, options: RunOptions, reporting: Reporting,
                   out: str | Path | None) -> Result:
    """``run_system`` with its options made (the one path of ``run`` and ``run_system``)."""
    system = checked(system)
    if out is not None:         # refused before the folder is touched
        check_table_fits(options.n_rows, len(system.columns))
    with StopRequest() as stop:
        if out is None:
            return _run_one(system, options, reporting, stop, None, "")
        with OutputFolder(out) as folder:
            try:
                result = _run_one(system, options, reporting, stop, folder, "")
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


def _simulate(system: CheckedSystem, options: RunOptions, progress, stop: StopRequest,
              dest: Path | None) -> Result:
    """The run on its engine: the fmpy master, or libcosim through an SSP file (kept as
    ``dest/system.ssp`` when there are files)."""
    if options.engine == "libcosim":
        from ..engine import libcosim
        if dest is not None:            # it writes system.ssp there first
            dest.mkdir(exist_ok=True)
        return libcosim.run(system, options, None if dest is None else dest / "system.ssp",
                            progress, stop)
    return master.run(system, options, progress, stop)


def _run_one(system: CheckedSystem, options: RunOptions, reporting: Reporting,
             stop: StopRequest, folder: OutputFolder | None, sub: str) -> Result:
    """One simulation, its metrics, and its files in ``folder.staging / sub``."""
    dest = None if folder is None else folder.staging / sub
    t_grasp = reporting.t_grasp
    if t_grasp is None:
        t_grasp = robot.grasp_time(system.system)
    error = None
    try:
        with RunProgress(reporting.label, reporting.quiet) as progress:
            result = _simulate(system, options, progress, stop, dest)
    except (CosimError, Interrupted) as err:
        if err.result is None:      # interrupted before the run began: nothing to report
            raise
        error, result = err, err.result
    result.metrics = run_metrics(result)
    result.metrics.update(robot.tracking_metrics(result, t_grasp))
    result.metrics.update(options.record(), **reporting.metadata)
    result.info = {"system": system.system.to_dict(), "t_grasp": t_grasp,
                   "command": reporting.command}
    result.error = error
    if dest is not None and not _rejected(error):
        _write_files(result, system.system, folder, dest, reporting)
    if error is not None:
        raise error
    return result


def _write_files(result: Result, system: System, folder: OutputFolder, dest: Path,
                 reporting: Reporting) -> list:
    """result.csv, metrics.json, the plots and report.html into ``dest``; a failure keeps
    what was written (OutputError naming where)."""
    label = reporting.label
    long = not reporting.quiet and len(result) > LONG_WRITE_ROWS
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
    # What matters first: the table and the metrics are whole before any plot is drawn, so
    # that a full disk costs the figures, never the numbers.
    try:
        files.append(result.write_metrics(dest / "metrics.json"))
    except OSError as exc:
        raise folder.fail(f"writing {dest / 'metrics.json'}", exc,
                          " (result.csv there is whole; metrics.json, the plots and "
                          "report.html are missing)") from None
    try:
        figures = []
        if reporting.plots and len(result) >= 2:
            from .plots import write_run_plots
            figures = write_run_plots(result, dest, robot.obstacle_point(system))
        files += figures
        files.append(write_run_report(result, dest, figures, result.info.get("command")))
    except OSError as exc:
        raise folder.fail(f"writing the plots and report.html of {dest}", exc,
                          " (result.csv and metrics.json there are whole; the plots and "
                          "report.html are missing or incomplete)") from None
    if long:
        sys.stderr.write(f"{label}: files written in {_time.perf_counter() - wall0:.1f} s\n")
    return files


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
        plots: bool = True, command: str | None = None, fmi: int = 2,
        call_timeout: float | None = CALL_TIMEOUT_S, max_wall: float | None = None) -> Result:
    """Run the interface's system (docs/interface.md) and return its ``Result``.

    Parameters mirror ``python -m cosim run``: case 1 or 2; controller 'fnn-bsmc', 'bsmc' or a
    path to a controller FMU; stop_time and step_size [s] (a whole number of steps); algorithm
    'gauss-seidel' or 'jacobi' (None: the engine's default, gauss-seidel for fmpy); engine
    'fmpy' or 'libcosim' (Jacobi only, on its nanosecond clock; ``clock`` is then ignored);
    overrides {"plant.m[1]": 1.2}; out: folder for result.csv, metrics.json, plots and
    report.html (None: no files); fmu_dir: the built FMUs (default build/fmus, build/fmus3
    with fmi=3); fmi: 2 or 3, the FMI version of the FMUs in fmu_dir; isolation
    'process' (a supervised child runs the FMUs, default) or 'none'; plots False skips them;
    call_timeout [s] bounds each FMI call (default 60), max_wall [s] the whole run (default
    none); 0 or None turns either off (enforced with isolation 'process' only).

    Raises ConfigurationError (a ValueError) for invalid options, MissingFmuError when the FMUs
    are not built, CosimError (a RuntimeError, with ``.result``) on a failure during the run
    (an FMU that crashes included), Interrupted (a KeyboardInterrupt, with ``.result``) on
    SIGINT/SIGTERM.
    """
    robot.check_case_option(case)
    options = RunOptions(stop_time, step_size, algorithm, clock, engine, isolation,
                         call_timeout=call_timeout, max_wall=max_wall)
    system = robot.checked_default_system(case, controller, fmu_dir, overrides, fmi=fmi)
    metadata = _metadata(system.system, controller, overrides) | {"fmi": fmi}
    _warn(metadata["warnings"], quiet, wrong=True)      # scenario disagreements only
    reporting = Reporting(quiet, f"case {case} {robot.controller_name(controller)}", plots,
                          command, None, metadata)
    return _run_and_write(system, options, reporting, out)


def run_ssp(path: str | Path, stop_time: float | None = None, step_size: float | None = None,
            algorithm: str | None = None, order: list | tuple | None = None,
            overrides: Mapping[str, Any] | None = None, out: str | Path | None = None,
            quiet: bool = True, clock: str = "step-count", isolation: str = "process",
            plots: bool = True, command: str | None = None,
            call_timeout: float | None = CALL_TIMEOUT_S, max_wall: float | None = None
            ) -> Result:
    """Run the system of an SSP 1.0 archive (or unpacked folder) on this package's master.

    ``stop_time`` and ``step_size`` [s] default to the archive's DefaultExperiment stopTime
    and OSP step; the run starts at its startTime (else 0). ``order`` decides the
    Gauss-Seidel order where the FMUs' ModelStructure does not (the error that asks for it
    names the loop); ``overrides`` {"component.variable": value} go on top of the archive's
    bindings. The rest as ``run``. The files are ``run``'s; the plots and the tracking
    metrics only when the system is the dual-arm system. metrics.json names the archive
    (``ssp``) and the order used (``order``, None with Jacobi). docs/ssp.md.
    """
    algorithm = resolve_algorithm("fmpy", algorithm)        # a bad name before the file
    read = read_ssp_file(path, order, algorithm)
    system = System.from_dict(read.system)
    if overrides:
        infos = checked(system).infos
        bound = split_overrides(expand_wildcards(overrides, infos))
        unknown = [n for n in bound if n not in infos]
        if unknown:
            raise ConfigurationError(f"--set {unknown[0]}.{next(iter(bound[unknown[0]]))}: no "
                                     f"component named {unknown[0]!r} (components: "
                                     f"{', '.join(infos)})")
        system = dataclasses.replace(system, instances=tuple(
            dataclasses.replace(i, parameters={**i.parameters, **bound.get(i.name, {})})
            for i in system.instances))
    times = {"stop_time": (stop_time, read.stop_time, "stopTime"),
             "step_size": (step_size, read.step_size, "the OSP step (baseStepSize)")}
    for label, (given, found, where) in times.items():
        if given is None and found is None:
            raise ConfigurationError(f"{Path(path).name} gives no {label} (no DefaultExperiment"
                                     f" {where}): give --{label.replace('_', '-')}")
    options = RunOptions(stop_time if stop_time is not None else read.stop_time,
                         step_size if step_size is not None else read.step_size,
                         algorithm, clock, "fmpy", isolation, read.start_time or 0.0,
                         call_timeout, max_wall)
    system = checked(system)
    dual_arm = robot.is_dual_arm(system.columns)
    metadata = {"ssp": str(path),
                "order": list(system.system.step_order)
                if options.algorithm == "gauss-seidel" else None,
                "overrides": {str(k): v for k, v in (overrides or {}).items()},
                "warnings": list(read.warnings)}
    if dual_arm:
        metadata["case"] = robot.scenario_case(system.system)
    _warn(read.warnings, quiet)
    reporting = Reporting(quiet, Path(path).name, plots and dual_arm, command,
                          None, metadata)
    return _run_and_write(system, options, reporting, out)


def _warn(lines: list, quiet: bool, wrong: bool = False) -> None:
    """Warnings of a run: one line each on stderr (always in metrics.json). ``quiet`` silences
    them unless they are ``wrong``: a warning that the result itself is wrong (the instances
    disagree on a scenario parameter, e.g. t_grasp) is printed under --quiet too."""
    for line in lines:
        _log.warning("%s", line)
        if wrong or not quiet:
            sys.stderr.write(f"warning: {line}\n")


def compare(case: int = 2, controllers: tuple = robot.CONTROLLER_CHOICES, stop_time: float = 8.0,
            step_size: float = 1e-3, algorithm: str | None = None,
            overrides: Mapping[str, Any] | None = None, out: str | Path | None = None,
            fmu_dir: str | Path | None = None, quiet: bool = True,
            engine: str = "fmpy", clock: str = "step-count", isolation: str = "process",
            plots: bool = True, command: str | None = None, fmi: int = 2,
            call_timeout: float | None = CALL_TIMEOUT_S, max_wall: float | None = None) -> dict:
    """Run each controller on the same scenario; return {controller: Result}.

    ``call_timeout``/``max_wall`` bound each run as in ``run`` (a run past them is a failed
    run). Unlike ``run``, a failed run does not raise: its partial Result has ``status`` != "ok"
    and ``.error`` set, and the other runs still happen. SIGINT/SIGTERM stop the compare at
    once (``Interrupted``; the runs done and the partial one are written). With ``out``, each
    run's files go to ``out/<controller>/``, the overlay plots and ``compare.md`` to ``out``;
    they replace the previous files in ``out`` only when all are written (as ``run_system``).
    """
    robot.check_case_option(case)
    options = RunOptions(stop_time, step_size, algorithm, clock, engine, isolation,
                         call_timeout=call_timeout, max_wall=max_wall)
    controllers = tuple(dict.fromkeys(str(c) for c in controllers))
    if not controllers:
        raise ConfigurationError("compare needs at least one controller")
    fmu_dir = robot.default_fmu_dir(fmi) if fmu_dir is None else fmu_dir
    per_controller, notes = robot.controller_overrides(controllers, overrides, fmu_dir, fmi)
    _warn(notes, quiet)
    systems = {c: robot.checked_default_system(case, c, fmu_dir, per_controller[c], fmi=fmi)
               for c in controllers}
    names = [robot.controller_name(c) for c in controllers]
    if len(set(names)) < len(names):
        raise ConfigurationError(f"two compared controllers have one name ({', '.join(names)})"
                                 f": their output folders would clash")
    reportings = {}
    for c in controllers:
        metadata = _metadata(systems[c].system, c, per_controller[c], notes) | {"fmi": fmi}
        _warn(metadata["warnings"][len(notes):], quiet, wrong=True)    # disagreements
        reportings[c] = Reporting(quiet, f"case {case} {robot.controller_name(c)}", plots,
                                  command, None, metadata)
    check_table_fits(options.n_rows, max(len(s.columns) for s in systems.values()),
                     runs=len(systems))
    with StopRequest() as stop, contextlib.ExitStack() as stack:
        folder = None if out is None else stack.enter_context(
            OutputFolder(out, files=("compare.md",), folders=tuple(names)))
        results, interrupted = {}, None
        for label, system in systems.items():
            name = robot.controller_name(label)
            try:
                results[name] = _run_one(system, options, reportings[label], stop, folder,
                                         name)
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
    try:        # the table first (each run's files are whole already), then the figures
        (folder.staging / "compare.md").write_text(compare_table(results, case))
    except OSError as exc:
        raise folder.fail(f"writing {folder.staging / 'compare.md'}", exc,
                          " (each controller's result.csv and metrics.json there are whole; "
                          "compare.md, the plots and report.html are missing)") from None
    try:
        figures = []
        if plots:
            from .plots import write_compare_plots
            first = next(iter(systems.values())).system
            figures = write_compare_plots(results, folder.staging, robot.obstacle_point(first))
        write_compare_report(results, folder.staging, figures, command, case)
    except OSError as exc:
        raise folder.fail(f"writing the comparison's plots and report.html in "
                          f"{folder.staging}", exc, " (compare.md and each controller's "
                          "result.csv and metrics.json there are whole; the overlay plots "
                          "and report.html are missing or incomplete)") from None
