"""``python -m cosim run`` and ``python -m cosim compare`` (docs/interface.md, "The command line").

Their error lines are headed ``python -m cosim:`` (as they were before the other subcommands
came; docs/bad_inputs.md lists them). The exit statuses are cosim.engine.errors.exit_status's,
mapped once for every subcommand in cosim.cli.main.
"""

from __future__ import annotations

from argparse import ArgumentTypeError
from pathlib import Path

from ..engine.options import ALGORITHMS, CALL_TIMEOUT_S, CLOCKS, ENGINES
from ..robot.report import summary_line
from ..robot.system import CONTROLLER_CHOICES, DEFAULT_FMU_DIR, DEFAULT_FMU_DIRS
from .common import (PROG, Parser, UsageError, assignment, case, command_line,
                     positive_float)


def add_parsers(sub, verbosity: Parser) -> None:
    """Add ``run`` and ``compare`` to the subparsers ``sub``; ``verbosity`` holds --debug and
    --quiet."""
    simulation = Parser(add_help=False)       # what run and compare share
    simulation.add_argument("--case", type=case, default=None, help="scenario 1 or 2 (default 2)")
    simulation.add_argument("--stop-time", type=positive_float, default=None,
                            help="[s] (default 8; with --ssp the archive's stopTime)")
    simulation.add_argument("--step-size", type=positive_float, default=None,
                            help="[s] (default 1e-3; with --ssp the archive's OSP step)")
    simulation.add_argument("--engine", choices=ENGINES, default=None,
                            help="fmpy (this master, default) or libcosim (the system as an SSP "
                                 "file in libcosim; Jacobi only)")
    simulation.add_argument("--algorithm", choices=ALGORITHMS, default=None,
                            help="default gauss-seidel with fmpy, jacobi (the only one) with "
                                 "libcosim")
    simulation.add_argument("--clock", choices=CLOCKS, default="step-count",
                            help="t_k = k h (default), libcosim's integer-nanosecond clock, or "
                                 "accumulate (t_(k+1) = t_k + h, as Ecos and CoFmuPy); fmpy "
                                 "engine, libcosim always uses its own")
    simulation.add_argument("--out", type=Path, default=Path("results"),
                            help="output folder (default results/)")
    simulation.add_argument("--fmu-dir", type=Path, default=None,
                            help=f"folder of the built FMUs (default {DEFAULT_FMU_DIR}, "
                                 f"{DEFAULT_FMU_DIRS[3]} with --fmi 3)")
    simulation.add_argument("--fmi", type=int, choices=(2, 3), default=None,
                            help="FMI version of the FMUs: 2 (default) or 3 (python "
                                 "build_fmus.py --fmi 3 builds them)")
    simulation.add_argument("--no-plots", action="store_true",
                            help="skip the PNG plots (result.csv, metrics.json, report.html "
                                 "only)")
    simulation.add_argument("--in-process", action="store_true",
                            help="run the FMUs in this process instead of a supervised child "
                                 "(for a debugger; a crashing FMU then ends this process)")
    add_timeouts(simulation)
    controllers = ", ".join(CONTROLLER_CHOICES)
    commands = {      # name: (summary, --controller, what --set adds)
        "run": ("run one controller",
                dict(default=None,
                     help=f"{controllers}, PATH.fmu or the folder of an unzipped FMU (default "
                          f"{CONTROLLER_CHOICES[0]})"), ""),
        "compare": ("run both controllers and compare",
                    dict(action="append", default=None, metavar="CONTROLLER[,CONTROLLER...]",
                         help=f"the controllers to compare, repeatable or comma-separated: "
                              f"names ({controllers}) or FMU paths (default "
                              f"{','.join(CONTROLLER_CHOICES)})"),
                    "; NAME:INSTANCE.VARIABLE=VALUE only controller NAME's; a controller "
                    "setting goes to the controllers that have it"),
    }
    for name, (text, controller, set_more) in commands.items():
        p = sub.add_parser(name, help=text, description=text, error_prog=PROG,
                           parents=[simulation, verbosity])
        own = p.add_argument_group("controllers and parameters")     # after the shared ones
        own.add_argument("--controller", **controller)
        own.add_argument("--set", type=assignment, action="append", default=[],
                         metavar="INSTANCE.VARIABLE=VALUE",
                         help="parameter value (repeatable); INSTANCE '*' sets every "
                              "instance that has the parameter" + set_more)
        if name == "run":
            system = p.add_argument_group("any system (docs/ssp.md)")
            system.add_argument("--ssp", type=Path, default=None, metavar="SYSTEM.ssp",
                                help="run the system of an SSP 1.0 archive (or its unpacked "
                                     "folder) instead of the dual-arm system; --set "
                                     "COMPONENT.VARIABLE=VALUE on top of its bindings")
            system.add_argument("--order", type=_names, default=None, metavar="A,B,...",
                                help="with --ssp: the Gauss-Seidel order of the components "
                                     "that the FMUs' ModelStructure leaves open")
        p.set_defaults(execute=_execute, interrupted=_rows_kept)


def seconds(text: str) -> float:
    """A finite number of seconds >= 0 (``--call-timeout``, ``--max-wall``; 0 turns it off)."""
    import math
    try:
        value = float(text)
    except ValueError:
        raise ArgumentTypeError(f"{text!r} is not a number of seconds") from None
    if not math.isfinite(value) or value < 0:
        raise ArgumentTypeError(f"{text!r} must be finite and >= 0 (0 turns it off)")
    return value


def add_timeouts(parser) -> None:
    """--call-timeout and --max-wall (run, compare, sweep)."""
    parser.add_argument("--call-timeout", type=seconds, default=CALL_TIMEOUT_S, metavar="S",
                        help=f"end a run whose FMU call has not returned within S seconds "
                             f"(status timeout, exit 1, the rows so far kept; default "
                             f"{CALL_TIMEOUT_S:g}, 0 = no bound; not with --in-process)")
    parser.add_argument("--max-wall", type=seconds, default=0.0, metavar="S",
                        help="end a run that takes longer than S seconds of wall time "
                             "(likewise; default 0 = no bound)")


def _rows_kept(exc, args) -> str:
    """What the interrupted run's error line adds: how many rows were written."""
    if exc.result is None or not len(exc.result):
        return ""
    return f"; the {len(exc.result)} rows so far are written"


def _names(text: str) -> list:
    """``A,B,...`` as names (--order)."""
    names = [n.strip() for n in text.split(",") if n.strip()]
    if not names:
        raise ArgumentTypeError(f"{text!r} names no component")
    return names


#: The options of the dual-arm system, and their defaults (None: not given).
_DUAL_ARM = {"case": 2, "controller": CONTROLLER_CHOICES[0], "fmu_dir": None, "fmi": 2,
             "engine": "fmpy"}


def _execute_ssp(args) -> int:
    from ..robot.api import run_ssp

    given = [f"--{k.replace('_', '-')}" for k in _DUAL_ARM if getattr(args, k) is not None]
    if given:
        raise UsageError(f"--ssp runs the archive's system: {', '.join(given)} "
                         f"{'does' if len(given) == 1 else 'do'} not apply to it")
    result = run_ssp(args.ssp, stop_time=args.stop_time, step_size=args.step_size,
                     algorithm=args.algorithm, order=args.order, overrides=dict(args.set),
                     out=args.out, quiet=args.quiet, clock=args.clock,
                     isolation="none" if args.in_process else "process",
                     plots=not args.no_plots, command=command_line(args.argv),
                     call_timeout=args.call_timeout, max_wall=args.max_wall)
    if not args.quiet:
        print(summary_line(result, args.out))
    return 0


def _execute(args) -> int:
    from ..robot.api import compare, run

    if getattr(args, "ssp", None) is not None:
        return _execute_ssp(args)
    if getattr(args, "order", None) is not None:
        raise UsageError("--order applies with --ssp only (the dual-arm system's order is "
                         "fixed: docs/design.md)")
    for key, default in _DUAL_ARM.items():
        if getattr(args, key, None) is None and key != "controller":
            setattr(args, key, default)
    args.stop_time = 8.0 if args.stop_time is None else args.stop_time
    args.step_size = 1e-3 if args.step_size is None else args.step_size
    common = dict(case=args.case, stop_time=args.stop_time, step_size=args.step_size,
                  algorithm=args.algorithm, overrides=dict(args.set), out=args.out,
                  fmu_dir=args.fmu_dir, fmi=args.fmi, quiet=args.quiet, clock=args.clock,
                  engine=args.engine, plots=not args.no_plots,
                  isolation="none" if args.in_process else "process",
                  command=command_line(args.argv), call_timeout=args.call_timeout,
                  max_wall=args.max_wall)
    if args.command == "run":
        result = run(controller=args.controller or _DUAL_ARM["controller"], **common)
        if not args.quiet:
            print(summary_line(result, args.out))
        return 0
    chosen = [c.strip() for arg in (args.controller or [",".join(CONTROLLER_CHOICES)])
              for c in arg.split(",") if c.strip()]
    results = compare(controllers=tuple(chosen), **common)
    failed = [r for r in results.values() if not r.ok]
    if not args.quiet:
        for name, r in results.items():
            print(summary_line(r, args.out / name))
        print(f"{args.out / 'compare.md'}")
    if failed:
        raise failed[0].error
    return 0
