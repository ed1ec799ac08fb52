"""``python -m cosim tune SPEC.toml`` (docs/tuning.md), a subcommand of cosim.cli.main.

    python -m cosim tune SPEC.toml [--out DIR] [--executor serial|processes|dask]
        [--workers N] [--scheduler tcp://HOST:PORT] [--trials N] [--seed S]
        [--fmu-dir DIR] [--no-report] [--call-timeout S] [--max-wall S] [--quiet] [--debug]

Exit status: 0 when every trial has its row (a trial whose run failed is an infeasible row,
not a failed tune); 2 with one line for a bad spec or option before any run; 1 when the files
cannot be written; 130 (SIGINT) or 143 (SIGTERM) after keeping every finished trial, with the
command that resumes. ``--out`` defaults to ``results/<spec stem>``.
"""

from __future__ import annotations

from pathlib import Path

from ..robot.system import DEFAULT_FMU_DIR
from .common import Parser, add_executor_options, command_line, positive_int, seed
from .run import add_timeouts


def add_parser(sub, verbosity: Parser) -> None:
    """Add ``tune`` to the subparsers ``sub``; ``verbosity`` holds --debug and --quiet."""
    p = sub.add_parser("tune", help="tune a controller's parameters (docs/tuning.md)",
                       parents=[verbosity],
                       description="Search the [tune] ranges of SPEC.toml with Optuna for "
                                   "the candidates that meet [requirements] and minimise "
                                   "[objectives]; one row per trial in DIR/trials.csv "
                                   "(docs/tuning.md).")
    p.add_argument("spec", type=Path, help="the tune spec (TOML)")
    add_executor_options(p)
    p.add_argument("--trials", type=positive_int, default=None,
                   help="number of trials (replaces the spec's; more continue a finished tune)")
    p.add_argument("--seed", type=seed, default=None, help="replaces the spec's seed")
    p.add_argument("--fmu-dir", type=Path, default=DEFAULT_FMU_DIR,
                   help=f"folder of the built FMUs (default {DEFAULT_FMU_DIR})")
    p.add_argument("--no-report", action="store_true",
                   help="skip summary.md and the plots at the end")
    add_timeouts(p)
    p.set_defaults(execute=_execute, interrupted=_resume)


def _resume(exc, args) -> str:
    argv = list(args.argv)
    if not any(a == "--out" or a.startswith("--out=") for a in argv):
        argv += ["--out", str(args.out)]
    return f"; the finished trials are in {args.out / 'trials.csv'}; resume with: " \
           f"{command_line(argv)}"


def _execute(args) -> int:
    from ..sweeps.tune import tune

    if args.out is None:
        args.out = Path("results") / args.spec.stem
    result = tune(args.spec, out=args.out, executor=args.executor, workers=args.workers,
                  scheduler=args.scheduler, trials=args.trials, seed=args.seed,
                  fmu_dir=args.fmu_dir, quiet=args.quiet, report=not args.no_report,
                  call_timeout=args.call_timeout, max_wall=args.max_wall)
    if not args.quiet:
        n_feasible = sum(r.get("feasible") is True for r in result.trials)
        best = "none feasible" if result.best is None else \
            f"chosen trial {result.best['trial']} ({args.out / 'best.toml'})"
        print(f"{args.out / 'trials.csv'}: {len(result.trials)} trials, {n_feasible} "
              f"feasible; {best}")
    return 0
