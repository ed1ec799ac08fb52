"""``python -m cosim host-env``: print, as shell ``export`` lines, what a non-Python FMI tool needs
to load the FMUs with this interpreter (the checks are cosim.engine.host_env's)."""

from __future__ import annotations

from ..engine.errors import ConfigurationError
from ..engine.host_env import host_env


def add_parser(sub) -> None:
    """Add ``host-env`` (no options) to the subparsers ``sub``."""
    p = sub.add_parser("host-env", help="print what a non-Python FMI tool needs to load the FMUs",
                       description="Print the environment a non-Python FMI tool needs to run "
                                   "these FMUs, as shell export lines: eval \"$(python -m cosim "
                                   "host-env)\" before the tool.")
    p.set_defaults(execute=_execute)


def _execute(args) -> int:
    """The ``export`` lines of what was found; exit 0 when complete, else a ConfigurationError
    naming what is missing (exit 2)."""
    env = host_env()
    for line in env.exports():
        print(line, flush=True)
    if not env.complete:
        raise ConfigurationError("; ".join(env.problems), list(env.problems))
    return 0
