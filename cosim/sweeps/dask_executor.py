"""The sweep's dask executor, ``run_dask`` (cosim.sweeps.executors runs serial and processes).

- The cluster: ``distributed.LocalCluster`` (``workers`` single-threaded worker processes;
  cosim.sweeps.sweep's default is one per core this process may use, executors'
  ``available_cores``) without a scheduler address, else ``Client(scheduler)``. The retries
  are Dask's: each run is one task with ``retries=1`` (a task that raised runs once more),
  and the local cluster's scheduler has ``allowed-failures = 1`` (a task whose worker died is
  rescheduled once, then it is ``KilledWorker``); a scheduler of your own keeps its setting
  (default 3). A worker that dies is restarted by its nanny. The local cluster also turns
  off or slows the timed housekeeping a sweep does not use (``LOCAL_CLUSTER_CONFIG``).
- The FMUs travel as bytes: the client reads every FMU of the sweep (``fmu_bundle``: plant,
  trajectory, disturbance, each controller; an unzipped controller folder is zipped) and
  scatters them as one object, broadcast to the workers; a task writes them once per host to
  ``<tempdir>/cosim-fmu-cache-<uid>/<sha256 of the bundle>/`` (``fmu_cache``, atomic by rename)
  and runs from there. That folder is this user's (mode 0o700; one another user owns or
  others may write is not used: a private one of the process instead), a copy is used only
  while every file has its sha256 of the bundle's manifest (else it is written again;
  hashed on a worker process's first use and again when a file's inode, size or mtime
  changed: not the 11 MB again per run), and copies unused for ``CACHE_MAX_AGE_S`` go when a
  new one is written. The workers need the project installed, and no shared file system.
- A Dask worker runs threads, and forking a threaded process is unsafe (docs/design.md,
  "Isolation"), so a task does not run the FMUs in the worker: each worker thread has a helper
  process of its own (``python -c``, single-threaded; one run at a time), which runs
  ``executors.execute`` as ``cosim run`` does (its FMUs in a forked, supervised child, and a
  dead child run once more there). The helper is a plain subprocess, because a Dask worker
  is daemonic and multiprocessing starts no child of a daemonic process. A helper that dies
  fails the task (``HelperDied``; the next task starts a new helper), which Dask retries
  once; a second death, or ``KilledWorker``, is a ``crashed`` row. A helper runs every run
  of its thread, so its imports and its extraction of the FMUs are paid once, as in a pool
  worker; a local cluster's worker that closes ends its idle helpers (they exit and remove
  their extraction) before its thread ends, which PR_SET_PDEATHSIG would answer by a SIGKILL.
- Stops and lifetimes: a task watches its own state while its helper runs (every
  ``WATCH_S``); when the client cancels it (the sweep stops, or its client is gone), it sends
  the helper SIGTERM, which the run takes as its stop request, and ends its jobs, so the
  helper leaves once the run stopped (it is killed if still there after ``HELPER_STOP_S``):
  a worker is free again within seconds and the next sweep is not held. A helper dies with
  its worker, and a local cluster's workers with the sweep's process (PR_SET_PDEATHSIG,
  cosim.engine.interrupts; a plugin on the local cluster only), also after kill -9; they
  ignore SIGINT, as pool workers do. On a stop the sweep cancels the tasks in flight
  (keeping the rows of those that had finished), closes the client and the local cluster
  within ``CLOSE_S``, and a second signal ends it at once. A stuck FMU call ends as every
  run's: the call timeout (a ``timeout`` row, not retried).
- ``check_scheduler``: an address must answer as a Dask scheduler (its ``identity``) within
  ``CONNECT_S``, else SpecError (exit 2) naming it; a port that accepts and says nothing, or
  speaks another protocol (the dashboard's HTTP), is refused there instead of hanging the
  client or misreading its bytes as a frame length.
"""

from __future__ import annotations

import atexit
import contextlib
import hashlib
import io
import logging
import os
import pickle
import select
import shutil
import signal
import socket
import stat
import subprocess
import sys
import tempfile
import threading
import time
import uuid
import zipfile
from dataclasses import replace
from pathlib import Path
from typing import Mapping

from ..engine.errors import ConfigurationError, Interrupted
from ..engine.interrupts import die_with_parent, exit_on_signal
from .executors import SECOND_SIGNAL, died_row, row_for

_log = logging.getLogger(__name__)
#: A cached copy of the FMUs unused for this long goes when another is written [s].
CACHE_MAX_AGE_S = 7 * 24 * 3600.0
_private: dict = {}         # {unsafe cache root: this process's own folder instead}
#: How often a task looks whether it was cancelled while its helper runs [s].
WATCH_S = 0.2
#: How long a cancelled task's helper may take to stop its run before it is killed [s]: the
#: supervisor's GRACE_S for a stuck call plus the helper's reply.
HELPER_STOP_S = 2.0
#: The bound on closing the client and the local cluster after a sweep [s].
CLOSE_S = 10.0
#: The bound on reaching a scheduler and hearing it answer as one [s].
CONNECT_S = 5.0
#: The local cluster's settings beside ``allowed-failures``: the housekeeping its scheduler,
#: nannies and workers do on a timer, slowed or off. Idle, a LocalCluster of 2 x 1 took 15 %
#: of a core with Dask's defaults and 2 % with these (benchmarks/README.md), CPU that the
#: runs on the same cores would lose. None of it is used by a sweep: the statistical profiler
#: (every 10 ms per worker) feeds the dashboard's profile; the event-loop check (20 ms) only
#: warns of a blocked loop; the system monitor (500 ms) samples CPU and memory for the
#: dashboard and the heartbeats; the memory monitor (100 ms) guards thresholds that a worker
#: holding a few kB per task does not near (a run's memory is its helper's, which Dask does
#: not count). A scheduler of your own keeps its own settings (docs/sweeps.md).
LOCAL_CLUSTER_CONFIG = {
    "distributed.worker.profile.enabled": False,
    "distributed.admin.tick.interval": "1s",
    "distributed.admin.system-monitor.interval": "2s",
    "distributed.worker.memory.monitor-interval": "1s",
}


def fmu_bundle(fmu_files: Mapping[str, Path], controllers: Mapping[str, str]) -> dict:
    """{"hash", "files": {name: bytes}, "sha256": {name: hex digest}, "controllers": {ref:
    name}}: every FMU of the sweep under its plan's unique name (spec's
    ``Plan.fmu_files``; an unzipped controller folder is zipped), and the file of each
    controller given as a path; hash = sha256 of the names and their contents."""
    files = {}
    for name, path in fmu_files.items():
        path = Path(path)
        if path.is_dir():
            buf = io.BytesIO()
            with zipfile.ZipFile(buf, "w", zipfile.ZIP_DEFLATED) as zf:
                for f in sorted(path.rglob("*")):
                    if f.is_file():
                        zf.write(f, f.relative_to(path).as_posix())
            files[name] = buf.getvalue()
        else:
            files[name] = path.read_bytes()
    digest, sums = hashlib.sha256(), {n: hashlib.sha256(files[n]).hexdigest() for n in files}
    for name in sorted(files):
        digest.update(name.encode() + b"\0" + bytes.fromhex(sums[name]))
    names = {str(path): name for name, path in fmu_files.items()}
    refs = {ref: names[ref] for ref in controllers.values() if ref in names}
    return {"hash": digest.hexdigest(), "files": files, "sha256": sums, "controllers": refs}


def _cache_root() -> Path:
    """``<tempdir>/cosim-fmu-cache-<uid>``, made with mode 0o700; if it is not a folder, or
    another user owns it, or others may write it, a private folder of this process instead."""
    uid = os.getuid() if hasattr(os, "getuid") else None
    root = Path(tempfile.gettempdir()) / ("cosim-fmu-cache" if uid is None else
                                          f"cosim-fmu-cache-{uid}")
    try:
        root.mkdir(mode=0o700)
    except FileExistsError:
        pass
    st = os.lstat(root)
    if stat.S_ISDIR(st.st_mode) and (uid is None or (st.st_uid == uid
                                                     and not st.st_mode & 0o022)):
        return root
    if root not in _private:
        _private[root] = Path(tempfile.mkdtemp(prefix="cosim-fmu-cache-private-"))
        atexit.register(shutil.rmtree, _private[root], True)
    return _private[root]


_verified: dict = {}        # {cache folder: _stamp of its files when this process hashed them}


def _stamp(dest: Path, bundle: dict) -> tuple | None:
    """(name, inode, size, mtime_ns) of each of the bundle's files in ``dest``; None if one is
    missing. A file rewritten or replaced changes it (the key extract_fmu keeps its
    extraction by, too)."""
    try:
        return tuple((n, st.st_ino, st.st_size, st.st_mtime_ns) for n in sorted(bundle["sha256"])
                     for st in (os.stat(dest / n),))
    except OSError:
        return None


def _intact(dest: Path, bundle: dict) -> bool:
    """Whether ``dest`` is complete and each file has the sha256 of the bundle's manifest."""
    try:
        return (dest / ".complete").is_file() and all(
            hashlib.sha256((dest / n).read_bytes()).hexdigest() == h
            for n, h in bundle["sha256"].items())
    except OSError:
        return False


def _prune(root: Path, keep: Path) -> None:
    """Remove the copies (and partial writes) of ``root`` unused for CACHE_MAX_AGE_S."""
    cutoff = time.time() - CACHE_MAX_AGE_S
    for entry in root.iterdir():
        marker = entry / ".complete"
        try:
            used = (marker if marker.exists() else entry).stat().st_mtime
        except OSError:
            continue
        if entry != keep and used < cutoff:
            shutil.rmtree(entry, ignore_errors=True)


def fmu_cache(bundle: dict) -> Path:
    """The worker's folder of ``bundle``'s FMUs (module docstring): checked against the
    bundle's sha256 on its first use in this process and whenever a file's inode, size or
    modification time changed since (``_stamp``), written (atomically, by rename) when
    missing or damaged."""
    root = _cache_root()
    dest = root / bundle["hash"]
    for _ in range(3):
        stamp = _stamp(dest, bundle)
        if stamp is not None and _verified.get(dest) == stamp and (dest / ".complete").is_file():
            os.utime(dest / ".complete")        # in use: not pruned
            return dest
        if _intact(dest, bundle):
            if stamp is not None:               # taken before the hashing: a change since
                _verified[dest] = stamp         # differs next time and is hashed again
            os.utime(dest / ".complete")
            return dest
        _verified.pop(dest, None)
        _prune(root, dest)
        tmp = Path(tempfile.mkdtemp(prefix=".partial-", dir=root))
        for name, data in bundle["files"].items():
            (tmp / name).write_bytes(data)
        (tmp / ".complete").touch()
        if dest.exists() and not _intact(dest, bundle):     # damaged: replaced
            shutil.rmtree(dest, ignore_errors=True)
        try:
            os.rename(tmp, dest)
        except OSError:              # another process of this host wrote it first
            shutil.rmtree(tmp, ignore_errors=True)
    raise OSError(f"cannot write an intact copy of the FMUs to {dest}")


class HelperDied(RuntimeError):
    """The helper process died during a run (its signal or exit status); Dask retries the
    task once (``retries=1``), and a second death is a ``crashed`` row."""


class _Helper:
    """A process of its own that runs jobs one at a time (pickles over two pipes). A Dask
    worker is threaded, so it must not fork the supervised child itself, and it is daemonic,
    so multiprocessing (and every pool built on it) refuses to start a child there: hence a
    plain subprocess. ``close_all`` ends the idle helpers of the process (a local cluster's
    worker does when it closes, and any at exit), so that they leave as a process should
    (their extraction of the FMUs goes with them) and are reaped."""

    def __init__(self):
        down_r, down_w = os.pipe()
        up_r, up_w = os.pipe()
        code = (f"from cosim.sweeps.dask_executor import helper_main; "
                f"helper_main({down_r}, {up_w}, {os.getpid()})")
        self.proc = subprocess.Popen([sys.executable, "-c", code], pass_fds=(down_r, up_w),
                                     stdin=subprocess.DEVNULL)
        os.close(down_r)
        os.close(up_w)
        self.down, self.up = os.fdopen(down_w, "wb"), os.fdopen(up_r, "rb")
        self.lock, self.closed = threading.RLock(), False   # held while it runs a job
        with _helpers_lock:
            if not _helpers_at_exit:
                _helpers_at_exit.append(atexit.register(_Helper.close_all))
            _helpers.add(self)

    def call(self, run: bytes, fmu_dir: str, controllers: Mapping, cancelled=lambda: False
             ) -> dict:
        """The row of ``run`` (pickled (job, ctx), ``helper_main``) on the FMUs of
        ``fmu_dir``; while it runs, ``cancelled()`` is asked every WATCH_S, and when it says
        so the run is stopped (``stop``) and HelperDied raised."""
        with self.lock:
            if self.closed:
                raise HelperDied("it was closed")
            try:
                pickle.dump((run, fmu_dir, dict(controllers)), self.down)
                self.down.flush()
                while not select.select([self.up], [], [], WATCH_S)[0]:
                    if cancelled():
                        self.stop()
                        raise HelperDied("its task was cancelled: the run was stopped")
                return pickle.load(self.up)
            except (OSError, EOFError, pickle.UnpicklingError) as exc:
                code = self.proc.wait()
                self._closed()
                raise HelperDied(f"exit status {code}" if code >= 0 else
                                 f"{signal.Signals(-code).name}") from exc

    def stop(self) -> None:
        """SIGTERM (the run's stop request) and end of its jobs (so that it leaves once the
        run stopped, cleaning up as it exits); SIGKILL after HELPER_STOP_S."""
        with self.lock:
            with contextlib.suppress(ProcessLookupError):
                self.proc.send_signal(signal.SIGTERM)
            self._end()

    def close(self) -> bool:
        """End an idle helper: the end of its jobs, so that it exits as a process should
        (SIGKILL after HELPER_STOP_S); False, and nothing done, while it runs a job (a
        cancelled task stops that one itself, and it dies with its worker anyway)."""
        if not self.lock.acquire(blocking=False):
            return False
        try:
            self._end()
        finally:
            self.lock.release()
        return True

    def _end(self) -> None:
        with contextlib.suppress(OSError):
            self.down.close()
        try:
            self.proc.wait(HELPER_STOP_S)
        except subprocess.TimeoutExpired:
            self.proc.kill()
            self.proc.wait()
        self._closed()

    def _closed(self) -> None:
        self.closed = True
        for f in (self.down, self.up):
            with contextlib.suppress(OSError):
                f.close()
        with _helpers_lock:
            _helpers.discard(self)

    @staticmethod
    def close_all() -> None:
        """Close every idle helper of this process (a local cluster's worker that closes,
        and any process at its exit)."""
        with _helpers_lock:
            helpers = list(_helpers)
        for helper in helpers:
            helper.close()


_helpers: set = set()       # this process's living helpers
_helpers_lock = threading.Lock()
_helpers_at_exit: list = []     # close_all, once registered


def helper_main(down: int, up: int, parent: int | None = None) -> None:
    """The helper's loop: read (pickled (job, ctx), the FMU folder, {controller ref: file}),
    write execute's row; end at EOF. It dies with its worker (``parent``), and SIGTERM
    between runs ends it."""
    from .executors import execute
    if parent is not None:
        die_with_parent(parent)
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    with os.fdopen(down, "rb") as jobs, os.fdopen(up, "wb") as rows:
        while True:
            try:
                run, fmu_dir, controllers = pickle.load(jobs)
            except EOFError:
                return
            job, ctx = pickle.loads(run)
            ctx = replace(ctx, fmu_dir=fmu_dir, controller_files=controllers)
            pickle.dump(execute(job, ctx), rows)
            rows.flush()


_local = threading.local()


def dask_task(bundle: dict, run: bytes) -> dict:
    """A dask worker's task: the FMUs from the bundle's cache, the run (its job and context,
    pickled by the client: the worker passes the bytes on unread, so that it does not import
    what unpickling a Job imports, cosim.sweeps.spec and scipy.stats with it, which the helper
    imports anyway) in this thread's helper process (started when there is none: the first
    task, or after one died or was closed)."""
    fmu_dir = str(fmu_cache(bundle))
    helper = getattr(_local, "helper", None)
    if helper is None or helper.closed:
        helper = _local.helper = _Helper()
    try:
        return helper.call(run, fmu_dir, bundle["controllers"], _cancelled_check())
    except HelperDied:
        _local.helper = None
        raise


def _cancelled_check():
    """A function telling whether this thread's Dask task was cancelled (released, or no
    longer known to its worker); outside a worker, never."""
    try:
        from distributed import get_worker
        worker = get_worker()
        key = worker.get_current_task()
    except (ImportError, ValueError, AttributeError):
        return lambda: False

    def cancelled() -> bool:
        ts = worker.state.tasks.get(key)
        return ts is None or ts.state in ("cancelled", "released", "forgotten")
    return cancelled


def _die_with_sweep(parent: int):
    """A worker plugin for the local cluster: its worker processes die with the sweep's
    process ``parent`` (``die_with_parent``), even after kill -9, and a worker that closes
    ends its idle helpers first (``_Helper.close_all``: the helper's PR_SET_PDEATHSIG is
    tied to the worker thread that started it, which ends after the plugins' teardown, and
    would SIGKILL it, leaving its extraction of the FMUs behind). The plugin names this
    module rather than referring to it, so that unpickling it in a starting worker does not
    import the module (and its imports), which the worker's first task does as before.
    (Made here: distributed is imported only when the dask executor runs.)"""
    from distributed import WorkerPlugin
    module = __name__

    class DieWithSweep(WorkerPlugin):
        name = "cosim-die-with-sweep"

        def setup(self, worker) -> None:
            die_with_parent(parent)
            with contextlib.suppress(ValueError):   # a Ctrl-C is the sweep's to handle
                signal.signal(signal.SIGINT, signal.SIG_IGN)

        def teardown(self, worker) -> None:
            loaded = sys.modules.get(module)    # None: no task ran here, so no helper
            if loaded is not None:
                loaded._Helper.close_all()
    return DieWithSweep()


@contextlib.contextmanager
def _sigint_ignored():
    """SIGINT ignored in this process while the local cluster starts its worker processes
    (an ignored signal stays ignored in a spawned process, so a Ctrl-C to the process group
    does not end them with a traceback); the main thread only."""
    if threading.current_thread() is not threading.main_thread():
        yield
        return
    saved = signal.signal(signal.SIGINT, signal.SIG_IGN)
    try:
        yield
    finally:
        signal.signal(signal.SIGINT, saved)


def run_dask(jobs, ctx, workers: int, scheduler: str | None, fmu_files, controllers,
             on_row) -> None:
    """Run ``jobs`` on the cluster (module docstring); ``on_row`` gets each row. Each job is
    one Dask task with ``retries=1``; the local cluster's scheduler reschedules a task once
    after its worker died (``allowed-failures = 1``), then reports KilledWorker. (A worker
    holds one queued task beside the running one, which its death counts too: that task has
    its retry used, as with the resubmission before. ``worker-saturation = 1`` would spare
    it, but 48 runs of 0.5 s on 2 workers took 17.7 s with it, 12.2 s without.) Its one-time
    start-up (import, bundle, cluster, client, plugin, scatter) and shutdown (cancel, client,
    cluster) are logged at DEBUG level, each phase in seconds in the record's
    ``cosim_dask_start`` / ``cosim_dask_close`` (benchmarks/bench_sweep.py reports them)."""
    clock, start = time.perf_counter(), {}

    def lap(phases: dict, name: str) -> None:
        nonlocal clock
        now = time.perf_counter()
        phases[name] = now - clock
        clock = now

    import dask
    from distributed import Client, LocalCluster, as_completed
    from distributed.scheduler import KilledWorker

    from .spec import SpecError     # here: spec imports scipy.stats, which a worker needs not
    lap(start, "import")

    bundle, token = fmu_bundle(fmu_files, controllers), uuid.uuid4().hex[:12]
    lap(start, "bundle")
    log = logging.getLogger("distributed")
    level, cluster, client, futures = log.level, None, None, {}
    if not logging.getLogger().isEnabledFor(logging.DEBUG):
        log.setLevel(logging.ERROR)         # its INFO lines would bury the progress bar
    try:
        with dask.config.set({"distributed.scheduler.allowed-failures": 1,
                              **(LOCAL_CLUSTER_CONFIG if scheduler is None else {})}):
            try:
                if scheduler is None:
                    with _sigint_ignored():     # the workers inherit it: the sweep decides
                        cluster = LocalCluster(n_workers=workers, threads_per_worker=1,
                                               processes=True, dashboard_address=":0",
                                               silence_logs=logging.ERROR)
                    lap(start, "cluster")
                client = Client(cluster or scheduler, timeout=CONNECT_S * 2)
                lap(start, "client")
            except (OSError, TimeoutError) as exc:
                raise SpecError(f"cannot reach the dask scheduler at {scheduler}: "
                                f"{exc}") from None
        if cluster is not None:
            client.register_plugin(_die_with_sweep(os.getpid()))
            lap(start, "plugin")
        [data] = client.scatter([bundle], broadcast=True)
        lap(start, "scatter")
        _log.debug("dask executor ready in %.2f s (%s)", sum(start.values()),
                   _phases(start), extra={"cosim_dask_start": start})
        futures = {client.submit(dask_task, data, pickle.dumps((job, ctx)), pure=False,
                                 retries=1, key=f"cosim-run-{job.run}-{job.name}-{token}"): job
                   for job in jobs}
        for future in as_completed(futures):
            job = futures.pop(future)
            try:
                row = future.result()
            except ImportError as exc:
                raise ConfigurationError(f"a dask worker cannot import the project ({exc}): "
                                         f"install it on every worker") from None
            except (KilledWorker, HelperDied) as exc:
                on_row(died_row(job, f"{type(exc).__name__}: {exc}"))
                continue
            except Exception as exc:  # noqa: BLE001 - its task failed twice: a row
                on_row(row_for(job, "crashed", f"its dask task failed twice "
                                               f"({type(exc).__name__}: {exc})"))
                continue
            if "_interrupted" in row:       # a local cluster's worker got our Ctrl-C
                raise Interrupted(row["_interrupted"], None)
            on_row(row)
    except BaseException:
        if futures and client is not None:
            _stop_tasks(client, futures, on_row)
        raise
    finally:
        clock, close = time.perf_counter(), {}
        if futures and client is not None:
            client.cancel(list(futures))
            lap(close, "cancel")
        for name, closable in (("client", client), ("cluster", cluster)):
            if closable is not None:
                with contextlib.suppress(Exception):
                    closable.close(timeout=CLOSE_S)
                lap(close, name)
        log.setLevel(level)
        _log.debug("dask executor closed in %.2f s (%s)", sum(close.values()), _phases(close),
                   extra={"cosim_dask_close": close})


def _phases(phases: dict) -> str:
    return ", ".join(f"{name} {seconds:.2f} s" for name, seconds in phases.items())


def _stop_tasks(client, futures: dict, on_row) -> None:
    """A stopping sweep (module docstring): a second signal exits at once; the tasks in flight
    are cancelled (their helpers stop their runs: not rows, a resume runs them again) and
    the rows of the tasks that had finished are kept."""
    exit_on_signal(SECOND_SIGNAL)
    done = [f for f in futures if f.done()]
    client.cancel([f for f in futures if not f.done()])
    for future in done:
        with contextlib.suppress(Exception):
            row = future.result(timeout=0)
            if isinstance(row, dict) and "_interrupted" not in row:
                on_row(row)
        futures.pop(future, None)


def check_scheduler(address: str) -> None:
    """SpecError unless ``address`` answers as a Dask scheduler within CONNECT_S (module
    docstring): a TCP connection opens, the comm handshake completes, and its identity says
    Scheduler."""
    from .spec import SpecError     # here, as in run_dask
    scheme, sep, rest = address.rpartition("://")
    if sep and scheme not in ("tcp", "tls"):
        return
    host, colon, port = rest.rpartition(":")
    if not colon or not port.isdigit():
        raise SpecError(f"--scheduler {address!r}: expected tcp://HOST:PORT")
    try:
        socket.create_connection((host.strip("[]") or "127.0.0.1", int(port)),
                                 CONNECT_S).close()
    except OSError as exc:
        raise SpecError(f"cannot reach the dask scheduler at {address}: "
                        f"{exc.strerror or exc}") from None
    why = _identity_problem(address if sep else f"tcp://{address}")
    if why:
        raise SpecError(f"{address} does not answer as a Dask scheduler within "
                        f"{CONNECT_S:g} s ({why})")


def _identity_problem(address: str) -> str | None:
    """None if the scheduler at ``address`` gives its identity within CONNECT_S, else what
    went wrong, in a few words. It runs in a thread of its own, with its own event loop, so
    that neither a loop of the caller nor a server that never answers can hold it."""
    import asyncio

    from distributed.core import rpc

    async def identity():
        remote = rpc(address, timeout=CONNECT_S)
        try:
            return await remote.identity()
        finally:
            await remote.close_rpc()

    answer: dict = {}

    def probe() -> None:
        try:
            answer["value"] = asyncio.run(asyncio.wait_for(identity(), CONNECT_S))
        except (asyncio.TimeoutError, TimeoutError):
            answer["error"] = "no answer"
        except MemoryError:     # another protocol's bytes read as a frame length
            answer["error"] = "it speaks another protocol"
        except BaseException as exc:  # noqa: BLE001 - any failure is "not a scheduler"
            answer["error"] = f"{type(exc).__name__}: {' '.join(str(exc).split())[:120]}"

    thread = threading.Thread(target=probe, name="cosim-scheduler-probe", daemon=True)
    thread.start()
    thread.join(CONNECT_S + 2.0)
    if thread.is_alive():
        return "no answer"
    if "error" in answer:
        return answer["error"]
    kind = answer["value"].get("type") if isinstance(answer.get("value"), dict) else None
    return None if kind == "Scheduler" else f"it says it is {kind or 'something else'}"
