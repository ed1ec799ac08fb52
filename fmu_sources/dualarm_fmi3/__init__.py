"""FMI 3.0 glue of the dual-arm FMUs (pythonfmu3, no physics).

``slave.DualArmSlave`` registers an FMU's variables from its ``dualarm.interface`` definition
as FMI 3.0 arrays and scalars, on the FMI-version-free ``dualarm_fmi_core`` that the FMI 2.0
glue uses too; ``ControllerSlave`` and ``SourceSlave`` are that slave with the hooks of the
controllers and the sources; ``model_exchange`` the Model Exchange slave; ``workarounds`` holds
pythonfmu3 0.3.4's bugs, ``units`` the unit definitions.
"""

from .slave import ControllerSlave, DualArmSlave, FmiUsageError, SourceSlave, keep_namespace

__all__ = ["ControllerSlave", "DualArmSlave", "FmiUsageError", "SourceSlave", "keep_namespace"]
