"""The libcosim engine: run a ``System`` in libcosim (libcosimpy) through an SSP file.

    result = simulate(system, stop_time=8.0, step_size=1e-3)      # a cosim.engine.results.Result

The system is written as an SSP archive (cosim.engine.ssp.write_ssp: every parameter binding inline, the
step in the OSP annotation) and loaded unchanged with ``CosimExecution.from_ssp_file``; libcosim
then instantiates, initializes, connects and steps the FMUs itself. Its fixed-step algorithm is
Jacobi on an integer-nanosecond clock: t_k = k h_ns / 1e9, doStep(t_k, t_(k+1) - t_k), every input
taken from the outputs at t_k (the fmpy master reproduces it with algorithm="jacobi",
clock="libcosim"; docs/design.md, docs/fmi_notes.md §2).

Recording uses libcosim's own time-series observer, one series per output, read back after the
run into the fmpy master's table: column ``time`` (the observer's time points / 1e9) then
``instance.variable`` for every output of every instance, in the same order as the fmpy engine,
so that results, metrics and plots are shared. libcosimpy 0.0.6 drops one sample from every
read that includes step 0 (it trims the arrays by counting step numbers equal to 0), so step 0
is read alone (two slots, one survives) and steps 1..n in a second read.

libcosimpy is imported lazily: without it, ``LibcosimUnavailable`` (a ConfigurationError,
cosim.engine.options) says ``pip install .[libcosim]``.
"""

from __future__ import annotations

import logging
import re
import tempfile
import time as _time
from pathlib import Path
import numpy as np

from .errors import ConfigurationError, CosimError, Interrupted
from .fmi2_instance import forget_vanished_modules, last_line
from .options import LibcosimUnavailable, RunOptions
from .progress import ProgressCallback, Throttle
from .results import Result, check_table_fits
from .ssp import write_ssp
from .supervisor import Monitor, StopRequest, outcome_error, run_here, run_in_child
from .system import CheckedSystem, System, checked

_NS = 1_000_000_000
#: Wall time one simulate_until aims at [s]: the stop request is read between calls.
_CHUNK_S = 0.2


def _libcosim():
    try:
        from libcosimpy import CosimEnums, CosimExecution, CosimLogging, CosimObserver
        from libcosimpy._internal import get_last_error_message
    except ImportError:
        raise LibcosimUnavailable("the libcosim engine needs libcosimpy: "
                                  "pip install .[libcosim]") from None
    return CosimEnums, CosimExecution, CosimLogging, CosimObserver, get_last_error_message


def _instance_in(message: str, names: list) -> str:
    """The instance a libcosim error message names, else 'libcosim'."""
    for name in names:
        if re.search(rf"\b{re.escape(name)}\b", message):
            return name
    return "libcosim"


def simulate(system: System | CheckedSystem, stop_time: float, step_size: float,
             ssp_path: str | Path | None = None, progress: ProgressCallback | None = None,
             isolation: str = "process", stop: StopRequest | None = None) -> Result:
    """Run ``system`` for ``stop_time`` seconds in libcosim with the fixed step ``step_size``.

    Parameters
    ----------
    system : instances, parameter bindings and connections (the step order is not used:
        libcosim is Jacobi).
    stop_time, step_size : [s]; a whole number of steps, the step a whole number of ns.
    ssp_path : where to write the SSP file that libcosim loads (default: a temporary file).
    progress : ``progress(fraction, t, wall_s)`` about every tenth of the run and at least
        every second of wall time.
    isolation, stop : as for cosim.engine.master.simulate. In a child (the default) the table comes
        back at the end (libcosim records it itself), so a crash of the child keeps no rows.

    Returns a ``Result`` with rows 0..n as the fmpy master's. Raises ``ConfigurationError`` for
    invalid options, ``LibcosimUnavailable`` without libcosimpy, ``CosimError`` (with
    ``.result``, the rows up to the failure) when libcosim fails to load or to step or crashes,
    ``Interrupted`` (with the rows so far) on a stop request. The same as ``run`` with these
    options.
    """
    options = RunOptions(stop_time, step_size, engine="libcosim", isolation=isolation)
    return run(system, options, ssp_path, progress, stop)


def run(system: System | CheckedSystem, options: RunOptions,
        ssp_path: str | Path | None = None, progress: ProgressCallback | None = None,
        stop: StopRequest | None = None) -> Result:
    """``simulate`` with the options as one checked object (engine 'libcosim')."""
    if options.engine != "libcosim":
        raise ConfigurationError(f"engine={options.engine!r}: cosim.engine.libcosim runs "
                                 f"engine 'libcosim' only")
    _libcosim()
    checked_system = checked(system)
    system, infos = checked_system.system, checked_system.infos
    n_steps, stop_time, step_size = options.n_steps, options.stop_time, options.step_size
    fmi3 = [name for name, info in infos.items() if info.fmi_version != "2.0"]
    if fmi3:            # libcosim has no FMI 3.0 (loading one crashes it: docs/fmi_notes.md §3)
        raise ConfigurationError(f"the libcosim engine runs FMI 2.0 FMUs only: "
                                 f"{', '.join(fmi3)} {'is' if len(fmi3) == 1 else 'are'} "
                                 f"FMI 3.0 (use the fmpy master)")
    transformed = [str(c) for c in system.connections if c.transformed]
    if transformed:     # cosim.engine.ssp writes no ssc:LinearTransformation or units yet
        more = f" and {len(transformed) - 1} more" if len(transformed) > 1 else ""
        raise ConfigurationError(f"the libcosim engine runs connections without unit "
                                 f"conversion or linear transformation only: {transformed[0]}"
                                 f"{more} (the SSP writer does not write them; use the fmpy "
                                 f"master)")
    columns, series = ["time"], []
    for inst in system.instances:
        info = infos[inst.name]
        for name in info.names("output"):
            if info.variables[name].type not in ("Real", "Integer"):
                raise ConfigurationError(f"{inst.name}.{name}: the libcosim engine records "
                                         f"Real and Integer outputs only")
            columns.append(f"{inst.name}.{name}")
            series.append((inst.name, name, info.variables[name].type))
    # The table, libcosim's own time series of every output and, from a child, the pickled
    # table in the pipe and its copy in the parent: four copies.
    check_table_fits(options.n_rows, len(columns),
                     runs=2 if options.isolation == "none" else 4)
    if stop is not None:
        stop.check()
    h_ns = round(step_size * 1e9)
    wall0 = _time.perf_counter()
    throttle = Throttle(n_steps, progress, lambda rows: (rows - 1) * h_ns / _NS)

    def work(monitor: Monitor) -> Result:
        return _run(system, columns, series, n_steps, h_ns, stop_time, step_size, ssp_path,
                    monitor, throttle if options.isolation == "none" else None)

    if options.isolation == "none":
        monitor = Monitor(shared=False)
        outcome = run_here(work, monitor, stop)
    else:
        monitor = Monitor(shared=True)
        outcome = run_in_child(work, monitor, on_poll=lambda m: throttle.rows(m.rows),
                               stop=stop, call_timeout=options.call_timeout,
                               max_wall=options.max_wall)
    forget_vanished_modules()
    if outcome[0] == "ok":
        throttle.rows(monitor.rows)                     # the last chunk's 100 %
        return outcome[1]
    # A crash names libcosim's call: which FMU it was in is not known outside libcosim.
    err = outcome_error(outcome, monitor, ["libcosim"],
                        lambda rows: max(rows - 1, 0) * h_ns / _NS)
    if err.result is None:
        err.result = Result(columns, np.empty((0, len(columns))), status=str(err),
                            wall_time_s=_time.perf_counter() - wall0)
    raise err


def _run(system: System, columns: list, series: list, n_steps: int, h_ns: int,
         stop_time: float, step_size: float, ssp_path, monitor: Monitor,
         throttle: Throttle | None) -> Result:
    """Load the SSP in libcosim and step it in chunks; the stop request is read between
    chunks, the rows done are counted in ``monitor``."""
    enums, execution_mod, logging_mod, observer_mod, last_error = _libcosim()
    names = [i.name for i in system.instances]

    # libcosim prints to stderr itself: only with debug logging on (python -m cosim --debug),
    # else the failure reaches the user once, as the CosimError's one line.
    debug = logging.getLogger("cosim").isEnabledFor(logging.DEBUG)
    logging_mod.log_output_level(logging_mod.CosimLogLevel.WARNING if debug
                                 else logging_mod.CosimLogLevel.FATAL)
    with tempfile.TemporaryDirectory(prefix="cosim_libcosim_") as tmp:
        ssp = Path(ssp_path) if ssp_path is not None else Path(tmp) / "system.ssp"
        write_ssp(system, ssp, step_size, stop_time, name=ssp.stem)
        wall0 = _time.perf_counter()
        try:
            execution = execution_mod.CosimExecution.from_ssp_file(str(ssp))
        except AssertionError:
            message = last_error() or "cannot load the SSP file"
            error = CosimError(_instance_in(message, names), "from_ssp_file", 0.0,
                               last_line(message), phase="initialization")
            error.result = Result(columns, np.empty((0, len(columns))), status=str(error),
                                  wall_time_s=_time.perf_counter() - wall0)
            raise error from None
        # Its default buffer keeps the last 10,000 samples only: room for every step.
        observer = observer_mod.CosimObserver.create_time_series(buffer_size=n_steps + 2)
        execution.add_observer(observer)
        refs = []
        for inst_name, var_name, vtype in series:
            index = execution.slave_index_from_instance_name(inst_name)
            variables = {v.name.decode(): v.reference for v in execution.slave_variables(index)}
            kind = enums.CosimVariableType.REAL if vtype == "Real" else \
                enums.CosimVariableType.INTEGER
            observer.start_time_series(index, variables[var_name], kind)
            refs.append((index, variables[var_name], vtype))

        error = None
        cells = monitor.cells
        cells[Monitor.ROWS], cells[Monitor.WHERE] = 1, Monitor.code(0, "simulate_until")
        # Chunks of about CHUNK_S of wall time (the stop request is read between them),
        # at most a tenth of the run (progress), starting small.
        k, chunk = 0, 1
        while k < n_steps:
            if monitor.stop:
                done = execution.status().current_time // h_ns
                error = Interrupted(monitor.stop, done * h_ns / _NS)
                break
            k = min(n_steps, k + chunk)
            started = _time.perf_counter()
            if not execution.simulate_until(k * h_ns):
                message = last_error() or "simulate_until failed"
                t_fail = execution.status().current_time / _NS
                error = CosimError(_instance_in(message, names), "doStep", t_fail,
                                   last_line(message))
                break
            cells[Monitor.ROWS] = k + 1
            took = max(_time.perf_counter() - started, 1e-6)
            chunk = max(1, min(round(chunk * _CHUNK_S / took), 2 * chunk,
                               max(1, round(n_steps / 10))))
            if throttle is not None:
                throttle.rows(k + 1)
        wall = _time.perf_counter() - wall0
        n_done = execution.status().current_time // h_ns
        data = _read_series(observer, refs, n_done, h_ns)
        del observer, execution   # free the instances before the temporary folder goes
        cells[Monitor.WHERE] = 0
    result = Result(columns, data, status="ok" if error is None else str(error),
                    wall_time_s=wall)
    if error is not None:
        error.result = result
        raise error
    return result


def _read_series(observer, refs: list, n_done: int, h_ns: int) -> np.ndarray:
    """(n_done + 1, 1 + len(refs)): time, then every series, rows = steps 0..n_done."""
    data = np.empty((n_done + 1, 1 + len(refs)))
    data[:, 0] = [k * h_ns / _NS for k in range(n_done + 1)]
    for col, (index, ref, vtype) in enumerate(refs, start=1):
        read = (observer.time_series_real_samples if vtype == "Real"
                else observer.time_series_integer_samples)
        # Step 0 alone in two slots (libcosimpy trims one slot per step number 0), then 1..n.
        t0, s0, v0 = read(index, ref, 0, 2)
        times, steps, values = list(t0[:1]), list(s0[:1]), list(v0[:1])
        if n_done:
            t1, s1, v1 = read(index, ref, 1, n_done)
            times += t1
            steps += s1
            values += v1
        if steps != list(range(n_done + 1)) or times != [k * h_ns for k in range(n_done + 1)]:
            raise RuntimeError(f"libcosim's time series of slave {index}, variable {ref} has "
                               f"steps {steps[:3]}...{steps[-3:]}, expected 0..{n_done}")
        data[:, col] = values
    return data
