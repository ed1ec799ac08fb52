"""SIGINT and SIGTERM as a stop request instead of an exception inside an FMU call.

``StopRequest`` (docs/design.md, "Isolation, signals and output folders") is entered around a
run or a compare; the supervisor (cosim.engine.supervisor) and the stepping loop (cosim.engine.master) read
the request it records through the run's monitor, once per macro step.
"""

from __future__ import annotations

import contextlib
import signal
import threading

from .errors import Interrupted

__all__ = ["StopRequest"]


class StopRequest:
    """SIGINT and SIGTERM as a stop request for the runs inside ``with StopRequest() as stop``.

    The handlers (installed only in the main thread, and only over a Python-level or default
    handler: a signal the host ignores, or handles in C, is left alone) record the first
    signal in ``signum`` and forward it to the monitor of the running simulation (``attach``).
    Work that must not be cut (writing the files) goes on; the caller checks ``signum``
    afterwards. A second signal kills a running child at once (``hard``), or, outside a run and
    outside a ``deferred()`` block, raises ``Interrupted`` where the program is (the files being
    written are then dropped, the folder keeps the previous run's).
    """

    def __init__(self):
        self.signum = 0
        self.count = 0
        self.monitor = None          # the running simulation's cosim.engine.supervisor.Monitor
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

    def attach(self, monitor) -> None:
        self.monitor = monitor
        if monitor is not None and self.signum:
            monitor.request_stop(self.signum)

    def check(self, when: str | None = None) -> None:
        """Raise Interrupted if a signal came (``when`` says where the program was; default:
        before the next run's first step)."""
        if self.signum:
            raise Interrupted(self.signum, None, when)
