"""``python -m cosim``: see cosim.cli."""

from .cli import entry

entry()
