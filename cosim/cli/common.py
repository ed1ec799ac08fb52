"""What every subcommand of ``python -m cosim`` shares: the parser whose usage error is one line,
the small parsers of option values, the command as typed, and the one-line error and its exit."""

from __future__ import annotations

import argparse
import math
import shlex
import sys
from pathlib import Path

#: The command, as the head of every error line and of the commands printed again.
PROG = "python -m cosim"


class UsageError(Exception):
    """A bad command line (exit status 2). ``prog`` heads its line; None: the subcommand's."""

    def __init__(self, message: str, prog: str | None = None):
        super().__init__(message)
        self.prog = prog


class Parser(argparse.ArgumentParser):
    """An ArgumentParser whose usage error is a UsageError (one line, no usage dump).

    ``error_prog`` heads the error lines of its command (default: its ``prog``)."""

    def __init__(self, *args, error_prog: str | None = None, **kwargs):
        super().__init__(*args, **kwargs)
        self.error_prog = error_prog or self.prog

    def error(self, message: str):
        raise UsageError(message, self.error_prog)


def positive_float(text: str) -> float:
    """A finite number > 0 (``--stop-time``, ``--step-size``)."""
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r} is not a number") from None
    if not math.isfinite(value) or value <= 0:
        raise argparse.ArgumentTypeError(f"{text!r} must be finite and > 0")
    return value


def _whole(text: str) -> int:
    try:
        return int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r} is not a whole number") from None


def positive_int(text: str) -> int:
    """A whole number > 0 (``--workers``, ``--samples``)."""
    value = _whole(text)
    if value <= 0:
        raise argparse.ArgumentTypeError(f"{text!r} must be > 0")
    return value


def seed(text: str) -> int:
    """A whole number >= 0 (``--seed``)."""
    value = _whole(text)
    if value < 0:
        raise argparse.ArgumentTypeError(f"{text!r} must be >= 0")
    return value


def assignment(text: str) -> tuple:
    """``INSTANCE.VARIABLE=VALUE`` (also ``*.VARIABLE=VALUE``, ``NAME:INSTANCE.VARIABLE=VALUE``)
    as (name, value), both stripped; the value stays text (the FMU's type converts it)."""
    name, eq, value = text.partition("=")
    if not eq or "." not in name or not value.strip():
        raise argparse.ArgumentTypeError(f"{text!r} is not of the form INSTANCE.VARIABLE=VALUE "
                                         f"(or *.VARIABLE=VALUE, NAME:INSTANCE.VARIABLE=VALUE)")
    return name.strip(), value.strip()


def case(text: str) -> int:
    """Scenario 1 or 2."""
    if text not in ("1", "2"):
        raise argparse.ArgumentTypeError(f"{text!r} is not 1 or 2")
    return int(text)


def command_line(argv: list) -> str:
    """The command as a user would type it again (report.html, the sweep's resume line)."""
    return " ".join([PROG, *map(shlex.quote, argv)])


def fail(code: int, line: str, debug: bool, prog: str = PROG) -> int:
    """Print the one-line error (its whitespace folded; the traceback too with --debug) and
    return the exit status ``code``."""
    if debug:
        import traceback
        traceback.print_exc()
    sys.stderr.write(f"{prog}: " + " ".join(line.split()) + "\n")
    return code


def add_executor_options(parser) -> None:
    """--out, --executor, --workers and --scheduler (sweep, tune)."""
    from ..sweeps.executors import EXECUTORS
    parser.add_argument("--out", type=Path, default=None,
                        help="output folder; the same folder and spec resume (default "
                             "results/<spec stem>)")
    parser.add_argument("--executor", choices=EXECUTORS, default="processes",
                        help="serial (this process), processes (default: a local pool) or "
                             "dask")
    parser.add_argument("--workers", type=positive_int, default=None,
                        help="worker processes (default: one per core)")
    parser.add_argument("--scheduler", default=None, metavar="tcp://HOST:PORT",
                        help="a running dask scheduler (default with --executor dask: a local "
                             "cluster)")
