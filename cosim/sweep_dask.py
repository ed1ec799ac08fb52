"""The sweep's dask executor, ``run_dask`` (cosim.sweep_exec runs serial and processes).

- The cluster: ``distributed.LocalCluster`` (one single-threaded worker process per core, or
  ``workers``) without a scheduler address, else ``Client(scheduler)``. The local cluster's
  scheduler gets ``allowed-failures = 0`` so that our retry is the only one; a scheduler of
  your own keeps its setting (default 3 more attempts before ``KilledWorker``).
- The FMUs travel as bytes: the client reads every FMU of the sweep (``fmu_bundle``: plant,
  trajectory, disturbance, each controller; an unzipped controller folder is zipped) and
  scatters them as one object, broadcast to the workers; a task writes them once per host to
  ``<tempdir>/cosim-fmu-cache/<sha256 of the bundle>/`` (``fmu_cache``, atomic by rename) and
  runs from there. The workers need the project installed, and no shared file system.
- A Dask worker runs threads, and forking a threaded process is unsafe (docs/design.md,
  "Isolation"), so a task does not run the FMUs in the worker: each worker thread has a helper
  process of its own (``python -c``, single-threaded; one run at a time), which runs
  ``sweep_exec.execute`` as ``cosim run`` does (its FMUs in a forked, supervised child). A
  helper that dies is restarted and the run retried once, then ``crashed``; a Dask worker
  that dies is the scheduler's ``KilledWorker``, resubmitted once, then ``crashed``.
"""

from __future__ import annotations

import hashlib
import io
import logging
import os
import pickle
import shutil
import signal
import socket
import subprocess
import sys
import tempfile
import threading
import uuid
import zipfile
from dataclasses import replace
from pathlib import Path
from typing import Mapping

from .errors import ConfigurationError, Interrupted
from .sweep_exec import RunContext, died_row, row_for
from .sweep_spec import SpecError


def fmu_bundle(fmu_files: Mapping[str, Path], controllers: Mapping[str, str]) -> dict:
    """{"hash", "files": {name: bytes}, "controllers": {ref: name}}: every FMU of the sweep
    under its plan's unique name (sweep_spec's ``Plan.fmu_files``; an unzipped controller
    folder is zipped), and the file of each controller given as a path; hash = sha256 of the
    names and their contents."""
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
    digest = hashlib.sha256()
    for name in sorted(files):
        digest.update(name.encode() + b"\0" + hashlib.sha256(files[name]).digest())
    names = {str(path): name for name, path in fmu_files.items()}
    refs = {ref: names[ref] for ref in controllers.values() if ref in names}
    return {"hash": digest.hexdigest(), "files": files, "controllers": refs}


def fmu_cache(bundle: dict) -> Path:
    """The worker's folder of ``bundle``'s FMUs, written once (atomically) per content hash."""
    root = Path(tempfile.gettempdir()) / "cosim-fmu-cache"
    dest = root / bundle["hash"]
    if (dest / ".complete").exists():
        return dest
    root.mkdir(parents=True, exist_ok=True)
    tmp = Path(tempfile.mkdtemp(prefix=".partial-", dir=root))
    for name, data in bundle["files"].items():
        (tmp / name).write_bytes(data)
    (tmp / ".complete").touch()
    try:
        os.rename(tmp, dest)
    except OSError:              # another process of this host wrote it first
        shutil.rmtree(tmp, ignore_errors=True)
    return dest


class HelperDied(RuntimeError):
    pass


class _Helper:
    """A process of its own that runs jobs one at a time (pickles over two pipes)."""

    def __init__(self):
        down_r, down_w = os.pipe()
        up_r, up_w = os.pipe()
        code = f"from cosim.sweep_dask import helper_main; helper_main({down_r}, {up_w})"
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
            raise HelperDied(f"exit status {code}" if code >= 0 else
                             f"{signal.Signals(-code).name}") from exc

    def close(self) -> None:
        for f in (self.down, self.up):
            try:
                f.close()
            except OSError:
                pass
        self.proc.wait()


def helper_main(down: int, up: int) -> None:
    """The helper's loop: read (job, ctx), write execute's row; end at EOF."""
    from .sweep_exec import execute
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
    helper process (restarted, and the run retried once, if it dies)."""
    ctx = replace(ctx, fmu_dir=str(fmu_cache(bundle)), controller_files=bundle["controllers"])
    why = ""
    for _ in (1, 2):
        helper = getattr(_local, "helper", None)
        if helper is None:
            helper = _local.helper = _Helper()
        try:
            return helper.call(job, ctx)
        except HelperDied as exc:
            why = str(exc)
            _local.helper = None
    return died_row(job, why)


def run_dask(jobs, ctx, workers: int, scheduler: str | None, fmu_files, controllers,
             on_row) -> None:
    """Run ``jobs`` on the cluster (module docstring); ``on_row`` gets each row."""
    import dask
    from distributed import Client, LocalCluster, as_completed
    from distributed.scheduler import KilledWorker

    bundle, token = fmu_bundle(fmu_files, controllers), uuid.uuid4().hex[:12]
    log = logging.getLogger("distributed")
    level, cluster, client, futures = log.level, None, None, {}
    if not logging.getLogger().isEnabledFor(logging.DEBUG):
        log.setLevel(logging.ERROR)         # its INFO lines would bury the progress bar
    try:
        with dask.config.set({"distributed.scheduler.allowed-failures": 0}):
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
        attempt = {}

        def submit(job):
            attempt[job.key] = attempt.get(job.key, 0) + 1
            key = f"cosim-run-{job.run}-{job.name}-{attempt[job.key]}-{token}"
            future = client.submit(dask_task, data, job, ctx, key=key, pure=False, retries=0)
            futures[future] = job
            return future

        pending = as_completed([submit(job) for job in jobs])
        for future in pending:
            job = futures.pop(future)
            try:
                row = future.result()
            except ImportError as exc:
                raise ConfigurationError(f"a dask worker cannot import the project ({exc}): "
                                         f"install it on every worker") from None
            except Exception as exc:  # noqa: BLE001 - a worker died, or its task failed
                if attempt[job.key] < 2:
                    pending.add(submit(job))
                elif isinstance(exc, KilledWorker):
                    on_row(died_row(job, f"KilledWorker: {exc}"))
                else:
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
