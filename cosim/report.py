"""The Markdown metrics table of ``python -m cosim compare``: one column per controller."""

from __future__ import annotations

PER_JOINT = (("rmse", "RMSE [rad]"), ("max_abs_error", r"max \|e\| [rad]"),
             ("settling_time", "settling time [s]"), ("iae", "IAE [rad s]"))
SCALAR = (("control_effort", "control effort [N² m² s]"), ("chattering", "chattering [N m/s]"),
          ("min_slip_margin", "min slip margin [N]"), ("wall_time_s", "wall time [s]"),
          ("real_time_factor", "real-time factor [1]"))


def _fmt(value) -> str:
    if value is None:
        return "–"
    if isinstance(value, float):
        return f"{value:.4g}"
    return str(value)


def compare_table(results: dict, case: int) -> str:
    """Markdown: a row per metric (per joint for the joint metrics), a column per run."""
    names = list(results)
    lines = [f"# Case {case}: " + " vs ".join(names), "",
             "| metric | " + " | ".join(names) + " |",
             "|---|" + "---|" * len(names)]
    for key, label in PER_JOINT:
        for j in range(4):
            cells = []
            for n in names:
                values = results[n].metrics.get(key)
                cells.append(_fmt(values[j]) if isinstance(values, list) and j < len(values)
                             else "–")
            lines.append(f"| {label} joint {j + 1} | " + " | ".join(cells) + " |")
    for key, label in SCALAR:
        value_cells = []
        for n in names:
            value = results[n].metrics.get(key)
            value_cells.append(_fmt(sum(value) if isinstance(value, list) else value))
        lines.append(f"| {label} | " + " | ".join(value_cells) + " |")
    lines.append("| status | " + " | ".join(results[n].status for n in names) + " |")
    return "\n".join(lines) + "\n"
