"""The sweep's dask executor, ``run_dask`` (cosim.sweeps.executors runs serial and processes).

- The cluster: ``distributed.LocalCluster`` (``workers`` single-threaded worker processes;
  cosim.sweeps.sweep's default is one per core this process may use, executors'
  ``available_cores``) without a scheduler address, else ``Client(scheduler)``. The retries
  are Dask's: each run is one task with ``retries=1`` (a task that raised runs once more),
  and the local cluster's scheduler has ``allowed-failures = 1`` (a task whose worker died is
  rescheduled once, then it is ``KilledWorker``); a scheduler of your own keeps its setting
  (default 3). A worker that dies is restarted by its nanny.
- The FMUs travel as bytes: the client reads every FMU of the sweep (``fmu_bundle``: plant,
  trajectory, disturbance, each controller; an unzipped controller folder is zipped) and
  scatters them as one object, broadcast to the workers; a task writes them once per host to
  ``<tempdir>/cosim-fmu-cache-<uid>/<sha256 of the bundle>/`` (``fmu_cache``, atomic by rename)
  and runs from there. That folder is this user's (mode 0o700; one another user owns or
  others may write is not used: a private one of the process instead), a copy is used only
  while every file has its sha256 of the bundle's manifest (else it is written again), and
  copies unused for ``CACHE_MAX_AGE_S`` go when a new one is written. The workers need the
  project installed, and no shared file system.
- A Dask worker runs threads, and forking a threaded process is unsafe (docs/design.md,
  "Isolation"), so a task does not run the FMUs in the worker: each worker thread has a helper
  process of its own (``python -c``, single-threaded; one run at a time), which runs
  ``executors.execute`` as ``cosim run`` does (its FMUs in a forked, supervised child, and a
  dead child run once more there). The helper is a plain subprocess, because a Dask worker
  is daemonic and multiprocessing starts no child of a daemonic process. A helper that dies
  fails the task (``HelperDied``; the next task starts a new helper), which Dask retries
  once; a second death, or ``KilledWorker``, is a ``crashed`` row.
"""

from __future__ import annotations

import atexit
import contextlib
import hashlib
import io
import logging
import os
import pickle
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
from .executors import RunContext, died_row, row_for
from .spec import SpecError

#: A cached copy of the FMUs unused for this long goes when another is written [s].
CACHE_MAX_AGE_S = 7 * 24 * 3600.0
_private: dict = {}         # {unsafe cache root: this process's own folder instead}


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
    bundle's sha256 on every use, written (atomically, by rename) when missing or damaged."""
    root = _cache_root()
    dest = root / bundle["hash"]
    for _ in range(3):
        if _intact(dest, bundle):
            os.utime(dest / ".complete")        # in use: not pruned
            return dest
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
    plain subprocess."""

    def __init__(self):
        down_r, down_w = os.pipe()
        up_r, up_w = os.pipe()
        code = f"from cosim.sweeps.dask_executor import helper_main; helper_main({down_r}, {up_w})"
        self.proc = subprocess.Popen([sys.executable, "-c", code], pass_fds=(down_r, up_w),
                                     stdin=subprocess.DEVNULL)
        os.close(down_r)
        os.close(up_w)
        self.down, self.up = os.fdopen(down_w, "wb"), os.fdopen(up_r, "rb")

    def call(self, job, ctx) -> dict:
        try:
            pickle.dump((job, ctx), self.down)
            self.down.flush()
            return pickle.load(self.up)
        except (OSError, EOFError, pickle.UnpicklingError) as exc:
            code = self.proc.wait()
            for f in (self.down, self.up):
                with contextlib.suppress(OSError):
                    f.close()
            raise HelperDied(f"exit status {code}" if code >= 0 else
                             f"{signal.Signals(-code).name}") from exc


def helper_main(down: int, up: int) -> None:
    """The helper's loop: read (job, ctx), write execute's row; end at EOF."""
    from .executors import execute
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    with os.fdopen(down, "rb") as jobs, os.fdopen(up, "wb") as rows:
        while True:
            try:
                job, ctx = pickle.load(jobs)
            except EOFError:
                return
            pickle.dump(execute(job, ctx), rows)
            rows.flush()


_local = threading.local()


def dask_task(bundle: dict, job, ctx: RunContext) -> dict:
    """A dask worker's task: the FMUs from the bundle's cache, the run in this thread's
    helper process (started when there is none: the first task, or after one died)."""
    ctx = replace(ctx, fmu_dir=str(fmu_cache(bundle)), controller_files=bundle["controllers"])
    helper = getattr(_local, "helper", None)
    if helper is None:
        helper = _local.helper = _Helper()
    try:
        return helper.call(job, ctx)
    except HelperDied:
        _local.helper = None
        raise


def run_dask(jobs, ctx, workers: int, scheduler: str | None, fmu_files, controllers,
             on_row) -> None:
    """Run ``jobs`` on the cluster (module docstring); ``on_row`` gets each row. Each job is
    one Dask task with ``retries=1``; the local cluster's scheduler reschedules a task once
    after its worker died (``allowed-failures = 1``), then reports KilledWorker. (A worker
    holds one queued task beside the running one, which its death counts too: that task has
    its retry used, as with the resubmission before. ``worker-saturation = 1`` would spare
    it, but 48 runs of 0.5 s on 2 workers took 17.7 s with it, 12.2 s without.)"""
    import dask
    from distributed import Client, LocalCluster, as_completed
    from distributed.scheduler import KilledWorker

    bundle, token = fmu_bundle(fmu_files, controllers), uuid.uuid4().hex[:12]
    log = logging.getLogger("distributed")
    level, cluster, client, futures = log.level, None, None, {}
    if not logging.getLogger().isEnabledFor(logging.DEBUG):
        log.setLevel(logging.ERROR)         # its INFO lines would bury the progress bar
    try:
        with dask.config.set({"distributed.scheduler.allowed-failures": 1}):
            try:
                if scheduler is None:
                    cluster = LocalCluster(n_workers=workers, threads_per_worker=1,
                                           processes=True, dashboard_address=":0",
                                           silence_logs=logging.ERROR)
                client = Client(cluster or scheduler, timeout=10)
            except (OSError, TimeoutError) as exc:
                raise SpecError(f"cannot reach the dask scheduler at {scheduler}: "
                                f"{exc}") from None
        [data] = client.scatter([bundle], broadcast=True)
        futures = {client.submit(dask_task, data, job, ctx, pure=False, retries=1,
                                 key=f"cosim-run-{job.run}-{job.name}-{token}"): job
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
    finally:
        if futures and client is not None:
            client.cancel(list(futures))
        for closable in (client, cluster):
            if closable is not None:
                closable.close()
        log.setLevel(level)


def check_scheduler(address: str) -> None:
    """SpecError unless a TCP connection to the scheduler ``address`` opens within 5 s."""
    scheme, sep, rest = address.rpartition("://")
    if sep and scheme not in ("tcp", "tls"):
        return
    host, colon, port = rest.rpartition(":")
    if not colon or not port.isdigit():
        raise SpecError(f"--scheduler {address!r}: expected tcp://HOST:PORT")
    try:
        socket.create_connection((host.strip("[]") or "127.0.0.1", int(port)), 5).close()
    except OSError as exc:
        raise SpecError(f"cannot reach the dask scheduler at {address}: "
                        f"{exc.strerror or exc}") from None
