"""cosim: the co-simulation master of the dual-arm FMUs (fmpy, and libcosim through SSP).

    result = cosim.run(case=2, controller="fnn-bsmc", stop_time=8.0, step_size=1e-3)
    result["plant.q[1]"], result.time, result.metrics, result.status

The package's folders are its layers, each importing only those below it (docs/design.md,
"Architecture"):

- ``cosim.engine``: the generic FMI co-simulation engine, which knows FMUs, variables and
  connections and no robot (the System, FMU instances of FMI 2.0 and 3.0, the master, the
  supervised child, results, output folders, libcosim and SSP);
- ``cosim.robot``: the dual-arm robot on the engine (its system, ``run``, ``compare``,
  ``run_system``, plots, reports, the pytest plugin ``cosim.testing``);
- ``cosim.sweeps``: many runs of the robot (specs, executors, summary);
- ``cosim.cli``: ``python -m cosim``.

The names below are imported when first used, so that ``import cosim.testing`` (the pytest
plugin, loaded in every pytest session of an installed package) costs no fmpy or matplotlib.
"""

from __future__ import annotations

import importlib
import logging

#: public name -> the module that defines it
_EXPORTS = {
    "run": "cosim.robot.api", "compare": "cosim.robot.api", "run_system": "cosim.robot.api",
    "run_ssp": "cosim.robot.api",
    "default_system": "cosim.robot.system", "CONTROLLER_CHOICES": "cosim.robot.system",
    "sweep": "cosim.sweeps.sweep", "tune": "cosim.sweeps.tune",
    "simulate": "cosim.engine.master",
    "System": "cosim.engine.system", "Instance": "cosim.engine.system",
    "Connection": "cosim.engine.system",
    "Result": "cosim.engine.results",
    "CosimError": "cosim.engine.errors", "ConfigurationError": "cosim.engine.errors",
    "MissingFmuError": "cosim.engine.errors", "Interrupted": "cosim.engine.errors",
    "OutputError": "cosim.engine.errors",
    "ALGORITHMS": "cosim.engine.options", "CLOCKS": "cosim.engine.options",
    "ENGINES": "cosim.engine.options",
}

__all__ = list(_EXPORTS)


def __getattr__(name: str):
    module = _EXPORTS.get(name)
    if module is None:
        raise AttributeError(f"module 'cosim' has no attribute {name!r}")
    value = getattr(importlib.import_module(module), name)
    globals()[name] = value          # once: later lookups do not come here
    return value


def __dir__() -> list:
    return sorted(set(globals()) | set(__all__))


logging.getLogger(__name__).addHandler(logging.NullHandler())
