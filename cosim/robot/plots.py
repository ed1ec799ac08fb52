"""PNG plots of a run and of a comparison (matplotlib, Agg backend).

Every figure's title names the case, the controller(s), the algorithm and the status (a failed
run's says where it stopped: "failed at t = 0.512 s"), read from ``result.metrics``. Per run:

- ``tracking.png``: q and q_ref per joint (2x2, like the paper's Figs 7/10);
- ``errors.png``: e = q - q_ref per joint, the whole run on the top row and the carry
  (t >= t_grasp) on the bottom row at its own scale, its largest |e| marked;
- ``torques.png``: one panel per joint, the raw torque thin and light, its 20 ms moving average
  bold (applied twice, i.e. a 40 ms triangular window: one pass leaves a visible ripple of the
  sliding mode's switching pattern);
- ``disturbance.png``: the disturbance torques and the load mass (Figs 8/9);
- ``path.png``: the load's path in the plane with its reference and the obstacle point.

For a comparison the same figures overlay the runs; the errors' carry row shows the upper
envelope of |e| on a log scale (so that an error 100 times smaller still shows) and the torque
figure one such moving average per controller instead of overlaid chattering bands
(``chattering_per_joint`` in the metrics gives the switching's size). A figure
whose columns are missing from the result is skipped; the dashed vertical line is t_grasp.

Drawing speed: a time series is drawn from at most ``_BUCKETS`` buckets of consecutive samples,
each reduced to its minimum and maximum in time order (a min/max envelope about one bucket per
pixel column, which draws the same pixels as the full series), the legends sit at fixed places
(``loc="best"`` searches every vertex) and the layout is fixed instead of ``tight_layout``
(which draws every figure twice). An 8 s run's five figures took 1.3-1.5 s of CPU before and
0.85-1.05 s after (the rest is matplotlib's cost per panel: ticks and text), and the time no
longer grows with the number of rows (a 120 s run: 6.1 s before, 1.5 s after).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
from dualarm.timing import event_threshold
from matplotlib.figure import Figure

from .system import JOINTS, LOAD_MASS, Q, Q_REF, TAU, TAU_DIST, XY, XY_REF
from .report import controller_name, run_label
from ..engine.results import Result

_COLOURS = ("tab:blue", "tab:red", "tab:green", "tab:purple", "tab:brown")
_DPI = 110
#: Buckets of samples per drawn series (a panel is about 450 to 1000 pixels wide).
_BUCKETS = 700
#: Moving-average window of the torque plots [s].
TORQUE_WINDOW_S = 0.02
#: Grasp time when the result does not say [s] (the interface's default).
DEFAULT_T_GRASP = 2.0


# --- data helpers ----------------------------------------------------------------------------
def _bucketed(y: np.ndarray, buckets: int, min_size: int):
    """(starts, table) of ``y`` cut into at most ``buckets`` equal rows (the last padded with
    its final value), or None when a bucket would hold ``min_size`` samples or fewer."""
    n = len(y)
    size = -(-n // buckets)
    if size <= min_size:
        return None
    rows = -(-n // size)
    table = np.concatenate([y, np.full(rows * size - n, y[-1])]).reshape(rows, size)
    return np.arange(rows) * size, table


def envelope(t: np.ndarray, y: np.ndarray, buckets: int = _BUCKETS) -> tuple:
    """(t, y) reduced to each bucket's minimum and maximum sample, in time order."""
    cut = _bucketed(y, buckets, 2)
    if cut is None:
        return t, y
    starts, yb = cut
    lo = starts + np.argmin(yb, axis=1)
    hi = starts + np.argmax(yb, axis=1)
    idx = np.column_stack([np.minimum(lo, hi), np.maximum(lo, hi)]).ravel()
    idx = np.minimum(idx, len(t) - 1)
    return t[idx], y[idx]


def upper_envelope(t: np.ndarray, y: np.ndarray, buckets: int = _BUCKETS) -> tuple:
    """(t, y) reduced to each bucket's maximum sample."""
    cut = _bucketed(y, buckets, 1)
    if cut is None:
        return t, y
    starts, yb = cut
    idx = np.minimum(starts + np.argmax(yb, axis=1), len(t) - 1)
    return t[idx], y[idx]


def moving_average(y: np.ndarray, n: int) -> np.ndarray:
    """Centred mean over ``n`` samples (fewer at the ends)."""
    if n <= 1 or len(y) < 2:
        return y
    c = np.concatenate([[0.0], np.cumsum(y)])
    i = np.arange(len(y))
    lo = np.clip(i - n // 2, 0, len(y))
    hi = np.clip(i - n // 2 + n, 0, len(y))
    return (c[hi] - c[lo]) / (hi - lo)


def t_grasp_of(result: Result) -> float:
    value = (result.info or {}).get("t_grasp")
    return DEFAULT_T_GRASP if value is None else float(value)


# --- figure helpers --------------------------------------------------------------------------
def _figure(runs: dict, subject: str, rows: int, cols: int, size: tuple, **kw):
    fig = Figure(figsize=size)
    axes = fig.subplots(rows, cols, squeeze=False, **kw)
    fig.suptitle(f"{subject}\n{run_label(runs)}", fontsize=11)
    for ax in axes.flat:
        ax.grid(True, alpha=0.3)
    return fig, axes


def _grasp_line(ax, runs: dict) -> None:
    first = next(iter(runs.values()))
    t_grasp = t_grasp_of(first)
    if first.time[0] <= t_grasp <= max(r.time[-1] for r in runs.values()):
        ax.axvline(t_grasp, color="0.45", lw=0.8, ls="--", zorder=0)


def _mark_stop(ax, r: Result, t: np.ndarray, y: np.ndarray, colour: str) -> None:
    """An x where a failed run stopped."""
    if not r.ok and len(t):
        ax.plot(t[-1], y[-1], "x", ms=7, mew=1.5, color=colour)


def _save(fig, path: Path, **margins) -> Path:
    fig.subplots_adjust(**{"left": 0.08, "right": 0.98, "bottom": 0.08, "top": 0.88,
                           "wspace": 0.25, "hspace": 0.3, **margins})
    for ax in fig.axes:
        ax.locator_params(axis="x", nbins=6)
        if ax.get_yscale() == "linear":
            ax.locator_params(axis="y", nbins=6)
    fig.savefig(path, dpi=_DPI)
    return path


def _usable(runs: dict, *columns: str) -> dict:
    return {n: r for n, r in runs.items() if r.has(*columns) and len(r) >= 2}


def _legend(fig, ax) -> None:
    """One legend for the figure, centred under the panels (the lines of ``ax``)."""
    handles, labels = ax.get_legend_handles_labels()
    legend = fig.legend(handles, labels, loc="lower center", ncol=len(labels), fontsize=9,
                        frameon=False, bbox_to_anchor=(0.5, 0.0))
    for handle in legend.legend_handles:
        handle.set_linewidth(max(handle.get_linewidth(), 2.0))


# --- the figures -----------------------------------------------------------------------------
def _tracking_figure(runs: dict, path: Path) -> Path | None:
    runs = _usable(runs, *[p.format(j) for p in (Q, Q_REF) for j in JOINTS])
    if not runs:
        return None
    fig, axes = _figure(runs, "joint tracking", 2, 2, (10, 7), sharex=True)
    ref = next(iter(runs.values()))
    for j, ax in zip(JOINTS, axes.flat):
        for (name, r), colour in zip(runs.items(), _COLOURS):
            label = f"q ({controller_name(r, name)})" if len(runs) > 1 else "q"
            ax.plot(*envelope(r.time, r[Q.format(j)]), color=colour, lw=1.2, label=label)
            _mark_stop(ax, r, r.time, r[Q.format(j)], colour)
        ax.plot(*envelope(ref.time, ref[Q_REF.format(j)]), color="black", lw=0.9, ls=":",
                label="q_ref")
        _grasp_line(ax, runs)
        ax.set_title(f"joint {j}", fontsize=10, y=1.0)
        ax.set_ylabel("angle [rad]")
    for ax in axes[1]:
        ax.set_xlabel("time [s]")
    _legend(fig, axes[0, 0])
    return _save(fig, path, bottom=0.12)


def _mark_max(ax, t: np.ndarray, e: np.ndarray, colour: str) -> str:
    """Mark the largest |e|; its value and time as text for the panel's title."""
    k = int(np.argmax(np.abs(e)))
    ax.plot(t[k], e[k], "o", ms=5, mfc="none", mec=colour, mew=1.2)
    return f"max |e| {abs(e[k]):.3g} rad at {t[k]:.2f} s"


def _errors_figure(runs: dict, path: Path) -> Path | None:
    runs = _usable(runs, *[p.format(j) for p in (Q, Q_REF) for j in JOINTS])
    if not runs:
        return None
    compare = len(runs) > 1
    fig, axes = _figure(runs, "tracking error e = q - q_ref", 2, 4, (15, 6.5))
    t_grasp = t_grasp_of(next(iter(runs.values())))
    for col, j in enumerate(JOINTS):
        top, bottom = axes[0, col], axes[1, col]
        worst, peaks = "", []
        for (name, r), colour in zip(runs.items(), _COLOURS):
            e = r[Q.format(j)] - r[Q_REF.format(j)]
            label = controller_name(r, name) if compare else "e"
            top.plot(*envelope(r.time, e), color=colour, lw=1.0, label=label)
            _mark_stop(top, r, r.time, e, colour)
            carry = r.time >= event_threshold(t_grasp)
            if not carry.any():
                continue
            tc, ec = r.time[carry], e[carry]
            if compare:
                bottom.plot(*upper_envelope(tc, np.abs(ec)), color=colour, lw=1.0)
                peaks.append(f"{np.max(np.abs(ec)):.3g}")
            else:
                bottom.plot(*envelope(tc, ec), color=colour, lw=1.0)
                worst = _mark_max(bottom, tc, ec, colour)
        if peaks:
            worst = "max |e| " + " / ".join(peaks) + " rad"
        _grasp_line(top, runs)
        top.set_title(f"joint {j}, whole run", fontsize=10, y=1.0)
        bottom.set_title(f"joint {j}, carry t ≥ {t_grasp:g} s" + (f"\n{worst}" if worst else ""),
                         fontsize=10, y=1.0)
        if not bottom.lines:
            stopped = max(float(r.time[-1]) for r in runs.values())
            bottom.set_axis_off()
            bottom.text(0.5, 0.5, f"no samples at t ≥ {t_grasp:g} s\n(the run stopped at "
                        f"t = {stopped:.3f} s)", ha="center", va="center",
                        transform=bottom.transAxes, color="0.35")
            continue
        if compare:
            bottom.set_yscale("log")
        bottom.set_xlabel("time [s]")
    axes[0, 0].set_ylabel("e [rad]")
    axes[1, 0].set_ylabel("|e| [rad], upper envelope" if compare else "e [rad]")
    if compare:
        _legend(fig, axes[0, 0])
    return _save(fig, path, left=0.06, wspace=0.3, hspace=0.45,
                 bottom=0.14 if compare else 0.08)


def _torques_figure(runs: dict, path: Path) -> Path | None:
    runs = _usable(runs, *[TAU.format(j) for j in JOINTS])
    if not runs:
        return None
    compare = len(runs) > 1
    window_ms = f"{1e3 * TORQUE_WINDOW_S:g} ms"
    subject = (f"control torque ({window_ms} moving average, applied twice)" if compare
               else "control torque")
    fig, axes = _figure(runs, subject, 2, 2, (10, 7), sharex=True)
    for j, ax in zip(JOINTS, axes.flat):
        for (name, r), colour in zip(runs.items(), _COLOURS):
            tau = r[TAU.format(j)]
            h = float(r.time[1] - r.time[0])
            n = max(1, round(TORQUE_WINDOW_S / h)) if h > 0 else 1
            mean = moving_average(moving_average(tau, n), n)
            if compare:
                label = controller_name(r, name)
            else:
                ax.plot(*envelope(r.time, tau), color=colour, lw=0.4, alpha=0.35,
                        label="raw")
                label = f"{window_ms} moving average, applied twice"
            ax.plot(*envelope(r.time, mean), color=colour, lw=1.6, label=label)
        _grasp_line(ax, runs)
        ax.set_title(f"joint {j}", fontsize=10, y=1.0)
        ax.set_ylabel("torque [N m]")
    for ax in axes[1]:
        ax.set_xlabel("time [s]")
    _legend(fig, axes[0, 0])
    return _save(fig, path, bottom=0.12)


def _disturbance_figure(r: Result, path: Path, runs: dict | None = None) -> Path | None:
    """The disturbance of ``r``; ``runs`` (default: r alone) name the runs in the title."""
    if not r.has(*[TAU_DIST.format(j) for j in JOINTS], LOAD_MASS) or len(r) < 2:
        return None
    runs = runs or {"run": r}
    fig, axes = _figure(runs, "joint disturbances and load mass", 2, 1, (9, 6), sharex=True,
                        gridspec_kw={"height_ratios": [2, 1]})
    ax1, ax2 = axes[:, 0]
    for j in JOINTS:
        ax1.plot(*envelope(r.time, r[TAU_DIST.format(j)]), lw=1.0, label=f"T_d{j}")
    ax1.set_ylabel("disturbance torque [N m]")
    ax1.legend(fontsize=8, ncol=4, loc="upper left")
    ax2.plot(*envelope(r.time, r[LOAD_MASS]), color="black", lw=1.2)
    ax2.set_ylabel("load mass [kg]")
    ax2.set_xlabel("time [s]")
    return _save(fig, path, left=0.09, top=0.89, hspace=0.12)


def _path_figure(runs: dict, obstacle: tuple | None, path: Path) -> Path | None:
    runs = _usable(runs, *XY)
    if not runs:
        return None
    fig, axes = _figure(runs, "load centre in the plane", 1, 1, (7, 6.4))
    ax = axes[0, 0]
    ref = next((r for r in runs.values() if r.has(*XY_REF)), None)
    if ref is not None:
        ax.plot(ref[XY_REF[0]], ref[XY_REF[1]], color="black", lw=1.0, ls=":",
                label="reference path")
    for (name, r), colour in zip(runs.items(), _COLOURS):
        ax.plot(r[XY[0]], r[XY[1]], lw=1.2, color=colour,
                label=f"load ({controller_name(r, name)})" if len(runs) > 1 else "load")
        ax.plot(r[XY[0]][0], r[XY[1]][0], "o", ms=4, color=colour)
        if not r.ok:
            ax.plot(r[XY[0]][-1], r[XY[1]][-1], "x", ms=8, color=colour,
                    label=f"stopped at t = {r.time[-1]:.3f} s")
    if obstacle is not None:
        ax.plot(*obstacle, marker="X", ms=10, color="tab:orange", ls="none",
                label=f"obstacle ({obstacle[0]:g}, {obstacle[1]:g}) m")
    ax.set_xlabel("x [m]")
    ax.set_ylabel("y [m]")
    ax.set_aspect("equal", adjustable="datalim")
    ax.legend(fontsize=8, loc="upper right")
    return _save(fig, path, left=0.12, bottom=0.09)


_JOINT_FIGURES = (("tracking", _tracking_figure), ("errors", _errors_figure),
                  ("torques", _torques_figure))


def write_run_plots(result: Result, out: Path, obstacle: tuple | None = None) -> list:
    """tracking.png, errors.png, torques.png, disturbance.png, path.png (those that apply)."""
    out = Path(out)
    runs = {"run": result}
    made = [draw(runs, out / f"{kind}.png") for kind, draw in _JOINT_FIGURES]
    made += [_disturbance_figure(result, out / "disturbance.png"),
             _path_figure(runs, obstacle, out / "path.png")]
    return [p for p in made if p is not None]


def write_compare_plots(results: dict, out: Path, obstacle: tuple | None = None) -> list:
    """compare_tracking.png, compare_errors.png, compare_torques.png, compare_path.png,
    disturbance.png (those that apply)."""
    out = Path(out)
    made = [draw(results, out / f"compare_{kind}.png") for kind, draw in _JOINT_FIGURES]
    made.append(_path_figure(results, obstacle, out / "compare_path.png"))
    first = next(iter(results.values()), None)
    if first is not None:
        made.append(_disturbance_figure(first, out / "disturbance.png", results))
    return [p for p in made if p is not None]
