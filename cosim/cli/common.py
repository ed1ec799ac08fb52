"""What every subcommand of ``python -m cosim`` shares: the one-line error and its exit."""

from __future__ import annotations

import sys


def fail(code: int, line: str, debug: bool, prog: str = "python -m cosim") -> int:
    """Print the one-line error (its whitespace folded; the traceback too with --debug) and
    return the exit status ``code``."""
    if debug:
        import traceback
        traceback.print_exc()
    sys.stderr.write(f"{prog}: " + " ".join(line.split()) + "\n")
    return code
