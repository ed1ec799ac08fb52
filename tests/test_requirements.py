"""Requirements in a spec and the summary's confidence intervals (issue 24, docs/sweeps.md):
parsing, pass/failed against rows computed by hand, the Wilson interval against its textbook
formula, the bootstrap interval's behaviour, and a sweep whose rows carry pass and failed."""

from __future__ import annotations

import math
import re
import subprocess
import sys
import textwrap

import numpy as np
import pytest

from cosim.sweeps.requirements import (RequirementError, check, metric_value,
                                       parse_requirements)
from cosim.sweeps.spec import SpecError, load_spec
from cosim.sweeps.statistics import pass_rate_ci, quantile, quantile_ci


def _row(settle, peak, status="ok", slip=0.5):
    """A row as cosim.sweeps.executors makes it (numbers, None for not settled)."""
    row = {"status": status, "min_slip_margin": slip}
    row.update({f"settling_time[{j + 1}]": v for j, v in enumerate(settle)})
    row.update({f"peak_torque[{j + 1}]": v for j, v in enumerate(peak)})
    return row


REQS = {"settling_time": "<= 0.25", "peak_torque[2]": "<= 15", "min_slip_margin": ">= 0"}


def test_requirements_parse_in_order_with_their_bounds():
    reqs = parse_requirements(REQS)
    assert [(r.metric, r.name, r.joint, r.op, r.bound) for r in reqs] == [
        ("settling_time", "settling_time", None, "<=", 0.25),
        ("peak_torque[2]", "peak_torque", 2, "<=", 15.0),
        ("min_slip_margin", "min_slip_margin", None, ">=", 0.0)]
    assert parse_requirements({"rmse": " >=  -1e-3 "})[0].bound == -1e-3


@pytest.mark.parametrize("table, words", [
    ({"settling": "<= 0.25"}, ["[requirements] settling", "unknown metric 'settling'"]),
    ({"settling_time": "< 0.25"}, ["[requirements] settling_time", "<= NUMBER"]),
    ({"settling_time": 0.25}, ["[requirements] settling_time", "as a string"]),
    ({"settling_time": "<= fast"}, ["settling_time", "'fast' is not a finite number"]),
    ({"settling_time": "<= nan"}, ["settling_time", "not a finite number"]),
    ({"peak_torque[5]": "<= 15"}, ["peak_torque[5]", "joint 5", "joints 1 to 4"]),
    ({"peak_torque[0]": "<= 15"}, ["joint 0"]),
    ({"min_slip_margin[1]": ">= 0"}, ["min_slip_margin[1]", "one number per run"]),
])
def test_bad_requirements_are_one_line_naming_the_entry(table, words):
    with pytest.raises(RequirementError) as err:
        parse_requirements(table)
    text = str(err.value)
    assert "\n" not in text and all(w in text for w in words), text


def test_pass_and_failed_against_rows_computed_by_hand():
    reqs = parse_requirements(REQS)
    # max settling 0.24 <= 0.25, joint 2's peak 14.9 <= 15 (joint 1's 20 is not bounded), slip ok
    assert check(reqs, _row([0.24, 0.1, 0.0, 0.2], [20.0, 14.9, 3.0, 3.0])) == \
        {"pass": True, "failed": ""}
    # joint 4 settles at 0.26 > 0.25; joint 2 peaks at 15.5 > 15
    assert check(reqs, _row([0.2, 0.1, 0.0, 0.26], [1.0, 15.5, 3.0, 3.0])) == \
        {"pass": False, "failed": "settling_time <= 0.25; peak_torque[2] <= 15.0"}
    # a joint that did not settle (None) is +inf: misses the settling bound only
    assert check(reqs, _row([0.2, None, 0.0, 0.2], [1.0, 1.0, 1.0, 1.0])) == \
        {"pass": False, "failed": "settling_time <= 0.25"}
    # a slip margin below 0 misses ">= 0"; exactly on the bound passes
    assert check(reqs, _row([0.25] * 4, [15.0] * 4, slip=-1e-9))["failed"] == \
        "min_slip_margin >= 0.0"
    assert check(reqs, _row([0.25] * 4, [15.0] * 4, slip=0.0))["pass"] is True
    # a run that is not ok misses every requirement
    assert check(reqs, _row([0.1] * 4, [1.0] * 4, status="failed"))["failed"] == \
        "settling_time <= 0.25; peak_torque[2] <= 15.0; min_slip_margin >= 0.0"


def test_metric_values_of_csv_text_rows():
    row = {"status": "ok", "settling_time[1]": "0.3", "settling_time[2]": "",
           "settling_time[3]": "0.0", "settling_time[4]": "0.1",
           "peak_torque[1]": "2.5", "peak_torque[2]": "", "peak_torque[3]": "1",
           "peak_torque[4]": "1"}
    assert metric_value(row, "settling_time") == math.inf           # joint 2 not settled
    assert metric_value(row, "settling_time", 1) == 0.3
    assert metric_value(row, "peak_torque", 1) == 2.5
    assert metric_value(row, "peak_torque") is None                 # joint 2 not measured
    assert not parse_requirements({"peak_torque": "<= 100"})[0].holds(None)


def test_a_bad_requirement_in_a_sweep_spec_is_exit_2_with_one_line(tmp_path):
    spec = tmp_path / "s.toml"
    spec.write_text(textwrap.dedent("""
        [base]
        stop_time = 0.3
        [requirements]
        settling_time = "<= 0.25"
        peak_torq = "<= 15"
    """))
    with pytest.raises(SpecError, match=r"\[requirements\] peak_torq: unknown metric"):
        load_spec(spec)
    proc = subprocess.run([sys.executable, "-m", "cosim", "sweep", str(spec), "--out",
                           str(tmp_path / "out")], capture_output=True, text=True, timeout=120)
    assert proc.returncode == 2
    lines = proc.stderr.strip().splitlines()
    assert len(lines) == 1 and "peak_torq" in lines[0], proc.stderr


def test_the_spec_hash_is_unchanged_without_the_new_keys_and_changes_with_them():
    base = {"base": {"stop_time": 0.3}}
    plain = load_spec(base)
    assert "requirements" not in plain.canonical() and "sampling" not in plain.canonical()
    assert load_spec({**base, "requirements": {"rmse": "<= 1"}}).hash != plain.hash


# --- the intervals ---------------------------------------------------------------------------
@pytest.mark.parametrize("k, n", [(7, 20), (0, 10), (10, 10), (37, 40)])
def test_wilson_interval_against_the_textbook_formula(k, n):
    # Wilson (1927): (p + z^2/2n +- z sqrt(p(1-p)/n + z^2/4n^2)) / (1 + z^2/n), z the 97.5 %
    # normal quantile. Tolerance 1e-12: the same closed form, evaluated in another order.
    z, p = 1.959963984540054, k / n
    centre = (p + z * z / (2 * n)) / (1 + z * z / n)
    half = z * math.sqrt(p * (1 - p) / n + z * z / (4 * n * n)) / (1 + z * z / n)
    lo, hi = pass_rate_ci(k, n)
    assert lo == pytest.approx(max(centre - half, 0.0), abs=1e-12)
    assert hi == pytest.approx(min(centre + half, 1.0), abs=1e-12)
    assert math.isnan(pass_rate_ci(0, 0)[0])


def test_wilson_interval_hand_value():
    # 7 of 20: 0.35, the Wilson 95 % interval [0.1812, 0.5671] (hand computation of the formula
    # above, to 4 digits: the tolerance)
    lo, hi = pass_rate_ci(7, 20)
    assert (round(lo, 4), round(hi, 4)) == (0.1812, 0.5671)


def test_bootstrap_interval_of_a_quantile():
    rng = np.random.default_rng(1)
    x = rng.normal(10.0, 1.0, 200)
    lo, hi = quantile_ci(x, 0.5)
    # the median of 200 N(10, 1) draws: its standard error is about 1.2533 / sqrt(200) = 0.089,
    # so the 95 % interval is about +-0.17 wide around the sample median
    assert lo < quantile(x, 0.5) < hi and 0.1 < hi - lo < 0.6
    assert quantile_ci(x, 0.5) == (lo, hi)                        # a fixed seed: reproducible
    assert quantile_ci([3.0, 3.0, 3.0], 0.95) == (3.0, 3.0)
    assert all(math.isnan(v) for v in quantile_ci([1.0], 0.5))
    # 40 % not settled (+inf): the 95th percentile is inf, its interval ends at inf; the
    # inverted-CDF quantile is a sample value, never an interpolation with inf (no nan)
    y = np.r_[np.linspace(0.2, 0.3, 60), np.full(40, np.inf)]
    assert quantile(y, 0.95) == math.inf and quantile_ci(y, 0.95) == (math.inf, math.inf)
    lo, hi = quantile_ci(y, 0.5)
    assert 0.2 <= lo <= 0.3 and not math.isnan(hi)


# --- a sweep with requirements ---------------------------------------------------------------
def test_a_sweep_with_requirements_writes_pass_and_failed_and_the_summary(toy_dir, tmp_path):
    from cosim.sweeps.sweep import sweep

    spec = {"samples": 4, "seed": 3,
            "base": {"controller": ["fnn-bsmc", "bsmc"], "stop_time": 1.0, "step_size": 1e-2},
            "vary": {"controller.kp": "uniform(20, 200)"},
            "requirements": {"rmse[1]": "<= 0.05", "peak_torque": "<= 400"}}
    table = sweep(spec, out=tmp_path / "out", executor="serial", fmu_dir=toy_dir)
    assert table.columns[-2:] == ("pass", "failed")
    for row in table.rows:      # the oracle: the row's own metric columns, compared by hand
        missed = [text for text, ok in (
            ("rmse[1] <= 0.05", row["rmse[1]"] <= 0.05),
            ("peak_torque <= 400.0", max(row[f"peak_torque[{j}]"] for j in (1, 2, 3, 4))
             <= 400)) if not ok]
        assert row["status"] == "ok"
        assert row["pass"] == ("false" if missed else "true")
        assert row["failed"] == "; ".join(missed)
    text = (tmp_path / "out" / "summary.md").read_text()
    assert "## Requirements" in text and "95 % CI (Wilson)" in text
    assert "## Confidence intervals" in text and "## Paired comparison" in text
    # the paired comparison: in toy_dir both controllers are the same PD double and kp goes to
    # both, so every sample is a tie: 0 wins, 4 ties, every ratio exactly 1
    paired = [ln for ln in text.split("## Paired comparison")[1].splitlines()
              if ln.startswith("| fnn-bsmc vs bsmc") and "peak \\|tau\\|" in ln]
    cells = [c.strip() for c in re.split(r"(?<!\\)\|", paired[0].strip().strip("|"))]
    assert cells[2:5] == ["4", "0 of 4", "4"]
    quantiles = cells[5].split(" (")[0].split(", ")
    assert len(quantiles) == 3 and all(float(x) == 1.0 for x in quantiles)
    passed = sum(r["pass"] == "true" for r in table.rows if r["controller"] == "fnn-bsmc")
    lo, hi = pass_rate_ci(passed, 4)
    assert f"[{100 * lo:.1f} %, {100 * hi:.1f} %]" in text
