"""The run options of every engine, checked in one place: algorithms, clocks, engines, steps.

- ``ALGORITHMS``: ``gauss-seidel`` (instances one after another in the step order, each with
  its sources' newest outputs) and ``jacobi`` (every input from the outputs at t_k, then every
  instance steps); docs/design.md, "Sampling semantics".
- ``CLOCKS``: how the master computes its communication points t_k and steps h_k
  (``time_grid``):

  - ``step-count``: t_k = start + k h from the integer k, h_k = h (fmpy's own rule);
  - ``libcosim``: libcosim's integer-nanosecond clock, t_k = (start_ns + k h_ns) / 1e9,
    h_k = t_(k+1) - t_k, which a bit-identical comparison with libcosim needs;
  - ``accumulate``: t_(k+1) = t_k + h in floating point with h_k = h, as Ecos and CoFmuPy do
    (t_2000 = 1.9999999999998905 at 1 ms), to reproduce such hosts.

- ``ENGINES``: ``fmpy`` (cosim.engine.master) and ``libcosim`` (cosim.engine.libcosim; Jacobi on its
  own nanosecond clock only).
- ``ISOLATIONS``: ``process`` (a supervised child runs the FMUs, cosim.engine.supervisor) or
  ``none`` (in the caller's process, for a debugger or a profiler).
- The step rule (a run is a whole number of steps; a step is finite and > 0) is
  ``dualarm.timing.step_count``, the one definition that the FMUs and the monolithic run apply
  too; ``check_run_options`` wraps its message into a ConfigurationError.
- Timeouts (``check_timeout``): ``call_timeout`` [s] bounds every FMI call of a supervised run
  (default ``CALL_TIMEOUT_S``; a healthy call of these FMUs takes milliseconds), ``max_wall``
  [s] the whole run (default none); 0 or None turns either off. cosim.engine.supervisor
  enforces them (a run in the caller's process, isolation 'none', cannot be: a stuck call
  there is not interruptible).
- ``RunOptions``: one run's options as one object, checked once when it is made (the algorithm
  and clock resolved for the engine, the number of steps computed); the engines, the API and
  the sweeps take it instead of loose arguments.
"""

from __future__ import annotations

import importlib.util
import math
from dataclasses import dataclass, field

from dualarm.errors import TimingError
from dualarm.timing import step_count

from .errors import ConfigurationError

ALGORITHMS = ("gauss-seidel", "jacobi")
CLOCKS = ("step-count", "libcosim", "accumulate")
ENGINES = ("fmpy", "libcosim")
#: ``process``: a supervised child runs the FMUs (the default; a crash is an error, not the end
#: of the caller); ``none``: in the caller's process (pdb, a profiler; a crash ends it).
ISOLATIONS = ("process", "none")
#: The one algorithm libcosim's fixed-step master has, and the clock it runs on.
LIBCOSIM_ALGORITHM, LIBCOSIM_CLOCK = "jacobi", "libcosim"
_NS = 1_000_000_000
#: The default bound on one FMI call [s] (``--call-timeout``): far above any healthy call (a
#: doStep of the real FMUs takes well under 10 ms, an instantiate about 0.1 s), short enough
#: that a stuck FMU does not hold a sweep for long.
CALL_TIMEOUT_S = 60.0


def _choice(label: str, value, choices: tuple) -> None:
    if value not in choices:
        raise ConfigurationError(f"{label}={value!r} is invalid: expected one of "
                                 f"{', '.join(choices)}")


def check_isolation(isolation: str) -> None:
    """ConfigurationError unless ``isolation`` is one of ISOLATIONS."""
    _choice("isolation", isolation, ISOLATIONS)


def check_timeout(label: str, value) -> float | None:
    """``value`` as a timeout [s]: None for 0 or None (no bound), else a finite number > 0;
    ConfigurationError naming ``label`` for anything else."""
    if value is None:
        return None
    if isinstance(value, bool) or not isinstance(value, (int, float)) \
            or not math.isfinite(value) or value < 0:
        raise ConfigurationError(f"{label}={value!r} is invalid: expected a number of seconds "
                                 f">= 0 (0 turns it off)")
    return float(value) or None


def check_run_options(stop_time: float, step_size: float, algorithm: str = "gauss-seidel",
                      clock: str = "step-count", start_time: float = 0.0) -> int:
    """Check the stepping options once; return the number of macro steps.

    Raises ConfigurationError naming the option: an unknown algorithm or clock, a stop time or
    step size that is not a finite number > 0, a run that is not a whole number of steps, or
    (clock 'libcosim') a step that is not a whole number of nanoseconds.
    """
    _choice("algorithm", algorithm, ALGORITHMS)
    _choice("clock", clock, CLOCKS)
    try:
        n = step_count(stop_time, step_size, start_time)
    except TimingError as exc:
        raise ConfigurationError(str(exc)) from None
    if clock == "libcosim" and abs(step_size * 1e9 - round(step_size * 1e9)) > 1e-6:
        raise ConfigurationError(f"step_size={step_size!r} is not a whole number of "
                                 f"nanoseconds (clock='libcosim')")
    return n


def resolve_algorithm(engine: str, algorithm: str | None) -> str:
    """The algorithm an engine runs: fmpy's default is gauss-seidel, libcosim's only jacobi.

    Raises ConfigurationError for an unknown engine or algorithm, an explicit non-Jacobi
    algorithm with libcosim, and (``LibcosimUnavailable``) for libcosim without libcosimpy.
    """
    _choice("engine", engine, ENGINES)
    if engine == "fmpy":
        algorithm = "gauss-seidel" if algorithm is None else algorithm
        _choice("algorithm", algorithm, ALGORITHMS)
        return algorithm
    if algorithm not in (None, LIBCOSIM_ALGORITHM):
        raise ConfigurationError(f"algorithm={algorithm!r} is not available with engine "
                                 f"'libcosim' (its fixed-step algorithm is jacobi)")
    check_libcosim()
    return LIBCOSIM_ALGORITHM


def resolve_clock(engine: str, clock: str) -> str:
    """The clock a run uses: the option for fmpy; libcosim always runs on its own."""
    _choice("clock", clock, CLOCKS)
    if engine == "libcosim":
        if clock not in ("step-count", LIBCOSIM_CLOCK):
            raise ConfigurationError(f"clock={clock!r} is not available with engine "
                                     f"'libcosim' (it runs on its own nanosecond clock)")
        return LIBCOSIM_CLOCK
    return clock


class LibcosimUnavailable(ConfigurationError):
    """libcosimpy is not installed."""


def check_libcosim() -> None:
    """Raise LibcosimUnavailable unless libcosimpy can be imported."""
    if importlib.util.find_spec("libcosimpy") is None:
        raise LibcosimUnavailable("the libcosim engine needs libcosimpy: "
                                  "pip install .[libcosim]")


def time_grid(start: float, h: float, n_steps: int, clock: str) -> tuple:
    """(t_k for k = 0..n, h_k for k = 0..n-1) as Python floats, on ``clock``."""
    _choice("clock", clock, CLOCKS)
    if clock == "libcosim":
        h_ns, t0_ns = round(h * _NS), round(start * _NS)
        t = [(t0_ns + k * h_ns) / _NS for k in range(n_steps + 1)]
        return t, [t[k + 1] - t[k] for k in range(n_steps)]
    if clock == "accumulate":
        t = [start]
        for _ in range(n_steps):
            t.append(t[-1] + h)
        return t, [h] * n_steps
    return [start + k * h for k in range(n_steps + 1)], [h] * n_steps


@dataclass(frozen=True)
class RunOptions:
    """How one system is run, checked once: ConfigurationError naming the option when made.

    Parameters
    ----------
    stop_time, step_size : [s] the run's length and its fixed communication step; a whole
        number of steps (``dualarm.timing.step_count``).
    algorithm : 'gauss-seidel' or 'jacobi'; None is the engine's default (gauss-seidel for
        fmpy; libcosim has jacobi only). Resolved when made.
    clock : one of CLOCKS (libcosim always runs on its own nanosecond clock: resolved).
    engine : one of ENGINES.
    isolation : one of ISOLATIONS.
    start_time : [s] the first communication point (the fmpy engine only).
    call_timeout : [s] the longest one FMI call may take (default CALL_TIMEOUT_S); 0 or None
        turns it off. Enforced with isolation 'process' only.
    max_wall : [s] the longest the whole run may take (default None: no bound); likewise.

    ``n_steps`` is the number of macro steps; ``times()`` the communication grid.
    """

    stop_time: float
    step_size: float
    algorithm: str | None = None
    clock: str = "step-count"
    engine: str = "fmpy"
    isolation: str = "process"
    start_time: float = 0.0
    call_timeout: float | None = CALL_TIMEOUT_S
    max_wall: float | None = None
    n_steps: int = field(init=False, repr=False, compare=False)

    def __post_init__(self) -> None:
        algorithm = resolve_algorithm(self.engine, self.algorithm)
        clock = resolve_clock(self.engine, self.clock)
        check_isolation(self.isolation)
        if self.engine == "libcosim" and self.start_time != 0.0:
            raise ConfigurationError(f"start_time={self.start_time!r} is not available with "
                                     f"engine 'libcosim' (its runs start at 0)")
        n_steps = check_run_options(self.stop_time, self.step_size, algorithm, clock,
                                    self.start_time)
        object.__setattr__(self, "algorithm", algorithm)
        object.__setattr__(self, "clock", clock)
        object.__setattr__(self, "n_steps", n_steps)
        object.__setattr__(self, "call_timeout", check_timeout("call_timeout",
                                                               self.call_timeout))
        object.__setattr__(self, "max_wall", check_timeout("max_wall", self.max_wall))

    @property
    def n_rows(self) -> int:
        """Rows of the run's table: t_0 and one per macro step."""
        return self.n_steps + 1

    def times(self) -> tuple:
        """(t_k for k = 0..n, h_k for k = 0..n-1) on the run's clock (``time_grid``)."""
        return time_grid(self.start_time, self.step_size, self.n_steps, self.clock)

    def record(self) -> dict:
        """What ran, for metrics.json: the resolved algorithm and clock, the engine, the
        isolation and the time grid's figures."""
        return {"algorithm": self.algorithm, "step_size": self.step_size,
                "stop_time": self.stop_time, "clock": self.clock, "engine": self.engine,
                "isolation": self.isolation}
