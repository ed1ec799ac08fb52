"""TrajectoryGenerator.fmu: the joint reference of both arms (MODEL.md section 4).

A source: after doStep(t, h) it publishes the reference at the float t + h, and after
initialization the reference at the start time (docs/design.md, sampling semantics).
"""

from dualarm.params import TrajectoryParams
from dualarm.trajectory import Reference
from dualarm_fmi import keep_namespace
from dualarm_fmi.source import SourceSlave

keep_namespace(globals())   # pythonfmu 0.7 instantiation bug: see dualarm_fmi.slave


class TrajectoryGenerator(SourceSlave):
    """Approach then semicircular carry; joint references by closed-form inverse kinematics."""

    description = ("Dual-arm robot reference: approach to the load, then a semicircular carry "
                   "around the obstacle; joint references by closed-form inverse kinematics")
    params_class = TrajectoryParams
    source_class = Reference        # its constructor checks reachability of the whole path

    def __init__(self, **kwargs):
        super().__init__(**kwargs)
        self.register_parameters(TrajectoryParams())
        self.register_outputs("q_ref", 4, "joint angle reference [rad]")
        self.register_outputs("qd_ref", 4, "joint speed reference [rad/s]")
        self.register_outputs("qdd_ref", 4, "joint acceleration reference [rad/s2]")
        self.register_outputs("x_load_ref", None, "load centre x reference [m]")
        self.register_outputs("y_load_ref", None, "load centre y reference [m]")
        # publish fills the output buffer from Reference.values, in this order
        assert [a.size for a in self.outputs.values()] == [4, 4, 4, 1, 1]
        self.finish_setup()

    def publish(self, t):
        self.output_buffer[:] = self.source.values(t)
