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
``Interrupted`` and the rows so far.
"""

from __future__ import annotations

import time as _time
from dataclasses import dataclass
from pathlib import Path
from typing import Callable

import numpy as np

from .errors import CosimError, Interrupted
from .fmi2_instance import FmuInstance, extract_fmu, forget_vanished_modules
from .fmi3_instance import FmuInstance3
from .options import check_run_options, time_grid
from .results import Result, check_table_fits
from .supervisor import (Monitor, SharedTable, StopRequest, check_isolation, outcome_error,
                         run_here, run_in_child)
from .system import System, check_system

__all__ = ["simulate", "Plan", "plan", "instance_class"]


def instance_class(info) -> type:
    """FmuInstance3 for an FMI 3.0 FMU, FmuInstance for FMI 2.0 (the only two model_info
    accepts)."""
    return FmuInstance3 if info.fmi_version == "3.0" else FmuInstance

#: Progress is reported at every tenth of the run and at least this often [s of wall time].
PROGRESS_S = 1.0


@dataclass
class Plan:
    """Everything a run needs before any FMU is loaded: checked, with the table's layout."""

    system: System
    algorithm: str
    infos: dict
    columns: list
    offsets: dict          # instance -> (first, stop) column of its outputs in the row
    times: list            # t_k, k = 0..n [s]
    steps: list            # h_k, k = 0..n-1 [s]
    unzipped: dict         # instance -> extracted FMU folder

    @property
    def n_steps(self) -> int:
        return len(self.steps)

    @property
    def shape(self) -> tuple:
        return (len(self.times), len(self.columns))


def plan(system: System, stop_time: float, step_size: float, algorithm: str = "gauss-seidel",
         start_time: float = 0.0, clock: str = "step-count") -> Plan:
    """Check the options and the system, refuse a table that cannot fit in memory, extract
    the FMUs, and lay out the columns (each instance's outputs, in instance order)."""
    n_steps = check_run_options(stop_time, step_size, algorithm, clock, start_time)
    infos = check_system(system)
    columns, offsets, n_cols = ["time"], {}, 0
    for inst in system.instances:
        outs = infos[inst.name].names("output")
        offsets[inst.name] = (n_cols, n_cols + len(outs))
        columns += [f"{inst.name}.{v}" for v in outs]
        n_cols += len(outs)
    check_table_fits(n_steps + 1, n_cols + 1)
    times, steps = time_grid(start_time, step_size, n_steps, clock)
    unzipped = {inst.name: extract_fmu(Path(inst.fmu)) for inst in system.instances}
    forget_vanished_modules()   # another host's deleted FMU folders (fmu_instance)
    return Plan(system, algorithm, infos, columns, offsets, times, steps, unzipped)


def simulate(system: System, stop_time: float, step_size: float,
             algorithm: str = "gauss-seidel", start_time: float = 0.0,
             clock: str = "step-count",
             progress: Callable[[float, float, float], None] | None = None,
             isolation: str = "process", stop: StopRequest | None = None) -> Result:
    """Run ``system`` from ``start_time`` for ``stop_time`` seconds in fixed steps.

    Returns a ``Result`` (rows 0..n, columns ``time`` then ``instance.variable``).
    ``clock`` is one of cosim.engine.options.CLOCKS; ``isolation`` "process" (a supervised child,
    the default) or "none" (in this process). Raises ``ConfigurationError`` for invalid
    options, ``CosimError`` on a failure (a crash of the child included) and ``Interrupted``
    when ``stop`` caught SIGINT/SIGTERM, each with the rows so far in ``error.result``.
    ``progress(fraction, t, wall_s)`` is called at every tenth of the run and at least every
    PROGRESS_S of wall time.
    """
    check_isolation(isolation)
    if stop is None:            # Ctrl-C of a script or a notebook: Interrupted with the rows
        with StopRequest() as own:
            return simulate(system, stop_time, step_size, algorithm, start_time, clock,
                            progress, isolation, own)
    p = plan(system, stop_time, step_size, algorithm, start_time, clock)
    stop.check()
    reporter = _Progress(p, progress)
    wall0 = _time.perf_counter()
    if isolation == "none":
        data, monitor = np.empty(p.shape), Monitor(shared=False)
        outcome = run_here(lambda m: execute(p, data, m, reporter), monitor, stop)
    else:
        table, monitor = SharedTable(p.shape), Monitor(shared=True)
        data = table.array
        try:
            outcome = run_in_child(lambda m: execute(p, data, m), monitor,
                                   on_poll=reporter.poll, stop=stop)
        except CosimError as err:   # the child could not be started
            err.result = Result(p.columns, data[:0], status=str(err), wall_time_s=0.0)
            raise
    wall = _time.perf_counter() - wall0
    rows = monitor.rows
    if outcome[0] == "ok":
        reporter.poll(monitor)
        return Result(p.columns, data, status="ok", wall_time_s=wall)
    err = outcome_error(outcome, monitor, [i.name for i in system.instances],
                        lambda rows: p.times[max(rows - 1, 0)])
    err.result = Result(p.columns, data[:rows], status=str(err), wall_time_s=wall)
    raise err


class _Progress:
    """Calls ``progress`` at every tenth of the run and at least every PROGRESS_S."""

    def __init__(self, p: Plan, progress):
        self.progress, self.times, self.n = progress, p.times, p.n_steps
        self.marks = {max(1, round(self.n * j / 10)) for j in range(1, 11)}
        self.wall0 = _time.perf_counter()
        self.last_wall, self.last_rows = self.wall0, 0

    def poll(self, monitor: Monitor) -> None:
        """From the supervisor: report when a tenth was passed or PROGRESS_S went by."""
        if self.progress is None:
            return
        rows = monitor.rows
        now = _time.perf_counter()
        done = rows - 1
        passed_mark = any(self.last_rows - 1 < m <= done for m in self.marks)
        if done >= 1 and rows != self.last_rows and (passed_mark
                                                     or now - self.last_wall >= PROGRESS_S):
            self.last_wall, self.last_rows = now, rows
            self.progress(done / self.n, self.times[done], now - self.wall0)

    def step(self, k: int, monitor: Monitor) -> None:
        """In-process: after macro step k (1-based count of steps done)."""
        if k in self.marks or (k & 255 == 0
                               and _time.perf_counter() - self.last_wall >= PROGRESS_S):
            self.poll(monitor)


def execute(p: Plan, data: np.ndarray, monitor: Monitor, reporter: _Progress | None = None):
    """The stepping loop: fill ``data`` (shape ``p.shape``) row by row and count the rows in
    ``monitor``; before every FMI call, record it in ``monitor`` (the supervisor names it if
    the process dies there). Raises CosimError, or Interrupted on a stop request (read once
    per macro step). The instances are always freed."""
    system, infos, times, steps = p.system, p.infos, p.times, p.steps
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
                                  [index[f"{c.src}.{c.src_var}"] for c in conns])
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
            cells[1] = Monitor.code(position[inst.name], "instantiate")
            slaves[inst.name].instantiate(p.unzipped[inst.name], times[0], times[-1])
        for s in order:
            cells[1] = Monitor.code(position[s.name], "enterInitializationMode")
            s.call("enterInitializationMode", t, s.fmu.enterInitializationMode,
                   phase="initialization")
            s.initialized = True
        for _ in order:
            for s, c_set, _c_step, c_get in where:
                cells[1] = c_get
                s.get_outputs(t, "enterInitializationMode", phase="initialization")
            for s, c_set, _c_step, c_get in where:
                cells[1] = c_set
                s.set_inputs(current, t, phase="initialization")
        for s in order:
            cells[1] = Monitor.code(position[s.name], "exitInitializationMode")
            s.call("exitInitializationMode", t, s.fmu.exitInitializationMode,
                   phase="initialization")
        for s, c_set, _c_step, c_get in where:
            cells[1] = c_get
            s.get_outputs(t, "exitInitializationMode", phase="initialization")
        data[0, 0] = t
        data[0, 1:] = current
        cells[0] = 1
        gauss_seidel = p.algorithm == "gauss-seidel"
        for k in range(n_steps):
            if cells[2]:
                raise Interrupted(cells[2], times[k])
            t, h = times[k], steps[k]
            if gauss_seidel:
                for s, c_set, c_step, c_get in where:
                    cells[1] = c_set
                    s.set_inputs(current, t)
                    cells[1] = c_step
                    s.do_step(t, h)
                    cells[1] = c_get
                    s.get_outputs(t)
            else:
                for s, c_set, _c_step, _c_get in where:
                    cells[1] = c_set
                    s.set_inputs(current, t)
                for s, _c_set, c_step, _c_get in where:
                    cells[1] = c_step
                    s.do_step(t, h)
                for s, _c_set, _c_step, c_get in where:
                    cells[1] = c_get
                    s.get_outputs(t)
            data[k + 1, 0] = times[k + 1]
            data[k + 1, 1:] = current
            cells[0] = k + 2
            if reporter is not None:
                reporter.step(k + 1, monitor)
    finally:
        for inst in system.instances:
            cells[1] = Monitor.code(position[inst.name], "freeInstance")
            slaves[inst.name].free()
        cells[1] = 0
