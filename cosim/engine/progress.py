"""Progress of runs and sweeps on stderr: when to report (``Throttle``) and how (tqdm).

- **When**: an engine reports a run's progress at every tenth of its steps and at least every
  ``PROGRESS_S`` of wall time, so that a slow run still shows that it moves; ``Throttle``
  decides it for the fmpy master (in the child's poll and in-process) and for libcosim alike.
- **Stalls**: a supervised run whose row count has not moved for ``STALL_S`` says which FMI
  call it is in (``Throttle.poll``, ``RunProgress.note``), again every ``STALL_S``, until the
  call returns or the call timeout (cosim.engine.options) ends the run.
- **How**: ``RunProgress`` shows one run as a tqdm bar redrawn in place when stderr is a
  terminal, and as one plain line per report when it is not (a log file or a pipe would
  otherwise collect tqdm's carriage returns): ``case 2 fnn-bsmc: 40% (t=3.200 s, 0.4 s wall,
  x8.0 real time)``. ``count_bar`` is the sweep's bar of finished runs. Both write to stderr
  and are silent with ``quiet``.
- tqdm's monitor thread is off (``tqdm.monitor_interval = 0``): the runs fork their
  supervised child, and a thread in the parent is not forked with it but would hold locks.
  Its write lock is a thread lock: the bars are drawn by one process, and tqdm's default
  (a multiprocessing lock) would start multiprocessing's resource tracker for every run.
"""

from __future__ import annotations

import os
import sys
import time as _time
from typing import Callable

__all__ = ["PROGRESS_S", "STALL_S", "Throttle", "RunProgress", "count_bar", "speed_text"]

#: A run's progress is reported at every tenth of its steps and at least this often [s].
PROGRESS_S = 1.0
#: A run whose rows have not moved for this long says which call it is in [s].
STALL_S = 10.0

#: ``progress(fraction, t, wall_s)``: the engines' progress callback.
ProgressCallback = Callable[[float, float, float], None]


def speed_text(real_time_factor) -> str:
    """"x6.0 real time", "x0.25 real time", "250x slower than real time" (never "x0.00")."""
    r = real_time_factor
    if not isinstance(r, (int, float)) or not r > 0:
        return ""
    if r >= 10:
        return f"x{r:.0f} real time"
    if r >= 1:
        return f"x{r:.1f} real time"
    if r >= 0.1:
        return f"x{r:.2f} real time"
    return f"{1 / r:.0f}x slower than real time"


class Throttle:
    """Calls ``progress(fraction, t, wall_s)`` at every tenth of ``n_steps`` and at least every
    PROGRESS_S, given the number of rows done (row 0 is t_0; ``time_of(rows)`` is the
    simulated time of the last row). ``progress`` None reports nothing."""

    def __init__(self, n_steps: int, progress: ProgressCallback | None,
                 time_of: Callable[[int], float]):
        self.progress, self.n, self.time_of = progress, max(n_steps, 1), time_of
        self.marks = {max(1, round(self.n * j / 10)) for j in range(1, 11)}
        self.wall0 = _time.perf_counter()
        self.last_wall, self.last_rows = self.wall0, 0
        self.stall_rows, self.stall_since, self.stall_notes = 0, self.wall0, 0

    def rows(self, rows: int) -> None:
        """``rows`` rows are written: report if a tenth was passed or PROGRESS_S went by."""
        if self.progress is None:
            return
        done, now = rows - 1, _time.perf_counter()
        passed_mark = any(self.last_rows - 1 < m <= done for m in self.marks)
        if done >= 1 and rows != self.last_rows and (passed_mark
                                                     or now - self.last_wall >= PROGRESS_S):
            self.last_wall, self.last_rows = now, rows
            self.progress(done / self.n, self.time_of(rows), now - self.wall0)

    def poll(self, rows: int, where: Callable[[], str | None]) -> None:
        """``rows`` as ``rows``; and when they have not moved for STALL_S (then every
        STALL_S), ``progress.note`` (if the callback has one) gets what ``where()`` names:
        the call in progress, e.g. "controller.doStep"."""
        self.rows(rows)
        now = _time.perf_counter()
        if rows != self.stall_rows:
            self.stall_rows, self.stall_since, self.stall_notes = rows, now, 0
            return
        note = getattr(self.progress, "note", None)
        stalled = now - self.stall_since
        if note is not None and stalled >= STALL_S * (self.stall_notes + 1):
            self.stall_notes += 1
            call = where()
            if call:
                t = self.time_of(rows) if rows else None
                at = f"t={t:.3f} s" if t is not None else "before the first step"
                note(f"{at}: {call} has not returned for {stalled:.0f} s")

    def step(self, k: int, rows: int) -> None:
        """In-process, after macro step ``k`` (1-based): cheap unless a tenth is reached or
        every 256 steps, when the clock is read."""
        if k in self.marks or (k & 255 == 0
                               and _time.perf_counter() - self.last_wall >= PROGRESS_S):
            self.rows(rows)


class RunProgress:
    """The progress of one run on stderr (module docstring); a ProgressCallback.

    ``with RunProgress("case 2 fnn-bsmc", quiet=False) as progress: engine(..., progress)``.
    """

    def __init__(self, label: str, quiet: bool = False, file=None):
        self.label, self.quiet = label, quiet
        self.file = sys.stderr if file is None else file
        self.bar = None
        if not quiet and _is_terminal(self.file):
            self.bar = _tqdm()(total=100, desc=label, file=self.file, leave=True,
                            bar_format="{desc} {percentage:3.0f}%|{bar:20}| {postfix[0]}",
                            postfix=[""], dynamic_ncols=True)

    def __call__(self, fraction: float, t: float, wall: float) -> None:
        if self.quiet:
            return
        speed = speed_text(t / wall if wall > 0 else None) or "speed unknown"
        if self.bar is not None:
            self.bar.n = round(100 * min(max(fraction, 0.0), 1.0), 1)
            self.bar.postfix[0] = f"t={t:.3f} s, {wall:.1f} s wall, {speed}"
            self.bar.refresh()
            return
        self.file.write(f"{self.label}: {fraction:.0%} (t={t:.3f} s, {wall:.1f} s wall, "
                        f"{speed})\n")
        self.file.flush()

    def note(self, text: str) -> None:
        """One line about the run (a stalled call) below its progress."""
        if self.quiet:
            return
        if self.bar is not None:
            self.bar.write(f"{self.label}: {text}", file=self.file)
            return
        self.file.write(f"{self.label}: {text}\n")
        self.file.flush()

    def close(self) -> None:
        if self.bar is not None:
            self.bar.close()
            self.bar = None

    def __enter__(self) -> "RunProgress":
        return self

    def __exit__(self, *exc) -> None:
        self.close()


def count_bar(total: int, unit: str, desc: str, quiet: bool):
    """A tqdm bar of ``total`` items (a sweep's runs) on stderr; disabled with ``quiet``."""
    return _tqdm()(total=total, unit=unit, desc=desc, file=sys.stderr, disable=quiet,
                   dynamic_ncols=True, mininterval=0.5)


def _tqdm() -> type:
    """tqdm's class, set up for this process (module docstring)."""
    import threading

    from tqdm import tqdm
    if tqdm.monitor_interval:
        tqdm.monitor_interval = 0
        tqdm.set_lock(threading.RLock())
    return tqdm


def _is_terminal(file) -> bool:
    """A terminal that has columns (a pseudo-terminal of size 0 shows no bar: plain lines)."""
    try:
        return file.isatty() and os.get_terminal_size(file.fileno()).columns > 0
    except (AttributeError, ValueError, OSError):
        return False
