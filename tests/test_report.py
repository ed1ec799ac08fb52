"""What the user reads: the summary line, compare.md and the self-contained report.html."""

from __future__ import annotations

import base64
import re
import tomllib
from html.parser import HTMLParser
from pathlib import Path

import numpy as np
import pytest
from test_plots import failed_result, synthetic_result

from cosim.robot import plots

from cosim.engine.progress import speed_text
from cosim.robot import html_report, report
from cosim.engine.results import Result, run_metrics


def _result(metrics: dict, status: str = "ok") -> Result:
    r = Result(["time", "clock.t"], np.column_stack([np.arange(3.0), np.arange(3.0)]),
               status=status)
    r.metrics = {"status": status, **metrics}
    return r


# --- the summary line ------------------------------------------------------------------------
def test_summary_line_of_an_ok_run():
    r = _result({"max_abs_error_carry": [0.0054912, 0.006, 0.00182, 0.1234567],
                 "max_abs_error": [0.1, 0.1, 0.1, 0.1],
                 "settling_time": [0.365, None, 0.0, 0.2014],
                 "peak_torque": [13.37, 8.934, 10.84, 9.62],
                 "wall_time_s": 1.4031, "real_time_factor": 5.71})
    line = report.summary_line(r, "results")
    assert line.startswith("results: ok; ") and "\n" not in line
    assert "carry max |e| [rad] 0.00549 0.006 0.00182 0.123" in line
    assert "settling [s] 0.365 – 0 0.201" in line
    assert "peak |tau| [N m] 13.4 8.93 10.8 9.62" in line
    assert "1.40 s wall, x5.7 real time" in line
    assert "0.1 0.1" not in line                     # the whole-run max |e| is not the figure


def test_summary_line_of_a_failed_run():
    status = "controller.doStep failed at t=0.512 s: deliberate\nfailure"
    r = _result({"max_abs_error_carry": [None] * 4, "settling_time": [None] * 4,
                 "peak_torque": [1.0, 2.0, 3.0, 4.0], "wall_time_s": 0.2,
                 "real_time_factor": 2.56, "stopped_at_s": 0.512}, status=status)
    line = report.summary_line(r, "out")
    assert line.startswith("out: failed: controller.doStep failed at t=0.512 s: deliberate "
                           "failure; ")
    assert "carry max |e| [rad] – – – –" in line and "settling [s] – – – –" in line
    assert "\n" not in line


def test_summary_line_without_robot_metrics():
    """A test-double system: no tracking metrics, only the run's."""
    r = Result(["time", "clock.t"], np.column_stack([np.arange(11.0), np.arange(11.0)]),
               wall_time_s=40.0)
    r.metrics = run_metrics(r)
    line = report.summary_line(r, "o")
    assert line == "o: ok; 40.00 s wall, x0.25 real time"
    empty = _result({}, status="controller.instantiate failed at t=0 s: boom")
    assert report.summary_line(empty, "o") == ("o: failed: controller.instantiate failed at "
                                               "t=0 s: boom")


@pytest.mark.parametrize("factor, text", [
    (64.2, "x64 real time"), (6.04, "x6.0 real time"), (1.0, "x1.0 real time"),
    (0.25, "x0.25 real time"), (0.1, "x0.10 real time"), (0.004, "250x slower than real time"),
    (0.0004, "2500x slower than real time"), (None, ""), (0.0, "")])
def test_speed_text(factor, text):
    assert speed_text(factor) == text
    assert "x0.00" not in speed_text(factor)


# --- compare.md ------------------------------------------------------------------------------
def _rows(table: str) -> dict:
    """{first cell: other cells} of a Markdown table, the header's under "metric"."""
    rows = {}
    for line in table.splitlines():
        if line.startswith("| ") and not line.startswith("|---"):
            cells = [c.strip() for c in re.split(r"(?<!\\)\|", line)[1:-1]]
            rows[cells[0]] = cells[1:]
    return rows


def test_compare_table_has_both_windows_peak_torque_and_the_ratio():
    fnn, bsmc = synthetic_result("fnn-bsmc", error=0.01), synthetic_result("bsmc", error=0.3)
    table = report.compare_table({"fnn-bsmc": fnn, "bsmc": bsmc}, 2)
    assert table.startswith("# Case 2: fnn-bsmc vs bsmc\n")
    rows = _rows(table)
    assert rows["metric"] == ["fnn-bsmc", "bsmc", "bsmc / fnn-bsmc"]
    for j in range(1, 5):
        for label in (r"max \|e\| carry [rad]", "RMSE carry [rad]", r"max \|e\| [rad]",
                      "RMSE [rad]", r"peak \|tau\| [N m]", r"peak \|tau\| carry [N m]",
                      "settling time [s]"):
            assert f"{label} joint {j}" in rows, (label, j)
        for key, label in (("max_abs_error_carry", r"max \|e\| carry [rad]"),
                           ("rmse_carry", "RMSE carry [rad]")):
            a, b = fnn.metrics[key][j - 1], bsmc.metrics[key][j - 1]
            assert rows[f"{label} joint {j}"] == [f"{a:.4g}", f"{b:.4g}", f"{b / a:.3g}"]
        # the ratio is only given for the carry-phase errors
        assert rows[f"RMSE [rad] joint {j}"][2] == ""
        assert rows[fr"peak \|tau\| [N m] joint {j}"][:2] == [
            f"{fnn.metrics['peak_torque'][j - 1]:.4g}", f"{bsmc.metrics['peak_torque'][j - 1]:.4g}"]
    assert "t_grasp = 2 s" in table
    assert rows["status"] == ["ok", "ok", ""]


def test_compare_ratio_is_bsmc_over_fnn_bsmc_in_any_order_and_absent_for_one_run():
    fnn, bsmc = synthetic_result("fnn-bsmc"), synthetic_result("bsmc", error=0.2)
    table = report.compare_table({"bsmc": bsmc, "fnn-bsmc": fnn}, 2)
    assert _rows(table)["metric"] == ["bsmc", "fnn-bsmc", "bsmc / fnn-bsmc"]
    one = report.compare_table({"fnn-bsmc": fnn}, 2)
    assert _rows(one)["metric"] == ["fnn-bsmc"] and " / " not in one


def test_compare_table_with_a_failed_run_and_a_test_double():
    double = _result({"wall_time_s": 0.1, "real_time_factor": 30.0})
    table = report.compare_table({"fnn-bsmc": failed_result(), "x": double}, 1)
    rows = _rows(table)
    assert rows[r"max \|e\| carry [rad] joint 1"] == ["–", "–", "–"]
    assert rows["status"][0] == "controller.doStep failed at t=0.512 s: deliberate"


# --- report.html -----------------------------------------------------------------------------
def _assert_self_contained(page: str, plot_files: list) -> None:
    assert "http://" not in page and "https://" not in page
    assert 'src="file' not in page and "<link" not in page and "<script" not in page
    sources = re.findall(r'src="([^"]*)"', page)
    assert all(s.startswith("data:image/png;base64,") for s in sources), sources
    assert len(sources) == len(plot_files)
    for path in plot_files:
        assert base64.b64encode(path.read_bytes()).decode("ascii") in page, path.name


def test_run_report_is_self_contained_and_holds_the_metrics(tmp_path):
    r = synthetic_result("fnn-bsmc")
    r.write_csv(tmp_path / "result.csv")
    made = plots.write_run_plots(r, tmp_path, (0.0, 0.6))
    command = "python -m cosim run --case 2 --set plant.m[1]=1.2 --out <here>"
    path = html_report.write_run_report(r, tmp_path, made, command)
    assert path == tmp_path / "report.html" and path.is_file()
    page = path.read_text(encoding="utf-8")
    _assert_self_contained(page, made)
    assert len(made) == 5
    assert "python -m cosim run --case 2 --set plant.m[1]=1.2 --out &lt;here&gt;" in page
    assert "Case 2 · fnn-bsmc · gauss-seidel · ok" in page
    for word in ("gauss-seidel", "step-count", "fmpy", "plant.m[1]=1.2", "max |e| carry [rad]",
                 "RMSE carry [rad]", "peak |tau| [N m]", "settling time [s]"):
        assert word in page, word
    for value in r.metrics["max_abs_error_carry"] + r.metrics["rmse_carry"]:
        assert f"<td>{value:.4g}</td>" in page
    assert '<a href="result.csv">' in page


def test_run_report_of_a_failed_run_without_plots(tmp_path):
    r = failed_result()
    page = html_report.write_run_report(r, tmp_path, [], None).read_text(encoding="utf-8")
    assert "failed at t = 0.512 s" in page
    assert "controller.doStep failed at t=0.512 s: deliberate" in page
    assert "not recorded" in page and "no plots" in page


def test_compare_report(tmp_path):
    runs = {"fnn-bsmc": synthetic_result("fnn-bsmc"), "bsmc": synthetic_result("bsmc", 3, 0.3)}
    (tmp_path / "bsmc").mkdir()
    (tmp_path / "bsmc" / "report.html").write_text("")
    made = plots.write_compare_plots(runs, tmp_path, (0.0, 0.6))
    path = html_report.write_compare_report(runs, tmp_path, made, "python -m cosim compare", 2)
    page = path.read_text(encoding="utf-8")
    _assert_self_contained(page, made)
    assert "Case 2: fnn-bsmc vs bsmc" in page and "python -m cosim compare" in page
    assert "<th>bsmc / fnn-bsmc</th>" in page and "max |e| carry [rad] joint 4" in page
    assert '<a href="bsmc/report.html">' in page and '<a href="fnn-bsmc/">' in page


class _Page(HTMLParser):
    """The elements, attributes and text of a page, as a browser's parser sees them."""

    def __init__(self):
        super().__init__(convert_charrefs=True)
        self.tags, self.attrs, self.text = [], [], []

    def handle_starttag(self, tag, attrs):
        self.tags.append(tag)
        self.attrs += [name for name, _ in attrs]

    def handle_data(self, data):
        self.text.append(data)


#: Markup without a "/", so that it survives as a file name (controller FMU, plot).
HOSTILE = '<script>alert("x")<img src=x onerror=alert(1)>'


@pytest.mark.parametrize("where", ["controller", "override", "command", "status", "plot"])
def test_a_hostile_value_is_text_on_the_page(tmp_path, where):
    """A value with markup in it (a controller's file name, an override value, the command,
    a failure message, a plot's file name) reaches the page as text: html.parser (the oracle,
    not the code under test) finds no script element and no attribute the page does not
    write itself, and reads the value back in the text."""
    r = synthetic_result("fnn-bsmc")
    command, plot = None, tmp_path / "plot.png"
    if where == "controller":
        r.metrics["controller"] = f"{HOSTILE}.fmu"
    elif where == "override":
        r.metrics["overrides"] = {"plant.m[1]": HOSTILE}
    elif where == "command":
        command = f"python -m cosim run --set 'controller.name={HOSTILE}'"
    elif where == "status":
        r.status = r.metrics["status"] = f"controller.doStep failed at t=0.5 s: {HOSTILE}"
    else:
        plot = tmp_path / f'x" onerror="{HOSTILE}.png'
    plot.write_bytes(b"\x89PNG")
    for page in (html_report.write_run_report(r, tmp_path, [plot], command),
                 html_report.write_compare_report({"a": r, "b": synthetic_result("bsmc")},
                                                  tmp_path, [plot], command, 2)):
        parsed = _Page()
        parsed.feed(page.read_text(encoding="utf-8"))
        assert "script" not in parsed.tags and parsed.tags.count("img") == 1
        assert set(parsed.attrs) <= {"lang", "charset", "class", "alt", "src", "href"}
        assert any(HOSTILE in text for text in parsed.text), where


def test_pip_install_ships_every_cosim_package_and_the_template():
    """pyproject.toml names its packages one by one, so a non-editable install holds only
    those: every folder of cosim/ with an __init__.py must be listed, and the package data
    must match every template file (the oracle is the tree, not the loader)."""
    root = Path(__file__).resolve().parents[1]
    setup = tomllib.loads((root / "pyproject.toml").read_text())["tool"]["setuptools"]
    packages = {".".join(p.parent.relative_to(root).parts)
                for p in (root / "cosim").rglob("__init__.py")}
    assert packages <= set(setup["packages"]), packages - set(setup["packages"])
    templates = root / "cosim" / "robot" / "templates"
    shipped = {p for pattern in setup["package-data"]["cosim.robot"]
               for p in (root / "cosim" / "robot").glob(pattern)}
    assert html_report.TEMPLATE in {p.name for p in shipped}
    assert shipped == {p for p in templates.iterdir() if p.is_file()}
