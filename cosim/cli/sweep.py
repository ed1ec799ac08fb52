"""``python -m cosim sweep SPEC.toml`` (docs/sweeps.md), a subcommand of cosim.cli.main.

    python -m cosim sweep SPEC.toml [--out DIR] [--executor serial|processes|dask]
        [--workers N] [--scheduler tcp://HOST:PORT] [--samples N] [--seed S] [--keep-runs]
        [--fmu-dir DIR] [--call-timeout S] [--max-wall S] [--no-report] [--quiet] [--debug]
    python -m cosim sweep --replot DIR

Exit status: 0 when every run has its row (failed runs are rows, not a failed sweep); 2 with
one line for a bad spec or option (unknown variable or distribution, lo > hi, samples <= 0, a
value the FMUs refuse, an unreachable scheduler, a folder holding another sweep, a sweep too
large for the memory or the disk, a --replot folder that is not a sweep's) before any run; 1
when runs.csv cannot be written; 130 (SIGINT) or 143 (SIGTERM) after keeping every finished
row, with the command that resumes. ``--out`` defaults to ``results/<spec stem>``
(as ``run`` writes to ``results/``).
"""

from __future__ import annotations

import csv
import json
from pathlib import Path

from ..engine.errors import ConfigurationError
from ..robot.system import DEFAULT_FMU_DIR
from .common import Parser, UsageError, add_executor_options, command_line, positive_int, seed
from .run import add_timeouts


def add_parser(sub, verbosity: Parser) -> None:
    """Add ``sweep`` to the subparsers ``sub``; ``verbosity`` holds --debug and --quiet."""
    p = sub.add_parser("sweep", help="run a parameter sweep (docs/sweeps.md)",
                       parents=[verbosity],
                       description="Run a parameter sweep: every sample of SPEC.toml with each "
                                   "controller, one row per run in DIR/runs.csv "
                                   "(docs/sweeps.md).")
    p.add_argument("spec", nargs="?", type=Path, help="the sweep spec (TOML)")
    add_executor_options(p)
    p.add_argument("--samples", type=positive_int, default=None,
                   help="random draws per grid point (replaces the spec's)")
    p.add_argument("--seed", type=seed, default=None, help="replaces the spec's seed")
    p.add_argument("--keep-runs", action="store_true",
                   help="also keep each run's result.csv and metrics.json in DIR/runs/")
    p.add_argument("--fmu-dir", type=Path, default=DEFAULT_FMU_DIR,
                   help=f"folder of the built FMUs (default {DEFAULT_FMU_DIR})")
    add_timeouts(p)
    p.add_argument("--no-report", action="store_true",
                   help="skip summary.md and the plots (cosim.sweeps.report) at the end")
    p.add_argument("--replot", type=Path, default=None, metavar="DIR",
                   help="rewrite the summary and plots of the sweep in DIR, run nothing")
    p.set_defaults(execute=_execute, interrupted=_resume)


def _resume(exc, args) -> str:
    """What the interrupted sweep's error line adds: where the rows are, how to resume."""
    argv = list(args.argv)
    if not any(a == "--out" or a.startswith("--out=") for a in argv):
        argv += ["--out", str(args.out)]
    kept = "" if getattr(exc, "done", None) is None else \
        f"; the finished rows are in {args.out / 'runs.csv'}"
    return f"{kept}; resume with: {command_line(argv)}"


def _execute(args) -> int:
    if args.replot is not None:
        if args.spec is not None:
            raise UsageError("--replot DIR takes no spec")
        return _replot(args.replot)
    if args.spec is None:
        raise UsageError("the sweep spec (SPEC.toml) is missing")
    from ..sweeps.sweep import sweep

    if args.out is None:
        args.out = Path("results") / args.spec.stem
    table = sweep(args.spec, out=args.out, executor=args.executor, workers=args.workers,
                  scheduler=args.scheduler, samples=args.samples, seed=args.seed,
                  keep_runs=args.keep_runs, fmu_dir=args.fmu_dir, quiet=args.quiet,
                  report=not args.no_report, call_timeout=args.call_timeout,
                  max_wall=args.max_wall)
    if not args.quiet:
        statuses = list(table["status"]) if len(table) else []
        counts = {s: statuses.count(s) for s in dict.fromkeys(statuses)}
        print(f"{args.out / 'runs.csv'}: {len(table)} runs: "
              + (", ".join(f"{n} {s}" for s, n in counts.items()) or "none"))
    return 0


def _replot(folder: Path) -> int:
    from ..sweeps.report import write_sweep_report

    check_sweep_folder(folder)
    write_sweep_report(folder / "runs.csv", folder)
    return 0


def check_sweep_folder(folder: Path) -> None:
    """A folder a sweep wrote, or ConfigurationError in one line: its sweep.json (JSON with the
    list of ``columns``) and its runs.csv, whose header is those columns."""
    meta, runs = folder / "sweep.json", folder / "runs.csv"
    if not folder.is_dir():
        raise ConfigurationError(f"--replot: {folder} " + ("is not a folder" if folder.exists()
                                                           else "does not exist"))
    for path in (meta, runs):
        if not path.is_file():
            raise ConfigurationError(f"--replot: {folder} is not a sweep's folder ({path.name} "
                                     f"is missing)")
    try:
        columns = json.loads(meta.read_text(encoding="utf-8")).get("columns")
    except (OSError, UnicodeDecodeError, ValueError, AttributeError) as exc:
        raise ConfigurationError(f"--replot: {meta} is not a sweep's sweep.json "
                                 f"({type(exc).__name__}: {exc})") from None
    if not isinstance(columns, list) or not columns:
        raise ConfigurationError(f"--replot: {meta} lists no columns: not a sweep's sweep.json")
    try:
        with open(runs, newline="", encoding="utf-8") as f:
            header = next(csv.reader(f), None)
    except (OSError, UnicodeDecodeError, csv.Error) as exc:
        raise ConfigurationError(f"--replot: cannot read {runs} as CSV ({exc})") from None
    if header != columns:
        raise ConfigurationError(f"--replot: {runs} does not have the header sweep.json gives "
                                 f"(it starts {', '.join((header or ['(empty)'])[:3])})")
