"""``python -m cosim``: see cosim.cli.main."""

from .cli.main import main

raise SystemExit(main())
