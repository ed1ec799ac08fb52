"""What the user reads: the summary line, compare.md and the self-contained report.html."""

from __future__ import annotations

import base64
import re

import numpy as np
import pytest
from test_plots import failed_result, synthetic_result

from cosim.robot import plots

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
    assert report.speed_text(factor) == text
    assert "x0.00" not in report.speed_text(factor)


# --- compare.md ------------------------------------------------------------------------------
def _rows(table: str) -> dict:
    """{first cell: other cells} of a Markdown table."""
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
    assert "| metric | fnn-bsmc | bsmc | bsmc / fnn-bsmc |" in table
    rows = _rows(table)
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
    assert "| metric | bsmc | fnn-bsmc | bsmc / fnn-bsmc |" in table
    one = report.compare_table({"fnn-bsmc": fnn}, 2)
    assert "| metric | fnn-bsmc |\n" in one and " / " not in one.split("\n")[4]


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
