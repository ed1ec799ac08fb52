"""A tune's summary.md and plots (cosim.sweeps.tune, docs/tuning.md).

``write_tune_report(out, spec, study, rows, front, best)`` writes ``summary.md`` (trials per
status, feasible count, the chosen trial, the front, the parameter importances),
``tune_history.png`` (each objective against the trial number: feasible trials filled,
infeasible ones open and grey, the best feasible value so far as a line),
``tune_pareto.png`` (several objectives: the first two against each other, infeasible trials
shaded grey, the front joined) and ``tune_importance.png`` (optuna.importance's
PedAnovaImportanceEvaluator per objective, over the complete trials: it needs no scikit-learn,
which Optuna's default fANOVA does, and no plotly; drawn with matplotlib).
"""

from __future__ import annotations

import math
import warnings
from pathlib import Path

import numpy as np
from matplotlib import rc_context
from matplotlib.figure import Figure

from ..robot.report import fmt
from .report import _STYLE, _table

__all__ = ["write_tune_report", "importances"]


def _show(v) -> str:
    if v is None or (isinstance(v, float) and math.isnan(v)):
        return "—"
    if isinstance(v, float):
        return "inf" if v == math.inf else fmt(v, 4)
    return str(v)


def importances(study, spec) -> dict:
    """{objective text: {param: importance}} (PedAnova; {} when too few complete trials)."""
    import optuna
    out = {}
    complete = [t for t in study.get_trials(deepcopy=False)
                if t.state == optuna.trial.TrialState.COMPLETE
                and all(math.isfinite(v) for v in t.values)]
    if len(complete) < 4 or len(spec.params) < 1:
        return out
    for i, m in enumerate(spec.objectives):
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            try:
                out[m.text] = optuna.importance.get_param_importances(
                    study, evaluator=optuna.importance.PedAnovaImportanceEvaluator(),
                    target=lambda t, i=i: t.values[i] if math.isfinite(t.values[i]) else 1e300)
            except (ValueError, RuntimeError) as exc:
                out[m.text] = str(exc)
    return out


def summary_text(out: Path, spec, rows, front, best, imp) -> str:
    n_ok = sum(r.get("status") == "ok" for r in rows)
    n_feasible = sum(r.get("feasible") is True for r in rows)
    names = [p.name for p in spec.params]
    metrics = [m.text for m in spec.metrics]
    agg = spec.aggregate[0] if len(spec.aggregate) == 1 else f"quantile({spec.aggregate[1]})"
    lines = [f"# Tune summary: {out.name}", "",
             f"{len(rows)} trials ({n_ok} with every run ok, {n_feasible} feasible); "
             f"{'TPE' if len(spec.objectives) == 1 else 'NSGA-II'} (Optuna), seed {spec.seed}; "
             f"controller {spec.sweep.base['controller'][0]}, stop time "
             f"{spec.sweep.base['stop_time']} s; cases "
             f"{', '.join(map(str, spec.cases or (spec.sweep.base['case'],)))}"
             + (f"; {spec.sweep.samples} samples of [vary] per case, aggregated by {agg}"
                if spec.sweep.random_axes else "") + ".", "",
             "Minimised: " + ", ".join(f"`{m.text}`" for m in spec.objectives) + ". Required: "
             + (", ".join(f"`{r.text}`" for r in spec.requirements) or "nothing") + ". A "
             "metric is its worst over the cases (per-joint metrics: the maximum over the "
             "joints, unless a joint is named).", ""]
    head = ["trial", *names, *metrics]
    lines += ["## The chosen trial", ""]
    if best is None:
        lines += ["No feasible trial: no best.toml. The trials that came nearest are in "
                  "trials.csv (column failed: the requirements missed, with the values).", ""]
    else:
        lines += [("The best feasible trial" if len(spec.objectives) == 1 else
                   "The knee of the front (nearest the ideal point, objectives scaled to "
                   "[0, 1] over the front)") + f": trial {best['trial']}; best.toml reruns it.",
                  ""] + _table(head, [[_show(best.get(c)) for c in head]])
    lines += [f"## Feasible non-dominated trials ({len(front)}, pareto.csv)", ""]
    lines += _table(head, [[_show(r.get(c)) for c in head] for r in front]) if front else \
        ["None.", ""]
    ranked = sorted(rows, key=lambda r: (not r.get("feasible"), r["trial"]))
    lines += ["## Parameter importance (PedAnova, optuna.importance)", ""]
    if not imp:
        lines += ["Too few complete trials.", ""]
    for k, v in imp.items():
        lines += [f"- `{k}`: " + (v if isinstance(v, str) else ", ".join(
            f"{p} {x:.2f}" for p, x in v.items()))]
    lines += ["", "## Trials that failed a run", ""]
    bad = [r for r in ranked if r.get("status") != "ok"]
    lines += _table(["trial", "message"], [[r["trial"], r.get("message", "")[:160]]
                                           for r in bad]) if bad else ["None.", ""]
    return "\n".join(lines)


def _history(path: Path, spec, rows) -> Path:
    k = len(spec.objectives)
    fig = Figure(figsize=(7.5, 2.6 * k + 0.8))
    axes = fig.subplots(k, 1, squeeze=False)[:, 0]
    for ax, m in zip(axes, spec.objectives):
        feas = [(r["trial"], r[m.text]) for r in rows if r.get("feasible") is True]
        infe = [(r["trial"], r[m.text]) for r in rows if r.get("feasible") is not True
                and r.get(m.text) is not None and math.isfinite(r[m.text])]
        if infe:
            ax.plot(*zip(*infe), "o", mfc="none", color="0.6", ms=4, label="infeasible")
        if feas:
            ax.plot(*zip(*feas), "o", color="tab:blue", ms=4, label="feasible")
            t, v = zip(*feas)
            ax.step(t, np.minimum.accumulate(v), where="post", color="tab:red", lw=1.2,
                    label="best feasible so far")
        ax.set(xlabel="trial", ylabel=m.text)
        if feas or infe:
            ax.legend(loc="upper right", fontsize=7)
    fig.suptitle(f"Objective history · {path.parent.name}")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    return path


def _pareto(path: Path, spec, rows, front) -> Path | None:
    if len(spec.objectives) < 2:
        return None
    a, b = spec.objectives[0].text, spec.objectives[1].text
    fig = Figure(figsize=(6.5, 5))
    ax = fig.subplots()
    pts = [(r[a], r[b]) for r in rows if r.get("feasible") is not True and None not in
           (r.get(a), r.get(b)) and math.isfinite(r[a]) and math.isfinite(r[b])]
    if pts:
        ax.scatter(*zip(*pts), s=14, color="0.75", label="infeasible")
    ok = [(r[a], r[b]) for r in rows if r.get("feasible") is True]
    if ok:
        ax.scatter(*zip(*ok), s=16, color="tab:blue", label="feasible")
    if front:
        f = sorted((r[a], r[b]) for r in front)
        ax.plot(*zip(*f), "-o", color="tab:red", ms=5, label="front (feasible, non-dominated)")
    ax.set(xlabel=a, ylabel=b, title=f"Pareto front · {path.parent.name}")
    ax.legend(fontsize=7)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    return path


def _importance(path: Path, spec, imp) -> Path | None:
    done = {k: v for k, v in imp.items() if isinstance(v, dict) and v}
    if not done:
        return None
    fig = Figure(figsize=(6.5, 1.0 + 0.5 * len(spec.params) * len(done)))
    axes = fig.subplots(len(done), 1, squeeze=False)[:, 0]
    for ax, (k, v) in zip(axes, done.items()):
        names = list(v)[::-1]
        ax.barh(names, [v[n] for n in names], color="tab:blue")
        ax.set(title=f"importance for {k} (PedAnova)", xlim=(0, 1))
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    return path


def write_tune_report(out: Path, spec, study, rows, front, best) -> list:
    """Write summary.md and the plots into ``out``; return the paths written."""
    imp = importances(study, spec)
    (summary := out / "summary.md").write_text(summary_text(out, spec, rows, front, best, imp),
                                               encoding="utf-8")
    paths = [summary]
    if rows:
        with rc_context(_STYLE):
            paths += [_history(out / "tune_history.png", spec, rows),
                      _pareto(out / "tune_pareto.png", spec, rows, front),
                      _importance(out / "tune_importance.png", spec, imp)]
    return [p for p in paths if p is not None]
