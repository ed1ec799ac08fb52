"""Requirements of a sweep or tune spec (docs/sweeps.md, "Requirements"): metric bounds that a
run passes or fails.

A ``[requirements]`` table maps a metric to a bound:

    [requirements]
    settling_time = "<= 0.25"       # a per-joint metric: its maximum over the joints
    "peak_torque[2]" = "<= 15"      # one joint (1-based, as runs.csv's columns)
    min_slip_margin = ">= 0"        # a scalar metric of metrics.json

The metric names are metrics.json's keys (cosim.sweeps.executors.METRIC_COLUMNS: a per-joint
list ``name`` is the columns ``name[1]`` .. ``name[4]``). ``name`` of a per-joint metric is its
maximum over the joints, ``name[j]`` joint j. An empty value (None) counts as +inf for
``settling_time`` (the joint did not settle before the grasp, as cosim.sweeps.report counts it)
and as a miss for every other metric (it could not be measured). A run whose status is not
``ok`` misses every requirement.

``check(requirements, row)`` gives ``{"pass": bool, "failed": "a <= 1; b >= 0"}`` (the missed
requirements as written, joined by "; "), for a row of cosim.sweeps.executors (numbers) or of
runs.csv (text cells).
"""

from __future__ import annotations

import math
import re
from dataclasses import dataclass
from typing import Any, Mapping

from ..engine.errors import ConfigurationError
from .executors import METRIC_COLUMNS

__all__ = ["Requirement", "parse_requirements", "metric_names", "metric_value", "check",
           "RequirementError"]

_BOUND = re.compile(r"^\s*(<=|>=)\s*(\S+)\s*$")
_METRIC = re.compile(r"^([A-Za-z_]\w*)(?:\[(\d+)\])?$")
#: A missing value of these metrics means "never reached": +inf.
INF_WHEN_EMPTY = ("settling_time",)


class RequirementError(ConfigurationError):
    """A bad requirement or metric name (exit status 2); the message names the entry."""


def metric_names() -> dict:
    """{metric name: number of joints (0 for a scalar)} of runs.csv's metric columns."""
    out: dict = {}
    for column in METRIC_COLUMNS:
        name, _, rest = column.partition("[")
        out[name] = out.get(name, 0) + 1 if rest else 0
    return out


def parse_metric(text: Any, where: str) -> tuple:
    """``(name, joint)`` of a metric reference (joint None: the maximum over the joints, or a
    scalar metric); RequirementError naming ``where`` if the metric does not exist."""
    names = metric_names()
    match = _METRIC.match(text) if isinstance(text, str) else None
    if match is None or match.group(1) not in names:
        known = ", ".join(n for n in names if n != "stopped_at_s")
        raise RequirementError(f"{where}: unknown metric {text!r} (metrics.json's are {known}; "
                               f"a per-joint one as NAME or NAME[j])")
    name, joint = match.group(1), match.group(2)
    if joint is not None:
        n = names[name]
        if n == 0:
            raise RequirementError(f"{where}: {name} is one number per run, not per joint "
                                   f"(write {name} without [j])")
        if not 1 <= int(joint) <= n:
            raise RequirementError(f"{where}: joint {joint} of {name} does not exist "
                                   f"(joints 1 to {n})")
        return name, int(joint)
    return name, None


@dataclass(frozen=True)
class Requirement:
    """``metric`` (as written: ``name`` or ``name[j]``) ``op`` ("<=" or ">=") ``bound``."""

    metric: str
    name: str
    joint: int | None
    op: str
    bound: float

    @property
    def text(self) -> str:
        return f"{self.metric} {self.op} {self.bound!r}"

    def holds(self, value: float | None) -> bool:
        """Whether ``value`` (None: not measured) meets the bound."""
        if value is None or math.isnan(value):
            return False
        return value <= self.bound if self.op == "<=" else value >= self.bound

    def violation(self, value: float | None) -> float:
        """How far ``value`` is outside the bound (<= 0: met), Optuna's constraint convention;
        a missing value is +inf."""
        if value is None or math.isnan(value):
            return math.inf
        return value - self.bound if self.op == "<=" else self.bound - value


def parse_requirements(table: Any, where: str = "[requirements]") -> tuple:
    """The Requirements of a ``[requirements]`` table, in its order; RequirementError (one line
    naming the entry) for a bad metric or bound."""
    if not isinstance(table, Mapping):
        raise RequirementError(f"{where} must be a table, e.g. settling_time = \"<= 0.25\"")
    out = []
    for metric, text in table.items():
        entry = f"{where} {metric}"
        name, joint = parse_metric(metric, entry)
        match = _BOUND.match(text) if isinstance(text, str) else None
        if match is None:
            raise RequirementError(f"{entry} = {text!r}: expected a bound as a string, "
                                   f"\"<= NUMBER\" or \">= NUMBER\"")
        try:
            bound = float(match.group(2))
        except ValueError:
            bound = math.nan
        if not math.isfinite(bound):
            raise RequirementError(f"{entry} = {text!r}: {match.group(2)!r} is not a finite "
                                   f"number")
        out.append(Requirement(metric, name, joint, match.group(1), bound))
    return tuple(out)


def _number(cell: Any) -> float | None:
    if cell is None or cell == "" or isinstance(cell, bool):
        return None
    try:
        value = float(cell)
    except (TypeError, ValueError):
        return None
    return None if math.isnan(value) else value


def metric_value(row: Mapping, name: str, joint: int | None = None) -> float | None:
    """Metric ``name`` of a row (numbers or runs.csv text): joint ``joint``, the maximum over
    the joints (joint None, per-joint metric), or the scalar; None when not measured. An empty
    settling time is +inf (not settled); the maximum over the joints is None if any joint's
    value is missing (it cannot be bounded)."""
    n = metric_names()[name]
    columns = [name] if n == 0 else [f"{name}[{joint}]"] if joint else \
        [f"{name}[{j}]" for j in range(1, n + 1)]
    values = []
    for column in columns:
        value = _number(row.get(column))
        if value is None and name in INF_WHEN_EMPTY and column in row:
            value = math.inf
        if value is None:
            return None
        values.append(value)
    return max(values)


def check(requirements, row: Mapping) -> dict:
    """``{"pass": ..., "failed": ...}`` of ``row`` (module docstring)."""
    ok = row.get("status") == "ok"
    missed = [r.text for r in requirements
              if not ok or not r.holds(metric_value(row, r.name, r.joint))]
    return {"pass": not missed, "failed": "; ".join(missed)}
