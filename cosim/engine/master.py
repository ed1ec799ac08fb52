"""The fixed-step co-simulation master on fmpy: any ``System`` of FMI 2.0 and 3.0 CS FMUs.

Each instance is an ``FmuInstance`` (FMI 2.0) or an ``FmuInstance3`` (FMI 3.0), by its FMU's
fmiVersion (``instance_class``); both have one interface, so a system may mix the versions.

Clock (cosim.engine.options): t_k from the integer k on the chosen clock, doStep(t_k, h_k); the default
``step-count`` is t_k = start + k h, never accumulated.

Algorithms (docs/design.md, "Sampling semantics"):
- gauss-seidel: instances step one after another in ``system.step_order``; each instance's inputs
  are set from the current outputs of its sources just before its own doStep, so an instance
  stepped later sees the outputs its sources published in this macro step.
- jacobi (libcosim's): every input is set from the outputs as of t_k, then every instance steps
  from t_k; a consumer therefore sees its sources one step late relative to Gauss-Seidel.

Initialization: parameters are set after instantiation; in initialization mode the inputs are set
from the sources' outputs (repeated once per instance so that a chain of direct feedthroughs
settles); row 0 holds the outputs after exitInitializationMode.

Recording: row k holds t_k and every output of every instance after the macro step that ends at
t_k. Every FMI failure, and any non-finite output, becomes a ``CosimError`` naming the instance,
the call, the time and the phase; the instances are freed and the rows computed so far are kept.

Isolation (cosim.engine.supervisor): by default the loop runs in a supervised child process that
writes the rows into shared memory, so an FMU that crashes (a signal, an abort) ends the child,
not the caller; the crash becomes a CosimError naming the instance and call it was in, with the
rows so far. ``isolation="none"`` steps in the caller's process (for a debugger or a profiler).
Either way SIGINT and SIGTERM (with a ``StopRequest``) end the run at the next macro step with
``Interrupted`` and the rows so far. In the child, an FMI call longer than the options'
``call_timeout``, or a run longer than ``max_wall``, ends it with ``RunTimeout`` and the rows so
far; a stalled run's progress says which call it is in (cosim.engine.progress).
"""

from __future__ import annotations

import time as _time
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from .errors import CosimError, Interrupted
from .fmi2_instance import FmuInstance, extract_fmu, forget_vanished_modules
from .fmi3_instance import FmuInstance3
from .options import RunOptions
from .progress import ProgressCallback, Throttle
from .results import Result, check_table_fits
from .supervisor import (Monitor, SharedTable, StopRequest, outcome_error, run_here,
                         run_in_child)
from .system import CheckedSystem, System, checked

__all__ = ["simulate", "run", "Plan", "plan", "instance_class"]


def instance_class(info) -> type:
    """FmuInstance3 for an FMI 3.0 FMU, FmuInstance for FMI 2.0 (the only two model_info
    accepts)."""
    return FmuInstance3 if info.fmi_version == "3.0" else FmuInstance


@dataclass
class Plan:
    """Everything a run needs before any FMU is loaded: checked, with the table's layout."""

    checked: CheckedSystem
    options: RunOptions
    columns: list
    offsets: dict          # instance -> (first, stop) column of its outputs in the row
    times: list            # t_k, k = 0..n [s]
    steps: list            # h_k, k = 0..n-1 [s]
    unzipped: dict         # instance -> extracted FMU folder

    @property
    def system(self) -> System:
        return self.checked.system

    @property
    def n_steps(self) -> int:
        return len(self.steps)

    @property
    def shape(self) -> tuple:
        return (len(self.times), len(self.columns))


def plan(system: System | CheckedSystem, options: RunOptions) -> Plan:
    """Refuse a table that cannot fit in memory, extract the FMUs, and lay out the columns
    (each instance's outputs, in instance order) of ``system`` (checked here if it is not a
    CheckedSystem yet) run with ``options``."""
    checked_system = checked(system)
    columns, offsets, first = checked_system.columns, {}, 0
    for inst in checked_system.system.instances:
        n = len(checked_system.outputs(inst.name))
        offsets[inst.name] = (first, first + n)
        first += n
    check_table_fits(options.n_rows, len(columns))
    times, steps = options.times()
    unzipped = {inst.name: extract_fmu(Path(inst.fmu))
                for inst in checked_system.system.instances}
    forget_vanished_modules()   # another host's deleted FMU folders (fmi2_instance)
    return Plan(checked_system, options, columns, offsets, times, steps, unzipped)


def simulate(system: System | CheckedSystem, stop_time: float, step_size: float,
             algorithm: str = "gauss-seidel", start_time: float = 0.0,
             clock: str = "step-count", progress: ProgressCallback | None = None,
             isolation: str = "process", stop: StopRequest | None = None) -> Result:
    """Run ``system`` from ``start_time`` for ``stop_time`` seconds in fixed steps.

    Returns a ``Result`` (rows 0..n, columns ``time`` then ``instance.variable``).
    ``clock`` is one of cosim.engine.options.CLOCKS; ``isolation`` "process" (a supervised
    child, the default) or "none" (in this process). Raises ``ConfigurationError`` for invalid
    options, ``CosimError`` on a failure (a crash of the child included) and ``Interrupted``
    when ``stop`` caught SIGINT/SIGTERM, each with the rows so far in ``error.result``.
    ``progress(fraction, t, wall_s)`` is called at every tenth of the run and at least every
    PROGRESS_S of wall time (cosim.engine.progress). The same as ``run`` with these options.
    """
    options = RunOptions(stop_time, step_size, algorithm, clock, "fmpy", isolation, start_time)
    return run(system, options, progress, stop)


def run(system: System | CheckedSystem, options: RunOptions,
        progress: ProgressCallback | None = None, stop: StopRequest | None = None) -> Result:
    """``simulate`` with the options as one checked object (cosim.engine.options.RunOptions,
    engine 'fmpy')."""
    if stop is None:            # Ctrl-C of a script or a notebook: Interrupted with the rows
        with StopRequest() as own:
            return run(system, options, progress, own)
    p = plan(system, options)
    stop.check()
    throttle = Throttle(p.n_steps, progress, lambda rows: p.times[rows - 1])
    wall0 = _time.perf_counter()
    if options.isolation == "none":
        data, monitor = np.empty(p.shape), Monitor(shared=False)
        outcome = run_here(lambda m: execute(p, data, m, throttle), monitor, stop)
    else:
        table, monitor = SharedTable(p.shape), Monitor(shared=True)
        data = table.array
        names = [i.name for i in p.system.instances]

        def where(m=monitor) -> str | None:
            instance, call = m.where(names)
            return f"{instance}.{call}" if instance else None
        try:
            outcome = run_in_child(lambda m: execute(p, data, m), monitor,
                                   on_poll=lambda m: throttle.poll(m.rows, where), stop=stop,
                                   call_timeout=options.call_timeout,
                                   max_wall=options.max_wall)
        except CosimError as err:   # the child could not be started
            err.result = Result(p.columns, data[:0], status=str(err), wall_time_s=0.0)
            raise
    wall = _time.perf_counter() - wall0
    rows = monitor.rows
    if outcome[0] == "ok":
        throttle.rows(rows)
        return Result(p.columns, data, status="ok", wall_time_s=wall)
    err = outcome_error(outcome, monitor, [i.name for i in p.system.instances],
                        lambda rows: p.times[max(rows - 1, 0)])
    err.result = Result(p.columns, data[:rows], status=str(err), wall_time_s=wall)
    raise err


def execute(p: Plan, data: np.ndarray, monitor: Monitor, throttle: Throttle | None = None):
    """The stepping loop: fill ``data`` (shape ``p.shape``) row by row and count the rows in
    ``monitor``; before every FMI call, record it in ``monitor`` (the supervisor names it if
    the process dies there). Raises CosimError, or Interrupted on a stop request (read once
    per macro step). The instances are always freed."""
    system, infos, times, steps = p.system, p.checked.infos, p.times, p.steps
    ROWS, WHERE, STOP = Monitor.ROWS, Monitor.WHERE, Monitor.STOP     # the cells, as locals
    n_steps = len(steps)
    index = {c: i - 1 for i, c in enumerate(p.columns) if i}
    current = np.zeros(len(p.columns) - 1)
    slaves = {inst.name: instance_class(infos[inst.name])(
        inst.name, infos[inst.name], dict(inst.parameters), current,
        slice(*p.offsets[inst.name])) for inst in system.instances}
    for name, slave in slaves.items():
        conns = [c for c in system.connections if c.dst == name]
        if conns:
            slave.set_inputs_from([c.dst_var for c in conns],
                                  [index[f"{c.src}.{c.src_var}"] for c in conns], conns)
    position = {inst.name: i for i, inst in enumerate(system.instances)}
    order = [slaves[n] for n in system.step_order]
    cells = monitor.cells
    code = {(s.name, call): Monitor.code(position[s.name], call)
            for s in slaves.values() for call in ("setReal", "doStep", "getReal")}
    where = [(s, code[s.name, "setReal"], code[s.name, "doStep"], code[s.name, "getReal"])
             for s in order]
    t = times[0]
    try:
        for inst in system.instances:
            cells[WHERE] = Monitor.code(position[inst.name], "instantiate")
            slaves[inst.name].instantiate(p.unzipped[inst.name], times[0], times[-1])
        for s in order:
            cells[WHERE] = Monitor.code(position[s.name], "enterInitializationMode")
            s.call("enterInitializationMode", t, s.fmu.enterInitializationMode,
                   phase="initialization")
            s.initialized = True
        for _ in order:
            for s, c_set, _c_step, c_get in where:
                cells[WHERE] = c_get
                s.get_outputs(t, "enterInitializationMode", phase="initialization")
            for s, c_set, _c_step, c_get in where:
                cells[WHERE] = c_set
                s.set_inputs(current, t, phase="initialization")
        for s in order:
            cells[WHERE] = Monitor.code(position[s.name], "exitInitializationMode")
            s.call("exitInitializationMode", t, s.fmu.exitInitializationMode,
                   phase="initialization")
        for s, c_set, _c_step, c_get in where:
            cells[WHERE] = c_get
            s.get_outputs(t, "exitInitializationMode", phase="initialization")
        data[0, 0] = t
        data[0, 1:] = current
        cells[ROWS] = 1
        gauss_seidel = p.options.algorithm == "gauss-seidel"
        for k in range(n_steps):
            if cells[STOP]:
                raise Interrupted(cells[STOP], times[k])
            t, h = times[k], steps[k]
            if gauss_seidel:
                for s, c_set, c_step, c_get in where:
                    cells[WHERE] = c_set
                    s.set_inputs(current, t)
                    cells[WHERE] = c_step
                    s.do_step(t, h)
                    cells[WHERE] = c_get
                    s.get_outputs(t)
            else:
                for s, c_set, _c_step, _c_get in where:
                    cells[WHERE] = c_set
                    s.set_inputs(current, t)
                for s, _c_set, c_step, _c_get in where:
                    cells[WHERE] = c_step
                    s.do_step(t, h)
                for s, _c_set, _c_step, c_get in where:
                    cells[WHERE] = c_get
                    s.get_outputs(t)
            data[k + 1, 0] = times[k + 1]
            data[k + 1, 1:] = current
            cells[ROWS] = k + 2
            if throttle is not None:
                throttle.step(k + 1, k + 2)
    finally:
        for inst in system.instances:
            cells[WHERE] = Monitor.code(position[inst.name], "freeInstance")
            slaves[inst.name].free()
        cells[WHERE] = 0
