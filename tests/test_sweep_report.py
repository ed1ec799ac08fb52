"""cosim.sweeps.report on a synthetic sweep: summary.md's counts, statistics and worst runs, and
the figures.

The sweep is written here, in the layout of cosim.sweeps.sweep's runs.csv and sweep.json: two
controllers (bsmc lacks controller.gamma, so its cells are empty), two grid axes and one random
axis, a failed, a crashed and a rejected run, and settling times left empty (not settled). The
expected statistics are computed here from the rows as written, with sorted-list arithmetic
(linear interpolation between order statistics), not with numpy.
"""

from __future__ import annotations

import csv
import json
import math
import random
import re

import pytest

from cosim.sweeps.report import STATUSES, load_sweep, summary_text, write_sweep_report

JOINTS = (1, 2, 3, 4)
METRICS = ("max_abs_error_carry", "rmse_carry", "settling_time", "peak_torque",
           "max_abs_error", "rmse", "iae")
SCALARS = ("control_effort", "chattering", "min_slip_margin", "real_time_factor")
VARY = {"disturbance.scenario": "grid([1, 2])", "controller.gamma": "grid([50, 100, 200])",
        "plant.m[1]": "relative(0.2)"}
DRAWS = 4
#: (run, controller) -> status and message of the runs that did not finish.
BAD = {(3, "fnn-bsmc"): ("failed", "plant.doStep failed at t=5.2 s: no solution | grasp"),
       (7, "bsmc"): ("crashed", "the FMU crashed the simulation process (SIGSEGV)"),
       (11, "bsmc"): ("rejected", "controller.gamma: value refused")}
#: (run, controller, joint) whose settling time is empty (did not settle).
UNSETTLED = {(0, "fnn-bsmc", 2), (5, "bsmc", 1), (9, "bsmc", 4), (17, "bsmc", 3)}


def _rows() -> list:
    rng = random.Random(4)
    rows, run = [], 0
    for scenario in (1, 2):
        for gamma in (50, 100, 200):
            for _ in range(DRAWS):
                m1 = 1.0 + rng.uniform(-0.2, 0.2)
                for c, scale in (("fnn-bsmc", 1.0), ("bsmc", 3.0)):
                    status, message = BAD.get((run, c), ("ok", ""))
                    row = {"run": run, "controller": c, "disturbance.scenario": scenario,
                           "controller.gamma": float(gamma) if c == "fnn-bsmc" else None,
                           "plant.m[1]": m1, "status": status, "message": message,
                           "warnings": ""}
                    for name in METRICS:
                        for j in JOINTS:
                            value = scale * scenario * m1 * rng.uniform(0.5, 1.5) * {
                                "settling_time": 0.3, "peak_torque": 10.0}.get(name, 0.004)
                            row[f"{name}[{j}]"] = None if status != "ok" or \
                                (name == "settling_time" and (run, c, j) in UNSETTLED) \
                                else value
                    row.update((k, rng.random()) for k in SCALARS)
                    row["wall_time_s"] = 1.5
                    rows.append(row)
                run += 1
    return rows


def _write(folder, rows, vary=VARY, spec_file=True):
    folder.mkdir(parents=True, exist_ok=True)
    header = ["run", "controller", *vary, "status", "message", "warnings",
              *[f"{n}[{j}]" for n in METRICS for j in JOINTS], *SCALARS, "wall_time_s"]
    with open(folder / "runs.csv", "w", newline="") as f:
        writer = csv.writer(f)
        writer.writerow(header)
        for row in rows:
            writer.writerow(["" if row.get(h) is None else
                             repr(row[h]) if isinstance(row[h], float) else str(row[h])
                             for h in header])
    if spec_file:
        spec = {"samples": DRAWS, "seed": 0, "vary": dict(vary),
                "base": {"case": 2, "controller": ["fnn-bsmc", "bsmc"], "stop_time": 8.0}}
        (folder / "sweep.json").write_text(json.dumps({"hash": "x", "spec": spec}))
    return folder


def ref_percentile(values: list, p: float) -> float:
    """Linear interpolation between the order statistics; inf if it touches an inf."""
    xs = sorted(values)
    rank = (len(xs) - 1) * p / 100.0
    lo = math.floor(rank)
    hi = min(lo + 1, len(xs) - 1)
    if math.isinf(xs[lo]) or (rank > lo and math.isinf(xs[hi])):
        return math.inf
    return xs[lo] + (xs[hi] - xs[lo]) * (rank - lo)


def _shown(value: float) -> str:
    return "not settled" if math.isinf(value) else f"{value:.3g}"


def _worst(row: dict, name: str) -> float:
    values = [row[f"{name}[{j}]"] for j in JOINTS]
    if name == "settling_time":
        values = [math.inf if v is None else v for v in values]
    return max(values)


def _cells(line: str) -> list:
    """The cells of a Markdown table line: split at the pipes that are not escaped."""
    return [c.strip() for c in re.split(r"(?<!\\)\|", line.strip())[1:-1]]


def _tables(text: str) -> list:
    """Every Markdown table of ``text``: its lines' cells, the separator line left out."""
    tables, current = [], None
    for line in text.splitlines() + [""]:
        if line.startswith("|"):
            current = [] if current is None else current
            current.append(_cells(line))
        elif current is not None:
            tables.append(current[:1] + current[2:])
            current = None
    return tables


def _table_row(text: str, first_cell: str) -> list:
    for cells in (row for table in _tables(text) for row in table):
        if cells[0] == first_cell:
            return cells[1:]
    raise AssertionError(f"no row {first_cell!r} in summary.md")


@pytest.fixture(scope="module")
def report(tmp_path_factory):
    rows = _rows()
    folder = _write(tmp_path_factory.mktemp("sweeps") / "study", rows)
    paths = write_sweep_report(folder, folder / "report")
    return rows, paths, (folder / "report" / "summary.md").read_text()


def test_files_written(report):
    _, paths, _ = report
    names = [p.name for p in paths]
    assert names == ["summary.md", "sweep_distributions.png", "sweep_sensitivity.png",
                     "sweep_heatmap.png"]
    for path in paths[1:]:
        assert path.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n", path
        assert path.stat().st_size > 10_000, path


def test_every_table_is_a_well_formed_markdown_table(report):
    # GitHub's table rule: a header line, a separator line of dashes per column, rows with as
    # many cells as the header; a blank line ends the table.
    _, _, text = report
    lines, n_tables = text.splitlines() + [""], 0
    for k, line in enumerate(lines):
        if line.startswith("|") and not lines[k - 1].startswith("|"):
            n_tables += 1
            width = len(_cells(line))
            assert re.fullmatch(r"\|(\s*:?-{3,}:?\s*\|){%d}" % width, lines[k + 1]), lines[k + 1]
            end = next(j for j in range(k, len(lines)) if not lines[j].startswith("|"))
            assert all(len(_cells(row)) == width for row in lines[k:end]), lines[k:end]
            assert lines[end] == "", lines[end]
    # runs, key metrics, paired, the confidence intervals and the paired comparison
    # (cosim.sweeps.statistics), two worst-runs tables, unfinished
    assert n_tables == 8


def test_run_counts(report):
    rows, _, text = report
    assert "48 runs; 2 controller(s); base case 2; samples 4; seed 0" in text
    assert "grid axes disturbance.scenario, controller.gamma" in text
    assert _table_row(text, "controller") == ["runs", *STATUSES, "success rate"]
    for c in ("fnn-bsmc", "bsmc"):
        mine = [r for r in rows if r["controller"] == c]
        counts = [str(sum(r["status"] == s for r in mine)) for s in STATUSES]
        ok = sum(r["status"] == "ok" for r in mine)
        assert _table_row(text, c) == [str(len(mine)), *counts, f"{100 * ok / len(mine):.1f} %"]
    assert _table_row(text, "fnn-bsmc")[:5] == ["24", "23", "1", "0", "0"]
    assert _table_row(text, "bsmc")[:5] == ["24", "22", "0", "1", "1"]


@pytest.mark.parametrize("name, label, unit", [("max_abs_error_carry", "carry max \\|e\\|", "rad"),
                                               ("settling_time", "settling time", "s"),
                                               ("peak_torque", "peak \\|tau\\|", "N m"),
                                               ("rmse_carry", "carry RMSE", "rad")])
def test_statistics_over_the_joints_and_per_joint(report, name, label, unit):
    rows, _, text = report
    for joint in (None, *JOINTS):
        first = f"{label}, max over joints [{unit}]" if joint is None else \
            f"{label} joint {joint} [{unit}]"
        cells = _table_row(text, first)
        for k, c in enumerate(("fnn-bsmc", "bsmc")):
            ok = [r for r in rows if r["controller"] == c and r["status"] == "ok"]
            values = [_worst(r, name) if joint is None else
                      (math.inf if r[f"{name}[{joint}]"] is None else r[f"{name}[{joint}]"])
                      for r in ok]
            expected = [_shown(ref_percentile(values, 50)), _shown(ref_percentile(values, 95)),
                        _shown(max(values))]
            assert cells[3 * k:3 * k + 3] == expected, (first, c)


def test_not_settled(report):
    _, _, text = report
    # bsmc: 3 of its 22 ok runs did not settle on a joint: the 95th percentile (rank 19.95 of
    # 0..21) reaches them, the median does not; fnn-bsmc's one unsettled run is its worst only.
    cells = _table_row(text, "settling time, max over joints [s]")
    assert cells[1] != "not settled" and cells[2] == "not settled"
    assert cells[3] != "not settled" and cells[4:] == ["not settled", "not settled"]
    assert "bsmc: 3 of 22 ok runs did not settle on at least one joint." in text
    assert "fnn-bsmc: 1 of 23 ok runs did not settle on at least one joint." in text


def test_worst_runs(report):
    rows, _, text = report
    section = text.split("## The 5 worst runs")[1].split("## Runs that did not finish")[0]
    for c in ("fnn-bsmc", "bsmc"):
        ok = [r for r in rows if r["controller"] == c and r["status"] == "ok"]
        worst = sorted(ok, key=lambda r: _worst(r, "max_abs_error_carry"), reverse=True)[:5]
        part = section.split(f"### {c}\n")[1].split("###")[0]
        assert _table_row(part, "") == [f"run {r['run']}" for r in worst]
        cells = _table_row(part, "carry max \\|e\\| [rad] (joint)")
        for cell, r in zip(cells, worst):
            errors = [r[f"max_abs_error_carry[{j}]"] for j in JOINTS]
            assert cell == f"{max(errors):.3g} (joint {errors.index(max(errors)) + 1})"
        assert _table_row(part, "`plant.m[1]` relative(0.2)") == \
            [f"{r['plant.m[1]']:.4g}" for r in worst]
        gamma = _table_row(part, "`controller.gamma` grid([50, 100, 200])")
        assert gamma == ([f"{r['controller.gamma']:.4g}" for r in worst] if c == "fnn-bsmc"
                         else [""] * 5)


def test_unfinished_runs_listed(report):
    _, _, text = report
    section = text.split("## Runs that did not finish")[1]
    for (run, c), (status, message) in BAD.items():
        assert [str(run), c, status, message.replace("|", "\\|")] in _tables(section)[0]


def test_many_variables_split_the_sensitivity_figures(tmp_path):
    rows, rng = _rows(), random.Random(1)
    vary = {**VARY, **{f"plant.b[{j}]": "relative(0.2)" for j in JOINTS}}     # 7 variables
    for r in rows:
        r.update((f"plant.b[{j}]", 0.2 * rng.uniform(0.8, 1.2)) for j in JOINTS)
    names = [p.name for p in write_sweep_report(_write(tmp_path / "s", rows, vary), tmp_path)]
    assert names == ["summary.md", "sweep_distributions.png", "sweep_sensitivity.png",
                     "sweep_sensitivity_2.png", "sweep_heatmap.png"]


def test_without_sweep_json_the_varied_columns_are_read_from_the_header(tmp_path):
    folder = _write(tmp_path / "s", _rows(), spec_file=False)
    paths = write_sweep_report(folder / "runs.csv", tmp_path / "out")
    text = (tmp_path / "out" / "summary.md").read_text()
    assert "3 varied variable(s)." in text           # no grid axes known without the spec
    assert [p.name for p in paths] == ["summary.md", "sweep_distributions.png",
                                       "sweep_sensitivity.png"]


def test_no_ok_run_gives_the_summary_only(tmp_path):
    rows = [{**r, "status": "failed", "message": "x"} for r in _rows()[:4]]
    paths = write_sweep_report(_write(tmp_path / "s", rows), tmp_path / "out")
    assert [p.name for p in paths] == ["summary.md"]
    text = paths[0].read_text()
    assert "No ok run." in text
    assert _table_row(text, "fnn-bsmc") == ["2", "0", "2", "0", "0", "0", "0.0 %"]   # + timeout


def _order(text: str) -> list:
    """The controllers of summary.md's runs table, in its order."""
    [table] = _tables(text.split("## Runs\n")[1].split("##")[0])
    return [cells[0] for cells in table[1:]]


def test_controllers_follow_the_spec_not_the_order_the_rows_finished(tmp_path):
    rows = _rows()
    late_first = [r for r in rows if r["controller"] == "bsmc"] + \
        [r for r in rows if r["controller"] == "fnn-bsmc"]
    text = summary_text(load_sweep(_write(tmp_path / "a", late_first)))
    assert _order(text) == ["fnn-bsmc", "bsmc"]
    assert _table_row(text, "metric")[::3] == ["fnn-bsmc median", "bsmc median"]
    # An FMU path is its stem in runs.csv; without sweep.json the names are sorted.
    folder = _write(tmp_path / "b", rows)
    doc = json.loads((folder / "sweep.json").read_text())
    doc["spec"]["base"]["controller"] = ["/x/bsmc.fmu", "fnn-bsmc"]
    (folder / "sweep.json").write_text(json.dumps(doc))
    assert _order(summary_text(load_sweep(folder))) == ["bsmc", "fnn-bsmc"]
    assert _order(summary_text(load_sweep(_write(tmp_path / "c", rows, spec_file=False)))) == \
        ["bsmc", "fnn-bsmc"]


def test_paired_statistics_over_the_samples_where_every_controller_is_ok(tmp_path):
    # bsmc fails on fnn-bsmc's hardest sample: fnn-bsmc's own ok runs keep it, the paired
    # table leaves that sample out for both, as the samples where any controller is not ok.
    rows, key = _rows(), "max_abs_error_carry"
    hard = max((r for r in rows if r["controller"] == "fnn-bsmc" and r["status"] == "ok"),
               key=lambda r: _worst(r, key))["run"]
    for r in rows:
        if (r["run"], r["controller"]) == (hard, "bsmc"):
            r.update(status="failed", message="diverged")
    text = summary_text(load_sweep(_write(tmp_path / "s", rows)))
    dropped = {run for run, _ in BAD} | {hard}
    paired = text.split("## Key metrics, paired: ")[1].split("## The 5 worst runs")[0]
    assert paired.startswith(f"the {24 - len(dropped)} samples where every controller is ok\n")
    assert f"{len(dropped)} of 24 samples are left out" in paired
    for name, label, unit in (("max_abs_error_carry", "carry max \\|e\\|", "rad"),
                              ("settling_time", "settling time", "s")):
        for joint in (None, *JOINTS):
            first = f"{label}, max over joints [{unit}]" if joint is None else \
                f"{label} joint {joint} [{unit}]"
            cells = _table_row(paired, first)
            for k, c in enumerate(("fnn-bsmc", "bsmc")):
                ok = [r for r in rows if r["controller"] == c and r["status"] == "ok"
                      and r["run"] not in dropped]
                values = [_worst(r, name) if joint is None else math.inf if
                          r[f"{name}[{joint}]"] is None else r[f"{name}[{joint}]"] for r in ok]
                assert cells[3 * k:3 * k + 3] == [_shown(ref_percentile(values, 50)),
                                                  _shown(ref_percentile(values, 95)),
                                                  _shown(max(values))], (first, c)
    # fnn-bsmc's own worst is the sample bsmc failed on; paired, its worst is a lesser one.
    own = _table_row(text, "carry max \\|e\\|, max over joints [rad]")[2]
    hardest = next(r for r in rows if (r["run"], r["controller"]) == (hard, "fnn-bsmc"))
    assert own == _shown(_worst(hardest, key)) != _table_row(
        paired, "carry max \\|e\\|, max over joints [rad]")[2]
    # One controller: no paired table (it would be the same).
    alone = summary_text(load_sweep(_write(tmp_path / "one", [r for r in rows
                                                              if r["controller"] == "bsmc"])))
    assert "paired" not in alone
