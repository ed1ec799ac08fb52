"""Sweep throughput by executor (benchmark, not a test: it prints, asserts nothing).

    python benchmarks/bench_sweep.py [--runs 64] [--stop-time 8] [--workers 2] [--repeats 1]
                                     [--executors serial,processes,dask,dask-scheduler]
                                     [--json FILE]

One sweep of ``--runs`` samples (Case 2, FNN-BSMC, 8 s at h = 1 ms, Gauss-Seidel; the plant's
link masses drawn +-20 %, so that every run differs) through ``cosim.sweep`` on FMUs built
fresh from this checkout, each time into a new output folder and without the report, with:

1. ``serial``: one run after the other in this process;
2. ``processes``: the process pool of ``--workers`` workers;
3. ``dask``: a ``distributed.LocalCluster`` of ``--workers`` worker processes x 1 thread, started
   by the sweep (its start-up is in the time, as a user pays it);
4. ``dask-scheduler``: a separately started ``dask scheduler`` and ``--workers`` separate
   ``dask worker --nthreads 1`` processes, started by this script and up (all workers
   connected) before the clock starts; the script stops them at the end.

For each it prints the wall time of the ``cosim.sweep`` call, runs per minute, the speed-up over
serial, the median of the rows' own ``wall_time_s`` (one run as the executor saw it), the CPU
time per run of every process involved (this one and its descendants; for the separately
started cluster also the scheduler, the workers and theirs: psutil, counted while they live
and through their parents once reaped; the LocalCluster's workers end their helper
processes, and reap them, when they close), the CPU
that other processes used meanwhile (/proc/stat less ours), the machine's busy cores on
average and the load average (the machine may be shared: a figure taken while others ran is
not a measurement of the executor) and whether every row is ok and equal, metric for metric,
to the serial sweep's. For the Dask ones it also prints the executor's one-time start-up
(``import distributed`` the first time, the FMU bundle, the LocalCluster, the client, the
worker plugin, the scatter of the FMUs: everything before the first task is submitted) and
its shutdown (cancel, closing the client and the cluster), as cosim.sweeps.dask_executor logs
them at DEBUG level.

Then the targets (issues 13 and 25): the process pool's speed-up >= 1.8x on 2 cores, and
Dask's overhead per run against the process pool, <= 5 % of the pool's time per run, judged
on the time per run with the start-up and shutdown apart:
(t_dask - start - shutdown - t_processes) / runs; the pool's time keeps its own start and
close (spawning its workers, joining them), which is therefore to Dask's favour by a few
tenths of a second. The old figure with everything included, (t_dask - t_processes) / runs,
is printed too, and so is the CPU counterpart where it is counted.
``--repeats`` runs the whole set again (interleaved) and reports medians.
"""

from __future__ import annotations

import argparse
import json
import logging
import math
import os
import shutil
import signal
import socket
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
if str(REPO) not in sys.path:
    sys.path.insert(0, str(REPO))

import numpy as np  # noqa: E402

import build_fmus  # noqa: E402
import cosim  # noqa: E402

EXECUTORS = ("serial", "processes", "dask", "dask-scheduler")
#: Columns that depend on the wall clock or are text, left out of the equality check.
NOT_COMPARED = ("wall_time_s", "real_time_factor", "message", "warnings")
TARGET_SPEEDUP = 1.8
TARGET_DASK_OVERHEAD = 0.05


def sweep_function():
    """``cosim.sweep`` (the API), or the engine module's function before it is exported."""
    function = getattr(cosim, "sweep", None)
    if callable(function):
        return function
    from cosim.sweeps.sweep import sweep
    return sweep


def spec(runs: int, stop_time: float) -> dict:
    return {"samples": runs, "seed": 2026,
            "base": {"case": 2, "controller": "fnn-bsmc", "stop_time": stop_time,
                     "step_size": 1e-3, "algorithm": "gauss-seidel"},
            "vary": {f"plant.m[{j}]": "relative(0.2)" for j in (1, 2, 3, 4)}}


def machine() -> dict:
    """bench_cosim's description of the machine (the cores and Python alone while bench_cosim
    does not import), with dask's version."""
    import platform

    import dask
    try:
        from bench_cosim import machine as cosim_machine
        described = cosim_machine()
    except ImportError:
        described = {"cores": os.cpu_count(), "python": platform.python_version()}
    return {**described, "dask": dask.__version__}


# --- the separately started Dask cluster ------------------------------------------------------
def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


class ExternalCluster:
    """``dask scheduler`` and ``workers`` x ``dask worker --nthreads 1``, each in a session of
    its own; ``stop`` ends exactly these processes (and their own children, by group id)."""

    def __init__(self, workers: int, log_dir: Path) -> None:
        dask = Path(sys.executable).with_name("dask")
        command = [str(dask)] if dask.exists() else [sys.executable, "-m", "dask"]
        self.address = f"tcp://127.0.0.1:{_free_port()}"
        self.procs = []
        self.workers = workers
        try:
            self._start(command + ["scheduler", "--host", "127.0.0.1", "--port",
                                   self.address.rsplit(":", 1)[1], "--no-dashboard"],
                        log_dir / "scheduler.log")
            for k in range(workers):
                self._start(command + ["worker", self.address, "--nthreads", "1",
                                       "--nworkers", "1", "--no-dashboard", "--name",
                                       f"bench-{k}"], log_dir / f"worker-{k}.log")
        except BaseException:
            self.stop()             # the ones already started
            raise

    def _start(self, argv: list, log: Path) -> None:
        with open(log, "wb") as f:
            self.procs.append(subprocess.Popen(argv, stdout=f, stderr=subprocess.STDOUT,
                                               stdin=subprocess.DEVNULL,
                                               start_new_session=True))

    def wait_ready(self, timeout: float = 120.0) -> float:
        """Seconds until the scheduler answers and every worker is connected."""
        from distributed import Client
        t0 = time.perf_counter()
        deadline = t0 + timeout
        while True:
            for p in self.procs:
                if p.poll() is not None:
                    raise RuntimeError(f"{p.args[1]} exited with status {p.returncode}")
            try:
                with Client(self.address, timeout=5) as client:
                    client.wait_for_workers(self.workers, timeout=max(1.0, deadline
                                                                      - time.perf_counter()))
                return time.perf_counter() - t0
            except (OSError, TimeoutError):
                if time.perf_counter() > deadline:
                    raise

    def stop(self) -> None:
        for p in reversed(self.procs):          # the workers first, the scheduler last
            if p.poll() is None:
                p.send_signal(signal.SIGTERM)
        for p in reversed(self.procs):
            try:
                p.wait(timeout=20)
            except subprocess.TimeoutExpired:
                os.killpg(p.pid, signal.SIGKILL)    # the session this script started
                p.wait()


# --- the Dask executor's own account of its start-up and shutdown ------------------------------
class DaskPhases(logging.Handler):
    """Collects the start-up and shutdown phases [s] that cosim.sweeps.dask_executor logs at
    DEBUG level (records with ``cosim_dask_start`` / ``cosim_dask_close``)."""

    def __init__(self) -> None:
        super().__init__(logging.DEBUG)
        self.start: dict = {}
        self.close: dict = {}

    def emit(self, record: logging.LogRecord) -> None:
        self.start.update(getattr(record, "cosim_dask_start", {}))
        self.close.update(getattr(record, "cosim_dask_close", {}))

    def __enter__(self) -> "DaskPhases":
        logger = logging.getLogger("cosim.sweeps.dask_executor")
        self._level = logger.level
        logger.setLevel(logging.DEBUG)
        logger.addHandler(self)
        return self

    def __exit__(self, *exc) -> None:
        logger = logging.getLogger("cosim.sweeps.dask_executor")
        logger.removeHandler(self)
        logger.setLevel(self._level)


# --- one timed sweep ---------------------------------------------------------------------------
def cpu_seconds(pids: list) -> float:
    """User + system CPU of the processes ``pids`` and all their descendants: the living ones'
    own, and the reaped ones' through their parents' children_* times."""
    import psutil
    total, seen = 0.0, set()
    for pid in pids:
        try:
            root = psutil.Process(pid)
            procs = [root, *root.children(recursive=True)]
        except psutil.NoSuchProcess:
            continue
        for proc in procs:
            if proc.pid in seen:
                continue
            seen.add(proc.pid)
            try:
                t = proc.cpu_times()
            except psutil.NoSuchProcess:        # ended between the listing and now
                continue
            total += t.user + t.system + t.children_user + t.children_system
    return total


def machine_cpu_seconds() -> float | None:
    """Busy CPU seconds of the whole machine so far (/proc/stat; None elsewhere)."""
    try:
        fields = Path("/proc/stat").read_text().splitlines()[0].split()[1:]
    except OSError:
        return None
    user, nice, system, _idle, _iowait, irq, softirq, steal = map(int, fields[:8])
    return (user + nice + system + irq + softirq + steal) / os.sysconf("SC_CLK_TCK")


def timed_sweep(run_sweep, executor: str, args, fmu_dir: Path, out: Path,
                cluster: "ExternalCluster | None") -> dict:
    shutil.rmtree(out, ignore_errors=True)
    kind = "dask" if executor.startswith("dask") else executor
    pids = [os.getpid()] + ([p.pid for p in cluster.procs] if cluster else [])
    cpu0, all0, load0 = cpu_seconds(pids), machine_cpu_seconds(), os.getloadavg()[0]
    with DaskPhases() as phases:
        t0 = time.perf_counter()
        table = run_sweep(spec(args.runs, args.stop_time), out=out, executor=kind,
                          workers=None if kind == "serial" else args.workers,
                          scheduler=cluster.address if cluster else None, fmu_dir=fmu_dir,
                          quiet=True, report=False)
        wall = time.perf_counter() - t0
    time.sleep(0.5)                 # let the pool's workers end, so that they are counted
    ours = cpu_seconds(pids) - cpu0
    everything = machine_cpu_seconds()
    busy = None if None in (all0, everything) else (everything - all0) / wall
    foreign = None if None in (ours, all0, everything) else everything - all0 - ours
    cpu = None if ours is None else ours / len(table)
    status = list(table["status"])
    return {"wall_s": wall, "rows": len(table), "ok": status.count("ok"),
            "run_wall_median_s": float(np.median(table["wall_time_s"])),
            "cpu_per_run_s": cpu, "foreign_cpu_s": foreign, "busy_cores": busy,
            "start_s": sum(phases.start.values()), "close_s": sum(phases.close.values()),
            "start_phases_s": phases.start, "close_phases_s": phases.close,
            "load_before": load0,
            "load_after": os.getloadavg()[0], "table": table}


def same_results(a, b) -> bool:
    """Every metric column of two sweep tables equal (NaN equal to NaN), rows by run."""
    if len(a) != len(b) or list(a["run"]) != list(b["run"]):
        return False
    for column in a.columns:
        if column in NOT_COMPARED or column not in b:
            continue
        x, y = a[column], b[column]
        if x.dtype.kind == "f":
            if not np.array_equal(x, y, equal_nan=True):
                return False
        elif list(x) != list(y):
            return False
    return True


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--runs", type=int, default=64, help="runs per sweep")
    parser.add_argument("--stop-time", type=float, default=8.0, help="simulated time [s]")
    parser.add_argument("--workers", type=int, default=2, help="workers of the parallel ones")
    parser.add_argument("--repeats", type=int, default=1, help="repeats of the set (median)")
    parser.add_argument("--executors", default=",".join(EXECUTORS),
                        help=f"comma-separated subset of {', '.join(EXECUTORS)}")
    parser.add_argument("--json", type=Path, help="also write the figures to this file")
    args = parser.parse_args()
    chosen = [e.strip() for e in args.executors.split(",") if e.strip()]
    if args.runs < 1 or args.stop_time <= 0 or args.workers < 1 or args.repeats < 1:
        parser.error("--runs, --workers and --repeats must be >= 1 and --stop-time > 0")
    if not chosen or set(chosen) - set(EXECUTORS):
        parser.error(f"--executors takes a subset of {', '.join(EXECUTORS)}")
    run_sweep = sweep_function()
    figures: dict = {"machine": machine(), "runs": args.runs, "stop_time_s": args.stop_time,
                     "workers": args.workers, "repeats": args.repeats, "executors": {}}
    print("machine:", ", ".join(f"{k} {v}" for k, v in figures["machine"].items()))
    print(f"{args.runs} runs of {args.stop_time:g} s (Case 2, FNN-BSMC, h = 1 ms); "
          f"{args.workers} workers; {args.repeats} repeat(s)")
    with tempfile.TemporaryDirectory(prefix="bench_sweep_") as tmp:
        tmp = Path(tmp)
        fmu_dir = tmp / "fmus"
        build_fmus.build_all(fmu_dir)
        cluster = None
        try:
            if "dask-scheduler" in chosen:
                cluster = ExternalCluster(args.workers, tmp)
                print(f"dask scheduler at {cluster.address} with {args.workers} workers "
                      f"x 1 thread: up in {cluster.wait_ready():.1f} s (not timed)")
            # warm-up: the first import of the FMUs' code and the page cache
            run_sweep(spec(1, 0.1), out=None, executor="serial", fmu_dir=fmu_dir,
                      quiet=True, report=False)
            walls, cpus = {e: [] for e in chosen}, {e: [] for e in chosen}
            net = {e: [] for e in chosen}           # the wall less start-up and shutdown
            last = {}
            for _ in range(args.repeats):
                for e in chosen:
                    last[e] = timed_sweep(run_sweep, e, args, fmu_dir, tmp / f"out-{e}",
                                          cluster if e == "dask-scheduler" else None)
                    walls[e].append(last[e]["wall_s"])
                    cpus[e].append(last[e]["cpu_per_run_s"])
                    net[e].append(last[e]["wall_s"] - last[e]["start_s"] - last[e]["close_s"])
                    print(f"  {e:>15}: {last[e]['wall_s']:7.1f} s, "
                          f"{_num(last[e]['cpu_per_run_s'])} s CPU per run, "
                          f"{_num(last[e]['foreign_cpu_s'])} s CPU of other processes, "
                          f"{_num(last[e]['busy_cores'])} cores busy, "
                          f"load average {last[e]['load_before']:.2f} -> "
                          f"{last[e]['load_after']:.2f}", flush=True)
                    if last[e]["start_phases_s"]:
                        print(f"  {'':>15}  start-up {last[e]['start_s']:.2f} s "
                              f"({_phases(last[e]['start_phases_s'])}), shutdown "
                              f"{last[e]['close_s']:.2f} s "
                              f"({_phases(last[e]['close_phases_s'])})", flush=True)
        finally:
            if cluster is not None:
                cluster.stop()
    report(figures, chosen, walls, cpus, net, last, args)
    if args.json:
        args.json.write_text(json.dumps(figures, indent=2) + "\n")


def _num(value) -> str:
    return "n/a" if value is None else f"{value:.2f}"


def _phases(phases: dict) -> str:
    return ", ".join(f"{name} {seconds:.2f}" for name, seconds in phases.items())


def report(figures: dict, chosen: list, walls: dict, cpus: dict, net: dict, last: dict,
           args) -> None:
    wall = {e: statistics.median(walls[e]) for e in chosen}
    runs_only = {e: statistics.median(net[e]) for e in chosen}
    cpu = {e: None if None in cpus[e] else statistics.median(cpus[e]) for e in chosen}
    reference = last.get("serial")
    print()
    print(f"{'executor':>15} {'wall [s]':>9} {'runs/min':>9} {'speed-up':>9} "
          f"{'run [s]':>8} {'CPU/run [s]':>12} {'ok':>7} {'= serial':>9}")
    for e in chosen:
        speedup = wall["serial"] / wall[e] if "serial" in wall else math.nan
        same = same_results(reference["table"], last[e]["table"]) if reference else None
        row = {"wall_s": wall[e], "walls_s": walls[e], "runs_per_min": 60 * args.runs / wall[e],
               "speedup_over_serial": speedup, "run_wall_median_s": last[e]["run_wall_median_s"],
               "cpu_per_run_s": cpu[e], "cpus_per_run_s": cpus[e],
               "ok": last[e]["ok"], "rows": last[e]["rows"], "equal_to_serial": same,
               "wall_less_start_close_s": runs_only[e], "walls_less_start_close_s": net[e],
               "start_s": last[e]["start_s"], "close_s": last[e]["close_s"],
               "start_phases_s": last[e]["start_phases_s"],
               "close_phases_s": last[e]["close_phases_s"]}
        figures["executors"][e] = row
        print(f"{e:>15} {wall[e]:9.1f} {row['runs_per_min']:9.1f} {speedup:8.2f}x "
              f"{row['run_wall_median_s']:8.2f} {_num(cpu[e]):>12} "
              f"{row['ok']:>3}/{row['rows']:<3} "
              f"{'-' if same is None else 'yes' if same else 'NO':>9}")
    print()
    targets = {}
    if "serial" in wall and "processes" in wall:
        s = wall["serial"] / wall["processes"]
        targets["processes_speedup"] = s
        print(f"target: process pool speed-up >= {TARGET_SPEEDUP}x on {args.workers} workers: "
              f"{s:.2f}x, {'met' if s >= TARGET_SPEEDUP else 'NOT met'}")
    for e in ("dask", "dask-scheduler"):
        if e in wall and "processes" in wall:
            pool_run = wall["processes"] / args.runs
            per_run = runs_only[e] / args.runs - pool_run
            relative = per_run / pool_run
            all_in = (wall[e] - wall["processes"]) / args.runs
            cpu_extra = None if None in (cpu[e], cpu["processes"]) else \
                cpu[e] - cpu["processes"]
            start = statistics.median(w - n for w, n in zip(walls[e], net[e]))
            targets[f"{e}_overhead_per_run_s"] = per_run
            targets[f"{e}_overhead_relative"] = relative
            targets[f"{e}_start_close_s"] = start
            targets[f"{e}_all_included_overhead_per_run_s"] = all_in
            targets[f"{e}_all_included_overhead_relative"] = all_in / pool_run
            targets[f"{e}_cpu_overhead_per_run_s"] = cpu_extra
            print(f"target: {e} overhead per run against the process pool <= "
                  f"{TARGET_DASK_OVERHEAD:.0%} (start-up and shutdown, {start:.2f} s, apart): "
                  f"{1000 * per_run:+.0f} ms per run, {relative:+.1%}, "
                  f"{'met' if relative <= TARGET_DASK_OVERHEAD else 'NOT met'}"
                  + ("" if cpu_extra is None else f" (CPU: {1000 * cpu_extra:+.0f} ms per run, "
                                                  f"{cpu_extra / cpu['processes']:+.1%})"))
            print(f"        {e} with its start-up and shutdown included: "
                  f"{1000 * all_in:+.0f} ms per run, {all_in / pool_run:+.1%}")
    figures["targets"] = targets


if __name__ == "__main__":
    main()
