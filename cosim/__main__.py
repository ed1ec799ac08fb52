"""``python -m cosim``: see cosim.cli."""

from .cli import main

raise SystemExit(main())
