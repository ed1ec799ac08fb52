"""A parameter sweep's summary.md and figures, from its runs.csv and sweep.json.

``write_sweep_report(source, out_dir)`` writes ``summary.md`` (runs per status and controller;
median, 95th percentile and worst of carry max |e|, carry RMSE, settling time and peak |tau|,
per joint and over the joints, of each controller's ok runs and, with two controllers or more,
of the samples where all are ok; each controller's five worst runs; the unfinished runs),
``sweep_distributions.png`` (ECDFs), ``sweep_sensitivity.png`` (``_2``, ...: the metrics against
each varied variable, with Spearman's rho) and, with two grid axes or more, sweep_heatmap.png.
Varied variables: the keys of ``spec["vary"]`` (``grid(...)``: a grid axis), else the columns
between ``controller`` and ``status``; controllers in sweep.json's order, others sorted. Figures
show maxima over the joints and ok runs; an empty settling time of an ok run (not settled at
the grasp) counts as infinite. Percentiles are numpy's (linear).
"""

from __future__ import annotations

import csv
import json
import math
from pathlib import Path

import numpy as np
from matplotlib import rc_context
from matplotlib.colors import LogNorm, Normalize
from matplotlib.figure import Figure
from matplotlib.ticker import FuncFormatter, LogLocator, NullFormatter
from scipy.stats import spearmanr
from tabulate import tabulate

from ..robot.report import fmt

#: (runs.csv base name, label, unit) of the key metrics, per joint as ``name[j]``.
KEY_METRICS = (("max_abs_error_carry", "carry max |e|", "rad"),
               ("rmse_carry", "carry RMSE", "rad"), ("settling_time", "settling time", "s"),
               ("peak_torque", "peak |tau|", "N m"))
#: The metrics of the sensitivity figures; the first orders the variables.
FIGURE_METRICS = ("max_abs_error_carry", "settling_time", "peak_torque")
STATUSES = ("ok", "failed", "rejected", "crashed", "timeout")  # cosim.sweeps.executors's
VARS_PER_FIGURE, N_WORST, N_UNFINISHED = 6, 5, 20
_COLOURS = ("tab:blue", "tab:red", "tab:green", "tab:purple", "tab:brown", "tab:orange") * 9
_DPI = 110
_STYLE = {"font.size": 8, "axes.titlesize": 9, "axes.labelsize": 8, "xtick.labelsize": 7,
          "ytick.labelsize": 7, "legend.fontsize": 8, "figure.titlesize": 10,
          "axes.grid": True, "grid.alpha": 0.3}
_LABEL = {name: f"{label} [{unit}]" for name, label, unit in KEY_METRICS}


# --- reading ---------------------------------------------------------------------------------
def _number(text):
    """A CSV cell as a float; None when empty, not a number or nan."""
    try:
        return None if math.isnan(value := float(text)) else value
    except (TypeError, ValueError):
        return None


class Sweep:
    """runs.csv's rows (dicts of str), their metrics per joint (``joint[id(row)][name]``, an
    empty settling time as inf) and maxima over the joints (``worst[id(row)][name]``)."""

    def __init__(self, csv_path: Path, spec: dict | None) -> None:
        self.name = csv_path.parent.name or "sweep"
        with open(csv_path, newline="", encoding="utf-8") as f:
            reader = csv.DictReader(f)
            self.columns, self.rows = list(reader.fieldnames or []), list(reader)
        self.spec = spec or {}
        vary, cols = self.spec.get("vary"), self.columns
        if not isinstance(vary, dict):      # no sweep.json: the columns between these two
            vary = dict.fromkeys(cols[cols.index("controller") + 1:cols.index("status")]
                                 if {"controller", "status"} <= set(cols) else [], "")
        self.varied = [v for v in vary if v in cols]
        self.distribution = {v: str(vary.get(v, "")) for v in self.varied}
        self.grid_axes = [v for v in self.varied
                          if self.distribution[v].replace(" ", "").startswith("grid(")]
        named = [Path(str(c)).stem for c in (self.spec.get("base") or {}).get("controller", ())]
        self.controllers = sorted({r.get("controller", "") for r in self.rows}, key=lambda c: (
            named.index(c) if c in named else len(named), c))   # sweep.json's order, then sorted
        self.n_joints = {m: sum(c.startswith(f"{m}[") for c in self.columns)
                         for m, _, _ in KEY_METRICS if f"{m}[1]" in self.columns}
        self.metrics, self.joint, self.worst = list(self.n_joints), {}, {}
        for r in self.rows:
            per = {m: [math.inf if v is None and m == "settling_time" else v for v in
                       (_number(r[f"{m}[{j}]"]) for j in range(1, n + 1))]
                   for m, n in self.n_joints.items()}
            self.joint[id(r)] = per
            self.worst[id(r)] = {m: max((v for v in per[m] if v is not None), default=None)
                                 for m in self.metrics}

    def ok(self, controller: str | None = None, runs: set | None = None) -> list:
        return [r for r in self.rows if r.get("status") == "ok" and (runs is None or r.get("run")
                in runs) and controller in (None, r.get("controller", ""))]

    def values(self, controller: str, name: str, joint: int | None = None, runs=None) -> list:
        """The metric of the controller's ok runs (of ``runs``; max over joints if joint None)."""
        out = [self.worst[id(r)][name] if joint is None else self.joint[id(r)][name][joint]
               for r in self.ok(controller, runs)] if name in self.metrics else []
        return [v for v in out if v is not None]


def percentile(values, p: float):
    """numpy's p-th percentile of floats that may hold inf (None when empty); inf when the
    interpolation reaches an infinite value (e.g. more than 5 % of the runs not settled)."""
    x = np.sort(np.asarray([v for v in values if v is not None], dtype=float))
    n_finite = int(np.isfinite(x).sum())
    return None if x.size == 0 else math.inf if math.ceil(p / 100.0 * (x.size - 1)) >= n_finite \
        else float(np.percentile(np.where(np.isfinite(x), x, x[n_finite - 1]), p))


def _show(value, digits: int = 3) -> str:
    return "not settled" if value == math.inf else fmt(value, digits)


def _table(head: list, rows: list) -> list:
    """A Markdown table's lines (tabulate's "github" format) and a blank line; every cell on one
    line with its pipes escaped and its text as given (no number parsing)."""
    def cells(row):
        return [" ".join(str(c).split()).replace("|", "\\|") for c in row]
    return tabulate([cells(r) for r in rows], headers=cells(head), tablefmt="github",
                    disable_numparse=True).splitlines() + [""]


# --- summary.md ------------------------------------------------------------------------------
def summary_text(sweep: Sweep) -> str:
    spec, base = sweep.spec, sweep.spec.get("base") or {}
    facts = [f"{len(sweep.rows)} runs", f"{len(sweep.controllers)} controller(s)"] + [
        f"{k} {v}" for k, v in (("base case", base.get("case")), ("samples", spec.get("samples")),
                                ("seed", spec.get("seed"))) if v is not None]
    facts.append(f"{len(sweep.varied)} varied variable(s)"
                 + (f", grid axes {', '.join(sweep.grid_axes)}" if sweep.grid_axes else ""))
    counts = []
    for c in sweep.controllers:
        rows = [r for r in sweep.rows if r.get("controller", "") == c]
        n = [sum(r.get("status") == s for r in rows) for s in STATUSES]
        counts.append([c, len(rows), *n, f"{100.0 * n[0] / len(rows):.1f} %"])
    lines = [f"# Sweep summary: {sweep.name}", "", "; ".join(facts) + ".", "", "## Runs", ""]
    lines += _table(["controller", "runs", *STATUSES, "success rate"], counts) + [
        "Statistics below are over the ok runs only. \"not settled\": the joint's error was still "
        "outside the settling band at the grasp (counted as infinite).", "",
        "## Key metrics (ok runs): median, 95th percentile, worst", ""] + _metric_table(sweep)
    ok_runs = [{r.get("run") for r in sweep.ok(c)} for c in sweep.controllers]
    if len(ok_runs) > 1:        # paired: the samples (runs) where every controller is ok
        paired, n = set.intersection(*ok_runs), len({r.get("run") for r in sweep.rows})
        lines += [f"## Key metrics, paired: the {len(paired)} samples where every controller is "
                  f"ok", "", f"{n - len(paired)} of {n} samples are left out: a controller did "
                  f"not finish them ok. Above, each controller's own ok runs favour one that "
                  f"fails on the hard samples; here all have the same samples.", ""] + \
            _metric_table(sweep, paired)
    lines += _issue24_lines(sweep)
    return "\n".join(lines + _worst_runs(sweep) + _unfinished(sweep))


def _issue24_lines(sweep: Sweep) -> list:
    """Requirements, confidence intervals and Sobol' indices (cosim.sweeps.statistics and
    .sensitivity, issue 24)."""
    from . import sensitivity, statistics
    lines = statistics.summary_lines(sweep, KEY_METRICS, _table)
    if sweep.spec.get("sensitivity") == "sobol":
        lines += sensitivity.summary_lines(sweep, sensitivity.analyse(sweep, KEY_METRICS),
                                           _LABEL, _table)
    return lines


def _metric_table(sweep: Sweep, runs: set | None = None) -> list:
    """The key metrics of each controller's ok runs (of ``runs`` only, if given)."""
    rows, kind = [], "ok" if runs is None else "paired"
    for name, label, unit in KEY_METRICS:
        for j in [None, *range(sweep.n_joints.get(name, 0))] if name in sweep.metrics else []:
            row = [f"{label}{', max over joints' if j is None else f' joint {j + 1}'} [{unit}]"]
            rows.append(row + [_show(percentile(sweep.values(c, name, j, runs), q))  # 100: worst
                               for c in sweep.controllers for q in (50, 95, 100)])
    lines = _table(["metric"] + [f"{c} {s}" for c in sweep.controllers
                                 for s in ("median", "95th pct", "worst")], rows)
    for c in sweep.controllers:
        if unsettled := sweep.values(c, "settling_time", None, runs).count(math.inf):
            lines += [f"{c}: {unsettled} of {len(sweep.ok(c, runs))} {kind} runs did not settle "
                      f"on at least one joint.", ""]
    return lines


def _worst_runs(sweep: Sweep) -> list:
    key = "max_abs_error_carry"
    lines = [f"## The {N_WORST} worst runs per controller (carry max |e|, max over joints)", ""]
    for c in sweep.controllers:
        ranked = [r for r in sweep.ok(c) if key in sweep.metrics
                  and sweep.worst[id(r)][key] is not None]
        ranked = sorted(ranked, key=lambda r: -sweep.worst[id(r)][key])[:N_WORST]
        n_ok = len(sweep.ok(c))
        lines += [f"### {c}", ""] + ([] if ranked else ["No ok run." if not n_ok else
                                                        f"None of the {n_ok} ok runs has carry "
                                                        f"metrics (every run ended before the "
                                                        f"grasp, where the carry begins).", ""])
        rows = [[_LABEL[key] + " (joint)"] + [
            f"{fmt(sweep.worst[id(r)][key], 3)} "
            f"(joint {sweep.joint[id(r)][key].index(sweep.worst[id(r)][key]) + 1})"
            for r in ranked]]
        rows += [[f"{_LABEL[m]}, max over joints"] + [_show(sweep.worst[id(r)][m]) for r in ranked]
                 for m in ("settling_time", "peak_torque") if m in sweep.metrics]
        rows += [[f"`{v}` {sweep.distribution[v]}"] + [
            r.get(v, "") if _number(r.get(v)) is None else fmt(_number(r[v]), 4) for r in ranked]
            for v in sweep.varied]
        lines += _table([""] + [f"run {r.get('run', '?')}" for r in ranked], rows) if ranked \
            else []
    return lines


def _unfinished(sweep: Sweep) -> list:
    bad = [[r.get("run", "?"), r.get("controller", ""), r.get("status", ""),
            r.get("message", "")[:160]] for r in sweep.rows if r.get("status") != "ok"]
    more = [f"... and {len(bad) - N_UNFINISHED} more (runs.csv lists them all).", ""]
    return ["## Runs that did not finish", ""] + (["None.", ""] if not bad else _table(
        ["run", "controller", "status", "message"], bad[:N_UNFINISHED])) \
        + (more if len(bad) > N_UNFINISHED else [])


# --- figures ---------------------------------------------------------------------------------
def _figure(sweep: Sweep, subject: str, size: tuple, rows: int, cols: int, **kw):
    axes = (fig := Figure(figsize=size)).subplots(rows, cols, squeeze=False, **kw)
    case = (sweep.spec.get("base") or {}).get("case")
    fig.suptitle(f"{subject}\n{sweep.name}" + (f" · base case {case}" if case is not None else "")
                 + f" · {len(sweep.rows)} runs, {len(sweep.ok())} ok")
    return fig, axes


def _log_scale(values) -> bool:
    v = [x for x in values if x is not None and math.isfinite(x)]
    return bool(v) and min(v) > 0 and max(v) / min(v) > 20


def _maybe_log(ax, which: str, values) -> None:
    """A log x or y axis labelled 0.005, 0.01, 0.02, ... if the values span over 20x."""
    if not _log_scale(values):
        return
    getattr(ax, f"set_{which}scale")("log")
    axis = getattr(ax, f"{which}axis")
    axis.set_major_locator(LogLocator(subs=(1.0, 2.0, 5.0)))
    axis.set_major_formatter(FuncFormatter(lambda v, _: fmt(v, 2)))
    axis.set_minor_formatter(NullFormatter())


def _save(fig, path: Path, **margins) -> Path:
    fig.subplots_adjust(**{"left": 0.07, "right": 0.98, "bottom": 0.1, "top": 0.86,
                           "wspace": 0.25, "hspace": 0.3, **margins})
    fig.savefig(path, dpi=_DPI)
    return path


def distributions_figure(sweep: Sweep, path: Path) -> Path:
    fig, axes = _figure(sweep, "Distribution over the ok runs (ECDF, maximum over the joints)",
                        (11, 4.8), 1, 2)
    for ax, name in zip(axes[0], ("max_abs_error_carry", "settling_time")):
        every = []
        for c, colour in zip(sweep.controllers, _COLOURS):
            values = sweep.values(c, name)
            finite = np.sort([v for v in values if math.isfinite(v)])
            every += list(finite)
            if len(finite):
                n_out = len(values) - len(finite)
                ax.step(np.r_[finite[:1], finite], np.arange(len(finite) + 1) / len(values),
                        where="post", color=colour, lw=1.6, label=f"{c} (n = {len(values)}"
                        + (f", {n_out} not settled)" if n_out else ")"))
        for level, text in ((0.5, "median"), (0.95, "95 %")):
            ax.axhline(level, color="0.5", lw=0.8, ls=":")
            ax.text(1.0, level, f" {text}", transform=ax.get_yaxis_transform(), va="center",
                    color="0.35")
        _maybe_log(ax, "x", every if name != "settling_time" else [])
        ax.set(ylim=(0, 1.02), xlabel=_LABEL[name].replace("[", "(max over joints) ["),
               ylabel="fraction of ok runs")
        if ax.get_legend_handles_labels()[0]:   # no curve (no finite value): no legend
            ax.legend(loc="upper center", bbox_to_anchor=(0.5, -0.13), ncol=2, frameon=False)
        else:
            ax.text(0.5, 0.5, "no finite value", transform=ax.transAxes, ha="center",
                    color="0.35")
    return _save(fig, path, right=0.93, bottom=0.22, wspace=0.28)


def _axis(sweep: Sweep, variable: str) -> tuple:
    """({id(row): float, None if empty}, tick labels or None): text becomes category indices."""
    texts = [r.get(variable) or "" for r in sweep.rows]
    names = None if all(_number(t) is not None for t in texts if t) else \
        list(dict.fromkeys(t for t in texts if t))
    return {id(r): None if not t else _number(t) if names is None else float(names.index(t))
            for r, t in zip(sweep.rows, texts)}, names


def _rho(sweep: Sweep, xs: dict, name: str, controller: str):
    """Spearman's rho (scipy's) of the metric against xs over the ok runs; None if undefined."""
    pairs = [(xs[id(r)], sweep.worst[id(r)][name]) for r in sweep.ok(controller)
             if sweep.worst[id(r)][name] is not None and xs[id(r)] is not None]
    x, y = zip(*pairs) if pairs else ((), ())
    return None if len(x) < 3 or len(set(x)) < 2 or len(set(y)) < 2 else \
        float(spearmanr(x, y).statistic)


def _scatter(ax, sweep: Sweep, xs: dict, m: str, step, rng) -> None:
    """Metric m against xs per controller; ``step``: dodge and jitter few distinct xs."""
    n = len(sweep.controllers)
    for i, (c, colour) in enumerate(zip(sweep.controllers, _COLOURS)):
        ok = [r for r in sweep.ok(c) if None not in (sweep.worst[id(r)][m], xs[id(r)])]
        x = np.array([xs[id(r)] for r in ok], dtype=float)
        if step is not None:
            x += step * (0.3 * (i - (n - 1) / 2) / n + rng.uniform(-0.06, 0.06, len(x)))
        done = np.isfinite(y := np.array([sweep.worst[id(r)][m] for r in ok], dtype=float))
        ax.scatter(x[done], y[done], s=9, alpha=0.6, color=colour, lw=0, label=c)
        if (~done).any():       # not settled: open triangles at the top of the panel
            ax.plot(x[~done], np.full((~done).sum(), 0.97), "^", ms=4, mfc="none",
                    color=colour, transform=ax.get_xaxis_transform())
        if (rho := _rho(sweep, xs, m, c)) is not None:
            ax.text(0.03, 0.87 - 0.1 * i, f"rho {rho:+.2f}", color=colour, fontsize=7,
                    transform=ax.transAxes)


def sensitivity_figures(sweep: Sweep, out_dir: Path) -> list:
    metrics = [m for m in FIGURE_METRICS if m in sweep.metrics]
    axis = {v: _axis(sweep, v) for v in sweep.varied}
    strength = {v: max((abs(x) for c in sweep.controllers
                        if (x := _rho(sweep, axis[v][0], metrics[0], c)) is not None),
                       default=0.0) for v in sweep.varied}
    order = sorted(sweep.varied, key=lambda v: -strength[v])
    n_figures, paths, rng = -(-len(order) // VARS_PER_FIGURE), [], np.random.default_rng(0)
    for k in range(n_figures):
        chunk = order[k * VARS_PER_FIGURE:(k + 1) * VARS_PER_FIGURE]
        part = f" ({k + 1} of {n_figures})" if n_figures > 1 else ""
        fig, axes = _figure(sweep, f"Sensitivity{part}: metrics (max over joints) against the "
                            f"varied variables, by |Spearman rho| with carry max |e|",
                            (2.55 * len(chunk) + 1.3, 2.3 * len(metrics) + 1.5),
                            len(metrics), len(chunk), sharex="col", sharey="row")
        for col, v in enumerate(chunk):
            xs, ticks = axis[v]
            distinct = sorted(set(xs.values()) - {None})
            few = len(distinct) <= 12
            for row, m in enumerate(metrics):
                _scatter(axes[row][col], sweep, xs, m,
                         min(np.diff(distinct), default=1.0) if few else None, rng)
                if col == 0 and m != "settling_time":
                    _maybe_log(axes[row][0], "y", [sweep.worst[id(r)][m] for r in sweep.ok()])
                axes[row][0].set_ylabel(_LABEL[m])
            if ticks is not None or few:
                axes[-1][col].set_xticks(range(len(ticks)) if ticks else distinct,
                                         ticks or [fmt(x, 3) for x in distinct],
                                         rotation=30 if ticks else 0)
            axes[-1][col].set_xlabel(v)
        handles, labels = axes[0][0].get_legend_handles_labels()
        if any(sweep.worst[id(r)].get("settling_time") == math.inf for r in sweep.ok()):
            handles.append(axes[0][0].plot([], [], "^", ms=4, mfc="none", color="0.3")[0])
            labels.append("not settled (drawn at the top)")
        fig.legend(handles, labels, loc="lower center", ncol=len(labels), frameon=False,
                   markerscale=1.5)
        paths.append(_save(fig, out_dir / f"sweep_sensitivity{f'_{k + 1}' if k else ''}.png",
                           left=0.1 if len(chunk) < 3 else 0.07, top=0.88, wspace=0.12,
                           bottom=0.16 if len(metrics) < 3 else 0.11, hspace=0.12))
    return paths


def heatmap_figure(sweep: Sweep, path: Path) -> Path | None:
    metrics = [m for m in ("max_abs_error_carry", "settling_time") if m in sweep.metrics]
    if len(sweep.grid_axes) < 2:
        return None
    a, b = sweep.grid_axes[:2]
    (xa, ta), (xb, tb) = _axis(sweep, a), _axis(sweep, b)
    va, vb = sorted(set(xa.values()) - {None}), sorted(set(xb.values()) - {None})
    shown = [c for c in sweep.controllers      # those that have both axes
             if any(None not in (xa[id(r)], xb[id(r)]) for r in sweep.ok(c))]
    if not shown:
        return None
    n, n0 = len(shown), shown[0]
    fig, axes = _figure(sweep, f"Median over the other axes (ok runs, max over joints; grey: "
                               f"no ok run or not settled)\ngrid axes {a} (x) and {b} (y)",
                        (max(3.6 * n + 1.6, 6.4), 3.3 * len(metrics) + 1.4), len(metrics), n)
    fig.subplots_adjust(left=0.14 if n == 1 else 0.08, right=0.9, bottom=0.1, top=0.84,
                        wspace=0.3, hspace=0.4)
    for row, m in enumerate(metrics):
        grids = {}      # the median per cell (nan: no ok run there; inf: not settled)
        for c in shown:
            runs, grids[c] = {}, np.full((len(vb), len(va)), np.nan)
            for r in (r for r in sweep.ok(c) if None not in (xa[id(r)], xb[id(r)])):
                runs.setdefault((vb.index(xb[id(r)]), va.index(xa[id(r)])), []).append(
                    sweep.worst[id(r)][m])
            for cell, values in runs.items():
                grids[c][cell] = percentile(values, 50)
        finite = [v for g in grids.values() for v in g.flat if np.isfinite(v)]
        lo, hi = (min(finite), max(finite)) if finite else (0.0, 1.0)
        norm = LogNorm(lo, hi) if m != "settling_time" and _log_scale(finite) and lo < hi \
            else Normalize(lo, hi if hi > lo else lo + 1)
        for ax, (c, grid) in zip(axes[row], grids.items()):
            ax.grid(False)
            image = ax.imshow(np.ma.masked_invalid(grid), origin="lower", aspect="auto",
                              cmap="viridis", norm=norm)
            for (i, j), v in np.ndenumerate(grid):
                ax.text(j, i, "n.s." if v == math.inf else "–" if np.isnan(v) else fmt(v, 3),
                        ha="center", va="center", fontsize=7,
                        color="white" if np.isfinite(v) and norm(v) < 0.6 else "black")
            ax.set(facecolor="0.85", title=f"{c}: {_LABEL[m]}", ylabel=b if c == n0 else "",
                   xlabel=a if row == len(metrics) - 1 else "")
            ax.set_xticks(range(len(va)), ta or [fmt(x, 3) for x in va])
            ax.set_yticks(range(len(vb)), tb or [fmt(y, 3) for y in vb])
        fig.colorbar(image, ax=list(axes[row]), fraction=0.05, pad=0.03)
    fig.savefig(path, dpi=_DPI)
    return path


# --- the entry point -------------------------------------------------------------------------
def load_sweep(source: str | Path) -> Sweep:
    """The sweep of a runs.csv path or its folder (with the sweep.json beside it, if any)."""
    csv_path = Path(source) / "runs.csv" if Path(source).is_dir() else Path(source)
    spec = csv_path.parent / "sweep.json"
    return Sweep(csv_path, json.loads(spec.read_text("utf-8")).get("spec") if spec.is_file()
                 else None)


def write_sweep_report(source: str | Path, out_dir: str | Path) -> list[Path]:
    """Write summary.md and the figures of ``source`` (runs.csv or its folder) into ``out_dir``
    (created if missing); return the paths written, summary.md first (alone without ok runs)."""
    sweep, out_dir = load_sweep(source), Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    (summary := out_dir / "summary.md").write_text(summary_text(sweep), encoding="utf-8")
    if not sweep.ok() or "max_abs_error_carry" not in sweep.metrics:
        return [summary]
    with rc_context(_STYLE):
        paths = [summary, distributions_figure(sweep, out_dir / "sweep_distributions.png"),
                 *sensitivity_figures(sweep, out_dir),
                 heatmap_figure(sweep, out_dir / "sweep_heatmap.png")]
        if sweep.spec.get("sensitivity") == "sobol":     # issue 24: the Sobol' indices' bars
            from . import sensitivity
            paths.append(sensitivity.figure(sweep, sensitivity.analyse(sweep, KEY_METRICS),
                                            out_dir / "sweep_sobol.png", _LABEL))
    return [p for p in paths if p is not None]
