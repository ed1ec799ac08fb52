"""report.html of a run and of a compare: one self-contained page each.

The page needs nothing but itself: the plots are embedded as base64 PNG data URIs, the style
is inline, and the only links are relative ones to the files next to it (result.csv, ...).
It shows the run's label and status, what ran (case, controller, algorithm, clock, engine,
step, stop time, overrides, from ``result.metrics``), the command that produced it, the
metrics tables and every plot it was given. Labels and numbers come from ``cosim.robot.report``.

The page is the Jinja2 template ``templates/report.html.j2`` (package data), rendered with
autoescaping on every value and ``StrictUndefined`` (a name the template lacks is an error,
not an empty string). This module only gathers the values: plain text and numbers.
"""

from __future__ import annotations

import base64
import functools
from pathlib import Path

from ..engine.progress import speed_text
from .report import (PER_JOINT, SCALAR, compare_rows, controller_name, fmt, outcome, run_label,
                     windows_note)

#: The result files linked when they are next to the page.
_FILES = ("result.csv", "metrics.json", "compare.md", "system.ssp")
TEMPLATE = "report.html.j2"


@functools.cache
def _template():
    import jinja2   # here, not at import: cosim.robot.api imports this module

    env = jinja2.Environment(loader=jinja2.PackageLoader(__package__, "templates"),
                             autoescape=True, undefined=jinja2.StrictUndefined,
                             trim_blocks=True, lstrip_blocks=True, keep_trailing_newline=True)
    return env.get_template(TEMPLATE)


def _table(header: list, rows: list) -> dict:
    return {"header": header, "rows": rows}


def _status(result, name: str = "") -> dict:
    kind = outcome(result)      # an interrupted run's status says "interrupted at t=..."
    return {"ok": result.ok, "name": name, "kind": kind,
            "text": f"failed: {result.status}" if kind == "failed" else result.status}


def _settings_rows(result, t_grasp=None) -> list:
    m = result.metrics
    rows = [["case", m.get("case")], ["controller", controller_name(result) or None],
            ["algorithm", m.get("algorithm")], ["clock", m.get("clock")],
            ["engine", m.get("engine")], ["step size [s]", m.get("step_size")],
            ["stop time [s]", m.get("stop_time")], ["t_grasp [s]", t_grasp]]
    overrides = m.get("overrides") or {}
    rows.append(["overrides", ", ".join(f"{k}={v}" for k, v in overrides.items()) or "none"])
    return [[k, fmt(v, 6)] for k, v in rows]


def _run_tables(result) -> list:
    m = result.metrics
    joint_rows = [[label, *[fmt(v) for v in m[key][:4]]] for key, label, _ in PER_JOINT
                  if isinstance(m.get(key), list)]
    tables = []
    if joint_rows:
        tables.append(_table(["metric", "joint 1", "joint 2", "joint 3", "joint 4"], joint_rows))
    scalar_rows = [[label, fmt(m.get(key))] for key, label in SCALAR if key in m]
    if isinstance(m.get("wall_time_per_step_us"), (int, float)):
        scalar_rows.append(["wall time per step [µs]", fmt(m["wall_time_per_step_us"])])
    if isinstance(m.get("stopped_at_s"), (int, float)):
        scalar_rows.append(["last recorded time [s]", fmt(m["stopped_at_s"], 6)])
    speed = speed_text(m.get("real_time_factor"))
    if speed:
        scalar_rows.append(["speed", speed])
    tables.append(_table(["whole robot, run", "value"], scalar_rows))
    return tables


def _figures(plot_files: list) -> list:
    """[{name, data (base64 text) or None, error}] of the plots, in order."""
    figures = []
    for path in map(Path, plot_files):
        try:
            data, error = base64.b64encode(path.read_bytes()).decode("ascii"), None
        except OSError as exc:
            data, error = None, exc
        figures.append({"name": path.name, "data": data, "error": error})
    return figures


def _files(out: Path, extra: list = ()) -> list:
    return [(name, name) for name in _FILES if (out / name).is_file()] + list(extra)


def _write(out: Path, **page) -> Path:
    page = {"label": "", "statuses": [], "settings": None, "metrics": None, "note": "",
            **page}
    path = out / "report.html"
    path.write_text(_template().render(page), encoding="utf-8")
    return path


def write_run_report(result, out: Path, plot_files: list, command: str | None = None) -> Path:
    """Write out/report.html for one run; return its path."""
    out = Path(out)
    t_grasp = (result.info or {}).get("t_grasp")
    return _write(out, title=run_label({"run": result}), statuses=[_status(result)],
                  settings=_table(["setting", "value"], _settings_rows(result, t_grasp)),
                  command=command, metrics=_run_tables(result),
                  note=windows_note({"run": result}), figures=_figures(plot_files),
                  files=_files(out))


def write_compare_report(results: dict, out: Path, plot_files: list,
                         command: str | None = None, case=None) -> Path:
    """Write out/report.html for a compare (runs in ``out/<name>/``); return its path."""
    out = Path(out)
    title = (f"Case {case}: " if case is not None else "") + " vs ".join(results)
    runs = []
    for name in results:
        page = out / name / "report.html"
        runs.append((f"{name}/report.html" if page.is_file() else f"{name}/",
                     f"{name}: its own report and files"))
    first = next(iter(results.values()), None)
    extra = {}
    if first is not None:
        settings = [row for row in _settings_rows(first, (first.info or {}).get("t_grasp"))
                    if row[0] != "controller"]
        extra = dict(label=run_label(results),
                     statuses=[_status(r, name) for name, r in results.items()],
                     settings=_table(["setting", "value"], settings),
                     metrics=[_table(*compare_rows(results))], note=windows_note(results))
    return _write(out, title=title, command=command, figures=_figures(plot_files),
                  files=_files(out, runs), **extra)
