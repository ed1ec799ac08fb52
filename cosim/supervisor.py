"""Run a simulation in a supervised child process, so that a crashing FMU cannot take the
user's process down; and stop a run cleanly on SIGINT and SIGTERM.

Why a child: pythonfmu FMUs run the FMU's Python code in the host's interpreter, and an FMU is
native code; a segfault, an abort or an ``os._exit`` inside any FMU call ends the process that
made the call. Ecos (``proxyfmu``) and libcosim (its FMU proxy) answer this by running FMUs out
of process. We run the whole system (every FMU of the run) in ONE child, so a step costs no
crossing between processes:

- the parent forks (``os.fork``: the child starts warm, with the modules, the checked model
  descriptions and the extracted FMUs of the parent; measured start-up in benchmarks/README.md);
- the child steps the system and writes each row straight into a table in anonymous shared
  memory (``SharedTable``), then the number of rows into a shared ``Monitor``; before every
  FMI call it writes which instance and call it is in (a store into shared memory, no system
  call);
- the parent polls the monitor (progress, at least every ``POLL_S``) and waits for the child;
  the child's outcome (ok, a CosimError's fields, interrupted) comes back through a pipe;
- a child that dies without an outcome (a signal, an abort, ``os._exit``) becomes a CosimError
  naming the instance and the call it was in and the time of the step, with the rows so far.

Signals (``StopRequest``): while a run is on, SIGINT and SIGTERM set a stop flag instead of
raising inside whatever FMU call is running; the stepping loop reads it once per macro step and
ends the run there (``Interrupted``, with the rows so far). The child ignores SIGINT (a Ctrl-C
reaches the whole process group; the parent decides) and turns SIGTERM into the same flag. A
second signal, or a child that does not stop within ``GRACE_S`` (stuck inside an FMU call), is
killed (SIGKILL) and the rows so far are kept.
"""

from __future__ import annotations

import gc
import mmap
import os
import pickle
import select
import signal
import threading
import time as _time
from typing import Callable, Sequence

import numpy as np

from .errors import ConfigurationError, CosimError, Interrupted

__all__ = ["Monitor", "SharedTable", "StopRequest", "run_in_child", "ISOLATIONS", "CALLS"]

#: ``isolation`` choices: "process" (the default: a supervised child) or "none" (in-process,
#: for debugging with pdb or a profiler; a crashing FMU then ends the caller's process).
ISOLATIONS = ("process", "none")

#: The FMI calls the monitor can name (index = call code).
CALLS = ("instantiate", "enterInitializationMode", "getReal", "setReal",
         "exitInitializationMode", "doStep", "terminate", "freeInstance", "simulate_until")

#: How often the parent looks at the child [s] (progress and signals).
POLL_S = 0.1
#: How long a stop request may take before the child is killed [s].
GRACE_S = 5.0

_ROWS, _WHERE, _STOP = 0, 1, 2


class Monitor:
    """Shared state of one run: rows written, the FMI call in progress, the stop request.

    ``cells`` is a memoryview of int64: [rows, where, stop]. ``where`` is
    ``1 + instance * len(CALLS) + call`` (0: no call yet). With ``shared`` the memory is an
    anonymous shared mapping that a forked child writes and its parent reads.
    """

    def __init__(self, shared: bool = True):
        self._map = mmap.mmap(-1, 64) if shared else bytearray(64)
        self.cells = memoryview(self._map).cast("q")

    @property
    def rows(self) -> int:
        return self.cells[_ROWS]

    @property
    def stop(self) -> int:
        """The signal number of a pending stop request, 0 if none."""
        return self.cells[_STOP]

    def request_stop(self, signum: int) -> None:
        if not self.cells[_STOP]:
            self.cells[_STOP] = signum

    @staticmethod
    def code(instance: int, call: str) -> int:
        return 1 + instance * len(CALLS) + CALLS.index(call)

    def where(self, instances: Sequence[str]) -> tuple:
        """(instance name, call) of the FMI call in progress, or (None, None)."""
        code = self.cells[_WHERE] - 1
        if code < 0:
            return None, None
        index, call = divmod(code, len(CALLS))
        name = instances[index] if index < len(instances) else "?"
        return name, CALLS[call]


class SharedTable:
    """A float64 table of ``shape`` in anonymous shared memory (pages are allocated as rows are
    written), readable by the parent while a forked child writes it."""

    def __init__(self, shape: tuple):
        self._map = mmap.mmap(-1, max(8, 8 * shape[0] * shape[1]))
        self.array = np.frombuffer(self._map, dtype=float,
                                   count=shape[0] * shape[1]).reshape(shape)


class StopRequest:
    """SIGINT and SIGTERM as a stop request for the runs inside ``with StopRequest() as stop``.

    The handlers (installed only in the main thread; elsewhere signals keep their handlers)
    record the first signal in ``signum`` and forward it to the monitor of the running
    simulation (``attach``). Work that must not be cut (writing the files) goes on; the caller
    checks ``signum`` afterwards. A second signal kills a running child at once (``hard``), or,
    outside a run, raises ``Interrupted`` where the program is (the files being written are
    then dropped, the folder keeps the previous run's).
    """

    def __init__(self):
        self.signum = 0
        self.count = 0
        self.monitor: Monitor | None = None
        self._saved: dict = {}

    def __enter__(self) -> "StopRequest":
        if threading.current_thread() is threading.main_thread():
            for sig in (signal.SIGINT, signal.SIGTERM):
                self._saved[sig] = signal.signal(sig, self._handle)
        return self

    def __exit__(self, *exc) -> None:
        for sig, handler in self._saved.items():
            signal.signal(sig, handler)
        self._saved.clear()

    def _handle(self, signum, frame) -> None:
        self.count += 1
        if not self.signum:
            self.signum = signum
        if self.monitor is not None:
            self.monitor.request_stop(signum)
        elif self.count >= 2:       # a second signal outside a run (writing files): give up
            raise Interrupted(self.signum, None, "while the files were written; they were "
                              "dropped", hard=True)

    @property
    def hard(self) -> bool:
        return self.count >= 2

    def attach(self, monitor: Monitor | None) -> None:
        self.monitor = monitor
        if monitor is not None and self.signum:
            monitor.request_stop(self.signum)

    def check(self, when: str | None = None) -> None:
        """Raise Interrupted if a signal came (``when`` says where the program was; default:
        before the next run's first step)."""
        if self.signum:
            raise Interrupted(self.signum, None, when)


def _child_main(work: Callable[[Monitor], object], monitor: Monitor, fd: int) -> None:
    """In the child: run ``work``, send its outcome through ``fd``, and leave at once."""
    status = 0
    try:
        signal.signal(signal.SIGINT, signal.SIG_IGN)
        signal.signal(signal.SIGTERM, lambda s, f: monitor.request_stop(s))
        try:
            outcome = ("ok", work(monitor))
        except CosimError as err:
            outcome = ("error", ((err.instance, err.call, err.time, err.reason, err.phase),
                                 err.result))
        except Interrupted as err:
            outcome = ("interrupted", (err.signum, err.time, err.result))
        except BaseException as err:  # noqa: BLE001 - reported to the parent, never lost
            outcome = ("crash", f"the simulation process failed: {type(err).__name__}: {err}")
        payload = pickle.dumps(outcome, protocol=pickle.HIGHEST_PROTOCOL)
        with os.fdopen(fd, "wb") as pipe:
            pipe.write(payload)
    except BaseException:  # noqa: BLE001
        status = 70
    finally:
        # No interpreter teardown (atexit would delete the parent's extraction folder, and
        # pythonfmu's finalization is not safe): the instances are already freed.
        os._exit(status)


def run_in_child(work: Callable[[Monitor], object], monitor: Monitor,
                 on_poll: Callable[[Monitor], None] | None = None,
                 stop: StopRequest | None = None) -> tuple:
    """Run ``work(monitor)`` in a forked child; return its outcome as (kind, value).

    kind "ok": value is what ``work`` returned (picklable); "error": ((instance, call, time,
    reason, phase) of the CosimError, its ``result``); "interrupted": (signum, time or None,
    its ``result``);
    "crash": a one-line description (the child died without an outcome, or raised something
    other than a CosimError).
    ``on_poll(monitor)`` is called about every POLL_S while the child runs.
    """
    if not hasattr(os, "fork"):
        raise ConfigurationError("isolation='process' needs os.fork (Linux, macOS): pass "
                                 "isolation='none' (python -m cosim --in-process)")
    read_fd, write_fd = os.pipe()
    # Frozen objects are not traversed by the child's garbage collector, so it does not
    # copy-on-write the pages of every object it inherited (about 10 ms less start-up,
    # measured); the parent unfreezes at once and collects as before.
    gc.freeze()
    try:
        pid = os.fork()
    except OSError as exc:
        gc.unfreeze()
        os.close(read_fd)
        os.close(write_fd)
        raise CosimError("master", "fork", 0.0, f"cannot start the simulation process "
                         f"({exc.strerror or exc}); isolation='none' runs in this process",
                         phase="initialization") from None
    if pid:
        gc.unfreeze()
    if pid == 0:                            # the child
        os.close(read_fd)
        _child_main(work, monitor, write_fd)
    os.close(write_fd)
    if stop is not None:
        stop.attach(monitor)
    chunks, stop_seen, killed = [], None, False
    try:
        with os.fdopen(read_fd, "rb") as pipe:
            while True:
                ready, _, _ = select.select([pipe], [], [], POLL_S)
                if ready:
                    chunk = os.read(pipe.fileno(), 1 << 20)
                    if not chunk:           # the child closed the pipe: it is done
                        break
                    chunks.append(chunk)
                    continue
                if on_poll is not None:
                    on_poll(monitor)
                if monitor.stop and stop_seen is None:
                    stop_seen = _time.monotonic()
                overdue = stop_seen is not None and _time.monotonic() - stop_seen > GRACE_S
                if not killed and (overdue or (stop is not None and stop.hard)):
                    os.kill(pid, signal.SIGKILL)
                    killed = True
    finally:
        if stop is not None:
            stop.attach(None)
        _, wait_status = _wait(pid)
    if killed:
        return "interrupted", (monitor.stop or signal.SIGINT, None, None)
    if chunks:
        try:
            return pickle.loads(b"".join(chunks))
        except Exception as exc:  # noqa: BLE001 - a truncated outcome: the child died writing
            return "crash", f"the simulation process died writing its outcome ({exc})"
    return "crash", _describe_exit(wait_status)


def _wait(pid: int) -> tuple:
    while True:
        try:
            return os.waitpid(pid, 0)
        except InterruptedError:  # pragma: no cover - PEP 475 retries; kept for safety
            continue
        except ChildProcessError:  # reaped elsewhere (a SIGCHLD handler of the host)
            return pid, 0


def _describe_exit(wait_status: int) -> str:
    if os.WIFSIGNALED(wait_status):
        sig = os.WTERMSIG(wait_status)
        try:
            name = signal.Signals(sig).name
        except ValueError:
            name = f"signal {sig}"
        return f"the FMU crashed the simulation process ({name})"
    if os.WIFEXITED(wait_status):
        return (f"the FMU ended the simulation process (exit status "
                f"{os.WEXITSTATUS(wait_status)})")
    return f"the simulation process ended (wait status {wait_status})"


def run_here(work: Callable[[Monitor], object], monitor: Monitor,
             stop: StopRequest | None = None) -> tuple:
    """``work(monitor)`` in this process, its outcome as ``run_in_child`` gives it (a crash
    of an FMU then ends this process)."""
    if stop is not None:
        stop.attach(monitor)
    try:
        return "ok", work(monitor)
    except CosimError as err:
        return "error", ((err.instance, err.call, err.time, err.reason, err.phase), err.result)
    except Interrupted as err:
        return "interrupted", (err.signum, err.time, err.result)
    finally:
        if stop is not None:
            stop.attach(None)


def outcome_error(outcome: tuple, monitor: Monitor, instances: Sequence[str],
                  time_of: Callable[[int], float]) -> BaseException:
    """The exception of a failed outcome: its CosimError, Interrupted, or for a crash a
    CosimError naming the instance and call the monitor last recorded, at ``time_of(rows)``
    (the start of the step in progress). Its ``result`` is the one the child sent, if any."""
    kind, value = outcome
    rows = monitor.rows
    if kind == "error":
        fields, result = value
        err: BaseException = CosimError(*fields)
    elif kind == "interrupted":
        signum, t, result = value
        err = Interrupted(signum, time_of(rows) if t is None and rows else t)
    else:
        instance, call = monitor.where(instances)
        # A crash is a failure of the run (exit status 1) in whichever phase it happens.
        err, result = CosimError(instance or "master", call or "run", time_of(rows), value), None
        err.crashed = True
    err.result = result
    return err
