"""Tuning (issue 24, docs/tuning.md): ``tune(spec, out, ...)`` searches a controller's
parameters with Optuna for the candidates that meet a spec's requirements and minimise its
objectives, each candidate run on the sweep's executors.

    result = cosim.tune("sweeps/tune_fixed.toml", out="results/tune_fixed", workers=2)
    result.best, result.pareto, result.trials            # dicts of trials.csv's rows

The spec (docs/tuning.md): ``trials``, ``seed``, ``batch`` (trials asked at once, default 1),
``[base]`` (a sweep's, one controller), ``[tune]`` (INSTANCE.VARIABLE = ``uniform(lo, hi)``,
``loguniform(lo, hi)``, ``int(lo, hi)`` or ``choice([...])``), ``[requirements]``
(cosim.sweeps.requirements), ``[objectives] minimize = [metric, ...]``, ``[scenarios] cases =
[1, 2]``, ``[vary]`` and ``[robust] samples``, ``aggregate``.

How a candidate is run and scored:

- its values join ``[base].set``; with ``cases`` the runs are a sweep's grid over
  ``disturbance.scenario`` (the case: what ``--case`` binds), with ``[vary]`` ``samples`` draws
  per case from the spec's seed (cosim.sweeps.spec: the same draws for every candidate);
- a metric (``name``: maximum over the joints, or ``name[j]``; cosim.sweeps.requirements) is
  aggregated over a case's samples by ``aggregate`` (``max``, ``mean`` or ``quantile(p)``, the
  inverted-CDF p-quantile, a sample value: ``quantile(0.9) <= b`` holds exactly when at least
  ceil(0.9 n) of the n samples are <= b), then its worst over the cases (the maximum; for a
  metric bounded by ``>=`` the minimum, and quantile(1 - p)). A not-settled settling time is
  +inf;
- the trial is feasible when every aggregated requirement holds (Optuna's constraints: the
  violations ``value - bound``); its objectives are minimised (one: TPE; several: NSGA-II, both
  with the constraints). A run that is not ok fails the trial (Optuna's FAIL, ``status``
  failed, the run's message): an infeasible trial, never a stopped tune.

Determinism: the sampler is made anew for each trial with the seed (spec seed, trial number), so
a trial's values depend on the seed and the trials before it only: the same spec gives the same
trials on every executor and worker count, and a resumed tune continues as if never stopped.

The folder ``out`` (locked for the tune, ``.cosim-tune.lock``): ``tune.json`` (the spec and its
hash: another spec is refused, the same resumes), ``study.journal`` (Optuna's JournalStorage:
every trial, its values and the sampler's attributes), ``trials.csv`` (rewritten from the study
after each trial), ``runs.csv`` (every run with its ``trial``, as a sweep's rows, appended and
fsync'ed), ``pareto.csv``, ``best.toml``, ``summary.md`` and the plots (cosim.sweeps.tune_report).
On resume the runs of unfinished trials are dropped from runs.csv and those trials run again
with their stored values.
"""

from __future__ import annotations

import ast
import contextlib
import csv
import hashlib
import io
import json
import math
import os
import sys
import warnings
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any, Mapping

import numpy as np

from ..engine.errors import ConfigurationError, Interrupted, OutputError
from ..engine.options import CALL_TIMEOUT_S, check_timeout
from ..engine.locking import folder_lock
from ..engine.progress import count_bar
from .executors import RunContext, available_cores
from .requirements import check as check_requirements, metric_value, parse_metric, \
    parse_requirements
from .spec import SpecError, SweepSpec, flatten_table, literal_value, load_spec, plan, read_toml
from .sweep import (check_executor, csv_cell, folder_record, stop_signals,
                    columns as sweep_columns, run_jobs)

__all__ = ["tune", "TuneSpec", "TuneResult", "Param", "load_tune_spec", "trial_columns"]

KEYS = ("trials", "seed", "batch", "base", "tune", "requirements", "objectives", "scenarios",
        "vary", "robust")
PARAM_KINDS = {"uniform": 2, "loguniform": 2, "int": 2, "choice": 1}
AGGREGATES = ("max", "mean", "quantile")
SCENARIO = "disturbance.scenario"


@dataclass(frozen=True)
class Param:
    """One ``[tune]`` entry: ``name`` (INSTANCE.VARIABLE), ``kind`` (PARAM_KINDS), ``args``."""

    name: str
    kind: str
    args: tuple

    @property
    def text(self) -> str:
        return f"{self.kind}({list(self.args[0])!r})" if self.kind == "choice" else \
            f"{self.kind}({', '.join(map(repr, self.args))})"

    def distribution(self):
        import optuna.distributions as d
        if self.kind == "choice":
            return d.CategoricalDistribution(list(self.args[0]))
        if self.kind == "int":
            return d.IntDistribution(int(self.args[0]), int(self.args[1]))
        return d.FloatDistribution(*self.args, log=self.kind == "loguniform")

    @classmethod
    def parse(cls, name: str, text: Any) -> "Param":
        where = f"[tune] {name}"
        call = None
        if isinstance(text, str):
            try:
                call = ast.parse(text.strip(), mode="eval").body
            except (SyntaxError, ValueError, RecursionError, MemoryError):
                pass
        if not isinstance(call, ast.Call) or not isinstance(call.func, ast.Name) or \
                call.keywords:
            raise SpecError(f"{where} = {text!r}: expected uniform(lo, hi), loguniform(lo, hi), "
                            f"int(lo, hi) or choice([...])")
        kind = call.func.id
        if kind not in PARAM_KINDS:
            raise SpecError(f"{where}: unknown range {kind!r} (expected one of "
                            f"{', '.join(PARAM_KINDS)})")
        try:
            args = [literal_value(a) for a in call.args]
        except ValueError as exc:
            raise SpecError(f"{where} = {text!r}: cannot read the arguments ({exc})") from None
        if len(args) != PARAM_KINDS[kind]:
            raise SpecError(f"{where}: {kind} takes {PARAM_KINDS[kind]} argument(s), got "
                            f"{len(args)}")
        if kind == "choice":
            if not isinstance(args[0], (list, tuple)) or not args[0] or not all(
                    isinstance(v, (int, float, str, bool)) for v in args[0]):
                raise SpecError(f"{where}: choice takes a non-empty list of numbers, strings "
                                f"or booleans")
            return cls(name, kind, (tuple(args[0]),))
        if not all(isinstance(a, (int, float)) and not isinstance(a, bool) and math.isfinite(a)
                   for a in args):
            raise SpecError(f"{where} = {text!r}: the bounds must be finite numbers")
        lo, hi = args
        if lo >= hi:
            raise SpecError(f"{where}: {kind}(lo, hi) needs lo < hi, got {lo!r}, {hi!r}")
        if kind == "loguniform" and lo <= 0:
            raise SpecError(f"{where}: loguniform(lo, hi) needs lo > 0, got {lo!r}")
        if kind == "int":
            if not all(isinstance(a, int) for a in args):
                raise SpecError(f"{where}: int(lo, hi) takes whole numbers, got {lo!r}, {hi!r}")
            return cls(name, kind, (lo, hi))
        return cls(name, kind, (float(lo), float(hi)))

    def midpoint(self) -> Any:
        if self.kind == "choice":
            return self.args[0][0]
        if self.kind == "int":
            return (self.args[0] + self.args[1]) // 2
        if self.kind == "loguniform":
            return math.sqrt(self.args[0] * self.args[1])
        return 0.5 * (self.args[0] + self.args[1])


@dataclass(frozen=True)
class Metric:
    """A metric of the tune (an objective or a requirement): as written, its name and joint,
    and whether a larger value is worse (False for a metric bounded by ``>=``)."""

    text: str
    name: str
    joint: int | None
    higher_is_worse: bool = True


@dataclass(frozen=True)
class TuneSpec:
    """A parsed tune spec (module docstring); ``sweep`` is the sweep spec of one candidate
    (without the candidate's values), ``metrics`` the objectives' and requirements' metrics,
    objectives first."""

    trials: int
    seed: int
    batch: int
    params: tuple
    requirements: tuple
    objectives: tuple
    metrics: tuple
    aggregate: tuple
    sweep: SweepSpec
    cases: tuple | None
    raw: Mapping = field(default_factory=dict)

    def candidate(self, values: Mapping) -> SweepSpec:
        """The sweep spec that runs the candidate ``values`` ({param name: value})."""
        return replace(self.sweep, set={**self.sweep.set, **values})

    def canonical(self) -> dict:
        return {"trials": self.trials, "seed": self.seed, "batch": self.batch,
                "tune": {p.name: p.text for p in self.params},
                "requirements": {r.metric: f"{r.op} {r.bound!r}" for r in self.requirements},
                "objectives": [m.text for m in self.objectives],
                "aggregate": list(self.aggregate), "cases": self.cases,
                "sweep": self.sweep.canonical()}

    @property
    def hash(self) -> str:
        """sha256 of what decides the trials (``trials`` left out: a tune continued with more
        trials is the same tune)."""
        doc = {k: v for k, v in self.canonical().items() if k != "trials"}
        return hashlib.sha256(json.dumps(doc, sort_keys=True, default=str).encode()).hexdigest()


def _aggregate(text: Any) -> tuple:
    if text in ("max", "mean"):
        return (text,)
    try:
        call = ast.parse(str(text), mode="eval").body
        ok = isinstance(call, ast.Call) and getattr(call.func, "id", None) == "quantile" and \
            len(call.args) == 1 and not call.keywords
        p = float(ast.literal_eval(call.args[0])) if ok else math.nan
    except (SyntaxError, ValueError, TypeError):
        p = math.nan
    if not 0.0 <= p <= 1.0:
        raise SpecError(f"[robust] aggregate = {text!r}: expected \"max\", \"mean\" or "
                        f"\"quantile(p)\" with 0 <= p <= 1")
    return ("quantile", p)


def load_tune_spec(source: str | os.PathLike | Mapping, trials: int | None = None,
                   seed: int | None = None) -> TuneSpec:
    """Parse a tune spec (a TOML file or its dict); ``trials``/``seed`` replace the file's.
    Every problem is a SpecError with one line naming it."""
    data, root = read_toml(source, "the tune spec")
    if unknown := sorted(set(data) - set(KEYS)):
        raise SpecError(f"unknown key {unknown[0]!r} in the tune spec (expected "
                        f"{', '.join(KEYS)})")
    trials = data.get("trials") if trials is None else trials
    seed = data.get("seed", 0) if seed is None else seed
    batch = data.get("batch", 1)
    for key, value, low in (("trials", trials, 1), ("seed", seed, 0), ("batch", batch, 1)):
        if isinstance(value, bool) or not isinstance(value, int) or value < low:
            raise SpecError(f"{key} = {value!r}: must be a whole number >= {low}")
    tables = {k: data.get(k, {}) for k in ("tune", "objectives", "scenarios", "vary", "robust")}
    if bad := [k for k, t in tables.items() if not isinstance(t, Mapping)]:
        raise SpecError(f"{bad[0]} must be a table ([{bad[0]}])")
    params = tuple(Param.parse(n, t) for n, t in flatten_table(tables["tune"]).items())
    if not params:
        raise SpecError("[tune] is missing or empty: name the variables to tune, e.g. "
                        "\"controller.c1_nominal\" = \"uniform(2, 20)\"")
    try:
        requirements = parse_requirements(data.get("requirements", {}))
    except ConfigurationError as exc:
        raise SpecError(str(exc)) from None
    objectives_in = tables["objectives"]
    if unknown := sorted(set(objectives_in) - {"minimize"}):
        raise SpecError(f"unknown key {unknown[0]!r} in [objectives] (expected minimize)")
    names = objectives_in.get("minimize", [])
    names = [names] if isinstance(names, str) else names
    if not isinstance(names, list) or not names or len(set(map(str, names))) < len(names):
        raise SpecError("[objectives] minimize must list one metric or more, each once, e.g. "
                        "minimize = [\"settling_time\"]")
    try:
        objectives = tuple(Metric(str(n), *parse_metric(n, "[objectives] minimize"))
                           for n in names)
    except ConfigurationError as exc:
        raise SpecError(str(exc)) from None
    metrics = list(objectives)
    for r in requirements:
        if r.metric in {m.text for m in objectives}:
            if r.op == ">=":
                raise SpecError(f"[requirements] {r.metric}: an objective (minimised) cannot "
                                f"also be bounded from below")
            continue
        if r.metric not in {m.text for m in metrics}:
            metrics.append(Metric(r.metric, r.name, r.joint, r.op == "<="))
    scenarios = tables["scenarios"]
    if unknown := sorted(set(scenarios) - {"cases"}):
        raise SpecError(f"unknown key {unknown[0]!r} in [scenarios] (expected cases)")
    cases = scenarios.get("cases")
    if cases is not None:
        if not isinstance(cases, list) or not cases or any(
                isinstance(c, bool) or c not in (1, 2) for c in cases) or len(set(cases)) < \
                len(cases):
            raise SpecError(f"[scenarios] cases = {cases!r}: expected a list of distinct cases "
                            f"1, 2")
        cases = tuple(cases)
    robust = tables["robust"]
    if unknown := sorted(set(robust) - {"samples", "aggregate"}):
        raise SpecError(f"unknown key {unknown[0]!r} in [robust] (expected samples, aggregate)")
    vary = flatten_table(tables["vary"])
    if vary and "samples" not in robust:
        raise SpecError("[robust] samples is missing: [vary] needs a number of draws per "
                        "candidate")
    if robust and not vary:
        raise SpecError("[robust] without [vary]: nothing to draw")
    aggregate = _aggregate(robust.get("aggregate", "max"))
    if SCENARIO in vary or (cases and SCENARIO in {p.name for p in params}):
        raise SpecError(f"{SCENARIO} is the case: give [scenarios] cases instead")
    if clash := sorted({p.name for p in params} & set(vary)):
        raise SpecError(f"{clash[0]} is both tuned ([tune]) and varied ([vary])")
    sweep_doc = {"seed": seed, "base": data.get("base", {}),
                 "vary": {**({SCENARIO: f"grid({list(cases)!r})"} if cases else {}), **vary}}
    if vary:
        sweep_doc["samples"] = robust["samples"]
    sweep = load_spec(sweep_doc)
    sweep = replace(sweep, root=root)
    if len(sweep.base["controller"]) != 1:
        raise SpecError("[base] controller: a tune takes one controller")
    if clash := sorted({p.name for p in params} & set(sweep.set)):
        raise SpecError(f"{clash[0]} is both tuned ([tune]) and set ([base] set)")
    return TuneSpec(trials, seed, batch, params, requirements, objectives, tuple(metrics),
                    aggregate, sweep, cases, data)


# --- scoring a candidate ---------------------------------------------------------------------
def aggregate(values: list, how: tuple, higher_is_worse: bool = True) -> float:
    """One case's aggregate of a metric's values over its samples (module docstring)."""
    x = np.asarray(values, dtype=float)
    if how[0] == "max":
        return float(x.max() if higher_is_worse else x.min())
    if how[0] == "mean":
        return float(x.mean())
    p = how[1] if higher_is_worse else 1.0 - how[1]
    return float(np.quantile(x, p, method="inverted_cdf"))


def score(spec: TuneSpec, rows: list, n_draws: int) -> dict:
    """{"status", "message", metric text: aggregated value, "feasible", "failed",
    "violations"} of a candidate's run rows (every job of its plan)."""
    bad = [r for r in rows if r.get("status") != "ok"]
    if bad:
        r = min(bad, key=lambda r: r["run"])
        return {"status": "failed", "feasible": False, "violations": None,
                "failed": "a run did not finish",
                "message": f"run {r['run']} ({r['status']}): {r.get('message', '')}"}
    by_case: dict = {}
    for r in rows:
        by_case.setdefault(r["run"] // n_draws, []).append(r)
    out = {"status": "ok", "message": ""}
    for m in spec.metrics:
        per_case = []
        for case_rows in by_case.values():
            values = [metric_value(r, m.name, m.joint) for r in case_rows]
            if any(v is None for v in values):
                per_case = None
                break
            per_case.append(aggregate(values, spec.aggregate, m.higher_is_worse))
        out[m.text] = None if per_case is None else \
            (max(per_case) if m.higher_is_worse else min(per_case))
    violations = {r.text: r.violation(out[r.metric]) for r in spec.requirements}
    missed = [f"{t} ({_num(out[r.metric])})" for r, (t, v) in
              zip(spec.requirements, violations.items()) if not v <= 0]
    out.update(feasible=not missed, failed="; ".join(missed), violations=violations)
    return out


def _num(value) -> str:
    return "missing" if value is None else repr(value)


# --- the output folder -----------------------------------------------------------------------
def trial_columns(spec: TuneSpec) -> tuple:
    """trials.csv's header."""
    return ("trial", *(p.name for p in spec.params), *(m.text for m in spec.metrics),
            "feasible", "failed", "status", "message")


def _write_csv(path: Path, header, rows) -> None:
    """Write a whole CSV at once (a temporary file put in place: never half-written)."""
    buf = io.StringIO()
    w = csv.writer(buf, lineterminator="\n")
    w.writerow(header)
    w.writerows([csv_cell(r.get(c)) for c in header] for r in rows)
    tmp = path.with_name(path.name + ".tmp")
    try:
        tmp.write_text(buf.getvalue(), encoding="utf-8")
        os.replace(tmp, path)
    except OSError as exc:
        raise OutputError(f"writing {path} failed ({exc.strerror or exc})") from None


class _Runs:
    """runs.csv: appended row by row with one write and fsync (as a sweep's)."""

    def __init__(self, path: Path, header: tuple, keep_trials: set | None):
        self.path, self.header = path, header
        if path.exists() and keep_trials is not None:     # resume: finished trials' runs only
            with open(path, newline="", encoding="utf-8") as f:
                lines = [r for r in csv.reader(f)]
            if lines and tuple(lines[0]) != header:
                raise SpecError(f"{path} has other columns than this tune writes: give "
                                f"another --out")
            kept = [r for r in lines[1:] if len(r) == len(header) and r[0].isdigit()
                    and int(r[0]) in keep_trials]
            buf = io.StringIO()
            csv.writer(buf, lineterminator="\n").writerows([list(header), *kept])
            tmp = path.with_name(path.name + ".tmp")
            tmp.write_text(buf.getvalue(), encoding="utf-8")
            os.replace(tmp, path)
        self.fd = os.open(path, os.O_WRONLY | os.O_APPEND | os.O_CREAT, 0o644)
        if os.fstat(self.fd).st_size == 0:
            self._write(header)

    def _write(self, cells) -> None:
        buf = io.StringIO()
        csv.writer(buf, lineterminator="\n").writerow(cells)
        try:
            os.write(self.fd, buf.getvalue().encode())
            os.fsync(self.fd)
        except OSError as exc:
            raise OutputError(f"writing {self.path} failed ({exc.strerror or exc})") from None

    def append(self, row: Mapping) -> None:
        self._write([csv_cell(row.get(c)) for c in self.header])

    def close(self) -> None:
        os.close(self.fd)


@dataclass
class TuneResult:
    """A tune's outcome: ``trials`` (trials.csv's rows as dicts, in trial order), ``pareto``
    (the feasible non-dominated ones), ``best`` (the chosen trial or None without a feasible
    one) and the folder ``out`` (None without one)."""

    trials: list
    pareto: list
    best: dict | None
    out: Path | None
    spec: TuneSpec = field(repr=False, default=None)


def _sampler(spec: TuneSpec, number: int):
    """The sampler of trial ``number``: its seed from (spec seed, number) (module docstring)."""
    import optuna
    seed = int(np.random.SeedSequence([spec.seed, number]).generate_state(1)[0])
    if len(spec.objectives) == 1:
        return optuna.samplers.TPESampler(seed=seed)
    return optuna.samplers.NSGAIISampler(seed=seed, population_size=max(4, min(
        50, spec.trials // 5)))


def _rows_of(study, spec: TuneSpec) -> list:
    """trials.csv's rows from the study's finished trials, in trial order."""
    import optuna
    out = []
    for t in study.get_trials(deepcopy=False):
        if t.state not in (optuna.trial.TrialState.COMPLETE, optuna.trial.TrialState.FAIL):
            continue
        out.append({"trial": t.number, **t.params, **t.user_attrs.get("row", {})})
    return out


def dominates(a, b) -> bool:
    return all(x <= y for x, y in zip(a, b)) and any(x < y for x, y in zip(a, b))


def pareto_front(rows: list, spec: TuneSpec) -> list:
    """The feasible rows whose objectives no other feasible row dominates (minimised); with
    one objective, the rows of the smallest value."""
    feasible = [r for r in rows if r.get("feasible") is True]
    keys = [m.text for m in spec.objectives]
    vals = {r["trial"]: [r[k] for k in keys] for r in feasible}
    return [r for r in feasible if not any(dominates(vals[o["trial"]], vals[r["trial"]])
                                           for o in feasible)]


def choose(front: list, spec: TuneSpec) -> dict | None:
    """The chosen trial: one objective, the best (the first of ties); several, the knee: the
    front's point nearest the ideal point once each objective is scaled to [0, 1] over the
    front (ties: the first trial)."""
    if not front:
        return None
    keys = [m.text for m in spec.objectives]
    x = np.array([[r[k] for k in keys] for r in front], dtype=float)
    if len(keys) == 1:
        return front[int(np.argmin(x[:, 0]))]
    lo, hi = x.min(axis=0), x.max(axis=0)
    scaled = (x - lo) / np.where(hi > lo, hi - lo, 1.0)
    return front[int(np.argmin(np.sqrt((scaled ** 2).sum(axis=1))))]


def _toml_value(value: Any) -> str:
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, (int, np.integer)):
        return str(int(value))
    if isinstance(value, (float, np.floating)):
        return repr(float(value))
    return json.dumps(str(value))


def best_toml(spec: TuneSpec, trial: Mapping, out: Path | None) -> str:
    """A sweep spec that reruns ``trial``'s very runs: ``[base]`` with the trial's values in
    ``set``, the cases as a ``disturbance.scenario`` grid, the ``[vary]`` axes with the tune's
    ``samples`` and ``seed`` (the same draws), and the ``[requirements]``."""
    b = spec.sweep.base
    keys = ("case", "stop_time", "step_size", "algorithm", "clock", "engine", "isolation")
    lines = [f"# The chosen trial {trial['trial']} of the tune"
             + (f" in {out}" if out is not None else "") + " (cosim.sweeps.tune):",
             "# " + ", ".join(f"{m.text} = {_num(trial.get(m.text))}" for m in spec.metrics),
             "# python -m cosim sweep on this file reruns its runs; change [vary] (or seed) for "
             "a robustness check.",
             ""]
    if spec.sweep.random_axes:
        lines += [f"samples = {spec.sweep.samples}", f"seed = {spec.sweep.seed}", ""]
    lines += ["[base]", f"controller = {_toml_value(b['controller'][0])}"]
    lines += [f"{k} = {_toml_value(b[k])}" for k in keys if b.get(k) is not None]
    values = {**spec.sweep.set, **{p.name: trial[p.name] for p in spec.params}}
    lines.append("set = { " + ", ".join(f"{json.dumps(k)} = {_toml_value(v)}"
                                        for k, v in values.items()) + " }")
    if spec.sweep.vary:         # the tune's cases and samples: the trial's very runs
        lines += ["", "[vary]  # the tune's cases and [vary]"]
        lines += [f"{json.dumps(a.name)} = {json.dumps(a.text)}" for a in spec.sweep.vary]
    if spec.requirements:
        lines += ["", "[requirements]"] + [f"{json.dumps(r.metric)} = \"{r.op} {r.bound!r}\""
                                           for r in spec.requirements]
    return "\n".join(lines) + "\n"


# --- the tune --------------------------------------------------------------------------------
def tune(spec: str | os.PathLike | Mapping | TuneSpec, out: str | os.PathLike | None = None,
         executor: str = "processes", workers: int | None = None,
         scheduler: str | None = None, trials: int | None = None, seed: int | None = None,
         fmu_dir: str | os.PathLike | None = None, quiet: bool = True,
         report: bool = True, call_timeout: float | None = CALL_TIMEOUT_S,
         max_wall: float | None = None) -> TuneResult:
    """Tune the controller of ``spec`` (a TOML file, its dict, or a TuneSpec) and return the
    trials (module docstring). ``out``: the folder of trials.csv and the rest (None: no files,
    no resume); ``executor``, ``workers``, ``scheduler``, ``fmu_dir``, ``quiet`` as
    cosim.sweep's; ``trials``/``seed`` replace the spec's (more trials continue a finished
    tune). ``report`` writes summary.md and the plots. ``call_timeout``/``max_wall`` [s]
    bound each run as in cosim.run (a run past them makes its trial infeasible). Raises SpecError for a bad spec or
    option before any run, Interrupted on SIGINT/SIGTERM (the finished trials are kept: the
    same call resumes), OutputError when the files cannot be written."""
    import importlib.util
    if importlib.util.find_spec("optuna") is None:
        raise SpecError("tune needs the optuna package: pip install 'dualarm-fnn-bsmc[tune]'")
    import optuna

    check_executor(executor, workers, scheduler)
    if isinstance(spec, TuneSpec):
        if trials is not None or seed is not None:
            spec = replace(spec, trials=spec.trials if trials is None else trials,
                           seed=spec.seed if seed is None else seed,
                           sweep=replace(spec.sweep, seed=spec.seed if seed is None else seed))
    else:
        spec = load_tune_spec(spec, trials, seed)
    probe = plan(spec.candidate({p.name: p.midpoint() for p in spec.params}), fmu_dir)
    b = spec.sweep.base
    ctx = RunContext(case=b["case"], stop_time=b["stop_time"], step_size=b["step_size"],
                     algorithm=b["algorithm"], clock=b["clock"], engine=b["engine"],
                     isolation=b["isolation"], keep=False, fmu_dir=str(probe.fmu_dir),
                     call_timeout=check_timeout("call_timeout", call_timeout),
                     max_wall=check_timeout("max_wall", max_wall))
    run_header = ("trial", *sweep_columns(replace(probe, spec=replace(
        probe.spec, requirements=spec.requirements))))
    header = trial_columns(spec)
    out = None if out is None else Path(out)
    optuna.logging.set_verbosity(optuna.logging.WARNING)
    directions = ["minimize"] * len(spec.objectives)
    with stop_signals(), contextlib.ExitStack() as stack:
        if out is None:
            study, runs = optuna.create_study(directions=directions), None
        else:
            try:
                stack.enter_context(folder_lock(out, ".cosim-tune.lock", "tune folder", "tune"))
            except ConfigurationError as exc:
                raise SpecError(str(exc)) from None
            study, runs = _open(out, spec, directions, run_header)
            stack.callback(runs.close)
        pending = [t for t in study.get_trials(deepcopy=False)
                   if t.state == optuna.trial.TrialState.RUNNING]
        finished = len(study.get_trials(deepcopy=False)) - len(pending)
        if finished and not quiet:
            sys.stderr.write(f"resuming {out}: {finished} of {spec.trials} trials done\n")
        todo = max(spec.trials - finished, 0)
        bar = stack.enter_context(count_bar(todo, "trial", "tune", quiet or not todo))
        while True:         # SIGINT/SIGTERM: Interrupted; the finished trials are kept
            n_done = sum(t.state != optuna.trial.TrialState.RUNNING
                         for t in study.get_trials(deepcopy=False))
            batch = [(t.number, dict(t.params)) for t in pending]
            pending = []
            while len(batch) < spec.batch and n_done + len(batch) < spec.trials:
                number = len(study.get_trials(deepcopy=False))
                study.sampler = _sampler(spec, number)
                with warnings.catch_warnings():
                    warnings.simplefilter("ignore")
                    trial = study.ask({p.name: p.distribution() for p in spec.params})
                batch.append((trial.number, dict(trial.params)))
            if not batch:
                break
            _run_batch(spec, study, batch, ctx, executor, workers, scheduler, fmu_dir, runs)
            bar.update(len(batch))
            if out is not None:
                _write_csv(out / "trials.csv", header, _rows_of(study, spec))
    rows = _rows_of(study, spec)
    front = pareto_front(rows, spec)
    best = choose(front, spec)
    if out is not None:
        _write_csv(out / "trials.csv", header, rows)
        _write_csv(out / "pareto.csv", header, front)
        best_path = out / "best.toml"
        if best is not None:
            best_path.write_text(best_toml(spec, best, out), encoding="utf-8")
        elif best_path.exists():
            best_path.unlink()
        if report:
            from .tune_report import write_tune_report
            write_tune_report(out, spec, study, rows, front, best)
    return TuneResult(rows, front, best, out, spec)


def _open(out: Path, spec: TuneSpec, directions: list, run_header: tuple):
    """The study of ``out`` (created, or loaded to resume) and its runs.csv."""
    import optuna
    from optuna.storages import JournalStorage
    from optuna.storages.journal import JournalFileBackend

    meta = out / "tune.json"
    doc = {"hash": spec.hash, "spec": spec.canonical()}
    if meta.exists():
        folder_record(meta, spec.hash, "tune")
    elif any((out / n).exists() for n in ("study.journal", "trials.csv", "runs.csv")):
        raise SpecError(f"{out} holds files of a tune without tune.json: give another --out")
    meta.write_text(json.dumps(doc, indent=2, default=str) + "\n")
    storage = JournalStorage(JournalFileBackend(str(out / "study.journal")))
    study = optuna.create_study(study_name="tune", storage=storage, directions=directions,
                                load_if_exists=True)
    done = {t.number for t in study.get_trials(deepcopy=False)
            if t.state != optuna.trial.TrialState.RUNNING}
    return study, _Runs(out / "runs.csv", run_header, done)


def _key(values: Mapping) -> str:
    return json.dumps(sorted(values.items()), default=repr)


def _run_batch(spec, study, batch, ctx, executor, workers, scheduler, fmu_dir, runs) -> None:
    """Run every job of the trials in ``batch`` [(number, values)] on the executor and tell
    the study each trial's outcome, in trial order."""
    import optuna
    seen = {_key(t.params): t for t in study.get_trials(deepcopy=False)
            if t.state == optuna.trial.TrialState.COMPLETE and "row" in t.user_attrs}
    repeats = [(n, seen[_key(v)]) for n, v in batch if _key(v) in seen]
    for n, earlier in repeats:          # the same values give the same runs, bit for bit
        trial = optuna.trial.Trial(study, study.get_trials(deepcopy=False)[n]._trial_id)
        trial.set_user_attr("row", {**earlier.user_attrs["row"],
                                    "message": f"same values as trial {earlier.number}: its "
                                               f"runs, not run again"})
        for text in (r.text for r in spec.requirements):
            trial.set_constraint(text, earlier.constraints[text])
        study.tell(trial, list(earlier.values))
    batch = [(n, v) for n, v in batch if n not in {m for m, _ in repeats}]
    if not batch:
        return
    plans = {n: plan(spec.candidate(values), fmu_dir) for n, values in batch}
    jobs, owner = [], {}
    for n, _ in batch:
        for job in plans[n].jobs:
            owner[len(jobs)] = (n, job.run)
            jobs.append(replace(job, run=len(jobs)))    # unique in the batch
    rows: dict = {n: [] for n, _ in batch}
    interrupted = []

    def on_row(row: dict) -> None:
        if "_interrupted" in row:
            interrupted.append(row["_interrupted"])
            return
        n, run = owner[row["run"]]
        row = {**row, "run": run, "trial": n}
        if spec.requirements:
            row.update(check_requirements(spec.requirements, row))
        rows[n].append(row)
        if runs is not None:
            runs.append(row)

    n_workers = min(workers or available_cores(), len(jobs))
    any_plan = next(iter(plans.values()))
    run_jobs(executor, jobs, ctx, n_workers, scheduler, on_row, any_plan.fmu_files,
             any_plan.controllers)
    if interrupted:
        raise Interrupted(interrupted[0], None)
    n_draws = spec.sweep.n_draws
    for n, values in batch:
        result = score(spec, sorted(rows[n], key=lambda r: r["run"]), n_draws)
        row = {"feasible": result["feasible"], "failed": result["failed"],
               "status": result["status"], "message": result["message"],
               **{m.text: result.get(m.text) for m in spec.metrics}}
        trial = optuna.trial.Trial(study, study.get_trials(deepcopy=False)[n]._trial_id)
        trial.set_user_attr("row", row)
        if result["status"] != "ok":
            study.tell(trial, state=optuna.trial.TrialState.FAIL)
            continue
        for text, v in result["violations"].items():
            trial.set_constraint(text, v if math.isfinite(v) else 1e300)
        values = [result[m.text] for m in spec.objectives]
        study.tell(trial, [v if v is not None else math.inf for v in values])
