"""PNG plots of a run and of a comparison (matplotlib, Agg backend).

Per run: joint tracking q vs q_ref (2x2, like the paper's Figs 7/10), tracking errors, torques,
disturbance torques with the load mass (Figs 8/9), and the load's path in the plane with its
reference and the obstacle point (trajectory parameters x0, y0). For a comparison, the same
figures overlay the runs. A figure whose columns are missing from the result is skipped.
"""

from __future__ import annotations

from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402

from .dualarm_system import JOINTS, LOAD_MASS, Q, Q_REF, TAU, TAU_DIST, XY, XY_REF  # noqa: E402
from .results import Result  # noqa: E402

_STYLE = ({"color": "tab:blue"}, {"color": "tab:red", "linestyle": "--"},
          {"color": "tab:green", "linestyle": "-."})


def _joint_grid(title: str, ylabel: str):
    fig, axes = plt.subplots(2, 2, figsize=(10, 7), sharex=True)
    fig.suptitle(title)
    for j, ax in zip(JOINTS, axes.flat):
        ax.set_title(f"joint {j}")
        ax.set_ylabel(ylabel)
        ax.grid(True, alpha=0.3)
    for ax in axes[1]:
        ax.set_xlabel("time [s]")
    return fig, axes.flat


def _save(fig, path: Path) -> Path:
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def _joint_figure(runs: dict, kind: str, path: Path) -> Path | None:
    names = {"tracking": (Q, "joint tracking", "angle [rad]"),
             "errors": (Q, "tracking error e = q - q_ref", "error [rad]"),
             "torques": (TAU, "control torque", "torque [N m]")}
    pattern, title, ylabel = names[kind]
    needed = [pattern.format(j) for j in JOINTS]
    if kind != "torques":
        needed += [Q_REF.format(j) for j in JOINTS]
    runs = {n: r for n, r in runs.items() if r.has(*needed) and len(r) >= 2}
    if not runs:
        return None
    fig, axes = _joint_grid(title, ylabel)
    for j, ax in zip(JOINTS, axes):
        for (name, r), style in zip(runs.items(), _STYLE):
            label = f" ({name})" if len(runs) > 1 else ""
            if kind == "tracking":
                ax.plot(r.time, r[Q.format(j)], lw=1.2, label=f"q{j}{label}", **style)
            elif kind == "errors":
                ax.plot(r.time, r[Q.format(j)] - r[Q_REF.format(j)], lw=1.0,
                        label=f"e{j}{label}", **style)
            else:
                ax.plot(r.time, r[TAU.format(j)], lw=0.8, label=f"tau{j}{label}", **style)
        if kind == "tracking":
            r = next(iter(runs.values()))
            ax.plot(r.time, r[Q_REF.format(j)], color="black", lw=0.9, linestyle=":",
                    label=f"q{j}_ref")
        ax.legend(fontsize=8, loc="best")
    return _save(fig, path)


def _disturbance_figure(r: Result, path: Path) -> Path | None:
    if not r.has(*[TAU_DIST.format(j) for j in JOINTS], LOAD_MASS) or len(r) < 2:
        return None
    fig, (ax1, ax2) = plt.subplots(2, 1, figsize=(9, 6), sharex=True,
                                   gridspec_kw={"height_ratios": [2, 1]})
    for j in JOINTS:
        ax1.plot(r.time, r[TAU_DIST.format(j)], lw=1.0, label=f"T_d{j}")
    ax1.set_ylabel("disturbance torque [N m]")
    ax1.legend(fontsize=8, ncol=4)
    ax1.set_title("joint disturbances and load mass")
    ax2.plot(r.time, r[LOAD_MASS], color="black", lw=1.2)
    ax2.set_ylabel("load mass [kg]")
    ax2.set_xlabel("time [s]")
    for ax in (ax1, ax2):
        ax.grid(True, alpha=0.3)
    return _save(fig, path)


def _path_figure(runs: dict, obstacle: tuple | None, path: Path) -> Path | None:
    runs = {n: r for n, r in runs.items() if r.has(*XY) and len(r) >= 2}
    if not runs:
        return None
    fig, ax = plt.subplots(figsize=(7, 6))
    ref = next((r for r in runs.values() if r.has(*XY_REF)), None)
    if ref is not None:
        ax.plot(ref[XY_REF[0]], ref[XY_REF[1]], color="black", lw=1.0, linestyle=":",
                label="reference path")
    for (name, r), style in zip(runs.items(), _STYLE):
        ax.plot(r[XY[0]], r[XY[1]], lw=1.2, label=f"load ({name})" if len(runs) > 1
                else "load", **style)
        ax.plot(r[XY[0]][0], r[XY[1]][0], "o", ms=4, color=style["color"])
    if obstacle is not None:
        ax.plot(*obstacle, marker="X", ms=10, color="tab:orange", linestyle="none",
                label=f"obstacle ({obstacle[0]:g}, {obstacle[1]:g}) m")
    ax.set_xlabel("x [m]")
    ax.set_ylabel("y [m]")
    ax.set_aspect("equal", adjustable="datalim")
    ax.grid(True, alpha=0.3)
    ax.legend(fontsize=8)
    ax.set_title("load centre in the plane")
    return _save(fig, path)


def write_run_plots(result: Result, out: Path, obstacle: tuple | None = None) -> list:
    """tracking.png, errors.png, torques.png, disturbance.png, path.png (those that apply)."""
    out = Path(out)
    runs = {"run": result}
    made = [_joint_figure(runs, k, out / f"{k}.png") for k in ("tracking", "errors", "torques")]
    made += [_disturbance_figure(result, out / "disturbance.png"),
             _path_figure(runs, obstacle, out / "path.png")]
    return [p for p in made if p is not None]


def write_compare_plots(results: dict, out: Path, obstacle: tuple | None = None) -> list:
    """compare_tracking.png, compare_errors.png, compare_torques.png, compare_path.png."""
    out = Path(out)
    made = [_joint_figure(results, k, out / f"compare_{k}.png")
            for k in ("tracking", "errors", "torques")]
    made.append(_path_figure(results, obstacle, out / "compare_path.png"))
    first = next(iter(results.values()), None)
    if first is not None:
        made.append(_disturbance_figure(first, out / "disturbance.png"))
    return [p for p in made if p is not None]
