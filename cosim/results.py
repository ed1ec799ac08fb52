"""The result of a run: the recorded table, its status and its metrics; CSV and JSON writers.

One table (a float64 array of shape (rows, columns), column 0 = ``time``) feeds the CSV file,
the metrics and the plots. CSV values are written with ``repr`` (the shortest string that
round-trips), so reading the file back gives the same float64 values bit for bit.
"""

from __future__ import annotations

import json
import math
from pathlib import Path
from typing import Any, Iterable, Sequence

import numpy as np

class Result:
    """Recorded rows of a run.

    Parameters
    ----------
    columns : names, ``time`` first, then ``instance.variable``.
    data : (rows, len(columns)) float64 array.
    status : "ok" or the failure message ("controller.doStep failed at t=0.512 s: ...").
    wall_time_s : wall-clock time of the run [s].
    """

    def __init__(self, columns: Sequence[str], data: np.ndarray, status: str = "ok",
                 wall_time_s: float | None = None, metrics: dict | None = None):
        data = np.asarray(data, dtype=float)
        if data.ndim != 2 or data.shape[1] != len(columns) or columns[0] != "time":
            raise ValueError(f"data of shape {data.shape} does not match {len(columns)} "
                             f"columns starting with 'time'")
        self.columns = tuple(columns)
        self.data = data
        self.data.setflags(write=False)
        self._index = {c: i for i, c in enumerate(self.columns)}
        self.status = status
        self.wall_time_s = wall_time_s
        self.metrics = dict(metrics or {})
        #: Set by the API: the parameters and options of the run, for reports.
        self.info: dict = {}
        #: The CosimError that stopped the run, or None.
        self.error: Exception | None = None

    @property
    def ok(self) -> bool:
        return self.status == "ok"

    @property
    def time(self) -> np.ndarray:
        """(rows,) communication points [s]."""
        return self.data[:, 0]

    def __getitem__(self, name: str) -> np.ndarray:
        """(rows,) values of one column, e.g. ``result["plant.q[1]"]``."""
        try:
            return self.data[:, self._index[name]]
        except KeyError:
            raise KeyError(f"no column {name!r} in the result") from None

    def __contains__(self, name: str) -> bool:
        return name in self._index

    def __len__(self) -> int:
        return self.data.shape[0]

    def vector(self, pattern: str, indices: Iterable[int] | None = None) -> np.ndarray:
        """(rows, n) array of ``pattern.format(i)`` for i in indices, e.g. "plant.q[{}]".

        ``indices`` None: i = 1, 2, ... as long as the column exists (a structured vector).
        """
        if indices is None:
            indices = []
            while pattern.format(len(indices) + 1) in self._index:
                indices.append(len(indices) + 1)
            if not indices:
                raise KeyError(f"no column {pattern.format(1)!r} in the result")
        return np.column_stack([self[pattern.format(i)] for i in indices])

    def has(self, *names: str) -> bool:
        return all(n in self._index for n in names)

    def __repr__(self) -> str:
        span = f"t={self.time[0]:g}..{self.time[-1]:g} s" if len(self) else "no rows"
        return f"Result({len(self)} rows, {len(self.columns)} columns, {span}, {self.status!r})"

    # --- files
    def write_csv(self, path: str | Path) -> Path:
        """Write ``time`` and every column at full precision (repr: exact round trip)."""
        path = Path(path)
        with open(path, "w", newline="\n") as f:
            f.write(",".join(self.columns) + "\n")
            for row in self.data.tolist():
                f.write(",".join(map(repr, row)) + "\n")
        return path

    @classmethod
    def read_csv(cls, path: str | Path) -> "Result":
        """Read a file written by ``write_csv`` (status unknown: "ok")."""
        with open(path) as f:
            columns = f.readline().strip().split(",")
            rows = [[float(v) for v in line.split(",")] for line in f if line.strip()]
        return cls(columns, np.array(rows, dtype=float).reshape(len(rows), len(columns)))

    def write_metrics(self, path: str | Path) -> Path:
        """Write ``status`` and the metrics as JSON (non-finite numbers as null)."""
        path = Path(path)
        doc = {"status": self.status, **{k: v for k, v in self.metrics.items()
                                         if k != "status"}}
        path.write_text(json.dumps(_json_safe(doc), indent=2) + "\n")
        return path


def _json_safe(value: Any) -> Any:
    if isinstance(value, dict):
        return {str(k): _json_safe(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [_json_safe(v) for v in value]
    if isinstance(value, (np.floating, float)):
        return float(value) if math.isfinite(value) else None
    if isinstance(value, np.integer):
        return int(value)
    return value


def run_metrics(result: Result) -> dict:
    """The metrics of any run: status, wall time [s], real-time factor, last time [s]."""
    wall = result.wall_time_s
    simulated = float(result.time[-1] - result.time[0]) if len(result) else 0.0
    metrics: dict = {"status": result.status, "wall_time_s": wall,
                     "real_time_factor": simulated / wall if wall else None}
    if len(result):
        metrics["stopped_at_s"] = float(result.time[-1])
    n = len(result) - 1
    if wall and n > 0:
        metrics["wall_time_per_step_us"] = 1e6 * wall / n
    return metrics
