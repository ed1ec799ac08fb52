"""Parameter sweeps (issue 13, docs/sweeps.md): ``sweep(spec, ...)`` runs a spec's samples with
every controller, writes ``runs.csv`` row by row, resumes, and returns a ``SweepTable``.

    table = cosim.sweep("study.toml", out="sweeps/study", executor="processes")
    table["max_abs_error_carry[1]"], table["controller"], table["status"]   # numpy arrays

``runs.csv`` (``columns``): ``run`` (the sample's index), ``controller``, each varied variable
as written in [vary] (the value that run used; empty for a controller that lacks it),
``status`` (ok, failed, rejected, crashed: cosim.sweeps.executors), ``message`` (the failure, one
line), ``warnings`` (metrics.json's, joined by "; "), every metric of metrics.json with the
per-joint lists as ``name[1]``..``name[4]`` (cosim.sweeps.executors.METRIC_COLUMNS) and
``wall_time_s`` [s]. Floats are written with ``repr`` (they read back bit for bit), None and
missing values as empty cells. The rows are in completion order; ``SweepTable`` sorts them by
run and controller.

The folder ``out``:
- is locked for the sweep (``.cosim-sweep.lock``; a second sweep into it is refused, exit 2);
- ``sweep.json`` holds the spec, its hash, the columns and the FMUs' sha256; a sweep into a
  folder whose hash differs is refused (exit 2), the same hash resumes: the rows of
  ``runs.csv`` are kept and only the missing (run, controller) pairs run. Each row is
  appended with one write and ``fsync``, so a stopped or killed sweep keeps every finished run
  (a half-written last line is cut off on resume);
- ``runs/<run>-<controller>/`` with ``result.csv`` and ``metrics.json`` with ``keep_runs``;
- ``summary.md`` and the plots of cosim.sweeps.report, when that module is there.

Before any run, the spec is checked against the FMUs (cosim.sweeps.spec) and a one-step run of
draw 0 of a few grid points (every grid value once) per controller finds values the FMUs
refuse (``rejected``): a bad spec is a ``SpecError`` (exit 2). SIGINT and SIGTERM stop the
sweep: the runs in flight are interrupted, every finished row is kept, and
``SweepInterrupted`` (an ``Interrupted``) says how many are done.
"""

from __future__ import annotations

import contextlib
import csv
import hashlib
import io
import json
import os
import re
import signal
import sys
import threading
from dataclasses import replace
from pathlib import Path
from typing import Any, Mapping

import numpy as np

from ..engine.errors import ConfigurationError, Interrupted, OutputError
from ..engine.locking import folder_lock
from ..engine.options import CALL_TIMEOUT_S, check_timeout
from ..engine.progress import count_bar
from .executors import (EXECUTORS, METRIC_COLUMNS, RunContext, available_cores, execute,
                        run_parallel, run_serial)
from .requirements import check as check_requirements
from .spec import Plan, SpecError, SweepSpec, check_limits, load_spec, plan

__all__ = ["sweep", "SweepTable", "SweepInterrupted", "columns", "EXECUTORS"]

STRING_COLUMNS = ("controller", "status", "message", "warnings", "pass", "failed")
_INT = re.compile(r"^-?\d+$")


def columns(p: Plan) -> tuple:
    """The header of runs.csv for plan ``p`` (module docstring)."""
    return ("run", "controller", *p.columns, "status", "message", "warnings",
            *METRIC_COLUMNS, "wall_time_s",
            *(("pass", "failed") if p.spec.requirements else ()))    # issue 24


def csv_cell(value: Any) -> str:
    """A runs.csv cell: empty for None, true/false, a float (numpy's too) by Python's repr (the
    shortest text that reads back to the same double), anything else by str."""
    if value is None:
        return ""
    if isinstance(value, (bool, np.bool_)):
        return "true" if value else "false"
    if isinstance(value, (float, np.floating)):
        return repr(float(value))
    return str(value)


class SweepTable:
    """The rows of a sweep: ``table[column]`` is a read-only numpy array (``run`` int64; a
    column of whole numbers int64; numbers float64 with NaN for an empty cell; ``controller``,
    ``status``, ``message``, ``warnings`` and any other text as object arrays of str),
    ``columns``, ``len(table)``, ``rows`` as dicts. Rows are sorted by (run, controller)."""

    def __init__(self, columns: tuple, cells: list):
        self.columns = tuple(columns)
        cells = sorted(cells, key=lambda r: (int(r[0]), r[1]))
        self._data = {c: _array(c, [r[i] for r in cells]) for i, c in enumerate(self.columns)}

    @classmethod
    def from_rows(cls, columns: tuple, rows: list) -> "SweepTable":
        return cls(columns, [[csv_cell(r.get(c)) for c in columns] for r in rows])

    @classmethod
    def read_csv(cls, path: str | Path) -> "SweepTable":
        with open(path, newline="") as f:
            reader = csv.reader(f)
            header = next(reader, None)
            if header is None:
                raise ValueError(f"{path} is empty")
            return cls(tuple(header), [r for r in reader if len(r) == len(header)])

    def __getitem__(self, name: str) -> np.ndarray:
        try:
            return self._data[name]
        except KeyError:
            raise KeyError(f"no column {name!r} in the sweep table") from None

    def __contains__(self, name: str) -> bool:
        return name in self._data

    def __len__(self) -> int:
        return len(self._data["run"]) if "run" in self._data else 0

    @property
    def rows(self) -> list:
        return [{c: self._data[c][i].item() if hasattr(self._data[c][i], "item")
                 else self._data[c][i] for c in self.columns} for i in range(len(self))]

    def __repr__(self) -> str:
        return f"SweepTable({len(self)} rows, {len(self.columns)} columns)"


def _array(column: str, cells: list) -> np.ndarray:
    if column == "run" or (column not in STRING_COLUMNS and cells
                           and all(_INT.match(c) for c in cells)):
        out = np.array([int(c) for c in cells], dtype=np.int64)
    elif column in STRING_COLUMNS:
        out = np.array(cells, dtype=object)
    else:
        try:
            out = np.array([float(c) if c else np.nan for c in cells], dtype=float)
        except ValueError:
            out = np.array(cells, dtype=object)
    out.setflags(write=False)
    return out


class SweepInterrupted(Interrupted):
    """SIGINT/SIGTERM stopped the sweep: ``done`` of ``total`` runs are in ``table`` (and in
    ``out``/runs.csv, when given); the same call with the same ``out`` resumes."""

    def __init__(self, signum: int, table: SweepTable, total: int, out: Path | None):
        super().__init__(signum, None)
        self.table, self.done, self.total, self.out = table, len(table), total, out
        self.args = (f"sweep interrupted ({signal.Signals(signum).name}): {self.done} of "
                     f"{total} runs done",)


def _sha256(path: Path) -> str:
    if path.is_dir():
        return "folder"
    return hashlib.sha256(path.read_bytes()).hexdigest()


class _Folder:
    """The sweep's output folder (module docstring): lock, sweep.json, runs.csv appends."""

    def __init__(self, out: Path, p: Plan, header: tuple, quiet: bool):
        self.out, self.header, self.plan, self.quiet = out, header, p, quiet
        self.runs = out / "runs.csv"
        self._lock = self._fd = None

    def __enter__(self) -> "_Folder":
        self._lock = contextlib.ExitStack()
        try:
            self._lock.enter_context(folder_lock(self.out, ".cosim-sweep.lock", "sweep folder",
                                                 "sweep"))
        except ConfigurationError as exc:
            raise SpecError(str(exc)) from None
        try:
            self.rows = self._resume()
            self._fd = os.open(self.runs, os.O_WRONLY | os.O_APPEND | os.O_CREAT, 0o644)
            if os.fstat(self._fd).st_size == 0:
                self._write(self.header)
        except BaseException:       # a refused folder is not left locked for the next sweep
            self.__exit__()
            raise
        return self

    def __exit__(self, *exc) -> None:
        if self._fd is not None:
            os.close(self._fd)
        if self._lock is not None:
            self._lock.close()

    def _resume(self) -> list:
        spec, fmus = self.plan.spec, {n: _sha256(p) for n, p in self.plan.fmu_files.items()}
        meta = self.out / "sweep.json"
        doc = {"hash": spec.hash, "spec": spec.canonical(), "columns": list(self.header),
               "fmus": fmus}
        if not meta.exists():
            if self.runs.exists() and self.runs.stat().st_size:
                raise SpecError(f"{self.runs} exists without sweep.json: give another --out")
            meta.write_text(json.dumps(doc, indent=2, default=str) + "\n")
            return []
        old = folder_record(meta, spec.hash, "sweep")
        if old.get("fmus") != fmus and not self.quiet:
            sys.stderr.write(f"warning: the FMUs differ from those the sweep in {self.out} "
                             f"started with (sweep.json)\n")
        if not self.runs.exists():
            return []
        data = self.runs.read_bytes()
        if data and not data.endswith(b"\n"):       # a write cut short: drop that line
            with open(self.runs, "r+b") as f:
                f.truncate(data.rfind(b"\n") + 1)
            data = data[:data.rfind(b"\n") + 1]
        lines = list(csv.reader(io.StringIO(data.decode())))
        if lines and tuple(lines[0]) != self.header:
            raise SpecError(f"{self.runs} has other columns than this version writes: give "
                            f"another --out")
        return [r for r in lines[1:] if len(r) == len(self.header)]

    def _write(self, cells) -> None:
        buf = io.StringIO()
        csv.writer(buf, lineterminator="\n").writerow(cells)
        try:
            os.write(self._fd, buf.getvalue().encode())
            os.fsync(self._fd)
        except OSError as exc:
            raise OutputError(f"writing {self.runs} failed ({exc.strerror or exc}); the rows "
                              f"before are kept, a resume runs the rest") from None

    def append(self, row: dict) -> list:
        files = row.pop("_files", None)
        if files:
            dest = self.out / "runs" / f"{row['run']}-{row['controller']}"
            try:
                dest.mkdir(parents=True, exist_ok=True)
                for name, data in files.items():
                    (dest / name).write_bytes(data)
            except OSError as exc:
                raise OutputError(f"writing {dest} failed ({exc.strerror or exc})") from None
        cells = [csv_cell(row.get(c)) for c in self.header]
        self._write(cells)
        return cells


@contextlib.contextmanager
def stop_signals():
    """SIGINT/SIGTERM raise Interrupted in the main thread (a run's own handlers take over
    while it runs in this process)."""
    if threading.current_thread() is not threading.main_thread():
        yield
        return

    def handle(signum, frame):
        raise Interrupted(signum, None)
    saved = {s: signal.signal(s, handle) for s in (signal.SIGINT, signal.SIGTERM)}
    try:
        yield
    finally:
        for s, h in saved.items():
            signal.signal(s, h)


def preflight_jobs(p: Plan) -> list:
    """Draw 0 of a few grid points that together hold every grid axis's every value (point k
    takes value min(k, n - 1) of each axis), with each controller."""
    axes, wanted = [len(a.args[0]) for a in p.spec.grid_axes], set()
    for k in range(max(axes, default=1)):
        index = 0
        for n in axes:
            index = index * n + min(k, n - 1)
        wanted.add(index * p.spec.n_draws)
    return [j for j in p.jobs if j.run in wanted]


def _preflight(p: Plan, ctx: RunContext) -> None:
    """A one-step run of each ``preflight_jobs``: a value the FMUs refuse is a SpecError.
    Always in a supervised child where there is fork, so that no FMU can end the sweep."""
    short = replace(ctx, stop_time=ctx.step_size, keep=False,
                    isolation="process" if hasattr(os, "fork") else ctx.isolation)
    for job in preflight_jobs(p):
        row = execute(job, short)
        if row.get("status") == "rejected":
            raise SpecError(f"run {job.run} ({job.name}) is refused by the FMUs: "
                            f"{row['message']}")
        if "_interrupted" in row:
            raise Interrupted(row["_interrupted"], None)


def folder_record(meta: Path, spec_hash: str, what: str) -> dict:
    """The record ``meta`` (sweep.json, tune.json) of the folder a sweep or tune resumes in;
    SpecError when it cannot be read or belongs to another spec (``what``: 'sweep', 'tune')."""
    try:
        old = json.loads(meta.read_text())
    except (OSError, ValueError) as exc:
        raise SpecError(f"cannot read {meta}: {exc}") from None
    if old.get("hash") != spec_hash:
        out = meta.parent
        raise SpecError(f"{out} holds another {what} (spec hash {str(old.get('hash'))[:12]}, "
                        f"this spec {spec_hash[:12]}): give another --out, or delete {out} "
                        f"to start again")
    return old


def check_executor(executor: str, workers: int | None, scheduler: str | None) -> None:
    """SpecError unless ``executor`` is known, ``workers`` a whole number > 0 (or None) and a
    ``scheduler`` given only to the dask executor and answering as a Dask scheduler; the dask
    executor needs the distributed package. Shared by cosim.sweep and cosim.tune."""
    if executor not in EXECUTORS:
        raise SpecError(f"executor {executor!r} is not one of {', '.join(EXECUTORS)}")
    if workers is not None and (isinstance(workers, bool) or not isinstance(workers, int)
                                or workers <= 0):
        raise SpecError(f"workers = {workers!r}: must be a whole number > 0")
    if scheduler is not None and executor != "dask":
        raise SpecError("a scheduler is for the dask executor (give --executor dask)")
    if executor == "dask":
        import importlib.util
        if importlib.util.find_spec("distributed") is None:
            raise SpecError("the dask executor needs the distributed package: pip install "
                            "'dualarm-fnn-bsmc[dask]'")
        if scheduler is not None:
            from .dask_executor import check_scheduler
            check_scheduler(scheduler)


def sweep(spec: str | os.PathLike | Mapping | SweepSpec, out: str | os.PathLike | None = None,
          executor: str = "processes", workers: int | None = None,
          scheduler: str | None = None, samples: int | None = None, seed: int | None = None,
          keep_runs: bool = False, fmu_dir: str | os.PathLike | None = None,
          quiet: bool = True, report: bool = True,
          call_timeout: float | None = CALL_TIMEOUT_S,
          max_wall: float | None = None) -> SweepTable:
    """Run the sweep ``spec`` (a TOML file, its dict, or a SweepSpec) and return its table.

    ``out``: folder of runs.csv and sweep.json (None: no files, no resume). ``executor``
    'serial', 'processes' (``workers``, default one per core this process may use: its CPU
    affinity) or 'dask' (a LocalCluster of as many processes, or the scheduler at
    ``scheduler``, 'tcp://HOST:PORT').
    ``samples``/``seed`` replace the spec's. ``keep_runs`` keeps each run's result.csv and
    metrics.json in ``out/runs/<run>-<controller>/``. ``quiet=False`` shows a progress bar on
    stderr. ``report`` writes cosim.sweeps.report's summary.md and plots into ``out`` at the
    end (when that module is installed). ``call_timeout``/``max_wall`` [s] bound each run as
    in cosim.run (a run past them is a ``timeout`` row). Raises SpecError (a ConfigurationError) for a bad
    spec or option before any run, SweepInterrupted on SIGINT/SIGTERM (the finished rows are
    kept), OutputError when runs.csv cannot be written.
    """
    check_executor(executor, workers, scheduler)
    if isinstance(spec, SweepSpec):
        spec = replace(spec, samples=spec.samples if samples is None else samples,
                       seed=spec.seed if seed is None else seed)
    else:
        spec = load_spec(spec, samples, seed)
    p = plan(spec, fmu_dir)
    header = columns(p)
    b = spec.base
    ctx = RunContext(case=b["case"], stop_time=b["stop_time"], step_size=b["step_size"],
                     algorithm=b["algorithm"], clock=b["clock"], engine=b["engine"],
                     isolation=b["isolation"], keep=keep_runs and out is not None,
                     fmu_dir=str(p.fmu_dir),
                     call_timeout=check_timeout("call_timeout", call_timeout),
                     max_wall=check_timeout("max_wall", max_wall))
    out = None if out is None else Path(out)
    # one table per worker in this machine's memory (a remote scheduler's are elsewhere)
    tables = 1 if executor == "serial" or scheduler else min(workers or available_cores(),
                                                              len(p.jobs))
    check_limits(p, tables, out if keep_runs else None)
    cells, counts = [], {}
    with stop_signals(), contextlib.ExitStack() as stack:
        try:
            _preflight(p, ctx)
            folder = None if out is None else stack.enter_context(
                _Folder(out, p, header, quiet))
            cells += [] if folder is None else folder.rows
            done = {(int(r[0]), r[1]) for r in cells}
            todo = [j for j in p.jobs if j.key not in done]
            if done and not quiet:
                sys.stderr.write(f"resuming {out}: {len(p.jobs) - len(todo)} of "
                                 f"{len(p.jobs)} runs done, {len(todo)} to run\n")
            bar = stack.enter_context(count_bar(len(todo), "run", "sweep", quiet or not todo))

            def on_row(row: dict) -> None:
                if spec.requirements:          # issue 24: cosim.sweeps.requirements
                    row.update(check_requirements(spec.requirements, row))
                cells.append(folder.append(row) if folder is not None else
                             [csv_cell(row.get(c)) for c in header])
                counts[row["status"]] = counts.get(row["status"], 0) + 1
                if row["status"] != "ok":
                    bar.set_postfix_str(", ".join(f"{n} {s}" for s, n in counts.items()
                                                  if s != "ok"), refresh=False)
                bar.update(1)

            if todo:
                n = min(workers or available_cores(), len(todo))    # the local pool or cluster
                run_jobs(executor, todo, ctx, n, scheduler, on_row, p.fmu_files,
                         p.controllers)
        except Interrupted as exc:
            raise SweepInterrupted(exc.signum, SweepTable(header, cells), len(p.jobs),
                                   out) from None
    table = SweepTable(header, cells)
    if out is not None and report:
        try:
            from .report import write_sweep_report
        except ModuleNotFoundError as exc:
            if exc.name != f"{__package__}.report":
                raise
        else:
            write_sweep_report(out / "runs.csv", out)
    return table


def run_jobs(executor: str, jobs, ctx: RunContext, workers: int, scheduler: str | None,
             on_row, fmu_files=None, controllers=None) -> None:
    """Run ``jobs`` on ``executor`` (cosim.sweeps.executors, cosim.sweeps.dask_executor) and
    give each row to ``on_row`` in the caller's thread, in completion order."""
    if executor == "serial":
        run_serial(jobs, ctx, on_row)
    elif executor == "processes":
        run_parallel(jobs, ctx, workers, on_row)
    else:
        from .dask_executor import run_dask
        run_dask(jobs, ctx, workers, scheduler, fmu_files, controllers, on_row)
