"""FMI glue shared by the dual-arm FMU wrappers (pythonfmu only, no physics).

``slave.DualArmSlave`` registers an FMU's variables from its ``dualarm.interface`` definition,
builds the frozen parameters at exitInitializationMode, checks communication points, and saves
and restores the complete FMU state; ``state_codec`` serialises that state exactly.
``controller.ControllerSlave`` and ``source.SourceSlave`` hold what the two controllers and the two
sources (trajectory, disturbance) share: their interface and sampling.
"""

from .slave import DualArmSlave, FmiUsageError, keep_namespace

__all__ = ["DualArmSlave", "FmiUsageError", "keep_namespace"]
