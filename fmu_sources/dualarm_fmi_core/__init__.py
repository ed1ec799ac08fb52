"""The FMI-version-free glue of the dual-arm FMUs (no FMI library, no physics).

``core.SlaveCore``: initialisation, stepping, the communication-point rule and the FMU state;
``controller.ControllerCore`` and ``source.SourceCore``: the hooks of the two controllers and
of the two sources (trajectory, disturbance); ``state_codec``: the exact serialisation of the
FMU state; ``exit_guard``: the cure of pythonfmu's use-after-free at exit; ``bundle``: how an
FMU's bundled packages import one another under their build's content tag.

The FMI 2.0 glue ``dualarm_fmi`` (pythonfmu) and the FMI 3.0 glue ``dualarm_fmi3``
(pythonfmu3) both build on it. This file imports nothing: an FMU's loader imports
``bundle`` from this package before the mapping of the tagged names exists.
"""
