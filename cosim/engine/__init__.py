"""The generic FMI co-simulation engine: FMUs, variables, connections; no robot.

``system`` (the plain-data System and its checks), ``fmi2_instance`` and ``fmi3_instance`` (one
FMU instance of each FMI version), ``master`` (the fmpy stepping loop), ``supervisor`` and
``interrupts`` (the supervised child, signals as stop requests), ``options`` (algorithms,
clocks, engines, the run's options), ``results`` (the table, CSV, JSON, the memory check),
``outputs`` (locked, staged output folders), ``progress`` (the progress line), ``libcosim`` and
``ssp`` (the same System in libcosim through an SSP archive), ``ssp_reader``,
``step_order`` and ``transform`` (any SSP archive as a System, its Gauss-Seidel order, what a
connection does to a value), ``host_env`` (what a non-Python
FMI host needs), ``errors``. Nothing here imports the layers above (docs/design.md).
"""
