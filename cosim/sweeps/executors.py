"""Running a sweep's jobs: one run (``execute``) and the executors serial, processes, dask.

A run is ``cosim.run`` exactly as ``python -m cosim run`` makes it (the default isolation runs
the FMUs in a forked child), and its outcome is a plain row (a dict; ``row_for``):

- ``ok``; ``failed`` (a CosimError during the run: divergence, an infeasible grasp, an FMU
  error, or any other exception, named); ``rejected`` (a value the FMUs refuse before the
  first step, phase parameter or initialization); ``crashed`` (the simulation process died:
  it is run once more, and only a second death is ``crashed``); ``timeout`` (an FMI call did
  not return within the call timeout, or the run outlasted ``max_wall``: the message names
  the call and the time; not retried, the sweep goes on).
- The metrics are metrics.json's, flattened: a per-joint list ``rmse`` becomes ``rmse[1]`` ..
  ``rmse[4]`` (``METRIC_COLUMNS``: derived from dualarm.metrics, plus ``stopped_at_s``; the
  wall-time figures are left out but for ``wall_time_s``, the row's whole wall time [s]).

Executors (cosim.sweeps.sweep.run_jobs picks one; ``on_row`` is called in the caller's thread
for each finished row, in completion order):

- ``serial``: in this process, one run after the other.
- ``processes``: a pebble ``ProcessPool`` (spawn: the caller may run threads) with one run in
  flight per worker (cosim.sweeps.sweep's default: one per core of ``available_cores``). A
  worker that dies fails only its own run (pebble's ProcessExpired) and pebble starts another
  worker; that run is retried once, alone, so a run that kills its worker again is ``crashed``
  and the others complete. Workers ignore SIGINT (a Ctrl-C reaches the whole process group:
  the sweep decides) and die with the sweep's process (PR_SET_PDEATHSIG, also after kill -9).
  On a stop every worker gets SIGTERM at once, which a run in flight takes as its stop
  request: it ends at its next step (a child stuck in a call is killed after the
  supervisor's GRACE_S) and is not a row (a resume runs it again); pebble's stop then ends
  the workers (SIGKILL after 3 s). A second signal meanwhile ends the sweep at once.
- ``dask``: cosim.sweeps.dask_executor (the FMUs travel to the workers as bytes).
"""

from __future__ import annotations

import os
import signal
import tempfile
import time as _time
from collections import deque
from dataclasses import dataclass
from pathlib import Path
from typing import Mapping

import numpy as np
from dualarm.metrics import tracking_metrics

from ..engine.errors import ConfigurationError, CosimError, Interrupted, RunTimeout
from ..engine.interrupts import die_with_parent, exit_on_signal
from ..engine.options import CALL_TIMEOUT_S

EXECUTORS = ("serial", "processes", "dask")
STATUSES = ("ok", "failed", "rejected", "crashed", "timeout")
#: The line of a second signal while a sweep stops (cosim.engine.interrupts.exit_on_signal).
SECOND_SIGNAL = ("sweep stopped at once by a second {signal}: the runs in flight were killed; "
                 "every finished row is in runs.csv, the same command resumes")


def _metric_columns() -> tuple:
    """``stopped_at_s`` and dualarm.metrics' keys; a list of n per joint as name[1..n]."""
    t, z = np.array([0.0, 1.0, 2.0]), np.zeros((3, 4))
    keys = {"stopped_at_s": 0.0, **tracking_metrics(t, z, z, z, np.ones((3, 2)), 1.0)}
    return tuple(c for k, v in keys.items() for c in
                 ([f"{k}[{i + 1}]" for i in range(len(v))] if isinstance(v, list) else [k]))


METRIC_COLUMNS = _metric_columns()


@dataclass(frozen=True)
class RunContext:
    """What every run of a sweep shares: cosim.run's options, the FMU folder, whether to send
    back the run's files, and (dask) {controller ref: file name in the FMU bundle}."""

    case: int
    stop_time: float
    step_size: float
    algorithm: str
    clock: str
    engine: str
    isolation: str
    fmu_dir: str
    keep: bool = False
    controller_files: Mapping[str, str] | None = None
    call_timeout: float | None = CALL_TIMEOUT_S
    max_wall: float | None = None


def _flat_metrics(metrics: Mapping) -> dict:
    out = {}
    for key, value in metrics.items():
        if isinstance(value, (list, tuple)):
            out.update((f"{key}[{i + 1}]", v) for i, v in enumerate(value))
        else:
            out[key] = value
    return {c: out.get(c) for c in METRIC_COLUMNS}


def row_for(job, status: str, message: str, result=None, wall: float = 0.0) -> dict:
    """The row of ``job`` (a cosim.sweeps.spec.Job): run, controller, values, status, message,
    warnings, the metrics of ``result`` (None: empty) and the wall time [s]."""
    metrics = getattr(result, "metrics", None) or {}
    return {"run": job.run, "controller": job.name, **job.values, "status": status,
            "message": " ".join(str(message).split()),
            "warnings": "; ".join(metrics.get("warnings") or ()),
            **_flat_metrics(metrics), "wall_time_s": wall}


def _files(result) -> dict:
    """result.csv and metrics.json of a run as bytes (the caller writes them)."""
    with tempfile.TemporaryDirectory(prefix="cosim-sweep-run-") as tmp:
        return {name: Path(write(Path(tmp) / name)).read_bytes()
                for name, write in (("result.csv", result.write_csv),
                                    ("metrics.json", result.write_metrics))}


def execute(job, ctx: RunContext) -> dict:
    """Run ``job``; its row (module docstring). An interrupted run gives {"_interrupted":
    signal number} instead (it is not a row: it is run again on resume)."""
    from ..robot.api import run

    controller = job.ref
    if ctx.controller_files and job.ref in ctx.controller_files:
        controller = str(Path(ctx.fmu_dir) / ctx.controller_files[job.ref])
    options = dict(case=ctx.case, controller=controller, stop_time=ctx.stop_time,
                   step_size=ctx.step_size, algorithm=ctx.algorithm, clock=ctx.clock,
                   engine=ctx.engine, isolation=ctx.isolation, overrides=dict(job.overrides),
                   fmu_dir=ctx.fmu_dir, quiet=True, plots=False,
                   call_timeout=ctx.call_timeout, max_wall=ctx.max_wall)
    wall0 = _time.perf_counter()
    result, first = None, None
    for attempt in (1, 2):
        try:
            result = run(**options)
            status, message = "ok", ""
        except RunTimeout as err:
            result, status, message = err.result, "timeout", str(err)
        except CosimError as err:
            result = err.result
            if err.crashed and attempt == 1:
                first = err
                continue
            status = "crashed" if err.crashed else "failed" if err.phase == "step" else \
                "rejected"
            message = str(err)
        except Interrupted as err:
            return {"_interrupted": err.signum}
        except ConfigurationError as err:
            status, message = "rejected", str(err)
        except Exception as err:  # noqa: BLE001 - a run's failure is a row, never a lost sweep
            status, message = "failed", f"{type(err).__name__}: {err}"
        break
    if first is not None:
        message = f"{message}; retried once" if status == "crashed" else \
            f"{message + '; ' if message else ''}the first attempt crashed: {first}"
    row = row_for(job, status, message, result, _time.perf_counter() - wall0)
    if ctx.keep and result is not None:
        row["_files"] = _files(result)
    return row


def available_cores() -> int:
    """The cores this process may run on: its CPU affinity (a SLURM allocation, a cgroup
    cpuset, taskset) where there is one, else ``os.cpu_count()``; at least 1."""
    try:
        return len(os.sched_getaffinity(0)) or 1
    except (AttributeError, OSError):
        return os.cpu_count() or 1


def died_row(job, why: str) -> dict:
    return row_for(job, "crashed", f"the worker process died running it, twice ({why})")


# --- serial and processes ------------------------------------------------------------------
def run_serial(jobs, ctx, on_row) -> None:
    for job in jobs:
        row = execute(job, ctx)
        if "_interrupted" in row:
            raise Interrupted(row["_interrupted"], None)
        on_row(row)


def _pool(workers: int):
    """A pebble ProcessPool of ``workers`` spawned processes (the caller may run threads; a
    pebble worker ignores SIGINT, and SIGTERM ends it between runs) that die with this one."""
    import multiprocessing

    from pebble import ProcessPool
    return ProcessPool(max_workers=workers, context=multiprocessing.get_context("spawn"),
                       initializer=die_with_parent, initargs=(os.getpid(),))


def run_parallel(jobs, ctx, workers: int, on_row) -> None:
    """The ``processes`` executor (module docstring) on a pebble pool: a worker that dies fails
    only its own run's future (ProcessExpired) and pebble starts another in its place, so the
    run that killed it is known; it runs once more alone (while nothing else is in flight),
    and a second death makes it a ``crashed`` row."""
    from concurrent.futures import FIRST_COMPLETED, wait
    from concurrent.futures.process import BrokenProcessPool

    from pebble import ProcessExpired

    from ..engine.fmi2_instance import remove_orphaned_extractions

    queue, solo, deaths, inflight = deque(jobs), deque(), {}, {}
    pool = _pool(workers)
    try:
        while queue or solo or inflight:
            while True:                         # a retry waits for an empty pool, runs alone
                retrying = any(j.key in deaths for j in inflight.values())
                source = solo if solo and not inflight else queue if queue and not solo \
                    and not retrying and len(inflight) < workers else None
                if source is None:
                    break
                if not pool.active:             # broken: its workers died, runs in flight too
                    pool.stop()
                    pool.join()
                    pool = _pool(workers)
                job = source.popleft()
                inflight[pool.schedule(execute, (job, ctx))] = job
            done, _ = wait(inflight, return_when=FIRST_COMPLETED)
            for future in done:
                job = inflight.pop(future)      # before on_row: _stop_pool must not write it
                try:
                    row = future.result()
                except (ProcessExpired, BrokenProcessPool) as exc:
                    deaths[job.key] = deaths.get(job.key, 0) + 1
                    if deaths[job.key] >= 2:
                        on_row(died_row(job, _death(exc)))
                    else:
                        solo.append(job)
                    continue
                if "_interrupted" in row:       # SIGTERM reached the worker itself
                    raise Interrupted(row["_interrupted"], None)
                on_row(row)
    except BaseException:
        _stop_pool(pool, inflight, on_row)
        remove_orphaned_extractions()
        raise
    pool.close()
    pool.join()
    remove_orphaned_extractions()   # pebble ends its workers by SIGTERM: no atexit ran there


def _workers(pool) -> list:
    """The pool's worker processes (multiprocessing Process objects, which pebble keeps in its
    worker manager; a pebble without it: none, and its own stop signals them one by one)."""
    manager = getattr(getattr(pool, "_pool_manager", None), "worker_manager", None)
    return [w for w in list(getattr(manager, "workers", {}).values())
            if getattr(w, "pid", None) and hasattr(w, "join")]


def _suppress_lookup():
    import contextlib
    return contextlib.suppress(ProcessLookupError, PermissionError)


def _death(exc: BaseException) -> str:
    """How a worker died: its signal or exit status (pebble's ProcessExpired.exitcode)."""
    code = getattr(exc, "exitcode", None)
    if isinstance(code, int) and code < 0:
        try:
            return f"{signal.Signals(-code).name}"
        except ValueError:
            pass
    return f"exit status {code}" if isinstance(code, int) else str(exc) or type(exc).__name__


def _stop_pool(pool, inflight: dict, on_row) -> None:
    """Stop the pool (module docstring): pebble is told to stop first (so that it starts no
    worker in place of one that exits now: a worker spawned while the pool goes away fails
    with a traceback), then every worker gets SIGTERM at once, which a run in flight takes as
    its stop request (it ends at its next step; its row is not written, a resume runs it
    again); then pebble's own stop (SIGTERM, and SIGKILL after 3 s) ends the workers. The
    rows of the runs that had finished are kept."""
    exit_on_signal(SECOND_SIGNAL)
    pool.stop()             # first: pebble starts no worker in place of one that leaves now
    workers = _workers(pool)
    for worker in workers:
        with _suppress_lookup():
            os.kill(worker.pid, signal.SIGTERM)
    pool.join()             # pebble: SIGTERM again (a worker between runs leaves at once,
    #                         a run still stopping is cut), SIGKILL after its term_timeout
    for future in inflight:
        if future.done() and not future.cancelled() and future.exception() is None \
                and "_interrupted" not in future.result():
            on_row(future.result())
