"""FMI glue shared by the dual-arm FMU wrappers (pythonfmu only, no physics).

``slave.DualArmSlave`` registers a parameter set's flat variables and vector inputs/outputs,
builds the frozen parameters at exitInitializationMode, checks communication points, and saves
and restores the complete FMU state; ``state_codec`` serialises that state exactly.
``controller.ControllerSlave`` and ``source.SourceSlave`` hold what the two controllers and the two
sources (trajectory, disturbance) share: their interface and sampling.
"""

from .slave import DualArmSlave, FmiUsageError, flat_parameter_names, keep_namespace

__all__ = ["DualArmSlave", "FmiUsageError", "flat_parameter_names", "keep_namespace"]
