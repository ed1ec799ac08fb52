"""FMI 2.0 glue of the dual-arm FMUs (pythonfmu 0.7, no physics).

``slave.DualArmSlave`` registers an FMU's variables from its ``dualarm.interface`` definition,
builds the frozen parameters at exitInitializationMode, checks communication points, and saves
and restores the complete FMU state (``dualarm_fmi_core``, the FMI-version-free part it
inherits). ``ControllerSlave`` and ``SourceSlave`` are that slave with the hooks of the two
controllers and of the two sources (trajectory, disturbance); ``workarounds`` holds
pythonfmu 0.7's bugs.
"""

from .slave import ControllerSlave, DualArmSlave, FmiUsageError, SourceSlave, keep_namespace

__all__ = ["ControllerSlave", "DualArmSlave", "FmiUsageError", "SourceSlave", "keep_namespace"]
