"""DualArmRobot.fmu: the dual-arm robot and its load (MODEL.md sections 1-3).

The plant advances [t, t + h) with its inputs held (zero-order hold), substepping RK4 inside
(``n_substeps``). After initialization the outputs are those at the start time: q0, qd0, and
qdd, F, slip_margin for the start inputs. The nominal load mass of RobotParams is not a
parameter here: the ``load_mass`` input (start = nominal) is the load mass in force.
"""

from dualarm.params import RobotParams, from_flat
from dualarm.plant import OUTPUTS, RobotPlant
from dualarm_fmi import DualArmSlave, keep_namespace
from pythonfmu import Integer

keep_namespace(globals())   # pythonfmu 0.7 instantiation bug: see dualarm_fmi.slave

_NOMINAL = RobotParams()


class DualArmRobot(DualArmSlave):
    """Two planar 2-link arms holding a load by friction; implicit grasp forces (closed form)."""

    description = ("Planar dual-arm robot (two 2-link arms) carrying a load held by friction; "
                   "fixed-step RK4 with inputs held over each communication step")

    def __init__(self, **kwargs):
        super().__init__(**kwargs)
        self.register_parameters(_NOMINAL, exclude=("load_mass",))
        self.add_parameter("n_substeps", Integer, 4,
                           "RK4 substeps per communication step (integer >= 1) [1]")
        self.register_inputs("tau", 4, "joint torque tau [N m]")
        self.register_inputs("tau_dist", 4, "joint disturbance torque T_d [N m]")
        self.register_inputs("load_mass", None, "load mass m (start = nominal) [kg]",
                             start=_NOMINAL.load_mass)
        self.register_outputs("q", 4, "joint angle [rad]")
        self.register_outputs("qd", 4, "joint speed [rad/s]")
        self.register_outputs("qdd", 4, "joint acceleration [rad/s2]")
        self.register_outputs("x_load", None, "load centre x [m]")
        self.register_outputs("y_load", None, "load centre y [m]")
        self.register_outputs("F", 4, "grasp forces (F1, F_s1y, F2, F_s2y) [N]")
        self.register_outputs("slip_margin", 2, "slip margin mu F_i - |friction demand| of "
                              "hand i (>= 0: no slip) [N]")
        # The output buffer is filled from RobotPlant.output_values in one assignment: the
        # outputs above are registered in its order (load_position as x_load, y_load).
        sizes = [a.size for a in self.outputs.values()]
        assert sizes == [4, 4, 4, 1, 1, 4, 2] and sum(sizes) == sum(n for _, n in OUTPUTS)
        self.plant = None
        self.finish_setup()

    def build(self, flat):
        n_substeps = flat.pop("n_substeps")
        params = from_flat(RobotParams, flat)
        self.plant = RobotPlant(params, n_substeps=n_substeps)   # checks n_substeps >= 1

    def start(self, t0):
        self.plant.reset()
        i = self.inputs
        self.plant.initialize(t0, i["tau"], i["tau_dist"], float(i["load_mass"][0]))
        self.output_buffer[:] = self.plant.output_values()

    def advance(self, t, h):
        # The plant reports a state that overflows inside the step, or a non-finite qdd or F,
        # as a DivergenceError itself: nothing non-finite is ever published.
        # (The plant copies its inputs into floats at once: passing the buffer views is safe.)
        i = self.inputs
        self.plant.step(t, h, i["tau"], i["tau_dist"], float(i["load_mass"][0]))
        self.output_buffer[:] = self.plant.output_values()

    def object_state(self):
        return self.plant.get_state()

    def set_object_state(self, state):
        self.plant.set_state(state)
