"""``python -m cosim``: one parser with the subcommands run, compare (cosim.cli.run), sweep
(cosim.cli.sweep), tune (cosim.cli.tune) and host-env (cosim.cli.host_env), and the one place that turns their errors
into exit statuses.

A usage error (an unknown option, a bad value, a missing argument, an unknown or missing
subcommand) is one line, ``python -m cosim SUB: error: ...`` (``python -m cosim: error: ...``
for run and compare, as docs/bad_inputs.md lists them, and at the top), exit 2, no usage dump.
The errors of a run (cosim.engine.errors.exit_status, by the error's type and phase, never by
its text): 2 for a bad option, value, variable name, output folder or missing FMUs, or a
parameter value an FMU rejects before the first step; 1 for a failure during the run (the rows
so far and metrics.json are still written) or when the files could not be written (the line
says where they are kept); 130 on SIGINT (Ctrl-C) and 143 on SIGTERM, after writing the rows so
far. No traceback unless --debug.
"""

from __future__ import annotations

import logging
import sys

from ..engine.errors import ConfigurationError, CosimError, Interrupted, OutputError, exit_status
from . import host_env, run, ssp, sweep, tune
from .common import PROG, Parser, UsageError, fail


def build_parser() -> Parser:
    """The parser of ``python -m cosim`` and its subcommands."""
    parser = Parser(prog=PROG,
                    description="Co-simulate the dual-arm FMUs with the fmpy master "
                                "(docs/interface.md). 'python -m cosim SUBCOMMAND --help' "
                                "lists the options of a subcommand.")
    sub = parser.add_subparsers(dest="command", parser_class=Parser)
    verbosity = Parser(add_help=False)       # the same in run, compare and sweep
    verbosity.add_argument("--debug", action="store_true", help="FMU logs and tracebacks")
    verbosity.add_argument("--quiet", action="store_true", help="no progress or summary")
    run.add_parsers(sub, verbosity)
    sweep.add_parser(sub, verbosity)
    tune.add_parser(sub, verbosity)         # issue 24 (docs/tuning.md)
    host_env.add_parser(sub)
    ssp.add_parser(sub, verbosity)
    parser.set_defaults(commands=sub.choices)
    return parser


def parse(argv: list):
    """The namespace of ``argv``, with ``argv`` and the ``error_prog`` that heads the
    subcommand's error lines; a UsageError headed by the subcommand it concerns."""
    parser = build_parser()
    args, extras = parser.parse_known_args(argv)
    if args.command is None:
        parser.error(f"choose a subcommand: {', '.join(args.commands)} "
                     f"({PROG} SUBCOMMAND --help)")
    if extras:          # argparse leaves a subcommand's unknown arguments to the top parser
        args.commands[args.command].error(f"unrecognized arguments: {' '.join(extras)}")
    args.argv, args.error_prog = list(argv), args.commands[args.command].error_prog
    return args


def main(argv: list | None = None) -> int:
    """``python -m cosim ARGV`` (default: sys.argv[1:]); returns its exit status."""
    argv = sys.argv[1:] if argv is None else list(argv)
    debug = "--debug" in argv
    logging.basicConfig(level=logging.DEBUG if debug else logging.CRITICAL + 1,
                        format="%(levelname)s %(name)s: %(message)s", stream=sys.stderr)
    prog = PROG
    try:
        try:
            args = parse(argv)
        except SystemExit as exc:   # after --help: the status, as for every other outcome
            return exc.code
        prog, debug = args.error_prog, getattr(args, "debug", False)
        return args.execute(args)
    except UsageError as exc:
        return fail(2, f"error: {exc}", False, exc.prog or prog)
    except (ConfigurationError, CosimError, OutputError) as exc:
        code = exit_status(exc)
        return fail(code, f"{'error' if code == 2 else 'failed'}: {exc}", debug, prog)
    except Interrupted as exc:
        return fail(exit_status(exc), f"{exc}{args.interrupted(exc, args)}", debug, prog)
    except KeyboardInterrupt:       # before or after a run (imports, argument parsing)
        return fail(130, "interrupted", debug, prog)
