"""TrajectoryGenerator.fmu: the joint reference of both arms (MODEL.md section 4).

A source: after doStep(t, h) it publishes the reference at the float t + h, and after
initialization the reference at the start time (docs/design.md, sampling semantics).
"""

from dualarm.params import TrajectoryParams, from_flat
from dualarm.trajectory import Reference
from dualarm_fmi import DualArmSlave, keep_namespace

keep_namespace(globals())   # pythonfmu 0.7 instantiation bug: see dualarm_fmi.slave


class TrajectoryGenerator(DualArmSlave):
    """Approach then semicircular carry; joint references by closed-form inverse kinematics."""

    description = ("Dual-arm robot reference: approach to the load, then a semicircular carry "
                   "around the obstacle; joint references by closed-form inverse kinematics")

    def __init__(self, **kwargs):
        super().__init__(**kwargs)
        self.register_parameters(TrajectoryParams())
        self.register_outputs("q_ref", 4, "joint angle reference [rad]")
        self.register_outputs("qd_ref", 4, "joint speed reference [rad/s]")
        self.register_outputs("qdd_ref", 4, "joint acceleration reference [rad/s2]")
        self.register_outputs("x_load_ref", None, "load centre x reference [m]")
        self.register_outputs("y_load_ref", None, "load centre y reference [m]")
        # _publish fills the output buffer from Reference.values, in this order
        assert [a.size for a in self.outputs.values()] == [4, 4, 4, 1, 1]
        self.reference = None
        self.finish_setup()

    def build(self, flat):
        params = from_flat(TrajectoryParams, flat)
        if self.reference is None or self.reference.params != params:
            self.reference = Reference(params)   # checks reachability of the whole path

    def start(self, t0):
        self._publish(t0)

    def advance(self, t, h):
        self._publish(t + h)

    def _publish(self, t):
        # Reference.values is in the order of the outputs registered above.
        self.output_buffer[:] = self.reference.values(t)
