"""SIGINT and SIGTERM as a stop request instead of an exception inside an FMU call.

``StopRequest`` (docs/design.md, "Isolation, signals and output folders") is entered around a
run or a compare; the supervisor (cosim.engine.supervisor) and the stepping loop (cosim.engine.master) read
the request it records through the run's monitor, once per macro step.

A stop must stop, so two more pieces live here:

- ``exit_on_signal(message)``: from then on, SIGINT or SIGTERM ends this process at once
  (``os._exit(128 + signal)``) after one line on stderr, with no traceback: the second signal
  of a sweep that is already stopping, and the second signal of a run in this process
  (isolation 'none'), whose FMU call cannot be interrupted.
- ``die_with_parent(pid)``: Linux's PR_SET_PDEATHSIG, so that the kernel kills this process
  when its parent dies, even by SIGKILL (the supervised child, the sweep's pool workers and
  Dask helpers). By ctypes, because the standard library has no binding and no kept library
  offers just this; elsewhere it does nothing (the parents' own stop paths still apply).
"""

from __future__ import annotations

import contextlib
import os
import signal
import threading

from .errors import Interrupted

__all__ = ["StopRequest", "exit_on_signal", "die_with_parent", "hard_exit"]


def hard_exit(signum: int, message: str) -> None:
    """Write ``message`` (one line) to stderr and end this process with 128 + ``signum``."""
    with contextlib.suppress(Exception):
        try:
            name = signal.Signals(signum).name
        except ValueError:
            name = f"signal {signum}"
        os.write(2, (" ".join(message.replace("{signal}", name).split()) + "\n").encode())
    os._exit(128 + signum)


def exit_on_signal(message: str) -> None:
    """From now on SIGINT/SIGTERM end this process at once with ``message`` ("{signal}" is
    replaced by the signal's name); the main thread only (elsewhere nothing changes)."""
    if threading.current_thread() is not threading.main_thread():
        return
    for sig in (signal.SIGINT, signal.SIGTERM):
        if signal.getsignal(sig) not in (signal.SIG_IGN, None):
            signal.signal(sig, lambda s, f: hard_exit(s, message))


def die_with_parent(parent: int) -> bool:
    """Ask the kernel to SIGKILL this process when its parent (pid ``parent``, the process
    that started it) dies; if it died already, leave now (status 71). False where there is
    no PR_SET_PDEATHSIG (not Linux)."""
    try:
        import ctypes
        libc = ctypes.CDLL(None, use_errno=True)
        if libc.prctl(1, signal.SIGKILL) != 0:     # 1 = PR_SET_PDEATHSIG
            return False
    except (OSError, AttributeError):
        return False
    if os.getppid() != parent:              # it died before prctl took effect
        os._exit(71)
    return True


class StopRequest:
    """SIGINT and SIGTERM as a stop request for the runs inside ``with StopRequest() as stop``.

    The handlers (installed only in the main thread, and only over a Python-level or default
    handler: a signal the host ignores, or handles in C, is left alone) record the first
    signal in ``signum`` and forward it to the monitor of the running simulation (``attach``).
    Work that must not be cut (writing the files) goes on; the caller checks ``signum``
    afterwards. A second signal kills a running child at once (``hard``), ends this process
    when the run is in it (``attach(..., in_process=True)``), or, outside a run and
    outside a ``deferred()`` block, raises ``Interrupted`` where the program is (the files being
    written are then dropped, the folder keeps the previous run's).
    """

    def __init__(self):
        self.signum = 0
        self.count = 0
        self.monitor = None          # the running simulation's cosim.engine.supervisor.Monitor
        self.in_process = False      # that simulation runs in this process (isolation 'none')
        self._saved: dict = {}
        self._critical = 0

    def __enter__(self) -> "StopRequest":
        if threading.current_thread() is threading.main_thread():
            for sig in (signal.SIGINT, signal.SIGTERM):
                current = signal.getsignal(sig)
                if current is None or current == signal.SIG_IGN:
                    continue                # set outside Python, or ignored (a '&' job)
                self._saved[sig] = signal.signal(sig, self._handle)
        return self

    def __exit__(self, *exc) -> None:
        for sig, handler in self._saved.items():
            try:
                signal.signal(sig, handler)
            except (TypeError, ValueError, OSError):  # pragma: no cover - defensive
                pass
        self._saved.clear()

    def _handle(self, signum, frame) -> None:
        self.count += 1
        if not self.signum:
            self.signum = signum
        if self.monitor is not None and self.in_process and self.count >= 2:
            # The run is in this process and does not reach its next step (a stuck FMU
            # call cannot be interrupted here): the user asked twice, so leave now.
            hard_exit(signum, "cosim: stopped at once by a second {signal}: the FMUs run in "
                              "this process (--in-process, isolation='none') and one did not "
                              "return from its call; the rows of the run could not be kept")
        if self.monitor is not None:
            self.monitor.request_stop(signum)
        elif self.count >= 2 and not self._critical:   # a second signal while writing files
            raise Interrupted(self.signum, None, "while the files were written; they were "
                              "dropped", hard=True)

    @contextlib.contextmanager
    def deferred(self):
        """A block no signal cuts (publishing files, reaping the child): they are recorded."""
        self._critical += 1
        try:
            yield
        finally:
            self._critical -= 1

    @property
    def hard(self) -> bool:
        return self.count >= 2

    def attach(self, monitor, in_process: bool = False) -> None:
        """Forward stop requests to ``monitor`` (None: none); ``in_process``: its run is in
        this process, where a second signal ends the process (module docstring)."""
        self.monitor, self.in_process = monitor, in_process and monitor is not None
        if monitor is not None and self.signum:
            monitor.request_stop(self.signum)

    def check(self, when: str | None = None) -> None:
        """Raise Interrupted if a signal came (``when`` says where the program was; default:
        before the next run's first step)."""
        if self.signum:
            raise Interrupted(self.signum, None, when)
