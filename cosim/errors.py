"""cosim.errors: the error types of docs/interface.md §9 under their public name.

Their home is ``cosim.engine.errors`` (the engine raises them); this name is the one the
contract gives users, e.g. ``except cosim.errors.Interrupted``.
"""

from .engine.errors import (ConfigurationError, CosimError, Interrupted,  # noqa: F401
                            MissingFmuError, OutputError, RunTimeout, exit_status)

__all__ = ["ConfigurationError", "CosimError", "Interrupted", "MissingFmuError", "OutputError",
           "RunTimeout", "exit_status"]
