"""Confidence intervals of a sweep's summary (docs/sweeps.md, "Requirements" and "Confidence
intervals"), all from scipy.stats:

- ``pass_rate_ci(k, n)``: the 95 % Wilson score interval of a pass rate k / n
  (``binomtest(k, n).proportion_ci(method="wilson")``);
- ``quantile_ci(values, q)``: the 95 % percentile-bootstrap interval of the q-quantile
  (``scipy.stats.bootstrap``, 2000 resamples, a fixed seed so the summary is reproducible).
  The quantile is the inverted-CDF one (a sample value, numpy's ``method="inverted_cdf"``), so
  that a "not settled" (+inf) value needs no interpolation: an interval end at +inf means that
  in a share of the resamples that quantile did not settle. The point estimate in the tables is
  the same quantile of the sample;
- ``summary_lines(sweep)``: summary.md's sections on them (cosim.sweeps.report calls it): the
  pass rate per controller with its interval and the requirements missed most; the medians
  and 95th percentiles of the key metrics (maxima over the joints) with their intervals; with
  two controllers or more, paired on the samples where both are ok, the first controller's
  wins over each other one (a smaller value) and the ratio other / first (its 5th, 50th, 95th
  percentiles, min and max).
"""

from __future__ import annotations

import math

import numpy as np
from scipy.stats import binomtest, bootstrap

__all__ = ["pass_rate_ci", "quantile", "quantile_ci", "summary_lines"]

N_RESAMPLES, CONFIDENCE = 2000, 0.95


def pass_rate_ci(k: int, n: int, confidence: float = CONFIDENCE) -> tuple:
    """(low, high) Wilson score interval of the rate k / n; (nan, nan) for n = 0."""
    if n == 0:
        return (math.nan, math.nan)
    ci = binomtest(int(k), int(n)).proportion_ci(confidence_level=confidence, method="wilson")
    return (float(ci.low), float(ci.high))


def quantile(values, q: float) -> float:
    """The inverted-CDF q-quantile (0 <= q <= 1) of values that may hold +inf."""
    return float(np.quantile(np.asarray(values, dtype=float), q, method="inverted_cdf"))


def quantile_ci(values, q: float, seed: int = 0) -> tuple:
    """(low, high) 95 % percentile-bootstrap interval of ``quantile(values, q)``; (nan, nan)
    with fewer than 2 values; (v, v) when every value is v."""
    x = np.asarray(values, dtype=float)
    if x.size < 2:
        return (math.nan, math.nan)
    if np.all(x == x[0]):
        return (float(x[0]), float(x[0]))

    def statistic(sample, axis=-1):
        return np.quantile(sample, q, axis=axis, method="inverted_cdf")
    with np.errstate(all="ignore"):
        res = bootstrap((x,), statistic, n_resamples=N_RESAMPLES, confidence_level=CONFIDENCE,
                        method="percentile", vectorized=True,
                        rng=np.random.default_rng(seed))
    return (float(res.confidence_interval.low), float(res.confidence_interval.high))


def _show(value: float) -> str:
    from ..robot.report import fmt
    return "—" if value is None or math.isnan(value) else "not settled" if value == math.inf \
        else fmt(value, 3)


def _interval(values, q) -> str:
    lo, hi = quantile_ci(values, q)
    return f"{_show(quantile(values, q))} [{_show(lo)}, {_show(hi)}]" if len(values) else "—"


def summary_lines(sweep, key_metrics, _table) -> list:
    """summary.md's sections (module docstring) of a cosim.sweeps.report.Sweep;
    ``key_metrics`` its (name, label, unit) triples and ``_table`` its Markdown table maker
    (given by the report, which imports this module)."""
    lines = []
    if "pass" in sweep.columns:
        rows, missed = [], {}
        for c in sweep.controllers:
            mine = [r for r in sweep.rows if r.get("controller", "") == c]
            k = sum(r.get("pass") == "true" for r in mine)
            lo, hi = pass_rate_ci(k, len(mine))
            rows.append([c, len(mine), k, f"{100 * k / len(mine):.1f} %" if mine else "—",
                         f"[{100 * lo:.1f} %, {100 * hi:.1f} %]" if mine else "—"])
            for r in mine:
                for text in filter(None, (r.get("failed") or "").split("; ")):
                    missed[c, text] = missed.get((c, text), 0) + 1
        reqs = (sweep.spec.get("requirements") or {})
        lines += ["## Requirements", "", "Every requirement: " + ", ".join(
            f"`{m} {b}`" for m, b in reqs.items()) + ". A run passes when it is ok and meets "
            "all of them (a per-joint metric: its maximum over the joints).", ""]
        lines += _table(["controller", "runs", "passed", "pass rate", "95 % CI (Wilson)"], rows)
        if missed:
            lines += _table(["controller", "requirement missed", "runs"],
                            [[c, t, n] for (c, t), n in sorted(missed.items(),
                                                                key=lambda i: -i[1])])
    metrics = [(m, label, unit) for m, label, unit in key_metrics if m in sweep.metrics]
    rows = []
    for c in sweep.controllers:
        for m, label, unit in metrics:
            v = sweep.values(c, m)
            rows.append([c, f"{label} [{unit}]", len(v), _interval(v, 0.5), _interval(v, 0.95)])
    lines += ["## Confidence intervals (ok runs, maximum over the joints)", "",
              f"Median and 95th percentile (inverted-CDF quantiles: sample values) with their "
              f"95 % percentile-bootstrap intervals ({N_RESAMPLES} resamples).", ""]
    lines += _table(["controller", "metric", "n", "median [95 % CI]", "95th pct [95 % CI]"], rows)
    if len(sweep.controllers) > 1:
        lines += _paired(sweep, metrics, _table)
    return lines


def _paired(sweep, metrics, table) -> list:
    first, rows = sweep.controllers[0], []
    for other in sweep.controllers[1:]:
        runs = {r.get("run") for r in sweep.ok(first)} & {r.get("run") for r in sweep.ok(other)}
        by = {c: {r.get("run"): r for r in sweep.ok(c, runs)} for c in (first, other)}
        for m, label, unit in metrics:
            pairs = [(sweep.worst[id(by[first][k])][m], sweep.worst[id(by[other][k])][m])
                     for k in sorted(runs)]
            pairs = [(a, b) for a, b in pairs if a is not None and b is not None]
            wins = sum(a < b for a, b in pairs)
            ties = sum(a == b for a, b in pairs)
            ratio = [b / a for a, b in pairs if math.isfinite(a) and math.isfinite(b) and a > 0]
            stats = "—" if not ratio else ", ".join(
                _show(float(np.percentile(ratio, p))) for p in (5, 50, 95)) + \
                f" ({_show(min(ratio))} to {_show(max(ratio))})"
            rows.append([f"{first} vs {other}", label, len(pairs), f"{wins} of {len(pairs)}",
                         ties, stats])
    return ["## Paired comparison (samples where both are ok, maximum over the joints)", "",
            "Wins: the first controller's value is smaller. Ratio: the other's value over the "
            "first's (samples where both are finite and the first's is > 0): its 5th, 50th and "
            "95th percentiles (numpy's), then min to max.", ""] + table(
        ["pair", "metric", "samples", "first wins", "ties", "ratio other / first"], rows)
