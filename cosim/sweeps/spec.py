"""Sweep specifications (docs/sweeps.md): the TOML file, its distributions, and the runs.

``load_spec(source)`` parses a spec (a TOML file, or the dict ``tomllib`` makes of one) into a
``SweepSpec`` without touching an FMU; ``plan(spec, fmu_dir)`` checks it against the FMUs'
model descriptions and expands it into ``Job``s, one per (sample, controller). Every problem
is a ``SpecError`` (a ConfigurationError: exit status 2) with one line naming it.

Decisions (each documented in docs/sweeps.md):

- Samples: the grid axes' full factorial in spec order (the last fastest, as itertools.product)
  times ``samples`` draws d per grid point g (one without random axes), ``run = g * n_draws +
  d``, drawn by ``numpy.random.default_rng([seed, g, d])``, one call per random axis in spec
  order (``Axis.draw``): a sample's values depend on the seed, g, d and the random axes only.
- relative(r) is ``base * (1 + U(-r, r))``, base the ``[base].set`` value, else the start
  value, in each controller's system (one factor for all); ``*.VARIABLE``: its first holder's.
- Types: uniform(lo, hi) of an Integer variable (for every controller) draws a whole number
  (``Axis.draw``); otherwise an Integer gets ``round(x)`` (half to even) of a drawn real
  number. choice and grid values must already fit. Boolean and String take only those two.
- Controllers: ``controller.VARIABLE`` goes to the controllers that have it (the others' cell
  is empty), ``NAME:INSTANCE.VARIABLE`` to NAME only, ``*.VARIABLE`` to every instance that
  has it. A varied value wins over ``[base].set``; two axes on one variable are a SpecError.
- Relative controller paths are taken from the spec file's folder (a dict's: the working one).
"""

from __future__ import annotations

import ast
import hashlib
import itertools
import json
import math
import os
import shutil
import sys
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Mapping

import numpy as np

try:
    import tomllib
except ModuleNotFoundError:      # Python 3.10: tomli is the same parser, before the stdlib had it
    import tomli as tomllib

from ..robot import system as robot
from ..engine.errors import ConfigurationError
from ..engine.options import RunOptions
from ..engine.results import MEMORY_SHARE, available_memory, check_table_fits, size_text
from .executors import METRIC_COLUMNS
from .sampling import from_unit, unit_design
from ..engine.system import (WILDCARD, coerce_value, model_info, parameter_holders, parameter_value,
                     variable)

__all__ = ["SpecError", "Axis", "SweepSpec", "Job", "Plan", "load_spec", "plan",
           "check_limits", "DISTRIBUTIONS", "BASE_DEFAULTS"]

#: name -> number of arguments (a list for choice and grid).
DISTRIBUTIONS = {"relative": 1, "uniform": 2, "normal": 2, "choice": 1, "grid": 1}
#: [base] keys (cosim.run's keywords; ``set`` is its ``overrides``) and their defaults.
BASE_DEFAULTS = {"case": 2, "controller": "fnn-bsmc", "stop_time": 8.0, "step_size": 1e-3,
                 "algorithm": None, "clock": "step-count", "engine": "fmpy",
                 "isolation": "process", "set": {}}
#: Bytes one run of a sweep holds in the sweeping process until its end, for the limit of
#: ``check_limits``: its Job (a base plus one value per varied variable) and its row of
#: runs.csv as text cells, then in the SweepTable. Measured with tracemalloc on plans of 4000
#: runs (1 to 4 axes, 1 or 2 controllers: 394..612 B per Job, 76..78 B per cell), rounded up
#: so that the limit errs on the side of refusing.
JOB_BYTES, AXIS_BYTES, CELL_BYTES = 700, 100, 100
#: Bytes of one value in a kept run's result.csv: a float's repr (at most 24 characters,
#: e.g. -1.2345678901234567e-100) and its comma.
CSV_CELL_BYTES = 25
#: The booleans a choice or grid may list in TOML's spelling (Python's are read too).
_BOOLEANS = {"true": True, "false": False}


class SpecError(ConfigurationError):
    """A bad sweep spec or option (exit status 2); the message names the problem."""


class _TomlBooleans(ast.NodeTransformer):
    """TOML's true and false, which Python reads as names, as the constants True and False."""

    def visit_Name(self, node: ast.Name) -> ast.expr:
        return ast.Constant(_BOOLEANS[node.id]) if node.id in _BOOLEANS else node


def literal_value(node: ast.expr) -> Any:
    """The value of one argument of a distribution's call: ``ast.literal_eval`` of it, with
    true and false read as TOML's booleans; ValueError naming the argument otherwise."""
    shown = ast.unparse(node)                   # as written: the visit replaces true, false
    try:
        return ast.literal_eval(_TomlBooleans().visit(node))
    except (ValueError, TypeError, SyntaxError, MemoryError, RecursionError):
        raise ValueError(f"{shown} is not a number, a string, true or false") from None


def _number(value: Any, what: str) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value):
        raise SpecError(f"{what}: {value!r} is not a finite number")
    return value


@dataclass(frozen=True)
class Axis:
    """One ``[vary]`` entry: ``name`` (the key as written), ``kind`` (a DISTRIBUTIONS name),
    ``args`` (the numbers, or the tuple of values for choice and grid)."""

    name: str
    kind: str
    args: tuple

    @property
    def random(self) -> bool:
        return self.kind != "grid"

    @property
    def text(self) -> str:
        inner = repr(list(self.args[0])) if self.kind in ("choice", "grid") else \
            ", ".join(map(repr, self.args))
        return f"{self.kind}({inner})"

    @classmethod
    def parse(cls, name: str, text: Any) -> "Axis":
        where = f"[vary] {name}"
        if not isinstance(text, str):
            raise SpecError(f"{where} = {text!r}: expected a distribution as a string, e.g. "
                            f"\"uniform(0.5, 1.5)\" or \"grid([1, 2])\"")
        try:
            call = ast.parse(text.strip(), mode="eval").body
        except (SyntaxError, ValueError, RecursionError, MemoryError):
            call = None
        if not isinstance(call, ast.Call) or not isinstance(call.func, ast.Name):
            raise SpecError(f"{where} = {text!r} is not of the form NAME(ARGUMENTS)")
        kind = call.func.id
        if kind not in DISTRIBUTIONS:
            raise SpecError(f"{where}: unknown distribution {kind!r} (expected one of "
                            f"{', '.join(DISTRIBUTIONS)})")
        if call.keywords:
            raise SpecError(f"{where} = {text!r}: {kind} takes its arguments in order, "
                            f"without names (got {ast.unparse(call.keywords[0])})")
        try:
            args = [literal_value(a) for a in call.args]
        except ValueError as exc:
            raise SpecError(f"{where} = {text!r}: cannot read the arguments ({exc})") from None
        if len(args) != DISTRIBUTIONS[kind]:
            raise SpecError(f"{where}: {kind} takes {DISTRIBUTIONS[kind]} argument"
                            f"{'s' if DISTRIBUTIONS[kind] > 1 else ''}, got {len(args)}")
        if kind in ("choice", "grid"):
            values = args[0]
            if not isinstance(values, (list, tuple)) or not values:
                raise SpecError(f"{where}: {kind} takes a non-empty list, e.g. {kind}([1, 2])")
            if bad := [v for v in values if not isinstance(v, (int, float, str, bool))
                       or (isinstance(v, float) and not math.isfinite(v))]:
                raise SpecError(f"{where}: {bad[0]!r} is not a number, a string or a boolean")
            return cls(name, kind, (tuple(values),))
        nums = tuple(_number(a, where) for a in args)
        if kind == "relative" and nums[0] < 0:
            raise SpecError(f"{where}: relative(r) needs r >= 0, got {nums[0]!r}")
        if kind == "uniform" and nums[0] > nums[1]:
            raise SpecError(f"{where}: uniform(lo, hi) has lo > hi ({nums[0]!r} > {nums[1]!r})")
        if kind == "normal" and nums[1] < 0:
            raise SpecError(f"{where}: normal(mu, sigma) needs sigma >= 0, got {nums[1]!r}")
        # The range a draw spans must be a finite float (numpy's uniform raises OverflowError
        # for hi - lo = inf; a normal draw beyond mu +- 8 sigma has a chance below 1e-15).
        span = {"relative": lambda r: 2 * r, "uniform": lambda lo, hi: hi - lo,
                "normal": lambda mu, sigma: abs(mu) + 8 * sigma}[kind](*nums)
        if not math.isfinite(span):
            raise SpecError(f"{where} = {text.strip()!r}: the range of its draws overflows "
                            f"(it exceeds the largest float, {sys.float_info.max:.3g})")
        return cls(name, kind, nums)

    def draw(self, rng: np.random.Generator, integer: bool = False) -> Any:
        """One random draw (exactly one generator call); relative gives the factor 1 + u;
        ``integer``: uniform(lo, hi) gives each whole number of [lo, hi] with equal chance."""
        a = self.args
        if self.kind == "choice":
            return a[0][int(rng.integers(len(a[0])))]
        if self.kind == "normal":
            return float(rng.normal(*a))
        if integer and self.kind == "uniform":
            return int(rng.integers(math.ceil(a[0]), math.floor(a[1]) + 1))
        u = float(rng.uniform(*((-a[0], a[0]) if self.kind == "relative" else a)))
        return 1.0 + u if self.kind == "relative" else u


@dataclass(frozen=True)
class SweepSpec:
    """A parsed spec: ``base`` holds cosim.run's options (controller as a tuple), ``set`` the
    base overrides, ``vary`` the axes in spec order, ``root`` the folder of relative paths."""

    samples: int | None
    seed: int
    base: Mapping[str, Any]
    set: Mapping[str, Any]
    vary: tuple
    root: Path = field(default_factory=Path.cwd)
    # issue 24 (docs/sweeps.md): cosim.sweeps.requirements, .sampling, .sensitivity
    requirements: tuple = ()
    sampling: str = "random"
    sensitivity: str | None = None

    @property
    def grid_axes(self) -> tuple:
        return tuple(a for a in self.vary if not a.random)

    @property
    def random_axes(self) -> tuple:
        return tuple(a for a in self.vary if a.random)

    @property
    def n_draws(self) -> int:
        if self.sensitivity and self.random_axes:       # the Sobol' indices' design
            from .sensitivity import n_runs
            return n_runs(self.samples, len(self.random_axes))
        return self.samples if self.random_axes else 1

    @property
    def n_grid_points(self) -> int:
        """Grid points (1 without grid axes), counted, not enumerated."""
        return math.prod(len(a.args[0]) for a in self.grid_axes)

    @property
    def n_runs(self) -> int:
        """Runs of the sweep: grid points x draws x controllers, counted, not enumerated."""
        return self.n_grid_points * self.n_draws * len(self.base["controller"])

    def grid_points(self) -> list:
        """Every grid point as a tuple of values (one per grid axis), in run order."""
        return list(itertools.product(*(a.args[0] for a in self.grid_axes)))

    def canonical(self) -> dict:
        """What determines the runs, JSON-ready (the basis of ``hash``); samples and seed are
        None when no axis is random (they change nothing then)."""
        rand = bool(self.random_axes)
        return {"samples": self.samples if rand else None, "seed": self.seed if rand else None,
                "base": {**self.base, "controller": list(self.base["controller"])},
                "set": dict(sorted(self.set.items())), "vary": {a.name: a.text for a in self.vary},
                **self._issue24()}

    def _issue24(self) -> dict:
        """The requirements, sampling and sensitivity keys, only where not the defaults (the
        hash of a spec without them is what it was before they existed)."""
        out = {}
        if self.requirements:
            out["requirements"] = {r.metric: f"{r.op} {r.bound!r}" for r in self.requirements}
        if self.sampling != "random":
            out["sampling"] = self.sampling
        if self.sensitivity:
            out["sensitivity"] = self.sensitivity
        return out

    @property
    def hash(self) -> str:
        """sha256 of ``canonical`` (the axes in spec order: it is the draw order)."""
        doc = {**self.canonical(), "vary": [[a.name, a.text] for a in self.vary]}
        return hashlib.sha256(json.dumps(doc, sort_keys=True, default=str).encode()).hexdigest()


def flatten_table(table: Mapping, prefix: str = "") -> dict:
    """Nested TOML tables (``plant.m = 1`` written unquoted) as dotted keys."""
    out = {}
    for key, value in table.items():
        out.update(flatten_table(value, f"{prefix}{key}.") if isinstance(value, Mapping)
                   else {f"{prefix}{key}": value})
    return out


def _known(table: Mapping, keys: tuple, where: str) -> None:
    if unknown := sorted(set(table) - set(keys)):
        raise SpecError(f"unknown key {unknown[0]!r} in {where} (expected {', '.join(keys)})")


def read_toml(source: str | os.PathLike | Mapping, what: str) -> tuple[dict, Path]:
    """(the spec's tables, the folder its relative paths start from): a TOML file's (its
    folder) or a dict's (the working folder). SpecError naming ``what`` ('the sweep spec')
    for a file that cannot be read or is no TOML."""
    if isinstance(source, Mapping):
        return dict(source), Path.cwd()
    path = Path(source)
    try:
        data = tomllib.loads(path.read_text(encoding="utf-8"))
    except OSError as exc:
        raise SpecError(f"cannot read {what} {str(path)!r}: {exc.strerror or exc}") from None
    except (tomllib.TOMLDecodeError, UnicodeDecodeError) as exc:
        raise SpecError(f"{path}: not valid TOML ({exc})") from None
    return data, path.resolve().parent


def load_spec(source: str | Path | Mapping, samples: int | None = None,
              seed: int | None = None) -> SweepSpec:
    """Parse a spec: a TOML file's path, or the dict of one; ``samples``/``seed`` replace the
    file's (the command line's --samples and --seed)."""
    data, root = read_toml(source, "the sweep spec")
    _known(data, ("samples", "seed", "base", "vary", "requirements", "sampling", "sensitivity"),
           "the sweep spec")
    samples = data.get("samples") if samples is None else samples
    seed = data.get("seed", 0) if seed is None else seed
    for key, value, low in (("samples", samples, 1), ("seed", seed, 0)):
        if (value is not None or key == "seed") and (isinstance(value, bool) or not
                                                     isinstance(value, int) or value < low):
            raise SpecError(f"{key} = {value!r}: must be a whole number >= {low}")
    base_in, vary_in = data.get("base", {}), data.get("vary", {})
    if bad := [n for n, t in (("base", base_in), ("vary", vary_in)) if not isinstance(t, Mapping)]:
        raise SpecError(f"{bad[0]} must be a table ([{bad[0]}])")
    _known(base_in, tuple(BASE_DEFAULTS), "[base]")
    base = {**BASE_DEFAULTS, **{k: v for k, v in base_in.items() if k != "set"}}
    controllers = [base["controller"]] if isinstance(base["controller"], str) else \
        base["controller"]
    if not isinstance(controllers, list) or not controllers or \
            not all(isinstance(c, str) and c for c in controllers):
        raise SpecError(f"[base] controller = {base['controller']!r}: expected a name, an FMU "
                        f"path or a non-empty list of them")
    base["controller"] = tuple(dict.fromkeys(controllers))
    names = [robot.controller_name(c) for c in base["controller"]]
    if len(set(names)) < len(names):
        raise SpecError(f"[base] controller: two controllers have one name "
                        f"({', '.join(names)}): their rows could not be told apart")
    for key in ("stop_time", "step_size"):
        base[key] = float(_number(base[key], f"[base] {key}"))
    try:
        base["case"] = robot.check_case_option(base["case"])
        # the run's options, checked as every run checks them (its algorithm and clock
        # resolved for the engine)
        options = RunOptions(base["stop_time"], base["step_size"], base["algorithm"],
                             base["clock"], base["engine"], base["isolation"])
        base["algorithm"], base["clock"] = options.algorithm, options.clock
    except ConfigurationError as exc:
        raise SpecError(f"[base]: {exc}") from None
    overrides = base_in.get("set", {})
    if not isinstance(overrides, Mapping):
        raise SpecError("[base] set must be a table, e.g. set = { \"plant.m[1]\" = 1.2 }")
    vary = tuple(Axis.parse(name, text) for name, text in flatten_table(vary_in).items())
    if samples is None and any(a.random for a in vary):
        raise SpecError("samples is missing: the random axes need a number of draws")
    extra = _issue24_keys(data, vary)
    return SweepSpec(samples=samples, seed=seed, base=base, set=flatten_table(overrides),
                     vary=vary, root=root, **extra)


def _issue24_keys(data: Mapping, vary: tuple) -> dict:
    """[requirements], sampling and sensitivity (docs/sweeps.md), checked."""
    from .requirements import parse_requirements
    from .sampling import SAMPLINGS
    from .sensitivity import METHODS

    try:
        requirements = parse_requirements(data.get("requirements", {}))
    except ConfigurationError as exc:
        raise SpecError(str(exc)) from None
    sampling, sensitivity = data.get("sampling", "random"), data.get("sensitivity")
    if sampling not in SAMPLINGS:
        raise SpecError(f"sampling = {sampling!r}: expected one of {', '.join(SAMPLINGS)}")
    if sensitivity is not None:
        if sensitivity not in METHODS:
            raise SpecError(f"sensitivity = {sensitivity!r}: expected one of "
                            f"{', '.join(METHODS)}")
        import importlib.util
        if importlib.util.find_spec("SALib") is None:
            raise SpecError("sensitivity = \"sobol\" needs the SALib package: pip install "
                            "'dualarm-fnn-bsmc[tune]'")
        if sampling != "random":
            raise SpecError("sensitivity = \"sobol\" draws its own design: leave sampling out")
        if any(not a.random for a in vary) or len(vary) < 2:
            raise SpecError("sensitivity = \"sobol\" needs two random axes or more and no grid "
                            "axis (the indices are over the random axes' joint distribution)")
    return {"requirements": requirements, "sampling": sampling, "sensitivity": sensitivity}


@dataclass(frozen=True)
class Job:
    """One run: sample index ``run``, controller ``name`` and ``ref`` (a built-in name or an
    absolute FMU path), ``values`` {axis name: value used} (an axis this controller lacks is
    absent) and the ``overrides`` cosim.run gets."""

    run: int
    name: str
    ref: str
    values: Mapping[str, Any]
    overrides: Mapping[str, Any]

    @property
    def key(self) -> tuple:
        return (self.run, self.name)


@dataclass(frozen=True)
class Plan:
    """The checked sweep: its jobs in (run, controller) order, the varied columns, the
    controllers {name: ref}, the FMUs every job reads {bundle name: path} (``_bundle_names``)
    and the (absolute) FMU folder."""

    spec: SweepSpec
    jobs: tuple
    columns: tuple
    controllers: Mapping[str, str]
    fmu_files: Mapping[str, Path]
    fmu_dir: Path
    run_columns: int = 0        # columns of the widest run's table (its systems' outputs)


def _bundle_names(paths, fmu_dir: Path) -> dict:
    """{name: path} of each FMU once: its file name (a folder's NAME.fmu), those of ``fmu_dir``
    first (a worker finds them by name); a later clash "<sha8 of the path>-NAME"."""
    out = {}
    for path in sorted(dict.fromkeys(map(Path, paths)), key=lambda p: p.parent != fmu_dir):
        name = path.name + (".fmu" if path.is_dir() else "")
        out[name if name not in out else
            f"{hashlib.sha256(str(path).encode()).hexdigest()[:8]}-{name}"] = path
    return out


def _controller_ref(choice: str, root: Path) -> str:
    if choice in robot.CONTROLLERS:
        return choice
    path = Path(choice).expanduser()
    return str((path if path.is_absolute() else root / path).resolve())


def _targets(axis: Axis, refs: dict, infos: dict, aliases: dict) -> dict:
    """{controller name: [INSTANCE.VARIABLE keys]} that ``axis`` sets (module docstring)."""
    prefix, colon, rest = axis.name.rpartition(":")
    if colon and not prefix:
        raise SpecError(f"[vary] {axis.name}: empty controller name before ':'")
    chosen = [n for n in refs if not colon or prefix in aliases[n]]
    if colon and not chosen:
        raise SpecError(f"[vary] {axis.name}: {prefix!r} is not one of the controllers "
                        f"({', '.join(refs)})")
    inst, dot, var = (rest if colon else axis.name).partition(".")
    if not dot or not inst or not var:
        raise SpecError(f"[vary] {axis.name}: not of the form INSTANCE.VARIABLE")
    out = {}
    for name in chosen:
        if inst != WILDCARD and inst not in infos[name]:
            raise SpecError(f"[vary] {axis.name}: no instance named {inst!r} (instances: "
                            f"{', '.join(infos[name])})")
        holders = parameter_holders(infos[name], inst, var)
        if holders:
            out[name] = [f"{h}.{var}" for h in holders]
    if not out or (inst not in (robot.CONTROLLER, WILDCARD) and len(out) < len(chosen)):
        why = f"no instance has a parameter {var!r}"
        if inst != WILDCARD:
            lacking = next(n for n in chosen if n not in out)
            try:
                variable(inst, infos[lacking][inst], var, "parameter")
            except ConfigurationError as exc:
                why = str(exc)
        raise SpecError(f"[vary] {axis.name}: unknown variable ({why})")
    return out


def _value(axis: Axis, raw: Any, var: Any, base: Any, label: str) -> Any:
    """The value of ``raw`` (a draw, a relative factor, a choice or grid value) for ``var``."""
    if axis.kind in ("choice", "grid"):
        return coerce_value(var, raw, label)
    if var.type not in ("Real", "Integer", "Enumeration"):
        raise SpecError(f"[vary] {axis.name} is a {var.type} variable: use choice([...]) or "
                        f"grid([...])")
    value = base * raw if axis.kind == "relative" else raw
    return coerce_value(var, value if var.type == "Real" else round(value), label)


def _unit_design(spec: SweepSpec, g: int):
    """Grid point g's unit design (cosim.sweeps.sampling, .sensitivity), None for random."""
    if not spec.random_axes:
        return None
    if spec.sensitivity:
        from .sensitivity import unit_design as sobol_design
        return sobol_design(spec.seed, spec.samples, len(spec.random_axes))
    if spec.sampling != "random":
        return unit_design(spec.sampling, spec.seed, g, spec.n_draws, len(spec.random_axes))
    return None


def plan(spec: SweepSpec, fmu_dir: Path | str | None = None) -> Plan:
    """Check ``spec`` against the FMUs in ``fmu_dir`` (default build/fmus) and expand it."""
    fmu_dir = Path(robot.DEFAULT_FMU_DIR if fmu_dir is None else fmu_dir).resolve()
    refs = {robot.controller_name(c): _controller_ref(c, spec.root)
            for c in spec.base["controller"]}
    try:
        per_base, _ = robot.controller_overrides(list(refs.values()), spec.set, fmu_dir)
        checked_systems = {n: robot.checked_default_system(spec.base["case"], r, fmu_dir,
                                                           per_base[r])
                           for n, r in refs.items()}
    except ConfigurationError as exc:       # the set's, unless the FMUs fail without it too
        for ref in refs.values():
            robot.default_system(spec.base["case"], ref, fmu_dir)
        raise SpecError(f"[base] set: {exc}") from None
    systems = {n: c.system for n, c in checked_systems.items()}
    _check_count(spec)
    infos = {n: {i.name: model_info(i.fmu) for i in s.instances} for n, s in systems.items()}
    aliases = {n: {r, n, Path(infos[n][robot.CONTROLLER].path).stem} for n, r in refs.items()}
    targets, claimed = {a.name: _targets(a, refs, infos, aliases) for a in spec.vary}, {}
    for a in spec.vary:             # one axis per variable of a controller's system
        for n, k in ((n, k) for n, keys in targets[a.name].items() for k in keys):
            if (first := claimed.setdefault((n, k), a.name)) != a.name:
                raise SpecError(f"[vary] {first} and {a.name} both set {k} (controller {n})")
    variables = {(a.name, n): variable(i, infos[n][i], v, "parameter")
                 for a in spec.vary for n, keys in targets[a.name].items()
                 for i, v in (k.split(".", 1) for k in keys)}
    ints = {a.name for a in spec.random_axes if a.kind == "uniform" and all(
        variables[a.name, n].type in ("Integer", "Enumeration") for n in targets[a.name])}
    if bad := [a for a in spec.random_axes if a.name in ints and math.ceil(a.args[0]) > a.args[1]]:
        raise SpecError(f"[vary] {bad[0].name}: {bad[0].text} holds no whole number")
    if bad := [a for a in spec.random_axes if a.name in ints and not
               -2 ** 63 <= math.ceil(a.args[0]) <= math.floor(a.args[1]) < 2 ** 63 - 1]:
        raise SpecError(f"[vary] {bad[0].name}: {bad[0].text} reaches beyond the 64-bit "
                        f"integers (-2**63 .. 2**63 - 2) its whole numbers are drawn from")
    bases = {(a.name, n): parameter_value(systems[n], *keys[0].split(".", 1))
             for a in spec.vary if a.kind == "relative" for n, keys in targets[a.name].items()}
    jobs, grid_axes, random_axes = [], spec.grid_axes, spec.random_axes
    for g, point in enumerate(spec.grid_points()):
        design = _unit_design(spec, g)      # None: numpy's generator per draw
        for d in range(spec.n_draws):
            run = g * spec.n_draws + d
            rng = np.random.default_rng([spec.seed, g, d])
            raw = dict(zip((a.name for a in grid_axes), point))
            if design is None:
                raw.update((a.name, a.draw(rng, a.name in ints)) for a in random_axes)
            else:
                raw.update((a.name, from_unit(a, u, a.name in ints))
                           for a, u in zip(random_axes, design[d]))
            for name, ref in refs.items():
                values, overrides = {}, dict(per_base[ref])
                for axis in (a for a in spec.vary if name in targets[a.name]):
                    label = f"[vary] {axis.name} (run {run}, {name})"
                    try:
                        value = _value(axis, raw[axis.name], variables[axis.name, name],
                                       bases.get((axis.name, name)), label)
                    except ConfigurationError as exc:
                        raise SpecError(str(exc)) from None
                    values[axis.name] = value
                    overrides.update((k, value) for k in targets[axis.name][name])
                jobs.append(Job(run, name, ref, values, overrides))
    files = _bundle_names((i.fmu for s in systems.values() for i in s.instances), fmu_dir)
    return Plan(spec, tuple(jobs), tuple(a.name for a in spec.vary), refs, files, fmu_dir,
                max(len(c.columns) for c in checked_systems.values()))


def _count_text(spec: SweepSpec) -> str:
    n_controllers = len(spec.base["controller"])
    return (f"{spec.n_grid_points:,} grid point{'s' * (spec.n_grid_points != 1)} x "
            f"{spec.n_draws:,} draw{'s' * (spec.n_draws != 1)} x {n_controllers} "
            f"controller{'s' * (n_controllers != 1)}")


def _check_count(spec: SweepSpec) -> None:
    """Refuse (SpecError) a sweep whose jobs and runs.csv table would not fit in memory: the
    runs are counted (``SweepSpec.n_runs``), never enumerated, so that a spec of 10^9 runs is
    refused at once instead of filling the memory."""
    n = spec.n_runs
    cells = 6 + 2 * len(spec.vary) + len(METRIC_COLUMNS)    # runs.csv's columns, with margin
    need = n * (JOB_BYTES + AXIS_BYTES * len(spec.vary) + CELL_BYTES * cells)
    avail = available_memory()
    if avail is not None and need > MEMORY_SHARE * avail:
        raise SpecError(f"the sweep has {n:,} runs ({_count_text(spec)}): their plan and table "
                        f"need {size_text(need)}, more than {MEMORY_SHARE:.0%} of the "
                        f"{size_text(avail)} available; lower samples or the grid")


def check_limits(p: Plan, tables: int = 1, keep_dir: Path | None = None) -> None:
    """Refuse (SpecError) before the first run a sweep whose every run is too large: its table
    (rows x ``p.run_columns`` float64, ``tables`` of them in memory at once: one per worker)
    beyond the memory, and with ``keep_dir`` (keep_runs) every run's result.csv beyond the
    free space of that folder's file system."""
    b = p.spec.base
    rows = RunOptions(b["stop_time"], b["step_size"], b["algorithm"], b["clock"], b["engine"],
                      b["isolation"]).n_rows
    try:
        check_table_fits(rows, p.run_columns, runs=tables)
    except ConfigurationError as exc:
        raise SpecError(f"every run of the sweep is too large: {exc}") from None
    if keep_dir is None:
        return
    need = p.spec.n_runs * rows * p.run_columns * CSV_CELL_BYTES
    where = Path(keep_dir).resolve()
    while not where.exists() and where != where.parent:
        where = where.parent
    free = shutil.disk_usage(where).free
    if need > free:
        raise SpecError(f"keep_runs (--keep-runs) would write {p.spec.n_runs:,} result.csv files "
                        f"of {rows:,} rows x {p.run_columns} columns: up to {size_text(need)}, "
                        f"more than the {size_text(free)} free in {where}; drop it or shorten "
                        f"the runs")
