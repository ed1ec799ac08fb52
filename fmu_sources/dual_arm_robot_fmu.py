"""DualArmRobot.fmu: the dual-arm robot and its load (docs/model.md, the robot and the load).

The plant advances [t, t + h) with its inputs held (zero-order hold), substepping RK4 inside
(``n_substeps``). After initialization the outputs are those at the start time: q0, qd0, and
qdd, F, slip_margin for the start inputs. The nominal load mass of RobotParams is not a
parameter here: the ``load_mass`` input (start = nominal) is the load mass in force.
Variables: dualarm.interface.PLANT.
"""

from dualarm.interface import PLANT
from dualarm.params import from_flat
from dualarm.plant import OUTPUTS, RobotPlant
from dualarm_fmi import DualArmSlave

# The output buffer is filled from RobotPlant.output_values in one assignment: its order
# (OUTPUTS, load_position = x_load, y_load) must be the interface's.
PLANT.check_layout(OUTPUTS)


class DualArmRobot(DualArmSlave):
    """Two planar 2-link arms holding a load by friction; implicit grasp forces (closed form)."""

    definition = PLANT
    plant = None

    def build(self, flat):
        n_substeps = flat.pop("n_substeps")
        params = from_flat(PLANT.parameters, flat)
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
