"""DualArmRobotME.fmu: the dual-arm robot plant as an FMI 3.0 Model Exchange FMU.

Continuous states q (4) and qd (4); their derivatives qd and qdd, where qdd is the forward
dynamics the CS plant's RK4 solves at every stage (``RobotPlant.evaluate``, no second copy of
the physics). The grasp at t_grasp is a time event: fmi3UpdateDiscreteStates switches the
grasp forces on at t >= t_grasp (the CS plant's rule) and reports t_grasp as the next event
time before that. The inputs tau, tau_dist, load_mass are whatever the host set (piecewise
constant between its calls, as for CS); the outputs are those of the CS plant, at the current
time, state and inputs. FMI 3.0 only (build_fmus.py --fmi 3); variables:
dualarm.interface.PLANT_ME.
"""

from dualarm.interface import PLANT_ME
from dualarm.params import from_flat
from dualarm.plant import OUTPUTS, RobotPlant
from dualarm_fmi3.model_exchange import ModelExchangeSlave

PLANT_ME.check_layout(OUTPUTS)


class DualArmRobotME(ModelExchangeSlave):
    """Two planar 2-link arms holding a load by friction, as Model Exchange."""

    definition = PLANT_ME
    STATES = (("q", "der(q)", "derivative of the joint angle [rad/s]"),
              ("qd", "der(qd)", "derivative of the joint speed [rad/s2]"))
    plant = None
    grasped = False

    def build(self, flat):
        self.plant = RobotPlant(from_flat(PLANT_ME.parameters, flat))

    def start(self, t0):
        self.plant.reset()
        self.x = [*self.plant.q.tolist(), *self.plant.qd.tolist()]
        self.grasped = self.plant.grasped_at(t0)
        self._fresh = False

    def evaluate(self, t, x):
        i = self.inputs
        dx = self.plant.evaluate(t, x[:4], x[4:], i["tau"], i["tau_dist"],
                                 float(i["load_mass"][0]), self.grasped)
        self.output_buffer[:] = self.plant.output_values()
        return dx

    def discrete_update(self, t):
        self.grasped = self.plant.grasped_at(t)
        return None if self.grasped else self.plant.params.t_grasp

    def object_state(self):
        return {"plant": self.plant.get_state(), "grasped": self.grasped}

    def set_object_state(self, state):
        self.plant.set_state(state["plant"])
        self.grasped = bool(state["grasped"])
