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
  naming the instance and the call it was in and the time of the step, with the rows so far;
  one that the kernel's OOM killer ended (its count in /proc/vmstat went up while the child
  ran and it died of SIGKILL), or whose FMU failed with a MemoryError or at the child's
  RLIMIT_AS (``_memory_reason``), says "out of memory";
- watchdog: a call whose (call in progress, rows written) pair has not changed for
  ``call_timeout`` seconds (each call of a macro step has its own code, and the row count
  changes every step, so two successive calls never look alike), or a run longer than
  ``max_wall``, is killed (SIGKILL) and becomes a ``RunTimeout`` with the rows so far
  (cosim.engine.options: the defaults). No extra store in the stepping loop is needed.

Signals (``StopRequest``, cosim.engine.interrupts): while a run is on, SIGINT and SIGTERM set a stop flag instead of
raising inside whatever FMU call is running; the stepping loop reads it once per macro step and
ends the run there (``Interrupted``, with the rows so far). The child ignores SIGINT (a Ctrl-C
reaches the whole process group; the parent decides) and turns SIGTERM into the same flag. A
second signal, or a child that does not stop within ``GRACE_S`` (stuck inside an FMU call), is
killed (SIGKILL) and the rows so far are kept. In the caller's process (``run_here``) a stuck
call cannot be interrupted: there a second signal ends the process at once
(cosim.engine.interrupts).
"""

from __future__ import annotations

import contextlib
import gc
import mmap
import os
import pickle
import select
import signal
import sys
import time as _time
from typing import Callable, Sequence

import numpy as np

from .errors import ConfigurationError, CosimError, Interrupted, RunTimeout
from .foreign_modules import keep_fmu_modules
from .interrupts import StopRequest, die_with_parent

__all__ = ["Monitor", "SharedTable", "StopRequest", "run_in_child", "run_here",
           "outcome_error", "CALLS"]

#: The FMI calls the monitor can name (index = call code).
CALLS = ("instantiate", "enterInitializationMode", "getReal", "setReal",
         "exitInitializationMode", "doStep", "terminate", "freeInstance", "simulate_until")

#: How often the parent looks at the child [s] (progress and signals).
POLL_S = 0.1
#: How long a stop request may take without a new row before the child is killed [s]: a
#: macro step of a healthy system takes milliseconds, and "every stop stops within 2 s".
GRACE_S = 1.0

class Monitor:
    """Shared state of one run: rows written, the FMI call in progress, the stop request.

    ``cells`` is a memoryview of int64 with the slots ``ROWS`` (rows written), ``WHERE`` (the
    call in progress: ``1 + instance * len(CALLS) + call``, 0 before the first) and ``STOP``
    (the signal number of a stop request, 0 if none); the stepping loop writes them by these
    names. With ``shared`` the memory is an anonymous shared mapping that a forked child
    writes and its parent reads.
    """

    ROWS, WHERE, STOP = 0, 1, 2

    def __init__(self, shared: bool = True):
        self._map = mmap.mmap(-1, 64) if shared else bytearray(64)
        self.cells = memoryview(self._map).cast("q")

    @property
    def rows(self) -> int:
        return self.cells[self.ROWS]

    @property
    def stop(self) -> int:
        """The signal number of a pending stop request, 0 if none."""
        return self.cells[self.STOP]

    def request_stop(self, signum: int) -> None:
        if not self.cells[self.STOP]:
            self.cells[self.STOP] = signum

    @staticmethod
    def code(instance: int, call: str) -> int:
        return 1 + instance * len(CALLS) + CALLS.index(call)

    def where(self, instances: Sequence[str]) -> tuple:
        """(instance name, call) of the FMI call in progress, or (None, None)."""
        return self.decode(self.cells[self.WHERE], instances)

    @staticmethod
    def decode(code: int, instances: Sequence[str]) -> tuple:
        code -= 1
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


def _child_main(work: Callable[[Monitor], object], monitor: Monitor, fd: int,
                parent: int) -> None:
    """In the child: run ``work``, send its outcome through ``fd``, and leave at once."""
    status = 0
    try:
        signal.signal(signal.SIGINT, signal.SIG_IGN)
        signal.signal(signal.SIGTERM, lambda s, f: monitor.request_stop(s))
        signal.pthread_sigmask(signal.SIG_UNBLOCK, _STOP_SIGNALS)
        die_with_parent(parent)     # no orphan stepping on (kill -9, OOM of the parent)
        keep_fmu_modules()      # this process is the FMUs': their own modules stay
        try:
            outcome = ("ok", work(monitor))
        except CosimError as err:
            outcome = ("error", ((err.instance, err.call, err.time, _memory_reason(err.reason),
                                  err.phase), err.result))
        except Interrupted as err:
            outcome = ("interrupted", (err.signum, err.time, err.result, None))
        except MemoryError:
            outcome = ("exception", "out of memory (MemoryError in the simulation process)")
        except BaseException as err:  # noqa: BLE001 - reported to the parent, never lost
            outcome = ("exception", f"{type(err).__name__}: {err}")
        payload = pickle.dumps(outcome, protocol=pickle.HIGHEST_PROTOCOL)
        with os.fdopen(fd, "wb") as pipe:
            pipe.write(payload)
    except BaseException:  # noqa: BLE001
        status = 70
    finally:
        # No interpreter teardown (atexit would delete the parent's extraction folder, and
        # pythonfmu's finalization is not safe): the instances are already freed. What the
        # FMUs printed is flushed first (a pipe or a file buffers it).
        for stream in (sys.stdout, sys.stderr):
            try:
                stream.flush()
            except Exception:  # noqa: BLE001
                pass
        _libc_flush()
        os._exit(status)


_STOP_SIGNALS = {signal.SIGINT, signal.SIGTERM}


def _memory_reason(reason: str) -> str:
    """An FMU failure's reason, headed "out of memory" when it was one: the FMU reported a
    MemoryError (pythonfmu names the exception), or this process's peak address space
    reached 90 % of its RLIMIT_AS (an FMU whose allocation failed there often cannot even
    say why: pythonfmu then reports "unknown error")."""
    if reason.startswith("MemoryError"):
        return f"out of memory ({reason} in the FMU)"
    try:
        import resource
        limit = resource.getrlimit(resource.RLIMIT_AS)[0]
        if limit == resource.RLIM_INFINITY or limit <= 0:
            return reason
        with open("/proc/self/status") as f:
            peak = next(int(line.split()[1]) * 1024 for line in f
                        if line.startswith("VmPeak:"))
    except (ImportError, OSError, ValueError, StopIteration):
        return reason
    if peak >= 0.9 * limit:
        return (f"out of memory (the simulation process reached its address-space limit "
                f"RLIMIT_AS of {limit / 2**30:.3g} GiB; the FMU said: {reason})")
    return reason


def _libc_flush() -> None:
    try:
        import ctypes
        ctypes.CDLL(None).fflush(None)      # C stdio of FMUs that printf
    except (OSError, AttributeError):
        pass


def run_in_child(work: Callable[[Monitor], object], monitor: Monitor,
                 on_poll: Callable[[Monitor], None] | None = None,
                 stop: StopRequest | None = None, call_timeout: float | None = None,
                 max_wall: float | None = None) -> tuple:
    """Run ``work(monitor)`` in a forked child; return its outcome as (kind, value).

    kind "ok": value is what ``work`` returned (picklable); "error": ((instance, call, time,
    reason, phase) of the CosimError, its ``result``); "interrupted": (signum, time or None,
    its ``result``, the monitor's call code when the child was killed, else None);
    "exception": another Python error of the child, as text;
    "crash": a one-line description (the child died without an outcome);
    "timeout": ("call" or "wall", the monitor's call code, the limit [s]): the watchdog killed
    it (module docstring; ``call_timeout``/``max_wall`` [s], None: no bound).
    ``on_poll(monitor)`` is called about every POLL_S while the child runs. Whatever ends the
    parent's wait (an exception of ``on_poll``, a KeyboardInterrupt) kills the child first.
    """
    if not hasattr(os, "fork"):
        raise ConfigurationError("isolation='process' needs os.fork (Linux, macOS): pass "
                                 "isolation='none' (python -m cosim --in-process)")
    for stream in (sys.stdout, sys.stderr):   # else the child would print them again
        stream.flush()
    parent = os.getpid()
    read_fd, write_fd = os.pipe()
    # Frozen objects are not traversed by the child's garbage collector, so it does not
    # copy-on-write the pages of every object it inherited (about 10 ms less start-up,
    # measured); the parent unfreezes at once and collects as before. A host that froze
    # objects itself keeps them frozen. The stop signals are blocked across the fork, so
    # that neither side handles one half set up.
    freeze = gc.get_freeze_count() == 0
    if freeze:
        gc.freeze()
    oom_kills = _oom_kills()
    signal.pthread_sigmask(signal.SIG_BLOCK, _STOP_SIGNALS)
    try:
        pid = os.fork()
    except OSError as exc:
        os.close(read_fd)
        os.close(write_fd)
        raise CosimError("master", "fork", 0.0, f"cannot start the simulation process "
                         f"({exc.strerror or exc}); isolation='none' runs in this process",
                         phase="initialization") from None
    finally:
        if os.getpid() == parent:
            if freeze:
                gc.unfreeze()
            signal.pthread_sigmask(signal.SIG_UNBLOCK, _STOP_SIGNALS)
    if pid == 0:                            # the child
        try:
            os.close(read_fd)
            _child_main(work, monitor, write_fd, parent)
        finally:
            os._exit(70)
    os.close(write_fd)
    if stop is not None:
        stop.attach(monitor)
    chunks, killed, reaped, timed_out = [], None, False, None
    cells = monitor.cells
    try:
        with os.fdopen(read_fd, "rb") as pipe:
            last_rows, last_change = monitor.rows, _time.monotonic()
            started, last_call, call_since = last_change, None, last_change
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
                now = _time.monotonic()
                if monitor.rows != last_rows:
                    last_rows, last_change = monitor.rows, now
                call = (cells[Monitor.WHERE], cells[Monitor.ROWS])
                if call != last_call:
                    last_call, call_since = call, now
                if killed is None and timed_out is None:
                    if call_timeout and call[0] and now - call_since > call_timeout:
                        timed_out = ("call", call[0], call_timeout)
                    elif max_wall and now - started > max_wall:
                        timed_out = ("wall", call[0], max_wall)
                    if timed_out is not None:
                        os.kill(pid, signal.SIGKILL)
                        continue
                # A stop request the child has not acted on for GRACE_S without progress
                # (stuck inside one FMU call), or a second signal: kill it.
                stuck = monitor.stop and now - last_change > GRACE_S
                if killed is None and timed_out is None and (
                        stuck or (stop is not None and stop.hard)):
                    killed = monitor.cells[Monitor.WHERE]
                    os.kill(pid, signal.SIGKILL)
        with (stop.deferred() if stop is not None else contextlib.nullcontext()):
            wait_status = _wait(pid)
            reaped = True
    finally:
        if not reaped:                      # the parent is leaving early: no orphan
            with contextlib.suppress(ProcessLookupError):
                os.kill(pid, signal.SIGKILL)
            _wait(pid)
        if stop is not None:
            stop.attach(None)
    if timed_out is not None:
        return "timeout", timed_out
    if killed is not None:
        return "interrupted", (monitor.stop or signal.SIGINT, None, None, killed)
    memory_limited = oom_kills is not None and (_oom_kills() or 0) > oom_kills
    if chunks:
        try:
            return pickle.loads(b"".join(chunks))
        except Exception as exc:  # noqa: BLE001 - a truncated outcome: the child died writing
            return "crash", f"the simulation process died writing its outcome ({exc})"
    return "crash", _describe_exit(wait_status, memory_limited)


def _wait(pid: int) -> int | None:
    """The child's wait status; None when the host reaps children itself (SIGCHLD ignored)."""
    while True:
        try:
            return os.waitpid(pid, 0)[1]
        except InterruptedError:  # pragma: no cover - PEP 475 retries; kept for safety
            continue
        except ChildProcessError:
            return None


def _oom_kills() -> int | None:
    """The kernel's count of processes its out-of-memory killer ended (Linux /proc/vmstat
    ``oom_kill``), or None where there is none."""
    try:
        with open("/proc/vmstat", "rb") as f:
            for line in f:
                if line.startswith(b"oom_kill "):
                    return int(line.split()[1])
    except (OSError, ValueError):
        pass
    return None


def _describe_exit(wait_status: int | None, memory_limited: bool = False) -> str:
    if wait_status is None:
        return ("the simulation process ended without an outcome (its exit status was "
                "collected elsewhere: the host ignores SIGCHLD)")
    if os.WIFSIGNALED(wait_status):
        sig = os.WTERMSIG(wait_status)
        try:
            name = signal.Signals(sig).name
        except ValueError:
            name = f"signal {sig}"
        if sig == signal.SIGKILL and memory_limited:
            return ("out of memory: the kernel's out-of-memory killer ended the simulation "
                    "process (SIGKILL)")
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
        stop.attach(monitor, in_process=True)
    try:
        return "ok", work(monitor)
    except CosimError as err:
        return "error", ((err.instance, err.call, err.time, err.reason, err.phase), err.result)
    except Interrupted as err:
        return "interrupted", (err.signum, err.time, err.result, None)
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
        signum, t, result, killed_in = value
        t = time_of(rows) if t is None and rows else t
        when = None
        if killed_in is not None:
            where = f"at t={t:.9g} s" if t is not None else "before the first step"
            instance, call = Monitor.decode(killed_in, instances)
            what = f"{instance}.{call} had not returned" if instance else "it had not stopped"
            when = (f"{where}: {what} {GRACE_S:g} s after the request, so the simulation "
                    f"process was killed")
        err = Interrupted(signum, t, when)
    elif kind == "timeout":
        what, code, limit = value
        instance, call = Monitor.decode(code, instances)
        err, result = RunTimeout(instance or "master", call or "run", time_of(rows), limit,
                                 what), None
    elif kind == "exception":   # a Python error of the child's own code: a failure, no crash
        err, result = CosimError("master", "run", time_of(rows), value), None
    else:
        instance, call = monitor.where(instances)
        # A crash is a failure of the run (exit status 1) in whichever phase it happens.
        err, result = CosimError(instance or "master", call or "run", time_of(rows), value), None
        err.crashed = True
    err.result = result
    return err
