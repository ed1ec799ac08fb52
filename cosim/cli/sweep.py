"""``python -m cosim sweep SPEC.toml`` (docs/sweeps.md); cosim.cli.main hands ``sweep`` here.

    python -m cosim sweep SPEC.toml [--out DIR] [--executor serial|processes|dask]
        [--workers N] [--scheduler tcp://HOST:PORT] [--samples N] [--seed S] [--keep-runs]
        [--fmu-dir DIR] [--no-report] [--quiet] [--debug]
    python -m cosim sweep --replot DIR

Exit status: 0 when every run has its row (failed runs are rows, not a failed sweep); 2 with
one line for a bad spec or option (unknown variable or distribution, lo > hi, samples <= 0, a
value the FMUs refuse, an unreachable scheduler, a folder holding another sweep) before any
run; 1 when runs.csv cannot be written; 130 (SIGINT) or 143 (SIGTERM) after keeping every
finished row, with the command that resumes. ``--out`` defaults to ``results/<spec stem>``
(as ``run`` writes to ``results/``).
"""

from __future__ import annotations

import argparse
import logging
import shlex
import sys
from pathlib import Path

from ..engine.errors import ConfigurationError, CosimError, Interrupted, OutputError, exit_status
from .common import fail


class _UsageError(Exception):
    pass


class _Parser(argparse.ArgumentParser):
    def error(self, message: str):
        raise _UsageError(message)


def _positive_int(text: str) -> int:
    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r} is not a whole number") from None
    if value <= 0:
        raise argparse.ArgumentTypeError(f"{text!r} must be > 0")
    return value


def _seed(text: str) -> int:
    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r} is not a whole number") from None
    if value < 0:
        raise argparse.ArgumentTypeError(f"{text!r} must be >= 0")
    return value


def build_parser() -> argparse.ArgumentParser:
    from ..robot.system import DEFAULT_FMU_DIR
    from ..sweeps.executors import EXECUTORS

    p = _Parser(prog="python -m cosim sweep",
                description="Run a parameter sweep: every sample of SPEC.toml with each "
                            "controller, one row per run in DIR/runs.csv (docs/sweeps.md).")
    p.add_argument("spec", nargs="?", type=Path, help="the sweep spec (TOML)")
    p.add_argument("--out", type=Path, default=None,
                   help="output folder; the same folder and spec resume (default "
                        "results/<spec stem>)")
    p.add_argument("--executor", choices=EXECUTORS, default="processes",
                   help="serial (this process), processes (default: a local pool) or dask")
    p.add_argument("--workers", type=_positive_int, default=None,
                   help="worker processes (default: one per core)")
    p.add_argument("--scheduler", default=None, metavar="tcp://HOST:PORT",
                   help="a running dask scheduler (default with --executor dask: a local "
                        "cluster)")
    p.add_argument("--samples", type=_positive_int, default=None,
                   help="random draws per grid point (replaces the spec's)")
    p.add_argument("--seed", type=_seed, default=None, help="replaces the spec's seed")
    p.add_argument("--keep-runs", action="store_true",
                   help="also keep each run's result.csv and metrics.json in DIR/runs/")
    p.add_argument("--fmu-dir", type=Path, default=DEFAULT_FMU_DIR,
                   help=f"folder of the built FMUs (default {DEFAULT_FMU_DIR})")
    p.add_argument("--no-report", action="store_true",
                   help="skip summary.md and the plots (cosim.sweeps.report) at the end")
    p.add_argument("--replot", type=Path, default=None, metavar="DIR",
                   help="rewrite the summary and plots of the sweep in DIR, run nothing")
    p.add_argument("--quiet", action="store_true", help="no progress bar or summary")
    p.add_argument("--debug", action="store_true", help="tracebacks")
    return p


def _resume_command(argv: list, out: Path) -> str:
    args = list(argv)
    if not any(a == "--out" or a.startswith("--out=") for a in args):
        args += ["--out", str(out)]
    return " ".join(["python -m cosim sweep", *map(shlex.quote, args)])


def _replot(folder: Path) -> int:
    try:
        from ..sweeps.report import write_sweep_report
    except ModuleNotFoundError as exc:
        if exc.name != f"{__package__}.sweep_report":
            raise
        raise ConfigurationError("--replot: the sweep report (cosim.sweeps.report) is not "
                                 "installed") from None
    runs = folder / "runs.csv"
    if not runs.is_file():
        raise ConfigurationError(f"--replot: {runs} does not exist")
    write_sweep_report(runs, folder)
    return 0


def _execute(args, argv: list) -> int:
    from ..sweeps.sweep import sweep

    if args.replot is not None:
        if args.spec is not None:
            raise _UsageError("--replot DIR takes no spec")
        return _replot(args.replot)
    if args.spec is None:
        raise _UsageError("the sweep spec (SPEC.toml) is missing")
    out = args.out if args.out is not None else Path("results") / args.spec.stem
    try:
        table = sweep(args.spec, out=out, executor=args.executor, workers=args.workers,
                      scheduler=args.scheduler, samples=args.samples, seed=args.seed,
                      keep_runs=args.keep_runs, fmu_dir=args.fmu_dir, quiet=args.quiet,
                      report=not args.no_report)
    except Interrupted as exc:
        done = getattr(exc, "done", None)
        kept = "" if done is None else f"; the finished rows are in {out / 'runs.csv'}"
        return _fail(exit_status(exc), f"{exc}{kept}; resume with: "
                     f"{_resume_command(argv, out)}", args.debug)
    if not args.quiet:
        statuses = list(table["status"]) if len(table) else []
        counts = {s: statuses.count(s) for s in dict.fromkeys(statuses)}
        print(f"{out / 'runs.csv'}: {len(table)} runs: "
              + (", ".join(f"{n} {s}" for s, n in counts.items()) or "none"))
    return 0


def main(argv: list | None = None) -> int:
    argv = sys.argv[1:] if argv is None else list(argv)
    debug = "--debug" in argv
    logging.basicConfig(level=logging.DEBUG if debug else logging.CRITICAL + 1,
                        format="%(levelname)s %(name)s: %(message)s", stream=sys.stderr)
    try:
        args = build_parser().parse_args(argv)
        return _execute(args, argv)
    except _UsageError as exc:
        return _fail(2, f"error: {exc}", debug)
    except (ConfigurationError, CosimError, OutputError) as exc:
        code = exit_status(exc)
        return _fail(code, f"{'error' if code == 2 else 'failed'}: {exc}", debug)
    except KeyboardInterrupt:       # before the sweep starts or after it ended
        return _fail(130, "interrupted", debug)


def _fail(code: int, line: str, debug: bool) -> int:
    return fail(code, line, debug, prog="python -m cosim sweep")
