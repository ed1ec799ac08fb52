"""cosim.testing: a pytest plugin for checking your own co-simulations of the dual-arm robot.

pytest loads it in every session of an environment where this package is installed (entry
point ``pytest11`` named ``cosim``; ``-p no:cosim`` turns it off). docs/testing.md is the
user's guide: the fixtures ``cosim_fmu_dir``, ``cosim_run`` and ``cosim_controller``, and the
helpers ``assert_ok``, ``assert_tracking``, ``assert_settles``, ``assert_peak_torque`` and
``assert_max_abs``, which compute from a Result's columns over any time window and name the
metric, joint, worst value, its time, the window and the limit in one line per failing joint.

Where the FMUs come from, in this order:

1. ``--cosim-fmu-dir DIR`` or the environment variable COSIM_FMU_DIR (relative to the folder
   pytest was started in): FMUs built beforehand (``python build_fmus.py`` writes build/fmus).
   All five files must be there.
2. Otherwise they are built once per session into a temporary folder, by a checkout's
   ``build_fmus.py --no-ssp`` run in a child process of this interpreter (about 0.5 s). The
   checkout is the one holding the imported ``cosim`` (an editable install, or pytest started
   in the source tree), else the first of the rootdir, the folder pytest was started in and
   their parents with ``build_fmus.py`` next to ``fmu_sources/``. Always a fresh build, so a
   stale build/fmus never stands in for the sources; a child process, so the tests' sys.path
   and sys.modules stay as they were.
3. No checkout (the package installed and used elsewhere): each test using the fixtures
   errors with one line saying to pass --cosim-fmu-dir. Not a skip: a CI run that skipped
   them would pass without checking anything.

Every run of ``cosim_run`` is bounded: an FMU call that does not return within the call
timeout (cosim.run's ``call_timeout``, default 60 s; ``--cosim-call-timeout S`` or
COSIM_CALL_TIMEOUT sets the session's, 0 turns it off; a test's own ``call_timeout=`` wins)
ends that run with status ``timeout: ...`` and its rows so far, which ``assert_ok`` reports;
the session goes on instead of hanging.

Importing this module builds nothing and imports no fmpy or matplotlib itself (the ``cosim``
package's ``__init__`` imports its master, and so fmpy); ``cosim.run`` is imported when a test
first asks for a run.
"""

from __future__ import annotations

import inspect
import math
import os
import subprocess
import sys
from pathlib import Path
from typing import Any, Callable, Iterable, Mapping

import numpy as np
import pytest

from ..engine.results import Result

__all__ = ["Runner", "assert_ok", "assert_tracking", "assert_settles", "assert_peak_torque",
           "assert_max_abs", "tracking_error", "window_mask", "find_build_script",
           "check_fmu_dir"]

JOINTS = (1, 2, 3, 4)
#: Named windows: name -> the phase's label in messages.
PHASES = {"approach": "approach-phase", "carry": "carry-phase"}
_HOW = ("pass --cosim-fmu-dir DIR (or set COSIM_FMU_DIR) with the folder of the built FMUs "
        "(python build_fmus.py in the repository writes build/fmus)")


# --- pytest hooks and fixtures ----------------------------------------------------------------

def pytest_addoption(parser) -> None:
    group = parser.getgroup("cosim", "dual-arm co-simulations (cosim.testing)")
    group.addoption("--cosim-fmu-dir", metavar="DIR", help="use the FMUs built in DIR, do not "
                    "build them (env COSIM_FMU_DIR)")
    group.addoption("--cosim-controller", metavar="FMU", help="the cosim_controller fixture's "
                    "value: an FMU, bsmc or fnn-bsmc (env COSIM_CONTROLLER)")
    group.addoption("--cosim-call-timeout", metavar="S", help="cosim_run's bound on one FMU "
                    "call [s] (default 60, 0 = none; env COSIM_CALL_TIMEOUT)")


def _option(config, name: str) -> str | None:
    return config.getoption(f"cosim_{name}") or os.environ.get(f"COSIM_{name.upper()}")


@pytest.fixture(scope="session")
def cosim_fmu_dir(request, tmp_path_factory) -> Path:
    """The folder of the five built FMUs (module docstring: where they come from)."""
    config = request.config
    given = _option(config, "fmu_dir")
    script = None if given else find_build_script(Path(__file__).resolve().parents[2],
                                                  config.rootpath, config.invocation_params.dir)
    if not given and script is None:
        pytest.fail(f"cosim.testing: no built FMUs and no build_fmus.py in the checkout of "
                    f"cosim, the rootdir or the current folder; {_HOW}", pytrace=False)
    if script is not None:
        given = tmp_path_factory.mktemp("cosim_fmus")
        proc = subprocess.run([sys.executable, str(script), "--dest", str(given), "--no-ssp"],
                              capture_output=True, text=True, timeout=900)
        if proc.returncode != 0:
            tail = " | ".join((proc.stderr or proc.stdout).strip().splitlines()[-3:])
            pytest.fail(f"cosim.testing: {script} --dest {given} --no-ssp exited "
                        f"{proc.returncode}: {tail}; or {_HOW}", pytrace=False)
    try:
        return check_fmu_dir(config.invocation_params.dir / Path(given))
    except FileNotFoundError as exc:
        problem = f"{exc} (from {script or '--cosim-fmu-dir/COSIM_FMU_DIR'})"
    pytest.fail(f"cosim.testing: {problem}; {_HOW}", pytrace=False)


@pytest.fixture(scope="session")
def cosim_run(request, cosim_fmu_dir) -> "Runner":
    """``cosim_run(**options) -> Result``: cosim.run on the session's FMUs, cached by options,
    with the session's call timeout (module docstring)."""
    text = _option(request.config, "call_timeout")
    if not text:
        return Runner(cosim_fmu_dir)
    try:
        value = float(text)
    except ValueError:
        value = -1.0
    if not math.isfinite(value) or value < 0:
        pytest.fail(f"cosim.testing: --cosim-call-timeout/COSIM_CALL_TIMEOUT {text!r} is not "
                    f"a number of seconds >= 0", pytrace=False)
    return Runner(cosim_fmu_dir, defaults={"call_timeout": value})


@pytest.fixture(scope="session")
def cosim_controller(request) -> str | Path | None:
    """--cosim-controller or COSIM_CONTROLLER: 'bsmc', 'fnn-bsmc', an FMU path; or None."""
    from .system import CONTROLLER_CHOICES

    value = _option(request.config, "controller")
    if not value or value in CONTROLLER_CHOICES:
        return value or None
    path = request.config.invocation_params.dir / Path(value)
    if not path.is_file():
        pytest.fail(f"cosim.testing: --cosim-controller/COSIM_CONTROLLER: no such file {path} "
                    f"(give an FMU or one of {', '.join(CONTROLLER_CHOICES)})", pytrace=False)
    return path


def find_build_script(*folders: str | os.PathLike) -> Path | None:
    """The first ``build_fmus.py`` next to ``fmu_sources/`` in ``folders`` or their parents."""
    for folder in folders:
        folder = Path(folder).resolve()
        for candidate in (folder, *folder.parents):
            script = candidate / "build_fmus.py"
            if script.is_file() and (candidate / "fmu_sources").is_dir():
                return script
    return None


def check_fmu_dir(folder: str | os.PathLike) -> Path:
    """``folder`` resolved if it holds every FMU of the interface, else FileNotFoundError."""
    from dualarm.interface import FMUS

    folder = Path(folder).resolve()
    missing = [f.file for f in FMUS if not (folder / f.file).is_file()]
    if missing:
        raise FileNotFoundError(f"{folder} lacks {', '.join(missing)}")
    return folder


# --- runs, cached by their options ------------------------------------------------------------

class Runner:
    """``runner(**options)``: ``cosim.run(fmu_dir=..., **options)``, once per distinct options.

    Options compare with the defaults filled in, mappings in any order and paths as absolute
    paths: ``runner(case=2)`` and ``runner()`` share one run. A failed run (CosimError) gives
    its partial Result (``assert_ok`` reports it); a bad option raises as ``cosim.run`` does.
    Tests share the Results: do not change them. ``run`` stands in for ``cosim.run``;
    ``defaults`` are options given to every run unless the test gives them (the session's
    ``call_timeout``). A run past its call timeout gives its partial Result (status
    ``timeout: ...``), as a failed run does.
    """

    def __init__(self, fmu_dir: str | os.PathLike, run: Callable[..., Result] | None = None,
                 defaults: Mapping[str, Any] | None = None):
        from .api import run as cosim_run   # the package imported it already: no cost
        self.fmu_dir, self.cache, self._run = Path(fmu_dir), {}, run or cosim_run
        self.defaults = {"fmu_dir": self.fmu_dir, **(defaults or {})}

    def key(self, **options: Any) -> tuple:
        """The cache key of ``options``: every keyword of cosim.run, defaults filled in."""
        from .system import CONTROLLER_CHOICES
        bound = inspect.signature(self._run).bind(**{**self.defaults, **options})
        bound.apply_defaults()
        key = []
        for name, value in sorted(bound.arguments.items()):
            if name in ("controller", "fmu_dir", "out") and value is not None \
                    and str(value) not in CONTROLLER_CHOICES:
                value = os.path.abspath(os.fspath(value))
            key.append((name, _frozen(value)))
        return tuple(key)

    def __call__(self, **options: Any) -> Result:
        key = self.key(**options)
        if key not in self.cache:
            from ..engine.errors import CosimError
            try:
                result = self._run(**{**self.defaults, **options})
            except CosimError as err:
                result = err.result
            self.cache[key] = result
        return self.cache[key]


def _frozen(value: Any) -> Any:
    """A hashable stand-in for an option's value."""
    if isinstance(value, Mapping):
        return tuple(sorted(((str(k), _frozen(v)) for k, v in value.items()), key=str))
    if isinstance(value, (list, tuple)):
        return tuple(_frozen(v) for v in value)
    if isinstance(value, os.PathLike):
        return os.path.abspath(os.fspath(value))
    if isinstance(value, np.generic):
        return value.item()
    hash(value)   # TypeError for a value no option takes (a set, an array)
    return value


# --- windows, tolerances, messages ------------------------------------------------------------

def _number(value: float, other: float | None = None) -> str:
    """3 significant digits, more when ``other`` would otherwise print the same."""
    for digits in range(3, 10):
        text = f"{value:#.{digits}g}"
        text = text if "e" in text else text.rstrip(".")
        if other is None or text != f"{other:#.{digits}g}".rstrip("."):
            break
    return text


def _window(result: Result, window: Any, label: str | None = None) -> tuple:
    """(mask, start, stop, message prefix: ``label`` or the phase) of ``window``."""
    __tracebackhide__ = True
    from dualarm.timing import event_threshold
    t = result.time
    if len(t) == 0:
        raise AssertionError(f"the run recorded no rows{_run_text(result)}")
    phase = ""
    if window is None or window == "all":
        start, stop = None, None
    elif isinstance(window, str):
        if window not in PHASES:
            raise ValueError(f"window {window!r} is not 'all', 'approach', 'carry' or a "
                             f"(start, stop) pair [s]")
        t_grasp = result.info.get("t_grasp")
        if t_grasp is None:
            raise ValueError(f"window {window!r} needs the grasp time, and result.info has no "
                             f"'t_grasp' (cosim.run sets it); give (start, stop) in s instead")
        start, stop = (None, t_grasp) if window == "approach" else (t_grasp, None)
        phase = PHASES[window]
    else:
        try:
            start, stop = window
        except (TypeError, ValueError):
            raise ValueError(f"window {window!r} is not a (start, stop) pair [s]") from None
    if start is not None and stop is not None and not float(start) <= float(stop):
        raise ValueError(f"window {start:g}–{stop:g} s ends before it starts")
    wanted = "–".join(("start" if start is None else f"{float(start):.3f}",
                       "end" if stop is None else f"{float(stop):.3f}"))
    start = float(t[0]) if start is None else float(start)
    stop = max(float(t[-1]), start) if stop is None else float(stop)
    mask = (t >= event_threshold(start)) & (t <= 2 * stop - event_threshold(stop))
    if not mask.any():
        raise AssertionError(f"no sample of the run (t = {t[0]:.3f}–{t[-1]:.3f} s) lies in the "
                             f"window {wanted} s{_run_text(result)}")
    prefix = phase if label is None else label
    return mask, start, stop, f"{prefix} " if prefix else ""


def window_mask(result: Result, window: Any = None) -> np.ndarray:
    """The rows in ``window``: None/'all', 'approach' ([start, t_grasp]), 'carry' ([t_grasp,
    end]) or (start, stop) [s] (None: open), both ends within dualarm.timing's tolerance."""
    return _window(result, window)[0]


def _per_joint(value: Any, joints: Iterable[int] | None, what: str) -> dict:
    """{joint: limit} from one value, four (joint 1 first) or {joint: value}; None: unchecked."""
    joints = None if joints is None else tuple(int(j) for j in joints)
    if isinstance(value, Mapping):
        values = {int(j): v for j, v in value.items()}
        joints = joints or tuple(sorted(values))
    elif isinstance(value, (int, float, np.number)) and not isinstance(value, bool):
        values = dict.fromkeys(JOINTS, value)
    elif len(list(value)) == len(JOINTS):
        values = dict(zip(JOINTS, value))
    else:
        raise ValueError(f"{what} as a sequence needs 4 values, joint 1 first: {value!r}")
    joints = joints or JOINTS
    unknown = sorted(set(joints) - set(JOINTS)) or sorted(set(joints) - set(values))
    if unknown:
        raise ValueError(f"{what}: no value for joint(s) {unknown} (the joints are 1 to 4)")
    limits = {j: float(values[j]) for j in joints if values[j] is not None}
    if not limits or any(not math.isfinite(v) or v < 0 for v in limits.values()):
        raise ValueError(f"{what} must give at least one finite value >= 0, got {value!r}")
    return limits


def _run_text(result: Result) -> str:
    """'; run: case 2, controller bsmc, plant.m[1]=1.2' from what the run recorded, or ''."""
    m = result.metrics
    parts = [f"case {m['case']}"] if m.get("case") is not None else []
    parts += [f"controller {m['controller']}"] if m.get("controller") else []
    parts += [f"{k}={v}" for k, v in (m.get("overrides") or {}).items()]
    return f"; run: {', '.join(parts)}" if parts else ""


def _worst(values: np.ndarray) -> int:
    """Index of the largest |value|, or of the first one that is not finite."""
    bad = np.flatnonzero(~np.isfinite(values))
    return int(bad[0]) if bad.size else int(np.argmax(np.abs(values)))


def _check_max(result: Result, items: list, window: Any, unit: str, label: str | None) -> None:
    """AssertionError, a line per (subject, values, limit) whose max |values| > limit."""
    __tracebackhide__ = True
    mask, start, stop, prefix = _window(result, window, label)
    t = result.time[mask]
    unit = f" {unit}" if unit else ""
    lines = []
    for subject, values, limit in items:
        values = np.asarray(values)[mask]
        k = _worst(values)
        worst = abs(float(values[k]))
        if not worst <= limit:
            lines.append(f"{prefix}{subject} was {_number(worst, limit)}{unit} at t = "
                         f"{t[k]:.3f} s (window {start:.3f}–{stop:.3f} s), limit "
                         f"{_number(limit, worst)}{unit}{_run_text(result)}")
    if lines:
        raise AssertionError("\n".join(lines))


# --- the assertion helpers --------------------------------------------------------------------

def assert_ok(result: Result, checking: str | None = None) -> None:
    """AssertionError with the run's failure message (and what was ``checking``) unless ok."""
    __tracebackhide__ = True
    if result.status != "ok":
        what = f", so {checking} was not checked" if checking else ""
        raise AssertionError(f"the co-simulation failed{what}: {result.status}"
                             f"{_run_text(result)}")


def tracking_error(result: Result, joint: int) -> np.ndarray:
    """q - q_ref of ``joint`` (1..4) [rad], per row."""
    from .system import Q, Q_REF
    return result[Q.format(joint)] - result[Q_REF.format(joint)]


def assert_tracking(result: Result, max_abs_error: Any, window: Any = None,
                    joints: Iterable[int] | None = None, label: str | None = None) -> None:
    """max |q - q_ref| <= ``max_abs_error`` [rad] per joint over ``window`` (``window_mask``).

    ``max_abs_error``: one limit for every joint, a sequence of four (joint 1 first; None
    skips a joint) or {joint: limit}. ``joints`` restricts the check. ``label`` replaces the
    phase name at the start of the message ("carry-phase max |e| of joint 2 was ...").
    """
    __tracebackhide__ = True
    assert_ok(result, "the tracking")
    limits = _per_joint(max_abs_error, joints, "max_abs_error")
    _check_max(result, [(f"max |e| of joint {j}", tracking_error(result, j), lim)
                        for j, lim in limits.items()], window, "rad", label)


def assert_peak_torque(result: Result, limit: Any, window: Any = None,
                       joints: Iterable[int] | None = None, label: str | None = None) -> None:
    """max |tau| <= ``limit`` [N m] per joint over ``window`` (limits as assert_tracking's)."""
    __tracebackhide__ = True
    from .system import TAU
    assert_ok(result, "the torque")
    limits = _per_joint(limit, joints, "limit")
    _check_max(result, [(f"peak |tau| of joint {j}", result[TAU.format(j)], lim)
                        for j, lim in limits.items()], window, "N m", label)


def assert_max_abs(result: Result, column: str, limit: Any, window: Any = None,
                   unit: str = "", joints: Iterable[int] | None = None,
                   label: str | None = None) -> None:
    """max |column| <= ``limit`` over ``window``, for any column of the result.

    ``column`` is a name ("plant.x_load", with a scalar limit) or a pattern with ``{}`` for the
    joint ("plant.qd[{}]", limits as in ``assert_tracking``).
    """
    __tracebackhide__ = True
    assert_ok(result, column)
    if "{}" in column:
        items = [(f"max |{column.format(j)}|", result[column.format(j)], lim)
                 for j, lim in _per_joint(limit, joints, "limit").items()]
    else:
        items = [(f"max |{column}|", result[column], float(limit))]
    _check_max(result, items, window, unit, label)


def assert_settles(result: Result, within: Any, band: Any = 0.005, window: Any = "approach",
                   joints: Iterable[int] | None = None, label: str | None = None) -> None:
    """|q - q_ref| < ``band`` [rad] from ``within`` [s] after the window's start to its end.

    The default window is the approach phase, where the interface measures its settling time
    (docs/interface.md §7, band 0.005 rad). ``within`` and ``band``: one value, four, or
    {joint: value}, as the limits of ``assert_tracking``. The message gives the largest |e|
    after the deadline and when the joint settles, if it does in the window.
    """
    __tracebackhide__ = True
    from dualarm.timing import event_threshold
    assert_ok(result, "the settling")
    withins = _per_joint(within, joints, "within")
    bands = _per_joint(band, tuple(withins), "band")
    mask, start, stop, prefix = _window(result, window, label)
    t = result.time[mask]
    lines = []
    for j, w in withins.items():
        e = np.abs(tracking_error(result, j)[mask])
        outside = ~(e < bands[j])
        late = outside & (t >= event_threshold(start + w))
        if not late.any():
            continue
        k = int(np.flatnonzero(late)[_worst(e[late])])
        last = int(np.flatnonzero(outside)[-1])
        settled = (f"it settles at t = {t[last + 1]:.3f} s" if last + 1 < t.size
                   else "it does not settle in the window")
        lines.append(f"{prefix}|e| of joint {j} did not settle within {_number(w)} s (window "
                     f"{start:.3f}–{stop:.3f} s): it was {_number(float(e[k]), bands[j])} rad at "
                     f"t = {t[k]:.3f} s, band {_number(bands[j], float(e[k]))} rad; {settled}"
                     f"{_run_text(result)}")
    if lines:
        raise AssertionError("\n".join(lines))
