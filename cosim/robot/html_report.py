"""report.html of a run and of a compare: one self-contained page each.

The page needs nothing but itself: the plots are embedded as base64 PNG data URIs, the style
is inline, and the only links are relative ones to the files next to it (result.csv, ...).
It shows the run's label and status, what ran (case, controller, algorithm, clock, engine,
step, stop time, overrides, from ``result.metrics``), the command that produced it, the
metrics tables and every plot it was given. Labels and numbers come from ``cosim.robot.report``.
"""

from __future__ import annotations

import base64
import html
from pathlib import Path

from .report import (PER_JOINT, SCALAR, compare_rows, controller_name, fmt, run_label,
                     speed_text, windows_note)

_STYLE = """
body { font-family: system-ui, sans-serif; margin: 2em auto; max-width: 1700px; color: #222;
       padding: 0 1em; }
h1 { margin-bottom: 0.2em; } h2 { margin-top: 1.6em; border-bottom: 1px solid #ddd; }
.label { color: #555; margin-top: 0; }
.status { padding: 0.5em 0.8em; border-radius: 4px; font-weight: 600; }
.ok { background: #e6f4ea; color: #1e6b34; } .failed { background: #fde8e8; color: #a11; }
table { border-collapse: collapse; font-size: 0.92em; }
th, td { border: 1px solid #ccc; padding: 0.25em 0.6em; text-align: right; }
th:first-child, td:first-child { text-align: left; } th { background: #f3f3f3; }
pre { background: #f6f6f6; padding: 0.6em; overflow-x: auto; }
figure { margin: 1em 0; } figure img { max-width: 100%; border: 1px solid #eee; }
figcaption { color: #555; font-size: 0.9em; } .note { color: #555; font-size: 0.9em; }
"""

#: The result files linked when they are next to the page.
_FILES = ("result.csv", "metrics.json", "compare.md", "system.ssp")


def _e(value) -> str:
    return html.escape(str(value), quote=True)


def _table(header: list, rows: list) -> str:
    head = "<tr>" + "".join(f"<th>{_e(h)}</th>" for h in header) + "</tr>"
    body = "".join("<tr>" + "".join(f"<td>{_e(c)}</td>" for c in row) + "</tr>" for row in rows)
    return f"<table>{head}{body}</table>"


def _status_block(result, name: str = "") -> str:
    ok = result.ok
    who = f"{_e(name)}: " if name else ""
    text = "ok" if ok else f"failed: {result.status}"
    return f'<p class="status {"ok" if ok else "failed"}">{who}{_e(text)}</p>'


def _settings_rows(result, t_grasp=None) -> list:
    m = result.metrics
    rows = [["case", m.get("case")], ["controller", controller_name(result) or None],
            ["algorithm", m.get("algorithm")], ["clock", m.get("clock")],
            ["engine", m.get("engine")], ["step size [s]", m.get("step_size")],
            ["stop time [s]", m.get("stop_time")], ["t_grasp [s]", t_grasp]]
    overrides = m.get("overrides") or {}
    rows.append(["overrides", ", ".join(f"{k}={v}" for k, v in overrides.items()) or "none"])
    return [[k, fmt(v, 6)] for k, v in rows]


def _run_tables(result) -> str:
    m = result.metrics
    joint_rows = [[label, *[fmt(v) for v in m[key][:4]]] for key, label, _ in PER_JOINT
                  if isinstance(m.get(key), list)]
    parts = []
    if joint_rows:
        parts.append(_table(["metric", "joint 1", "joint 2", "joint 3", "joint 4"], joint_rows))
    scalar_rows = [[label, fmt(m.get(key))] for key, label in SCALAR if key in m]
    if isinstance(m.get("wall_time_per_step_us"), (int, float)):
        scalar_rows.append(["wall time per step [µs]", fmt(m["wall_time_per_step_us"])])
    if isinstance(m.get("stopped_at_s"), (int, float)):
        scalar_rows.append(["last recorded time [s]", fmt(m["stopped_at_s"], 6)])
    speed = speed_text(m.get("real_time_factor"))
    if speed:
        scalar_rows.append(["speed", speed])
    parts.append(_table(["whole robot, run", "value"], scalar_rows))
    return "\n".join(parts)


def _figures(plot_files: list) -> str:
    parts = []
    for path in map(Path, plot_files):
        try:
            data = base64.b64encode(path.read_bytes()).decode("ascii")
        except OSError as exc:
            parts.append(f'<p class="note">{_e(path.name)}: not readable ({_e(exc)})</p>')
            continue
        parts.append(f'<figure><img alt="{_e(path.name)}" src="data:image/png;base64,{data}">'
                     f"<figcaption>{_e(path.name)}</figcaption></figure>")
    return "\n".join(parts) or '<p class="note">no plots</p>'


def _command(command: str | None) -> str:
    if not command:
        return '<p class="note">not recorded (the run was started from Python)</p>'
    return f"<pre><code>{_e(command)}</code></pre>"


def _files(out: Path, extra: list = ()) -> str:
    links = [f'<li><a href="{_e(name)}">{_e(name)}</a></li>' for name in _FILES
             if (out / name).is_file()]
    links += [f'<li><a href="{_e(href)}">{_e(text)}</a></li>' for href, text in extra]
    return f"<ul>{''.join(links)}</ul>" if links else '<p class="note">none</p>'


def _page(title: str, body: list) -> str:
    return ("<!DOCTYPE html>\n<html lang=\"en\"><head><meta charset=\"utf-8\">"
            f"<title>{_e(title)}</title><style>{_STYLE}</style></head>\n<body>\n"
            + "\n".join(body) + "\n</body></html>\n")


def write_run_report(result, out: Path, plot_files: list, command: str | None = None) -> Path:
    """Write out/report.html for one run; return its path."""
    out = Path(out)
    t_grasp = (result.info or {}).get("t_grasp")
    label = run_label({"run": result})
    body = [f"<h1>{_e(label)}</h1>", _status_block(result),
            "<h2>What ran</h2>", _table(["setting", "value"], _settings_rows(result, t_grasp)),
            "<h2>Command</h2>", _command(command),
            "<h2>Metrics</h2>", _run_tables(result),
            f'<p class="note">{_e(windows_note({"run": result}))}</p>',
            "<h2>Plots</h2>", _figures(plot_files),
            "<h2>Files</h2>", _files(out)]
    path = out / "report.html"
    path.write_text(_page(label, body), encoding="utf-8")
    return path


def write_compare_report(results: dict, out: Path, plot_files: list,
                         command: str | None = None, case=None) -> Path:
    """Write out/report.html for a compare (runs in ``out/<name>/``); return its path."""
    out = Path(out)
    title = (f"Case {case}: " if case is not None else "") + " vs ".join(results)
    first = next(iter(results.values()), None)
    body = [f"<h1>{_e(title)}</h1>"]
    if first is not None:
        body.append(f'<p class="label">{_e(run_label(results))}</p>')
        body += [_status_block(r, name) for name, r in results.items()]
        settings = [row for row in _settings_rows(first, (first.info or {}).get("t_grasp"))
                    if row[0] != "controller"]
        body += ["<h2>What ran</h2>", _table(["setting", "value"], settings)]
    body += ["<h2>Command</h2>", _command(command)]
    if first is not None:
        header, rows = compare_rows(results)
        body += ["<h2>Metrics</h2>", _table(header, rows),
                 f'<p class="note">{_e(windows_note(results))}</p>']
    body += ["<h2>Plots</h2>", _figures(plot_files)]
    runs = []
    for name in results:
        page = out / name / "report.html"
        runs.append((f"{name}/report.html" if page.is_file() else f"{name}/",
                     f"{name}: its own report and files"))
    body += ["<h2>Files</h2>", _files(out, runs)]
    path = out / "report.html"
    path.write_text(_page(title, body), encoding="utf-8")
    return path
