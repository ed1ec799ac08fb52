"""FMI 3.0 glue of the dual-arm FMUs (pythonfmu3, no physics).

``slave.DualArmSlave`` registers an FMU's variables from its ``dualarm.interface`` definition
as FMI 3.0 arrays and scalars; ``workarounds`` holds pythonfmu3 0.3.4's bugs, ``units`` the
unit definitions. The FMI-version-free modules ``core``, ``controller``, ``source`` and
``state_codec`` are written once in ``dualarm_fmi/`` and bundled into this package by
build_fmus.py, so a built FMU has ``dualarm_fmi3_<tag>.controller`` beside this package's own
modules.
"""

from .slave import DualArmSlave, FmiUsageError, keep_namespace

__all__ = ["DualArmSlave", "FmiUsageError", "keep_namespace"]
