"""Variance-based sensitivity of a sweep (docs/sweeps.md, "Sensitivity"): Sobol' first-order
and total-order indices with SALib.

With ``sensitivity = "sobol"`` in a spec, the random axes are drawn from SALib's Saltelli
design (``SALib.sample.sobol.sample``, scrambled Sobol' points, ``calc_second_order=False``):
``samples`` = N base points give N (D + 2) runs for D random axes (``n_runs``); the design lives
in the unit cube, ``unit_design`` (an (N (D + 2), D) array, the seed the spec's), and each
column is mapped to its axis by cosim.sweeps.sampling.from_unit (its inverse CDF). Sobol'
indices do not change under such a one-to-one map of each input, so the indices of the unit
inputs are those of the axes.

``indices(Y, D, seed)`` gives SALib's ``sobol.analyze`` of the outputs Y (one per design row,
in row order): ``S1`` (first order: the share of Var Y that input i explains alone), ``ST``
(total order: its share with every interaction), and their 95 % bootstrap half-widths
``S1_conf``, ``ST_conf``. Estimates are noisy for small N: an S1 slightly below 0 or a sum
above 1 is sampling error (the half-widths say how much). N a power of two keeps the Sobol'
points balanced.
"""

from __future__ import annotations

import warnings

import numpy as np

METHODS = ("sobol",)
_TINY = 2.0 ** -53

__all__ = ["METHODS", "n_runs", "unit_design", "indices"]


def _problem(d: int) -> dict:
    return {"num_vars": d, "names": [f"x{i}" for i in range(d)], "bounds": [[0.0, 1.0]] * d}


def n_runs(n: int, d: int) -> int:
    """Runs of a Saltelli design of ``n`` base points and ``d`` inputs (no second order)."""
    return n * (d + 2)


def unit_design(seed: int, n: int, d: int) -> np.ndarray:
    """The (n (d + 2), d) design in the open unit cube (module docstring)."""
    from SALib.sample import sobol

    with warnings.catch_warnings():         # SALib's "n should be a power of 2" note
        warnings.simplefilter("ignore")
        x = sobol.sample(_problem(d), n, calc_second_order=False, scramble=True, seed=seed)
    return np.clip(x, _TINY, 1.0 - _TINY)


def indices(y, d: int, seed: int = 0, resamples: int = 200) -> dict:
    """{"S1", "S1_conf", "ST", "ST_conf"}: arrays of d (module docstring); ``y`` has
    n (d + 2) finite values in the design's row order."""
    from SALib.analyze import sobol

    y = np.asarray(y, dtype=float)
    if y.ndim != 1 or y.size % (d + 2) or not np.isfinite(y).all():
        raise ValueError(f"need n ({d} + 2) finite outputs in the design's order, got "
                         f"{y.size} ({int((~np.isfinite(y)).sum())} not finite)")
    with warnings.catch_warnings(), np.errstate(all="ignore"):
        warnings.simplefilter("ignore")
        out = sobol.analyze(_problem(d), y, calc_second_order=False, num_resamples=resamples,
                            conf_level=0.95, seed=seed)
    return {k: np.asarray(out[k], dtype=float) for k in ("S1", "S1_conf", "ST", "ST_conf")}


# --- summary.md's section and the bar chart (cosim.sweeps.report calls them) -----------------
def analyse(sweep, key_metrics) -> dict:
    """{(controller, metric): indices or a str saying why not} of a cosim.sweeps.report.Sweep
    whose spec has ``sensitivity = "sobol"``: the key metrics (``key_metrics``, the report's
    (name, label, unit) triples) (maxima over the joints) of the
    runs in run order; every run of the design must be ok with a finite value."""
    spec = sweep.spec
    d = len(sweep.varied)
    n = n_runs(int(spec.get("samples") or 0), d)
    out = {}
    for c in sweep.controllers:
        rows = sorted((r for r in sweep.rows if r.get("controller", "") == c),
                      key=lambda r: int(r["run"]))
        for m, _, _ in key_metrics:
            if m not in sweep.metrics:
                continue
            y = [sweep.worst[id(r)][m] if r.get("status") == "ok" else None for r in rows]
            bad = sum(v is None or not np.isfinite(v) for v in y)
            if len(y) != n or bad:
                out[c, m] = (f"not computed: {len(y)} of {n} runs, {bad} not ok or not finite "
                             f"(not settled)")
            else:
                out[c, m] = indices(y, d, int(spec.get("seed") or 0))
    return out


def summary_lines(sweep, results: dict, labels: dict, _table) -> list:
    """summary.md's section; ``labels`` {metric: label} and ``_table`` the report's."""
    lines = ["## Sensitivity: Sobol' indices (SALib)", "",
             f"First-order S1 and total-order ST indices of each key metric (maximum over the "
             f"joints) over the {len(sweep.varied)} random axes, with 95 % bootstrap "
             f"half-widths; {sweep.spec.get('samples')} base points. S1: the share of the "
             f"metric's variance that the axis explains alone; ST - S1: its interactions.", ""]
    for (c, m), r in results.items():
        lines += [f"### {c}: {labels[m]}", ""]
        if isinstance(r, str):
            lines += [r + ".", ""]
            continue
        lines += _table(["axis", "S1", "± (95 %)", "ST", "± (95 %)"], [
            [f"`{v}`", f"{r['S1'][i]:.3f}", f"{r['S1_conf'][i]:.3f}", f"{r['ST'][i]:.3f}",
             f"{r['ST_conf'][i]:.3f}"] for i, v in enumerate(sweep.varied)])
    return lines


def figure(sweep, results: dict, path, labels: dict):
    """Bar charts of S1 and ST (with their 95 % half-widths), one panel per (controller,
    metric) that has indices; None when none has."""
    from matplotlib.figure import Figure
    done = [(k, r) for k, r in results.items() if not isinstance(r, str)]
    if not done:
        return None
    fig = Figure(figsize=(max(6.0, 0.5 * len(sweep.varied) + 2.5), 2.6 * len(done) + 1.0))
    axes = fig.subplots(len(done), 1, squeeze=False)[:, 0]
    x = np.arange(len(sweep.varied))
    for ax, ((c, m), r) in zip(axes, done):
        ax.bar(x - 0.2, r["S1"], 0.4, yerr=r["S1_conf"], label="first order S1", capsize=2)
        ax.bar(x + 0.2, r["ST"], 0.4, yerr=r["ST_conf"], label="total order ST", capsize=2)
        ax.set_title(f"{c}: {labels[m]}")
        ax.set_xticks(x, sweep.varied if ax is axes[-1] else [""] * len(x), rotation=35,
                      ha="right")
        ax.set_ylabel("index")
        ax.axhline(0, color="0.3", lw=0.6)
    axes[0].legend(loc="upper right")
    fig.suptitle(f"Sobol' indices (SALib) · {sweep.name} · {sweep.spec.get('samples')} base "
                 f"points")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    return path
