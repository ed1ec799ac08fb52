"""TrajectoryGenerator.fmu: the joint reference of both arms (docs/model.md, the trajectory).

A source: after doStep(t, h) it publishes the reference at the float t + h, and after
initialization the reference at the start time (docs/design.md, sampling semantics).
Variables: dualarm.interface.TRAJECTORY.
"""

from dualarm.interface import TRAJECTORY
from dualarm.trajectory import VALUES, Reference
from dualarm_fmi import SourceSlave

# publish fills the output buffer from Reference.values in one assignment: its order (VALUES)
# must be the interface's.
TRAJECTORY.check_layout(VALUES)


class TrajectoryGenerator(SourceSlave):
    """Approach then semicircular carry; joint references by closed-form inverse kinematics."""

    definition = TRAJECTORY
    source_class = Reference        # its constructor checks reachability of the whole path

    def publish(self, t):
        self.output_buffer[:] = self.source.values(t)
