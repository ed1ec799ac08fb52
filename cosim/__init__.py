"""cosim: the co-simulation master of the dual-arm FMUs (fmpy, and libcosim through SSP).

    result = cosim.run(case=2, controller="fnn-bsmc", stop_time=8.0, step_size=1e-3)
    result["plant.q[1]"], result.time, result.metrics, result.status

Two layers (docs/design.md, "Architecture"):

- the generic co-simulation layer, which knows FMUs, variables and connections and no robot:
  ``errors`` (types and phases), ``options`` (algorithms, clocks, engines, the step rule),
  ``system`` (the plain-data System and its checks), ``fmu_instance`` (one FMU: extraction,
  logger, checked calls), ``interrupts`` (SIGINT/SIGTERM as a stop request), ``supervisor``
  (the supervised child process), ``master`` (the fmpy stepping loop), ``libcosim_engine``,
  ``ssp``, ``results`` (table, CSV, JSON, the memory check), ``outputs`` (locked, staged
  output folders);
- the dual-arm robot on top of it: ``dualarm_system`` (the default system from
  ``dualarm.interface``, its columns and tracking metrics), ``api`` (run, compare,
  run_system), ``plots``, ``report``, ``report_html``, ``testing`` (the pytest plugin), the
  sweep (``sweep_spec``, ``sweep``, ``sweep_exec``, ``sweep_dask``, ``sweep_report``,
  ``sweep_cli``) and ``cli``.
"""

from __future__ import annotations

import logging

from .api import compare, run, run_system
from .dualarm_system import CONTROLLER_CHOICES, default_system
from .errors import ConfigurationError, CosimError, MissingFmuError
from .master import simulate
from .options import ALGORITHMS, CLOCKS, ENGINES
from .results import Result
from .sweep import sweep
from .system import Connection, Instance, System

__all__ = ["run", "compare", "run_system", "simulate", "default_system", "System", "Instance",
           "Connection", "Result", "CosimError", "ConfigurationError", "MissingFmuError",
           "ALGORITHMS", "CLOCKS", "CONTROLLER_CHOICES", "ENGINES", "sweep"]

logging.getLogger(__name__).addHandler(logging.NullHandler())
