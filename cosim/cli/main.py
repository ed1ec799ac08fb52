"""Command line: ``python -m cosim run`` and ``python -m cosim compare`` (docs/interface.md).

Exit status (cosim.engine.errors.exit_status, by the error's type and phase, never by its text): 0 ok;
1 a failure during the run (one line naming instance, time and reason; the rows so far and
metrics.json are still written); 2 a bad option, value, variable name, output folder or missing
FMUs, or a parameter value an FMU rejects before the first step (one line naming it); 130 on
SIGINT (Ctrl-C) and 143 on SIGTERM, after writing the rows so far with status "interrupted at
t=..."; 1 also when the files could not be written (the line says where they are kept). No
traceback unless --debug.
"""

from __future__ import annotations

import argparse
import logging
import math
import sys
from pathlib import Path

from ..robot.system import CONTROLLER_CHOICES, DEFAULT_FMU_DIR, DEFAULT_FMU_DIRS
from ..engine.errors import ConfigurationError, CosimError, Interrupted, OutputError, exit_status
from ..engine.options import ALGORITHMS, CLOCKS, ENGINES
from ..robot.report import summary_line
from .common import fail as _fail



class UsageError(Exception):
    """A bad command line; exit status 2."""


class _Parser(argparse.ArgumentParser):
    def error(self, message: str):  # one line instead of argparse's usage dump
        raise UsageError(message)


def _positive(text: str) -> float:
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r} is not a number") from None
    if not math.isfinite(value) or value <= 0:
        raise argparse.ArgumentTypeError(f"{text!r} must be finite and > 0")
    return value


def _assignment(text: str) -> tuple:
    name, eq, value = text.partition("=")
    if not eq or "." not in name or not value.strip():
        raise argparse.ArgumentTypeError(f"{text!r} is not of the form INSTANCE.VARIABLE=VALUE "
                                         f"(or *.VARIABLE=VALUE, NAME:INSTANCE.VARIABLE=VALUE)")
    return name.strip(), value.strip()


def _case(text: str) -> int:
    if text not in ("1", "2"):
        raise argparse.ArgumentTypeError(f"{text!r} is not 1 or 2")
    return int(text)


def build_parser() -> argparse.ArgumentParser:
    parser = _Parser(prog="python -m cosim",
                     description="Co-simulate the dual-arm FMUs with the fmpy master. "
                                 "'python -m cosim host-env' prints what a non-Python FMI "
                                 "tool needs to load the FMUs; 'python -m cosim sweep SPEC.toml' "
                                 "runs a parameter sweep (docs/sweeps.md).")
    sub = parser.add_subparsers(dest="command", required=True, parser_class=_Parser)
    for name, text in (("run", "run one controller"),
                       ("compare", "run both controllers and compare")):
        p = sub.add_parser(name, help=text, description=text)
        p.add_argument("--case", type=_case, default=2, help="scenario 1 or 2 (default 2)")
        if name == "run":
            p.add_argument("--controller", default=CONTROLLER_CHOICES[0],
                           help=f"{', '.join(CONTROLLER_CHOICES)}, PATH.fmu or the folder of "
                                f"an unzipped FMU (default {CONTROLLER_CHOICES[0]})")
        else:
            p.add_argument("--controller", action="append", default=None,
                           metavar="CONTROLLER[,CONTROLLER...]",
                           help=f"the controllers to compare, repeatable or comma-separated: "
                                f"names ({', '.join(CONTROLLER_CHOICES)}) or FMU paths "
                                f"(default {','.join(CONTROLLER_CHOICES)})")
        p.add_argument("--stop-time", type=_positive, default=8.0, help="[s] (default 8)")
        p.add_argument("--step-size", type=_positive, default=1e-3, help="[s] (default 1e-3)")
        p.add_argument("--engine", choices=ENGINES, default="fmpy",
                       help="fmpy (this master, default) or libcosim (the system as an SSP "
                            "file in libcosim; Jacobi only)")
        p.add_argument("--algorithm", choices=ALGORITHMS, default=None,
                       help="default gauss-seidel with fmpy, jacobi (the only one) with "
                            "libcosim")
        p.add_argument("--clock", choices=CLOCKS, default="step-count",
                       help="t_k = k h (default), libcosim's integer-nanosecond clock, or "
                            "accumulate (t_(k+1) = t_k + h, as Ecos and CoFmuPy); fmpy "
                            "engine, libcosim always uses its own")
        p.add_argument("--set", type=_assignment, action="append", default=[],
                       metavar="INSTANCE.VARIABLE=VALUE",
                       help="parameter value (repeatable); INSTANCE '*' sets every instance "
                            "that has the parameter" + (
                                "" if name == "run" else
                                "; NAME:INSTANCE.VARIABLE=VALUE only controller NAME's; "
                                "a controller setting goes to the controllers that have it"))
        p.add_argument("--out", type=Path, default=Path("results"),
                       help="output folder (default results/)")
        p.add_argument("--fmu-dir", type=Path, default=None,
                       help=f"folder of the built FMUs (default {DEFAULT_FMU_DIR}, "
                            f"{DEFAULT_FMU_DIRS[3]} with --fmi 3)")
        p.add_argument("--fmi", type=int, choices=(2, 3), default=2,
                       help="FMI version of the FMUs: 2 (default) or 3 (python build_fmus.py "
                            "--fmi 3 builds them)")
        p.add_argument("--no-plots", action="store_true",
                       help="skip the PNG plots (result.csv, metrics.json, report.html only)")
        p.add_argument("--in-process", action="store_true",
                       help="run the FMUs in this process instead of a supervised child "
                            "(for a debugger; a crashing FMU then ends this process)")
        p.add_argument("--debug", action="store_true", help="FMU logs and tracebacks")
        p.add_argument("--quiet", action="store_true", help="no progress or summary")
    return parser


def _command_line(argv: list) -> str:
    """The command as a user would type it again (for report.html)."""
    import shlex
    return " ".join(["python -m cosim", *map(shlex.quote, argv)])


def _execute(args) -> int:
    from ..robot.api import compare, run

    overrides = dict(args.set)
    common = dict(case=args.case, stop_time=args.stop_time, step_size=args.step_size,
                  algorithm=args.algorithm, overrides=overrides, out=args.out,
                  fmu_dir=args.fmu_dir, fmi=args.fmi, quiet=args.quiet, clock=args.clock,
                  engine=args.engine, plots=not args.no_plots,
                  isolation="none" if args.in_process else "process",
                  command=_command_line(args.argv))
    if args.command == "run":
        result = run(controller=args.controller, **common)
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


def main(argv: list | None = None) -> int:
    argv = sys.argv[1:] if argv is None else argv
    if argv[:1] == ["host-env"]:    # its own options and exit statuses (cosim.engine.host_env)
        from ..engine.host_env import main as host_env_main
        return host_env_main(argv[1:])
    if argv[:1] == ["sweep"]:       # its own options (cosim.cli.sweep)
        from .sweep import main as sweep_main
        return sweep_main(argv[1:])
    debug = "--debug" in argv
    logging.basicConfig(level=logging.DEBUG if debug else logging.CRITICAL + 1,
                        format="%(levelname)s %(name)s: %(message)s", stream=sys.stderr)
    try:
        args = build_parser().parse_args(argv)
        args.argv = list(argv)
        return _execute(args)
    except UsageError as exc:
        return _fail(2, f"error: {exc}", debug)
    except (ConfigurationError, CosimError, OutputError) as exc:
        code = exit_status(exc)
        return _fail(code, f"{'error' if code == 2 else 'failed'}: {exc}", debug)
    except Interrupted as exc:
        kept = "" if exc.result is None or not len(exc.result) else \
            f"; the {len(exc.result)} rows so far are written"
        return _fail(exit_status(exc), f"{exc}{kept}", debug)
    except KeyboardInterrupt:       # before or after a run (imports, argument parsing)
        return _fail(130, "interrupted", debug)
