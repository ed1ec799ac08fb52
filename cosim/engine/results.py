"""The result of a run: the recorded table, its status and its metrics; CSV and JSON writers.

One table (a float64 array of shape (rows, columns), column 0 = ``time``) feeds the CSV file,
the metrics and the plots. CSV values are written with ``repr`` (the shortest string that
round-trips), so reading the file back gives the same float64 values bit for bit.
"""

from __future__ import annotations

import csv
import json
import math
from pathlib import Path
from typing import Any, Iterable, Sequence

import numpy as np

from .errors import ConfigurationError

#: Bytes one communication point costs beyond its row of float64: the time grid's two Python
#: float lists (t_k and h_k, 8-byte slot + 24-byte float each).
GRID_BYTES_PER_ROW = 64
#: Rows converted to text at once by ``write_csv``.
_CSV_CHUNK = 4096
#: The share of the available memory a run's tables may take.
MEMORY_SHARE = 0.8


def available_memory() -> int | None:
    """Bytes this process can still allocate: psutil's available memory (the kernel's
    MemAvailable), capped by the room left under this process's cgroup memory limit (a
    container's); None where neither can be read.

    psutil does not read cgroup limits (it reports the host's memory inside a container), so
    the limit files (v2 ``memory.max``, v1 ``memory.limit_in_bytes``) are read here."""
    import psutil   # here, not at import: the pytest plugin cosim.testing imports this module

    try:
        avail = int(psutil.virtual_memory().available)
    except (OSError, RuntimeError):   # no /proc (a sandbox): the cgroup may still say
        avail = None
    for limit_file, used_file in _cgroup_files():
        try:
            limit = Path(limit_file).read_text().strip()
            used = int(Path(used_file).read_text())
            if limit != "max" and int(limit) < 1 << 60:   # v1 writes a huge number for none
                room = int(limit) - used
                avail = room if avail is None else min(avail, room)
        except (OSError, ValueError):
            continue
    return avail


def _cgroup_files() -> list:
    """(limit, usage) files of this process's memory cgroups, v2 and v1 (/proc/self/cgroup),
    with the root of each hierarchy as a fallback (a container sees its own as the root)."""
    pairs = []
    try:
        lines = Path("/proc/self/cgroup").read_text().splitlines()
    except OSError:
        lines = []
    for line in lines:
        _, controllers, path = line.split(":", 2)
        if controllers == "":
            pairs.append((f"/sys/fs/cgroup{path}/memory.max",
                          f"/sys/fs/cgroup{path}/memory.current"))
        elif "memory" in controllers.split(","):
            pairs.append((f"/sys/fs/cgroup/memory{path}/memory.limit_in_bytes",
                          f"/sys/fs/cgroup/memory{path}/memory.usage_in_bytes"))
    pairs += [("/sys/fs/cgroup/memory.max", "/sys/fs/cgroup/memory.current"),
              ("/sys/fs/cgroup/memory/memory.limit_in_bytes",
               "/sys/fs/cgroup/memory/memory.usage_in_bytes")]
    return pairs


def size_text(n: float) -> str:
    """A byte count as text: 464 GB, 3.1 MB, 12 kB."""
    for unit, scale in (("TB", 1e12), ("GB", 1e9), ("MB", 1e6)):
        if n >= scale:
            return f"{n / scale:.3g} {unit}"
    return f"{n / 1e3:.3g} kB"


def check_table_fits(rows: int, columns: int, runs: int = 1) -> int:
    """Refuse up front (ConfigurationError, with the figures) a run whose recorded tables
    would not fit in memory; return the bytes they need.

    The table is float64, (rows, columns) per run; ``runs`` tables stay in memory at once (a
    compare keeps each controller's). Decision: refuse rather than stream to disk, because the
    metrics and plots need the whole table and a table this large is almost always a wrong
    stop time or step size.
    """
    need = runs * rows * (8 * columns + GRID_BYTES_PER_ROW)
    avail = available_memory()
    if avail is not None and need > MEMORY_SHARE * avail:
        what = f"{runs} tables need" if runs > 1 else "the table needs"
        raise ConfigurationError(
            f"the run would record {rows:,} rows x {columns} columns: {what} "
            f"{size_text(need)}, more than {MEMORY_SHARE:.0%} of the {size_text(avail)} "
            f"available; "
            f"shorten the stop time or lengthen the step size")
    return need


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
        """Write ``time`` and every column at full precision: each float as its ``repr``, the
        shortest string that round-trips, so reading gives the same bits.

        The csv module writes the header (a name with a comma or a quote gets quoted). The
        rows are the bytes ``csv.writer`` would write (it too writes a float as its repr, and a
        repr needs no quoting; tests/test_metrics.py checks the bytes against it), joined
        here because csv.writer's per-character scan made the 8001 x 60 table of an 8 s run
        40 % slower to write."""
        path = Path(path)
        with open(path, "w", newline="") as f:
            csv.writer(f, lineterminator="\n").writerow(self.columns)
            for start in range(0, len(self), _CSV_CHUNK):   # bounded memory for long runs
                f.write("".join(",".join(map(repr, row)) + "\n"
                                for row in self.data[start:start + _CSV_CHUNK].tolist()))
        return path

    @classmethod
    def read_csv(cls, path: str | Path) -> "Result":
        """Read a file written by ``write_csv`` (status unknown: "ok"); ValueError naming the
        file and line for one that is not such a table."""
        with open(path, newline="") as f:
            columns = next(csv.reader(f), None)
            if not columns:
                raise ValueError(f"{path}: empty, no header line")
            reader = csv.reader(f, quoting=csv.QUOTE_NONNUMERIC)   # unquoted cells: float
            try:
                rows = [row for row in reader if row]
            except ValueError as exc:
                raise ValueError(f"{path}: line {reader.line_num + 1}: {exc}") from None
        bad = next((i for i, row in enumerate(rows) if len(row) != len(columns)), None)
        if bad is not None:
            raise ValueError(f"{path}: a row of {len(rows[bad])} values under a header of "
                             f"{len(columns)} columns")
        try:
            return cls(columns, np.array(rows, dtype=float).reshape(len(rows), len(columns)))
        except ValueError as exc:   # a header that does not start with "time"
            raise ValueError(f"{path}: {exc}") from None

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
