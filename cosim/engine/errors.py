"""The co-simulation's errors, by type and phase, so that callers never parse messages.

- ``ConfigurationError`` (a ValueError): an option, the system, a parameter name or value is
  invalid before anything runs; ``MissingFmuError`` when an FMU file does not exist. The
  message names what is wrong; ``problems`` lists every problem found (``check_system``
  reports them all at once).
- ``CosimError`` (a RuntimeError): an FMU or the engine failed; it names the instance, the FMI
  call, the time and the reason, and carries a ``phase``:

  ========================  =========================================================
  ``"parameter"``           an FMU rejected a parameter value (fmi2Set<Type> of a
                            parameter)
  ``"initialization"``      instantiate, setupExperiment, enter/exitInitializationMode,
                            or an engine that fails to load the system
  ``"step"``                a failure during the run (doStep, getReal, setReal of inputs,
                            a non-finite output)
  ========================  =========================================================

  ``result`` holds the rows computed before the failure. The command line maps the types and
  phases to exit statuses (``exit_status``): a bad option or parameter value is 2, a failure
  of the run is 1.
  ``RunTimeout`` (a CosimError) is a run whose FMI call did not return within the call
  timeout, or that took longer than its wall-time budget: exit status 1, the rows so far kept.
- ``Interrupted`` (a KeyboardInterrupt): SIGINT or SIGTERM stopped the run at a step; it
  carries the signal and the rows so far. Exit status 128 + the signal number (130, 143).
- ``OutputError`` (a RuntimeError): the run finished but its files could not be
  written or put in place; the message says where what was written is kept. Exit status 1.
"""

from __future__ import annotations

import signal
from typing import Any

PHASES = ("parameter", "initialization", "step")


class ConfigurationError(ValueError):
    """The system, an option or a parameter is invalid; the message names it.

    ``problems`` is the list of every problem found (the message joins them).
    """

    def __init__(self, message: str, problems: list | None = None):
        super().__init__(message)
        self.problems = list(problems) if problems else [message]


def combined(errors: list) -> ConfigurationError:
    """One ConfigurationError for several: a single error keeps its type (e.g. MissingFmuError),
    several become "N problems: a; b; ..." with every problem in ``problems``."""
    if len(errors) == 1:
        return errors[0]
    problems = [p for e in errors for p in e.problems]
    return ConfigurationError(f"{len(problems)} problems: " + "; ".join(problems), problems)


class MissingFmuError(ConfigurationError):
    """An FMU file does not exist; ``hint`` says how to make it (or None)."""

    def __init__(self, message: str, hint: str | None = None):
        super().__init__(message)
        self.hint = hint


class CosimError(RuntimeError):
    """A failure during the run: ``instance``, FMI ``call``, ``time`` [s], ``reason``, ``phase``.

    ``result`` holds the rows computed before the failure (set by the engine).
    """

    def __init__(self, instance: str, call: str, time: float, reason: str,
                 phase: str = "step"):
        if phase not in PHASES:
            raise ValueError(f"phase={phase!r} is not one of {', '.join(PHASES)}")
        self.instance, self.call, self.time, self.reason = instance, call, time, reason
        self.phase = phase
        self.result: Any = None
        #: True when the simulation process died (a signal, an abort, os._exit) instead of an
        #: FMU reporting a failure (cosim.engine.supervisor); a sweep retries such a run once.
        self.crashed = False
        super().__init__(f"{instance}.{call} failed at t={time:.9g} s: {reason}")


class RunTimeout(CosimError):
    """The simulation process was killed because ``instance.call`` (at the step from ``time``
    [s]) did not return within ``limit_s`` (``what`` "call"), or the run took longer than its
    wall-time budget ``limit_s`` (``what`` "wall"). A failure of the run (phase "step")."""

    def __init__(self, instance: str, call: str, time: float, limit_s: float,
                 what: str = "call"):
        super().__init__(instance, call, time, f"timeout after {limit_s:g} s")
        self.limit_s, self.what = limit_s, what
        at = f"at t={time:.9g} s" if time is not None else "before the first step"
        if what == "call":
            text = (f"timeout: {instance}.{call} {at} did not return within {limit_s:g} s "
                    f"(the call timeout, --call-timeout)")
        else:
            text = (f"timeout: the run took longer than its wall-time budget of {limit_s:g} s "
                    f"(--max-wall), {at} in {instance}.{call}")
        self.args = (text + "; the simulation process was killed",)


class Interrupted(KeyboardInterrupt):
    """SIGINT or SIGTERM stopped the run at the step that starts at ``time`` [s].

    ``signum`` is the signal; ``result`` holds the rows computed before it (set by the API).
    A KeyboardInterrupt, so that a script's Ctrl-C still ends the script unless it asks for
    this type.
    """

    def __init__(self, signum: int, time: float | None, when: str | None = None,
                 hard: bool = False):
        self.signum, self.time = signum, time
        self.result: Any = None
        #: A second signal that gave up where the program was (writing files), not at a step.
        self.hard = hard
        try:
            name = signal.Signals(signum).name
        except ValueError:
            name = f"signal {signum}"
        if when is None:
            when = "before the first step" if time is None else f"at t={time:.9g} s"
        super().__init__(f"interrupted {when} ({name})")

    def __str__(self) -> str:
        return self.args[0]


class OutputError(RuntimeError):
    """The run's files could not be written or put in place; the message says where the
    result is kept (or that it could not be kept)."""


def exit_status(error: BaseException) -> int:
    """The command line's exit status for ``error``: 2 for a bad option, system or parameter
    value (including a value an FMU rejects before the first step), 1 for a failure of the run
    or of writing its files, 128 + the signal number for an interrupted run (130 SIGINT, 143
    SIGTERM).
    """
    if isinstance(error, ConfigurationError):
        return 2
    if isinstance(error, CosimError):
        return 1 if error.phase == "step" else 2
    if isinstance(error, Interrupted):
        return 128 + error.signum
    if isinstance(error, OutputError):
        return 1
    raise TypeError(f"no exit status for {type(error).__name__}")
