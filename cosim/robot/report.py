"""What a run tells its user in words: the summary line, the compare table, the run labels.

- ``summary_line(result, out)``: the one line ``python -m cosim run`` prints: status, the
  carry-phase max |e| per joint [rad], the settling time per joint [s], the peak |tau| per
  joint [N m], the wall time and how fast that was against real time.
- ``compare_table(results, case)``: compare.md, a row per metric (both windows, whole run and
  carry, for max |e| and RMSE) and a column per run, and the ratio of every other run to the
  reference run (FNN-BSMC when it ran, else the first) for the carry-phase errors.
- ``run_label``, ``status_text``, ``controller_name``: the titles shared by the plots and the
  HTML reports (``cosim.robot.html_report``).

Everything reads ``result.metrics`` (docs/interface.md §7) and copes with a result that lacks
the robot's metrics (a test-double system) or that failed, showing "–" for a missing value.
"""

from __future__ import annotations

from pathlib import Path

from ..engine.errors import Interrupted
from ..engine.progress import speed_text

#: The run the compare ratios divide by, when it ran.
REFERENCE = "fnn-bsmc"

#: (metrics key, label, ratio to the reference?) of the per-joint rows of compare.md.
PER_JOINT = (("max_abs_error_carry", "max |e| carry [rad]", True),
             ("rmse_carry", "RMSE carry [rad]", True),
             ("max_abs_error_carry_time", "time of max |e| carry [s]", False),
             ("max_abs_error", "max |e| [rad]", False),
             ("rmse", "RMSE [rad]", False),
             ("settling_time", "settling time [s]", False),
             ("iae", "IAE [rad s]", False),
             ("peak_torque", "peak |tau| [N m]", False),
             ("peak_torque_carry", "peak |tau| carry [N m]", False),
             ("chattering_per_joint", "chattering [N m/s]", False))
#: (metrics key, label) of the whole-robot rows.
SCALAR = (("control_effort", "control effort [N² m² s]"),
          ("chattering", "chattering, all joints [N m/s]"),
          ("min_slip_margin", "min slip margin [N]"), ("wall_time_s", "wall time [s]"),
          ("real_time_factor", "real-time factor [1]"))


# --- labels ----------------------------------------------------------------------------------
def controller_name(result, fallback: str = "") -> str:
    """The controller as run: 'fnn-bsmc', 'bsmc' or an FMU's file name."""
    name = str(result.metrics.get("controller") or fallback)
    return Path(name).name if name.lower().endswith(".fmu") else name


def outcome(result) -> str:
    """"ok", "interrupted" (SIGINT or SIGTERM stopped the run: its error is an Interrupted,
    its status "interrupted at t=... (SIGINT)") or "failed"."""
    status = str(result.metrics.get("status", result.status))
    if status == "ok":
        return "ok"
    if isinstance(getattr(result, "error", None), Interrupted) or \
            status.startswith("interrupted "):
        return "interrupted"
    return "failed"


def status_text(result) -> str:
    """"ok", or "failed at t = 0.512 s" / "interrupted at t = 0.512 s" (where it stopped)."""
    kind = outcome(result)
    if kind == "ok":
        return "ok"
    stopped = result.metrics.get("stopped_at_s")
    if stopped is None and len(result):
        stopped = float(result.time[-1])
    return kind if stopped is None else f"{kind} at t = {stopped:.3f} s"


def run_label(runs: dict) -> str:
    """"Case 2 · fnn-bsmc · gauss-seidel · ok" for one run, or the runs side by side."""
    first = next(iter(runs.values()))
    m = first.metrics
    parts = [f"Case {m['case']}"] if m.get("case") is not None else []
    names = [controller_name(r, n if len(runs) > 1 else "") for n, r in runs.items()]
    parts += [" vs ".join(n for n in names if n)] if any(names) else []
    if m.get("algorithm"):
        parts.append(str(m["algorithm"]))
    if len(runs) == 1 or all(r.ok for r in runs.values()):
        parts.append(status_text(first))
    else:
        parts.append(", ".join(f"{n} {status_text(r)}" for n, r in zip(names, runs.values())))
    return " · ".join(parts)


# --- numbers ---------------------------------------------------------------------------------
def fmt(value, digits: int = 4) -> str:
    """A number with ``digits`` significant digits; "–" for None or a non-number."""
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        return "–" if value is None else str(value)
    if 10 ** digits <= abs(value) < 1e7:
        return f"{value:.0f}"
    return f"{value:.{digits}g}"


def _joint_values(metrics: dict, key: str) -> list | None:
    values = metrics.get(key)
    return values if isinstance(values, list) else None


def summary_line(result, out) -> str:
    """One line: "<out>: ok; carry max |e| [rad] ...; settling [s] ...; peak |tau| [N m] ...;
    1.40 s wall, x5.7 real time" (a failed run: its status message first)."""
    m = result.metrics
    status = " ".join(str(m.get("status", result.status)).split())
    parts = [status if outcome(result) != "failed" else f"failed: {status}"]
    for key, label, unit in (("max_abs_error_carry", "carry max |e|", "rad"),
                             ("settling_time", "settling", "s"),
                             ("peak_torque", "peak |tau|", "N m")):
        values = _joint_values(m, key)
        if values is not None:
            parts.append(f"{label} [{unit}] " + " ".join(fmt(v, 3) for v in values))
    wall = m.get("wall_time_s", result.wall_time_s)
    if isinstance(wall, (int, float)):
        speed = speed_text(m.get("real_time_factor"))
        parts.append(f"{wall:.2f} s wall" + (f", {speed}" if speed else ""))
    return f"{out}: " + "; ".join(parts)


# --- the compare table -----------------------------------------------------------------------
def reference_name(names: list) -> str | None:
    """The run the ratios divide by: FNN-BSMC when it ran, else the first; None for one run."""
    if len(names) < 2:
        return None
    return REFERENCE if REFERENCE in names else names[0]


def _ratio(num, den) -> str:
    ok = all(isinstance(v, (int, float)) and not isinstance(v, bool) for v in (num, den))
    return fmt(num / den, 3) if ok and den != 0 else "–"


def compare_rows(results: dict) -> tuple:
    """(header, rows) of the compare table, plain text cells: a column per run, then a
    "other / reference" column per other run, filled on the carry-phase error rows."""
    names = list(results)
    ref = reference_name(names)
    others = [n for n in names if n != ref] if ref is not None else []
    header = ["metric", *names, *[f"{n} / {ref}" for n in others]]
    rows = []
    for key, label, with_ratio in PER_JOINT:
        columns = {n: _joint_values(results[n].metrics, key) for n in names}
        if not any(columns.values()):
            continue
        for j in range(4):
            cell = {n: (v[j] if v is not None and j < len(v) else None)
                    for n, v in columns.items()}
            ratios = [_ratio(cell[n], cell[ref]) if with_ratio else "" for n in others]
            rows.append([f"{label} joint {j + 1}", *[fmt(cell[n]) for n in names], *ratios])
    for key, label in SCALAR:
        rows.append([label, *[fmt(results[n].metrics.get(key)) for n in names],
                     *[""] * len(others)])
    rows.append(["status", *[" ".join(str(results[n].status).split()) for n in names],
                 *[""] * len(others)])
    return header, rows


def windows_note(results: dict) -> str:
    """What the windows and the ratio columns mean, for the compare table."""
    first = next(iter(results.values()), None)
    t_grasp = (first.info or {}).get("t_grasp") if first is not None else None
    grasp = "t_grasp" if t_grasp is None else f"t_grasp = {t_grasp:g} s"
    note = (f"Whole run: every sample from t = 0 to the stop time. Carry: the samples from "
            f"{grasp} to the stop time. Settling time: on the approach, before t_grasp.")
    ref = reference_name(list(results))
    if ref is not None:
        note += (f" A ratio column divides that run's carry-phase error by {ref}'s "
                 f"(above 1: {ref} tracks better).")
    return note


def compare_table(results: dict, case: int) -> str:
    """Markdown: a row per metric (per joint for the joint metrics), a column per run.

    The table is tabulate's "pipe" format (GitHub's), with the cells' text kept as it is
    (no number parsing) and the value columns aligned right. tabulate does not escape a "|"
    inside a cell, which would split it ("max |e|"): that is done here."""
    from tabulate import tabulate   # here, not at import: cosim.robot.api imports this module

    header, rows = compare_rows(results)
    cells = [[text.replace("|", r"\|") for text in row] for row in [header, *rows]]
    table = tabulate(cells[1:], headers=cells[0], tablefmt="pipe", disable_numparse=True,
                     colalign=["left"] + ["right"] * (len(header) - 1))
    return "\n".join([f"# Case {case}: " + " vs ".join(results), "", windows_note(results), "",
                      table]) + "\n"
